"""Collections into a run folder: ``jaxcal calibrate`` and its library form :func:`calibrate`
(the paper's procedure), :func:`evaluate` (a saved model on new targets) and
:func:`collect_spread` (the touches a refinement needs).

The run folder (:class:`jaxcal.runs.folder.RunFolder` names its files) holds the backend spec
and settings, the append-only journal of every hardware call (:mod:`jaxcal.calib.journal`), the
dataset, the recording and the summary. ``resume=True`` continues a killed run from its journal
with the saved settings. A run computes in float64: the caller enables ``jax_enable_x64`` (the
command line and experiments do; else :class:`jaxcal.errors.Float64Required` names the line).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from jaxcal.backends.open import BackendSpec, OpenBackend
from jaxcal.calib import targets as T
from jaxcal.calib.procedure import (
    Calibration,
    CalibrationConfig,
    CalibrationResult,
    TargetMap,
    check_target_map,
)
from jaxcal.data.dataset import CalibrationDataset, file_sha256
from jaxcal.errors import InvalidValueError
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.recording.run_recording import Recording
from jaxcal.robot import RobotModel
from jaxcal.robot.assembly import compile_spec, load_spec
from jaxcal.runs.folder import RunFolder
from jaxcal.runs.session import prepare_run, run_session, spec_robot


def _name_of(fn) -> str:
    """``module.qualname`` of a callable, for the run folder's record."""
    qual = getattr(fn, "__qualname__", type(fn).__qualname__)
    return f"{getattr(fn, '__module__', type(fn).__module__)}.{qual}"


def calibrate(
    out: Path,
    backend: BackendSpec | str = "twin",
    config: CalibrationConfig | None = None,
    *,
    target_map: TargetMap,
    resume: bool = False,
    record: bool | Recording = True,
    progress: Callable[[str, int, int], None] | None = None,
    confirm: Callable[[str], None] | None = None,
    open_with: Callable[[dict], OpenBackend] | None = None,
) -> CalibrationResult:
    """Run (or with ``resume`` continue) the procedure into the run folder ``out``; the touches
    aim with ``target_map(screen, heights)`` (the paper's: ``jaxcal.models.m1.M1.from_calibration``;
    see :data:`jaxcal.calib.procedure.TargetMap`). A resumed run needs the same target map.
    ``backend``: a :class:`~jaxcal.backends.open.BackendSpec` (the twin with a profile, seed
    and session, or the Dynamixel arm with its port, motor config and touch device) or the name
    of a backend with its defaults.
    ``config.check_every`` (and ``check_mm``): the screen-moved checks of
    :mod:`jaxcal.calib.checks`; a stop raises ``ScreenMovedError``, ``resume`` goes on from it.
    ``open_with(spec)``: opens the backend instead of :func:`jaxcal.backends.open.open_backend`
    (a composition of one's own, e.g. the twin served over a virtual bus; a resume needs it too).
    A hardware failure ends the run with its error; ``resume`` goes on from the failed call."""
    out = Path(out)
    check_target_map(target_map, "calibrate")  # before the run folder is made
    name = _name_of(target_map)
    spec, config, task = prepare_run(
        out,
        resume,
        backend,
        config,
        {"kind": "calibrate", "target_map": name},
    )
    if task.get("target_map", name) != name:
        raise InvalidValueError(
            f"{out} was started with the target map {task['target_map']}; resume it with that "
            f"one, not {name}"
        )
    t0 = time.time()
    result = run_session(
        out,
        spec,
        config,
        record,
        progress,
        confirm,
        lambda cal: cal.run(target_map),
        open_with=open_with,
    )
    result.dataset.save(RunFolder(out).dataset)
    RunFolder(out).summary.write_text(json.dumps(summarize(result, time.time() - t0), indent=2))
    return result


def evaluate(
    out: Path,
    model_path: Path | None = None,
    collection: CalibrationResult | None = None,
    backend: BackendSpec | str = "twin",
    config: CalibrationConfig | None = None,
    *,
    load_model: Callable[[str], tuple[Callable, dict]],
    n_random: int = 200,
    n_edge: int = 50,
    targets_seed: int = 1,
    resume: bool = False,
    record: bool | Recording = True,
    progress: Callable[[str, int, int], None] | None = None,
    aim_robot_xml: str | None = None,
    phase: str = "evaluation",
):
    """Closed-loop evaluation of a saved model (``model_path``) on new targets: ``n_random``
    random ones (a quarter per quadrant) and ``n_edge`` near the workspace edge, on the screen
    located by ``collection``. ``load_model(path)`` gives ``(model, header)``: the pixels ->
    simulator target function and the model file's header (``jaxcal.models.io.load_model``);
    a resumed run loads the model again with it. ``aim_robot_xml``: an MJCF of the robot whose
    IK aims the touches (e.g. a refinement's ``refined.xml``, the model then mapping pixels to
    its fingertip targets); the targets are drawn with the nominal robot either way, so they
    are the same as other models'. ``phase``: its name in ``record``. Returns the dataset."""
    if not callable(load_model):
        raise InvalidValueError(
            f"evaluate needs load_model(path) -> (model, header); got {load_model!r}"
        )
    out = Path(out)
    task = None
    if not resume:
        if model_path is None or collection is None:
            raise InvalidValueError("evaluate needs model_path and the collection's result")
        if not (isinstance(n_random, (int, np.integer)) and n_random >= 0 and n_random % 4 == 0):
            raise InvalidValueError(
                f"n_random must be a multiple of 4 (the random targets come a quarter per "
                f"quadrant), got {n_random!r}"
            )
        task = {
            "kind": "evaluate",
            "model": str(Path(model_path).resolve()),
            "screen": collection.screen.to_dict(),
            "n_random": int(n_random),
            "n_edge": n_edge,
            "targets_seed": targets_seed,
            "aim_robot": None if aim_robot_xml is None else str(Path(aim_robot_xml).resolve()),
        }
    spec, config, task = prepare_run(
        out,
        resume,
        backend,
        config,
        task,
    )
    model, header = load_model(task["model"])
    desc = spec_robot(spec)
    if header.get("robot_name") not in (None, desc.name):
        raise InvalidValueError(
            f"{task['model']}: trained on touches of the robot {header['robot_name']!r}, this "
            f"run's is {desc.name!r}; train the model on this robot's touches"
        )
    robot = file_sha256(desc.model_path)
    if header.get("robot_mjcf_sha256") not in (None, robot):
        raise InvalidValueError(
            f"{task['model']}: trained on touches of another robot model (MJCF sha256 "
            f"{header['robot_mjcf_sha256'][:12]}...), this run's is {desc.model_path.name} "
            f"({robot[:12]}...); train the model on this robot's touches"
        )
    frame = ScreenFrame.from_dict(task["screen"])
    aim_robot = None
    if task.get("aim_robot"):
        xml = Path(task["aim_robot"])  # its missing meshes stood in for, as the arm's
        aim = RobotModel.from_mj_model(
            compile_spec(load_spec(xml, warn=False), xml), desc.joint_names, source=xml
        )
        aim_robot = dataclasses.replace(aim, description=desc)  # its tool and servos: the arm's

    def work(cal: Calibration):
        cal.frame = frame
        ws = cal.workspace(frame, config.hover_m)
        area = T.testing_area(ws, frame, config.margin_px)
        rng = np.random.default_rng(task["targets_seed"])
        sets = T.random_targets(area, task["n_random"] // 4, rng)
        if task["n_edge"]:
            sets.append(("edge", T.edge_targets(area, task["n_edge"], rng)))
        if cal.rec:
            cal.rec.screen(frame, np.zeros((0, 2)), np.zeros((0, 3)))  # no reference touches
            cal.rec.workspace(ws, frame)
            cal.rec.targets(sets, frame)
        records = cal.touch_all(model, sets)
        meta = dict(
            cal.meta,
            screen=frame.to_dict(),
            model=header,
            config=config.to_dict(),
            workspace_polygon_px=ws.polygon_px.tolist(),
            quadrant_split_xy=area.split_xy.tolist(),
        )
        if aim_robot is not None:
            meta["aim_robot_sha256"] = file_sha256(task["aim_robot"])
        return CalibrationDataset.from_records(meta, records)

    ds = run_session(out, spec, config, record, progress, None, work, aim_robot, phase=phase)
    ds.save(RunFolder(out).dataset)
    return ds


def collect_spread(
    out: Path,
    backend: BackendSpec | str = "twin",
    config: CalibrationConfig | None = None,
    *,
    n_touches: int = 40,
    resume: bool = False,
    record: bool | Recording = True,
    progress: Callable[[str, int, int], None] | None = None,
    confirm: Callable[[str], None] | None = None,
):
    """The touches a refinement needs, and no more: step 2 (the reference points locate the
    screen), then ``n_touches`` targets spread over the reachable screen
    (:func:`jaxcal.calib.targets.spread_targets`), each aimed at the located plane pressed
    ``config.press_m`` in (no height grid: the refinement finds the surface itself). Journaled
    and resumable like :func:`calibrate`; returns the dataset (also ``out/dataset.parquet``)."""
    out = Path(out)
    if int(n_touches) < 1:
        raise InvalidValueError(f"n_touches must be >= 1, got {n_touches}")
    spec, config, task = prepare_run(
        out,
        resume,
        backend,
        config,
        {"kind": "collect_spread", "n_touches": int(n_touches)},
    )

    def work(cal: Calibration):
        frame = cal.frame = cal.locate()
        ws = cal.workspace(frame, config.hover_m)
        px = T.spread_targets(ws, frame, task["n_touches"], config.margin_px)
        sets = [("spread", px)]
        if cal.rec:
            cal.rec.workspace(ws, frame)
            cal.rec.targets(sets, frame)
        press = np.array([0.0, 0.0, config.press_m])
        records = cal.touch_all(lambda p: frame.to_sim(p) - press, sets)
        meta = dict(
            cal.meta,
            screen=frame.to_dict(),
            config=config.to_dict(),
            workspace_polygon_px=ws.polygon_px.tolist(),
            reference_touches=len(cal.reference_pixels()),
        )
        return CalibrationDataset.from_records(meta, records)

    ds = run_session(out, spec, config, record, progress, confirm, work)
    ds.save(RunFolder(out).dataset)
    return ds


def summarize(result: CalibrationResult, wall_s: float) -> dict:
    """The run's headline figures: touch error of the collection's target map (M1 in the
    paper, hence ``m1_error_mm``) in the located screen's metric."""
    ds, frame = result.dataset, result.screen
    hit = ds.touched
    err = np.linalg.norm(frame.to_sim(ds.c_r[hit]) - frame.to_sim(ds.target_px[hit]), axis=1) * 1e3
    return {
        "n_touches": int(len(ds)),
        "hits": int(hit.sum()),
        "misses": int((ds.status == "miss").sum()),
        "timeouts": int((ds.status == "timeout").sum()),
        "check_touches": len(ds.meta.get("checks", [])),  # not in the dataset: journal "check"
        # faults met on the way (see Calibration.touch_one) and targets out of reach
        **{k: len(ds.meta.get(k, [])) for k in ("ghosts", "repressed", "unreachable")},
        "height_misses": result.height_misses,
        "m1_error_mm": {
            "mean": float(err.mean()) if len(err) else None,
            "median": float(np.median(err)) if len(err) else None,
            "max": float(err.max()) if len(err) else None,
        },
        "screen_residual_mm": np.asarray(frame.residual_mm).tolist(),
        "screen_pitch_mm": frame.pitch_mm.tolist(),
        "wall_s": wall_s,
    }
