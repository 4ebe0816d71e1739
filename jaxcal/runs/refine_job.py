"""The refinement as a job: read a dataset, fit, report, export (what ``jaxcal refine`` runs).

:func:`run_refinement` writes into ``out``:

- ``report.json``: ``converged``, ``cost``, ``steps``, ``forward_mm`` (mean touch error on the
  glass of the fitted rows), ``noise_mm``, ``condition_number``, ``unidentifiable``, every
  parameter with its 95 % interval (``parameters``), ``outliers``, the predicted-error map's
  summary, what was exported or why not;
- ``params.json``: the parameters with intervals and the motor-offset table (ticks and NICO
  motor-config offsets); ``refined.json``: the refined model as a target map
  (:func:`jaxcal.refine.aim.load_refined`); ``refined.xml``: the calibrated MJCF (when the
  fit may be exported and has no joint gains, which MJCF kinematics cannot hold); with
  ``motor_config``, a corrected copy of that NICO motor-config JSON;
- figures (``residuals.png``, ``error_map.png``, ``spectrum.png``) and ``refine.rrd``.

The touch noise the residuals are scaled by is the fit's own: a first fit at 1 mm, then the fit
again at the per-axis rms of its touch residuals (so the priors weigh against the data as they
should, whatever the robot's repeatability).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError, require_float64
from jaxcal.recording import refine_figures as figures
from jaxcal.recording.refine_views import record_fit
from jaxcal.recording.run_recording import Recording
from jaxcal.refine.aim import save_refined
from jaxcal.refine.data import screen_guess_of, touches_of, usable_rows
from jaxcal.refine.errormap import error_map, fit_scatter_mm
from jaxcal.refine.groups import DEFAULT_GROUPS, UNITS
from jaxcal.refine.iterations import IterationLog, forward_errors_mm
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.observe import observe, outliers, plausibility
from jaxcal.refine.touch_model import ResidualSettings
from jaxcal.robot.description import expect_robot
from jaxcal.robot.servo_table import MotorConfig
from jaxcal.runs import export
from jaxcal.runs.folder import load_dataset


def run_refinement(
    data_path,
    out,
    groups=None,
    robust: str = "none",
    rows=None,
    motor_config=None,
    print_fn=print,
    record=True,
    figures: bool = True,
    joints: str = "readback",
    progress=None,
    robot=None,
) -> dict:
    """Refine from the dataset at ``data_path`` (a run folder, a .parquet dataset or the
    nico-2d-calibration folder), optionally only its ``rows``; write everything into ``out``
    and return the report (see the module docstring). ``joints``: ``'readback'`` (the touches
    as the read-back joints say) or ``'goal'`` (as the joint goals alone say: the model to aim
    with; ``servo_blend`` then means nothing and is not fitted). ``record``: True (``refine.rrd``
    in ``out``), False, or a run's :class:`~jaxcal.recording.run_recording.Recording` to log into.
    ``progress(step, done, total)``: told of every iteration (a progress display's callback).
    ``robot``: the arm the data must be of (a name or a description's path; refused, naming
    both, when the data record another; None: the one they record)."""
    require_float64("the refinement job")
    t0 = time.perf_counter()
    ds = load_dataset(data_path)
    robot = expect_robot(robot, ds.meta, f"the data {data_path}").model()
    if motor_config is not None:  # a wrong file is refused before the fit, not after it
        MotorConfig.from_json(motor_config, robot.joint_names)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    guess = screen_guess_of(ds)
    sel = usable_rows(ds)
    if rows is not None:
        sel &= _as_mask(check_rows(rows, len(ds)), len(ds))
    data = touches_of(ds, sel, robot=robot, joints=joints)
    if joints == "goal":
        groups = tuple(g for g in (groups or DEFAULT_GROUPS) if g != "servo_blend")
    print_fn(f"refining from {int(np.asarray(data.touched).sum())} touches ({data.n_rows} rows)")
    settings = ResidualSettings(robust=robust)

    history = IterationLog(data, print_fn, progress)
    ref, fit = fit_with_noise(robot, guess, groups, data, settings, history)
    model, theta, start = ref.model, fit.theta, ref.initial()
    noise = model.settings.noise_mm
    obs = observe(ref, theta, data)
    err = forward_errors_mm(model, theta, data)
    err0 = forward_errors_mm(model, start, data)
    forward_mm = float(err.mean()) if len(err) else float("nan")
    idx, out_err = outliers(ref, theta, data)
    rows_used = np.flatnonzero(sel)
    emap = error_map(ref, theta, obs.covariance, fit_scatter_mm(ref, theta, data))
    report = {
        "dataset": str(data_path),
        "rows": int(data.n_rows),
        "touches": int(np.asarray(data.touched).sum()),
        "groups": list(model.groups),
        "joints": joints,
        "robust": robust,
        "noise_mm": noise,
        "converged": bool(fit.converged),
        "steps": int(fit.steps),
        "cost": float(fit.cost),
        "forward_mm": forward_mm,
        "forward_mm_before": float(err0.mean()) if len(err0) else None,
        "forward_p95_mm": float(np.percentile(err, 95)) if len(err) else None,
        "condition_number": obs.condition_number,
        "chi2_per_dof": obs.chi2_per_dof,
        "unidentifiable": obs.unidentifiable(),
        "parameters": obs.to_dict()["parameters"],
        "plausible": plausibility(ref, theta, obs),
        "outliers": [
            {"row": int(rows_used[i]), "error_mm": float(e)}
            for i, e in zip(idx, out_err, strict=True)
        ],
        "error_map": emap.summary(),
        "exported": [],
    }
    report.update(_export(model, theta, guess, obs, report, out, motor_config, print_fn))
    if figures:
        _figures(model, start, theta, data, obs, emap, out)
    if record:
        _record(out, ref, start, theta, data, history, obs, emap, record)
    report["wall_s"] = time.perf_counter() - t0
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print_fn(
        f"refined: {report['forward_mm_before']:.2f} -> {forward_mm:.2f} mm on the glass, "
        f"converged {report['converged']}, condition number {obs.condition_number:.3g}; "
        f"{len(report['unidentifiable'])} weak direction(s); wrote {out}"
    )
    return report


def _as_mask(rows, n: int) -> np.ndarray:
    mask = np.zeros(n, bool)
    mask[rows] = True
    return mask


def _export(model, theta, guess, obs, report, out: Path, motor_config, print_fn) -> dict:
    """Write params.json, refined.xml and the motor table where the fit may be exported."""
    try:
        export.check_exportable(report["converged"], report["forward_mm"])
    except export.ExportRefused as exc:
        print_fn(f"not exported: {exc}")
        return {"export_refused": str(exc)}
    done: dict = {"exported": []}
    desc = model.robot.description
    if motor_config is None:
        config = MotorConfig.from_description(desc)
    else:
        config = MotorConfig.from_json(motor_config, desc.joint_names)
    table = export.motor_offsets(model, theta, config)
    extra = {
        "groups": list(model.groups),
        "units": {g: UNITS[g] for g in model.groups},
        "theta": {g: np.asarray(v, float).tolist() for g, v in theta.items()},
        "motor_offsets": table,
    }
    export.write_params_json(obs, out / "params.json", extra)
    save_refined(out / "refined.json", model, theta, guess)
    done["exported"] += ["params.json", "refined.json"]
    try:
        export.write_mjcf(model, theta, model.robot.source, out / "refined.xml")
        done["exported"].append("refined.xml")
    except export.ExportRefused as exc:
        print_fn(f"refined.xml not written: {exc}")
        done["mjcf_refused"] = str(exc)
    if motor_config is not None:
        export.write_motor_config(table, motor_config, out / "motor_config.json")
        done["exported"].append("motor_config.json")
    return done


def _figures(model, start, theta, data, obs, emap, out: Path) -> None:
    hit = np.asarray(data.touched) > 0
    q_before = model.joint_angles(start, data)
    q_after = model.joint_angles(theta, data)
    before, _ = model.predict(start, q_before)
    after, _ = model.predict(theta, q_after)
    measured = np.where(hit[:, None], np.asarray(data.px), np.nan)
    pitch = float(np.mean(model.screen_frame(theta).pitch_mm))
    figures.residual_figure(
        out / "residuals.png",
        measured,
        np.asarray(before),
        np.asarray(after),
        model.resolution_px,
        pitch,
    )
    figures.error_map_figure(
        out / "error_map.png",
        emap.grid_x,
        emap.grid_y,
        emap.mean_mm,
        emap.p95_mm,
        np.asarray(data.px)[hit],
        model.resolution_px,
    )
    figures.spectrum_figure(out / "spectrum.png", obs.singular_values)


def _record(out: Path, ref, start, theta, data, history, obs, emap, record) -> None:
    m = ref.model
    run = record if isinstance(record, Recording) else None
    rec = record_fit(history, out / "refine.rrd", run, obs.sd)
    try:
        frame = m.screen_frame(theta)
        rec.screen(frame.origin, frame.u, frame.v, m.resolution_px)
        hit = np.asarray(data.touched) > 0
        measured = np.asarray(data.px)[hit]
        for stage, th in (("before", start), ("after", theta)):
            q = m.joint_angles(th, data)
            px, _ = m.predict(th, q)
            px = np.asarray(px)[hit]
            glass, _ = m.row_residuals(th, data)
            err = np.linalg.norm(np.asarray(glass), axis=1)[hit]
            tips = np.asarray(m.fingertip(th, jnp.asarray(q)))[hit]
            rec.touches(stage, measured, px, err, predicted_world=tips)
        refined = export.calibrated_model(
            m, {**theta, "joint_gain_error": 0 * theta["joint_gain_error"]}, m.robot.source
        )
        rec.arms(m.robot, refined, np.asarray(data.q)[0], m.frame)
        pts = np.stack(np.meshgrid(emap.grid_x, emap.grid_y), axis=-1).reshape(-1, 2)
        rec.error_map(pts, emap.mean_mm.ravel(), emap.p95_mm.ravel())
    finally:
        rec.close()


def check_rows(rows, n: int):
    """Validate a row selection for a dataset of ``n`` rows (indices or a boolean mask)."""
    rows = np.asarray(rows)
    if rows.dtype == bool:
        if rows.shape != (n,):
            raise InvalidValueError(f"a row mask must have {n} entries, got {rows.shape}")
        return rows
    if rows.size and (rows.min() < 0 or rows.max() >= n):
        raise InvalidValueError(f"row indices must lie in [0, {n}), got {rows.min()}..{rows.max()}")
    return rows
