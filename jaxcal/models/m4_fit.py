"""Training M4 from a calibration dataset: refine, invert the physics, learn its residual.

1. The kinematic refinement (:func:`jaxcal.refine.noise.fit_with_noise`) on the dataset's touches
   as functions of the joint *goals* by default (M4 aims from goals: what a controller knows
   before the move), with its posterior covariance (:func:`jaxcal.refine.observe.observe`) and
   the scatter it leaves (:func:`jaxcal.refine.errormap.fit_scatter_mm`).
2. The physics' target ``C_phys(px)`` at every touch (:meth:`Physics.invert`, through the
   nominal IK the targets will be given to), and the residual ``r = C_S - C_phys`` against the
   target that produced the touch.
3. The residual network: MLP 2-32-3 (tanh), full-batch Adam with decoupled weight decay toward
   zero (Optax ``adamw``), outputs in units of the residual's rms per axis; its error ``e`` from a
   5-fold cross-validation (every fold in one vmapped, jitted run; :mod:`jaxcal.models.m4_parts`).
4. The data-driven part: an M3 on the same touches, its error from its own 5-fold
   cross-validation; the two parts' held-out errors on the touches set their mix there
   (:mod:`jaxcal.models.m4`).

Where the dataset does not record the IK its collection aimed with (the real NICO data: its
targets went to PyBullet's IK), steps 2-4 run for each of jaxcal's two jitted IK solvers and the
one of least held-out error of the whole model on the touches is kept (the refinement and the
data-driven part do not depend on it and run once).
"""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError, check_choice, require_float64
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics.reach import IK_METHODS, PRESS_M
from jaxcal.models.inputs import InputDomain
from jaxcal.models.m4 import M4, Physics
from jaxcal.models.m4_parts import ResidualConfig, data_part, fit_residual, mix_of
from jaxcal.refine.data import screen_guess_of, touches_of, usable_rows
from jaxcal.refine.errormap import fit_scatter_mm
from jaxcal.refine.groups import DEFAULT_GROUPS
from jaxcal.refine.iterations import IterationLog
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.observe import observe
from jaxcal.refine.touch_model import ResidualSettings, TouchModel
from jaxcal.robot.description import RobotDescription, load_recorded

__all__ = ["M4_GROUPS", "ResidualConfig", "fit_m4", "m4_groups"]

#: the IK solvers tried where the dataset does not say which one its targets went to (the third,
#: posture+starts, is posture inside a jitted model)
TRIED_IKS = ("posture", "starts")

#: the physics (and its compiled inversion) per model structure in this process: refits of the
#: same structure (cross-validation folds, repeated collections) reuse them
_PHYSICS: dict = {}


#: what M4's physics fits unless told otherwise: the refinement's groups, and the joints' gains
#: and the links' origins too. A calibrated robot's own errors include both, and the twin's
#: profiles draw them: with them, M4 on 40 touches of the default twin measured 3.05 mm
#: against 3.38 mm without, and 5.08 / 7.24 mm against 5.54 / 8.48 mm on two severity-2
#: profiles (seeds 12, 13), closed loop on 250 new targets.
M4_GROUPS = (*DEFAULT_GROUPS, "joint_gain_error", "body_offset")


def m4_groups(joints: str = "goal", groups=None) -> tuple[str, ...]:
    """The groups M4's refinement fits: ``groups`` (default :data:`M4_GROUPS`), without
    ``servo_blend`` when it aims from the joint goals (``joints="goal"``)."""
    groups = tuple(groups or M4_GROUPS)
    return tuple(g for g in groups if g != "servo_blend") if joints == "goal" else groups


@functools.cache
def _robot(description: RobotDescription):
    """The robot model of every M4 fit of one robot in this process: the fits of one screen
    guess on one robot share their compiled refinement (a cross-validation's folds;
    :mod:`jaxcal.refine.solve`)."""
    return description.model()


def _physics(model: TouchModel, guess: ScreenFrame, press_m: float, ik: str):
    key = (
        model.groups,
        json.dumps(guess.to_dict(), sort_keys=True),
        float(press_m),
        ik,
    )  # the residual settings (touch noise) do not change the physics
    if key not in _PHYSICS:
        physics = Physics(model, guess, press_m=press_m, ik=ik)
        _PHYSICS[key] = (physics, jax.jit(physics.invert))
    return _PHYSICS[key]


def _rows(ds: CalibrationDataset) -> np.ndarray:
    """Touched rows with a pixel and a full target (the residual's training rows)."""
    return (
        (ds.status == "touch")
        & np.all(np.isfinite(ds.c_r), axis=1)
        & np.all(np.isfinite(ds.c_s), axis=1)
    )


def fit_m4(
    ds: CalibrationDataset,
    *,
    groups=None,
    joints: str = "goal",
    seed: int = 0,
    press_m: float = PRESS_M,
    cfg: ResidualConfig | None = None,
    print_fn=None,
    curves: dict | None = None,
    progress=None,
    iterations: IterationLog | None = None,
    ik: str | None = None,
) -> tuple[M4, dict]:
    """(the M4 model, a report) from a calibration dataset with read-back joints (a jaxcal
    collection, or the real NICO 2-s runs through :func:`jaxcal.data.dataset.from_nico`).

    ``curves``: a dict filled with the residual network's loss per step (full batch: one step
    is one epoch) of the chosen weight decay's folds (``"fold 1"`` ..) and of the deployed
    network (``"all rows"``). ``progress(step, done, total)``: told of the refinement's
    iterations and the residual training. ``iterations``: an
    :class:`~jaxcal.runs.refine_job.IterationLog` that gets every refinement iteration (to record
    them). With either, the refinement's second fit is driven step by step
    (:meth:`~jaxcal.refine.solve.Refinement.iterate`, the same fit: its parameters agree with
    the one-call fit's to 1e-6, tests/refine/test_refine_job.py). ``ik``: the nominal IK the
    model's targets will be given to (:data:`~jaxcal.kinematics.reach.IK_METHODS`; default the
    one the dataset's collection aimed with; where it records none, the better of
    :data:`TRIED_IKS` on the touches, see the module docstring)."""
    require_float64("fitting m4 (its refinement)")
    cfg = cfg or ResidualConfig()
    rows = _rows(ds) & usable_rows(ds)
    if rows.sum() < 10:
        raise InvalidValueError(
            f"m4 needs >= 10 touches with pixels, targets and read-back joints; these data have "
            f"{int(rows.sum())}"
        )
    ik = ik or ds.meta.get("config", {}).get("ik")
    if ik is not None:
        check_choice("IK solver (ik)", ik, IK_METHODS)
    robot = _robot(load_recorded(ds.meta))
    guess = screen_guess_of(ds)
    groups = m4_groups(joints, groups)
    data = touches_of(ds, usable_rows(ds), robot=robot, joints=joints)
    if iterations is None and progress is not None:
        iterations = IterationLog(data, progress=progress)
    ref, fit = fit_with_noise(robot, guess, groups, data, ResidualSettings(), iterations)
    theta = {g: jnp.asarray(v) for g, v in fit.theta.items()}
    obs = observe(ref, theta, data)
    px = np.asarray(ds.c_r[rows], np.float64)
    target = np.asarray(ds.c_s[rows], float)
    tree = cKDTree(px)
    length_px = float(np.median(tree.query(px, k=2)[0][:, 1]))
    shared = {
        "theta": theta,
        "cov": jnp.asarray(obs.covariance),
        "touch_px": jnp.asarray(px),
        "length_px": jnp.asarray(length_px),
    }
    if cfg.data_model:
        dpart = data_part(px, target, seed)
        shared.update(
            data=dpart["model"],
            data_mm=jnp.asarray(dpart["cv_mm"]),
            hull_px=jnp.asarray(InputDomain.from_touches(px, (1, 1)).area_px),
        )
    tried = {}
    for k in [ik] if ik is not None else TRIED_IKS:
        physics, invert = _physics(ref.model, guess, press_m, k)
        curve = {} if curves is not None else None
        one = _aimed(physics, invert, shared, px, target, cfg, seed, progress, curve)
        if cfg.data_model:
            one[1].update(mix_of(dpart, one[2]["cv_xy"], one[2]["cv_mm"]))
        tried[k] = (*one, curve)
    score = "mixed_cv_xy_error_mm" if cfg.data_model else "residual_cv_xy_error_mm"
    chosen = min(tried, key=lambda k: tried[k][1][score])
    parts, report, res, curve = tried[chosen]
    if curves is not None:
        curves.update(curve)
    model = M4(
        **shared,
        **parts,
        mix_mm=jnp.asarray(report["mix_mm"]) if cfg.data_model else None,
    )
    report = {
        "kind": "m4",
        "n_train": int(len(px)),
        "ik": chosen,
        "ik_tried": {k: t[1][score] for k, t in tried.items()} if ik is None else None,
        "refinement": {
            "groups": list(ref.model.groups),
            "joints": joints,
            "converged": bool(fit.converged),
            "steps": int(fit.steps),
            "noise_mm": ref.model.settings.noise_mm,
            "scatter_mm": fit_scatter_mm(ref, theta, data),
            "condition_number": obs.condition_number,
        },
        **report,
        "length_px": length_px,
        "weight_decay": res["decay"],
        "residual_cv_xy_error_mm_per_decay": dict(
            zip(
                [f"{w:g}" for w in cfg.weight_decays], [x * 1e3 for x in res["scores"]], strict=True
            )
        ),
        "hyper": {**dataclasses.asdict(cfg), "activation": "tanh"},
    }
    if print_fn:
        print_fn(
            f"m4 (through the {chosen} IK): physics {report['physics_xy_error_mm']:.2f} mm on "
            f"its touches, residual cross-validated {report['residual_cv_xy_error_mm']:.2f} mm"
            + (
                f", data-driven part {report['data_cv_xy_error_mm']:.2f} mm, mixed "
                f"{report['mixed_cv_xy_error_mm']:.2f} mm"
                if cfg.data_model
                else ""
            )
        )
    return model, report


def _aimed(physics, invert, shared, px, target, cfg, seed, progress, curves):
    """(M4's IK-dependent leaves, their report, the residual's fit): the physics' targets at the
    touches through ``physics``'s nominal IK, and the residual network on what they leave."""
    theta = shared["theta"]
    P = physics.points(theta, jnp.asarray(px))
    C0, _, miss0, _ = invert(theta, P, jnp.zeros(3))
    settled = np.asarray(miss0) < 1e-4
    offset = np.median(np.asarray(C0 - P)[settled], axis=0) if settled.any() else np.zeros(3)
    C, _, miss, _ = invert(theta, P, jnp.asarray(offset))
    r = target - np.asarray(C)
    res = fit_residual(cfg, px, r, seed, progress, curves)
    parts = {
        "physics_mm": jnp.asarray(float(np.sqrt((r[:, :2] ** 2).mean())) * 1e3),
        "mlp": res["net"],
        "in_mean": jnp.asarray(res["in_mean"]),
        "in_std": jnp.asarray(res["in_std"]),
        "out_scale": jnp.asarray(res["out_scale"]),
        "offset_m": jnp.asarray(offset),
        "cv_mm": jnp.asarray(res["cv_mm"]),
        "physics": physics,
    }
    report = {
        "physics_xy_error_mm": float((np.linalg.norm(r[:, :2], axis=1) * 1e3).mean()),
        "physics_unsettled": int((np.asarray(miss) > 1e-3).sum()),
        "residual_cv_xy_error_mm": float(np.linalg.norm(res["cv_xy"], axis=1).mean() * 1e3),
        "residual_cv_mm_per_axis": res["cv_mm"],
        "offset_mm": (np.asarray(offset) * 1e3).tolist(),
    }
    return parts, report, res
