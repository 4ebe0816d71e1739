"""The height grid: measured heights over the simulator's x, y and their bilinear interpolation.

For each node of an axis-aligned grid in the simulator's x, y (default 4 x 9, like the paper) the
procedure lowers the target from above until the screen reports the touch; the commanded
simulator z at that moment is the node's height: the z to give the simulator's IK so that the
real finger meets the glass there. Between nodes the height is interpolated bilinearly; outside
the grid the query is clamped to its edge (as the paper's code does).
"""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError


@dataclasses.dataclass(frozen=True)
class HeightGrid:
    """Heights z[i, j] [m] at simulator (xs[i], ys[j]); xs, ys strictly increasing [m]."""

    xs: np.ndarray
    ys: np.ndarray
    z: np.ndarray

    def __post_init__(self):
        xs, ys, z = (np.asarray(a, dtype=float) for a in (self.xs, self.ys, self.z))
        if xs.ndim != 1 or ys.ndim != 1 or z.shape != (len(xs), len(ys)):
            raise ShapeError(f"HeightGrid needs z of shape (len(xs), len(ys)); got {z.shape}")
        if len(xs) < 2 or len(ys) < 2 or np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) <= 0):
            raise InvalidValueError("HeightGrid needs at least 2 x 2 nodes, xs and ys increasing")
        if not np.all(np.isfinite(z)):
            bad = [(float(xs[i]), float(ys[j])) for i, j in np.argwhere(~np.isfinite(z))]
            raise InvalidValueError(
                f"HeightGrid has nodes without a measured height at (x, y) = {bad}: fill them "
                "(HeightGrid.filled) or measure again"
            )
        object.__setattr__(self, "xs", xs)
        object.__setattr__(self, "ys", ys)
        object.__setattr__(self, "z", z)

    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape

    def nodes(self) -> np.ndarray:
        """Node positions (nx * ny, 2) [m], x-major (row i = xs[i])."""
        X, Y = np.meshgrid(self.xs, self.ys, indexing="ij")
        return np.c_[X.ravel(), Y.ravel()]

    def __call__(self, xy):
        """z at simulator ``xy`` (..., 2) [m]; jittable and differentiable in ``xy``."""
        return bilinear(jnp.asarray(self.xs), jnp.asarray(self.ys), jnp.asarray(self.z), xy)

    @staticmethod
    def filled(xs, ys, z) -> HeightGrid:
        """A grid whose unmeasured (NaN) nodes take the mean of their measured neighbours, row
        by row outward; all-NaN is an error."""
        z = np.array(z, dtype=float)
        if not np.any(np.isfinite(z)):
            raise InvalidValueError("no node of the height grid was measured")
        while np.any(np.isnan(z)):
            pad = np.pad(z, 1, constant_values=np.nan)
            neigh = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
            with warnings.catch_warnings():  # a node without measured neighbours yet: NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                fill = np.nanmean(np.where(np.isfinite(neigh), neigh, np.nan), axis=0)
            z = np.where(np.isnan(z), fill, z)
        return HeightGrid(xs, ys, z)

    def to_dict(self) -> dict:
        return {"xs_m": self.xs.tolist(), "ys_m": self.ys.tolist(), "z_m": self.z.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> HeightGrid:
        return cls(np.asarray(d["xs_m"]), np.asarray(d["ys_m"]), np.asarray(d["z_m"]))

    @classmethod
    def from_points(cls, points) -> HeightGrid:
        """From (n, 3) points lying on an axis-aligned x-y grid (e.g. a grid session's commanded
        targets); raises if they do not form one."""
        p = np.asarray(points, dtype=float)
        xs, ix = np.unique(p[:, 0].round(6), return_inverse=True)
        ys, iy = np.unique(p[:, 1].round(6), return_inverse=True)
        if len(xs) * len(ys) != len(p) or len(set(zip(ix, iy))) != len(p):
            raise InvalidValueError(
                f"{len(p)} points do not form a full x-y grid ({len(xs)} x values, {len(ys)} y)"
            )
        z = np.empty((len(xs), len(ys)))
        z[ix, iy] = p[:, 2]
        return cls(xs, ys, z)


def bilinear(xs, ys, z, xy):
    """Bilinear interpolation of ``z`` (nx, ny) on the grid ``xs`` x ``ys`` at ``xy`` (..., 2),
    clamped to the grid's edges. Pure JAX."""
    x = jnp.clip(xy[..., 0], xs[0], xs[-1])
    y = jnp.clip(xy[..., 1], ys[0], ys[-1])
    i = jnp.clip(jnp.searchsorted(xs, x, side="right") - 1, 0, len(xs) - 2)
    j = jnp.clip(jnp.searchsorted(ys, y, side="right") - 1, 0, len(ys) - 2)
    tx = (x - xs[i]) / (xs[i + 1] - xs[i])
    ty = (y - ys[j]) / (ys[j + 1] - ys[j])
    z00, z01, z10, z11 = z[i, j], z[i, j + 1], z[i + 1, j], z[i + 1, j + 1]
    return (1 - tx) * ((1 - ty) * z00 + ty * z01) + tx * ((1 - ty) * z10 + ty * z11)
