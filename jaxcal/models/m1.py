"""M1, the paper's baseline: touch pixels -> the located screen plane (affine) -> simulator x, y;
z from the measured height grid, bilinear and clamped at the grid's edges."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.geometry.heights import HeightGrid, bilinear
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.models.inputs import check_px_shape, padded_call, to_device


class M1(eqx.Module):
    """``M1(px)``: touch pixels (..., 2) -> simulator target xyz (..., 3) [m].

    Attributes:
        affine: (3, 2) rows ``[offset, d/dpx_x, d/dpx_y]`` of the pixel -> simulator x, y map.
        xs, ys, z: the height grid (see :class:`jaxcal.geometry.heights.HeightGrid`).
    """

    affine: Float[Array, "3 2"]
    xs: Float[Array, " nx"]
    ys: Float[Array, " ny"]
    z: Float[Array, "nx ny"]

    def __call__(self, px: Float[Array, "... 2"]) -> Float[Array, "... 3"]:
        return padded_call(_forward, self, px)  # eagerly: one program per class of batch sizes

    @property
    def grid(self) -> HeightGrid:
        return HeightGrid(np.asarray(self.xs), np.asarray(self.ys), np.asarray(self.z))

    @classmethod
    def from_calibration(cls, screen: ScreenFrame, grid: HeightGrid) -> M1:
        """From a located screen (procedure step 2) and a measured height grid (step 3)."""
        return cls._make(screen.matrix[:, :2], grid)

    @classmethod
    def fit(cls, touch_px, target_xy, grid: HeightGrid) -> M1:
        """From recorded touches: the affine pixel -> x, y map that best explains the commanded
        targets ``target_xy`` (n, 2) [m] by their touches ``touch_px`` (n, 2) (least squares;
        rows with a missed touch, NaN, are skipped). This is M1 on data recorded without the
        reference points, e.g. the real NICO runs."""
        px = np.asarray(touch_px, dtype=float)
        xy = np.asarray(target_xy, dtype=float)[:, :2]
        if px.ndim != 2 or px.shape[1] != 2 or len(xy) != len(px):
            raise ShapeError(f"M1.fit needs touch_px (n, 2) and target_xy (n, 2); got {px.shape}")
        ok = np.all(np.isfinite(px), axis=1) & np.all(np.isfinite(xy), axis=1)
        if ok.sum() < 3:
            raise InvalidValueError(f"M1.fit needs at least 3 touched rows, got {int(ok.sum())}")
        A = np.c_[np.ones(ok.sum()), px[ok]]
        W, *_ = np.linalg.lstsq(A, xy[ok], rcond=None)
        return cls._make(W, grid)

    @classmethod
    def _make(cls, affine, grid: HeightGrid) -> M1:
        f = to_device
        return cls(f(np.asarray(affine, float)), f(grid.xs), f(grid.ys), f(grid.z))


@eqx.filter_jit
def _forward(m: M1, px):
    px = check_px_shape(px)
    xy = m.affine[0] + px[..., :1] * m.affine[1] + px[..., 1:2] * m.affine[2]
    z = bilinear(m.xs, m.ys, m.z, xy)
    return jnp.concatenate([xy, z[..., None]], axis=-1)
