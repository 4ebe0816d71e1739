"""``python -m jaxcal.bench startup``: how long a user waits, from the shell, for jaxcal.

- ``import jax``, ``import jaxcal`` and ``jaxcal --help`` (``python -m jaxcal --help``): wall
  time of a fresh process each, the median of ``--repeats``;
- the main job (``python -m jaxcal.experiments.m3``, seed 0) twice in fresh processes sharing a
  compilation-cache folder that starts empty: the first run compiles everything, the second
  finds the compiled programs there. Each run reports its wall time, its imports, each stage
  (locate, heights, collection touches, training, evaluation touches, from the progress
  callbacks), the figures and the recording's close, the XLA compilations it made (count and
  seconds) and its persistent-cache hits, and its peak resident memory
  (:mod:`jaxcal.bench._startup_child` measures from inside the run);
- ``--baseline DIR``: the same measurements of the checkout in ``DIR`` (e.g. a ``git worktree``
  of an older commit), run alternately with the code at hand in the same benchmark, and whether
  the two main jobs' Table 1 agree (largest difference of a mean or a standard deviation [mm]).

``--smoke``: the main job at the size of ``experiments/smoke.toml`` (the same code paths,
figures that mean nothing). The main job's processes get ``JAXCAL_COMPILATION_CACHE`` set to the
benchmark's own folder, never the user's cache.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jaxcal
from jaxcal._cache import ENV as CACHE_ENV
from jaxcal.bench._common import emit
from jaxcal.cli.options import add_robot

CHILD = Path(__file__).with_name("_startup_child.py")
COMMANDS = {
    "import_jax_s": ["-c", "import jax"],
    "import_jaxcal_s": ["-c", "import jaxcal"],
    "cli_help_s": ["-m", "jaxcal", "--help"],
}
SMOKE = (
    "--grid 2 3 --lines 3 3 0 0 0 0 0 --random-per-quadrant 2 --eval-random 8 --eval-edge 4"
).split()  # experiments/smoke.toml


def _env(tree: Path, **extra: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), **extra)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # the benchmark's own cache, never the user's
    return env


def _wall(tree: Path, args: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, *args], env=_env(tree), check=True, capture_output=True, cwd=tree
    )
    return time.perf_counter() - t


def startup_times(trees: dict[str, Path], repeats: int) -> dict:
    """Median wall time of each command in each tree, the trees' runs interleaved."""
    samples = {name: {key: [] for key in COMMANDS} for name in trees}
    for _ in range(repeats):
        for key, args in COMMANDS.items():
            for name, tree in trees.items():
                samples[name][key].append(_wall(tree, args))
    return {
        name: {key: statistics.median(v) for key, v in per.items()} | {"repeats": repeats}
        for name, per in samples.items()
    }


def main_job(tree: Path, out: Path, cache: Path, smoke: bool, robot: str | None = None) -> dict:
    """One main-job run of ``tree`` in a fresh process (``robot``: its ``--robot``, none for
    the default arm): the child's record and Table 1."""
    result = out.with_suffix(".probe.json")
    args = ["--out", str(out), "--seed", "0", *(SMOKE if smoke else [])]
    args += ["--robot", robot] if robot else []
    proc = subprocess.run(
        [sys.executable, str(CHILD), str(result), "--", *args],
        env=_env(tree, **{CACHE_ENV: str(cache)}),
        cwd=tree,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0 or not result.exists():
        raise RuntimeError(f"the main job of {tree} failed:\n{proc.stderr[-4000:]}")
    record = json.loads(result.read_text())
    results = json.loads((out / "results.json").read_text())
    table = ("mean_mm", "std_mm", "median_mm", "p95_mm", "max_mm", "per_quadrant", "misses")
    record["table1"] = {k: results[k] for k in table if k in results}
    record["results_wall_s"] = results.get("wall_s")
    return record


def _table_diff(a: dict, b: dict) -> float:
    """Largest difference [mm] between two runs' Table 1 figures in mm (means, standard
    deviations, medians, ...; not the counts of touches and misses)."""

    def numbers(t, prefix=""):
        for key, value in t.items():
            if isinstance(value, dict):
                yield from numbers(value, f"{prefix}{key}.")
            elif isinstance(value, int | float) and key.endswith("_mm"):
                yield f"{prefix}{key}", float(value)

    na, nb = dict(numbers(a)), dict(numbers(b))
    common = sorted(set(na) & set(nb))
    return max((abs(na[k] - nb[k]) for k in common), default=float("nan"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench startup")
    ap.add_argument("--baseline", type=Path, help="another checkout to measure beside this one")
    ap.add_argument("--repeats", type=int, default=5, help="runs of each startup command")
    ap.add_argument("--smoke", action="store_true", help="the main job at smoke size")
    ap.add_argument("--no-main-job", action="store_true", help="startup commands only")
    add_robot(ap, "the arm of the main job's runs (default nico-right)")
    args = ap.parse_args(argv)
    here = Path(jaxcal.__file__).resolve().parents[1]
    trees = {"this": here}
    if args.baseline is not None:
        baseline = args.baseline.resolve()
        if not (baseline / "jaxcal" / "__init__.py").exists():
            raise SystemExit(f"--baseline {baseline}: no jaxcal package there")
        trees["baseline"] = baseline
    figures: dict = {"trees": {k: str(v) for k, v in trees.items()}, "smoke": args.smoke}
    if args.robot is not None:  # NICO's records keep the keys they had
        figures["robot"] = args.robot
    figures["startup"] = startup_times(trees, args.repeats)
    if not args.no_main_job:
        runs: dict = {name: {} for name in trees}
        with tempfile.TemporaryDirectory(prefix="jaxcal-startup-") as tmp:
            for name in trees:
                (Path(tmp) / name / "cache").mkdir(parents=True)
            for run in ("first", "second"):
                for name, tree in trees.items():
                    folder = Path(tmp) / name
                    runs[name][run] = main_job(
                        tree, folder / run, folder / "cache", args.smoke, args.robot
                    )
        figures["main_job"] = runs
        if "baseline" in runs:
            figures["table1_max_diff_mm"] = _table_diff(
                runs["this"]["first"]["table1"], runs["baseline"]["first"]["table1"]
            )
    for name, per in figures["startup"].items():
        line = ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in per.items() if k.endswith("_s"))
        print(f"{name}: {line}")
        for run, rec in figures.get("main_job", {}).get(name, {}).items():
            print(
                f"  main job, {run} run: {rec['wall_s']:.1f} s, {rec['compilations']} compilations "
                f"({rec['compile_s']:.1f} s), {rec['cache_hits']} cache hits, peak "
                f"{rec['peak_rss_mb']:.0f} MB"
            )
    if "table1_max_diff_mm" in figures:
        diff = figures["table1_max_diff_mm"]
        print(f"Table 1, this vs baseline: largest difference {diff:.4f} mm")
    emit("startup", figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
