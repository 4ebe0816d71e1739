"""Re-locating a moved touchscreen: the same model, three touches of the screen where it now stands.

A screen moved in front of the same arm changes only the pixel -> world map: the panel turns and
slides in its plane (and may sit higher or lower). For any model kind the moved screen's
predictor is therefore

    C_S(px) = model(T(px)) + (0, 0, dz_m)
    T(px) = R(angle_rad) (px - centre_px) + centre_px + shift_px

``T`` maps a pixel of the screen where it stands now to the pixel the screen reported at that
physical point where the model was trained: a rigid motion of pixel coordinates, three unknowns
(``dz_m`` a fourth, fitted only from targets with a recorded z). A rotation of pixel coordinates
is a rotation of the panel only where its pixels are square: the NICO panel's pitch fitted on the
real touches is 0.2479 x 0.2477 mm (``jaxcal/backends/twin/profiles/nico_default.toml``), equal
within 0.1 %, which distorts a turn of 10 deg by under 0.1 mm across the panel.

:func:`fit_relocation` fits ``T`` through any jitted, differentiable predictor;
:func:`relocate_model` writes a copy of a model file whose header records it, which
:func:`jaxcal.models.io.load_predictor` applies."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from scipy.spatial import ConvexHull, QhullError

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.geometry.workspace import largest_triangle_of
from jaxcal.models.inputs import InputDomain, check_px_shape

MIN_TOUCHES = 3
WHY_THREE = (
    "two touches already fix the three unknowns (four equations, one to spare: their distance), "
    "but the angle then hangs on a single baseline and an error in either touch goes unseen; "
    "three touches not on one line give two independent baselines and three equations to spare"
)


@jax.jit  # one compilation per shape where it runs eagerly (Relocation.apply_px)
def _move(angle, shift, centre, px):
    """R(angle) (px - centre) + centre + shift for px (..., 2)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    d = px - centre
    turned = jnp.stack([c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1]], axis=-1)
    return turned + centre + shift


def _vec2(name, v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ShapeError(f"Relocation.{name} must be 2 finite numbers [px], got {v!r}")
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Relocation:
    """Where a moved screen's pixels were before it moved (see the module docstring).

    Attributes:
        angle_rad: turn of the pixel coordinates about ``centre_px`` [rad], from +x towards
            +y (clockwise as seen on the screen, whose y points down).
        shift_px: (2,) shift after the turn [px].
        centre_px: (2,) the centre of the turn [px] (a choice: any centre with its own shift
            gives the same map).
        dz_m: added to the model's z [m] (the screen's change of height; 0 when not fitted).
    """

    angle_rad: float = 0.0
    shift_px: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    centre_px: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    dz_m: float = 0.0

    def __post_init__(self):
        for name in ("angle_rad", "dz_m"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise InvalidValueError(f"Relocation.{name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "shift_px", _vec2("shift_px", self.shift_px))
        object.__setattr__(self, "centre_px", _vec2("centre_px", self.centre_px))

    @classmethod
    def identity(cls) -> Relocation:  # no move
        return cls()

    def apply_px(self, px):
        """T(px): pixels (..., 2) of the screen now -> the model's pixels (..., 2). Pure JAX."""
        px = check_px_shape(px)
        px = px.astype(jnp.result_type(px.dtype, jnp.float32))
        f = lambda a: jnp.asarray(a, px.dtype)  # noqa: E731
        return _move(f(self.angle_rad), f(self.shift_px), f(self.centre_px), px)

    def inverse_px(self, px):
        """T^-1: the model's pixels (..., 2) -> pixels of the screen now (..., 2)."""
        back = Relocation(-self.angle_rad, np.zeros(2), self.centre_px)
        return back.apply_px(jnp.asarray(px) - self.shift_px)

    def apply_out(self, c_s):
        """The model's targets (..., 3) [m] with ``dz_m`` added to z."""
        return c_s if self.dz_m == 0.0 else c_s.at[..., 2].add(self.dz_m)

    def then(self, other: Relocation) -> Relocation:
        """This relocation first, ``other`` after it: ``other.apply_px(self.apply_px(px))``
        as one relocation (dz added). A file relocated twice holds ``new.then(old)``."""
        c, s = np.cos(other.angle_rad), np.sin(other.angle_rad)
        turn = np.array([[c, -s], [s, c]])
        c1 = self.centre_px
        shift = turn @ (c1 + self.shift_px - other.centre_px) + other.centre_px + other.shift_px
        return Relocation(self.angle_rad + other.angle_rad, shift - c1, c1, self.dz_m + other.dz_m)

    def domain(self, domain: InputDomain) -> InputDomain:
        """The model's input domain in pixels of the screen now: the same screen bounds, the
        calibrated area moved by T^-1 (a rigid motion keeps it a counter-clockwise convex
        polygon, so the check of px against it is the check of T(px) against the original)."""
        area = np.asarray(self.inverse_px(domain.area_px), float)
        return dataclasses.replace(domain, area_px=area)

    def to_dict(self) -> dict:
        return {
            "angle_rad": self.angle_rad,
            "shift_px": self.shift_px.tolist(),
            "centre_px": self.centre_px.tolist(),
            "dz_m": self.dz_m,
            "map": "model(R(angle_rad) (px - centre_px) + centre_px + shift_px) + (0, 0, dz_m)",
        }

    @classmethod
    def from_dict(cls, d: dict) -> Relocation:
        if not {"angle_rad", "shift_px", "centre_px"} <= set(d):
            raise InvalidValueError(f"a relocation needs angle_rad, shift_px, centre_px: {d}")
        return cls(d["angle_rad"], d["shift_px"], d["centre_px"], d.get("dz_m", 0.0))

    @classmethod
    def from_header(cls, header: dict) -> Relocation | None:
        """The relocation a model file's header records (None where it records none)."""
        d = header.get("relocation")
        return None if d is None else cls.from_dict(d)


def relocated(predict, relocation: Relocation):
    """``predict`` (px (..., 2) -> C_S (..., 3) [m]) for the moved screen: a jitted function
    px -> C_S, pure JAX (composes with the caller's jit, vmap and grad)."""

    @jax.jit
    def moved(px):
        return relocation.apply_out(predict(relocation.apply_px(check_px_shape(px))))

    moved.relocation = relocation
    return moved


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
    model, (angle, shift, centre, dz) = params
    return model(_move(angle, shift, centre, px)).at[..., 2].add(dz)


def _unpack(predict):
    """(static function of (params, px), params): a loaded predictor as its model and relocation
    (arrays), so that one compilation of the fit serves every file of a model's structure."""
    if isinstance(getattr(predict, "model", None), eqx.Module) and hasattr(predict, "relocation"):
        r = predict.relocation or Relocation()
        arrays = (r.angle_rad, r.shift_px, r.centre_px, r.dz_m)
        return _loaded, (predict.model, tuple(jnp.asarray(a) for a in arrays))
    return _Plain(predict), None


@dataclasses.dataclass(frozen=True)
class _Plain:  # any other predictor, a static argument of the fit (hashed as the function)
    predict: object
    __call__ = lambda self, params, px: self.predict(px)  # noqa: E731


@eqx.filter_jit  # arrays traced; the function, the flags and the model's structure static
def _solve(fn, height, tol, params, px, target, sw, centre, r_ref):
    """Levenberg-Marquardt from the identity (compiled once per predictor and touch count)."""

    def residuals(y, args):
        # y: the angle as an arc at the touches' rms radius [px], the shift [px] (and dz [mm])
        out = fn(params, _move(y[0] / r_ref, y[1:3], centre, px))
        r = ((out[:, :2] - target[:, :2]) * 1e3 * sw[:, None]).ravel()
        if not height:
            return r
        return jnp.concatenate([r, (out[:, 2] + y[3] * 1e-3 - target[:, 2]) * 1e3 * sw])

    solver = optx.LevenbergMarquardt(rtol=tol, atol=tol, linear_solver=lx.QR())
    y0 = jnp.zeros(4 if height else 3, px.dtype)
    sol = optx.least_squares(residuals, solver, y0, None, max_steps=200, throw=False)
    y = sol.value
    after = fn(params, _move(y[0] / r_ref, y[1:3], centre, px))  # the report's outputs
    ends = fn(params, jnp.stack([centre, centre + y[1:3]]))
    return y, sol.result == optx.RESULTS.successful, sol.stats["num_steps"], after, ends


def fit_relocation(predict, px, targets, *, height: bool = False, weights=None):
    """(Relocation, report): the rigid pixel motion T (with ``height`` also dz) for which
    ``predict(T(px))`` best meets ``targets``: ``predict`` a jitted, differentiable px (..., 2)
    -> C_S (..., 3) [m] (e.g. a loaded predictor), ``px`` (n >= 3, 2) touches of the moved screen
    [px], ``targets`` (n, 2|3) the simulator targets that produced them [m] (z used only with
    ``height``), ``weights`` (n,) >= 0 (default 1).

    Least squares of the x, y (and z) misses in mm, Levenberg-Marquardt (optimistix) from the
    identity, Jacobians by autodiff through ``predict``; the rotation centre is the touches'
    mean. Report: ``residual_mm`` (n,) each touch's x, y miss after the fit, ``before_mm``
    without relocation, ``residual_z_mm`` (with ``height``), ``angle_deg``, ``shift_px``,
    ``shift_mm`` (the centre pixel's move in simulator x, y), ``converged``, ``steps``."""
    px = np.asarray(px, dtype=float)
    t = np.asarray(targets, dtype=float)
    if px.ndim != 2 or px.shape[1] != 2 or t.shape not in ((len(px), 2), (len(px), 3)):
        raise ShapeError(f"px (n, 2) and targets (n, 2|3) expected; got {px.shape}, {t.shape}")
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
    dtype = jnp.result_type(float)
    centre = px.mean(axis=0)
    r_ref = max(float(np.sqrt(np.mean(np.sum((px - centre) ** 2, axis=1)))), 1.0)
    tz = np.c_[t[:, :2], t[:, 2] if height else np.zeros(len(t))]
    tol = 1e-10 if dtype == jnp.float64 else 1e-6
    fn, params = _unpack(predict)
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    out = _solve(fn, height, tol, params, f(px), f(tz), f(np.sqrt(w)), f(centre), f(r_ref))
    y, moved, ends = (np.asarray(a, float) for a in (out[0], out[3], out[4]))
    reloc = Relocation(y[0] / r_ref, y[1:3], centre, y[3] * 1e-3 if height else 0.0)
    before = np.asarray(fn(params, f(px)), float)
    report = {
        "n_touches": len(px),
        "height": height,
        "angle_deg": float(np.degrees(reloc.angle_rad)),
        "shift_px": reloc.shift_px.tolist(),
        "shift_mm": ((ends[1, :2] - ends[0, :2]) * 1e3).tolist(),
        "dz_mm": reloc.dz_m * 1e3,
        "residual_mm": (np.linalg.norm(moved[:, :2] - t[:, :2], axis=1) * 1e3).tolist(),
        "before_mm": (np.linalg.norm(before[:, :2] - t[:, :2], axis=1) * 1e3).tolist(),
        "residual_z_mm": ((moved[:, 2] + reloc.dz_m - t[:, 2]) * 1e3).tolist() if height else None,
        "converged": bool(out[1]),
        "steps": int(out[2]),
    }
    return reloc, report
