"""Synthetic touches for the refinement's tests: a plausible true robot and screen (or one drawn
from the refinement's priors), and the touches they make (IK on the true kinematics, the true
screen's pixels)."""

import jax.numpy as jnp
import numpy as np

from jaxcal.kinematics import IKSolver
from jaxcal.refine import Refinement, TouchData, TouchModel
from jaxcal.refine.groups import GROUPS

DEG = np.pi / 180

#: one IK solver per forward kinematics (built and compiled once, whatever the truth)
_IK: dict[int, tuple] = {}


def truth_theta(model: TouchModel, seed: int = 0) -> dict:
    """A plausible robot and screen: offsets of about 1 deg, a fingertip 2 mm off, the screen
    5 mm and 1 deg away from the guess, its pitch 0.4 % off."""
    rng = np.random.default_rng(seed)
    th = {g: np.zeros(model.shapes[g]) for g in GROUPS}
    th["joint_offset"] = rng.normal(0, 1.0, model.shapes["joint_offset"]) * DEG
    th["fingertip"] = rng.normal(0, 0.002, 3)
    th["screen_position"] = rng.normal(0, 0.005, 3)
    th["screen_rotation"] = rng.normal(0, 1.0, 3) * DEG
    th["pixel_pitch"] = rng.normal(0, 0.004, 2)
    return {g: jnp.asarray(v) for g, v in th.items()}


def prior_theta(ref: Refinement, seed: int) -> dict:
    """A robot and screen drawn from ``ref``'s priors: each fitted group mean + sd * N(0, 1),
    the other groups at their prior mean (where the fit holds them)."""
    rng = np.random.default_rng(seed)
    th = {}
    for g in GROUPS:
        p = ref.priors[g]
        draw = p.mean + p.sd * rng.standard_normal(p.sd.shape)
        th[g] = jnp.asarray(draw if g in ref.model.groups else p.mean)
    return th


def _ik(model: TouchModel) -> IKSolver:
    key = id(model.fk)
    if key not in _IK:
        _IK[key] = (model.fk, IKSolver(model.fk))  # the fk kept alive: its id stays its own
    return _IK[key][1]


def synthetic_touches(
    model: TouchModel,
    theta: dict,
    n: int,
    noise_px=0.0,
    seed: int = 1,
    height_sd_m=0.0,
    xy_box=((0.30, 0.46), (-0.20, 0.08)),
):
    """``n`` touches at well-spread points of the true glass: read-back joints that put the
    true pad on the glass (IK on the true kinematics) and the true screen's pixels there, with
    ``noise_px`` of Gaussian noise per pixel axis. ``height_sd_m`` > 0: each pad's centre
    ``N(0, height_sd_m)`` off its resting height along the glass's normal (what the residuals'
    plane term takes as its noise). The goals the servos stopped near are 0.3 deg (sd) from
    the read-backs; the true joint angle sits ``theta['servo_blend']`` of the way from the
    read-back to the goal. ``xy_box``: ((x lo, x hi), (y lo, y hi)) [m] where the points lie
    (default: NICO's right arm's reach on its screen)."""
    rng = np.random.default_rng(seed)
    frame = model.screen_frame(theta)
    (x0, x1), (y0, y1) = xy_box
    xy = np.c_[rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)]
    # points of the true glass plane with these x, y, the pad's centre one radius above
    n_up = frame.normal
    z = frame.origin[2] - ((xy - frame.origin[:2]) @ n_up[:2]) / n_up[2]
    on_glass = np.c_[xy, z]
    centre = on_glass + model.pad_radius_m * n_up
    if height_sd_m:
        centre = centre + rng.normal(0, height_sd_m, (len(xy), 1)) * n_up
    res = _ik(model).solve(centre, params=model.kinematic_params(theta))
    ok = np.asarray(res.converged)
    q = np.asarray(res.q)[ok][:n]
    px = frame.to_px(on_glass[ok][:n]) + rng.normal(0, noise_px, (len(q), 2))
    assert len(q) == n, f"only {len(q)} of {n} synthetic targets reachable"
    step = rng.normal(0, 0.3 * DEG, q.shape)  # goal - read-back: goals the servos stopped near
    blend = np.asarray(theta.get("servo_blend", 0.0))
    read = q - blend * step  # the true angle q = read + blend * (goal - read)
    return TouchData.from_arrays(read, px, q_goal=read + step, robot=model.robot)
