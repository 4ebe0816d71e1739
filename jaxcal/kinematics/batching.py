"""Host batches in few shapes: a jitted function compiles once per input shape, so a concrete
batch of ``n`` rows is padded to its shape class (:func:`batch_class`) with copies of its first
row, and the padding is cut off the results on the host (an eager slice or reshape of a device
array compiles a small program per shape too). Values are checked with numpy, for the same
reason. Only for concrete inputs: a tracer (the caller's ``jit``, ``vmap``, ``grad``) goes its own
way unchanged."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

#: the smallest shape class above one row: a batch this small runs in microseconds, its
#: compilation takes seconds
MIN_ROWS = 16


def batch_class(n: int, *, fine: bool = False) -> int:
    """The padded size of a batch of ``n`` rows: one row alone (a single target in a control
    loop), else the next power of two, at least 16 (at most twice the rows: a batch's time grows
    with its rows). ``fine``: no class of one row (training and the models' maps, whose
    programs are cheap to run on 16 rows)."""
    n = max(int(n), 1)
    if n == 1 and not fine:
        return 1
    return max(MIN_ROWS, 1 << (n - 1).bit_length())


def default_float():
    """JAX's default float type (float32 unless x64 is on), without running anything."""
    return jax.dtypes.canonicalize_dtype(np.float64)


def is_concrete(*trees) -> bool:
    """Whether no leaf of ``trees`` is a tracer (``None`` leaves none)."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(trees))


def host_float(x) -> np.ndarray:
    """``x`` as a numpy array of the float type JAX would give it (floats keep theirs, canonical;
    others take the default float)."""
    x = np.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.floating):
        return x.astype(jax.dtypes.canonicalize_dtype(x.dtype), copy=False)
    return x.astype(default_float())


def pad_rows(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` (n, ...) with copies of its first row appended up to ``size`` rows."""
    if len(a) == size:
        return a
    return np.concatenate([a, np.repeat(a[:1], size - len(a), axis=0)])


def unpad(xs, n: int, shapes):
    """The first ``n`` rows of each padded result in ``xs``, reshaped to ``shapes``: on the host
    when they are concrete (back as device arrays, in one transfer), traced when they are tracers
    (an outer trace)."""
    if any(isinstance(x, jax.core.Tracer) for x in xs):
        return tuple(x[:n].reshape(s) for x, s in zip(xs, shapes))
    if all(x.shape == s for x, s in zip(xs, shapes)):
        return tuple(xs)
    return tuple(jax.device_put([np.asarray(x)[:n].reshape(s) for x, s in zip(xs, shapes)]))
