"""``python -m jaxcal.bench paper``: wall time of ``python -m jaxcal.experiments.paper`` (the
paper's results section on the twin + the real-data replay), target <= 120 s on the 2-core CPU,
and its headline figures.

The experiment runs as its command line runs it (its six twin runs in one worker process per
core, default :func:`jaxcal.experiments.paper.default_workers`), from a cold start: a fresh run
folder and a fresh compilation cache. The baseline, in the same run, is the same experiment in
one process (``--workers 1``); both must give the same figures (checked)."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from jaxcal.bench._common import emit
from jaxcal.experiments.paper import default_workers, run


def _timed(workers: int) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        r = run(Path(tmp) / "paper", log=lambda *a: None, workers=workers)
        return time.perf_counter() - t, r


def _headline(r: dict) -> dict:
    t1 = r["table1_twin_2s"]
    return {
        "twin_mean_mm": {k: v["mean_mm"] for k, v in t1.items()},
        "twin_m1_by_duration_mm": {d: v["all"]["mean_mm"] for d, v in r["m1_by_duration"].items()},
        "replay_mean_mm": {k: v["mean_mm"] for k, v in r["replay_real_2s"].items()},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench paper")
    ap.add_argument(
        "--workers",
        type=int,
        default=default_workers(),
        help="processes for the twin runs (default: %(default)s, one per core, at most 3)",
    )
    ap.add_argument(
        "--no-baseline", action="store_true", help="skip the one-process run (half the time)"
    )
    args = ap.parse_args(argv)
    wall, r = _timed(args.workers)
    figures = {"wall_s": wall, "target_s": 120.0, "workers": args.workers, **_headline(r)}
    print(f"# paper experiment, {args.workers} workers: {wall:.0f} s (target <= 120 s)", flush=True)
    if not args.no_baseline:
        wall1, r1 = _timed(1)
        figures["baseline_one_process_wall_s"] = wall1
        figures["same_figures_as_baseline"] = _headline(r1) == _headline(r)
        print(f"# baseline, one process: {wall1:.0f} s", flush=True)
    emit("paper", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
