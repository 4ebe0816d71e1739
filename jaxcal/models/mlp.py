"""M2 and M3, the paper's networks, as Equinox modules with their normalisation inside.

- M2: MLP 2 -> 16 -> 2 (ReLU): touch pixels -> simulator x, y; z from the height grid as in M1.
- M3: MLP 2 -> 64 -> 3 (ReLU): touch pixels -> simulator x, y, z.

Inputs are standardised with the training data's mean and standard deviation and outputs
de-standardised the same way; both are fields of the module, so a saved model is complete.
``model(px)`` takes any leading shape (..., 2) and is pure JAX (jit, vmap, grad).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxcal.geometry.heights import HeightGrid, bilinear
from jaxcal.models.inputs import check_px_shape

HIDDEN = {"m2": 16, "m3": 64}
OUT = {"m2": 2, "m3": 3}


class _Net(eqx.Module):
    mlp: eqx.nn.MLP
    in_mean: Float[Array, " 2"]
    in_std: Float[Array, " 2"]
    out_mean: Float[Array, " k"]
    out_std: Float[Array, " k"]

    def raw(self, px):
        """The network on (..., 2) pixels -> de-standardised outputs (..., k)."""
        px = check_px_shape(px)
        flat = px.reshape(-1, 2)
        y = jax.vmap(self.mlp)((flat - self.in_mean) / self.in_std)
        y = y * self.out_std + self.out_mean
        return y.reshape(*px.shape[:-1], y.shape[-1])


def _mlp(kind: str, key, dtype) -> eqx.nn.MLP:
    return eqx.nn.MLP(
        2, OUT[kind], HIDDEN[kind], depth=1, activation=jax.nn.relu, key=key, dtype=dtype
    )


class M2(_Net):
    """Touch pixels (..., 2) -> simulator target xyz (..., 3): the network gives x, y, the height
    grid z (bilinear, clamped)."""

    xs: Float[Array, " nx"]
    ys: Float[Array, " ny"]
    z: Float[Array, "nx ny"]

    def __call__(self, px):
        xy = self.raw(px)
        return jnp.concatenate([xy, bilinear(self.xs, self.ys, self.z, xy)[..., None]], axis=-1)

    @property
    def grid(self) -> HeightGrid:
        import numpy as np

        return HeightGrid(np.asarray(self.xs), np.asarray(self.ys), np.asarray(self.z))


class M3(_Net):
    """Touch pixels (..., 2) -> simulator target xyz (..., 3), all from the network."""

    def __call__(self, px):
        return self.raw(px)


def init_model(kind: str, key, stats: dict, grid: HeightGrid | None = None, dtype=None):
    """A fresh M2 or M3 with normalisation ``stats`` (in_mean, in_std, out_mean, out_std)."""
    dtype = dtype or jnp.asarray(0.0).dtype
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    common = dict(
        mlp=_mlp(kind, key, dtype),
        in_mean=f(stats["in_mean"]),
        in_std=f(stats["in_std"]),
        out_mean=f(stats["out_mean"]),
        out_std=f(stats["out_std"]),
    )
    if kind == "m2":
        if grid is None:
            raise ValueError("M2 needs a height grid")
        return M2(**common, xs=f(grid.xs), ys=f(grid.ys), z=f(grid.z))
    return M3(**common)
