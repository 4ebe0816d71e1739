"""M4 end to end: ``python -m jaxcal.experiments.m4``.

Twin (default): collect ``--touches`` targets spread over the reachable screen (plus the three
reference touches that locate it), train M4 on them (:func:`jaxcal.models.m4_fit.fit_m4`:
refinement, physics inversion, residual network), and evaluate it closed loop on the same 250
new targets as the M1-M3 experiments (M4's targets go to the procedure's nominal IK, as any
model's do). ``n_train`` counts every touch the calibration used, the reference touches too.

Replay (``--replay PATH``, the real NICO 2-s runs): 5-fold held out, each fold's M4 refined and
trained on the other folds' rows only; the held-out rows' pixel -> simulator target x, y error
against the commanded targets, side by side with M3 on the same folds.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxcal._cache import use_compilation_cache
from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.calib.procedure import CalibrationConfig, CalibrationResult
from jaxcal.cli.options import add_profile, add_robot, add_seed
from jaxcal.cli.progress import progress_bars
from jaxcal.errors import JaxcalError, run_command
from jaxcal.experiments.common import TwinEvaluation, default_out, evaluate_on_twin
from jaxcal.experiments.figures import (
    evaluation_figures,
)
from jaxcal.experiments.m4_checks import load_m4, moved_screen, repeatability
from jaxcal.experiments.m4_replay import run_replay
from jaxcal.experiments.metrics import (
    error_stats,
    quadrants_of,
    screen_error_mm,
    table1,
)
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics.reach import IK_METHODS
from jaxcal.models.m4_fit import fit_m4, m4_groups
from jaxcal.recording.refine_views import record_fit, refine_series
from jaxcal.recording.run_recording import Recording, recording_id
from jaxcal.refine.groups import UNITS
from jaxcal.refine.iterations import IterationLog
from jaxcal.robot.description import expect_robot, load_robot
from jaxcal.runs.collect import collect_spread
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.training import save_trained, training_data


def run_twin(
    out: Path,
    profile: str | None = None,
    seed: int = 0,
    n_touches: int = 40,
    duration: float = 2.0,
    record: bool = True,
    n_random: int = 200,
    n_edge: int = 50,
    move=None,
    repeat: bool = False,
    log=print,
    progress: bool = True,
    robot: str | None = None,
    ik: str = IK_METHODS[0],
) -> dict:
    """M4 on the twin of ``robot`` (a description's name or path; None: ``nico-right``) with
    ``profile`` (None: the robot's default), the procedure aiming through the IK ``ik`` (the
    collection, M4's inversion and the evaluation alike). ``move`` = (dx [mm], dy [mm],
    yaw [deg]): the twin's screen moves by it after the calibration (from session 2, along its
    pixel axes); the model is evaluated on the moved screen before and after a relocation from
    three touches (``results['screen_move']``).
    ``repeat``: the evaluation again with another twin noise seed, the same targets and
    simulator targets (``results['repeatability']``, :func:`_repeatability`)."""
    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    desc = load_robot(robot)  # before any folder: a wrong robot or profile
    prof = TwinProfile.load(profile, desc) if profile else default_profile(desc)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = CalibrationConfig(duration_s=duration, seed=seed, ik=ik)
    profile_path = profile
    if move is not None:  # from session 2 on, the screen stands elsewhere
        dx, dy, yaw = move
        entry = {"session": 2, "shift_m": [dx * 1e-3, dy * 1e-3], "yaw_rad": np.radians(yaw)}
        profile_path = str(prof.replace(screen_move=[entry]).save(out / "profile_moved.toml"))
    phases = ("collection", "refinement", "training", "evaluation")
    phases += ("relocation",) * (move is not None)
    rec = None
    if record:
        views = refine_series([(g, UNITS[g]) for g in m4_groups("goal")], "/refinement")
        rec = Recording(RunFolder(out).recording, recording_id("m4"), phases, views)
    with contextlib.ExitStack() as stack:
        bars = stack.enter_context(progress_bars(progress))
        if rec is not None:
            stack.callback(rec.close)
        results = _run(
            out,
            prof,
            profile,
            profile_path,
            seed,
            n_touches,
            duration,
            rec or False,
            n_random,
            n_edge,
            move,
            repeat,
            cfg,
            log,
            bars,
            robot,
        )
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def _run(
    out,
    prof,
    profile,
    profile_path,
    seed,
    n_touches,
    duration,
    record,
    n_random,
    n_edge,
    move,
    repeat,
    cfg,
    log,
    bars,
    robot,
) -> dict:
    log(f"collecting {n_touches} spread touches on the twin (profile {prof.id}, seed {seed}) ...")
    ds = collect_spread(
        out / "collection",
        BackendSpec("twin", profile=profile_path, seed=seed, robot=robot),
        cfg,
        n_touches=n_touches,
        record=record,
        progress=bars.prefixed("collection"),
    )
    data = training_data(RunFolder(out / "collection").dataset)
    training = bars.prefixed("training M4")
    iterations = IterationLog(None, progress=training)
    curves: dict = {}
    model, report = fit_m4(
        data.dataset,
        seed=seed,
        print_fn=log,
        curves=curves,
        progress=training,
        iterations=iterations,
    )
    if record:
        record_fit(iterations, None, record).close()
        record.training("M4 residual", curves)
    path = save_trained(out / "m4.eqx", model, report, data)
    frame = ScreenFrame.from_dict(ds.meta["screen"])
    collection = CalibrationResult(frame, None, None, 0, ds)
    how = TwinEvaluation.of(profile_path, seed, cfg, n_random, n_edge, robot)
    ev = evaluate_on_twin(
        out / "evaluation",
        path,
        collection,
        load_m4,
        how,
        record,
        progress=bars.prefixed("evaluation"),
    )
    err = screen_error_mm(ev, frame)
    quad = quadrants_of(ev, frame)
    ok = np.isfinite(err)
    refs = int(ds.meta.get("reference_touches", 0))
    results = {
        "model": "m4",
        "backend": "twin",
        **({} if robot is None else {"robot": prof.robot.name}),
        "profile": prof.id,
        "profile_path": str(profile) if profile else "default",
        "seed": seed,
        "duration_s": duration,
        "n_train": int(len(ds)) + refs,
        "n_train_touched": int(ds.touched.sum()),
        "reference_points": refs,
        "n_eval": int(len(ev)),
        **error_stats(err[ok], quad[ok]),
        "misses": int((ev.status == "miss").sum()),
        "timeouts": int((ev.status == "timeout").sum()),
        "training": {k: v for k, v in report.items() if k != "hyper"},
    }
    if move is not None:
        results["screen_move"] = moved_screen(out, path, collection, how, record, err, log)
        results["screen_move"]["move"] = move  # the experiment's own setting (not the twin's)
    if repeat:
        results["repeatability"] = repeatability(out, path, collection, how, ev)
    which = f"{len(ev)} new evaluation targets (seed {seed + 1000}), {duration:g}-s moves"
    evaluation_figures(out, ev, err, "M4", which)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m jaxcal.experiments.m4",
        description="M4 (refined physics + learned residual): collect, train, evaluate",
    )
    add_robot(
        ap,
        "the arm on the twin: a robot description's name (jaxcal robots) or its .toml "
        "path (default: nico-right; --replay: NICO's data, nico-right only)",
    )
    add_profile(ap)
    add_seed(ap)
    ap.add_argument("--touches", type=int, default=40, help="spread touches to calibrate from")
    ap.add_argument("--duration", type=float, default=2.0, choices=(1.0, 2.0, 3.0))
    ap.add_argument("--eval-random", type=int, default=200)
    ap.add_argument("--eval-edge", type=int, default=50)
    ap.add_argument("--replay", metavar="PATH", help="real NICO 2-s data instead of the twin")
    ap.add_argument(
        "--move-screen",
        type=float,
        nargs=3,
        metavar=("DX_MM", "DY_MM", "YAW_DEG"),
        help="after the calibration the twin's screen moves by this (along its pixel axes); "
        "the model is evaluated there before and after re-locating it from three touches",
    )
    ap.add_argument(
        "--repeat",
        action="store_true",
        help="evaluate again with another twin noise seed: how far the twin repeats itself",
    )
    ap.add_argument(
        "--ik",
        choices=IK_METHODS,
        default=IK_METHODS[0],
        help="the procedure's IK, for the collection, M4's inversion and the evaluation "
        "(default: %(default)s; starts: the earlier solver)",
    )
    ap.add_argument("--out", help="run folder (default logs/m4-<timestamp>)")
    ap.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else default_out("m4")
    try:
        if args.replay:
            expect_robot(args.robot, {}, f"the real NICO data {args.replay}")
            r = run_replay(Path(args.replay), out, args.seed)
        else:
            r = run_twin(
                out,
                args.profile,
                args.seed,
                args.touches,
                args.duration,
                record=not args.no_record,
                n_random=args.eval_random,
                n_edge=args.eval_edge,
                move=args.move_screen,
                repeat=args.repeat,
                robot=args.robot,
                ik=args.ik,
            )
    except JaxcalError as exc:
        print(f"python -m jaxcal.experiments.m4: error: {exc}", file=sys.stderr)
        return 2
    print(table1({"m4": r}))
    if "screen_move" in r:
        m = r["screen_move"]
        print(
            f"moved screen: {m['before_mean_mm']:.2f} mm before, {m['after_mean_mm']:.2f} mm "
            f"after re-locating from {len(m['relocation_touches'])} touches"
        )
    if "repeatability" in r:
        rp = r["repeatability"]
        print(
            f"the twin repeats the same targets within {rp['distance_mean_mm']:.2f} mm mean "
            f"(median {rp['distance_median_mm']:.2f}): no model comes under about "
            f"{rp['floor_mean_mm']:.2f} mm mean here"
        )
    print(f"results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    use_compilation_cache()  # the compiled programs of the last run, where they are
    sys.exit(run_command("python -m jaxcal.experiments.m4", main))
