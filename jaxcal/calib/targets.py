"""Steps 1 and 4 of the procedure: the reachable part of the screen and the touch targets.

The workspace is computed by IK over a pixel grid of the located screen: a pixel is reachable
when the fingertip can be put on the screen there *and* above it (the approach height), within
the arm's joint limits. It is reported as a polygon in pixels. Targets are pixels: the height
grid's nodes, lines (diagonals, horizontals, verticals), random points per quadrant and points
along the workspace's edge. Quadrants (the paper's Fig. 5) split the testing area at its middle
in the simulator frame: Q1 and Q2 nearer the robot (smaller x), Q3 and Q4 farther; Q1 and Q4 on
the left (+y, across the body from the right arm), Q2 and Q3 on the right (-y). Q4 is the
farthest from the right shoulder, as in the paper's text.
"""

from __future__ import annotations

import dataclasses
import functools

import contourpy
import numpy as np
from matplotlib.path import Path as MplPath

from jaxcal.calib.heights import HeightGrid
from jaxcal.calib.screen import ScreenFrame
from jaxcal.errors import InvalidValueError

QUADRANTS = ("Q1", "Q2", "Q3", "Q4")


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
            inside &= edge_distance(self.polygon_px, flat) >= margin_px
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


@dataclasses.dataclass(frozen=True)
class TestingArea:
    """Where targets go: an axis-aligned simulator x-y rectangle inside the workspace (at least
    ``margin_px`` from its edge and the panel's), the paper's testing area, split into
    quadrants at its middle."""

    workspace: Workspace
    screen: ScreenFrame
    margin_px: float
    rect_xy: np.ndarray  # (2, 2): rows lower and upper corner, simulator x, y [m]

    @property
    def split_xy(self) -> np.ndarray:
        """Simulator x, y of the quadrants' common corner [m]."""
        return self.rect_xy.mean(axis=0)

    def inside(self, px) -> np.ndarray:
        px = np.asarray(px, float)
        xy = self.screen.to_sim(px)[..., :2]
        tol = 1e-9  # [m]: nodes on the rectangle's edge survive the px <-> m round trip
        in_rect = np.all((xy >= self.rect_xy[0] - tol) & (xy <= self.rect_xy[1] + tol), axis=-1)
        return self._reachable(px) & in_rect

    def _reachable(self, px) -> np.ndarray:
        w, h = self.screen.resolution_px
        on_panel = np.all((px >= self.margin_px) & (px <= np.array([w, h]) - self.margin_px), -1)
        return self.workspace.contains(px, self.margin_px) & on_panel

    def quadrant(self, px) -> np.ndarray:
        """'Q1'..'Q4' per pixel (..., 2)."""
        return quadrant_of(self.screen.to_sim(px)[..., :2], self.split_xy)


def quadrant_of(xy, split_xy) -> np.ndarray:
    """'Q1'..'Q4' of simulator points x, y (..., 2) around the quadrants' corner ``split_xy``."""
    xy = np.asarray(xy, float)
    far = xy[..., 0] >= split_xy[0]
    left = xy[..., 1] >= split_xy[1]
    return np.asarray(QUADRANTS)[np.where(far, np.where(left, 3, 2), np.where(left, 0, 1))]


#: sampling step of the testing-area search over the simulator x-y plane [m]
AREA_STEP_M = 0.0025


def testing_area(ws: Workspace, screen: ScreenFrame, margin_px: float = 60.0) -> TestingArea:
    """The largest x-y rectangle whose every point lies in the workspace, ``margin_px`` inside
    its edges: the reachable part of the screen sampled every ``AREA_STEP_M`` over the simulator
    x-y plane, and the largest all-reachable rectangle of those samples (exact on the samples,
    row by row with a stack over column heights)."""
    probe = ws.grid_px[ws.reachable]
    base = TestingArea(ws, screen, margin_px, np.array([[-np.inf] * 2, [np.inf] * 2]))
    probe = probe[base._reachable(probe)]
    if len(probe) == 0:
        raise InvalidValueError(f"the workspace is narrower than twice the margin {margin_px} px")
    xy = screen.to_sim(probe)[:, :2]
    lo, hi = xy.min(0) - AREA_STEP_M, xy.max(0) + AREA_STEP_M
    xs = np.arange(lo[0], hi[0] + AREA_STEP_M / 2, AREA_STEP_M)
    ys = np.arange(lo[1], hi[1] + AREA_STEP_M / 2, AREA_STEP_M)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = plane_points(screen, np.c_[X.ravel(), Y.ravel()])
    mask = base._reachable(screen.to_px(pts)).reshape(X.shape)
    (i0, i1), (j0, j1) = _largest_rectangle(mask)
    if i1 - i0 < 2 or j1 - j0 < 2:
        raise InvalidValueError("no testing rectangle fits in the reachable part of the screen")
    return TestingArea(ws, screen, margin_px, np.array([[xs[i0], ys[j0]], [xs[i1], ys[j1]]]))


def _largest_rectangle(mask: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
    """Inclusive index ranges (rows, columns) of the largest-area all-True rectangle of a 2-D
    boolean array (((0, -1), (0, -1)) when it has no True)."""
    best, found = -1.0, ((0, -1), (0, -1))
    heights = np.zeros(mask.shape[1], int)
    for i, row in enumerate(mask):
        heights = np.where(row, heights + 1, 0)
        stack: list[int] = []  # columns with increasing heights
        for j in range(len(heights) + 1):
            h = heights[j] if j < len(heights) else 0
            while stack and heights[stack[-1]] >= h:
                top = stack.pop()
                left = stack[-1] + 1 if stack else 0
                height = heights[top]
                # areas in sample spacings: (n - 1) intervals between n samples
                area = max(height - 1, 0) * max(j - 1 - left, 0)
                if height and area > best:
                    best, found = area, ((i - height + 1, i), (left, j - 1))
            stack.append(j)
    return found


def height_grid_nodes(area: TestingArea, nx: int = 4, ny: int = 9):
    """The ``nx`` x ``ny`` node grid over the testing rectangle (the paper's 4 x 9 over its
    testing area): (xs, ys, inside), ``inside`` (nx, ny) the nodes within the area (all of them,
    by construction of the rectangle; kept for callers that pass their own areas)."""
    if nx < 2 or ny < 2:
        raise InvalidValueError(f"the height grid needs at least 2 x 2 nodes, got {nx} x {ny}")
    (x0, y0), (x1, y1) = area.rect_xy
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    nodes = HeightGrid(xs, ys, np.zeros((nx, ny))).nodes()
    inside = area._reachable(area.screen.to_px(plane_points(area.screen, nodes))).reshape(nx, ny)
    return xs, ys, inside


def _plane_z(screen: ScreenFrame, xy: np.ndarray) -> np.ndarray:
    """z of the screen plane above simulator x, y."""
    n = screen.normal
    return screen.origin[2] - ((xy - screen.origin[:2]) @ n[:2]) / n[2]


def plane_points(screen: ScreenFrame, xy: np.ndarray) -> np.ndarray:
    """Simulator points (n, 3) on the screen plane above x, y (n, 2)."""
    xy = np.asarray(xy, float)
    return np.c_[xy, _plane_z(screen, xy)]


def line_targets(
    area: TestingArea, xs: np.ndarray, ys: np.ndarray, counts=(11, 11, 18, 18, 12, 12, 12)
) -> list[tuple[str, np.ndarray]]:
    """Lines over the height grid's rectangle (simulator x, y): two diagonals, two horizontals
    (along y at 1/3 and 2/3 of x), three verticals (along x at 1/4, 1/2, 3/4 of y); 94 points
    by default, which with the 36 grid nodes makes the paper's 130 patterned targets."""
    (x0, x1), (y0, y1) = (xs[0], xs[-1]), (ys[0], ys[-1])
    segs = [
        ("line_diagonal_1", (x0, y0), (x1, y1)),
        ("line_diagonal_2", (x0, y1), (x1, y0)),
        ("line_horizontal_1", (x0 + (x1 - x0) / 3, y0), (x0 + (x1 - x0) / 3, y1)),
        ("line_horizontal_2", (x0 + 2 * (x1 - x0) / 3, y0), (x0 + 2 * (x1 - x0) / 3, y1)),
        ("line_vertical_1", (x0, y0 + (y1 - y0) / 4), (x1, y0 + (y1 - y0) / 4)),
        ("line_vertical_2", (x0, (y0 + y1) / 2), (x1, (y0 + y1) / 2)),
        ("line_vertical_3", (x0, y0 + 3 * (y1 - y0) / 4), (x1, y0 + 3 * (y1 - y0) / 4)),
    ]
    out = []
    for (name, a, b), n in zip(segs, counts):
        t = np.linspace(0.0, 1.0, n)[:, None]
        xy = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
        out.append((name, area.screen.to_px(plane_points(area.screen, xy))))
    return out


def random_targets(
    area: TestingArea, per_quadrant: int, rng: np.random.Generator
) -> list[tuple[str, np.ndarray]]:
    """``per_quadrant`` uniform random pixels in each quadrant of the testing area."""
    w, h = area.screen.resolution_px
    out = []
    for q in QUADRANTS:
        picked = np.zeros((0, 2))
        for _ in range(1000):
            cand = rng.uniform([0, 0], [w, h], size=(256, 2))
            cand = cand[area.inside(cand) & (area.quadrant(cand) == q)]
            picked = np.r_[picked, cand][:per_quadrant]
            if len(picked) == per_quadrant:
                break
        else:
            raise InvalidValueError(f"quadrant {q} of the testing area is empty")
        out.append((f"random_{q}", picked))
    return out


def _inner(area: TestingArea, band_px: float) -> TestingArea:
    """The testing rectangle shrunk by ``band_px`` (in the screen's mean pitch)."""
    d = band_px * float(np.mean(area.screen.pitch_mm)) * 1e-3
    return TestingArea(
        area.workspace, area.screen, area.margin_px, area.rect_xy + np.array([[d, d], [-d, -d]])
    )


def edge_targets(
    area: TestingArea, n: int, rng: np.random.Generator, band_px: float = 40.0
) -> np.ndarray:
    """``n`` random pixels within ``band_px`` inside the testing area's edge: the paper's edge
    points, which need extrapolation beyond patterned training data."""
    w, h = area.screen.resolution_px
    picked = np.zeros((0, 2))
    for _ in range(1000):
        cand = rng.uniform([0, 0], [w, h], size=(512, 2))
        cand = cand[area.inside(cand) & ~_inner(area, band_px).inside(cand)]
        picked = np.r_[picked, cand][:n]
        if len(picked) == n:
            return picked
    raise InvalidValueError("the workspace edge band is empty")


def largest_triangle_of(points: np.ndarray) -> np.ndarray:
    """Indices of the three of ``points`` (n, 2) that span the largest triangle (its corners lie
    on the convex hull)."""
    from scipy.spatial import ConvexHull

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
