"""Geometric parameters that calibration fits, as one pytree shared by both FK paths.

The real joint angle is ``q_gain * q + q_offset`` where ``q`` is the commanded (or read-back) angle;
body origins and site positions are the nominal ones of the MuJoCo model plus a delta expressed in
the parent body's frame. Zero deltas, unit gains: the nominal model.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class KinematicParams(eqx.Module):
    """Deviations of a robot from its nominal model.

    Attributes:
        q_offset: joint zero offsets [rad or m], shape (n_joints,).
        q_gain: joint gains (gear-ratio factors) [-], shape (n_joints,).
        body_pos_delta: offsets of every body's origin in its parent's frame [m], shape (nbody, 3).
        site_pos_delta: offsets of every site in its body's frame [m], shape (nsite, 3).
    """

    q_offset: Float[Array, " n"]
    q_gain: Float[Array, " n"]
    body_pos_delta: Float[Array, "nbody 3"]
    site_pos_delta: Float[Array, "nsite 3"]

    @classmethod
    def nominal(cls, n_joints: int, nbody: int, nsite: int, dtype=None) -> KinematicParams:
        dtype = dtype or jnp.zeros(()).dtype
        return cls(
            q_offset=jnp.zeros(n_joints, dtype),
            q_gain=jnp.ones(n_joints, dtype),
            body_pos_delta=jnp.zeros((nbody, 3), dtype),
            site_pos_delta=jnp.zeros((max(nsite, 1), 3), dtype),
        )

    def replace(self, **fields) -> KinematicParams:
        """A copy with some fields replaced, e.g. ``params.replace(q_offset=offsets)``."""
        import dataclasses

        return dataclasses.replace(self, **fields)

    def joint_angles(self, q: Float[Array, "... n"]) -> Float[Array, "... n"]:
        """Commanded angles -> the angles the model's joints really take."""
        return self.q_gain * q + self.q_offset
