"""``python -m jaxcal.bench paper``: wall time of ``python -m jaxcal.experiments.paper`` (the
paper's results section on the twin + the real-data replay), target <= 120 s on the 2-core CPU,
and its headline figures."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from jaxcal.bench._common import emit


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(prog="python -m jaxcal.bench paper").parse_args(argv)
    from jaxcal.experiments.paper import run

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        r = run(Path(tmp) / "paper", log=lambda *a: None)
        wall = time.perf_counter() - t
    t1 = r["table1_twin_2s"]
    figures = {
        "wall_s": wall,
        "target_s": 120.0,
        "twin_mean_cm": {k: v["mean_cm"] for k, v in t1.items()},
        "twin_m1_by_duration_cm": {d: v["all"]["mean_cm"] for d, v in r["m1_by_duration"].items()},
        "replay_mean_cm": {k: v["mean_cm"] for k, v in r["replay_real_2s"].items()},
    }
    print(f"# paper experiment: {wall:.0f} s (target <= 120 s)", flush=True)
    emit("paper", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
