"""``python -m jaxcal.bench paper``: wall time of ``python -m jaxcal.experiments.paper`` (the
paper's results section on the twin + the real-data replay), target <= 150 s on the slower
2-core AMD EPYC and <= 60 s on the Intel Xeon, and its headline figures.

The experiment runs as its command line runs it (its six twin runs in one worker process per
core, default :func:`jaxcal.experiments.paper.default_workers`), from a cold start. The
baseline, in the same run, is the same experiment in one process (``--workers 1``); both must
give the same figures (checked). Both start cold: each run is a fresh Python process with a
fresh run folder and its own new XLA compilation cache (a ``JAX_COMPILATION_CACHE_DIR`` of the
caller's is not passed on), so neither inherits programs the other compiled. ``wall_s`` and
``baseline_one_process_wall_s`` are the experiment's own time in its process (compilation
included, interpreter start and imports not); ``*process_wall_s`` add those.

``--baseline DIR``: the same cold experiment of the checkout in ``DIR`` (e.g. a ``git worktree``
of an older commit), right after this one's, with the same workers; ``baseline_tree_*`` figures,
and whether its headline figures are this one's (``same_figures_as_baseline_tree``; else the
largest difference, ``baseline_tree_max_diff_mm``).

``--quick``: M1 alone at a few touches per run (:data:`QUICK_SIZES`), a smoke test of the
benchmark (its figures mean nothing)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxcal.bench._common import emit
from jaxcal.cli.options import add_robot
from jaxcal.experiments.paper import default_workers

#: --quick: the experiment's sizes and models (the tests' small paper run)
QUICK_SIZES = {
    "grid_shape": [2, 3],
    "line_counts": [3, 3, 0, 0, 0, 0, 0],
    "random_per_quadrant": 2,
    "eval_random": 8,
    "eval_edge": 4,
}
QUICK_MODELS = ["m1"]
#: the Intel Xeon's target [s] (the slower AMD EPYC's: 150 s), the stricter of the two per speed
TARGET_S = 60.0
COLD_START = (
    "both runs cold: each a fresh Python process (jaxcal.experiments.paper.run, as its command "
    "line calls it) with a fresh run folder and its own new XLA compilation cache (the caller's "
    "JAX_COMPILATION_CACHE_DIR not passed on); the workers' run first, then the baseline"
)

# the child: jaxcal.experiments.paper.run as its command line calls it, quiet; argv: the run
# folder, the workers, the sizes, models and robot as JSON (null: the paper's; the robot is passed
# only where one was asked for, so that a baseline checkout of before --robot runs as well)
_CHILD = """
import json, sys
from jaxcal.experiments.paper import run
out, workers, sizes, models, robot = sys.argv[1], int(sys.argv[2]), *map(json.loads, sys.argv[3:])
kw = {"sizes": sizes} if sizes else {}
kw.update({"models": tuple(models)} if models else {})
kw.update({"robot": robot} if robot else {})
run(out, log=lambda *a: None, workers=workers, progress=False, **kw)
"""


def _timed(
    workers: int,
    sizes: dict | None = None,
    models: list | None = None,
    tree: Path | None = None,
    robot: str | None = None,
):
    """(the experiment's wall time in its process, the process's, its results): one cold run,
    of the checkout in ``tree`` (default: the one this process imports)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    with tempfile.TemporaryDirectory(prefix="jaxcal-bench-paper-") as tmp:
        out = Path(tmp) / "paper"
        argv = [str(out), str(workers), json.dumps(sizes), json.dumps(models), json.dumps(robot)]
        t = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD, *argv],
            env=env,
            capture_output=True,
            text=True,
            cwd=tree if tree is not None else None,
        )
        process_s = time.perf_counter() - t
        if proc.returncode != 0:
            raise RuntimeError(
                f"the paper experiment failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
            )
        r = json.loads((out / "results.json").read_text())
    return r["wall_s"], process_s, r


def _headline(r: dict) -> dict:
    t1 = r["table1_twin_2s"]
    return {
        "twin_mean_mm": {k: v["mean_mm"] for k, v in t1.items()},
        "twin_m1_by_duration_mm": {d: v["all"]["mean_mm"] for d, v in r["m1_by_duration"].items()},
        "replay_mean_mm": {k: v["mean_mm"] for k, v in r["replay_real_2s"].items()},
    }


def _max_diff(a, b) -> float:
    """The largest difference between two headlines' figures [mm] (inf: not the same keys)."""
    if isinstance(a, dict):
        if not isinstance(b, dict) or set(a) != set(b):
            return float("inf")
        return max((_max_diff(a[k], b[k]) for k in a), default=0.0)
    return abs(float(a) - float(b))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench paper")
    ap.add_argument(
        "--workers",
        type=int,
        default=default_workers(),
        help="processes for the twin runs (default: %(default)s, one per core, at most 3)",
    )
    ap.add_argument(
        "--no-one-process", action="store_true", help="skip the one-process run (half the time)"
    )
    ap.add_argument("--quick", action="store_true", help="M1 at small sizes, for a smoke test")
    ap.add_argument(
        "--baseline", type=Path, metavar="DIR", help="another checkout to run the same way, after"
    )
    add_robot(ap, "the arm on the twin (default nico-right; the real-data replay is NICO's)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be at least 1, not {args.workers}")
    if args.baseline is not None and not (args.baseline / "jaxcal" / "__init__.py").exists():
        ap.error(f"--baseline {args.baseline}: no jaxcal package there")
    sizes, models = (QUICK_SIZES, QUICK_MODELS) if args.quick else (None, None)
    wall, process, r = _timed(args.workers, sizes, models, robot=args.robot)
    figures = {
        "wall_s": wall,
        "process_wall_s": process,
        "target_s": TARGET_S,
        "workers": args.workers,
        "cold_start": COLD_START,
        "quick": args.quick,
        **_headline(r),
    }
    print(
        f"# paper experiment, {args.workers} workers: {wall:.0f} s (target <= {TARGET_S:g} s; "
        f"{process:.0f} s with the process's start)",
        flush=True,
    )
    if args.baseline is not None:
        tree = args.baseline.resolve()
        wall_b, process_b, r_b = _timed(args.workers, sizes, models, tree, args.robot)
        figures["baseline_tree"] = str(tree)
        figures["baseline_tree_wall_s"] = wall_b
        figures["baseline_tree_process_wall_s"] = process_b
        figures["same_figures_as_baseline_tree"] = _headline(r_b) == _headline(r)
        figures["baseline_tree_max_diff_mm"] = _max_diff(_headline(r), _headline(r_b))
        figures["baseline_tree_headline"] = _headline(r_b)
        print(
            f"# baseline tree {tree}: {wall_b:.0f} s ({process_b:.0f} s with the process's "
            f"start); largest difference {figures['baseline_tree_max_diff_mm']:.3g} mm",
            flush=True,
        )
    if not args.no_one_process:
        wall1, process1, r1 = _timed(1, sizes, models, robot=args.robot)
        figures["baseline_one_process_wall_s"] = wall1
        figures["baseline_one_process_process_wall_s"] = process1
        figures["same_figures_as_baseline"] = _headline(r1) == _headline(r)
        print(
            f"# baseline, one process: {wall1:.0f} s ({process1:.0f} s with the process's start)",
            flush=True,
        )
    if args.robot is not None:  # NICO's records keep the keys they had
        figures["robot"] = r.get("robot", args.robot)
    emit("paper", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
