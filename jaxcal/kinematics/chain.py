"""Fast forward kinematics: the serial chain from the world to one frame, as 3x3 matrices.

The chain is read from the compiled MuJoCo model (body positions and orientations, joint axes,
anchors and reference angles), so it is the same kinematics as ``mj_kinematics`` / MJX, computed
with only the bodies on the path to the frame. The loop over bodies is unrolled at trace time;
3x3-matrix forms compile in about a second (per-scalar forms take 8-13 s, ../shared/hw_notes.md).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float

from jaxcal.errors import UnsupportedModelError
from jaxcal.kinematics.params import KinematicParams
from jaxcal.robot.model import RobotModel

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> rotation matrix, numpy, host side."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=float))
    return mat.reshape(3, 3)


# Rotations are carried as their three columns; products with the model's constant vectors and
# matrices are expanded term by term, skipping zero entries. Under vmap everything is then an
# elementwise op on (batch, 3) arrays that XLA fuses: about 0.5 us per configuration for FK plus
# Jacobian of NICO's arm at batch 10k on the CPU, against 1-4 us for 3x3 `@` forms (measured here).
def _cvec(cols, v) -> jax.Array:
    """R @ v for a constant (numpy) vector v; R given by its columns."""
    out = None
    for i in range(3):
        if v[i] != 0.0:
            term = cols[i] * float(v[i])
            out = term if out is None else out + term
    return jnp.zeros_like(cols[0]) if out is None else out


def _cmat(cols, M) -> tuple:
    """Columns of R @ M for a constant (numpy) 3x3 M."""
    return tuple(_cvec(cols, M[:, j]) for j in range(3))


def _tvec(cols, v) -> jax.Array:
    """R @ v for a traced vector v."""
    return cols[0] * v[0] + cols[1] * v[1] + cols[2] * v[2]


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@dataclasses.dataclass(frozen=True)
class _JointStep:
    type: int
    index: int  # position in RobotModel.joint_names, or -1 for a joint held at qpos0
    ref: float  # MuJoCo's qpos0: hinge angles are measured from it
    axis: np.ndarray
    anchor: np.ndarray
    K: np.ndarray  # skew(axis)
    K2: np.ndarray  # skew(axis) @ skew(axis)


@dataclasses.dataclass(frozen=True)
class _BodyStep:
    body_id: int
    pos: np.ndarray
    R: np.ndarray
    joints: tuple[_JointStep, ...]


@dataclasses.dataclass(frozen=True, eq=False)
class Chain:
    """The bodies from the world to ``frame`` with their joints (host-side structure).

    ``Chain`` is static: a jitted function closes over it. Evaluate it with :meth:`pose`.
    """

    frame: str
    frame_kind: str  # "site" or "body"
    steps: tuple[_BodyStep, ...]
    site_id: int
    site_pos: np.ndarray
    site_R: np.ndarray
    n_joints: int

    @classmethod
    def build(cls, robot: RobotModel, frame: str) -> Chain:
        m = robot.mj_model
        kind, idx = robot.frame_id(frame)
        body = int(m.site_bodyid[idx]) if kind == "site" else idx
        path = []
        while body != 0:
            path.append(body)
            body = int(m.body_parentid[body])
        path.reverse()
        index_of = {int(j): i for i, j in enumerate(robot.joint_ids)}
        steps = []
        for b in path:
            joints = []
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                jtype = int(m.jnt_type[j])
                if jtype not in (_HINGE, _SLIDE):
                    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
                    raise UnsupportedModelError(
                        f"joint {name!r} on the path to {frame!r} is a free or ball joint; the "
                        "kinematic chain supports hinge and slide joints (use method='mjx')"
                    )
                axis = m.jnt_axis[j].astype(float)
                joints.append(
                    _JointStep(
                        type=jtype,
                        index=index_of.get(j, -1),
                        ref=float(m.qpos0[m.jnt_qposadr[j]]),
                        axis=axis,
                        anchor=m.jnt_pos[j].astype(float),
                        K=_skew(axis),
                        K2=_skew(axis) @ _skew(axis),
                    )
                )
            steps.append(
                _BodyStep(
                    b, m.body_pos[b].astype(float), quat_to_mat(m.body_quat[b]), tuple(joints)
                )
            )
        if kind == "site":
            site_pos, site_R = m.site_pos[idx].astype(float), quat_to_mat(m.site_quat[idx])
        else:
            site_pos, site_R = np.zeros(3), np.eye(3)
        return cls(
            frame,
            kind,
            tuple(steps),
            idx if kind == "site" else -1,
            site_pos,
            site_R,
            robot.n_joints,
        )

    def _forward(self, q, params: KinematicParams | None, bodies: dict | None = None):
        """Run the chain: returns (p_world_frame, columns of R_world_frame, joint columns), where
        joint columns are (index, type, axis_world, anchor_world) of every commanded joint;
        ``bodies`` (a dict) gets each body's world pose on the way, (p, R) by body id."""
        dtype = q.dtype
        qj = q if params is None else params.joint_angles(q)
        p = jnp.zeros(3, dtype)
        eye = np.eye(3)
        cols = tuple(jnp.asarray(eye[:, j], dtype) for j in range(3))
        joints = []
        for step in self.steps:
            p = p + _cvec(cols, step.pos)
            if params is not None:
                p = p + _tvec(cols, params.body_pos_delta[step.body_id])
            cols = _cmat(cols, step.R)
            for jnt in step.joints:
                if jnt.index < 0:
                    continue  # not commanded: held at qpos0, i.e. no motion
                angle = qj[jnt.index] - jnt.ref
                axis_w = _cvec(cols, jnt.axis)
                if jnt.type == _HINGE:
                    has_anchor = bool(np.any(jnt.anchor))
                    anchor = p + _cvec(cols, jnt.anchor) if has_anchor else p
                    # Rodrigues: R @ (I + sin K + (1 - cos) K^2), K = skew(axis) constant.
                    sin, one_m_cos = jnp.sin(angle), 1.0 - jnp.cos(angle)
                    RK, RK2 = _cmat(cols, jnt.K), _cmat(cols, jnt.K2)
                    cols = tuple(cols[k] + sin * RK[k] + one_m_cos * RK2[k] for k in range(3))
                    if has_anchor:
                        p = anchor - _cvec(cols, jnt.anchor)
                    joints.append((jnt.index, _HINGE, axis_w, anchor))
                else:
                    p = p + axis_w * angle
                    joints.append((jnt.index, _SLIDE, axis_w, None))
            if bodies is not None:
                bodies[step.body_id] = (p, jnp.stack(cols, axis=-1))
        p = p + _cvec(cols, self.site_pos)
        if params is not None and self.site_id >= 0:
            p = p + _tvec(cols, params.site_pos_delta[self.site_id])
        cols = _cmat(cols, self.site_R)
        return p, cols, joints

    def pose(
        self, q: Float[Array, " n"], params: KinematicParams | None = None
    ) -> tuple[Float[Array, 3], Float[Array, "3 3"]]:
        """World pose of the frame for one joint vector.

        Args:
            q: commanded joint angles [rad] (slide joints [m]), shape (n_joints,).
            params: geometric deviations; ``None`` is the nominal model.

        Returns:
            ``(p_world_frame [m], R_world_frame)`` of shapes (3,) and (3, 3).
        """
        p, cols, _ = self._forward(q, params)
        return p, jnp.stack(cols, axis=-1)

    def body_poses(self, q: Float[Array, " n"], params: KinematicParams | None = None) -> dict:
        """The world pose ``(p, R)`` of every body on the path, by body id, and the frame's
        under the key ``"frame"``, from one pass."""
        bodies: dict = {}
        p, cols, _ = self._forward(q, params, bodies)
        bodies["frame"] = (p, jnp.stack(cols, axis=-1))
        return bodies

    def position(self, q: Float[Array, " n"], params: KinematicParams | None = None):
        """World position of the frame [m], shape (3,)."""
        return self._forward(q, params)[0]

    def position_and_jacobian(self, q: Float[Array, " n"], params: KinematicParams | None = None):
        """Position [m], shape (3,), and its Jacobian d p / d q, shape (3, n_joints), in one pass.

        Geometric Jacobian from the same recursion: column i = gain_i * (axis_i x (p - anchor_i))
        for hinges, gain_i * axis_i for slides (world coordinates)."""
        p, _, joints = self._forward(q, params)
        gain = None if params is None else params.q_gain
        columns = [jnp.zeros(3, q.dtype)] * self.n_joints
        for index, jtype, axis_w, anchor in joints:
            col = jnp.cross(axis_w, p - anchor) if jtype == _HINGE else axis_w
            if gain is not None:
                col = gain[index] * col
            columns[index] = columns[index] + col
        return p, jnp.stack(columns, axis=-1)
