"""Replay backend: a recorded session played back through the ``Arm`` / ``Touchscreen``
interface, so code written against hardware runs on recorded data unchanged.

Each ``move_to`` consumes the next recorded row: its goal must be the recorded goal (within
``goal_tol_rad``; a different command means the code under test diverged from the recording,
which is an error, not a silent mismatch); afterwards ``read_joints`` returns the recorded
read-back and the screen yields the recorded touch (or nothing for a recorded miss).
"""

from __future__ import annotations

import numpy as np

from jaxcal.backends.base import Arm, Touch, Touchscreen
from jaxcal.data.nico2d import ROBOT
from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.robot.description import DEFAULT_ROBOT, load_robot
from jaxcal.robot.servo_table import MotorConfig


class ReplaySession:
    """Recorded rows: goals and read-backs [rad] (n, 6), touches [px] (n, 2) with NaN = miss,
    touch times [s] (n,), the joints before the first move (6,), and the robot description of
    the recorded arm (its joints, limits and speeds hold on replay as on the arm)."""

    def __init__(
        self,
        q_goal,
        q_read,
        touch_px,
        t=None,
        q_start=None,
        resolution_px=(1920, 1080),
        robot=DEFAULT_ROBOT,
    ):
        self.robot = load_robot(robot)
        self.q_goal = np.asarray(q_goal, dtype=float)
        self.q_read = np.asarray(q_read, dtype=float)
        self.touch_px = np.asarray(touch_px, dtype=float)
        n, k = len(self.q_goal), len(self.robot.joint_names)
        if self.q_goal.shape != (n, k) or self.q_read.shape != (n, k):
            raise ShapeError(
                f"q_goal and q_read must both have shape (n, {k}) [rad]: {self.robot.name} "
                f"has {k} joints"
            )
        if self.touch_px.shape != (n, 2):
            raise ShapeError(f"touch_px must have shape ({n}, 2) [px]")
        self.t = np.arange(n, dtype=float) if t is None else np.asarray(t, dtype=float)
        self.q_start = self.q_goal[0].copy() if q_start is None else np.asarray(q_start, float)
        self.resolution_px = tuple(int(v) for v in resolution_px)
        self.next = 0
        self.pending: Touch | None = None

    @classmethod
    def from_nico_2s(cls, runs) -> ReplaySession:
        """The real NICO 2-s runs (:func:`jaxcal.data.nico2d.load_2s_runs`)."""
        return cls(runs.q_goal, runs.q_read, runs.touch_px, robot=ROBOT)


class ReplayArm(Arm):
    def __init__(self, session: ReplaySession, goal_tol_rad: float = 1e-3):
        # the same limits as the real arm: code under test must respect them here too
        robot = session.robot
        model = robot.model()
        lower, upper = MotorConfig.from_description(robot).within_limits(model.lower, model.upper)
        super().__init__(robot.joint_names, lower, upper, robot.max_speed_rad_s)
        self._s = session
        self._q = session.q_start.copy()
        self._tol = goal_tol_rad

    def _read(self) -> np.ndarray:
        return self._q.copy()

    def _move(self, q_goal, speeds, duration) -> None:
        s = self._s
        if s.next >= len(s.q_goal):
            raise InvalidValueError(f"the recording has only {len(s.q_goal)} moves")
        recorded = s.q_goal[s.next]
        if np.max(np.abs(q_goal - recorded)) > self._tol:
            raise InvalidValueError(
                f"move {s.next} differs from the recording: commanded {np.round(q_goal, 4)}, "
                f"recorded {np.round(recorded, 4)} [rad] (tolerance {self._tol} rad)"
            )
        self._q = s.q_read[s.next].copy()
        px = s.touch_px[s.next]
        s.pending = (
            None if np.any(np.isnan(px)) else Touch(float(px[0]), float(px[1]), float(s.t[s.next]))
        )
        s.next += 1

    def _set_torque(self, enabled: bool) -> None:
        pass

    def _close(self) -> None:
        pass


class ReplayTouchscreen(Touchscreen):
    def __init__(self, session: ReplaySession):
        self._s = session
        self.resolution_px = session.resolution_px
        self.size_mm = None

    def wait_touch(self, timeout: float) -> Touch | None:
        touch, self._s.pending = self._s.pending, None
        return touch

    def flush(self) -> None:
        self._s.pending = None


def make_replay(session: ReplaySession, goal_tol_rad: float = 1e-3):
    """An arm and a touchscreen playing back ``session``."""
    return ReplayArm(session, goal_tol_rad), ReplayTouchscreen(session)
