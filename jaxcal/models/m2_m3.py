"""M2 and M3, the paper's networks, as Equinox modules with their normalisation inside.

- M2: MLP 2 -> 16 -> 2 (ReLU): touch pixels -> simulator x, y; z from the height grid as in M1.
- M3: MLP 2 -> 64 -> 3 (ReLU): touch pixels -> simulator x, y, z.

Inputs are standardised with the training data's mean and standard deviation and outputs
de-standardised the same way; both are fields of the module, so a saved model is complete.
``model(px)`` takes any leading shape (..., 2) and is pure JAX (jit, vmap, grad); called eagerly
it runs one compiled program per class of batch sizes (:func:`~jaxcal.models.inputs.padded_call`).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcal.geometry.heights import HeightGrid, bilinear
from jaxcal.models.inputs import check_px_shape, padded_call, to_device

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

    def __call__(self, px):
        return padded_call(_forward, self, px)


@eqx.filter_jit
def _forward(net, px):
    return net._forward(px)


def network(kind: str, key, dtype) -> eqx.nn.MLP:
    """The M2 (``kind`` "m2") or M3 network: 2 inputs, one hidden layer of ``HIDDEN[kind]`` ReLU
    units, ``OUT[kind]`` outputs, its weights drawn from ``key``."""
    return eqx.nn.MLP(
        2, OUT[kind], HIDDEN[kind], depth=1, activation=jax.nn.relu, key=key, dtype=dtype
    )


class M2(_Net):
    """Touch pixels (..., 2) -> simulator target xyz (..., 3): the network gives x, y, the height
    grid z (bilinear, clamped)."""

    xs: Float[Array, " nx"]
    ys: Float[Array, " ny"]
    z: Float[Array, "nx ny"]

    def _forward(self, px):
        xy = self.raw(px)
        return jnp.concatenate([xy, bilinear(self.xs, self.ys, self.z, xy)[..., None]], axis=-1)

    @property
    def grid(self) -> HeightGrid:
        return HeightGrid(np.asarray(self.xs), np.asarray(self.ys), np.asarray(self.z))


class M3(_Net):
    """Touch pixels (..., 2) -> simulator target xyz (..., 3), all from the network."""

    def _forward(self, px):
        return self.raw(px)


def init_model(kind: str, key, stats: dict, grid: HeightGrid | None = None, dtype=None):
    """A fresh M2 or M3 with normalisation ``stats`` (in_mean, in_std, out_mean, out_std)."""
    dtype = dtype or jax.dtypes.canonicalize_dtype(np.float64)
    return _build(kind, network(kind, key, dtype), stats, grid, dtype)


def _build(kind: str, mlp: eqx.nn.MLP, stats: dict, grid: HeightGrid | None, dtype):
    """M2 or M3 of the network ``mlp`` and normalisation ``stats``."""
    f = lambda a: to_device(a, dtype)  # noqa: E731
    common = dict(
        mlp=mlp,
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


@functools.cache
def _mlp_shapes(kind: str, dtype) -> eqx.nn.MLP:
    """The network of ``kind`` with ``jax.ShapeDtypeStruct`` leaves (nothing computed)."""
    return eqx.filter_eval_shape(network, kind, jax.ShapeDtypeStruct((2,), jnp.uint32), dtype)


def with_params(kind: str, params, dtype) -> eqx.nn.MLP:
    """The network of ``kind`` with the array leaves ``params`` (a partition of its arrays)."""
    shapes = _mlp_shapes(kind, jnp.dtype(dtype))
    static = eqx.partition(shapes, lambda x: isinstance(x, jax.ShapeDtypeStruct))[1]
    return eqx.combine(params, static)


def skeleton(kind: str, dtype, grid_shape=None):
    """An M2 or M3 of ``jax.ShapeDtypeStruct`` leaves: the shapes and dtype of a model file's
    leaves (``grid_shape`` (nx, ny): M2's height grid)."""
    s = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.dtype(dtype))  # noqa: E731
    k = OUT[kind]
    mlp = _mlp_shapes(kind, jnp.dtype(dtype))
    common = dict(mlp=mlp, in_mean=s(2), in_std=s(2), out_mean=s(k), out_std=s(k))
    if kind == "m2":
        nx, ny = grid_shape
        return M2(**common, xs=s(nx), ys=s(ny), z=s(nx, ny))
    return M3(**common)
