"""``python -m jaxcal.experiments.active``: touches chosen online against a grid and random
targets, on the twin, closed loop, as the touch count grows.

For each strategy, one collection of the largest count (the same twin, seed and located screen
for all three: the reference touches come first and are the same):

- ``active``: :func:`jaxcal.runs.active.collect_active` (``--seed-touches`` spread touches,
  then each next target chosen by the D-optimal criterion, or ``--criterion``);
- ``grid``: :func:`jaxcal.runs.collect.collect_spread` (:func:`jaxcal.calib.targets.spread_targets`:
  farthest-point sampling, so that its first n targets are the n-target set);
- ``random``: targets uniform over the reachable screen (``collect_active`` with only seed
  touches, drawn at random).

At each count n (``--counts``) the refinement of :mod:`jaxcal.experiments.refine` runs on the
collection's first n touches (for grid and random exactly the touches a collection of n makes,
for active the same up to the rounding of its padded refits) and is evaluated closed loop on
the same targets as the M1-M3 experiments (``--eval-random`` + ``--eval-edge``, seed + 1000,
:func:`jaxcal.experiments.common.evaluate_on_twin`). Writes ``results.json`` (per strategy and
count: mean, median and 95th percentile of the 2-D error [mm], misses, the refinement's own
predicted-error map) and ``active.png`` (error against touches; the touched targets).

The question it answers: does active selection reach the grid's error at 40 touches with at
most 25 (``results.json`` ``goal``)?
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxcal._cache import use_compilation_cache
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.options import add_profile, add_robot, add_seed
from jaxcal.cli.progress import progress_bars
from jaxcal.errors import InvalidValueError, JaxcalError, check_choice, run_command
from jaxcal.experiments.common import TwinEvaluation, default_out
from jaxcal.experiments.figures import pyplot, save_figure
from jaxcal.experiments.metrics import screen_error_mm
from jaxcal.experiments.refine import evaluate_refined
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.recording.run_recording import Recording, recording_id
from jaxcal.refine.selection import CRITERIA
from jaxcal.robot.description import load_robot
from jaxcal.runs.active import MIN_GAP_MM, SPREAD, ActiveSettings, collect_active
from jaxcal.runs.collect import collect_spread
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.refine_job import run_refinement

STRATEGIES = ("active", "grid", "random")
#: the touch counts compared by default; 25 and 40 answer the goal
COUNTS = (10, 20, 25, 40, 80)
#: the goal: active selection matches the grid's error at GOAL_GRID touches with this many
GOAL_ACTIVE, GOAL_GRID = 25, 40


def collect(strategy: str, out: Path, cfg, n: int, active: ActiveSettings, twin: dict):
    """One collection of ``n`` touches by ``strategy`` into ``out`` (``active``: the active
    collection's settings, its budget and seed touches set here; ``twin``: the backend spec
    and the run options); returns its dataset."""
    if strategy == "grid":
        return collect_spread(out, config=cfg, n_touches=n, **twin)
    if strategy == "random":
        active = ActiveSettings(budget=n, seed_touches=n, seed_targets="random")
    else:
        active = dataclasses.replace(active, budget=n, seed_touches=min(active.seed_touches, n))
    return collect_active(out, config=cfg, settings=active, **twin)


def stats(err_mm: np.ndarray) -> dict:
    ok = err_mm[np.isfinite(err_mm)]
    if not len(ok):
        return {"mean_mm": None, "median_mm": None, "p95_mm": None}
    return {
        "mean_mm": float(ok.mean()),
        "median_mm": float(np.median(ok)),
        "p95_mm": float(np.percentile(ok, 95)),
    }


def goal(results: dict) -> dict:
    """Whether active reaches the grid's mean error at ``GOAL_GRID`` touches with at most
    ``GOAL_ACTIVE``: the fewest active touches (among the counts run) that do."""
    grid = results.get("grid", {}).get(str(GOAL_GRID), {}).get("mean_mm")
    active = results.get("active", {})
    if grid is None or not active:
        return {"evaluated": False, "why": f"needs grid at {GOAL_GRID} and active runs"}
    enough = [
        int(n) for n, r in active.items() if r["mean_mm"] is not None and r["mean_mm"] <= grid
    ]
    fewest = min(enough) if enough else None
    return {
        "evaluated": True,
        "grid_mean_mm_at_40": grid,
        "active_touches_to_match": fewest,
        "met": fewest is not None and fewest <= GOAL_ACTIVE,
    }


def run(
    out: Path,
    profile: str | None = None,
    seed: int = 0,
    counts=COUNTS,
    strategies=STRATEGIES,
    active: ActiveSettings | None = None,
    n_random: int = 200,
    n_edge: int = 50,
    duration: float = 2.0,
    record: bool = False,
    log=print,
    progress: bool = True,
    robot: str | None = None,
) -> dict:
    """Every strategy's collection, refinements and closed-loop evaluations on the twin of
    ``robot`` (a description's name or path; None: ``nico-right``); the summary (also in
    ``out/results.json``)."""
    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    load_robot(robot)  # a wrong robot: refused before any folder
    counts = sorted({int(n) for n in counts})
    if not counts or counts[0] < 1:
        raise InvalidValueError(f"touch counts must be >= 1, got {counts}")
    for s in strategies:
        check_choice("strategy", s, STRATEGIES)
    # the budget is each count's; the other settings are checked before any folder is made
    active = active or ActiveSettings(counts[-1])
    n = counts[-1]
    dataclasses.replace(active, budget=n, seed_touches=min(active.seed_touches, n)).to_task()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = CalibrationConfig(duration_s=duration, seed=seed)
    rec = None  # one recording: each strategy's collection and evaluations a phase of it
    if record:
        rec = Recording(
            RunFolder(out).recording, recording_id("active"), ("collection", "evaluation")
        )
    with contextlib.ExitStack() as stack:
        bars = stack.enter_context(progress_bars(progress))
        if rec is not None:
            stack.callback(rec.close)
        how = TwinEvaluation.of(profile, seed, cfg, n_random, n_edge, robot)
        results, targets, frame = _strategies(out, strategies, counts, active, how, rec, log, bars)
    summary = {
        "backend": "twin",
        **({} if robot is None else {"robot": load_robot(robot).name}),
        "profile_path": str(profile) if profile else "default",
        "seed": seed,
        "duration_s": duration,
        "counts": counts,
        "seed_touches": active.seed_touches,
        "criterion": active.criterion,
        "candidates": list(active.candidates),
        "min_gap_mm": active.min_gap_mm,
        "spread": active.spread,
        "n_random": n_random,
        "n_edge": n_edge,
        "results": results,
        "goal": goal(results),
    }
    figure(out / "active.png", results, targets, frame.resolution_px)
    summary["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _strategies(
    out, strategies, counts, active: ActiveSettings, how: TwinEvaluation, rec, log, bars
):
    """Each strategy's collection, refinements and evaluations (``how``: the twin and the
    evaluation): (results, targets, frame)."""
    cfg, seed = how.cfg, how.twin.seed
    twin = dict(backend=how.twin, record=rec or False)
    results: dict = {}
    targets: dict = {}
    for s in strategies:
        log(f"{s}: collecting {counts[-1]} touches on the twin (seed {seed}) ...")
        if rec is not None:
            rec.rename = {"collection": f"collection/{s}"}
        twin["progress"] = bars.prefixed(f"{s}: collection")
        ds = collect(s, out / s / "collection", cfg, counts[-1], active, twin)
        targets[s] = ds.target_px
        frame = ScreenFrame.from_dict(ds.meta["screen"])
        results[s] = {}
        for n in counts:
            refined = out / s / f"refine-{n}"
            report = run_refinement(
                out / s / "collection",
                refined,
                rows=np.arange(n),
                record=False,
                figures=False,
                print_fn=lambda *_: None,
                progress=bars.prefixed(f"{s}: {n} touches"),
            )
            row = {"touches": n, "predicted": report["error_map"], "converged": report["converged"]}
            if report.get("export_refused"):
                row.update(stats(np.array([])), export_refused=report["export_refused"])
            else:
                if rec is not None:
                    rec.rename = {"evaluation": f"evaluation/{s}-{n}"}
                ev = evaluate_refined(
                    out / s / f"eval-{n}",
                    refined,
                    ds,
                    how,
                    rec or False,
                    bars.prefixed(f"{s}: evaluation, {n} touches"),
                )
                err = screen_error_mm(ev, frame)
                row.update(stats(err), misses=int((ev.status == "miss").sum()), n_eval=len(ev))
            results[s][str(n)] = row
            log(
                f"{s:>6} {n:3d} touches: mean {row['mean_mm'] or float('nan'):.2f} mm, "
                f"p95 {row['p95_mm'] or float('nan'):.2f} mm, {row.get('misses', '-')} of "
                f"{row.get('n_eval', '-')} missed"
            )
    return results, targets, frame


def figure(path: Path, results: dict, targets: dict, resolution) -> Path:
    """Mean (solid) and 95th percentile (dashed) closed-loop error against the touch count, per
    strategy; beside it, the targets each strategy touched."""
    plt = pyplot()
    fig, (ax, scr) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, (s, rows) in enumerate(results.items()):
        n = np.array([int(k) for k in rows])
        for key, style in (("mean_mm", "-"), ("p95_mm", "--")):
            y = np.array([np.nan if r[key] is None else r[key] for r in rows.values()], float)
            label = f"{s} {'mean' if key == 'mean_mm' else '95 %'}"
            ax.plot(n, y, style, marker="o", color=f"C{i}", label=label)
        px = targets[s]
        scr.scatter(*px.T, s=12, color=f"C{i}", label=s, alpha=0.7)
    ax.set_xlabel("touches")
    ax.set_ylabel("closed-loop error on the screen [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    scr.set_xlim(0, resolution[0])
    scr.set_ylim(resolution[1], 0)
    scr.set_aspect("equal")
    scr.set_xlabel("px_x")
    scr.set_ylabel("px_y")
    scr.legend(fontsize=8)
    save_figure(fig, path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m jaxcal.experiments.active",
        description="touches chosen online against a grid and random targets, on the twin",
    )
    add_robot(ap)
    add_profile(ap)
    add_seed(ap)
    ap.add_argument("--counts", type=int, nargs="+", default=list(COUNTS), help="touch counts")
    ap.add_argument(
        "--strategies", default=",".join(STRATEGIES), help="comma-separated: active,grid,random"
    )
    ap.add_argument("--seed-touches", type=int, default=8, help="active: spread touches first")
    ap.add_argument("--criterion", default="d_optimal", choices=CRITERIA)
    ap.add_argument(
        "--candidates",
        type=int,
        nargs=2,
        default=(24, 15),
        metavar=("GX", "GY"),
        help="active: the candidate grid over the screen",
    )
    ap.add_argument(
        "--min-gap-mm",
        type=float,
        default=MIN_GAP_MM,
        help="active: leave out candidates this near an earlier touch (default %(default)s)",
    )
    ap.add_argument(
        "--spread",
        type=float,
        default=SPREAD,
        help="active: leave out candidates nearer to the touches than this fraction of the "
        "farthest one's distance (0: none; default %(default)s)",
    )
    ap.add_argument("--eval-random", type=int, default=200)
    ap.add_argument("--eval-edge", type=int, default=50)
    ap.add_argument("--duration", type=float, default=2.0, choices=(1.0, 2.0, 3.0))
    ap.add_argument("--out", help="run folder (default logs/active-<timestamp>)")
    ap.add_argument("--record", action="store_true", help="write the Rerun recording")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else default_out("active")
    try:
        r = run(
            out,
            args.profile,
            args.seed,
            args.counts,
            [s.strip() for s in args.strategies.split(",") if s.strip()],
            ActiveSettings(
                max(args.counts),
                args.seed_touches,
                criterion=args.criterion,
                candidates=tuple(args.candidates),
                min_gap_mm=args.min_gap_mm,
                spread=args.spread,
            ),
            args.eval_random,
            args.eval_edge,
            args.duration,
            record=args.record,
            robot=args.robot,
        )
    except JaxcalError as exc:
        print(f"python -m jaxcal.experiments.active: error: {exc}", file=sys.stderr)
        return 2
    g = r["goal"]
    if g["evaluated"]:
        n = g["active_touches_to_match"]
        print(
            f"grid at {GOAL_GRID} touches: {g['grid_mean_mm_at_40']:.2f} mm mean; active "
            f"{f'matches it with {n} touches' if n else 'matches it at none of the counts run'} "
            f"(goal <= {GOAL_ACTIVE}: {'met' if g['met'] else 'not met'})"
        )
    print(f"results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    use_compilation_cache()  # the compiled programs of the last run, where they are
    sys.exit(run_command("python -m jaxcal.experiments.active", main))
