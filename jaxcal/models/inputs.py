"""What a calibration model takes: touch pixels of shape (..., 2), and where they are valid.

Every model checks the shape of its input when it is traced (a wrong last dimension is a
:class:`~jaxcal.errors.ShapeError`, also inside the caller's ``jax.jit``). Values cannot be
checked inside a jitted function, so a model file records its *input domain*: the screen's
resolution and the calibrated area, the convex hull of the touches it was trained on. Outside
that area a model extrapolates (M1's affine map and the networks' ReLU pieces continue linearly,
the height grid is clamped at its edge) and nothing tells the caller; :class:`InputDomain` gives
both a jittable mask (:meth:`InputDomain.contains`) and a host-side check that raises
(:meth:`InputDomain.check`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.kinematics.batching import batch_class, is_concrete

_EDGE_TOL_PX = 1e-6  # a pixel this close outside an edge of the area counts as inside


def host_array(a, dtype=None) -> np.ndarray:
    """``a`` as a NumPy array of the dtype ``jnp.asarray`` gives it (float64 as float32
    without x64)."""
    arr = np.asarray(a) if dtype is None else np.asarray(a, dtype)
    return arr.astype(jax.dtypes.canonicalize_dtype(arr.dtype), copy=False)


def to_device(a, dtype=None) -> jax.Array:
    """``jnp.asarray(a, dtype)`` without its compiled program per shape for host data (a
    device copy instead); JAX arrays and tracers go through ``jnp.asarray``."""
    if isinstance(a, jax.Array):
        return a if dtype is None or a.dtype == jnp.dtype(dtype) else jnp.asarray(a, dtype)
    return jax.device_put(host_array(a, dtype))


def check_px_shape(px) -> jax.Array:
    """``px`` as an array of shape (..., 2); a :class:`ShapeError` otherwise (at trace time)."""
    px = to_device(px)
    if px.ndim == 0 or px.shape[-1] != 2:
        raise ShapeError(f"(..., 2) touch pixels expected, got {tuple(px.shape)}")
    return px


def pad_rows(flat: np.ndarray, rows: int | None = None) -> np.ndarray:
    """Host rows (n, ...) padded with zeros to ``rows`` (default: their fine shape class,
    :func:`~jaxcal.kinematics.batching.batch_class`)."""
    rows = batch_class(len(flat), fine=True) if rows is None else rows
    out = np.zeros((rows, *flat.shape[1:]), flat.dtype)
    out[: len(flat)] = flat
    return out


def padded_call(fn, model, px):
    """``fn(model, px)`` for a row-wise map ``fn`` (jitted) of touch pixels (..., 2) -> (..., k).
    Inside a trace ``fn`` itself. Called eagerly, ``fn`` runs on the rows padded with zeros to
    their fine shape class (:func:`~jaxcal.kinematics.batching.batch_class`) and the padded rows
    are dropped from the answer: one compiled program per class of batch sizes, each row's
    answer that of the row alone."""
    if not is_concrete(model, px):
        return fn(model, px)
    arr = host_array(px)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ShapeError(f"(..., 2) touch pixels expected, got {tuple(arr.shape)}")
    flat = arr.reshape(-1, 2)
    out = np.asarray(fn(model, pad_rows(flat)))[: len(flat)]
    return jax.device_put(out.reshape(*arr.shape[:-1], *out.shape[1:]))


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in np.ravel(p)) + ")"


@dataclasses.dataclass(frozen=True)
class InputDomain:
    """Where a model's input is valid.

    Attributes:
        resolution_px: (width, height) of the screen; a pixel is on it when ``0 <= x < width``
            and ``0 <= y < height``.
        area_px: (k, 2) vertices of the calibrated area, a convex polygon in pixels, counter-
            clockwise (the convex hull of the training touches).
        margin_px: how far outside the area a pixel may lie and still count as inside.
    """

    resolution_px: tuple[int, int]
    area_px: np.ndarray
    margin_px: float = 0.0

    def __post_init__(self):
        area = np.asarray(self.area_px, dtype=float)
        if area.ndim != 2 or area.shape[1] != 2 or len(area) < 3:
            raise ShapeError(f"area_px must be (k >= 3, 2) polygon vertices, got {area.shape}")
        object.__setattr__(self, "area_px", area)
        object.__setattr__(self, "resolution_px", tuple(int(v) for v in self.resolution_px))

    @classmethod
    def from_touches(cls, px, resolution_px, margin_px: float = 0.0) -> InputDomain:
        """The domain of a model trained on touches ``px`` (n, 2) (non-finite rows skipped)."""
        px = np.asarray(px, dtype=float).reshape(-1, 2)
        px = px[np.all(np.isfinite(px), axis=1)]
        try:
            hull = ConvexHull(px)
        except (QhullError, ValueError) as exc:
            raise InvalidValueError(
                f"the {len(px)} training touches span no area (need 3 not on one line): {exc}"
            ) from None
        return cls(tuple(resolution_px), px[hull.vertices], margin_px)  # 2-D hulls are CCW

    def to_dict(self) -> dict:
        return {
            "resolution_px": list(self.resolution_px),
            "area_px": self.area_px.tolist(),
            "area": "convex hull of the training touches",
        }

    @classmethod
    def from_dict(cls, d: dict, margin_px: float = 0.0) -> InputDomain:
        return cls(tuple(d["resolution_px"]), np.asarray(d["area_px"], float), margin_px)

    def with_margin(self, margin_px: float) -> InputDomain:
        if not margin_px >= 0:
            raise InvalidValueError(f"margin_px must be >= 0 [px], got {margin_px}")
        return dataclasses.replace(self, margin_px=float(margin_px))

    # -- jittable ----------------------------------------------------------------------------
    def _edge_distance(self, px):
        """Signed distance (..., k) of ``px`` inside each edge of the area [px]."""
        return _edge_distance(self.area_px, px)

    def on_screen(self, px):
        """Bool (...,): finite and on the screen."""
        return _on_screen(self.resolution_px, check_px_shape(px))

    def contains(self, px):
        """Bool (...,): finite, on the screen and inside the calibrated area (jit/vmap-able:
        use it to mask a jitted predictor's answers)."""
        return _contains(self.area_px, self.resolution_px, self.margin_px, check_px_shape(px))

    # -- host --------------------------------------------------------------------------------
    def check(self, px) -> np.ndarray:
        """``px`` as a float array (..., 2) after checking every value on the host; raises
        :class:`~jaxcal.errors.InvalidValueError` naming the first bad pixel and the valid
        range for NaN/inf, pixels off the screen and pixels outside the calibrated area."""
        if isinstance(px, jax.core.Tracer):
            raise InvalidValueError(
                "a checked predictor checks values on the host and cannot run inside jax.jit, "
                "vmap or grad; use load_predictor(path) there, with predict.domain.contains(px) "
                "as a jittable mask"
            )
        arr = np.asarray(check_px_shape(px), dtype=float)
        n = arr[..., 0].size

        def first(bad, what, valid):
            idx = np.argwhere(bad)[0]
            where = f" at index {tuple(int(i) for i in idx)}" if arr.ndim > 1 else ""
            raise InvalidValueError(
                f"{int(bad.sum())} of {n} touch pixels {what}: {_fmt(arr[tuple(idx)])}{where}; "
                f"{valid}"
            )

        finite = np.all(np.isfinite(arr), axis=-1)
        if not finite.all():
            first(~finite, "are NaN or inf", "touch pixels must be finite")
        w, h = self.resolution_px
        on, inside = self._host_masks(arr)
        if not on.all():
            first(~on, f"lie off the {w} x {h} screen", f"valid: 0 <= x < {w}, 0 <= y < {h}")
        if not inside.all():
            lo, hi = self.area_px.min(axis=0), self.area_px.max(axis=0)
            first(
                ~inside,
                "lie outside the calibrated area",
                f"the model is calibrated on the convex hull of its training touches "
                f"({len(self.area_px)} vertices, x {lo[0]:.0f}..{hi[0]:.0f}, "
                f"y {lo[1]:.0f}..{hi[1]:.0f} px, margin {self.margin_px:g} px) and "
                "extrapolates outside it",
            )
        return arr

    def _host_masks(self, arr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`on_screen` and :meth:`contains` of host pixels, in one jitted program per
        :func:`~jaxcal.kinematics.batching.batch_class` (``fine``) of their count."""
        flat = host_array(arr).reshape(-1, 2)
        masks = _host_masks(self.area_px, pad_rows(flat), self.resolution_px, self.margin_px)
        return tuple(np.asarray(m)[: len(flat)].reshape(arr.shape[:-1]) for m in masks)


def _edge_distance(area_px, px):
    a = jnp.asarray(area_px, px.dtype)
    e = jnp.roll(a, -1, axis=0) - a
    n = jnp.stack([-e[:, 1], e[:, 0]], axis=-1) / jnp.linalg.norm(e, axis=-1)[:, None]
    return jnp.sum((px[..., None, :] - a) * n, axis=-1)


def outside_distance(area_px, px):
    """Distance (...,) [px] of ``px`` (..., 2) from the counter-clockwise convex polygon
    ``area_px`` (k, 2): 0 inside it, else to its nearest edge. Pure JAX."""
    a = jnp.asarray(area_px, px.dtype)
    e = jnp.roll(a, -1, axis=0) - a  # (k, 2) edges
    d = px[..., None, :] - a  # (..., k, 2)
    t = jnp.clip(jnp.sum(d * e, axis=-1) / jnp.sum(e * e, axis=-1), 0.0, 1.0)
    gap = jnp.linalg.norm(d - t[..., None] * e, axis=-1).min(axis=-1)
    inside = jnp.all(_edge_distance(a, px) >= 0.0, axis=-1)
    return jnp.where(inside, 0.0, gap)


def _on_screen(resolution_px, px):
    w, h = resolution_px
    x, y = px[..., 0], px[..., 1]
    return (x >= 0) & (x < w) & (y >= 0) & (y < h)


def _contains(area_px, resolution_px, margin_px, px):
    px = px.astype(jnp.result_type(px.dtype, jnp.float32))
    # a training touch on the hull's edge is inside, whatever the rounding
    inside = jnp.all(_edge_distance(area_px, px) >= -(margin_px + _EDGE_TOL_PX), axis=-1)
    return _on_screen(resolution_px, px) & inside


@functools.partial(jax.jit, static_argnames=("resolution_px", "margin_px"))
def _host_masks(area_px, px, resolution_px, margin_px):
    return _on_screen(resolution_px, px), _contains(area_px, resolution_px, margin_px, px)
