"""``python -m jaxcal.bench NAME [options]``: run one benchmark (see ``--help``)."""

from __future__ import annotations

import sys

import jaxcal  # noqa: F401  (XLA workaround before jax starts)

BENCHMARKS = {
    "kinematics": "jaxcal.bench.kinematics",
    "twin_fidelity": "jaxcal.bench.twin_fidelity",
    "calibration": "jaxcal.bench.calibration",
    "training": "jaxcal.bench.training",
    "predictor": "jaxcal.bench.predictor",
    "paper": "jaxcal.bench.paper",
    "refine": "jaxcal.bench.refine",
    "relocate": "jaxcal.bench.relocate",
    "faults": "jaxcal.bench.faults",
    "load": "jaxcal.bench.load",
    "fleet": "jaxcal.bench.fleet",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: python -m jaxcal.bench NAME [options]; NAME is one of {sorted(BENCHMARKS)}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in BENCHMARKS:
        print(f"unknown benchmark {name!r}; valid choices: {sorted(BENCHMARKS)}", file=sys.stderr)
        return 2
    import importlib

    return importlib.import_module(BENCHMARKS[name]).main(rest)


if __name__ == "__main__":
    sys.exit(main())
