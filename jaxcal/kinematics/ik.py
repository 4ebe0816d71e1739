"""Batched position IK: projected Levenberg-Marquardt (damped least squares) with joint limits.

Starts: a seeded table of in-limit configurations is indexed by a grid over the workspace, so a
target's starts (the table samples nearest to its grid cell) are one gather; a given ``q_init``
goes first. Each iteration solves ``(J_f J_f^T + mu I) y = r``, ``dq = -J_f^T y``, where ``J_f``
drops the columns of joints that sit on a limit and would be pushed through it, clips to the
limits and keeps the step only if the residual falls (mu adapts as in Levenberg-Marquardt).
A rest pose, when given, pulls the redundant degrees of freedom toward it through the null space
of ``J_f``, so it does not cost position accuracy. A start that stalls gives way to the next one;
the best point is kept. An unreachable target is a result (``converged=False`` with its
residual), not an exception. Deterministic: the same options give the same answers.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.kinematics.batching import default_float, is_concrete, unpad
from jaxcal.kinematics.fk import ForwardKinematics, check_joint_array, host_joint_array
from jaxcal.kinematics.ik_host import host_targets, padded_batch, start_grid
from jaxcal.kinematics.ik_implicit import implicit_solution, inv3_spd, min_norm_tangent
from jaxcal.kinematics.params import KinematicParams


@dataclasses.dataclass(frozen=True)
class IKOptions:
    """Settings of :class:`IKSolver`.

    Attributes:
        tol: converged when the position residual is below this [m].
        max_iters: iterations per target, over all starts together.
        n_starts: how many starts (table samples nearest to the target's grid cell) it may use.
        iters_per_start: a start that has not converged after this many iterations is replaced;
            ``None``: 6 without a rest pose, 24 with one (the null-space pull slows convergence).
        damping: initial Levenberg-Marquardt damping mu [m^2].
        rest_gain: null-space gain toward ``rest_q`` per iteration [-], 0 disables it.
        table_size: number of in-limit samples the starts are chosen from.
        cell_m: edge of the grid cells over the workspace that index the starts [m].
        seed: seed of that table (the solver is deterministic for a given seed).
        compaction: after ``iters_per_start`` iterations only the unconverged targets (at most
            1/16 of the batch) go on, to 4 times as many; then at most 1/128 of the batch, to
            ``max_iters``. A batched
            loop costs as much as its slowest target, so this is several times faster; a target
            beyond those shares keeps its best point so far (``converged`` says so). ``False``:
            every target gets ``max_iters``, and no result depends on the rest of the batch.
    """

    tol: float = 1e-5
    max_iters: int = 48
    n_starts: int = 6
    iters_per_start: int | None = None
    damping: float = 1e-4
    rest_gain: float = 0.0
    table_size: int = 8192
    cell_m: float = 0.02
    seed: int = 0
    compaction: bool = True

    def __post_init__(self):
        for name in ("tol", "damping", "max_iters", "n_starts", "table_size", "cell_m"):
            if not getattr(self, name) > 0:
                raise InvalidValueError(f"IKOptions.{name} must be > 0, got {getattr(self, name)}")
        if self.iters_per_start is not None and self.iters_per_start <= 0:
            raise InvalidValueError(
                f"IKOptions.iters_per_start must be > 0, got {self.iters_per_start}"
            )
        if self.rest_gain < 0 or self.rest_gain > 1:
            raise InvalidValueError(f"IKOptions.rest_gain must be in [0, 1], got {self.rest_gain}")


class IKResult(NamedTuple):
    """Result of a batched solve (leading shape of the targets).

    Attributes:
        q: joint angles [rad], (..., n), always inside the joint limits.
        residual: |fk(q) - target| [m], (...,).
        converged: residual < tol, (...,).
        iterations: iterations used, (...,).
    """

    q: jax.Array
    residual: jax.Array
    converged: jax.Array
    iterations: jax.Array


class IKSolver:
    """Position IK for one frame of a robot. ``solve`` is jitted and batched over targets.

    ``limits=(lower, upper)`` [rad] replaces the model's joint limits, e.g. with an ``Arm``'s own
    (``(arm.lower, arm.upper)``: the servos' whole-tick range), so that every solution is a goal the
    arm accepts. ``start_table`` (m, n) replaces the random configurations the starts are drawn
    from (the nearest ones to each target), e.g. with postures of a preferred family."""

    def __init__(
        self,
        fk: ForwardKinematics,
        options: IKOptions | None = None,
        rest_q=None,
        params: KinematicParams | None = None,
        limits=None,
        start_table=None,
    ):
        self.fk = fk
        self.options = options or IKOptions()
        robot = fk.robot
        n = robot.n_joints
        lower, upper = (robot.lower, robot.upper) if limits is None else limits
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        if lower.shape != (n,) or upper.shape != (n,):
            raise ShapeError(f"limits must be (lower, upper) of shape ({n},) each [rad]")
        if np.any(lower > upper):
            raise InvalidValueError(f"limits: lower {lower} above upper {upper}")
        self.lower = np.where(np.isfinite(lower), lower, -1e9)
        self.upper = np.where(np.isfinite(upper), upper, 1e9)
        if rest_q is not None:
            rest_q = np.asarray(host_joint_array(rest_q, n, "rest_q"), dtype=float)
            if rest_q.shape != (n,):
                raise ShapeError(f"rest_q must have shape ({n},), got {rest_q.shape}")
            if np.any(rest_q < self.lower) or np.any(rest_q > self.upper):
                raise InvalidValueError(f"rest_q {rest_q} is outside the joint limits")
        self.rest_q = rest_q
        self.params = params
        if start_table is None:
            table_q = robot.sample_configurations(self.options.table_size, seed=self.options.seed)
        else:  # the caller's postures to start from (e.g. only finger-down ones)
            table_q = np.array(host_joint_array(start_table, n, "start_table"), dtype=float)
            if table_q.ndim != 2 or len(table_q) < self.options.n_starts:
                raise ShapeError(
                    f"start_table must be (m, {n}) with m >= n_starts ({self.options.n_starts})"
                )
            table_q = np.clip(table_q, self.lower, self.upper)
        if rest_q is not None:
            table_q[0] = rest_q
        table_p = np.asarray(fk.position(table_q, params), dtype=float)
        self.grid_origin, self.grid_dims, self.grid_starts = start_grid(
            table_q, table_p, self.options.cell_m, self.options.n_starts
        )
        self._solve = jax.jit(self._solve_differentiable)
        self._device: dict = {}  # dtype -> device copies of the start grid
        self._grid(default_float())  # eagerly, for the default float type

    def _grid(self, dtype):
        """Device copies of the start grid in ``dtype``, made once per dtype. Always concrete,
        even when the first ``solve`` runs inside the caller's ``jax.jit``: a traced value kept on
        the object would leak into the next trace."""
        dtype = jnp.dtype(dtype)
        if dtype not in self._device:
            with jax.ensure_compile_time_eval():
                self._device[dtype] = (
                    jax.device_put(np.asarray(self.grid_starts, dtype)),
                    jax.device_put(np.asarray(self.grid_origin, dtype)),
                )
        return self._device[dtype]

    # -- pure core ------------------------------------------------------------------------------
    def _limits(self, dtype):
        """Joint limits in ``dtype``, rounded inward so that a clipped value never lies outside
        the float64 limits (float32 rounding of e.g. -0.4363 would)."""
        lo = np.asarray(self.lower, dtype=dtype)
        hi = np.asarray(self.upper, dtype=dtype)
        up, down = np.asarray(np.inf, dtype), np.asarray(-np.inf, dtype)
        lo = np.where(lo.astype(float) < self.lower, np.nextafter(lo, up), lo)
        hi = np.where(hi.astype(float) > self.upper, np.nextafter(hi, down), hi)
        return jnp.asarray(lo), jnp.asarray(hi)

    def _init(self, starts, dtype):
        """Per-target solver state before the first iteration (its candidate is start 0)."""
        lo, hi = self._limits(dtype)
        n = starts.shape[-1]
        inf = jnp.asarray(jnp.inf, dtype)
        q0 = jnp.clip(starts[0], lo, hi)
        return dict(
            q=jnp.zeros(n, dtype),
            p=jnp.zeros(3, dtype),
            J=jnp.zeros((3, n), dtype),
            err=inf,
            mu=jnp.asarray(self.options.damping, dtype),
            k=jnp.asarray(0, jnp.int32),
            it=jnp.asarray(0, jnp.int32),
            it_start=jnp.asarray(0, jnp.int32),
            best_q=q0,
            best_err=inf,
            qc=q0,
            fresh=jnp.asarray(True),
        )

    def _run(self, state, target, starts, params, limit: int, active=None):
        """Iterate one target's state until it converges or has used ``limit`` iterations
        (``active`` False: not at all, the state stays as it is)."""
        opt = self.options
        dtype = target.dtype
        lo, hi = self._limits(dtype)
        tol2 = jnp.asarray(opt.tol**2, dtype)
        mu0 = jnp.asarray(opt.damping, dtype)
        rest = None
        if self.rest_q is not None and opt.rest_gain > 0:
            rest = jnp.asarray(self.rest_q, dtype)
        n_starts = starts.shape[0]
        per_start = self._per_start()

        def cond(s):
            go = (s["best_err"] >= tol2) & (s["it"] < limit)
            return go if active is None else go & active

        # One FK + Jacobian per iteration, at the candidate ``qc``: either an LM step from the
        # accepted point or (``fresh``) a new start, which is taken unconditionally.
        def body(s):
            qc = s["qc"]
            pc, Jc = self.fk._position_and_jacobian1(qc, params)
            errc = jnp.sum((pc - target) ** 2)
            accept = s["fresh"] | (errc < s["err"])
            if rest is not None:
                accept = accept | (errc < tol2)

            def sel(a, b):
                return jnp.where(accept, a, b)

            q, p, J, err = sel(qc, s["q"]), sel(pc, s["p"]), sel(Jc, s["J"]), sel(errc, s["err"])
            mu = jnp.where(
                s["fresh"], mu0, jnp.where(accept, jnp.maximum(s["mu"] / 3, 1e-12), s["mu"] * 4)
            )
            better = err < s["best_err"]
            best_q = jnp.where(better, q, s["best_q"])
            best_err = jnp.where(better, err, s["best_err"])
            it_start = jnp.where(s["fresh"], 1, s["it_start"] + 1)
            # A start that stalls (damping blew up) or used its budget gives way to the next one.
            stalled = (mu > 1e2) | (it_start >= per_start)
            restart = stalled & (best_err >= tol2) & (s["k"] + 1 < n_starts)
            k = jnp.where(restart, s["k"] + 1, s["k"])
            # Levenberg-Marquardt step on the free joints (limits that would be crossed are frozen).
            r = p - target
            g = J.T @ r
            free = ~(((q <= lo) & (g > 0)) | ((q >= hi) & (g < 0)))
            Jf = J * free
            Ainv = inv3_spd(Jf @ Jf.T + mu * jnp.eye(3, dtype=dtype))
            dq = -Jf.T @ (Ainv @ r)
            if rest is not None:
                # Null-space projection with an (almost) undamped pseudo-inverse: the damped one
                # would leak the rest-pose pull into the task space.
                z = opt.rest_gain * (rest - q) * free
                A0inv = inv3_spd(Jf @ Jf.T + 1e-9 * jnp.eye(3, dtype=dtype))
                dq = dq + z - Jf.T @ (A0inv @ (Jf @ z))
            q_next = jnp.where(restart, jnp.clip(starts[k], lo, hi), jnp.clip(q + dq, lo, hi))
            return dict(
                q=q,
                p=p,
                J=J,
                err=err,
                mu=mu,
                k=k,
                it=s["it"] + 1,
                it_start=it_start,
                best_q=best_q,
                best_err=best_err,
                qc=q_next,
                fresh=restart,
            )

        return jax.lax.while_loop(cond, body, state)

    def _per_start(self) -> int:
        if self.options.iters_per_start:
            return self.options.iters_per_start
        return 6 if self.rest_q is None or self.options.rest_gain == 0 else 24

    def _phases(self, batch: int) -> list[tuple[int, int, int]]:
        """(how many targets, iteration limit, share) per phase. Most targets converge in a few
        iterations and a batched loop runs as long as its slowest member, so later phases
        continue only the targets still unconverged (at most 1/share of the batch), compacted
        into smaller batches."""
        opt = self.options
        if not opt.compaction:
            return [(batch, opt.max_iters, 1)]
        per_start = self._per_start()
        phases, size = [], batch
        for limit, share in ((per_start, 1), (4 * per_start, 16), (opt.max_iters, 128)):
            size = max(1, min(size, -(-batch // share)))
            limit = min(limit, opt.max_iters)
            if not phases or limit > phases[-1][1]:
                phases.append((size, limit, share))
        return phases

    def _solve_batch(self, targets, q_init, grid_starts, grid_origin, params, n=None, init=None):
        """The batch's solve. ``n``, ``init`` (traced scalars) for a padded batch: only its first
        ``n`` rows are targets, and ``q_init`` counts only where ``init``; each phase then moves
        on the same targets as for the unpadded batch of ``n`` rows (the padding never runs)."""
        dims = self.grid_dims
        cell = jnp.clip(
            ((targets - grid_origin) / self.options.cell_m).astype(jnp.int32),
            0,
            jnp.asarray(dims - 1),
        )
        flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        starts = grid_starts[flat]  # (b, k, n)
        if q_init is not None:
            given = jnp.concatenate([q_init[:, None, :], starts[:, :-1]], axis=1)
            starts = given if init is None else jnp.where(init, given, starts)
        dtype = targets.dtype
        state = jax.vmap(lambda st: self._init(st, dtype))(starts)
        batch = targets.shape[0]
        real = None if n is None else jnp.arange(batch) < n
        for size, limit, share in self._phases(batch):

            def run(s, t, st, a, limit=limit):
                return self._run(s, t, st, params, limit, a)

            if size == batch:
                state = jax.vmap(run)(state, targets, starts, real)
                continue
            # The ``size`` worst targets (unconverged first) go on; the others are done. Padded:
            # the padding ranks last, and as many go on as for the unpadded batch.
            key = state["best_err"] if n is None else jnp.where(real, state["best_err"], -jnp.inf)
            _, idx = jax.lax.top_k(key, size)
            on = None if n is None else jnp.arange(size) < jnp.maximum(1, -(-n // share))
            part = jax.tree_util.tree_map(lambda x, i=idx: x[i], state)
            part = jax.vmap(run)(part, targets[idx], starts[idx], on)
            state = jax.tree_util.tree_map(
                lambda full, sub, i=idx: full.at[i].set(sub), state, part
            )
        res = jnp.sqrt(state["best_err"])
        return IKResult(state["best_q"], res, res < self.options.tol, state["it"])

    def _solve_differentiable(self, targets, q_init, grid_starts, grid_origin, params, *pad):
        """The iterative solve (no derivative flows through its loop), with the solution's
        implicit derivative attached to ``q`` (see :meth:`solve`); ``pad``: (n, init) of a
        padded batch (:meth:`_solve_batch`)."""
        sg = jax.lax.stop_gradient
        q_init = None if q_init is None else sg(q_init)
        res = self._solve_batch(sg(targets), q_init, grid_starts, grid_origin, sg(params), *pad)
        return res._replace(q=implicit_solution(self._tangent1, res.q, targets, params))

    def _tangent1(self, q, dt, params, dparams):
        lo, hi = self._limits(q.dtype)
        return min_norm_tangent(self.fk, lo, hi, q, dt, params, dparams)

    # -- public ---------------------------------------------------------------------------------
    def solve(self, targets, q_init=None, params: KinematicParams | None = None) -> IKResult:
        """Solve for targets of shape (..., 3) [m, world frame]; ``q_init`` (..., n) optional.

        ``params`` overrides the solver's geometric parameters (e.g. a calibrated model). A
        concrete batch runs padded to one of few sizes (one compilation per size class, see
        ``jaxcal.kinematics.batching``), with the results of the unpadded batch.

        Composes with the caller's ``jax.jit``, ``vmap``, ``jacfwd``, ``jacrev`` and ``grad``
        (values are checked for NaN only when they are concrete). Derivatives: ``q`` is
        differentiable with respect to ``targets`` and ``params`` by implicit differentiation of
        ``fk(q, params) = target`` at the solution, not through the iterations: ``dq`` is the
        minimum-norm motion of the joints not on a limit that moves the frame by ``d target``
        (less what ``d params`` moves it by). Where the solution is locally unique (as many free
        joints as task dimensions) that is the exact derivative of the solution; for a redundant
        arm, which solution on the self-motion manifold the solver returns is not a
        differentiable choice, and this is the tangent that moves along it least. For an
        unconverged target (``converged`` False) the same formula is a first-order estimate.
        ``residual``, ``converged`` and ``iterations`` carry no derivative."""
        params = self.params if params is None else params
        if not isinstance(targets, jax.core.Tracer):  # checked on the host
            targets = host_targets(targets)
            if targets.size and is_concrete(q_init, params):
                return self._solve_host(targets, q_init, params)
        targets = jnp.asarray(targets)
        if targets.ndim == 0 or targets.shape[-1] != 3:
            raise ShapeError(f"targets must have shape (..., 3) [m], got {targets.shape}")
        if not jnp.issubdtype(targets.dtype, jnp.floating):
            targets = targets.astype(default_float())
        lead = targets.shape[:-1]
        flat = targets.reshape(-1, 3)
        n = self.fk.n_joints
        qi = None
        if q_init is not None:
            qi = check_joint_array(q_init, n, "q_init")
            qi = jnp.broadcast_to(qi, lead + (n,)).reshape(-1, n).astype(flat.dtype)
        res = self._solve(flat, qi, *self._grid(flat.dtype), params)
        return IKResult(
            res.q.reshape(lead + (n,)),
            res.residual.reshape(lead),
            res.converged.reshape(lead),
            res.iterations.reshape(lead),
        )

    def _solve_host(self, targets: np.ndarray, q_init, params) -> IKResult:
        """A concrete batch, padded to its shape class with copies of its first row, which the
        solve leaves out (see :meth:`_solve_batch`): one compiled program serves every batch
        size of the class, with or without ``q_init``, and each target's result is the one of
        the unpadded batch."""
        nj = self.fk.n_joints
        lead, n, flat, qi, given = padded_batch(targets, q_init, nj)
        pad = (np.asarray(n, np.int32), np.asarray(given))
        res = self._solve(flat, qi, *self._grid(flat.dtype), params, *pad)
        return IKResult(*unpad(res, n, (lead + (nj,), lead, lead, lead)))
