"""``python -m jaxcal.experiments.m3``: the paper's procedure with model M3 (on the NICO twin by
default; ``--replay PATH`` for the real NICO data). See :mod:`jaxcal.experiments.common`."""

from __future__ import annotations

import sys

import jaxcal  # noqa: F401  (XLA workaround before jax starts)
from jaxcal._cache import use_compilation_cache
from jaxcal.errors import run_command
from jaxcal.experiments.common import main

if __name__ == "__main__":
    use_compilation_cache()  # the compiled programs of the last run, where they are
    sys.exit(run_command("python -m jaxcal.experiments.m3", lambda: main("m3")))
