"""Step 4 of the procedure: the testing area inside the workspace and the touch targets.

Targets are pixels: the height grid's nodes, lines (diagonals, horizontals, verticals), random
points per quadrant and points along the workspace's edge. Quadrants (the paper's Fig. 5) split
the testing area at its middle in the simulator frame: Q1 and Q2 nearer the robot (smaller x),
Q3 and Q4 farther; Q1 and Q4 on the left (+y, across the body from the right arm), Q2 and Q3 on
the right (-y). Q4 is the farthest from the right shoulder, as in the paper's text.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.errors import InvalidValueError
from jaxcal.geometry.heights import HeightGrid
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.geometry.workspace import Workspace

QUADRANTS = ("Q1", "Q2", "Q3", "Q4")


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


def spread_targets(ws: Workspace, screen: ScreenFrame, n: int, margin_px: float = 60.0):
    """``n`` pixels spread as evenly as the reachable screen allows (at least ``margin_px``
    inside the workspace's and the panel's edge): farthest-point sampling in simulator x, y
    over a fine grid, starting at the corner farthest from the middle. Deterministic. For a
    refinement, whose parameters the spread of the touches pins down."""
    if n < 1:
        raise InvalidValueError(f"spread_targets needs n >= 1, got {n}")
    w, h = screen.resolution_px
    gx, gy = np.meshgrid(np.linspace(0, w, 97), np.linspace(0, h, 61))
    cand = np.c_[gx.ravel(), gy.ravel()]
    on_panel = np.all((cand >= margin_px) & (cand <= np.array([w, h]) - margin_px), axis=1)
    cand = cand[on_panel & ws.contains(cand, margin_px)]
    if len(cand) < n:
        raise InvalidValueError(
            f"only {len(cand)} reachable points {margin_px:g} px inside the workspace; "
            f"asked for {n} spread targets"
        )
    xy = screen.to_sim(cand)[:, :2]
    first = int(np.argmax(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))
    picked = [first]
    dist = np.linalg.norm(xy - xy[first], axis=1)
    for _ in range(n - 1):
        nxt = int(np.argmax(dist))
        picked.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(xy - xy[nxt], axis=1))
    return cand[np.array(picked)]
