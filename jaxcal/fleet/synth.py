"""Synthetic fleets for the fleet benchmark and tests: many random NICOs and the touches their
kinematics make, without the physics twin.

A robot is a twin profile (:func:`jaxcal.backends.twin.profile.random_profile`); its *kinematic*
truth is what the profile changes in the arm's geometry and the screen's place: joint offsets
and gains, the link origins of every body the profile moves, the fingertip, the screen's pose
and pixel pitch (:func:`profile_theta`). Its touches are the read-back joints that put its pad
on its glass at well-spread points (IK on its own kinematics, all robots in one vmapped solve)
and the pixels there, with Gaussian noise on the pixels (``noise_mm`` on the glass, per axis)
and the joints (``readback_rad``). What the physics twin adds beyond that (servo compliance,
gear play, the press) is not modelled here: the benchmark measures the scatter the refinement
leaves on physics-twin robots and uses it as this noise (it says so in its output).

Generating data reads the profiles; the fits never see them (:mod:`jaxcal.fleet.fit` receives
touches only). Reports compare the fits with :func:`profile_theta` afterwards.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.scene import build_model
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics import IKSolver
from jaxcal.refine.groups import GROUPS
from jaxcal.refine.touch_model import TouchData, TouchModel
from jaxcal.robot.description import load_robot

#: where the synthetic touches are drawn: x, y of the glass [m] (the NICO's reach on the
#: scene's screen, as the procedure's workspace finds it)
REGION_M = ((0.30, 0.46), (-0.20, 0.08))


def true_screen_frame(profile: TwinProfile) -> ScreenFrame:
    """The pixel frame of ``profile``'s screen before any screen move, as the twin builds it
    (its MuJoCo model; for data and reports, never for calibration code)."""
    m = build_model(profile)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    site = d.site("screen_px_origin")
    R = site.xmat.reshape(3, 3)
    pitch = np.asarray(profile.get("screen", "pixel_pitch_mm"), float) * 1e-3
    w, h = (int(v) for v in profile.get("screen", "resolution_px"))
    return ScreenFrame(site.xpos.copy(), R[:, 0] * pitch[0], R[:, 1] * pitch[1], (w, h))


@functools.cache
def _site_rotation() -> np.ndarray:
    """The pixel-frame site's orientation in the screen body (the scene's, whatever the
    profile)."""
    m = build_model(TwinProfile.nominal())
    q = m.site_quat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "screen_px_origin")]
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


def screen_frame_of(profile: TwinProfile) -> ScreenFrame:
    """:func:`true_screen_frame` without building the MuJoCo model: the twin's screen body
    turned by roll, pitch, yaw (extrinsic x, y, z) about its touch surface's centre, the pixel
    origin at the active area's corner (tested equal to :func:`true_screen_frame`)."""
    g = profile.get
    R = Rotation.from_euler(
        "xyz", [g("screen", "roll_rad"), g("screen", "pitch_rad"), g("screen", "yaw_rad")]
    ).as_matrix()
    pitch = np.asarray(g("screen", "pixel_pitch_mm"), float) * 1e-3
    w, h = (int(v) for v in g("screen", "resolution_px"))
    corner = np.array([h * pitch[1] / 2, w * pitch[0] / 2, 0.0])  # body x = -px_y, y = -px_x
    origin = np.asarray(g("screen", "center_m"), float) + R @ corner
    Rs = R @ _site_rotation()
    return ScreenFrame(origin, Rs[:, 0] * pitch[0], Rs[:, 1] * pitch[1], (w, h))


#: what a profile's kinematic truth sets (the servo and gravity groups stay at zero)
TRUTH_GROUPS = tuple(g for g in GROUPS if g not in ("servo_blend", "gravity_compliance"))


def truth_model(robot, screen_guess: ScreenFrame) -> TouchModel:
    """The model that generates touches: every body a profile moves (the robot description's
    ``[twin] bodies``; a model without a description: ``nico-right``'s)."""
    bodies = (robot.description or load_robot()).twin.bodies
    return TouchModel(robot, screen_guess, groups=TRUTH_GROUPS, bodies=bodies)


def profile_theta(model: TouchModel, profile: TwinProfile) -> dict:
    """``profile``'s kinematic truth as the parameters of ``model`` (built on the fleet's
    screen guess, with ``model.bodies`` among the profile's bodies)."""
    g = profile.get
    frame = screen_frame_of(profile)
    u, v = np.asarray(frame.u), np.asarray(frame.v)
    ex = u / np.linalg.norm(u)
    ey = v - (v @ ex) * ex
    ey /= np.linalg.norm(ey)
    R = np.stack([ex, ey, np.cross(ex, ey)], axis=1)
    offsets = g("geometry", "body_offset_m")
    th = {grp: np.zeros(model.shapes[grp]) for grp in GROUPS}
    th["joint_offset"] = np.asarray(g("joints", "offset_rad"), float)
    th["joint_gain_error"] = np.asarray(g("joints", "gain"), float) - 1.0
    th["body_offset"] = np.array([offsets[b] for b in model.bodies], float)
    th["fingertip"] = np.asarray(g("geometry", "fingertip_offset_m"), float)
    th["screen_position"] = np.asarray(frame.origin, float) - model.origin0
    th["screen_rotation"] = Rotation.from_matrix(model.R0.T @ R).as_rotvec()
    th["pixel_pitch"] = np.array([np.linalg.norm(u), np.linalg.norm(v)]) / model.pitch0 - 1.0
    return {k: jnp.asarray(a, jnp.float64) for k, a in th.items()}


def fleet_touches(
    model: TouchModel,
    thetas: dict,
    n_touches: int,
    noise_mm: float,
    readback_rad: float = 0.0,
    seed: int = 0,
) -> tuple[TouchData, np.ndarray]:
    """``n_touches`` touches of every robot of ``thetas`` (stacked: a leading robot axis),
    stacked (R, n_touches, ...), and how many rows of each robot are real touches (targets
    whose IK did not converge become rows of weight 0). Draws twice as many candidate points
    as needed per robot and keeps the first that converge and land on the screen."""
    r = int(np.shape(thetas["joint_offset"])[0])
    rng = np.random.default_rng(seed)
    k = 2 * n_touches
    (x0, x1), (y0, y1) = REGION_M
    xy = np.stack([rng.uniform(x0, x1, (r, k)), rng.uniform(y0, y1, (r, k))], axis=-1)
    frames = [model.screen_frame(jax.tree.map(lambda a, i=i: a[i], thetas)) for i in range(r)]
    up = np.stack([f.normal for f in frames])  # (r, 3)
    origin = np.stack([f.origin for f in frames])
    z = (
        origin[:, None, 2]
        - np.einsum("rkj,rj->rk", xy - origin[:, None, :2], up[:, :2]) / up[:, None, 2]
    )
    on_glass = np.concatenate([xy, z[..., None]], axis=-1)  # (r, k, 3)
    centre = on_glass + model.pad_radius_m * up[:, None, :]
    ik = IKSolver(model.fk)
    params = jax.vmap(model.kinematic_params)(thetas)
    res = jax.jit(jax.vmap(lambda t, p: ik.solve(t, params=p)))(jnp.asarray(centre), params)
    q = np.asarray(res.q)
    px = np.stack([f.to_px(g) for f, g in zip(frames, on_glass, strict=True)])
    w, h = frames[0].resolution_px
    ok = np.asarray(res.converged) & np.all((px >= 0) & (px <= [w, h]), axis=-1)
    rows = np.zeros((r, n_touches), int)
    counts = np.zeros(r, int)
    for i in range(r):
        idx = np.flatnonzero(ok[i])[:n_touches]
        counts[i] = len(idx)
        rows[i, : len(idx)] = idx
    pick = np.take_along_axis
    q_t = pick(q, rows[..., None], axis=1)
    pitch_mm = np.array([np.linalg.norm(f.u) for f in frames]) * 1e3
    noise_px = rng.normal(0.0, 1.0, (r, n_touches, 2)) * (noise_mm / pitch_mm)[:, None, None]
    px_t = pick(px, rows[..., None], axis=1) + noise_px
    readback = q_t + rng.normal(0.0, readback_rad, q_t.shape)
    goal = q_t + rng.normal(0.0, np.radians(0.3), q_t.shape)  # goals the servos stopped near
    real = np.arange(n_touches)[None, :] < counts[:, None]
    data = TouchData(
        q=jnp.asarray(readback),
        px=jnp.asarray(np.where(real[..., None], px_t, 0.0)),
        touched=jnp.asarray(real, jnp.float64),
        weight=jnp.asarray(real, jnp.float64),
        q_goal=jnp.asarray(goal),
        tau=jnp.full(q_t.shape, jnp.nan),
    )
    return data, counts
