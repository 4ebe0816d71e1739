"""The twin's physics: the profile's robot (default NICO's right arm) and the touchscreen,
deformed by a hidden profile, simulated with MuJoCo (not MJX) in simulated time.

A move: each servo's set-point runs from where it is to its goal at its commanded speed (as a
Dynamixel servo does with its moving speed), overshooting by ``overshoot_s * speed`` and coming
back;
each servo is a PD (``kp``, damping ratio) in the true joint space (``gain * q + offset``) with no
torque within gear play plus margin (``deadband_rad + margin_rad``: the link rests anywhere in that
band), driving the links under gravity; contacts with the table and the screen stop the arm.
The screen reports a touch at the first contact of the tool (pad, side) with its surface,
converted to pixels through the screen's true pose and pixel pitch (noise, rounding, clamped to
the panel; contacts on the bezel report nothing). Encoders read ``(q_true - offset) / gain``
quantised to the servo table's ticks per motor turn, plus noise. The screen stands where the
profile's moves for this session put it, and moves during the session where one says so
(:mod:`.moves`).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.backends.base import Touch
from jaxcal.backends.twin.moves import ScreenMove, check_session, moved_pose, split_moves
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.scene import build_model
from jaxcal.robot.servo_table import MotorConfig

DEBOUNCE_S = 0.05  # a new press needs the finger off the glass this long [s]


@dataclasses.dataclass(frozen=True)
class MoveReport:
    """What happened during one move (twin internals, for tests and benchmarks)."""

    touches: tuple[Touch, ...]
    contact: bool  # the finger touched the screen at some point
    t_end: float
    #: commanded-space joint angles [rad] (noise-free, unquantised) at each touch-down
    touch_q: tuple[np.ndarray, ...] = ()


class TwinReality:
    """MuJoCo model + data of one arm with its profile, in session ``session`` (which of the
    profile's screen moves apply, :mod:`.moves`). Not part of any public interface: the twin's
    ``Arm`` and ``Touchscreen`` wrap it."""

    def __init__(
        self,
        profile: TwinProfile,
        q_start: np.ndarray | None = None,
        seed: int | None = None,
        session: int = 1,
    ):
        self.profile = profile
        self.session = check_session(session)
        self.model = self._build(profile)
        self.data = mujoco.MjData(self.model)
        p = profile.get
        self.offset = p("joints", "offset_rad")
        self.gain = p("joints", "gain")
        self.noise = p("joints", "readback_noise_rad")
        self.deadband = p("servo", "deadband_rad")  # gear play, hidden from the encoder
        self.band = self.deadband + p("servo", "margin_rad")  # no torque within this error
        self.overshoot = p("servo", "overshoot_s")
        self.settle_s = float(p("servo", "settle_s"))
        self.touch_noise = float(p("screen", "touch_noise_px"))
        self.resolution = p("screen", "resolution_px").astype(int)
        self.pitch_m = p("screen", "pixel_pitch_mm") * 1e-3
        seed = np.random.SeedSequence(p("profile", "seed") if seed is None else seed).entropy
        self.rng = np.random.default_rng(seed)  # touch noise: one draw per touch, in order
        self._noise_seed = seed  # read-back noise: a function of the simulated instant
        m, robot = self.model, profile.robot
        names = robot.joint_names
        n = len(names)
        self.jnt = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in names])
        self.qadr = m.jnt_qposadr[self.jnt]
        # the arm joints lie side by side in qpos (the MJCF's order): one slice reads them
        self._qsl = slice(int(self.qadr[0]), int(self.qadr[0]) + n)
        if not np.array_equal(self.qadr, np.arange(self._qsl.start, self._qsl.stop)):
            raise ValueError(f"the arm joints {names} must be consecutive in the MJCF")
        self.dadr = m.jnt_dofadr[self.jnt]
        # the twin's model drives the arm's joints only, actuator k joint k (build_model)
        if m.nu != n or not np.array_equal(m.actuator_trnid[:, 0], self.jnt):
            raise ValueError(f"the twin's actuators must drive {names}, in this order")
        self.n = n
        motors = MotorConfig.from_description(robot).motors
        self.tick_rad = np.array([2 * np.pi / robot.ticks_per_rev / mt.deg_scale for mt in motors])
        tool = robot.tool
        self.finger = {
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            for g in (tool.pad_geom, *tool.side_geoms)
        }
        self.screen = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "screen")
        self._finger_pairs = {p for f in self.finger for p in ((f, self.screen), (self.screen, f))}
        self.px_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.screen.origin_site)
        self.screen_body = int(m.site_bodyid[self.px_site])
        self.surface_z = float(m.site_pos[self.px_site][2])
        pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, tool.pad_geom)
        self.pad_radius_m = float(m.geom_size[pad][0])
        self.n_touches = 0  # touches the panel reported in this session
        start_moves, self._pending_moves = split_moves(profile.screen_moves(), self.session)
        for move in start_moves:
            self.move_screen(move)
        self.kp = m.actuator_gainprm[:, 0].copy()
        self.bias = m.actuator_biasprm[:, :3].copy()
        self.torque_on = True
        self.last_contact_t = -np.inf
        self.last_target = np.zeros(n)
        self.touches: list[Touch] = []
        # touches of the move in progress (None outside ``move``: nothing to report them to)
        self._move_log: list[tuple[Touch, np.ndarray]] | None = None
        home = m.key_qpos[0][self.qadr] if q_start is None else np.asarray(q_start, float)
        # servo set-points in the commanded space: position, goal, speed [rad/s], overshoot
        self.setpoint = home.copy()
        self.sp_goal = home.copy()
        self.sp_speed = np.zeros(n)
        self.sp_over = np.zeros(n)
        # each ramp is a function of where and at which time step it began (its anchor), so
        # that the set-points do not depend on how the simulated time is cut into calls
        self.sp_anchor = home.copy()
        self.sp_k0 = np.zeros(n)
        self._k = 0  # time steps simulated
        self.data.qpos[self.qadr] = self.to_true(home)
        self.data.ctrl[:] = self.to_true(home)
        mujoco.mj_forward(m, self.data)
        self._run_until(self.data.time + self.settle_s)

    # -- model ----------------------------------------------------------------------------------
    _build = staticmethod(build_model)

    # -- the screen's place -----------------------------------------------------------------------
    def move_screen(self, move: ScreenMove) -> None:
        """Move the panel now (``move``'s session and touch count are not looked at): for tests,
        and for the profile's moves (at the start of a session, or after its touches)."""
        m, b = self.model, self.screen_body
        R_body = Rotation.from_quat(m.body_quat[b], scalar_first=True).as_matrix()
        R_site = Rotation.from_quat(m.site_quat[self.px_site], scalar_first=True).as_matrix()
        R_new, p_new = moved_pose(R_body, m.body_pos[b], R_site, move, self.surface_z)
        m.body_pos[b] = p_new
        m.body_quat[b] = Rotation.from_matrix(R_new).as_quat(scalar_first=True)
        mujoco.mj_kinematics(m, self.data)  # the pixel frame where the panel now is

    # -- joint spaces ---------------------------------------------------------------------------
    def to_true(self, q_cmd: np.ndarray) -> np.ndarray:
        return self.gain * q_cmd + self.offset

    def read_encoder(self) -> np.ndarray:
        """Joint read-back in the commanded space [rad]: quantised to encoder ticks, plus noise.

        The encoder sits on the motor, on the far side of the gear play (``deadband_rad``): it
        reads the link angle plus the part of the servo error that the play absorbs, so a link
        drooping inside the play is not seen (the real NICO's touches land lower than FK of its
        read-back joints says). An error beyond the play (the servo's ``margin_rad``, sag) is
        seen.

        The noise is drawn per simulated instant (time step), not per call: reads at the same
        instant agree, so the values do not depend on how often a client polls (a driver over
        the virtual bus reads far more often than ``make_twin``'s arm)."""
        q_true = self.data.qpos[self.qadr]
        play = np.clip(self.last_target - q_true, -self.deadband, self.deadband)
        q_motor = (q_true + play - self.offset) / self.gain
        step = int(round(self.data.time / self.model.opt.timestep))
        noise = np.random.default_rng([self._noise_seed, 1, step]).normal(0.0, 1.0, self.n)
        q = q_motor + noise * self.noise
        tick = self.tick_rad
        return np.round(q / tick) * tick

    # -- simulation -----------------------------------------------------------------------------
    def set_torque(self, on: bool) -> None:
        m = self.model
        if on and not self.torque_on:
            # hold where it is: the set-point becomes the present position
            q = (self.data.qpos[self.qadr] - self.offset) / self.gain
            self.setpoint, self.sp_goal = q.copy(), q.copy()
            self.sp_speed[:] = 0.0
            self.sp_over[:] = 0.0
        if not on:
            self.last_target = self.data.qpos[self.qadr].copy()  # limp: no play taken up
        m.actuator_gainprm[:, 0] = self.kp if on else 0.0
        m.actuator_biasprm[:, 1] = self.bias[:, 1] if on else 0.0
        self.torque_on = on

    # -- servo set-points (commanded space), as a Dynamixel's goal + moving speed -----------------
    def set_goal(self, joint: int, goal: float, speed: float) -> None:
        """Servo ``joint`` heads for ``goal`` [rad] at ``speed`` [rad/s] (``inf``: at once),
        overshooting by ``overshoot_s * speed`` before it comes back to the goal."""
        self.sp_goal[joint] = goal
        self.sp_speed[joint] = speed
        self.sp_anchor[joint] = self.setpoint[joint]
        self.sp_k0[joint] = self._k
        direction = np.sign(goal - self.setpoint[joint])
        over = self.overshoot[joint] * (speed if np.isfinite(speed) else 0.0) * direction
        self.sp_over[joint] = over

    def ramps_done(self) -> bool:
        return bool(np.all(self.sp_speed == 0.0))

    def _ramp_steps(self):
        """Per servo: its step (h [rad]), whether it moves, its turn, the two legs (goal +
        overshoot minus anchor, then back) and their steps (k1, k2; 0 for a servo at rest)."""
        h = self.sp_speed * self.model.opt.timestep
        moving = h > 0
        turn = self.sp_goal + self.sp_over
        gap1, gap2 = turn - self.sp_anchor, -self.sp_over
        with np.errstate(divide="ignore", invalid="ignore"):
            k1 = np.where(moving, np.maximum(1.0, np.ceil(np.abs(gap1) / h)), 0.0)
            k2 = np.where(moving & (gap2 != 0), np.maximum(1.0, np.ceil(np.abs(gap2) / h)), 0.0)
        return h, moving, turn, gap1, gap2, k1, k2

    def _ramp(self, k_abs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The set-points at time steps ``k_abs`` (shape (n, 1), after the ramps' anchors), as
        the servos' step-by-step rule gives them: from its anchor each moving set-point advances
        ``speed * dt`` per step toward ``goal + overshoot`` and snaps to it once within one
        step, then (after an overshoot) heads back to the goal the same way and stops (the step
        of arrival is the rule's up to float rounding). Returns the (n, joints) set-points and, per
        row, the speed (0 once stopped)."""
        h, moving, turn, gap1, gap2, k1, k2 = self._ramp_steps()
        k = k_abs - self.sp_k0
        with np.errstate(invalid="ignore"):
            out1 = self.sp_anchor + np.sign(gap1) * np.where(moving, k * h, 0.0)
            out2 = turn + np.sign(gap2) * np.where(moving, (k - k1) * h, 0.0)
        sp = np.where(k < k1, out1, np.where(k < k1 + k2, out2, self.sp_goal))
        sp = np.where(moving, sp, self.setpoint)
        speed = np.where(k < k1 + k2, self.sp_speed, 0.0)
        return sp, speed

    def _ramps_end(self) -> float:
        """The time step from which every ramp has arrived: the set-point state after a step
        ``k >= _ramps_end()`` has ``ramps_done()`` (:meth:`_ramp`'s speed; -inf: none moves)."""
        _, _, _, _, _, k1, k2 = self._ramp_steps()
        return float(np.max(self.sp_k0 + k1 + k2, where=self.sp_speed != 0.0, initial=-np.inf))

    def advance(self, seconds: float) -> bool:
        """Let ``seconds`` of simulated time pass; returns whether the finger touched the screen."""
        return self._run_until(self.data.time + seconds)

    def move(self, q_goal: np.ndarray, speeds: np.ndarray, duration: float) -> MoveReport:
        """All servos to ``q_goal`` at ``speeds`` [rad/s]; runs until every set-point has arrived
        and ``settle_s`` has passed. Returns the touches it produced (also queued in
        ``self.touches``)."""
        speeds = np.where(speeds > 0, speeds, np.abs(q_goal - self.setpoint) / max(duration, 1e-9))
        for j in range(self.n):
            if q_goal[j] != self.setpoint[j]:
                self.set_goal(j, float(q_goal[j]), float(speeds[j]) if speeds[j] > 0 else np.inf)
        self._move_log = []
        t = self.data.time
        t_limit = t + 10.0 * max(duration, 0.1) + 1.0
        # ``while not ramps_done(): advance(0.05)``, its steps counted ahead (the set-points
        # ignore the physics; without torque they stand still), then all of them in one run
        k_end, n, done = self._ramps_end(), 0, self.ramps_done()
        while not done and t < t_limit:
            dn, t = self._count(t + 0.05, t)
            n += dn
            done = self.torque_on and self._k + n >= k_end
        contact = self._steps(n)
        contact |= self._run_until(self.data.time + self.settle_s)
        log, self._move_log = tuple(self._move_log), None
        return MoveReport(
            tuple(t for t, _ in log), contact, self.data.time, tuple(q for _, q in log)
        )

    def hold(self, seconds: float) -> None:
        """Let simulated time pass with the set-points where they are."""
        self.advance(seconds)

    def _count(self, t_end: float, t: float) -> tuple[int, float]:
        """The time steps from time ``t`` to ``t_end``, and the time then (as mj_step adds)."""
        dt, stop, n = self.model.opt.timestep, t_end - 1e-12, 0
        while t < stop:
            t += dt
            n += 1
        return n, t

    def _run_until(self, t_end: float) -> bool:
        touched = False
        while n := self._count(t_end, self.data.time)[0]:
            touched |= self._steps(n)
        return touched

    def _steps(self, n: int) -> bool:
        """Simulate ``n`` time steps; returns whether the finger touched the screen. Per step: a
        screen move once due, the servos' deadband control, ``mj_step``, and the finger's
        contacts with the screen (a touch at the first one after the debounce)."""
        if n <= 0:
            return False
        m, d, on = self.model, self.data, self.torque_on
        if on:  # the set-point path of every step ahead, at once (it ignores the physics)
            k = self._k + np.arange(1.0, n + 1)[:, None]
            targets = self.to_true(self._ramp(k)[0] if not self.ramps_done() else self.setpoint)
            targets = np.broadcast_to(targets, (n, self.n))
        q, ctrl, err, lo, hi = d.qpos[self._qsl], d.ctrl, np.empty(self.n), -self.band, self.band
        step, sub, up, down = mujoco.mj_step, np.subtract, np.maximum, np.minimum
        touched, pending = False, self._pending_moves
        after = pending[0].after_touches if pending else 0
        for target in targets if on else (None,) * n:
            # a screen move, checked every step: due after its touches once the finger is off
            if pending and self.n_touches >= after and d.time - self.last_contact_t > DEBOUNCE_S:
                self.move_screen(pending.pop(0))
                after = pending[0].after_touches if pending else 0
            if on:  # deadband: no proportional torque inside it, shifted outside (continuous)
                sub(target, q, out=err)
                down(up(err, lo, out=err), hi, out=err)
                sub(target, err, out=ctrl)
            step(m, d)
            if d.ncon and (i := self._finger_contact()) is not None:
                touched = True
                # a press ends only after the finger has been off for the debounce time, as a
                # touch controller does (contacts flicker while the finger rests on the glass)
                if d.time - self.last_contact_t > DEBOUNCE_S:
                    self._register(d.contact.pos[i].copy())
                self.last_contact_t = d.time
        self._k += n
        if on:
            self._sync_setpoints(targets[-1])
        return touched

    def _sync_setpoints(self, last_target: np.ndarray) -> None:
        """The servo state after the steps just simulated (``last_target``: the last one's
        true-space set-point)."""
        self.last_target = last_target.copy()
        if not self.ramps_done():
            sp, speed = self._ramp(np.array([[float(self._k)]]))
            self.setpoint, self.sp_speed = sp[0], speed[0]
            self.sp_over = np.where(self.sp_speed == 0.0, 0.0, self.sp_over)

    def _finger_contact(self) -> int | None:
        """The index of the first contact of the finger with the screen, or None."""
        d, pairs = self.data, self._finger_pairs
        for i in range(d.ncon):
            c = d.contact[i]
            if (c.geom1, c.geom2) in pairs and c.dist <= 0:
                return i
        return None

    def _register(self, p_world: np.ndarray) -> None:
        """A touch-down at world point ``p_world`` [m] -> pixels, or nothing on the bezel."""
        d = self.data
        origin = d.site_xpos[self.px_site]
        R = d.site_xmat[self.px_site].reshape(3, 3)
        local = R.T @ (p_world - origin)
        px = local[:2] / self.pitch_m
        w, h = self.resolution
        if not (0 <= px[0] <= w and 0 <= px[1] <= h):
            return  # on the bezel: the panel does not see it
        px = px + self.rng.normal(0.0, self.touch_noise, 2)
        px = np.clip(np.round(px), 0, [w - 1, h - 1])
        touch = Touch(float(px[0]), float(px[1]), float(d.time))
        self.touches.append(touch)
        self.n_touches += 1
        if self._move_log is not None:
            self._move_log.append((touch, (d.qpos[self.qadr] - self.offset) / self.gain))

    # -- truth, for tests and the fidelity benchmark only ---------------------------------------
    def fingertip(self) -> np.ndarray:
        return self.data.site(self.profile.robot.tool.site).xpos.copy()
