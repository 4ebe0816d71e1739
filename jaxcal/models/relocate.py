"""Re-locating a moved touchscreen: the same model, a few touches of the screen where it now stands.

A screen moved in front of the same arm changes only the pixel -> world map: the panel turns and
slides in its plane (and may sit higher or lower). For any model kind the moved screen's
predictor is therefore

    C_S(px) = model(T(px)) + (0, 0, dz_m)
    T(px) = R(angle_rad) S (px - centre_px) + centre_px + shift_px

``T`` maps a pixel of the screen where it stands now to the pixel the screen reported at that
physical point where the model was trained. ``S`` (``stretch``, symmetric positive definite) is
the identity for a rigid motion of pixel coordinates (three unknowns; ``dz_m`` a fourth, fitted
only from targets with a recorded z), ``s I`` for a similarity (four) and any such matrix for an
affine map (six): ``R S`` is the polar decomposition of the map's linear part, so every affine
map that does not mirror the screen has this form. A rotation of pixel coordinates is a rotation
of the panel only where its pixels are square: the NICO panel's pitch fitted on the real touches
is 0.2479 x 0.2477 mm (``jaxcal/backends/twin/profiles/nico_default.toml``), equal within 0.1 %,
which distorts a turn of 10 deg by under 0.1 mm across the panel. A stretch away from the
identity is therefore not the panel's: it is what else changed between sessions, taken up by
the same map (on the real NICO's moved sessions the best affine map of each session's touches
stretches the trained model's pixels by 7-82 % along one direction; :mod:`jaxcal.bench.relocate`).

:func:`jaxcal.models.relocate_fit.fit_relocation` fits ``T`` through any jitted, differentiable
predictor; :func:`jaxcal.runs.relocation.relocate_model` writes a copy of a model file whose
header records it, which :func:`jaxcal.models.io.load_predictor` applies."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.models.inputs import InputDomain, check_px_shape


@jax.jit  # one compilation per shape where it runs eagerly (Relocation.apply_px)
def move_px(linear, shift, centre, px):
    """linear (px - centre) + centre + shift for px (..., 2), ``linear`` (2, 2)."""
    return jnp.einsum("ij,...j->...i", linear, px - centre) + centre + shift


def turn(angle) -> np.ndarray:
    """The rotation matrix R(angle) (2, 2), from +x towards +y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def _vec2(name, v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ShapeError(f"Relocation.{name} must be 2 finite numbers [px], got {v!r}")
    return a


def _stretch(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise ShapeError(f"Relocation.stretch must be a finite (2, 2) matrix, got {v!r}")
    if abs(a[0, 1] - a[1, 0]) > 1e-9 * max(1.0, np.abs(a).max()):
        raise InvalidValueError(f"Relocation.stretch must be symmetric, got {a.tolist()}")
    a = (a + a.T) / 2
    if np.linalg.eigvalsh(a)[0] <= 0:
        raise InvalidValueError(
            f"Relocation.stretch must be positive definite (a map that folds or mirrors the "
            f"screen is no move of it), got {a.tolist()}"
        )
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
        stretch: (2, 2) symmetric positive definite, applied before the turn (identity: a
            rigid move).
    """

    angle_rad: float = 0.0
    shift_px: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    centre_px: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    dz_m: float = 0.0
    stretch: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(2))

    def __post_init__(self):
        for name in ("angle_rad", "dz_m"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise InvalidValueError(f"Relocation.{name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "shift_px", _vec2("shift_px", self.shift_px))
        object.__setattr__(self, "centre_px", _vec2("centre_px", self.centre_px))
        object.__setattr__(self, "stretch", _stretch(self.stretch))

    @classmethod
    def identity(cls) -> Relocation:  # no move
        return cls()

    @classmethod
    def from_linear(cls, linear, shift_px, centre_px, dz_m: float = 0.0) -> Relocation:
        """The relocation px -> linear (px - centre) + centre + shift: ``linear`` (2, 2) with a
        positive determinant, split into its turn and stretch (polar decomposition)."""
        L = np.asarray(linear, dtype=float)
        if L.shape != (2, 2) or not np.all(np.isfinite(L)) or np.linalg.det(L) <= 0:
            raise InvalidValueError(
                f"a relocation's linear part must be a finite (2, 2) matrix with a positive "
                f"determinant (no mirror image, no fold), got {L.tolist()}"
            )
        u, sig, vt = np.linalg.svd(L)
        rot = u @ vt
        angle = float(np.arctan2(rot[1, 0], rot[0, 0]))
        return cls(angle, shift_px, centre_px, dz_m, vt.T @ np.diag(sig) @ vt)

    @property
    def linear(self) -> np.ndarray:
        """R(angle_rad) S (2, 2): the map's linear part."""
        return turn(self.angle_rad) @ self.stretch

    @property
    def scale(self) -> float:
        """sqrt(det S): the map's change of length (1 for a rigid move)."""
        return float(np.sqrt(np.linalg.det(self.stretch)))

    def apply_px(self, px):
        """T(px): pixels (..., 2) of the screen now -> the model's pixels (..., 2). Pure JAX."""
        px = check_px_shape(px)
        px = px.astype(jnp.result_type(px.dtype, jnp.float32))
        f = lambda a: jnp.asarray(a, px.dtype)  # noqa: E731
        return move_px(f(self.linear), f(self.shift_px), f(self.centre_px), px)

    def inverse(self) -> Relocation:
        """T^-1 (with -dz_m): the model's pixels -> pixels of the screen now."""
        inv = np.linalg.inv(self.linear)
        return Relocation.from_linear(inv, -inv @ self.shift_px, self.centre_px, -self.dz_m)

    def inverse_px(self, px):
        """T^-1: the model's pixels (..., 2) -> pixels of the screen now (..., 2)."""
        return self.inverse().apply_px(px)

    def apply_out(self, c_s):
        """The model's targets (..., 3) [m] with ``dz_m`` added to z."""
        return c_s if self.dz_m == 0.0 else c_s.at[..., 2].add(self.dz_m)

    def then(self, other: Relocation) -> Relocation:
        """This relocation first, ``other`` after it: ``other.apply_px(self.apply_px(px))``
        as one relocation (dz added). A file relocated twice holds ``new.then(old)``."""
        c1, L2 = self.centre_px, other.linear
        shift = L2 @ (c1 + self.shift_px - other.centre_px) + other.centre_px + other.shift_px
        dz = self.dz_m + other.dz_m
        return Relocation.from_linear(L2 @ self.linear, shift - c1, c1, dz)

    def domain(self, domain: InputDomain) -> InputDomain:
        """The model's input domain in pixels of the screen now: the same screen bounds, the
        calibrated area moved by T^-1 (an affine map of positive determinant keeps it a
        counter-clockwise convex polygon, so the check of px against it is the check of T(px)
        against the original)."""
        area = np.asarray(self.inverse_px(domain.area_px), float)
        return dataclasses.replace(domain, area_px=area)

    def to_dict(self) -> dict:
        return {
            "angle_rad": self.angle_rad,
            "shift_px": self.shift_px.tolist(),
            "centre_px": self.centre_px.tolist(),
            "dz_m": self.dz_m,
            "stretch": self.stretch.tolist(),
            "map": "model(R(angle_rad) stretch (px - centre_px) + centre_px + shift_px) "
            "+ (0, 0, dz_m)",
        }

    @classmethod
    def from_dict(cls, d: dict) -> Relocation:
        """From :meth:`to_dict`'s dict (files written before the stretch: the identity)."""
        if not {"angle_rad", "shift_px", "centre_px"} <= set(d):
            raise InvalidValueError(f"a relocation needs angle_rad, shift_px, centre_px: {d}")
        stretch = d.get("stretch", np.eye(2))
        return cls(d["angle_rad"], d["shift_px"], d["centre_px"], d.get("dz_m", 0.0), stretch)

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
