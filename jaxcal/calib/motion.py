"""How the procedure moves the arm: moves stretched to the speed limits, goals refused that would
press the fingertip too deep under the located screen, and the descent until a touch that every
pressing step (reference search, height grid, touches) shares."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from jaxcal.errors import LimitError
from jaxcal.kinematics.reach import DESCENT_CLEARANCE_M


class Motion:
    """The motion of a :class:`~jaxcal.calib.procedure.Calibration` (its base): it uses the
    calibration's ``io`` (journaled arm and screen), ``arm``, ``cfg``, ``robot``, ``reach``,
    ``fk``, ``frame`` (the located screen or None) and ``_mj_data``."""

    def move(self, q, duration):
        """A move whose duration is stretched to respect the speed limits from where the arm is
        (the first move of a run or after a lift). Once the screen is located, a goal whose
        fingertip would lie more than ``max_depth_m`` under its plane is refused (LimitError)
        before anything is sent."""
        self.check_depth(q)
        q_now = self.io.read_joints()
        need = float(np.max(np.abs(q - q_now) / self.arm.max_speed)) * 1.05
        self.io.move_to(q, max(duration, need))

    def _fingertip(self, q) -> np.ndarray:
        """The simulator's fingertip [m] at joints ``q``: MuJoCo on the host (microseconds; an
        eager JAX FK call costs ~80 ms)."""
        m, d = self.robot.mj_model, self._mj_data
        d.qpos[:] = m.qpos0
        d.qpos[self.robot.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        i = self.fk.frame_id
        return (d.site_xpos[i] if self.fk.frame_kind == "site" else d.xpos[i]).copy()

    def check_depth(self, q) -> None:
        """Raise :class:`LimitError` if the joint goal ``q`` puts the fingertip more than the
        configured ``max_depth_m`` under the located screen plane (no check before the screen
        is located: the reference search's descents are bounded by ``search_max_m``)."""
        if self.frame is None:
            return
        q = np.asarray(q, float)
        if not np.all(np.isfinite(q)):
            raise LimitError(f"refused the goal {q.tolist()} [rad]: it contains NaN or inf")
        depth = -float((self._fingertip(q) - self.frame.origin) @ self.frame.normal)
        if not depth <= self.cfg.max_depth_m:  # NaN refused too
            raise LimitError(
                f"refused the goal {np.round(q, 4).tolist()} [rad]: its "
                f"fingertip would be {depth * 1e3:.1f} mm under the located screen plane, more "
                f"than max_depth_m = {self.cfg.max_depth_m * 1e3:.1f} mm; nothing was sent"
            )

    def descend(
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
        q_glass, _ = self.reach.solve_glass(point[None])
        qs, res = self.reach.solve(np.r_[above[None], pts], q_init=q_glass[0])
        self.move(qs[0], c.duration_s)
        self.io.flush()
        k, touch, q = self.step_down(qs)
        self.move(qs[0], c.step_duration_s * 3)  # lift
        return (
            (touch, pts[k - 1], q, res[k]) if touch is not None else (None, pts[-1], None, res[-1])
        )

    def step_down(self, qs: np.ndarray, watch: Callable | None = None):
        """The descent until a touch, shared by every step that presses: from the approach
        ``qs[0]`` (where the finger already is) through ``qs[1:]``, one move of
        ``step_duration_s`` each and a wait of ``step_wait_s`` for a touch after it. The joints
        are read back at a touch, and after every step when ``watch(k, q)`` is given (which
        stops the descent by returning True: e.g. the finger blocked). Returns (the step
        ``k`` it stopped at, the touch or None, the joints read back there or None)."""
        c = self.cfg
        k, q = 0, None
        for k in range(1, len(qs)):
            self.move(qs[k], c.step_duration_s)
            touch = self.io.wait_touch(c.step_wait_s)
            q = self.io.read_joints() if touch is not None or watch is not None else None
            if touch is not None:
                return k, touch, q
            if watch is not None and watch(k, q):
                return k, None, q
        return k, None, None
