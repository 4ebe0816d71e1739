"""The screen frame: touch pixels <-> the simulator frame.

A located screen is an affine map from the panel's pixels to the simulator's screen plane. The
calibration procedure (step 2) brings the fingertip to reference points on the screen; FK of the
read-back joints gives each point's simulator position [m], the screen gives its pixel. The map

    p(px) = origin + px_x * u + px_y * v        (origin, u, v in the simulator frame)

fitted by linear least squares ties pixels to the simulator's screen plane (the paper's "linear
interpolation between the reference points"). Three non-collinear points determine it; more give
a least-squares fit and a residual per point.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.errors import InvalidValueError, ShapeError

#: estimate_frame keeps the scale between two points' pixels and positions within these factors
ESTIMATE_SCALE_RANGE = (0.8, 1.25)


@dataclasses.dataclass(frozen=True)
class ScreenFrame:
    """A located screen: the pixel -> simulator map and how well the reference points fit it.

    Attributes:
        origin: simulator position of pixel (0, 0) [m], (3,).
        u, v: simulator displacement per pixel along px_x and px_y [m/px], (3,) each.
        resolution_px: (width, height) of the panel.
        residual_mm: distance of each reference point from the fitted map [mm], (n,).
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    resolution_px: tuple[int, int]
    residual_mm: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3): rows origin, u, v, so that ``p = [1, px_x, px_y] @ matrix``."""
        return np.stack([self.origin, self.u, self.v])

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the screen plane, pointing up (+z side) [-]."""
        n = np.cross(self.u, self.v)
        n = n / np.linalg.norm(n)
        return n if n[2] >= 0 else -n

    @property
    def pitch_mm(self) -> np.ndarray:
        """Pixel pitch along px_x and px_y [mm/px]."""
        return np.array([np.linalg.norm(self.u), np.linalg.norm(self.v)]) * 1e3

    @property
    def skew_deg(self) -> float:
        """How far the fitted pixel axes are from perpendicular [deg] (0 for a rigid panel)."""
        c = self.u @ self.v / (np.linalg.norm(self.u) * np.linalg.norm(self.v))
        return float(90.0 - np.degrees(np.arccos(np.clip(c, -1, 1))))

    def to_sim(self, px) -> np.ndarray:
        """Pixels (..., 2) -> simulator points on the screen plane (..., 3) [m]."""
        px = np.asarray(px, dtype=float)
        return self.origin + px[..., :1] * self.u + px[..., 1:2] * self.v

    def to_px(self, p) -> np.ndarray:
        """Simulator points (..., 3) [m] -> pixels (..., 2) of their projection on the plane."""
        basis = np.stack([self.u, self.v], axis=1)  # (3, 2)
        return (np.asarray(p, dtype=float) - self.origin) @ np.linalg.pinv(basis).T

    def height_above(self, p) -> np.ndarray:
        """Signed distance of simulator points above the plane [m] (positive: above)."""
        return (np.asarray(p, dtype=float) - self.origin) @ self.normal

    def to_dict(self) -> dict:
        return {
            "origin_m": self.origin.tolist(),
            "u_m_per_px": self.u.tolist(),
            "v_m_per_px": self.v.tolist(),
            "resolution_px": list(self.resolution_px),
            "residual_mm": np.asarray(self.residual_mm).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> ScreenFrame:
        return cls(
            np.asarray(d["origin_m"], float),
            np.asarray(d["u_m_per_px"], float),
            np.asarray(d["v_m_per_px"], float),
            tuple(int(x) for x in d["resolution_px"]),
            np.asarray(d.get("residual_mm", []), float),
        )


def locate_screen(px, points_m, resolution_px: tuple[int, int]) -> ScreenFrame:
    """Fit the pixel -> simulator map to reference points: ``px`` (n, 2) touch pixels and
    ``points_m`` (n, 3) the fingertip's simulator positions (FK of the read-back joints) there.

    Needs at least three points that are not on one line (in pixels)."""
    px = np.asarray(px, dtype=float)
    pts = np.asarray(points_m, dtype=float)
    if px.ndim != 2 or px.shape[1] != 2 or pts.shape != (len(px), 3):
        raise ShapeError(
            f"locate_screen needs px (n, 2) and points_m (n, 3); got {px.shape} and {pts.shape}"
        )
    if len(px) < 3:
        raise InvalidValueError(
            f"locating the screen needs at least 3 reference points, got {len(px)}"
        )
    if not (np.all(np.isfinite(px)) and np.all(np.isfinite(pts))):
        raise InvalidValueError("reference points contain NaN or inf (a missed touch?)")
    A = np.c_[np.ones(len(px)), px]
    # conditioning in pixel units: collinear points make the 2-D pixel spread rank-deficient
    spread = np.linalg.svd(px - px.mean(0), compute_uv=False)
    if spread[-1] < 1e-3 * max(spread[0], 1.0) or spread[-1] < 1.0:
        raise InvalidValueError(
            "the reference points are (nearly) on one line in pixels; use at least three points "
            f"spread over the screen (pixel spread {spread.round(1).tolist()})"
        )
    M, *_ = np.linalg.lstsq(A, pts, rcond=None)
    residual = np.linalg.norm(A @ M - pts, axis=1) * 1e3
    return ScreenFrame(M[0], M[1], M[2], tuple(int(r) for r in resolution_px), residual)


def estimate_frame(guess: ScreenFrame, px, points_m) -> ScreenFrame:
    """The guess moved to agree with the reference points found so far (touch pixels ``px``
    (k, 2), fingertip positions ``points_m`` (k, 3)): with one point, shifted so that its pixel
    maps onto its position (the glass's height and the screen's offset there); with two, also
    turned and scaled about the first so that the second agrees too (the screen's turn, pitch
    and tilt along the line between them, scale within ``ESTIMATE_SCALE_RANGE``). No points: the
    guess."""
    px = np.asarray(px, float).reshape(-1, 2)
    pts = np.asarray(points_m, float).reshape(-1, 3)
    if not len(px):
        return guess
    u, v = guess.u, guess.v
    if len(px) >= 2 and np.linalg.norm(px[1] - px[0]) > 50.0:
        d = px[1] - px[0]
        g, f = u * d[0] + v * d[1], pts[1] - pts[0]
        scale = float(np.clip(np.linalg.norm(f) / np.linalg.norm(g), *ESTIMATE_SCALE_RANGE))
        rot = _rotation_between(g, f)
        u, v = scale * rot @ u, scale * rot @ v
    origin = pts[0] - px[0, 0] * u - px[0, 1] * v
    return ScreenFrame(origin, u, v, guess.resolution_px)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) that turns direction ``a`` into direction ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis, c = np.cross(a, b), float(a @ b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / s**2)
