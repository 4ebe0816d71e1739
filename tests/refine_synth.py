"""Synthetic touches for the refinement's tests: a plausible true robot and screen, and the
touches they make (IK on the true kinematics, the true screen's pixels)."""

import jax.numpy as jnp
import numpy as np

from jaxcal.kinematics import IKSolver
from jaxcal.refine import TouchData, TouchModel
from jaxcal.refine.params import GROUPS

DEG = np.pi / 180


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


def synthetic_touches(model: TouchModel, theta: dict, n: int, noise_px=0.0, seed: int = 1):
    """``n`` touches at well-spread points of the true glass: read-back joints that put the
    true pad on the glass (IK on the true kinematics) and the true screen's pixels there."""
    rng = np.random.default_rng(seed)
    frame = model.screen_frame(theta)
    xy = np.c_[rng.uniform(0.30, 0.46, 4 * n), rng.uniform(-0.20, 0.08, 4 * n)]
    # points of the true glass plane with these x, y, the pad's centre one radius above
    n_up = frame.normal
    z = frame.origin[2] - ((xy - frame.origin[:2]) @ n_up[:2]) / n_up[2]
    on_glass = np.c_[xy, z]
    centre = on_glass + model.pad_radius_m * n_up
    ik = IKSolver(model.fk)
    res = ik.solve(centre, params=model.kinematic_params(theta))
    ok = np.asarray(res.converged)
    q = np.asarray(res.q)[ok][:n]
    px = frame.to_px(on_glass[ok][:n]) + rng.normal(0, noise_px, (len(q), 2))
    assert len(q) == n, f"only {len(q)} of {n} synthetic targets reachable"
    goal = q + rng.normal(0, 0.3 * DEG, q.shape)  # goals the servos stopped near
    return TouchData.from_arrays(q, px, q_goal=goal, robot=model.robot)
