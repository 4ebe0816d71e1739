"""What the experiment entry points share: run the procedure on the twin (or replay the real NICO
data), train a model, evaluate it, and write the run folder (results.json, figures, datasets,
recordings, the model).

Twin (default): the procedure collects with M1 (36 height-grid points, 130 patterned + 120
random touches, as the paper's M1 data set), the model is trained on those touches, and it is
evaluated closed-loop on new targets: 200 random (50 per quadrant) and 50 near the workspace
edge (the paper's 250 random targets including edge points). Errors are 2-D distances on the
screen (target pixel -> touch pixel) in the located screen's metric.

Replay (``--replay PATH``): the real NICO 2-s runs, 5-fold held-out evaluation of the model's
pixel -> simulator map: x, y error [mm] against the commanded targets.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import time
from datetime import UTC, datetime
from pathlib import Path

import jax
import numpy as np

from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import default_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.options import add_profile, add_robot, add_seed, option_names
from jaxcal.cli.progress import progress_bars
from jaxcal.data.dataset import from_nico
from jaxcal.experiments.figures import (
    evaluation_figures,
    fig_boxplot,
    fig_contour,
    fig_joints,
    fig_sim_deviations,
)
from jaxcal.experiments.metrics import (
    PAPER_TABLE1,
    error_stats,
    joint_diffs_deg,
    nico_quadrants,
    quadrants_of,
    screen_error_mm,
    table1,
)
from jaxcal.kinematics.reach import IK_METHODS
from jaxcal.models.io import load_model
from jaxcal.models.m1 import M1
from jaxcal.models.train import TrainConfig, cross_validate, fold_of
from jaxcal.recording.run_recording import Recording, recording_id
from jaxcal.robot.description import load_recorded, load_robot
from jaxcal.runs.collect import calibrate, evaluate
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.training import TrainingData, nico_grid, save_trained, train_model


def default_out(name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    return Path("logs") / f"{name}-{stamp}"


# -- the twin experiment ----------------------------------------------------------------------
def train_on_collection(
    kind: str,
    collection,
    collection_dir: Path,
    out: Path,
    seed: int,
    recording=None,
    progress=None,
):
    """Train ``kind`` on a collection's touches and save it as ``out/KIND.eqx``; returns
    (path, training report). ``recording``: the run's, which gets the training curves;
    ``progress(step, done, total)``: told as the training goes."""

    ds = collection.dataset
    hit = ds.touched
    data = TrainingData(
        ds.c_r[hit],
        ds.c_s[hit],
        collection.heights,
        collection.screen,
        str(RunFolder(collection_dir).dataset),
        ds.set[hit],
        collection.screen.resolution_px,
        ds,  # M4 refines the arm from the whole collection's joints
    )
    curves: dict = {}
    model, report = train_model(kind, data, seed=seed, curves=curves, progress=progress)
    if recording is not None and curves:
        recording.training(kind.upper(), curves)
    path = save_trained(Path(out) / f"{kind}.eqx", model, report, data)
    return path, report


@dataclasses.dataclass(frozen=True)
class TwinEvaluation:
    """The closed-loop evaluation every twin experiment shares: ``n_random`` + ``n_edge`` new
    targets on the twin ``twin`` (its noise seed also seeds the targets, ``seed + 1000``), with
    the procedure's settings ``cfg``; models calibrated from the same seed are compared on the
    same targets."""

    twin: BackendSpec
    cfg: CalibrationConfig
    n_random: int = 200
    n_edge: int = 50

    @classmethod
    def of(cls, profile, seed: int, cfg: CalibrationConfig, n_random=200, n_edge=50, robot=None):
        spec = BackendSpec("twin", profile=profile, seed=seed, robot=robot)
        return cls(spec, cfg, n_random, n_edge)


def evaluate_on_twin(
    out,
    model_path,
    collection,
    load_model,
    how: TwinEvaluation,
    record,
    aim_robot_xml=None,
    progress=None,
):
    """The evaluation ``how`` of a saved model on the screen ``collection`` located; returns
    its dataset (see :func:`jaxcal.runs.collect.evaluate`)."""
    return evaluate(
        out,
        model_path,
        collection,
        how.twin,
        how.cfg,
        load_model=load_model,
        n_random=how.n_random,
        n_edge=how.n_edge,
        targets_seed=how.twin.seed + 1000,
        record=record,
        aim_robot_xml=aim_robot_xml,
        progress=progress,
    )


def run_twin(
    kind: str,
    out: Path,
    profile: str | None,
    seed: int,
    duration: float,
    record: bool = True,
    collect_config=None,
    n_random: int = 200,
    n_edge: int = 50,
    collection=None,
    log=print,
    progress: bool = True,
    robot: str | None = None,
) -> dict:
    """Collect with M1 (unless ``collection`` is given), train ``kind``, evaluate; returns the
    results dictionary (also written to ``out/results.json``). ``progress``: show progress bars
    (on stderr). ``robot``: the arm (a description's name or path; None: ``nico-right``)."""
    jax.config.update("jax_enable_x64", True)

    t0 = time.perf_counter()
    desc = load_robot(robot)  # before any folder: a wrong robot or profile
    prof = TwinProfile.load(profile, desc) if profile else default_profile(desc)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = collect_config or CalibrationConfig(duration_s=duration, seed=seed)
    rec = None
    if record:
        phases = ("collection",) * (collection is None) + ("training", "evaluation")
        rec = Recording(RunFolder(out).recording, recording_id(kind), phases)
    with contextlib.ExitStack() as stack:
        bars = stack.enter_context(progress_bars(progress))
        if rec is not None:
            stack.callback(rec.close)
        if collection is None:
            log(f"collecting with M1 on the twin (profile {prof.id}, seed {seed}, {duration:g} s)")
            collection = calibrate(
                out / "collection",
                BackendSpec("twin", profile=profile, seed=seed, robot=robot),
                cfg,
                target_map=M1.from_calibration,
                record=rec or False,
                progress=bars.prefixed("collection"),
            )
        ds = collection.dataset
        hit = ds.touched
        training = f"training {kind.upper()}"
        model_path, report = train_on_collection(
            kind, collection, out / "collection", out, seed, rec, bars.prefixed(training)
        )
        log(f"trained {kind}: {json.dumps({k: v for k, v in report.items() if k != 'hyper'})}")
        ev = evaluate_on_twin(
            out / "evaluation",
            model_path,
            collection,
            load_model,
            TwinEvaluation.of(profile, seed, cfg, n_random, n_edge, robot),
            rec or False,
            progress=bars.prefixed("evaluation"),
        )
    err = screen_error_mm(ev, collection.screen)
    quad = quadrants_of(ev, collection.screen)
    ok = np.isfinite(err)
    results = {
        "model": kind,
        "backend": "twin",
        **({} if robot is None else {"robot": desc.name}),
        "profile": prof.id,
        "profile_path": str(profile) if profile else "default",
        "seed": seed,
        "duration_s": duration,
        "n_train": int(hit.sum()),
        "n_eval": int(len(ev)),
        **error_stats(err[ok], quad[ok]),
        "misses": int((ev.status == "miss").sum()),
        "timeouts": int((ev.status == "timeout").sum()),
        "training": {k: v for k, v in report.items() if k != "hyper"},
        # M1's error on the collection's own targets (other targets than the evaluation's)
        "collection_m1_mean_mm": float(np.nanmean(screen_error_mm(ds, collection.screen))),
        "paper_table1": PAPER_TABLE1.get(kind),
    }
    which = f"{len(ev)} new evaluation targets (seed {seed + 1000}), {duration:g}-s moves"
    evaluation_figures(out, ev, err, kind.upper(), which)
    fig_joints(
        out / "fig6_joints.png",
        {f"{duration:g} s": joint_diffs_deg(ev)},
        title="joint deviation",
        subtitle=which,
        joints=desc.joint_names,
    )
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


# -- the replay experiment --------------------------------------------------------------------
def run_replay(kind: str, path: Path, out: Path, seed: int, log=print) -> dict:
    jax.config.update("jax_enable_x64", True)

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = from_nico(path)
    grid = nico_grid(ds)
    cfg = TrainConfig()
    if kind == "m1":
        folds = fold_of(len(ds), cfg.folds, seed)
        pred = np.zeros((len(ds), 2))
        for f in range(cfg.folds):
            tr = folds != f
            m = M1.fit(ds.c_r[tr], ds.c_s[tr], grid)
            pred[~tr] = np.asarray(m(ds.c_r[~tr]))[:, :2]
        err = np.linalg.norm(pred - ds.c_s[:, :2], axis=1) * 1e3
        pred_xy = pred
    else:
        Y = ds.c_s[:, :2] if kind == "m2" else ds.c_s
        res = cross_validate(kind, ds.c_r, Y, cfg, seeds=(seed,), grid=grid, fold_seed=seed)
        err = res.heldout_err_m[0] * 1e3
        pred_xy = np.zeros((len(ds), 2))
        for f, m in enumerate(res.models[0]):
            held = res.folds == f
            pred_xy[held] = np.asarray(m(ds.c_r[held]))[:, :2]
    quad = nico_quadrants(ds)
    results = {
        "model": kind,
        "backend": "replay",
        "profile": None,
        "data": str(path),
        "seed": seed,
        "duration_s": 2.0,
        "n_train": int(len(ds) * (cfg.folds - 1) / cfg.folds),
        "n_eval": int(len(ds)),
        **error_stats(err, quad),
        "misses": 0,
        "evaluation": "5-fold held-out x, y error against the commanded targets",
    }
    which = f"real NICO, {len(ds)} touches of the 2-s sessions, 5-fold held out"
    name = kind.upper()
    fig_boxplot(out / "fig7_errors.png", {name: err}, title="x, y error", subtitle=which)
    fig_contour(
        out / "fig8_contour.png",
        ds.c_r,
        err,
        title=f"{name} error at the real touches",
        subtitle=which,
    )
    fig_joints(
        out / "fig6_joints.png",
        {"2 s (real)": joint_diffs_deg(ds)},
        joints=load_recorded(ds.meta).joint_names,
        title="real NICO joint deviation",
        subtitle=f"{len(ds)} touches",
    )
    fig_sim_deviations(
        out / "fig4_deviations.png",
        ds.c_s[:, :2],
        pred_xy,
        f"{name}: commanded targets and held-out predictions",
        which,
    )
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def main(kind: str, argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=f"python -m jaxcal.experiments.{kind}",
        description=f"model {kind.upper()}: collect, train, evaluate",
    )
    add_profile(ap)
    add_robot(ap)
    add_seed(ap, help="targets, training and twin noise seed")
    ap.add_argument("--duration", type=float, default=2.0, choices=(1.0, 2.0, 3.0))
    ap.add_argument("--out", help=f"run folder (default logs/{kind}-<timestamp>)")
    ap.add_argument(
        "--replay",
        metavar="PATH",
        help="real NICO data (e.g. .../nico-2d-calibration/model1/2seconds) instead of the twin",
    )
    ap.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    small = ap.add_argument_group("collection and evaluation size (default: the paper's)")
    small.add_argument(
        "--grid", type=int, nargs=2, metavar=("NX", "NY"), help="default: the robot's"
    )
    small.add_argument(
        "--lines", type=int, nargs=7, default=(11, 11, 18, 18, 12, 12, 12), metavar="N"
    )
    small.add_argument("--random-per-quadrant", type=int, default=30)
    small.add_argument("--eval-random", type=int, default=200, help="new random targets")
    small.add_argument("--eval-edge", type=int, default=50, help="new targets near the edge")
    ap.add_argument(
        "--ik",
        choices=IK_METHODS,
        default=IK_METHODS[0],
        help="the procedure's IK, for the collection and the evaluation (default: %(default)s, "
        "whose posture follows the target continuously; starts: the earlier solver)",
    )
    ap.add_argument(
        "--config",
        metavar="TOML",
        help="settings file (keys: the long options, e.g. experiments/smoke.toml); "
        "options on the command line override it",
    )
    args = ap.parse_args(argv)
    if args.config:
        import tomllib

        settings = tomllib.loads(Path(args.config).read_text())
        known = option_names(ap)
        unknown = {k.replace("-", "_") for k in settings} - known
        if unknown:
            raise SystemExit(
                f"{args.config}: unknown settings {sorted(unknown)}; valid: "
                f"{sorted(known - {'help', 'config'})}"
            )
        ap.set_defaults(**{k.replace("-", "_"): v for k, v in settings.items()})
        args = ap.parse_args(argv)
    out = Path(args.out) if args.out else default_out(kind)
    if args.replay:
        r = run_replay(kind, Path(args.replay), out, args.seed)
    else:
        cfg = CalibrationConfig(
            duration_s=args.duration,
            seed=args.seed,
            grid_shape=None if args.grid is None else tuple(args.grid),
            line_counts=tuple(args.lines),
            random_per_quadrant=args.random_per_quadrant,
            ik=args.ik,
        )
        r = run_twin(
            kind,
            out,
            args.profile,
            args.seed,
            args.duration,
            record=not args.no_record,
            collect_config=cfg,
            n_random=args.eval_random,
            n_edge=args.eval_edge,
            robot=args.robot,
        )
    print(table1({kind.upper(): r}))
    print(f"misses {r['misses']}; results in {out / 'results.json'}")
    return 0
