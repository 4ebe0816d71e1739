"""The measurement model of a touch: fingertip FK of the read-back joints, through the screen's
pose and pixel pitch, into pixels; and the residuals a refinement minimises.

A touch row gives the read-back joints ``q`` (n,) [rad] and, if the screen reported a touch, its
pixel. With parameters ``theta`` (a dict of the groups in :mod:`jaxcal.refine.groups`):

- the fingertip (the finger pad's centre) is ``FK(gain * q + offset)`` with the link and
  fingertip offsets;
- the screen is a plane through the pixel origin ``o`` with pixel axes ``R[:, 0]``, ``R[:, 1]``
  (``R`` the guess's pixel frame turned by ``screen_rotation``) and pitches ``sx``, ``sy``:
  pixel ``(a, b)`` sits at ``o + R @ [sx * a + skew * sy * b, sy * b, 0]``;
- a touched row's residuals are the touch error on the glass [mm] (predicted minus measured pixel,
  times the pitch) and the pad's distance from resting on the glass (its centre one pad radius
  above the surface) [mm] times ``plane_weight``; a missed row's is how far the pad reached
  *below* the surface [mm] (one-sided: zero while it stayed above), and it has no pixel.

Everything is pure JAX, float64, jit- and vmap-able; the static parts (robot, FK path, screen
guess) live on :class:`TouchModel`.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxcal.errors import InvalidValueError, ShapeError, check_choice
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.kinematics import ForwardKinematics
from jaxcal.kinematics.params import KinematicParams
from jaxcal.refine.groups import DEFAULT_GROUPS, GROUPS, Prior, check_groups
from jaxcal.robot.model import tool_pad, tool_site


class TouchData(eqx.Module):
    """The arrays a fit consumes: ``q`` (m, n) read-back joints [rad], ``px`` (m, 2) touch
    pixels (0 where missed), ``touched`` (m,) 1.0 / 0.0, ``weight`` (m,) row weights (1: a row;
    0: padding; k: a row drawn k times by a bootstrap resample), ``q_goal`` (m, n) the joint
    goals [rad] (the read-backs where unknown) and ``tau`` (m, n) the gravity torque on each
    joint at the read-back pose [N m] (NaN unless built with the robot)."""

    q: jax.Array
    px: jax.Array
    touched: jax.Array
    weight: jax.Array
    q_goal: jax.Array
    tau: jax.Array

    @classmethod
    def from_arrays(cls, q, px, weight=None, q_goal=None, robot=None) -> TouchData:
        """From read-backs ``q`` (m, n) and touch pixels ``px`` (m, 2), NaN for a miss;
        optionally the goals ``q_goal`` (m, n); with ``robot``, the gravity torques."""
        q = np.asarray(q, float)
        px = np.asarray(px, float)
        if q.ndim != 2 or px.shape != (len(q), 2):
            raise ShapeError(f"TouchData needs q (m, n) and px (m, 2); got {q.shape}, {px.shape}")
        if not np.all(np.isfinite(q)):
            bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
            raise InvalidValueError(f"rows {bad.tolist()} have no read-back joints (NaN)")
        goal = q if q_goal is None else np.asarray(q_goal, float)
        if goal.shape != q.shape:
            raise ShapeError(f"q_goal has shape {goal.shape}, the read-backs {q.shape}")
        goal = np.where(np.isfinite(goal), goal, q)
        touched = np.all(np.isfinite(px), axis=1)
        w = np.ones(len(q)) if weight is None else np.asarray(weight, float)
        tau = np.full(q.shape, np.nan) if robot is None else gravity_torques(robot, q)
        return cls(
            q=jnp.asarray(q),
            px=jnp.asarray(np.where(touched[:, None], px, 0.0)),
            touched=jnp.asarray(touched, float),
            weight=jnp.asarray(w),
            q_goal=jnp.asarray(goal),
            tau=jnp.asarray(tau),
        )

    @property
    def n_rows(self) -> int:
        return int(self.q.shape[-2])

    def replace(self, **fields) -> TouchData:
        """A copy with some fields replaced (e.g. the vmap axes of a batch)."""
        return dataclasses.replace(self, **fields)

    def with_weight(self, weight) -> TouchData:
        """The same rows with other row weights (..., m), e.g. a batch of resamples."""
        return eqx.tree_at(lambda d: d.weight, self, jnp.asarray(weight, jnp.float64))


def gravity_torques(robot, q) -> np.ndarray:
    """The gravity torque [N m] on each of ``robot``'s joints at each pose of ``q`` (m, n), the
    other joints at their reference pose: minus MuJoCo's bias force at rest (host, MuJoCo)."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    dof = m.jnt_dofadr[robot.joint_ids]
    out = np.empty(np.shape(q))
    for i, row in enumerate(np.asarray(q, float)):
        d.qpos[:] = m.qpos0
        d.qpos[robot.qpos_adr] = row
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        out[i] = -d.qfrc_bias[dof]
    return out


def _rotation(w):
    """Rotation matrix of a rotation vector (3,), smooth at zero (Rodrigues)."""
    t2 = jnp.sum(w * w)
    small = t2 < 1e-16
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / t2s)
    K = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return jnp.eye(3) + a * K + b * (K @ K)


@dataclasses.dataclass(frozen=True)
class ResidualSettings:
    """How rows become residuals. ``noise_mm``: the touch noise the residuals are divided by
    (so that prior terms, in prior standard deviations, weigh against them correctly);
    ``plane_weight``: the weight of the resting-on-the-glass term against the touch error;
    ``robust``: ``'none'``, ``'huber'`` or ``'cauchy'`` on each row's touch error, with its
    scale ``robust_mm``; ``goal_press_mm`` (0: off): a one-sided term that makes every touched
    row's *goal* press the pad at least this far into the glass (servos stop short of a goal,
    so a goal that only reached the surface would have missed)."""

    noise_mm: float = 1.0
    plane_weight: float = 0.2
    robust: str = "none"
    robust_mm: float = 3.0
    goal_press_mm: float = 0.0

    @property
    def rows_per_touch(self) -> int:
        """Data residuals per row: two on the glass, the plane term, and the goal-press term if
        ``goal_press_mm`` > 0."""
        return 4 if self.goal_press_mm > 0 else 3

    def __post_init__(self):
        check_choice("robust loss", self.robust, ("none", "huber", "cauchy"))
        for name in ("noise_mm", "robust_mm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidValueError(f"{name} must be > 0, got {v}")
        for name in ("plane_weight", "goal_press_mm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidValueError(f"{name} must be >= 0, got {v}")


class TouchModel:
    """The touch measurement model for ``robot`` (fingertip site ``frame``) and a screen guess.

    Args:
        robot: the simulator's robot model (``jaxcal.load_robot(NAME).model()``).
        screen_guess: where the screen is believed to be (a located screen, or the scene's).
        groups: the parameter groups to fit (see :mod:`jaxcal.refine.groups`); others stay at
            their prior mean.
        bodies: the bodies whose origins ``body_offset`` moves (default: the robot
            description's prior bodies; a model without a description: none).
        method: the FK path, ``'chain'`` (default) or ``'mjx'``.
        frame: the touching site (default: the description's tool site, else ``fingertip``).
        pad_radius_m: the pad's radius; default: the size of the description's pad geom (a
            model without a description: ``right_index_pad``) if the model has it, else 0
            (the site on the glass).
    """

    def __init__(
        self,
        robot,
        screen_guess: ScreenFrame,
        groups=None,
        bodies=None,
        method: str = "chain",
        frame: str | None = None,
        pad_radius_m: float | None = None,
        settings: ResidualSettings | None = None,
    ):
        desc = robot.description
        if bodies is None:  # the description's prior bodies (a bare model: none)
            bodies = () if desc is None else desc.prior_bodies
        frame = tool_site(robot) if frame is None else frame
        self.robot = robot
        self.groups = check_groups(DEFAULT_GROUPS if groups is None else groups)
        self.fk = ForwardKinematics(robot, frame, method=method)
        self.frame, self.method = frame, method
        self.settings = settings or ResidualSettings()
        m = robot.mj_model
        self.bodies = tuple(bodies)
        self.body_ids = np.array([m.body(b).id for b in self.bodies], dtype=int)
        kind, self.tip_id = robot.frame_id(frame)
        if kind != "site" and "fingertip" in self.groups:
            raise InvalidValueError(f"the fingertip group needs a site frame, {frame} is a {kind}")
        if pad_radius_m is None:
            pad_name = tool_pad(robot) or "right_index_pad"
            pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, pad_name)
            pad_radius_m = float(m.geom_size[pad][0]) if pad >= 0 else 0.0
        self.pad_radius_m = float(pad_radius_m)
        # the screen guess as a rigid pixel frame: R0 columns px_x, px_y, their normal
        u, v = np.asarray(screen_guess.u, float), np.asarray(screen_guess.v, float)
        ex = u / np.linalg.norm(u)
        ey = v - (v @ ex) * ex
        ey /= np.linalg.norm(ey)
        self.R0 = np.stack([ex, ey, np.cross(ex, ey)], axis=1)
        self.origin0 = np.asarray(screen_guess.origin, float)
        self.pitch0 = np.array([np.linalg.norm(u), np.linalg.norm(v)])
        # the side of the glass the robot is on: the guess's upward normal
        self.up_sign = float(np.sign(self.R0[:, 2] @ screen_guess.normal))
        self.resolution_px = tuple(screen_guess.resolution_px)
        self.joint_names = tuple(robot.joint_names)
        self.shapes = {
            "joint_offset": (robot.n_joints,),
            "joint_gain_error": (robot.n_joints,),
            "body_offset": (len(self.bodies), 3),
            "fingertip": (3,),
            "screen_position": (3,),
            "screen_rotation": (3,),
            "pixel_pitch": (2,),
            "skew": (1,),
            "servo_blend": (robot.n_joints,),
            "gravity_compliance": (robot.n_joints,),
        }

    def structure_key(self) -> tuple:
        """Everything of this model that a compiled function of it holds as a constant, but the
        robot (hashable; equal keys on one robot: the same program)."""
        return (
            self.groups,
            self.bodies,
            self.frame,
            self.method,
            self.pad_radius_m,
            self.resolution_px,
            self.R0.tobytes(),
            self.origin0.tobytes(),
            self.pitch0.tobytes(),
            self.up_sign,
        )

    # -- parameters -------------------------------------------------------------------------------
    def flatten(self, theta: dict) -> jax.Array:
        """The fitted groups of ``theta`` as one vector, in the model's group order (the order
        of :func:`jaxcal.refine.groups.parameter_names`)."""
        return ravel_pytree([jnp.asarray(theta[g]) for g in self.groups])[0]

    def unflatten(self, x) -> dict:
        """The inverse of :meth:`flatten`: a dict of the fitted groups (in ``x``'s dtype)."""
        like = [jnp.zeros(self.shapes[g], x.dtype) for g in self.groups]
        return dict(zip(self.groups, ravel_pytree(like)[1](x), strict=True))

    def check_priors(self, priors: dict[str, Prior]) -> None:
        for g in GROUPS:
            if g not in priors:
                raise InvalidValueError(f"no prior for group {g!r}; priors name {sorted(priors)}")
            if priors[g].mean.shape != self.shapes[g]:
                raise ShapeError(
                    f"prior of {g} has shape {priors[g].mean.shape}, the model's is "
                    f"{self.shapes[g]}"
                )

    def kinematic_params(self, theta: dict) -> KinematicParams:
        p0 = self.fk.nominal_params(jnp.float64)
        return p0.replace(
            q_offset=theta["joint_offset"],
            q_gain=1.0 + theta["joint_gain_error"],
            body_pos_delta=p0.body_pos_delta.at[self.body_ids].set(theta["body_offset"]),
            site_pos_delta=p0.site_pos_delta.at[self.tip_id].set(theta["fingertip"]),
        )

    def screen(self, theta: dict):
        """(origin (3,), R (3, 3), pitch (2,) [m/px], skew [rad]) of the screen under ``theta``."""
        R = jnp.asarray(self.R0) @ _rotation(theta["screen_rotation"])
        origin = jnp.asarray(self.origin0) + theta["screen_position"]
        pitch = jnp.asarray(self.pitch0) * (1.0 + theta["pixel_pitch"])
        return origin, R, pitch, theta["skew"][0]

    def screen_frame(self, theta: dict) -> ScreenFrame:
        """The fitted screen as a :class:`ScreenFrame` (host arrays)."""
        o, R, pitch, skew = (np.asarray(a, float) for a in self.screen(theta))
        u = R[:, 0] * pitch[0]
        v = R[:, 1] * pitch[1] + R[:, 0] * skew * pitch[1]
        return ScreenFrame(o, u, v, self.resolution_px)

    # -- predictions ------------------------------------------------------------------------------
    def joint_angles(self, theta: dict, data: TouchData):
        """The angles (m, n) the kinematics sees for ``data``'s rows before gain and offset: the
        read-backs moved ``servo_blend`` of the way to the goals, plus the gravity deflection."""
        q = data.q
        if "servo_blend" in self.groups:
            q = q + theta["servo_blend"] * (data.q_goal - data.q)
        if "gravity_compliance" in self.groups:
            q = q + theta["gravity_compliance"] * data.tau
        return q

    def fingertip(self, theta: dict, q):
        """Fingertip positions (m, 3) [m] of joints ``q`` (m, n) under ``theta``."""
        return self.fk.position(q, self.kinematic_params(theta))

    def predict(self, theta: dict, q):
        """(pixels (m, 2) where the fingertip of joints ``q`` (m, n) projects on the screen,
        height (m,) [m] of the pad's centre above the glass)."""
        p = self.fingertip(theta, q)
        o, R, pitch, skew = self.screen(theta)
        local = (p - o) @ R
        b = local[:, 1] / pitch[1]
        a = (local[:, 0] - skew * local[:, 1]) / pitch[0]
        return jnp.stack([a, b], axis=1), self.up_sign * local[:, 2]

    def row_residuals(self, theta: dict, data: TouchData):
        """Per row: (touch error on the glass (m, 2) [mm], plane term (m,) [mm]), unweighted
        and before the robust loss; a missed row's touch error is zero."""
        px, height = self.predict(theta, self.joint_angles(theta, data))
        _, _, pitch, _ = self.screen(theta)
        hit = data.touched
        glass = (px - data.px) * pitch * 1e3 * hit[:, None]
        rest = (height - self.pad_radius_m) * 1e3
        plane = jnp.where(hit > 0, self.settings.plane_weight * rest, jnp.minimum(rest, 0.0))
        return glass, plane

    def goal_press(self, theta: dict, data: TouchData):
        """Per row [mm]: how much less than ``goal_press_mm`` the goal's pad reaches into the
        glass (zero once it reaches that far, and for missed rows)."""
        _, height = self.predict(theta, data.q_goal)
        short = (height - self.pad_radius_m) * 1e3 + self.settings.goal_press_mm
        return jnp.maximum(short, 0.0) * data.touched

    def residuals(self, free: dict, data: TouchData, priors: dict, fixed: dict):
        """The stacked residual vector of a fit (in units of the touch noise and of prior
        standard deviations): ``free`` holds the fitted groups, ``fixed`` the others; ``priors``
        the prior arrays and the touch noise ``priors['noise_mm']`` (a value, not part of the
        compiled function: refits at another noise reuse it)."""
        theta = {**fixed, **free}
        glass, plane = self.row_residuals(theta, data)
        s = self.settings
        noise = priors["noise_mm"]
        sw = jnp.sqrt(data.weight)
        glass = glass / noise
        k = s.robust_mm / noise
        glass = glass * robust_scale(jnp.linalg.norm(glass, axis=1), s.robust, k)[:, None]
        parts = [(glass * sw[:, None]).ravel(), plane / noise * sw]
        if s.goal_press_mm > 0:
            parts.append(self.goal_press(theta, data) / noise * sw)
        parts += [((free[g] - priors[g]["mean"]) / priors[g]["sd"]).ravel() for g in self.groups]
        return jnp.concatenate(parts)


def robust_scale(e, kind: str, k: float):
    """The factor that turns a residual of norm ``e`` (in noise units) into one whose square is
    the robust loss: 1 for ``'none'``; Huber: ``e^2`` inside ``k``, ``2 k e - k^2`` outside;
    Cauchy: ``k^2 log(1 + e^2 / k^2)``. Smooth at zero."""
    if kind == "none":
        return jnp.ones_like(e)
    e2 = e * e
    safe = jnp.where(e2 > 1e-30, e2, 1.0)
    if kind == "huber":
        rho = jnp.where(e <= k, e2, 2 * k * e - k * k)
    else:
        rho = k * k * jnp.log1p(e2 / (k * k))
    return jnp.where(e2 > 1e-30, jnp.sqrt(rho / safe), 1.0)


def prior_arrays(priors: dict[str, Prior], noise_mm: float) -> dict:
    """The priors as a pytree of float64 arrays (``mean``, ``sd`` per group) and the touch
    noise ``noise_mm`` [mm], for the jitted fit."""
    out = {
        g: {"mean": jnp.asarray(p.mean, jnp.float64), "sd": jnp.asarray(p.sd, jnp.float64)}
        for g, p in priors.items()
    }
    out["noise_mm"] = jnp.asarray(noise_mm, jnp.float64)
    return out
