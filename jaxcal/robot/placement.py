"""Where to put a touchscreen in front of an arm: :func:`place_screen` tries standard panels at
places in front of the base (along +x, lying flat, the long side across), lowest first (on the
arm's own table), and keeps the largest panel whose every point the procedure's IK reaches with
the tool lowest, placed where the joints stay farthest inside their limits. ``jaxcal robot
init`` writes the result as the description's ``[screen]``.

The panels are common laptop and tablet panels; their pixel pitch is their active width over
their horizontal resolution (15.6" FHD: 344.2 mm / 1920 px)."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.errors import InvalidValueError
from jaxcal.kinematics.reach import WORKSPACE_TOL_M, FingerReach


@dataclasses.dataclass(frozen=True)
class Panel:
    name: str
    resolution_px: tuple[int, int]
    pixel_pitch_mm: float

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the active area [m]."""
        w, h = self.resolution_px
        return w * self.pixel_pitch_mm * 1e-3, h * self.pixel_pitch_mm * 1e-3


#: largest first
PANELS = (
    Panel('15.6" FHD', (1920, 1080), 0.17925),
    Panel('13.3" FHD', (1920, 1080), 0.153),
    Panel('10.1" WXGA', (1280, 800), 0.1695),
    Panel('7" WSVGA', (1024, 600), 0.1506),
)
#: the least margin [deg] a placement leaves the joints inside their limits to be taken
MIN_MARGIN_DEG = 4.0
#: the glass's near edge lies this share of the arm's reach in front of the base at least: the
#: arm does not fold against itself or its base to reach it
NEAR_EDGE = 0.25


@dataclasses.dataclass(frozen=True)
class Placement:
    """A panel and where its glass's centre lies in the base frame [m], the joints' least
    margin inside their limits over its points [deg], and how many places were tried."""

    panel: Panel
    center_m: tuple[float, float, float]
    margin_deg: float
    tried: int


def _points(panel: Panel, center, nx: int = 7, ny: int = 4) -> np.ndarray:
    """An ``nx`` x ``ny`` grid over the glass (long side along y, across the arm)."""
    w, h = panel.size_m
    xs = np.linspace(-h / 2, h / 2, ny)
    ys = np.linspace(-w / 2, w / 2, nx)
    return np.array([[center[0] + x, center[1] + y, center[2]] for x in xs for y in ys])


def place_screen(reach: FingerReach, surface_z=None, n_x: int = 12) -> Placement:
    """The largest of :data:`PANELS` the arm reaches all over (see the module docstring):
    centres along +x from the base out to the arm's reach, the glass at the heights
    ``surface_z`` [m] (default: a few from the base's height up); refused when no panel fits."""
    robot = reach.robot
    lower, upper = reach.solver.lower, reach.solver.upper  # the limits the IK keeps to
    tips = np.asarray(reach.fk.position(robot.sample_configurations(2048, seed=3)))
    radius = float(np.max(np.linalg.norm(tips[:, :2], axis=1)))
    if surface_z is None:
        surface_z = 0.02 + radius * np.array([0.0, 0.1, 0.2, 0.3])
    candidates = [
        (panel, (float(x), 0.0, float(z)), k)
        for k, z in enumerate(sorted(surface_z))
        for panel in PANELS
        for x in np.linspace(0.15 * radius, 0.9 * radius, n_x)
        if x - panel.size_m[1] / 2 >= NEAR_EDGE * radius  # clear of the base and the folded arm
    ]
    pts = np.concatenate([_points(p, c) for p, c, _ in candidates])
    q, res = reach.solve_glass(pts)
    ok = (res < WORKSPACE_TOL_M) & reach.finger_lowest(q)
    margin = np.degrees(np.minimum(q - lower, upper - q).min(axis=1))
    per = len(pts) // len(candidates)
    best = None
    for k, (panel, centre, height) in enumerate(candidates):
        rows = slice(k * per, (k + 1) * per)
        if not ok[rows].all() or margin[rows].min() < MIN_MARGIN_DEG:
            continue
        score = (-height, -PANELS.index(panel), float(margin[rows].min()))
        if best is None or score > best[0]:
            best = (score, panel, centre)
    if best is None:
        raise InvalidValueError(
            f"no panel of {[p.name for p in PANELS]} is reachable all over with the tool lowest "
            f"in front of the arm (tried {len(candidates)} places within {radius:.2f} m); place "
            "the screen by hand in the description's [screen]"
        )
    (_, _, m), panel, centre = best
    return Placement(panel, centre, m, len(candidates))
