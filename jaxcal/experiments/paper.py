"""``python -m jaxcal.experiments.paper``: the paper's results section in one command, on the
NICO twin, plus the replay numbers on the real NICO data.

- M1 at 1, 2 and 3 s: a full collection each (36 height-grid points, 130 patterned + 120 random
  touches); its touches' 2-D errors per quadrant (the paper's Fig. 5) and joint deviations
  (Fig. 6); grid deviations at 1 and 2 s (Fig. 4).
- M2, M3 and M4 (the refined physics with its residual) at 2 s, trained on the 2-s M1 collection,
  and M1 itself, each evaluated closed-loop on the same 250 new targets (200 random, 50 near the
  edge): Table 1, Fig. 7 (boxplots), Fig. 8 (M3's error over the screen).
- The real data: 5-fold held-out errors of every model on the 245 two-second rows.
``--models`` picks the models of Table 1 and the replay (default all four). The twin runs are
independent simulations (each its own twin and seed): they run in worker processes, one per CPU
core (``--workers``), sharing one XLA compilation cache, and give the same results as one
process. Writes ``results.json`` and the figures into the run folder (default
``logs/paper-<time>``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

import jaxcal  # noqa: F401  (XLA workaround before jax starts)
from jaxcal._cache import use_compilation_cache
from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.options import add_profile, add_robot, add_seed
from jaxcal.cli.progress import progress_bars
from jaxcal.data.nico2d import ROBOT as REAL_DATA_ROBOT
from jaxcal.errors import InvalidValueError, run_command
from jaxcal.experiments import common, figures, metrics
from jaxcal.experiments.m4_replay import run_replay as m4_replay
from jaxcal.experiments.paper_figures import collection_results
from jaxcal.experiments.workers import worker_pool
from jaxcal.models.io import KINDS, load_model
from jaxcal.models.m1 import M1
from jaxcal.paths import nico_dataset
from jaxcal.recording.run_recording import Recording, recording_id
from jaxcal.robot.description import load_robot
from jaxcal.runs.collect import calibrate
from jaxcal.runs.folder import RunFolder

#: the paper's sizes: 36 height-grid nodes, 130 patterned + 120 random touches per M1
#: collection; 200 random + 50 edge targets per evaluation
PAPER_SIZES = {
    "grid_shape": (4, 9),
    "line_counts": (11, 11, 18, 18, 12, 12, 12),
    "random_per_quadrant": 30,
    "eval_random": 200,
    "eval_edge": 50,
}


def _part(record, fn):
    """``fn(record)`` with ``record`` False or a part of the run's recording (a spec from
    :meth:`jaxcal.recording.run_recording.Recording.part_spec`), opened and closed here."""
    if not record:
        return fn(False)
    rec = Recording.part(record)
    try:
        return fn(rec)
    finally:
        rec.close()


def _collect(out: Path, duration: float, profile, seed: int, record, sizes: dict, robot=None):
    """One M1 collection (a task for a worker): the run folder and its result."""

    cfg = CalibrationConfig(
        duration_s=duration,
        seed=seed,
        grid_shape=tuple(sizes["grid_shape"]),
        line_counts=tuple(sizes["line_counts"]),
        random_per_quadrant=sizes["random_per_quadrant"],
    )
    return _part(
        record,
        lambda rec: calibrate(
            out,
            BackendSpec("twin", profile=profile, seed=seed, robot=robot),
            cfg,
            target_map=M1.from_calibration,
            record=rec,
        ),
    )


def _evaluate(
    out: Path, model_path: Path, collection, profile, seed: int, record, sizes: dict, robot=None
):
    """Closed-loop evaluation of one model on the 250 new targets (a task for a worker)."""

    cfg = CalibrationConfig(duration_s=2.0, seed=seed)
    return _part(
        record,
        lambda rec: common.evaluate_on_twin(
            out,
            model_path,
            collection,
            load_model,
            common.TwinEvaluation.of(
                profile, seed, cfg, sizes["eval_random"], sizes["eval_edge"], robot
            ),
            rec,
        ),
    )


def _replay(kind: str, real: Path, out: Path, seed: int) -> dict:
    """One model's 5-fold held-out errors on the real 2-s rows (a task for a worker)."""
    if kind == "m4":  # the refinement needs the rows' joints: M4's own replay
        r = m4_replay(real, out / "replay-m4", seed)
    else:
        r = common.run_replay(kind, real, out / f"replay-{kind}", seed)
    return {k: r[k] for k in ("mean_mm", "std_mm", "median_mm", "per_quadrant", "n_eval")}


def default_workers() -> int:
    """Worker processes for the twin runs: one per CPU core, at most three (three collections,
    then the evaluations, which wait on the 2-s collection)."""
    return max(1, min(3, os.cpu_count() or 1))


def run(
    out: Path,
    profile: str | None = None,
    seed: int = 0,
    record: bool = False,
    replay: Path | None = None,
    log=print,
    workers: int | None = None,
    sizes: dict | None = None,
    models: tuple[str, ...] = KINDS,
    progress: bool = True,
    robot: str | None = None,
) -> dict:
    """The whole experiment into ``out`` (``progress``: progress bars on stderr), on the twin
    of ``robot`` (a description's name or path; None: ``nico-right``; the real-data replay is
    NICO's right arm's, run for it alone). The twin runs
    (three collections, an evaluation per model of ``models``) are independent simulations,
    each with its own twin and seed, so ``workers`` processes (default :func:`default_workers`)
    run them side by side; the results do not depend on ``workers``. ``sizes`` overrides
    :data:`PAPER_SIZES` (smaller runs for tests)."""
    import tempfile

    jax.config.update("jax_enable_x64", True)

    t0 = time.perf_counter()
    desc = load_robot(robot)  # before any folder: a wrong robot or profile
    prof = TwinProfile.load(profile, desc) if profile else default_profile(desc)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise InvalidValueError(f"workers must be at least 1 (1: one process), not {workers}")
    unknown = set(sizes or {}) - set(PAPER_SIZES)
    if unknown:
        raise InvalidValueError(f"unknown sizes {sorted(unknown)}; valid: {sorted(PAPER_SIZES)}")
    sizes = {**PAPER_SIZES, **(sizes or {})}
    models = tuple(models)
    wrong = [m for m in models if m not in KINDS]
    if wrong or not models:
        raise InvalidValueError(f"unknown models {wrong or '(none)'}; valid choices: {list(KINDS)}")
    results: dict = {
        "backend": "twin",
        **({} if robot is None else {"robot": desc.name}),
        "profile": prof.id,
        "seed": seed,
        "workers": workers,
        "sizes": {k: list(v) if isinstance(v, tuple) else v for k, v in sizes.items()},
        "models": list(models),
    }
    durations = (2.0, 3.0, 1.0)  # the 2-s collection first: the evaluations need it
    replaying = desc.name == REAL_DATA_ROBOT  # the real data are of this arm
    runs = len(durations) + (1 + replaying) * len(models)  # collections, evaluations, replays
    done = []
    rec, parts = None, []
    if record:  # one recording: each worker writes its run's part, merged here at the end
        trained = ("training",) if {"m2", "m3"} & set(models) else ()  # M1 has no curves
        phases = ("collection", *trained, "evaluation")
        rec = Recording(RunFolder(out).recording, recording_id("paper"), phases)
        rec.arm(desc.model())  # the parts the workers write pose it
    grid = int(np.prod(sizes["grid_shape"]))  # a collection's rows: grid, lines, random
    per_collection = grid + sum(sizes["line_counts"]) + 4 * sizes["random_per_quadrant"]
    stretch = max(per_collection, sizes["eval_random"] + sizes["eval_edge"])  # steps per run

    def part(name: str):  # the part spec of one twin run (its touches after the ones before)
        if rec is None:
            return False
        parts.append(out / f"recording-{name.replace('/', '-')}.rrd")
        return rec.part_spec(parts[-1], name, (len(parts) - 1) * stretch)

    with (
        tempfile.TemporaryDirectory(prefix="jaxcal-xla-") as cache,
        # the compilation cache of this process (jaxcal's, or one the user configured) serves the
        # workers too, so that they load what earlier runs compiled; else one for this run
        worker_pool(workers, cache) as pool,
        progress_bars(progress) as bars,
    ):

        def finished(_future) -> None:  # a twin run ended (in whichever process)
            done.append(1)
            bars("runs (collect, evaluate, replay)", len(done), runs)

        bars("runs (collect, evaluate, replay)", 0, runs)
        futures = {}
        for d in durations:
            log(f"M1 collection at {d:g} s ...")
            futures[d] = pool.submit(
                _collect,
                out / f"m1-{d:g}s",
                d,
                profile,
                seed,
                part(f"collection/{d:g}s"),
                sizes,
                robot,
            )
            futures[d].add_done_callback(finished)
        real = Path(replay) if replay else nico_dataset() / "model1" / "2seconds"
        replays = {}  # independent of the twin: they fill the workers' idle time

        def submit_replays(kinds) -> None:
            for kind in kinds if desc.name == REAL_DATA_ROBOT else ():  # the data are its
                replays[kind] = pool.submit(_replay, kind, real, out, seed)
                replays[kind].add_done_callback(finished)

        # M4's (five refinements, the longest) while the 2-s collection's models train, the
        # others after the evaluations, which wait on that training (the pool runs in order)
        submit_replays([k for k in models if k == "m4"])
        col = futures[2.0].result()
        evals, reports = {}, {}
        for kind in models:
            training = f"training {kind.upper()}"
            path, reports[kind] = common.train_on_collection(
                kind, col, out / "m1-2s", out, seed, rec, bars.prefixed(training)
            )
            n_eval = sizes["eval_random"] + sizes["eval_edge"]
            log(f"evaluating {kind} on {n_eval} new targets ...")
            evals[kind] = pool.submit(
                _evaluate,
                out / f"eval-{kind}",
                path,
                col,
                profile,
                seed,
                part(f"evaluation/{kind}"),
                sizes,
                robot,
            )
            evals[kind].add_done_callback(finished)
        submit_replays([k for k in models if k != "m4"])
        collections = {d: futures[d].result() for d in sorted(durations)}
        # drawn here while the workers evaluate and replay (the end waits on them)
        results["m1_by_duration"] = collection_results(out, collections, desc.joint_names)
        evals = {kind: f.result() for kind, f in evals.items()}
        replayed = {kind: replays[kind].result() for kind in replays}
    if rec is not None:
        for path in parts:
            rec.merge(path)
        rec.close()
    table, errs = {}, {}
    same = "every model on the same new evaluation targets"
    for kind, ev in evals.items():
        err = metrics.screen_error_mm(ev, col.screen)
        quad = metrics.quadrants_of(ev, col.screen)
        ok = np.isfinite(err)
        table[kind.upper()] = {
            **metrics.error_stats(err[ok], quad[ok]),
            "misses": int((ev.status == "miss").sum()),
            "training": {k: v for k, v in reports[kind].items() if k != "hyper"},
        }
        errs[kind.upper()] = err[ok]
        if kind == "m3":
            figures.fig_contour(
                out / "fig8_m3_contour.png",
                ev.target_px,
                err,
                title="M3 error over the screen (twin, 2 s)",
                subtitle=same,
            )
    figures.fig_boxplot(
        out / "fig7_models.png", errs, title="2-D error per model (twin, 2 s)", subtitle=same
    )
    results["table1_twin_2s"] = table
    results["paper_table1"] = metrics.PAPER_TABLE1
    results["replay_real_2s"] = replayed
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.experiments.paper")
    add_profile(ap)
    add_seed(ap)
    ap.add_argument("--out")
    ap.add_argument("--replay", metavar="PATH", help="real 2-s data (default: ../shared)")
    ap.add_argument("--record", action="store_true", help="also write the Rerun recording")
    ap.add_argument(
        "--workers",
        type=int,
        default=default_workers(),
        help="processes for the twin runs (default: %(default)s, one per core, at most 3)",
    )
    ap.add_argument(
        "--models",
        nargs="+",
        default=list(KINDS),
        choices=KINDS,
        help="the models of Table 1 and the replay (default: all)",
    )
    add_robot(ap, "the arm on the twin (default: nico-right; the real-data replay is NICO's)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be at least 1, not {args.workers}")
    out = Path(args.out) if args.out else common.default_out("paper")
    r = run(
        out,
        args.profile,
        args.seed,
        args.record,
        args.replay,
        workers=args.workers,
        models=tuple(args.models),
        robot=args.robot,
    )
    print("M1 on the twin by movement duration (all touches):")
    for d, v in r["m1_by_duration"].items():
        print(
            f"  {d}: {v['all']['mean_mm']:.1f} +- {v['all']['std_mm']:.1f} mm "
            f"(grid {v['grid_mean_mm']:.1f} mm, misses {v['misses']})"
        )
    print("Table 1 (twin, 2 s, the same new targets for every model, incl. edge points; the")
    print("paper's rows: the real NICO, Gavura et al. Table 1):")
    print(metrics.table1(r["table1_twin_2s"]))
    if r["replay_real_2s"]:
        print("Real NICO 2-s data, 5-fold held out (x, y error against the commanded targets):")
        print(metrics.table1({k.upper(): v for k, v in r["replay_real_2s"].items()}, paper=False))
    print(f"wall {r['wall_s']:.0f} s; results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    use_compilation_cache()  # the compiled programs of the last run, where they are
    sys.exit(run_command("python -m jaxcal.experiments.paper", main))
