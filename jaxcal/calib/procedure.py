"""The calibration procedure: the paper's steps 1-5 as host code driving an ``Arm`` and a
``Touchscreen`` (step 6, training the next model, is :mod:`jaxcal.models`).

Order of execution: the screen is located first (step 2: the workspace is a set of *screen
pixels*, which needs the pixel map), then the workspace (step 1), the height grid (step 3), the
targets (step 4) and the touches (step 5), aimed by the target map the caller passes (M1 in the
paper) built from the located screen and the grid.

Every exchange with the hardware goes through :class:`jaxcal.calib.journal.JournaledIO`: the
run folder's journal holds all of it, so a killed run resumes exactly (see that module). With
``check_every`` the touches repeat a reference touch to notice a screen that moved
(:mod:`jaxcal.calib.checks`).
Goals and speeds are checked by the ``Arm`` before anything moves (joint limits, speed limits);
IK solutions respect the arm's own limits, and the finger comes down onto the screen from
``hover_m`` above the target.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import mujoco
import numpy as np

from jaxcal.backends.base import Arm, Touchscreen
from jaxcal.calib import targets as T
from jaxcal.calib.checks import ScreenCheck
from jaxcal.calib.config import CalibrationConfig as CalibrationConfig
from jaxcal.calib.journal import JournaledIO
from jaxcal.calib.motion import Motion
from jaxcal.calib.search import ReferenceSearch, taught_points
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError, LimitError
from jaxcal.geometry.heights import HeightGrid
from jaxcal.geometry.screen import ScreenFrame, locate_screen
from jaxcal.geometry.workspace import Workspace, compute_workspace, largest_triangle
from jaxcal.kinematics.reach import DESCENT_CLEARANCE_M, WORKSPACE_TOL_M, FingerReach
from jaxcal.robot.description import load_robot

#: The caller's choice of how touch pixels become simulator targets, built from the located
#: screen and the measured height grid: ``target_map(screen, heights)`` returns a function
#: pixels (n, 2) -> simulator targets (n, 3) [m]. The paper's procedure uses M1
#: (``jaxcal.models.m1.M1.from_calibration``).
#: a target the IK misses by more than this is out of reach (noted in the dataset) [m]
UNREACHABLE_M = 0.005

log = logging.getLogger(__name__)

TargetMap = Callable[[ScreenFrame, HeightGrid], Callable[[np.ndarray], np.ndarray]]


def check_target_map(target_map, who: str) -> None:
    """Refuse anything but a callable target map, naming the paper's choice."""
    if not callable(target_map):
        raise InvalidValueError(
            f"{who} needs target_map: a callable (screen, heights) -> (pixels -> simulator "
            f"targets), e.g. jaxcal.models.m1.M1.from_calibration; got {target_map!r}"
        )


@dataclasses.dataclass
class CalibrationResult:
    screen: ScreenFrame
    workspace: Workspace
    heights: HeightGrid
    height_misses: int
    dataset: CalibrationDataset


class Calibration(Motion):
    """One run of the procedure on ``io`` (a :class:`JournaledIO` around the arm and screen).

    Args:
        robot: the simulator's robot model (:func:`jaxcal.load_nico`).
        screen_guess: where the screen roughly is (auto reference mode aims there).
        confirm: teach mode: called with a prompt; returns when the user has placed the finger.
        recorder: a :class:`jaxcal.recording.run_recording.Recorder` or None.
        progress: called as ``progress(step, done, total)``.
        aim_robot: the robot model whose IK the touches of :meth:`touch_all` are aimed with
            (e.g. a refined MJCF); default ``robot``. Workspace and targets stay ``robot``'s.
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
        aim_robot=None,
    ):
        self.io, self.robot, self.cfg, self.meta = io, robot, config, dict(meta)
        self.arm: Arm = io.arm
        self.screen_dev: Touchscreen = io.screen
        self.home = robot.keyframe("home")
        desc = robot.description or load_robot()
        tool = desc.tool
        clearance = config.min_clearance_m
        clearance = tool.min_clearance_m if clearance is None else clearance
        pointing = None if tool.axis is None else (tool.site, tool.axis, tool.max_tilt_deg)
        rest = None if desc.screen is None else desc.screen.center_m  # as reach_for's
        hand = (clearance, tool.pad_geom, tool.clearance_geoms, pointing, config.ik, rest)
        self.grid_shape = config.grid_shape or desc.height_grid
        block = config.search_block_m
        self.search_block_m = desc.search_block_m if block is None else block
        lower, upper = desc.reach_range(self.arm.lower, self.arm.upper)
        self.reach = FingerReach(robot, lower, upper, *hand)
        self.solver = self.reach.solver
        self.fk = self.reach.fk
        self.frame: ScreenFrame | None = None  # the located screen, once step 2 has run
        self._mj_data = mujoco.MjData(robot.mj_model)  # for check_depth's fingertip
        self.aim = self.reach
        if aim_robot is not None:
            self.aim = FingerReach(aim_robot, lower, upper, *hand)
        self.guess, self.confirm = screen_guess, confirm
        self.rec = recorder
        self.progress = progress or (lambda step, done, total: None)
        if config.reference == "auto" and screen_guess is None:
            raise InvalidValueError("reference mode 'auto' needs a screen_guess (where to aim)")
        if config.reference == "teach" and confirm is None:
            raise InvalidValueError("reference mode 'teach' needs a confirm callback")

    # -- motion helpers ---------------------------------------------------------------------------
    def workspace(self, frame: ScreenFrame, hover_m: float) -> Workspace:
        """Step 1 on ``frame``: reachable, within limits, only the finger meeting the glass."""
        return compute_workspace(
            self.solver,
            frame,
            hover_m,
            self.cfg.workspace_step_px,
            tol_m=WORKSPACE_TOL_M,
            accept=self.reach.finger_lowest,
            solve_glass=self.reach.solve_glass,
        )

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
        return [tuple(p) for p in largest_triangle(ws, c.margin_px * 3)]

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
                touch, at, _, _ = self.descend(
                    p, np.array([0.0, 0.0, 1.0]), c.start_above_m, c.max_press_m, c.step_m
                )
                if touch is not None:
                    z[i] = at[2] - c.press_m
                self.io.log(
                    "height", node=i, xy=nodes[i].tolist(), z=None if touch is None else z[i]
                )
            self.progress("heights", i + 1, len(nodes))
        misses = int((np.isnan(z) & inside).sum())
        if not np.any(np.isfinite(z)):
            raise InvalidValueError(
                f"none of the {int(inside.sum())} height-grid nodes was touched: descending from "
                f"{c.start_above_m * 1e3:.0f} mm above the screen plane the reference touches "
                f"located to {c.max_press_m * 1e3:.0f} mm below it met no glass, so that plane "
                "is not where the glass is (the arm's errors, or a screen that moved during step "
                "1). Check the screen's placement and the reference touches in the journal, "
                "then run again"
            )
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
        return self.frame.to_px(T.plane_points(self.frame, grid.nodes()))

    # -- step 5 -----------------------------------------------------------------------------------
    def touch_all(self, model, sets) -> list[dict]:
        """Touch every target of ``sets`` with ``model`` (pixels -> simulator target); with
        ``check_every``, the screen-moved checks of :mod:`jaxcal.calib.checks` in between."""
        names = np.concatenate([[name] * len(px) for name, px in sets])
        px = np.concatenate([px for _, px in sets]).astype(float)
        c_s = np.asarray(model(px), float)
        j_s, res = self.aim.solve_glass(c_s)
        far = np.flatnonzero(~(np.asarray(res) <= UNREACHABLE_M))
        if len(far):  # touched at the nearest pose the arm reaches; noted, not silent
            self.meta["unreachable"] = [
                {"touch": int(i), "ik_residual_mm": float(res[i]) * 1e3} for i in far
            ]
            log.warning(
                "%d of %d targets are out of the arm's reach (IK residual over %.0f mm, up to "
                "%.0f mm): touched at the nearest pose it reaches; the dataset's metadata lists "
                "them (unreachable)",
                len(far),
                len(px),
                UNREACHABLE_M * 1e3,
                float(np.nanmax(res[far])) * 1e3,
            )
        q_above, _ = self.aim.solve(c_s + np.array([0.0, 0.0, self.cfg.hover_m]), q_init=j_s)
        check = None
        if self.cfg.check_every and len(px):  # at the target nearest the targets' middle
            check = ScreenCheck(self, px[np.argmin(np.linalg.norm(px - px.mean(0), axis=1))])
            check.start()  # the reference descent, before the first target
        records = []
        for i in range(len(px)):
            records.append(self.touch_one(i, names[i], px[i], c_s[i], j_s[i], q_above[i], res[i]))
            if check is not None:
                check.after_touch(i + 1)
            self.progress("touch", i + 1, len(px))
        return records

    def touch_one(self, index, name, target_px, c_s, j_s, q_above, ik_res) -> dict:
        """One touch of step 5: above the target, flush, down onto it, the touch and the
        joints, lift. A touch farther than ``ghost_mm`` from where the read-back joints put
        the fingertip is a ghost (noted in the metadata; the wait goes on); a press whose
        events the screen lost (SYN_DROPPED, the device replugged) is pressed once more. A
        goal that :meth:`check_depth` refuses (a model aiming far under the glass) is not sent:
        the target is a miss, noted in the metadata (``refused``) and warned of. A hardware
        error ends the run (the journal keeps every earlier touch; resume)."""
        c = self.cfg
        wall_start = time.time()
        try:
            self.check_depth(j_s)
        except LimitError as exc:
            self.meta.setdefault("refused", []).append({"touch": int(index), "why": str(exc)})
            log.warning("target %d is not touched: %s", index, exc)
            j_r = np.full(len(j_s), np.nan)
            return self._record(index, name, target_px, c_s, j_s, j_r, None, ik_res, wall_start)
        if c.approach == "vertical":
            self.move(q_above, c.duration_s)
        touch, j_r = self._press(index, j_s)
        if touch is None and self.io.events_lost():
            self.meta.setdefault("repressed", []).append(int(index))
            self.move(q_above, c.step_duration_s * 3)
            touch, j_r = self._press(index, j_s)
        self.move(q_above, c.step_duration_s * 3)  # lift off
        return self._record(index, name, target_px, c_s, j_s, j_r, touch, ik_res, wall_start)

    def _record(self, index, name, target_px, c_s, j_s, j_r, touch, ik_res, wall_start) -> dict:
        """A touch's record (``touch`` None: a miss), journaled and recorded."""
        record = {
            "index": int(index),
            "set": str(name),
            "status": "miss" if touch is None else "touch",
            "target_px": np.asarray(target_px).tolist(),
            "c_s": np.asarray(c_s).tolist(),
            "j_s": np.asarray(j_s).tolist(),
            "j_r": [None if not np.isfinite(x) else float(x) for x in j_r],
            "c_r": None if touch is None else [touch.px, touch.py],
            "duration_s": self.cfg.duration_s,
            "ik_residual_m": float(ik_res),
            "t_touch_s": None if touch is None else touch.t,
            "wall_start": wall_start,
            "wall_end": time.time(),
        }
        self.io.log("touch", durable=True, record=record)
        if self.rec:
            self.rec.touch(record, self.frame)
        return record

    def _press(self, index, j_s):
        """Flush, move down onto the glass, wait for the touch: ``(touch or None, joints read
        back)``. Ghosts (see :meth:`touch_one`) are skipped, at most three per press."""
        self.io.flush()
        self.move(j_s, self.cfg.duration_s)
        for _ in range(4):
            touch = self.io.wait_touch(self.cfg.touch_wait_s)
            j_r = self.io.read_joints()
            if touch is None or self._plausible(touch, j_r):
                return touch, j_r
            self.meta.setdefault("ghosts", []).append(
                {"touch": int(index), "px": [touch.px, touch.py]}
            )
        return None, j_r

    def _plausible(self, touch, j_r) -> bool:
        """Whether ``touch`` lies within ``ghost_mm`` of the fingertip that the joints ``j_r``
        pose on the located screen (always, before it is located or with ``ghost_mm`` None)."""
        if self.frame is None or self.cfg.ghost_mm is None:
            return True
        at = self.frame.to_sim(np.array([touch.px, touch.py]))
        return bool(np.linalg.norm(at - self._fingertip(j_r)) <= self.cfg.ghost_mm * 1e-3)

    # -- all --------------------------------------------------------------------------------------
    def run(self, target_map: TargetMap) -> CalibrationResult:
        """Steps 2-5; the touches aim with ``target_map(screen, heights)`` (see
        :data:`TargetMap`)."""
        check_target_map(target_map, "Calibration.run")
        self.frame = frame = self.locate()
        ws = self.workspace(frame, self.cfg.hover_m)
        area = T.testing_area(ws, frame, self.cfg.margin_px)
        self.io.log("workspace", polygon_px=ws.polygon_px.tolist())
        if self.rec:
            self.rec.workspace(ws, frame)
        xs, ys, inside = T.height_grid_nodes(area, *self.grid_shape)
        grid, misses = self.measure_heights(frame, xs, ys, inside)
        sets = self.make_targets(area, grid)
        if self.rec:
            self.rec.targets(sets, frame)
        model = target_map(frame, grid)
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
