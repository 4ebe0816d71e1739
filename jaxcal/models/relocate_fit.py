"""Fitting a relocation (:mod:`jaxcal.models.relocate`) to touches of the moved screen, and the
rule for which touches to ask for.

:func:`fit_relocation` fits ``T`` through any jitted, differentiable predictor as one of three
transforms (:data:`TRANSFORMS`): ``rigid`` (turn and shift, three unknowns), ``similarity``
(and one scale, four) or ``affine`` (and a symmetric stretch, six). The stretch carries a
Gaussian prior: each entry of ``S - I`` has standard deviation ``stretch_sd``, weighed against
touches that miss by ``miss_sd_mm``; that keeps an affine map from three touches (six equations,
six unknowns, every touch's error taken up) close to a rigid one until more touches say
otherwise. The defaults come from the real NICO's nine moved sessions (each session's all-row
affine relocation of the trained M3 without a prior: the entries of ``S - I`` are 0.29 in root
mean square, and it leaves the touches 2.5-9 mm off on eight of them, 14 mm on the grid session;
:mod:`jaxcal.bench.relocate`, whose curve moves by at most 0.26 mm between ``stretch_sd`` 0.15,
0.3 and 0.6)."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from scipy.spatial import ConvexHull, QhullError

from jaxcal.errors import InvalidValueError, ShapeError, check_choice
from jaxcal.geometry.workspace import largest_triangle_of
from jaxcal.models.relocate import Relocation, move_px

MIN_TOUCHES = 3
WHY_THREE = (
    "two touches already fix the three unknowns (four equations, one to spare: their distance), "
    "but the angle then hangs on a single baseline and an error in either touch goes unseen; "
    "three touches not on one line give two independent baselines and three equations to spare"
)
TRANSFORMS = ("rigid", "similarity", "affine")
N_STRETCH = {"rigid": 0, "similarity": 1, "affine": 3}  # unknowns of S beyond the rigid three
STRETCH_SD = 0.3  # prior sd of each entry of S - I (module docstring)
MISS_SD_MM = 5.0  # the touches' miss the prior is weighed against [mm]


def spanning_touches(px, k: int = MIN_TOUCHES) -> np.ndarray:
    """Indices (k,), ascending, of the touches to re-locate with: for k = 3 the three touches
    (rows of ``px`` (n, 2), NaN rows skipped) spanning the largest triangle (an exact search over
    the corners of their convex hull); for k > 3 corners are added one at a time, each the touch
    that grows the hull's area most (on a tie the one farthest from those chosen)."""
    px = np.asarray(px, dtype=float)
    if px.ndim != 2 or px.shape[1] != 2:
        raise ShapeError(f"touches must be (n, 2) pixels, got {px.shape}")
    if int(k) < MIN_TOUCHES:
        raise InvalidValueError(f"k must be >= {MIN_TOUCHES} touches ({WHY_THREE}), got {k}")
    ok = np.flatnonzero(np.all(np.isfinite(px), axis=1))
    if len(ok) < k:
        raise InvalidValueError(f"{len(ok)} touched rows, {k} needed (rows with NaN skipped)")
    try:
        chosen = [int(i) for i in ok[largest_triangle_of(px[ok])]]
    except (QhullError, ValueError):
        raise InvalidValueError(
            f"the {len(ok)} touches lie on one line: a relocation needs touches spanning an area"
        ) from None
    while len(chosen) < k:
        rest = np.setdiff1d(ok, chosen)
        area = np.array([ConvexHull(px[chosen + [int(i)]]).volume for i in rest])
        gap = np.min(np.linalg.norm(px[rest, None] - px[chosen][None], axis=-1), axis=1)
        best = np.lexsort((-gap, -np.round(area, 6)))[0]
        chosen.append(int(rest[best]))
    return np.sort(np.asarray(chosen))


def _loaded(params, px):
    model, (linear, shift, centre, dz) = params
    return model(move_px(linear, shift, centre, px)).at[..., 2].add(dz)


def _unpack(predict):
    """(static function of (params, px), params): a loaded predictor as its model and relocation
    (arrays), so that one compilation of the fit serves every file of a model's structure."""
    if isinstance(getattr(predict, "model", None), eqx.Module) and hasattr(predict, "relocation"):
        r = predict.relocation or Relocation()
        arrays = (r.linear, r.shift_px, r.centre_px, r.dz_m)
        return _loaded, (predict.model, tuple(jnp.asarray(a) for a in arrays))
    return _Plain(predict), None


@dataclasses.dataclass(frozen=True)
class _Plain:  # any other predictor, a static argument of the fit (hashed as the function)
    predict: object
    __call__ = lambda self, params, px: self.predict(px)  # noqa: E731


def _linear(y, transform: str, r_ref):
    """R S (2, 2) from the fit's unknowns: y[0] the angle as an arc at radius ``r_ref`` [px],
    y[3:] the entries of S - I (similarity: its one scale; affine: a, b, c of [[a, b], [b, c]])."""
    a = y[0] / r_ref
    rot = jnp.array([[jnp.cos(a), -jnp.sin(a)], [jnp.sin(a), jnp.cos(a)]])
    eye = jnp.eye(2, dtype=y.dtype)
    if transform == "rigid":
        return rot
    if transform == "similarity":
        return rot @ (eye * (1.0 + y[3]))
    return rot @ (eye + jnp.array([[y[3], y[4]], [y[4], y[5]]]))


def _prior(y, transform: str):
    """The entries of S - I the prior weighs (similarity: both diagonal ones; affine: all four)."""
    if transform == "similarity":
        return jnp.stack([y[3], y[3]])
    return jnp.stack([y[3], y[4], y[4], y[5]])


@eqx.filter_jit  # arrays traced; the function, the flags and the model's structure static
def _solve(fn, transform, height, tol, params, px, target, sw, centre, r_ref, prior_w):
    """Levenberg-Marquardt from the identity (compiled once per predictor, transform and touch
    count)."""
    ns = N_STRETCH[transform]

    def moved(y):
        return fn(params, move_px(_linear(y, transform, r_ref), y[1:3], centre, px))

    def residuals(y, args):
        out = moved(y)  # y: angle arc [px], shift [px], stretch (unitless), dz [mm]
        r = [((out[:, :2] - target[:, :2]) * 1e3 * sw[:, None]).ravel()]
        if ns:
            r.append(_prior(y, transform) * prior_w)
        if height:
            r.append((out[:, 2] + y[-1] * 1e-3 - target[:, 2]) * 1e3 * sw)
        return jnp.concatenate(r)

    solver = optx.LevenbergMarquardt(rtol=tol, atol=tol, linear_solver=lx.QR())
    y0 = jnp.zeros(3 + ns + int(height), px.dtype)
    sol = optx.least_squares(residuals, solver, y0, None, max_steps=200, throw=False)
    y = sol.value
    linear = _linear(y, transform, r_ref)
    ends = fn(params, jnp.stack([centre, centre + y[1:3]]))
    ok = sol.result == optx.RESULTS.successful
    before = fn(params, px)  # here, not eagerly: an eager model may compile per call (M4's IK)
    return y, linear, ok, sol.stats["num_steps"], moved(y), ends, before


def _check(px, t, height, weights, transform, stretch_sd, miss_sd_mm):
    if px.ndim != 2 or px.shape[1] != 2 or t.shape not in ((len(px), 2), (len(px), 3)):
        raise ShapeError(f"px (n, 2) and targets (n, 2|3) expected; got {px.shape}, {t.shape}")
    check_choice("transform", transform, TRANSFORMS)
    if len(px) < MIN_TOUCHES:
        raise InvalidValueError(
            f"{len(px)} touches given; a relocation needs at least {MIN_TOUCHES}: {WHY_THREE}"
        )
    bad = ~(np.all(np.isfinite(px), 1) & np.all(np.isfinite(t[:, :2]), 1))
    if bad.any():
        raise InvalidValueError(f"touches {np.flatnonzero(bad).tolist()} are NaN or inf")
    if height and (t.shape[1] < 3 or not np.all(np.isfinite(t[:, 2]))):
        raise InvalidValueError(
            "height needs the targets' z, which these data do not record (fit without height)"
        )
    w = np.ones(len(px)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(px),) or not np.all(np.isfinite(w) & (w >= 0)) or (w > 0).sum() < 3:
        raise InvalidValueError(f"weights must be (n,) >= 0 with >= 3 positive, got {w}")
    for name, v in (("stretch_sd", stretch_sd), ("miss_sd_mm", miss_sd_mm)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise InvalidValueError(f"{name} must be a positive number (or None), got {v}")
    return w


def fit_relocation(
    predict,
    px,
    targets,
    *,
    transform: str = "rigid",
    height: bool = False,
    weights=None,
    stretch_sd: float | None = STRETCH_SD,
    miss_sd_mm: float = MISS_SD_MM,
):
    """(Relocation, report): the pixel map T (a ``transform`` of :data:`TRANSFORMS`; with
    ``height`` also dz) for which ``predict(T(px))`` best meets ``targets``: ``predict`` a
    jitted, differentiable px (..., 2) -> C_S (..., 3) [m] (e.g. a loaded predictor), ``px``
    (n >= 3, 2) touches of the moved screen [px], ``targets`` (n, 2|3) the simulator targets that
    produced them [m] (z used only with ``height``), ``weights`` (n,) >= 0 (default 1);
    ``stretch_sd`` and ``miss_sd_mm`` the stretch's prior (module docstring; ``stretch_sd=None``:
    none, the stretch then needs the touches alone to fix it).

    Least squares of the x, y (and z) misses in mm, Levenberg-Marquardt (optimistix) from the
    identity, Jacobians by autodiff through ``predict``; the rotation centre is the touches'
    mean. Report: ``residual_mm`` (n,) each touch's x, y miss after the fit, ``before_mm``
    without relocation, ``residual_z_mm`` (with ``height``), ``transform``, ``angle_deg``,
    ``shift_px``, ``shift_mm`` (the centre pixel's move in simulator x, y), ``stretch`` (2, 2),
    ``scale``, ``converged``, ``steps``. A fit whose stretch folds or mirrors the screen is an
    error that names the way out (more touches, a prior, a simpler transform)."""
    px = np.asarray(px, dtype=float)
    t = np.asarray(targets, dtype=float)
    w = _check(px, t, height, weights, transform, stretch_sd, miss_sd_mm)
    dtype = jnp.result_type(float)
    centre = px.mean(axis=0)
    r_ref = max(float(np.sqrt(np.mean(np.sum((px - centre) ** 2, axis=1)))), 1.0)
    tz = np.c_[t[:, :2], t[:, 2] if height else np.zeros(len(t))]
    tol = 1e-10 if dtype == jnp.float64 else 1e-6
    prior_w = 0.0 if stretch_sd is None else miss_sd_mm / stretch_sd
    fn, params = _unpack(predict)
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    args = (f(px), f(tz), f(np.sqrt(w)), f(centre), f(r_ref), f(prior_w))
    out = _solve(fn, transform, height, tol, params, *args)
    y, linear, moved, ends = (np.asarray(a, float) for a in (out[0], out[1], out[4], out[5]))
    dz = y[-1] * 1e-3 if height else 0.0
    try:
        reloc = Relocation.from_linear(linear, y[1:3], centre, dz)
    except InvalidValueError:
        raise InvalidValueError(
            f"the {transform} fit to {len(px)} touches folds or mirrors the screen (linear part "
            f"{linear.round(3).tolist()}): give more touches spread over the screen, a prior "
            "(stretch_sd) or a simpler transform (rigid)"
        ) from None
    before = np.asarray(out[6], float)
    report = {
        "n_touches": len(px),
        "transform": transform,
        "height": height,
        "angle_deg": float(np.degrees(reloc.angle_rad)),
        "shift_px": reloc.shift_px.tolist(),
        "shift_mm": ((ends[1, :2] - ends[0, :2]) * 1e3).tolist(),
        "stretch": reloc.stretch.tolist(),
        "scale": reloc.scale,
        "dz_mm": reloc.dz_m * 1e3,
        "residual_mm": (np.linalg.norm(moved[:, :2] - t[:, :2], axis=1) * 1e3).tolist(),
        "before_mm": (np.linalg.norm(before[:, :2] - t[:, :2], axis=1) * 1e3).tolist(),
        "residual_z_mm": ((moved[:, 2] + reloc.dz_m - t[:, 2]) * 1e3).tolist() if height else None,
        "converged": bool(out[2]),
        "steps": int(out[3]),
    }
    return reloc, report
