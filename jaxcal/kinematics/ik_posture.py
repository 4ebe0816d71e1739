"""Position IK whose posture is a continuous function of the target: task-priority
Gauss-Newton from one fixed rest posture (:class:`PostureIK`).

The primary task is the tool's position. The arm's remaining freedom (an arm of six joints
reaching a point has three) goes to a secondary least-squares task, solved in the primary's
null space (the task-priority scheme of Nakamura, Hanafusa & Yoshikawa 1987; Siciliano &
Slotine 1991):

- the posture: the joints toward ``rest_q`` (1 per rad);
- the tool's orientation toward the rest posture's (``orientation_weight`` per rad); a pointing
  tool's axis toward straight down instead;
- the hand's clearance: the lowest point of each ``clearance_geoms`` stays ``clearance_margin_m``
  above the lowest point of the ``pad_geom`` (a hinge, ``clearance_weight_per_m`` per m short);
- a pointing tool's tilt from straight down stays ``tilt_margin_deg`` within its limit (a
  hinge, ``tilt_weight`` per unit of the cosine).

Every target starts from the same posture and runs the same fixed number of iterations, so the
solution is the minimiser of one smooth objective on the self-motion manifold, reached from one
start: it moves smoothly with the target where that minimiser does, instead of jumping where a
start table's nearest sample or a retry changes. The last ``polish_iters`` iterations drop the
secondary task and only close the position error. The caller may give other starts
(``q_start``), e.g. another solver's solution where this one did not reach.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.kinematics.batching import batch_class, pad_rows
from jaxcal.kinematics.chain import quat_to_mat
from jaxcal.kinematics.fk import ForwardKinematics
from jaxcal.kinematics.ik_implicit import inv3_spd

#: the smallest padded batch above one row: a compilation costs seconds, running 256 targets
#: milliseconds, and the procedure's batches (a few to 250 targets) then share one program
MIN_BATCH = 256


@dataclasses.dataclass(frozen=True)
class PostureOptions:
    """Settings of :class:`PostureIK`.

    Attributes:
        iters: Gauss-Newton iterations per target (all targets run all of them).
        polish_iters: of those, the last ones close the position error alone.
        gain: share of the secondary task's Gauss-Newton step taken per iteration.
        orientation_weight: weight of the tool's rotation away from the rest posture's, per rad
            (the posture's is 1 per rad of each joint).
        clearance_weight_per_m: weight of the hand's clearance shortfall, per m.
        clearance_margin_m: how far above the required clearance the hand is aimed [m].
        tilt_weight: weight of a pointing tool's tilt beyond its limit less
            ``tilt_margin_deg``, per unit of the cosine.
        tilt_margin_deg: how far inside its tilt limit a pointing tool is aimed [deg].
        max_step_rad: the largest joint step of one iteration [rad].
        ramp_iters: continuation: over these first iterations the goal moves in a straight line
            from where the start puts the tool to the target (0: the target from the first).
    """

    iters: int = 32
    polish_iters: int = 8
    gain: float = 0.5
    orientation_weight: float = 1.0
    clearance_weight_per_m: float = 50.0
    clearance_margin_m: float = 0.004
    tilt_weight: float = 10.0
    tilt_margin_deg: float = 5.0
    max_step_rad: float = 0.3
    ramp_iters: int = 12

    def __post_init__(self):
        if not 0 <= self.polish_iters < self.iters:
            raise InvalidValueError(
                f"PostureOptions: polish_iters must be in [0, iters), got {self.polish_iters} "
                f"of {self.iters}"
            )
        if not 0 < self.gain <= 1:
            raise InvalidValueError(f"PostureOptions.gain must be in (0, 1], got {self.gain}")
        names = ("orientation_weight", "clearance_weight_per_m", "clearance_margin_m")
        for name in (*names, "tilt_weight", "tilt_margin_deg"):
            if getattr(self, name) < 0:
                raise InvalidValueError(
                    f"PostureOptions.{name} must be >= 0, got {getattr(self, name)}"
                )
        if not self.max_step_rad > 0:
            raise InvalidValueError(
                f"PostureOptions.max_step_rad must be > 0, got {self.max_step_rad}"
            )


@dataclasses.dataclass(frozen=True)
class _GeomLow:
    """The height of a geom's lowest point as a function of the joints (box, sphere, capsule)."""

    fk: ForwardKinematics  # of the geom's body
    body: int
    pos: np.ndarray  # the geom in its body's frame
    rot: np.ndarray
    kind: int
    size: np.ndarray

    @classmethod
    def of(cls, robot, name: str) -> _GeomLow:
        m = robot.mj_model
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g < 0:
            raise InvalidValueError(f"no geom {name!r} in {robot.name!r}'s model")
        kind = int(m.geom_type[g])
        kinds = (
            mujoco.mjtGeom.mjGEOM_BOX,
            mujoco.mjtGeom.mjGEOM_SPHERE,
            mujoco.mjtGeom.mjGEOM_CAPSULE,
        )
        if kind not in kinds:
            raise InvalidValueError(
                f"geom {name!r} is a {mujoco.mjtGeom(kind).name}; the hand's clearance knows "
                "boxes, spheres and capsules"
            )
        body = int(m.geom_bodyid[g])
        return cls(
            ForwardKinematics(robot, frame=mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)),
            body,
            m.geom_pos[g].copy(),
            quat_to_mat(m.geom_quat[g]),
            kind,
            m.geom_size[g].copy(),
        )

    def z(self, q, params, poses: dict | None = None):
        """The lowest point's height; ``poses``: the bodies' poses of one chain pass, where the
        geom's body is on it (else its own FK)."""
        p, R = poses[self.body] if poses is not None else self.fk._pose1(q, params)
        Rg = R @ jnp.asarray(self.rot, q.dtype)
        centre = p + R @ jnp.asarray(self.pos, q.dtype)
        up = jnp.sqrt(Rg[2] ** 2 + 1e-12)  # |third row|, smoothed at 0
        size = jnp.asarray(self.size, q.dtype)
        if self.kind == mujoco.mjtGeom.mjGEOM_BOX:
            ext = up @ size
        elif self.kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            ext = size[0]
        else:  # capsule along its z
            ext = up[2] * size[1] + size[0]
        return centre[2] - ext


class PostureIK:
    """Task-priority position IK of ``fk``'s frame from ``rest_q`` (n,) [rad] within ``lower``,
    ``upper`` (n,) [rad]; the secondary task as the module says. ``hand``: ``(pad_geom,
    clearance_geoms, min_clearance_m)`` or None; ``pointing``: ``(axis, max_tilt_deg)`` of a tool
    that must point down (the axis in ``fk``'s frame) or None."""

    def __init__(
        self,
        fk: ForwardKinematics,
        rest_q,
        lower,
        upper,
        hand: tuple[str, tuple[str, ...], float] | None = None,
        pointing: tuple[tuple[float, float, float], float] | None = None,
        options: PostureOptions | None = None,
    ):
        n = fk.n_joints
        self.fk, self.options = fk, options or PostureOptions()
        self.rest_q = np.asarray(rest_q, float)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        for name, a in (("rest_q", self.rest_q), ("lower", self.lower), ("upper", self.upper)):
            if a.shape != (n,):
                raise ShapeError(f"{name} must have shape ({n},), got {a.shape}")
        if np.any(self.rest_q < self.lower) or np.any(self.rest_q > self.upper):
            raise InvalidValueError(f"rest_q {self.rest_q} is outside the limits")
        robot = fk.robot
        self._pad = self._clear = None
        if hand is not None:
            pad, geoms, self._min_clear = hand
            self._pad = _GeomLow.of(robot, pad)
            self._clear = tuple(_GeomLow.of(robot, g) for g in geoms)
        self._pointing = None
        if pointing is not None:
            axis, max_tilt = pointing
            aim = max(0.0, float(max_tilt) - self.options.tilt_margin_deg)
            self._pointing = (np.asarray(axis, float), float(np.cos(np.radians(aim))))
        path = set() if fk.chain is None else {step.body_id for step in fk.chain.steps}
        geoms = () if self._pad is None else (self._pad, *self._clear)
        self._one_pass = fk.chain is not None and all(g.body in path for g in geoms)
        self._params = fk.nominal_params()
        self._R_rest = np.asarray(fk.pose(self.rest_q)[1], float)
        self._solve = jax.jit(jax.vmap(self._one, in_axes=(0, 0, None)))

    def _secondary(self, q, params):
        """The secondary task's residual vector (posture, orientation, clearance, tilt)."""
        o = self.options
        dt = q.dtype
        poses = None
        if self._one_pass:  # the tool and every geom's body from one pass of the tool's chain
            poses = self.fk.chain.body_poses(q, params)
            R = poses["frame"][1]
        else:
            R = self.fk._pose1(q, params)[1]
        if self._pointing is None:  # the rest posture's orientation
            E = jnp.asarray(self._R_rest, dt).T @ R
            rot = 0.5 * jnp.stack([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        else:  # a pointing tool's axis straight down (its roll is the posture's)
            rot = R @ jnp.asarray(self._pointing[0], dt) + jnp.array([0.0, 0.0, 1.0], dt)
        parts = [q - jnp.asarray(self.rest_q, dt), np.sqrt(o.orientation_weight) * rot]
        if self._pad is not None:
            zp = self._pad.z(q, params, poses)
            want = self._min_clear + o.clearance_margin_m
            short = jnp.stack([want - (g.z(q, params, poses) - zp) for g in self._clear])
            parts.append(o.clearance_weight_per_m * jnp.maximum(0.0, short))
        if self._pointing is not None:
            axis, cos_max = self._pointing
            down = -(R @ jnp.asarray(axis, dt))[2]
            parts.append(o.tilt_weight * jnp.maximum(0.0, cos_max - down)[None])
        return jnp.concatenate(parts)

    def _one(self, target, q0, params):
        o = self.options
        dt = target.dtype
        lo, hi = jnp.asarray(self.lower, dt), jnp.asarray(self.upper, dt)
        n = q0.shape[0]
        eye3, eye_n = jnp.eye(3, dtype=dt), jnp.eye(n, dtype=dt)
        jac = jax.jacfwd(self._secondary)

        q0 = jnp.clip(q0, lo, hi)
        p0 = self.fk._position_and_jacobian1(q0, params)[0]

        def body(i, q):
            p, J = self.fk._position_and_jacobian1(q, params)
            share = jnp.minimum(1.0, (i + 1) / max(o.ramp_iters, 1)).astype(dt)
            r = p - (p0 + share * (target - p0))  # continuation: the goal moves from p0 out
            e, Je = self._secondary(q, params), jac(q, params)
            g = J.T @ r + Je.T @ e
            free = ~(((q <= lo) & (g > 0)) | ((q >= hi) & (g < 0)))  # not pushed through a limit
            Jf = J * free
            Jpinv = Jf.T @ inv3_spd(Jf @ Jf.T + 1e-8 * eye3)
            dq = -Jpinv @ r
            N = (eye_n - Jpinv @ Jf) * free[None, :]  # the free joints' null space
            JN = Je @ N
            y = -jnp.linalg.solve(JN.T @ JN + 1e-4 * eye_n, JN.T @ (e + Je @ dq))
            gain = jnp.where(i < o.iters - o.polish_iters, o.gain, 0.0)
            step = dq + gain * (N @ y)
            step = step * jnp.minimum(1.0, o.max_step_rad / (jnp.max(jnp.abs(step)) + 1e-12))
            return jnp.clip(q + step, lo, hi)

        q = jax.lax.fori_loop(0, o.iters, body, q0)
        return q, jnp.linalg.norm(self.fk._position_and_jacobian1(q, params)[0] - target)

    def solve_traced(self, targets, q_start=None):
        """:meth:`solve` as a pure JAX function, for use inside the caller's jit, vmap and jvp
        (no padding, no host copy): (q (m, n), residual (m,)) for ``targets`` (m, 3), each from
        the rest posture or its row of ``q_start`` (m, n). Derivatives flow through the fixed
        iterations (at convergence, the solution's own)."""
        targets = jnp.asarray(targets)
        q0 = jnp.broadcast_to(
            jnp.asarray(self.rest_q, targets.dtype), (targets.shape[0], self.fk.n_joints)
        )
        if q_start is not None:
            q0 = jnp.asarray(q_start, targets.dtype)
        params = jax.tree.map(lambda a: jnp.asarray(a, targets.dtype), self._params)
        return jax.vmap(self._one, in_axes=(0, 0, None))(targets, q0, params)

    def solve_implicit(self, targets):
        """q (m, n): :meth:`solve_traced`'s answer from the rest posture, whose derivative with
        respect to ``targets`` (m, 3) is that of the constrained minimum the iteration settles
        at (the secondary task's least squares on the targets' manifold, the joints at a limit
        held), by the implicit function theorem on its optimality conditions: one small linear
        system per target instead of a derivative through every iteration."""
        dt = jnp.asarray(targets).dtype
        params = jax.tree.map(lambda a: jnp.asarray(a, dt), self._params)

        @jax.custom_jvp
        def q_of(C):
            return self.solve_traced(C)[0]

        @q_of.defjvp
        def q_jvp(primals, tangents):
            (C,), (dC,) = primals, tangents
            q = q_of(C)
            return q, jax.vmap(self._tangent, in_axes=(0, 0, None))(q, dC, params)

        return q_of(jnp.asarray(targets))

    def _tangent(self, q, dC, params):
        """dq (n,) at a solution ``q`` for a target change ``dC`` (3,): the derivative of the
        optimality conditions grad E + J' lam = 0, p(q) = C on the free joints (E the secondary
        task's half squared norm, lam its multipliers), the others held."""
        dt = q.dtype
        n = q.shape[0]
        lo, hi = jnp.asarray(self.lower, dt), jnp.asarray(self.upper, dt)
        free = ((q > lo + 1e-9) & (q < hi - 1e-9)).astype(dt)

        def energy(x):
            return 0.5 * jnp.sum(self._secondary(x, params) ** 2)

        def position(x):
            return self.fk._position_and_jacobian1(x, params)[0]

        J = jax.jacfwd(position)(q) * free
        lam = -jnp.linalg.solve(J @ J.T + 1e-12 * jnp.eye(3, dtype=dt), J @ jax.grad(energy)(q))
        L = jax.hessian(energy)(q) + jnp.einsum("k,kij->ij", lam, jax.hessian(position)(q))
        both = free[:, None] * free[None, :]
        L = L * both + jnp.diag(1.0 - free)  # a held joint: dq = 0
        K = jnp.block([[L, J.T], [J, -1e-12 * jnp.eye(3, dtype=dt)]])
        rhs = jnp.concatenate([jnp.zeros(n, dt), dC])
        return jnp.linalg.solve(K, rhs)[:n] * free

    def solve(self, targets, q_start=None) -> tuple[np.ndarray, np.ndarray]:
        """(q (m, n) [rad], residual (m,) [m]) for ``targets`` (m, 3) [m], each from the rest
        posture or from its row of ``q_start`` (m, n). A host batch, padded to its shape class
        (one compilation per class: one row, else a power of two of at least
        :data:`MIN_BATCH`)."""
        pts = np.asarray(targets, float).reshape(-1, 3)
        n, m = self.fk.n_joints, len(pts)
        if m == 0:
            return np.zeros((0, n)), np.zeros(0)
        q0 = np.broadcast_to(self.rest_q, (m, n)) if q_start is None else np.asarray(q_start)
        if q0.shape != (m, n):
            raise ShapeError(f"q_start must have shape ({m}, {n}), got {q0.shape}")
        size = 1 if m == 1 else max(MIN_BATCH, batch_class(m))
        q, res = self._solve(
            pad_rows(pts, size), pad_rows(np.asarray(q0, float), size), self._params
        )
        return np.array(q, float)[:m], np.array(res, float)[:m]
