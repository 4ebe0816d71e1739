"""``python -m jaxcal.experiments.refine``: calibrate the twin by refinement and evaluate it.

1. Collect: the reference points locate the screen, then ``--touches`` (default 40) targets
   spread over the reachable screen (:func:`jaxcal.runs.collect.collect_spread`); with
   ``--active``, as many touches chosen one by one after 8 spread ones
   (:func:`jaxcal.runs.active.collect_active`).
2. Refine: :func:`jaxcal.runs.refine_job.run_refinement` on those touches (``refinement/``).
3. Evaluate closed loop on the same 250 targets as the M1-M3 experiments (200 random, 50 near
   the edge, the same seed and located screen): each target is the refined screen's point,
   and, as the paper's pipeline aims, the joint goals come from the procedure's IK on the nominal
   model at the simulator target that puts the refined model's fingertip there
   (:class:`jaxcal.refine.aim.RefinedTargets`; ``--aim mjcf``: the procedure's IK on the refined
   model itself, ``refinement/refined.xml``, where the refined model has one); errors on the
   screen in the located screen's metric, as in ``results.json`` of m1-m3. On the default twin
   the nominal IK's targets land closer (2.2 against 3.1 mm, 40 touches): they keep the
   postures of the touches the refinement was fitted on, where the servo errors it absorbed
   are the same (the refined MJCF's IK differs from them by 2-5 deg per joint on average).
4. Report, after the calibration is over: the recovered parameters against the twin's hidden
   profile (the calibration never sees it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from functools import partial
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
from jaxcal.errors import InvalidValueError, JaxcalError, run_command
from jaxcal.experiments.common import TwinEvaluation, default_out, evaluate_on_twin
from jaxcal.experiments.figures import evaluation_figures
from jaxcal.experiments.metrics import error_stats, quadrants_of, screen_error_mm, table1
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics.reach import IK_METHODS
from jaxcal.recording.refine_views import refine_series
from jaxcal.recording.run_recording import Recording, recording_id
from jaxcal.refine.aim import load_glass_targets, load_refined
from jaxcal.refine.groups import DEFAULT_GROUPS, UNITS, parse_groups
from jaxcal.robot.description import load_robot
from jaxcal.runs.active import ActiveSettings, collect_active
from jaxcal.runs.collect import collect_spread
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.refine_job import run_refinement


def hidden_comparison(profile: TwinProfile, params: dict, frame: ScreenFrame) -> dict:
    """Recovered against true (the twin's profile), for reporting only: joint offsets [deg],
    fingertip [mm], screen centre [mm] and pixel pitch [%]."""
    theta = params["theta"]
    true_off = np.asarray(profile.get("joints", "offset_rad"), float)
    fit_off = np.asarray(theta["joint_offset"], float)
    true_tip = np.asarray(profile.get("geometry", "fingertip_offset_m"), float)
    fit_tip = np.asarray(theta["fingertip"], float)
    w, h = frame.resolution_px
    centre = frame.to_sim(np.array([w / 2, h / 2]))
    true_pitch = np.asarray(profile.get("screen", "pixel_pitch_mm"), float)
    return {
        "joint_offset_error_deg": np.rad2deg(fit_off - true_off).tolist(),
        "joint_offset_max_error_deg": float(np.rad2deg(np.abs(fit_off - true_off)).max()),
        "fingertip_error_mm": ((fit_tip - true_tip) * 1e3).tolist(),
        "screen_centre_error_mm": float(
            np.linalg.norm(centre - np.asarray(profile.get("screen", "center_m"), float)) * 1e3
        ),
        "pixel_pitch_error_pct": ((frame.pitch_mm / true_pitch - 1) * 100).tolist(),
        "note": "the touches cannot tell shoulder_z from the screen's yaw, nor wrist_x from the "
        "fingertip: those offsets sit at their prior combination (see unidentifiable)",
    }


def evaluate_refined(
    out, refinement, ds, how: TwinEvaluation, record, progress=None, aim: str = "targets"
):
    """Step 3: the closed-loop evaluation ``how`` through a refinement folder (its
    ``refined.json`` and ``refined.xml``) on the screen the collection ``ds`` located; returns
    its dataset. ``aim`` (:data:`AIMS`): ``targets``, the procedure's IK on the nominal model
    at the simulator targets that put the refined model's fingertip on each target
    (:class:`~jaxcal.refine.aim.RefinedTargets`); ``mjcf``, the procedure's IK on
    ``refined.xml`` (a refined model no MJCF can hold has none: an error)."""
    xml = Path(refinement) / "refined.xml"
    check_aim(aim, refinement)
    if aim == "mjcf":
        loader = partial(load_glass_targets, press_m=how.cfg.press_m)
    else:
        loader = partial(load_refined, press_m=how.cfg.press_m, ik=how.cfg.ik)
    return evaluate_on_twin(
        out,
        Path(refinement) / "refined.json",
        CalibrationResult(ScreenFrame.from_dict(ds.meta["screen"]), None, None, 0, ds),
        loader,
        how,
        record,
        aim_robot_xml=str(xml) if aim == "mjcf" else None,
        progress=progress,
    )


#: how the evaluation aims through a refinement (:func:`evaluate_refined`), the default first
AIMS = ("targets", "mjcf")


def check_aim(aim: str, refinement=None) -> None:
    """Refuse an ``aim`` not in :data:`AIMS`, or ``mjcf`` for a refinement folder without
    ``refined.xml``, saying why."""
    if aim not in AIMS:
        raise InvalidValueError(f"aim {aim!r}: valid choices are {', '.join(AIMS)}")
    if aim == "mjcf" and refinement is not None and not (Path(refinement) / "refined.xml").exists():
        raise InvalidValueError(
            f"aim 'mjcf': {refinement} has no refined.xml (see its report.json's mjcf_refused: "
            "joint gains or a gravity compliance have no MJCF); aim 'targets' goes through the "
            "nominal IK instead"
        )


def run(
    out: Path,
    profile: str | None = None,
    seed: int = 0,
    n_touches: int = 40,
    duration: float = 2.0,
    groups=None,
    record: bool = True,
    n_random: int = 200,
    n_edge: int = 50,
    log=print,
    active: bool = False,
    progress: bool = True,
    robot: str | None = None,
    ik: str = IK_METHODS[0],
    aim: str = AIMS[0],
) -> dict:
    """Steps 1-4 (the module docstring) on the twin of ``robot`` (a description's name or
    path; None: ``nico-right``) with ``profile`` (None: the robot's default), the procedure
    aiming through the IK ``ik`` (the collection and the refined model's evaluation alike),
    the evaluation through the refinement as ``aim`` says (:func:`evaluate_refined`); returns
    the results (also in ``out/results.json``)."""
    check_aim(aim)
    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    desc = load_robot(robot)  # before any folder: a wrong robot or profile
    prof = TwinProfile.load(profile, desc) if profile else default_profile(desc)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = CalibrationConfig(duration_s=duration, seed=seed, ik=ik)
    how = "active" if active else "spread"
    log(f"collecting {n_touches} {how} touches on the twin (seed {seed}, {duration:g} s) ...")
    rec = None
    if record:
        shown = [(g, UNITS[g]) for g in (groups or DEFAULT_GROUPS)]
        phases = ("collection", "refinement", "evaluation")
        views = refine_series(shown, "/refinement")
        rec = Recording(RunFolder(out).recording, recording_id("refine"), phases, views)
    with contextlib.ExitStack() as stack:
        bars = stack.enter_context(progress_bars(progress))
        if rec is not None:
            stack.callback(rec.close)
        twin = BackendSpec("twin", profile=profile, seed=seed, robot=robot)
        opts = dict(record=rec or False, progress=bars.prefixed("collection"))
        if active:
            ds = collect_active(out / "collection", twin, cfg, ActiveSettings(n_touches), **opts)
        else:
            ds = collect_spread(out / "collection", twin, cfg, n_touches=n_touches, **opts)
        report = run_refinement(
            out / "collection",
            out / "refinement",
            groups=groups,
            record=rec or False,
            print_fn=log,
            progress=bars,
        )
        if report.get("export_refused"):
            raise SystemExit(f"the refinement was not exported: {report['export_refused']}")
        ev = evaluate_refined(
            out / "evaluation",
            out / "refinement",
            ds,
            TwinEvaluation.of(profile, seed, cfg, n_random, n_edge, robot),
            rec or False,
            bars.prefixed("evaluation"),
            aim,
        )
    frame = ScreenFrame.from_dict(ds.meta["screen"])
    err = screen_error_mm(ev, frame)
    quad = quadrants_of(ev, frame)
    ok = np.isfinite(err)
    hit = ds.touched
    params = json.loads((out / "refinement" / "params.json").read_text())
    refined, _ = load_refined(out / "refinement" / "refined.json")
    results = {
        "model": "refine",
        "collection": how,
        "backend": "twin",
        **({} if robot is None else {"robot": desc.name}),
        "profile": prof.id,
        "profile_path": str(profile) if profile else "default",
        "seed": seed,
        "duration_s": duration,
        "ik": ik,
        "aim": aim,
        "n_train": int(len(ds)),
        "n_train_touched": int(hit.sum()),
        "reference_points": int(ds.meta.get("reference_touches", 0)),
        "n_eval": int(len(ev)),
        **error_stats(err[ok], quad[ok]),
        "misses": int((ev.status == "miss").sum()),
        "timeouts": int((ev.status == "timeout").sum()),
        "refinement": {
            k: report[k]
            for k in (
                "converged",
                "steps",
                "cost",
                "forward_mm",
                "forward_mm_before",
                "noise_mm",
                "condition_number",
                "unidentifiable",
                "plausible",
                "outliers",
                "error_map",
                "groups",
            )
        },
        # read after the calibration finished, for reporting only
        "hidden_profile": hidden_comparison(prof, params, refined.frame),
    }
    which = f"{len(ev)} new evaluation targets (seed {seed + 1000}), {duration:g}-s moves"
    evaluation_figures(out, ev, err, "refined model", which, label="refined")
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m jaxcal.experiments.refine",
        description="calibrate the twin by kinematic refinement and evaluate it closed loop",
    )
    add_robot(ap)
    add_profile(ap)
    add_seed(ap)
    ap.add_argument("--touches", type=int, default=40, help="spread touches to refine from")
    ap.add_argument(
        "--active",
        action="store_true",
        help="choose the touches one by one (8 spread first) instead of spreading them all",
    )
    ap.add_argument("--duration", type=float, default=2.0, choices=(1.0, 2.0, 3.0))
    ap.add_argument("--params", default="default", help="groups to fit (see jaxcal refine)")
    ap.add_argument("--eval-random", type=int, default=200)
    ap.add_argument("--eval-edge", type=int, default=50)
    ap.add_argument(
        "--ik",
        choices=IK_METHODS,
        default=IK_METHODS[0],
        help="the procedure's IK, for the collection and the evaluation (default: %(default)s; "
        "starts: the earlier solver)",
    )
    ap.add_argument(
        "--aim",
        choices=AIMS,
        default=AIMS[0],
        help="how the evaluation aims: targets (default), the procedure's IK on the nominal "
        "model at the refined model's simulator targets, as the paper's pipeline aims; mjcf, "
        "its IK on the refined MJCF (none where the fit has joint gains or a gravity "
        "compliance)",
    )
    ap.add_argument("--out", help="run folder (default logs/refine-<timestamp>)")
    ap.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else default_out("refine")
    try:
        r = run(
            out,
            args.profile,
            args.seed,
            args.touches,
            args.duration,
            parse_groups(args.params),
            record=not args.no_record,
            n_random=args.eval_random,
            n_edge=args.eval_edge,
            active=args.active,
            robot=args.robot,
            ik=args.ik,
            aim=args.aim,
        )
    except JaxcalError as exc:
        print(f"python -m jaxcal.experiments.refine: error: {exc}", file=sys.stderr)
        return 2
    print(table1({"refined": r}))
    print(
        f"{r['n_train']} touches (+{r['reference_points']} reference points); misses "
        f"{r['misses']}; results in {out / 'results.json'}"
    )
    return 0


if __name__ == "__main__":
    use_compilation_cache()  # the compiled programs of the last run, where they are
    sys.exit(run_command("python -m jaxcal.experiments.refine", main))
