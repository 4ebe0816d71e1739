"""The derivative of an IK solution, by implicit differentiation of ``fk(q, params) = target``
at the solution (the iterations that found it are not differentiated), and the small 3 x 3
inverse the solver's steps use too."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def inv3_spd(A):
    """Inverse of a 3x3 symmetric positive definite matrix by its adjugate (no LAPACK call,
    which costs far more than the arithmetic for batches of tiny systems on the CPU)."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 1], A[1, 2], A[2, 2]
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    adj = jnp.stack(
        [jnp.stack([c00, c01, c02]), jnp.stack([c01, c11, c12]), jnp.stack([c02, c12, c22])]
    )
    return adj / det


def min_norm_tangent(fk, lo, hi, q, dt, params, dparams):
    """``dq`` for one solution ``q`` (n,): the minimum-norm motion of the free joints (those
    strictly inside ``lo``..``hi``) that moves the frame by ``dt`` less what the parameter change
    ``dparams`` moves it by, ``J_f^T (J_f J_f^T)^-1 (dt - dfk/dparams dparams)``. Exact where the
    solution is locally unique (as many free joints as task dimensions)."""
    dtype = q.dtype
    _, J = fk._position_and_jacobian1(q, params)
    rhs = dt
    if params is not None:
        _, dp = jax.jvp(lambda th: fk._pose1(q, th)[0], (params,), (dparams,))
        rhs = dt - dp
    Jf = J * ((q > lo) & (q < hi))
    A = Jf @ Jf.T
    # a relative 1e-12 regularisation keeps a singular posture finite and costs nothing else
    A = A + (1e-12 * jnp.trace(A) / 3 + jnp.finfo(dtype).tiny) * jnp.eye(3, dtype=dtype)
    return Jf.T @ (inv3_spd(A) @ rhs)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def implicit_solution(tangent, q, targets, params):
    """``q`` (b, n), a solver's solutions for ``targets`` (b, 3) through ``params``, with the
    derivative ``tangent(q_i, dt_i, params, dparams)`` per solution instead of the one of
    whatever computed ``q``."""
    return q


@implicit_solution.defjvp
def _implicit_solution_jvp(tangent, primals, tangents):
    q, targets, params = primals
    _, dt, dparams = tangents
    dq = jax.vmap(tangent, in_axes=(0, 0, None, None))(q, dt.astype(q.dtype), params, dparams)
    return q, dq
