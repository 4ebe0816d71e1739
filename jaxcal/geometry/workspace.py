"""The reachable part of the screen (the procedure's step 1), as geometry: a polygon in pixels
from a mask of reachable grid pixels, the margin tests, the largest triangle inside it.

:func:`compute_workspace` fills the mask by IK over a pixel grid of the located screen (any
solver with ``solve``: the procedure gives its finger reach): a pixel is reachable when the
fingertip can be put on the screen there *and* above it (the approach height), within the arm's
joint limits. The reference points of step 2 are the corners of the largest triangle inside.
"""

from __future__ import annotations

import dataclasses
import functools

import contourpy
import numpy as np
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull, cKDTree

from jaxcal.errors import InvalidValueError
from jaxcal.geometry.screen import ScreenFrame


class OutsideWorkspaceError(InvalidValueError):
    """A target pixel the arm cannot reach."""


@dataclasses.dataclass(frozen=True)
class Workspace:
    """The reachable part of the screen.

    Attributes:
        polygon_px: (k, 2) boundary of the reachable region [px], closed implicitly.
        grid_px: (m, 2) the pixels that were tested; reachable: (m,) bool.
    """

    polygon_px: np.ndarray
    grid_px: np.ndarray
    reachable: np.ndarray

    def contains(self, px, margin_px: float = 0.0) -> np.ndarray:
        """Whether pixels (..., 2) lie inside the polygon, at least ``margin_px`` from its edge,
        and on a reachable grid pixel at least ``margin_px`` from any unreachable one (holes
        inside the outline count)."""
        px = np.asarray(px, dtype=float)
        flat = px.reshape(-1, 2)
        inside = MplPath(self.polygon_px).contains_points(flat)
        if margin_px > 0:
            inside &= far_from_edge(self.polygon_px, flat, margin_px)
        inside &= self._clear_of_holes(flat, margin_px)
        return inside.reshape(px.shape[:-1])

    def _clear_of_holes(self, flat: np.ndarray, margin_px: float) -> np.ndarray:
        xs, ys = self._axes
        step = float(np.diff(xs).mean()) if len(xs) > 1 else 1.0
        mask = self._eroded(int(np.ceil(margin_px / step)))
        i = np.clip(np.rint((flat[:, 1] - ys[0]) / step).astype(int), 0, len(ys) - 1)
        j = np.clip(np.rint((flat[:, 0] - xs[0]) / step).astype(int), 0, len(xs) - 1)
        return mask[i, j]

    @functools.cached_property
    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        return np.unique(self.grid_px[:, 0]), np.unique(self.grid_px[:, 1])

    def _eroded(self, r: int) -> np.ndarray:
        """The reachable mask shrunk by ``r`` grid pixels (a disk), computed once per ``r``
        (the testing-area search asks thousands of times)."""
        from scipy.ndimage import binary_erosion

        cache = self.__dict__.setdefault("_eroded_cache", {})
        if r not in cache:
            xs, ys = self._axes
            mask = self.reachable.reshape(len(ys), len(xs))
            if r > 0:
                yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
                disk = (xx**2 + yy**2) <= r * r
                mask = binary_erosion(mask, structure=disk, border_value=1)
            cache[r] = mask
        return cache[r]

    def check(self, px) -> None:
        """Raise :class:`OutsideWorkspaceError` naming the targets outside the workspace."""
        px = np.atleast_2d(np.asarray(px, dtype=float))
        bad = np.flatnonzero(~self.contains(px))
        if len(bad):
            lo, hi = self.polygon_px.min(0).round(), self.polygon_px.max(0).round()
            raise OutsideWorkspaceError(
                f"{len(bad)} target(s) outside the reachable workspace, e.g. pixel "
                f"{px[bad[0]].round(1).tolist()} (index {int(bad[0])}); the workspace polygon "
                f"spans px_x {lo[0]:.0f}..{hi[0]:.0f}, px_y {lo[1]:.0f}..{hi[1]:.0f} "
                "(Workspace.polygon_px has its exact outline)"
            )

    def to_dict(self) -> dict:
        return {"polygon_px": self.polygon_px.tolist()}


def edge_distance(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance of each point (m, 2) to the closed polygon's boundary (k, 2)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a  # (k, 2)
    ap = pts[:, None, :] - a[None]  # (m, k, 2)
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(pts[:, None, :] - closest, axis=-1).min(axis=1)


def far_from_edge(poly: np.ndarray, pts: np.ndarray, margin: float) -> np.ndarray:
    """Whether each point (m, 2) lies at least ``margin`` from the closed polygon's boundary
    (k, 2): ``edge_distance(poly, pts) >= margin``, measured only where it is in doubt. A point's
    distance to the boundary is at least its distance to the nearest vertex less half the
    longest edge (the nearest point on an edge is within half its length of one of its ends),
    so points farther than that from every vertex are clear without measuring every edge."""
    pts = np.asarray(pts, float)
    half_edge = 0.5 * float(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1).max())
    nearest_vertex = cKDTree(poly).query(pts)[0]
    clear = nearest_vertex - half_edge > margin * (1.0 + 1e-9) + 1e-9  # beyond float doubt
    doubt = ~clear
    clear[doubt] = edge_distance(poly, pts[doubt]) >= margin
    return clear


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _fill_specks(mask: np.ndarray, max_cells: int = 6) -> np.ndarray:
    """Unreachable patches of at most ``max_cells`` grid pixels surrounded by reachable ones are
    IK misses of a start, not obstacles: count them reachable (the touch's own IK decides)."""
    from scipy.ndimage import label

    holes, n = label(~mask)
    out = mask.copy()
    for k in range(1, n + 1):
        cells = holes == k
        touches_border = (
            cells[0].any() or cells[-1].any() or cells[:, 0].any() or cells[:, -1].any()
        )
        if cells.sum() <= max_cells and not touches_border:
            out |= cells
    return out


def workspace_from_mask(xs_px: np.ndarray, ys_px: np.ndarray, reachable: np.ndarray) -> Workspace:
    """The polygon around the largest reachable region of a pixel grid (``reachable`` of shape
    (len(ys_px), len(xs_px))), traced halfway between reachable and unreachable pixels."""
    if not np.any(reachable):
        raise InvalidValueError("no pixel of the screen is reachable: is the screen located right?")
    reachable = _fill_specks(np.asarray(reachable, bool))
    pad = np.pad(reachable.astype(float), 1)
    dx, dy = np.diff(xs_px).mean(), np.diff(ys_px).mean()
    gx = np.r_[xs_px[0] - dx, xs_px, xs_px[-1] + dx]
    gy = np.r_[ys_px[0] - dy, ys_px, ys_px[-1] + dy]
    lines = contourpy.contour_generator(gx, gy, pad).lines(0.5)
    poly = max(lines, key=lambda p: abs(_signed_area(p)))
    X, Y = np.meshgrid(xs_px, ys_px)
    return Workspace(
        poly[:-1] if np.allclose(poly[0], poly[-1]) else poly,
        np.c_[X.ravel(), Y.ravel()],
        reachable.ravel(),
    )


def compute_workspace(
    solver,
    screen: ScreenFrame,
    hover_m: float,
    step_px: float = 40.0,
    tol_m: float = 5e-4,
    accept=None,
    solve_glass=None,
) -> Workspace:
    """Step 1: IK (``solver``, an :class:`jaxcal.IKSolver` with the arm's limits) at every
    ``step_px`` pixel of the panel, on the screen plane and ``hover_m`` above it; ``accept(q)``
    (bool per solution on the plane) can refuse more (e.g. a pose where the palm would meet the
    glass); ``solve_glass(points) -> (q, residual)`` replaces ``solver`` on the plane (e.g. one
    that looks for a posture ``accept`` takes)."""
    w, h = screen.resolution_px
    xs = np.arange(step_px / 2, w, step_px)
    ys = np.arange(step_px / 2, h, step_px)
    X, Y = np.meshgrid(xs, ys)
    px = np.c_[X.ravel(), Y.ravel()]
    on = screen.to_sim(px)
    ok = np.ones(len(px), bool)
    for lift in (0.0, hover_m):
        if lift == 0.0 and solve_glass is not None:
            q, residual = solve_glass(on)
        else:
            res = solver.solve(on + lift * screen.normal)
            q, residual = res.q, res.residual
        ok &= np.asarray(residual) < tol_m
        if accept is not None and lift == 0.0:  # on the glass: where it matters
            ok &= np.asarray(accept(np.asarray(q)), bool)
    return workspace_from_mask(xs, ys, ok.reshape(X.shape))


def largest_triangle_of(points: np.ndarray) -> np.ndarray:
    """Indices of the three of ``points`` (n, 2) that span the largest triangle (its corners lie
    on the convex hull)."""
    points = np.asarray(points, dtype=float)
    hull_idx = ConvexHull(points).vertices
    hull = points[hull_idx]
    best, out = -1.0, None
    for a in range(len(hull)):
        for b in range(a + 1, len(hull)):
            c = np.arange(b + 1, len(hull))
            if len(c) == 0:
                continue
            u, v = hull[b] - hull[a], hull[c] - hull[a]
            area = np.abs(u[0] * v[:, 1] - u[1] * v[:, 0])
            m = int(np.argmax(area))
            if area[m] > best:
                best, out = float(area[m]), hull_idx[[a, b, c[m]]]
    return out


def largest_triangle(ws: Workspace, margin_px: float) -> np.ndarray:
    """Three pixels ``margin_px`` inside the workspace edge spanning the largest triangle: the
    reference points of the paper's screen location ("three reachable edge points")."""
    pts = ws.grid_px[ws.reachable]
    inner = pts[ws.contains(pts, margin_px)]
    if len(inner) < 3:
        raise InvalidValueError(
            f"the reachable area is too small for reference points {margin_px} px inside its edge"
        )
    return inner[largest_triangle_of(inner)]
