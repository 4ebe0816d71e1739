"""Forward kinematics through MuJoCo MJX (``mjx.kinematics``): the reference implementation.

Slower than the chain on the CPU, but it is MuJoCo's own code and works for any model (free and
ball joints included). Geometric parameters enter through the MJX model's ``body_pos`` and
``site_pos`` arrays, so gradients with respect to them are MJX's own.
"""

from __future__ import annotations

import contextlib
import io

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcal.kinematics.params import KinematicParams
from jaxcal.robot.model import RobotModel


def import_mjx():
    """``mujoco.mjx``, imported with its stdout chatter (a missing optional 'warp') silenced."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


class MjxKinematics:
    """MJX forward kinematics of a :class:`RobotModel` (host object closing over an MJX model)."""

    def __init__(self, robot: RobotModel, dtype=None):
        mjx = import_mjx()
        self._mjx = mjx
        self.robot = robot
        dtype = dtype or jnp.zeros(()).dtype
        model = mjx.put_model(robot.mj_model)
        if dtype == jnp.float64:
            # put_model keeps MuJoCo's float64 arrays only where x64 is on; cast to be explicit.
            model = _cast_floats(model, dtype)
        self.model = model
        self.dtype = dtype
        self._qpos0 = jnp.asarray(robot.mj_model.qpos0, dtype)
        self._adr = jnp.asarray(robot.qpos_adr)

    def _data(self, q: Float[Array, " n"], params: KinematicParams | None):
        model = self.model
        qj = q if params is None else params.joint_angles(q)
        if params is not None:
            model = model.replace(
                # The world body (0) has no parent frame: its delta is ignored, as in the chain.
                body_pos=model.body_pos + params.body_pos_delta.at[0].set(0.0),
                site_pos=model.site_pos + params.site_pos_delta[: model.site_pos.shape[0]],
            )
        qpos = self._qpos0.astype(q.dtype).at[self._adr].set(qj)
        data = self._mjx.make_data(model).replace(qpos=qpos)
        return self._mjx.kinematics(model, data)

    def site_pose(self, q, site_id: int, params: KinematicParams | None = None):
        """World pose of site ``site_id``: ``(p [m] (3,), R (3, 3))``."""
        d = self._data(q, params)
        return d.site_xpos[site_id], d.site_xmat[site_id].reshape(3, 3)

    def body_pose(self, q, body_id: int, params: KinematicParams | None = None):
        """World pose of body ``body_id``: ``(p [m] (3,), R (3, 3))``."""
        d = self._data(q, params)
        return d.xpos[body_id], d.xmat[body_id].reshape(3, 3)


def _cast_floats(model, dtype):
    import jax

    def cast(x):
        if isinstance(x, (jnp.ndarray, np.ndarray)) and np.issubdtype(x.dtype, np.floating):
            return jnp.asarray(x, dtype)
        return x

    return jax.tree_util.tree_map(cast, model)
