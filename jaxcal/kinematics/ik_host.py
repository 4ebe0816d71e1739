"""The host side of :class:`jaxcal.kinematics.ik.IKSolver`: the start grid (built once, with
numpy and scipy) and a concrete batch's checks and padding (numpy: no device program per shape).
"""

from __future__ import annotations

import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.kinematics.batching import batch_class, default_float, host_float, pad_rows
from jaxcal.kinematics.fk import host_joint_array


def start_grid(table_q: np.ndarray, table_p: np.ndarray, cell: float, n_starts: int):
    """Index the starts by a regular grid over the sampled workspace: each cell keeps the
    ``n_starts`` table samples nearest to its centre, so a target's starts are one gather
    (a nearest-neighbour search per call costs more than the whole solve on the CPU).
    Returns (origin (3,) [m], dims (3,), starts (cells, k, n))."""
    from scipy.spatial import cKDTree

    lo = table_p.min(axis=0) - cell
    dims = np.minimum(np.ceil((table_p.max(axis=0) + cell - lo) / cell).astype(int), 64)
    axes = [lo[i] + (np.arange(dims[i]) + 0.5) * cell for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    k = min(n_starts, len(table_q))
    _, idx = cKDTree(table_p).query(centres, k=k)
    idx = idx.reshape(len(centres), k)
    return lo, dims, table_q[idx]


def host_targets(targets) -> np.ndarray:
    """Concrete targets as numpy, checked for NaN: a numpy array, list or tuple takes JAX's
    default float type, a jax array keeps its float type."""
    if isinstance(targets, np.ndarray | list | tuple):
        targets = np.asarray(targets, dtype=default_float())
    targets = host_float(targets)
    if not np.all(np.isfinite(targets)):
        raise InvalidValueError("targets contain NaN or inf")
    return targets


def padded_batch(targets: np.ndarray, q_init, n_joints: int):
    """Targets (..., 3) and ``q_init`` (broadcast to (..., n_joints), or None) as rows padded to
    their shape class with copies of the first row; ``q_init`` None gives zero rows.
    Returns (lead shape, real rows, targets (rows, 3), q_init (rows, n_joints), has q_init)."""
    if targets.ndim == 0 or targets.shape[-1] != 3:
        raise ShapeError(f"targets must have shape (..., 3) [m], got {targets.shape}")
    lead, flat = targets.shape[:-1], targets.reshape(-1, 3)
    n, rows = len(flat), batch_class(len(flat))
    if q_init is None:
        qi = np.zeros((rows, n_joints), flat.dtype)
    else:
        qi = host_joint_array(q_init, n_joints, "q_init")
        qi = np.broadcast_to(qi, lead + (n_joints,)).reshape(-1, n_joints).astype(flat.dtype)
        qi = pad_rows(qi, rows)
    return lead, n, pad_rows(flat, rows), qi, q_init is not None
