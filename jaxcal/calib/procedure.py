"""The calibration procedure: the paper's steps 1-5 as host code driving an ``Arm`` and a
``Touchscreen`` (step 6, training the next model, is :mod:`jaxcal.models`).

Order of execution: the screen is located first (step 2: the workspace is a set of *screen
pixels*, which needs the pixel map), then the workspace (step 1), the height grid (step 3), the
targets (step 4) and the touches (step 5) with M1 built from the located screen and the grid.

Every exchange with the hardware goes through :class:`jaxcal.calib.journal.JournaledIO`: the
run folder's journal holds all of it, so a killed run resumes exactly (see that module).
Goals and speeds are checked by the ``Arm`` before anything moves (joint limits, speed limits);
IK solutions respect the arm's own limits, and the finger comes down onto the screen from
``hover_m`` above the target.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from jaxcal.backends.base import Arm, Touchscreen
from jaxcal.calib import targets as T
from jaxcal.calib.dataset import CalibrationDataset
from jaxcal.calib.heights import HeightGrid
from jaxcal.calib.journal import JournaledIO
from jaxcal.calib.screen import ScreenFrame, locate_screen
from jaxcal.calib.search import ReferenceSearch, taught_points
from jaxcal.errors import HardwareError, InvalidValueError, check_choice


@dataclasses.dataclass(frozen=True)
class CalibrationConfig:
    """What a calibration run does. Lengths [m], times [s], pixels [px]."""

    duration_s: float = 2.0  # move duration of every touch (1, 2 or 3 s in the paper)
    seed: int = 0  # random targets
    grid_shape: tuple[int, int] = (4, 9)  # height grid nodes along simulator x, y (paper: 4 x 9)
    line_counts: tuple[int, ...] = (11, 11, 18, 18, 12, 12, 12)  # see targets.line_targets
    random_per_quadrant: int = 30  # paper: 120 random targets
    n_edge: int = 0  # edge targets (the paper's M1 set has none)
    hover_m: float = 0.05  # approach height above a target (the finger comes down from it)
    step_m: float = 0.001  # height-grid descent step
    start_above_m: float = 0.01  # descents start this far above the located plane
    max_press_m: float = 0.015  # ... and end this far below it (a miss if still no touch)
    #: a node's height is the contact z minus this: gear play makes the contact height of one
    #: descent reproducible only to about +-2 mm (twin), so a target exactly at it can miss
    press_m: float = 0.006
    min_clearance_m: float = 0.004  # palm and wrist at least this far above the finger pad
    step_duration_s: float = 0.2  # one descent step
    step_wait_s: float = 0.1  # wait for a touch after each descent step
    #: reference points (auto mode, jaxcal.calib.search): the first descent's window reaches this
    #: far below the guessed plane, later ones this far above and below the plane found so far
    search_m: float = 0.04
    search_step_m: float = 0.002  # ... in these steps
    #: the farthest the glass may lie from the guessed plane: the search never sends the finger
    #: more than this below (or starts it more than this, plus 1 cm, above) the guessed plane
    search_max_m: float = 0.12
    search_inward_px: float = 120.0  # the search's pixel step inward (and sideways)
    #: a search descent stops when the arm read back lags the command by this much more than it
    #: did before in that descent (the finger rests on something that reports no touch)
    search_block_m: float = 0.005
    touch_wait_s: float = 0.5  # wait for the touch after a move has ended
    reference: str = "auto"  # how the finger reaches the reference points: auto | teach
    #: reference points (auto mode aims at these pixels of the screen guess); empty: three edge
    #: points of the guessed reachable area, as the paper did (the largest triangle in it)
    reference_px: tuple[tuple[float, float], ...] = ()
    n_reference: int = 3  # teach mode: how many points the user touches
    #: the touch move: "vertical": to the pose above the target first, then down onto it in
    #: duration_s; or "direct": from the lift pose above the previous target straight to the
    #: goal in one move (the finger meets the glass while it still travels: on the twin M1's
    #: error grows to about 5 cm)
    approach: str = "vertical"
    workspace_step_px: float = 40.0
    margin_px: float = 60.0  # targets keep this far inside the workspace and the panel

    def __post_init__(self):
        check_choice("reference mode", self.reference, ("auto", "teach"))
        positive = (
            "duration_s",
            "hover_m",
            "step_m",
            "step_duration_s",
            "touch_wait_s",
            "step_wait_s",
            "search_m",
            "search_step_m",
            "search_inward_px",
            "search_block_m",
            "workspace_step_px",
        )
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidValueError(f"CalibrationConfig.{name} must be > 0, got {v}")
        if not self.search_max_m >= self.search_m:
            raise InvalidValueError(
                f"search_max_m must be >= search_m ({self.search_m}), got {self.search_max_m}"
            )
        if self.max_press_m < 0 or self.start_above_m < 0 or self.press_m < 0:
            raise InvalidValueError("start_above_m, max_press_m and press_m must be >= 0")
        if self.reference_px and len(self.reference_px) < 3:
            raise InvalidValueError("reference_px needs at least 3 pixels (or none: edge points)")
        if self.n_reference < 3:
            raise InvalidValueError(f"n_reference must be >= 3, got {self.n_reference}")
        check_choice("approach", self.approach, ("direct", "vertical"))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {
            k: (
                [list(p) for p in v]
                if k == "reference_px"
                else list(v)
                if isinstance(v, tuple)
                else v
            )
            for k, v in d.items()
        }

    @classmethod
    def from_dict(cls, d: dict) -> CalibrationConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise InvalidValueError(
                f"unknown calibration settings {sorted(unknown)}; valid: {sorted(fields)}"
            )
        d = dict(d)
        for k in ("grid_shape", "line_counts"):
            if k in d:
                d[k] = tuple(d[k])
        if "reference_px" in d:
            d["reference_px"] = tuple(tuple(p) for p in d["reference_px"])
        return cls(**d)


#: a descent (reference points, height grid) starts from this far above its first step [m]
DESCENT_CLEARANCE_M = 0.01
#: IK residual [m] below which a point counts as reached (workspace, retries)
WORKSPACE_TOL_M = 5e-4
_SOLVERS: dict = {}


def hand_clearance(robot, q) -> np.ndarray:
    """How far [m] the lowest point of the hand's other parts (palm, wrist, lower arm) lies
    above the lowest point of the finger pad, nominal geometry, per configuration (n, 6)."""
    import mujoco

    m = robot.mj_model
    d = mujoco.MjData(m)
    ids = [
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        for n in ("right_palm", "right_wrist", "right_lower_arm")
    ]
    pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "right_index_pad")
    q = np.atleast_2d(q)
    out = np.empty(len(q))
    for k, qk in enumerate(q):
        d.qpos[robot.qpos_adr] = qk
        mujoco.mj_kinematics(m, d)
        low = np.inf
        for g in ids:
            R, size = d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                ext = np.abs(R[2]) @ size
            else:  # capsule along its z
                ext = abs(R[2, 2]) * size[1] + size[0]
            low = min(low, d.geom_xpos[g][2] - ext)
        out[k] = low - (d.geom_xpos[pad][2] - m.geom_size[pad][0])
    return out


#: a solution on the glass that leaves the palm too low is solved again from this many
#: finger-down postures nearest to the target (the nearest acceptable one is kept)
RETRY_STARTS = 8


@dataclasses.dataclass(frozen=True)
class _ProcedureIK:
    solver: object  # jaxcal.IKSolver
    seeds_q: np.ndarray  # (m, 6) finger-down postures
    seeds_tree: object  # scipy cKDTree of their fingertip positions


def _solver(robot, lower, upper) -> _ProcedureIK:
    """The procedure's IK, built and compiled once per robot model and limits in a process:
    position IK within the arm's limits, started from finger-down postures (random
    configurations whose palm and wrist stay 2 cm above the finger pad) and pulled lightly
    toward ``home``, so that solutions keep the finger, not the palm, lowest; those postures
    are also the retry starts of :meth:`Calibration._ik_glass`."""
    from scipy.spatial import cKDTree

    import jaxcal

    m = robot.mj_model
    fingerprint = b"".join(
        np.ascontiguousarray(a).tobytes()
        for a in (m.body_pos, m.body_quat, m.jnt_axis, m.jnt_pos, m.site_pos, m.key_qpos)
    )
    key = (fingerprint, np.asarray(lower).tobytes(), np.asarray(upper).tobytes())
    if key not in _SOLVERS:
        home = np.clip(robot.keyframe("home"), lower, upper)
        table = np.clip(robot.sample_configurations(65536, seed=1), lower, upper)
        table = table[hand_clearance(robot, table) > 0.02]
        fk = jaxcal.ForwardKinematics(robot)
        solver = jaxcal.IKSolver(
            fk,
            jaxcal.IKOptions(rest_gain=0.05),
            rest_q=home,
            limits=(lower, upper),
            start_table=table,
        )
        tips = np.asarray(fk.position(table), dtype=float)
        _SOLVERS[key] = _ProcedureIK(solver, table, cKDTree(tips))
    return _SOLVERS[key]


@dataclasses.dataclass
class CalibrationResult:
    screen: ScreenFrame
    workspace: T.Workspace
    heights: HeightGrid
    height_misses: int
    dataset: CalibrationDataset


class Calibration:
    """One run of the procedure on ``io`` (a :class:`JournaledIO` around the arm and screen).

    Args:
        robot: the simulator's robot model (:func:`jaxcal.load_nico`).
        screen_guess: where the screen roughly is (auto reference mode aims there).
        confirm: teach mode: called with a prompt; returns when the user has placed the finger.
        recorder: a :class:`jaxcal.calib.recording.Recorder` or None.
        progress: called as ``progress(step, done, total)``.
    """

    def __init__(
        self,
        io: JournaledIO,
        robot,
        config: CalibrationConfig,
        meta: dict,
        screen_guess: ScreenFrame | None = None,
        confirm: Callable[[str], None] | None = None,
        recorder=None,
        progress: Callable[[str, int, int], None] | None = None,
    ):
        self.io, self.robot, self.cfg, self.meta = io, robot, config, dict(meta)
        self.arm: Arm = io.arm
        self.screen_dev: Touchscreen = io.screen
        self.home = robot.keyframe("home")
        self._pik = _solver(robot, self.arm.lower, self.arm.upper)
        self.solver = self._pik.solver
        self.fk = self.solver.fk
        self.guess, self.confirm = screen_guess, confirm
        self.rec = recorder
        self.progress = progress or (lambda step, done, total: None)
        if config.reference == "auto" and screen_guess is None:
            raise InvalidValueError("reference mode 'auto' needs a screen_guess (where to aim)")
        if config.reference == "teach" and confirm is None:
            raise InvalidValueError("reference mode 'teach' needs a confirm callback")

    # -- motion helpers ---------------------------------------------------------------------------
    def _ik(self, points, q_init=None):
        res = self.solver.solve(np.asarray(points, float), q_init=q_init)
        return np.asarray(res.q, float), np.asarray(res.residual, float)

    def _ik_glass(self, points):
        """IK for points on (or just above or below) the glass whose solution keeps the finger
        lowest: where the first solution leaves the palm or wrist too low, the point is solved
        again from the ``RETRY_STARTS`` finger-down postures whose fingertip lies nearest, and
        the nearest start that converges with the finger lowest wins (else the first solution
        stays, and the workspace refuses the point)."""
        points = np.asarray(points, float).reshape(-1, 3)
        q, res = map(np.array, self._ik(points))  # writable copies
        bad = np.flatnonzero(~self._finger_lowest(q))
        if len(bad):
            pik = self._pik
            k = min(RETRY_STARTS, len(pik.seeds_q))
            _, idx = pik.seeds_tree.query(points[bad], k=k)
            idx = np.asarray(idx).reshape(len(bad), k)
            n = len(bad) * k
            size = 1 << max(0, (n - 1).bit_length())  # padded: few distinct shapes to compile
            pts = np.repeat(points[bad], k, axis=0)
            qi = pik.seeds_q[idx.ravel()]
            pts = np.r_[pts, np.repeat(pts[:1], size - n, axis=0)]
            qi = np.r_[qi, np.repeat(qi[:1], size - n, axis=0)]
            q2, r2 = self._ik(pts, q_init=qi)
            q2, r2 = q2[:n].reshape(len(bad), k, 6), r2[:n].reshape(len(bad), k)
            good = (r2 < WORKSPACE_TOL_M) & self._finger_lowest(q2.reshape(-1, 6)).reshape(
                len(bad), k
            )
            for row, i in enumerate(bad):
                ok = np.flatnonzero(good[row])
                if len(ok):
                    q[i], res[i] = q2[row, ok[0]], r2[row, ok[0]]
        return q, res

    def workspace(self, frame: ScreenFrame, hover_m: float) -> T.Workspace:
        """Step 1 on ``frame``: reachable, within limits, only the finger meeting the glass."""
        return T.compute_workspace(
            self.solver,
            frame,
            hover_m,
            self.cfg.workspace_step_px,
            tol_m=WORKSPACE_TOL_M,
            accept=self._finger_lowest,
            solve_glass=self._ik_glass,
        )

    def _finger_lowest(self, q) -> np.ndarray:
        """Whether only the finger would meet the glass: palm, wrist and lower arm at least
        ``min_clearance_m`` above the finger pad (position-only IK leaves the hand's
        orientation free)."""
        return hand_clearance(self.robot, q) >= self.cfg.min_clearance_m

    def _move(self, q, duration):
        """A move whose duration is stretched to respect the speed limits from where the arm is
        (the first move of a run or after a lift)."""
        q_now = self.io.read_joints()
        need = float(np.max(np.abs(q - q_now) / self.arm.max_speed)) * 1.05
        self.io.move_to(q, max(duration, need))

    def _descend(
        self, point: np.ndarray, normal: np.ndarray, above_m: float, below_m: float, step_m: float
    ):
        """Lower the target from ``above_m`` above ``point`` to ``below_m`` below it in
        ``step_m`` steps until a touch, coming from ``DESCENT_CLEARANCE_M`` above the start.
        Returns (touch or None, the commanded point at the touch, joints read back, IK
        residual)."""
        c = self.cfg
        heights = np.arange(above_m, -below_m - 1e-12, -step_m)
        pts = point + heights[:, None] * normal
        above = point + (above_m + DESCENT_CLEARANCE_M) * normal
        # every step in the finger-down posture found on the glass (no jumps between postures)
        q_glass, _ = self._ik_glass(point[None])
        qs, res = self._ik(np.r_[above[None], pts], q_init=q_glass[0])
        self._move(qs[0], c.duration_s)
        self.io.flush()
        hit = None
        for k in range(1, len(qs)):
            self._move(qs[k], c.step_duration_s)
            touch = self.io.wait_touch(c.step_wait_s)
            if touch is not None:
                hit = (touch, pts[k - 1], self.io.read_joints(), res[k])
                break
        self._move(qs[0], c.step_duration_s * 3)  # lift
        return hit if hit is not None else (None, pts[-1], None, res[-1])

    # -- step 2 -----------------------------------------------------------------------------------
    def reference_pixels(self) -> list:
        """Where the reference points go: the configured pixels, else (auto) the corners of the
        largest triangle in the guessed screen's reachable area, ``margin_px`` inside its edge;
        (teach) ``n_reference`` points the user picks near the edges."""
        c = self.cfg
        if c.reference_px:
            return [tuple(p) for p in c.reference_px]
        if c.reference == "teach":
            return [None] * c.n_reference
        ws = self.workspace(self.guess, c.search_m + DESCENT_CLEARANCE_M)
        return [tuple(p) for p in T.largest_triangle(ws, c.margin_px * 3)]

    def locate(self) -> ScreenFrame:
        """Step 2: touch the reference points (auto: the search of :mod:`jaxcal.calib.search`;
        teach: the user guides the finger) and fit the pixel map to them."""
        refs = self.reference_pixels()
        if self.cfg.reference == "teach":
            px, pts = taught_points(self, refs)
        else:
            px, pts = ReferenceSearch(self, DESCENT_CLEARANCE_M, WORKSPACE_TOL_M).find(refs)
        frame = locate_screen(px, pts, self.screen_dev.resolution_px)
        self.io.log("screen", screen=frame.to_dict(), reference_px=px, reference_m=pts)
        if self.rec:
            self.rec.screen(frame, px, pts)
        return frame

    # -- step 3 -----------------------------------------------------------------------------------
    def measure_heights(self, frame: ScreenFrame, xs, ys, inside=None) -> tuple[HeightGrid, int]:
        """Step 3 at the nodes ``inside`` (default all); the others, and nodes without a touch,
        take their measured neighbours' heights. Returns (grid, nodes measured without touch)."""
        nodes = HeightGrid(xs, ys, np.zeros((len(xs), len(ys)))).nodes()
        inside = np.ones(len(nodes), bool) if inside is None else np.asarray(inside).ravel()
        on_plane = T.plane_points(frame, nodes)
        z = np.full(len(nodes), np.nan)
        c = self.cfg
        for i, p in enumerate(on_plane):
            if inside[i]:
                touch, at, _, _ = self._descend(
                    p, np.array([0.0, 0.0, 1.0]), c.start_above_m, c.max_press_m, c.step_m
                )
                if touch is not None:
                    z[i] = at[2] - c.press_m
                self.io.log(
                    "height", node=i, xy=nodes[i].tolist(), z=None if touch is None else z[i]
                )
            self.progress("heights", i + 1, len(nodes))
        misses = int((np.isnan(z) & inside).sum())
        grid = HeightGrid.filled(xs, ys, z.reshape(len(xs), len(ys)))
        if self.rec:
            self.rec.heights(grid, np.isnan(z).reshape(grid.shape))
        return grid, misses

    # -- step 4 -----------------------------------------------------------------------------------
    def make_targets(self, area: T.TestingArea, grid: HeightGrid) -> list[tuple[str, np.ndarray]]:
        rng = np.random.default_rng(self.cfg.seed)
        nodes_px = self.frame_px(grid)
        sets = [("grid", nodes_px[area.inside(nodes_px)])]
        # lines across the grid's rectangle, kept where they cross the testing area
        sets += [
            (n, px[area.inside(px)])
            for n, px in T.line_targets(area, grid.xs, grid.ys, self.cfg.line_counts)
        ]
        sets += T.random_targets(area, self.cfg.random_per_quadrant, rng)
        if self.cfg.n_edge:
            sets.append(("edge", T.edge_targets(area, self.cfg.n_edge, rng)))
        for _, px in sets:
            area.workspace.check(px)
        return sets

    def frame_px(self, grid: HeightGrid) -> np.ndarray:
        return self._frame.to_px(T.plane_points(self._frame, grid.nodes()))

    # -- step 5 -----------------------------------------------------------------------------------
    def touch_all(self, model, sets) -> list[dict]:
        """Touch every target of ``sets`` with ``model`` (pixels -> simulator target)."""
        names = np.concatenate([[name] * len(px) for name, px in sets])
        px = np.concatenate([px for _, px in sets]).astype(float)
        c_s = np.asarray(model(px), float)
        j_s, res = self._ik_glass(c_s)
        q_above, _ = self._ik(c_s + np.array([0.0, 0.0, self.cfg.hover_m]), q_init=j_s)
        records = []
        for i in range(len(px)):
            records.append(self.touch_one(i, names[i], px[i], c_s[i], j_s[i], q_above[i], res[i]))
            self.progress("touch", i + 1, len(px))
        return records

    def touch_one(self, index, name, target_px, c_s, j_s, q_above, ik_res) -> dict:
        c = self.cfg
        wall_start = time.time()
        status, touch, j_r = "touch", None, np.full(6, np.nan)
        try:
            if c.approach == "vertical":
                self._move(q_above, c.duration_s)
            self.io.flush()
            self._move(j_s, c.duration_s)  # the touch: down onto the screen
            touch = self.io.wait_touch(c.touch_wait_s)
            j_r = self.io.read_joints()
            self._move(q_above, c.step_duration_s * 3)  # lift off
        except HardwareError as e:
            status = "timeout"
            self.meta.setdefault("errors", []).append(f"touch {index}: {e}")
        if status == "touch" and touch is None:
            status = "miss"
        record = {
            "index": int(index),
            "set": str(name),
            "status": status,
            "target_px": np.asarray(target_px).tolist(),
            "c_s": np.asarray(c_s).tolist(),
            "j_s": np.asarray(j_s).tolist(),
            "j_r": [None if not np.isfinite(x) else float(x) for x in j_r],
            "c_r": None if touch is None else [touch.px, touch.py],
            "duration_s": c.duration_s,
            "ik_residual_m": float(ik_res),
            "t_touch_s": None if touch is None else touch.t,
            "wall_start": wall_start,
            "wall_end": time.time(),
        }
        self.io.log("touch", durable=True, record=record)
        if self.rec:
            self.rec.touch(record, self._frame)
        return record

    # -- all --------------------------------------------------------------------------------------
    def run(self) -> CalibrationResult:
        from jaxcal.models.m1 import M1

        self._frame = frame = self.locate()
        ws = self.workspace(frame, self.cfg.hover_m)
        area = T.testing_area(ws, frame, self.cfg.margin_px)
        self.io.log("workspace", polygon_px=ws.polygon_px.tolist())
        if self.rec:
            self.rec.workspace(ws, frame)
        xs, ys, inside = T.height_grid_nodes(area, *self.cfg.grid_shape)
        grid, misses = self.measure_heights(frame, xs, ys, inside)
        sets = self.make_targets(area, grid)
        if self.rec:
            self.rec.targets(sets, frame)
        model = M1.from_calibration(frame, grid)
        records = self.touch_all(model, sets)
        meta = dict(
            self.meta,
            screen=frame.to_dict(),
            heights=grid.to_dict(),
            height_misses=misses,
            workspace_polygon_px=ws.polygon_px.tolist(),
            quadrant_split_xy=area.split_xy.tolist(),
            config=self.cfg.to_dict(),
        )
        ds = CalibrationDataset.from_records(meta, records)
        return CalibrationResult(frame, ws, grid, misses, ds)
