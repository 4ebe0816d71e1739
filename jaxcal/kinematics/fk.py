"""Forward kinematics of one frame, with a choice of implementation ('chain' or 'mjx').

``ForwardKinematics`` is the public entry: batched over leading axes, jit/vmap/grad-compatible,
validating shapes always and values (NaN) when the input is concrete.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError, UnsupportedModelError, check_choice
from jaxcal.kinematics.batching import (
    batch_class,
    default_float,
    host_float,
    is_concrete,
    pad_rows,
    unpad,
)
from jaxcal.kinematics.chain import Chain
from jaxcal.kinematics.mjx_fk import MjxKinematics
from jaxcal.kinematics.params import KinematicParams
from jaxcal.robot.model import RobotModel, tool_site

METHODS = ("auto", "chain", "mjx")


def host_joint_array(q, n: int, what: str = "q") -> np.ndarray:
    """A concrete ``q`` as a numpy array (..., n) of the float type JAX would give it, checked on
    the host (no device program per shape): clear errors for wrong shapes and NaN."""
    q = host_float(q)
    if q.ndim == 0 or q.shape[-1] != n:
        raise ShapeError(f"{what} must have shape (..., {n}) (one value per joint), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InvalidValueError(f"{what} contains NaN or inf: {q}")
    return q


def check_joint_array(q, n: int, what: str = "q") -> jax.Array:
    """``q`` as an array of shape (..., n); clear errors for wrong shapes and (if concrete) NaN."""
    if not isinstance(q, jax.core.Tracer):
        return jax.device_put(host_joint_array(q, n, what))
    if q.ndim == 0 or q.shape[-1] != n:
        raise ShapeError(f"{what} must have shape (..., {n}) (one value per joint), got {q.shape}")
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(default_float())
    return q


class ForwardKinematics:
    """World position (and orientation) of one site or body as a function of joint angles.

    Args:
        robot: the model and its commanded joints.
        frame: a site or body name (default: the tool's site of the robot's description, else
            ``fingertip``).
        method: ``'chain'`` (fast, hinge/slide chains), ``'mjx'`` (``mjx.kinematics``, any model),
            or ``'auto'``: the chain where the model allows it (measured faster on CPU: see
            BENCHMARKS.md), else MJX.
    """

    def __init__(self, robot: RobotModel, frame: str | None = None, method: str = "auto"):
        check_choice("FK method", method, METHODS)
        frame = tool_site(robot) if frame is None else frame
        self.robot = robot
        self.frame = frame
        self.frame_kind, self.frame_id = robot.frame_id(frame)
        self.chain: Chain | None = None
        if method in ("auto", "chain"):
            try:
                self.chain = Chain.build(robot, frame)
            except UnsupportedModelError:
                if method == "chain":
                    raise
        self.method = "chain" if self.chain is not None else "mjx"
        self._mjx = None
        self._jitted: dict = {}  # per-configuration function -> its batched, jitted form
        if self.method == "mjx":
            self._mjx_fk()  # built now, never inside a trace (its arrays must be concrete)

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    def nominal_params(self, dtype=None) -> KinematicParams:
        m = self.robot.mj_model
        return KinematicParams.nominal(self.n_joints, m.nbody, m.nsite, dtype)

    def _mjx_fk(self):
        if self._mjx is None:
            self._mjx = MjxKinematics(self.robot)
        return self._mjx

    def _pose1(self, q, params):
        if self.method == "chain":
            return self.chain.pose(q, params)
        mk = self._mjx_fk()
        if self.frame_kind == "site":
            return mk.site_pose(q, self.frame_id, params)
        return mk.body_pose(q, self.frame_id, params)

    def _mapped(self, one, q, params, outputs: int = 2):
        """The first ``outputs`` results of ``one(q_i, params)`` over the leading axes of ``q``.
        A concrete batch runs one compiled program per shape class (padded, checked and cut on
        the host); a traced one is mapped in the caller's trace."""
        n = self.n_joints
        if is_concrete(q, params):
            q = host_joint_array(q, n)
            lead, flat = q.shape[:-1], q.reshape(-1, n)
            if len(flat):
                if one not in self._jitted:
                    self._jitted[one] = jax.jit(lambda f, th: jax.vmap(lambda x: one(x, th))(f))
                out = self._jitted[one](pad_rows(flat, batch_class(len(flat))), params)
                out = out[:outputs]
                return unpad(out, len(flat), [lead + x.shape[1:] for x in out])
        q = check_joint_array(q, n)
        out = jax.vmap(lambda qi: one(qi, params))(q.reshape(-1, n))[:outputs]
        return tuple(x.reshape(q.shape[:-1] + x.shape[1:]) for x in out)

    def pose(self, q, params: KinematicParams | None = None):
        """``(p_world [m] (..., 3), R_world (..., 3, 3))`` for joint angles ``q`` (..., n) [rad]."""
        return self._mapped(self._pose1, q, params)

    def position(self, q, params: KinematicParams | None = None):
        """World position of the frame [m], shape (..., 3)."""
        return self._mapped(self._pose1, q, params, outputs=1)[0]

    def _position_and_jacobian1(self, q, params):
        """One configuration: the chain's analytic Jacobian, or jacfwd through MJX."""
        if self.method == "chain":
            return self.chain.position_and_jacobian(q, params)

        def f(x):
            return self._pose1(x, params)[0]

        return f(q), jax.jacfwd(f)(q)

    def position_and_jacobian(self, q, params: KinematicParams | None = None):
        """Position (..., 3) [m] and Jacobian d p / d q (..., 3, n) [m/rad]."""
        return self._mapped(self._position_and_jacobian1, q, params)
