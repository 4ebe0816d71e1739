"""``python -m jaxcal``: the ``jaxcal`` command (see ``jaxcal.cli``)."""

import sys

from jaxcal.cli import main

sys.exit(main())
