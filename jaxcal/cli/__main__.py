"""``python -m jaxcal.cli``: the ``jaxcal`` command."""

import sys

from jaxcal.cli import main

sys.exit(main())
