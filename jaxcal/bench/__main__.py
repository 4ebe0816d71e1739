"""``python -m jaxcal.bench NAME [options]``: run one benchmark; with no name, every benchmark in
turn (:mod:`jaxcal.bench.suite`). See ``--help``."""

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
    "startup": "jaxcal.bench.startup",
    "twin_move": "jaxcal.bench.twin_move",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(
            f"usage: python -m jaxcal.bench NAME [options]; NAME is one of {sorted(BENCHMARKS)}\n"
            "       python -m jaxcal.bench [--out DIR] [--only A,B] [--skip A,B] [--quick]: "
            "every benchmark in turn, one JSON file each and a summary table"
        )
        return 0
    if not argv or argv[0].startswith("-"):
        from jaxcal.bench import suite  # the suite imports rich and the headlines: only here

        return suite.main(argv)
    name, rest = argv[0], argv[1:]
    if name not in BENCHMARKS:
        print(f"unknown benchmark {name!r}; valid choices: {sorted(BENCHMARKS)}", file=sys.stderr)
        return 2
    import importlib

    return importlib.import_module(BENCHMARKS[name]).main(rest)


if __name__ == "__main__":
    sys.exit(main())
