"""``python -m jaxcal.experiments.m3``: the paper's procedure with model M3 on the NICO twin.

Not runnable yet: it needs the calibration procedure and dataset (issue 4) and the M2/M3
models (issue 5); the digital twin it runs on exists (``jaxcal.backends.twin``). Until they land
this entry point says so and exits 2, so that nobody mistakes it for a result.
"""

from __future__ import annotations

import sys

MISSING = (
    ("calibration procedure, dataset and M1", "issue 4", "jaxcal.calibration"),
    ("M2/M3 models and the paper's experiments", "issue 5", "jaxcal.models"),
)


def main(argv: list[str] | None = None) -> int:
    import importlib.util

    missing = [m for m in MISSING if importlib.util.find_spec(m[2]) is None]
    if missing:
        print("jaxcal.experiments.m3 cannot run yet. Missing:", file=sys.stderr)
        for what, issue, module in missing:
            print(f"  - {what} ({issue}; module {module})", file=sys.stderr)
        print(
            "What works today: the NICO MJCF, FK/IK (jaxcal.ForwardKinematics, "
            "jaxcal.IKSolver), `jaxcal convert`, `jaxcal lint`, "
            "`python -m jaxcal.bench kinematics`.",
            file=sys.stderr,
        )
        return 2
    raise NotImplementedError("the M3 experiment is added with issue 5")  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
