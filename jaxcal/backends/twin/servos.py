"""The twin behind the virtual Dynamixel bus: :class:`TwinServos`, a
:class:`~jaxcal.backends.dynamixel.servos.ServoModel` whose servos are the twin's MuJoCo physics
(:class:`~jaxcal.backends.twin.reality.TwinReality`), and whose touches go out as evdev events.

Units on the bus side are raw servo units (ticks, ticks/s; see ``dynamixel/servos.py``); the twin
works in the commanded joint space [rad]. Conversions use a :class:`MotorConfig` (default: the
servo table of the profile's robot), exactly as :class:`~jaxcal.backends.dynamixel.DynamixelArm`
does on the other side of the wire. :func:`bus_command` applies the same quantisation (integer
goal ticks, integer speed units) to a move of the in-process twin, so that ``make_twin``'s arm
and a ``DynamixelArm`` over ``jaxcal twin serve`` command the physics with bit-identical
set-point ramps.

Behaviour worth knowing:

- The reality is built lazily in the process that runs the physics (the bus process, or the
  physics process beside it that ``jaxcal twin serve`` uses); the model is pickled into it: only
  the profile's TOML text, the seed and plain settings travel.
- Power-on: the twin comes up holding its start pose with torque on, as ``make_twin``'s does. The
  bus's power-on calls (torque off, goal = present, made before it ever advances the clock) are
  not applied; the server then writes torque-enable 1 so the registers agree.
- Torque is all or nothing in the twin's physics: the arm is limp while any servo's torque is
  off, and holds once every servo's torque is on again (then each servo heads for its goal
  register at its speed, as a real servo does when its torque comes on).
- ``present`` is the twin's encoder (quantised to ticks in joint space, plus its read-back noise,
  which is a function of the simulated instant), read once per instant for all servos and given
  in raw ticks: the bus rounds to the servo's tick grid (NICO's elbow offset of -136 deg puts that
  grid 0.38 tick away from the twin's). ``make_twin``'s arm computes its move speeds from the
  read-back on that same grid, as a Dynamixel driver does.
- ``moving``: the servo's set-point ramp is running, or the joint turns faster than
  :data:`MOVING_THRESHOLD_RAD_S`.
- ``run_moves=True`` (the ``"move"`` clock of ``jaxcal twin serve``): a goal write makes the next
  tick run the move to its end in simulated time, exactly as ``TwinReality.move`` (and so
  ``make_twin``'s arm) does it -- until every ramp has ended, checked every RAMP_CHECK_S, then the
  profile's ``settle_s``. Combined with a clock that advances nothing per packet, the bus twin's
  simulated timeline is the in-process twin's, whatever the driver's polling.
- Touches: every touch-down of the reality is forwarded to the touch sink as a press at its
  simulated time; the lift follows when the finger has been off the glass for the twin's debounce
  time, stamped with the time it left. Time is advanced in chunks shorter than that debounce time
  so that a lift is never missed between two presses.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxcal.backends.base import Touch
from jaxcal.backends.dynamixel import control_table as ct
from jaxcal.backends.twin.moves import check_session
from jaxcal.backends.twin.profile import TwinProfile, default_profile
from jaxcal.backends.twin.reality import DEBOUNCE_S, TwinReality
from jaxcal.errors import HardwareError
from jaxcal.robot import motor as mk
from jaxcal.robot import servo_table as mc
from jaxcal.robot.description import load_robot
from jaxcal.robot.motor import TICKS_PER_REV
from jaxcal.robot.servo_models import expected_model_number

#: A joint turning faster than this is "moving" even when its set-point ramp has ended [rad/s].
MOVING_THRESHOLD_RAD_S = 0.05
#: Longest piece of simulated time run at once [s] (shorter than the twin's debounce time).
CHUNK_S = 0.01
#: In ``run_moves`` mode, a move's ramps are checked every this many simulated seconds (as in
#: ``TwinReality.move``), and a move whose ramps have not ended after MOVE_LIMIT_S is cut short
#: (``TwinReality.move`` allows 10 x its duration + 1 s; the bus does not carry the duration).
RAMP_CHECK_S = 0.05
MOVE_LIMIT_S = 120.0


def command_from_bus(motor, goal_ticks: float, speed_ticks_s: float) -> tuple[float, float]:
    """A servo's goal [ticks] and speed [motor ticks/s] (``inf``: no limit) -> the twin's goal
    [rad] and set-point speed [rad/s] in joint space."""
    goal = float(mk.ticks_to_joint(motor, float(goal_ticks)))
    speed = float(speed_ticks_s)
    if math.isfinite(speed):
        speed = speed * (2.0 * math.pi / TICKS_PER_REV) / motor.deg_scale
    return goal, speed


def bus_speed_ticks_s(table, units: int) -> float:
    """``goal_speed`` units -> [motor ticks/s] as the virtual bus passes them (0: ``inf``)."""
    return units * table.speed_rpm_per_unit / 60.0 * TICKS_PER_REV if units else math.inf


def bus_command(
    q_goal, speeds, config=None, protocol: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """What a move becomes on the wire and back: the goal rounded to integer ticks, the speeds
    rounded to integer speed units (never 0) as ``DynamixelArm`` sends them, converted back to
    joint space as :class:`TwinServos` receives them.

    Args:
        q_goal: goal [rad], shape (n,), in the servo table's joint order.
        speeds: joint speeds [rad/s], shape (n,).
        config: MotorConfig (default NICO's right arm).
        protocol: 1.0 or 2.0 (the speed unit differs).
    Returns:
        (goal [rad], speeds [rad/s]), shape (n,) each."""
    config = config or mc.MotorConfig.default()
    table = ct.table_for(protocol)
    ticks = config.joints_to_ticks(np.asarray(q_goal, dtype=float))
    motor_rad_s = np.abs(np.asarray(speeds, dtype=float)) * config.deg_scales
    units = [table.speed_units(w) for w in motor_rad_s]
    pairs = [
        command_from_bus(m, int(t), bus_speed_ticks_s(table, u))
        for m, t, u in zip(config.motors, ticks, units)
    ]
    goal, speed = (np.array(v) for v in zip(*pairs))
    return goal, speed


def servo_grid(q_rad, config=None) -> np.ndarray:
    """Joint angles [rad] rounded to the servos' tick grid (what a Dynamixel driver reads back),
    saturated at the encoder's range (a link pushed past its last tick reads that tick)."""
    config = config or mc.MotorConfig.default()
    q = np.asarray(q_rad, dtype=float)
    ticks = np.stack([mk.joint_to_ticks(m, q[..., i]) for i, m in enumerate(config.motors)], -1)
    return config.ticks_to_joints(np.clip(np.rint(ticks), 0, mk.MAX_TICK).astype(np.int64))


class FifoTouchSink:
    """Writes touches as evdev records (:class:`~jaxcal.backends.evdev.events.TouchEventWriter`,
    protocol B) into a FIFO. Picklable: the FIFO is opened on first use, read-write and
    non-blocking, so the bus never waits for a reader and a reader never sees end-of-file while
    the sink is open. A frame that does not fit into a full pipe is dropped (counted in
    ``dropped``), as a kernel drops events of a reader that does not keep up."""

    def __init__(self, path: str | os.PathLike, absinfo, resolution_px: Sequence[int]):
        self.path = str(path)
        self.absinfo = dict(absinfo)
        self.resolution_px = (int(resolution_px[0]), int(resolution_px[1]))
        self.dropped = 0
        self._writer = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_writer"] = None
        return state

    def open(self) -> None:
        if self._writer is None:
            # evdev: Linux only (python-evdev); the twin and its bus work without it
            from jaxcal.backends.evdev.events import TouchEventWriter, pack_events, write_records

            sink = self

            class _Writer(TouchEventWriter):
                def write_events(self, events):
                    try:
                        write_records(self.fd, pack_events(events), timeout=0.0)
                    except HardwareError:
                        sink.dropped += 1

            fd = os.open(self.path, os.O_RDWR | os.O_NONBLOCK)
            self._writer = _Writer(fd, self.absinfo, self.resolution_px, close_fd=True)

    def press(self, px: float, py: float, t: float) -> None:
        self.open()
        self._writer.press(px, py, t)

    def release(self, t: float) -> None:
        self.open()
        self._writer.release(t)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class TwinServos:
    """The twin's servos for a virtual bus (see the module docstring).

    Args:
        profile: a TwinProfile, its TOML text, or None (the default profile).
        seed: the twin's noise seed (default: the profile's).
        protocol: 1.0 or 2.0 (model numbers).
        q_start: initial joints [rad] (default: the ``home`` keyframe).
        config: MotorConfig (default: the servo table of the profile's robot); its joints must
            be the robot's.
        touch_sink: where touches go: an object with ``press(px, py, t)`` and ``release(t)``
            (e.g. :class:`FifoTouchSink`), or None (kept in :meth:`touch_log` only).
        session: the twin's session (from 1): where the profile's screen moves put the screen.
    """

    def __init__(
        self,
        profile=None,
        seed: int | None = None,
        *,
        protocol: float = 1.0,
        q_start=None,
        config=None,
        touch_sink=None,
        run_moves: bool = False,
        session: int = 1,
    ):
        if profile is None:
            profile = default_profile()
        if not isinstance(profile, TwinProfile):  # its TOML text: of NICO's right arm
            profile = TwinProfile.from_dict(_loads(str(profile)))  # fail here, not in the bus
        self.profile_toml = profile.to_toml()
        self.robot_path = str(profile.robot.path)  # the bus process loads the robot from it
        robot = profile.robot
        self.seed = seed
        self.session = check_session(session)
        self.protocol = float(protocol)
        self.q_start = None if q_start is None else np.asarray(q_start, dtype=float)
        self.config = config or mc.MotorConfig.from_description(robot)
        if self.config.joints != robot.joint_names:
            raise ValueError(
                f"TwinServos needs the joints {robot.joint_names}, got {self.config.joints}"
            )
        self._index = {m.id: j for j, m in enumerate(self.config.motors)}
        self._models = {
            m.id: expected_model_number(m.type, protocol)
            or expected_model_number("MX-28", protocol)
            for m in self.config.motors
        }
        self.touch_sink = touch_sink
        self.run_moves = bool(run_moves)
        self._move_pending = False
        self._torque = {i: True for i in self._index}
        self._goal: dict[int, tuple[float, float]] = {}
        self._booted = False
        self._reality = None
        self._t_goal = 0.0
        self._read_t = None
        self._reading = None
        self._pressed = False
        self._seen_contact_t = -math.inf
        self._log: list[tuple[float, float, float]] = []

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_reality"] = None  # rebuilt from the profile in the bus process
        return state

    @property
    def reality(self):
        """The TwinReality (built on first use)."""
        if self._reality is None:
            robot = load_robot(Path(self.robot_path))
            profile = TwinProfile.from_dict(_loads(self.profile_toml), robot=robot)
            self._reality = TwinReality(
                profile, q_start=self.q_start, seed=self.seed, session=self.session
            )
            self._t_goal = float(self._reality.data.time)
            if self.touch_sink is not None and hasattr(self.touch_sink, "open"):
                self.touch_sink.open()
        return self._reality

    # -- ServoModel ------------------------------------------------------------------------------
    def ids(self) -> tuple[int, ...]:
        return tuple(self._index)

    def model_number(self, dxl_id: int) -> int:
        return self._models[dxl_id]

    def set_torque(self, dxl_id: int, enabled: bool) -> None:
        if not self._booted:
            return  # the bus's power-on: the twin is already up and holding
        was_on = all(self._torque.values())
        self._torque[dxl_id] = bool(enabled)
        now_on = all(self._torque.values())
        r = self.reality
        if was_on and not now_on:
            r.set_torque(False)
        elif now_on and not was_on:
            r.set_torque(True)  # set-points = where the joints are
            for i, (goal, speed) in self._goal.items():  # then on to the goal registers
                r.set_goal(self._index[i], goal, speed)
            self._move_pending = self.run_moves and bool(self._goal)

    def set_goal(self, dxl_id: int, goal_ticks: int, speed_ticks_s: float) -> None:
        if not self._booted:
            return
        motor = self.config.motors[self._index[dxl_id]]
        goal, speed = command_from_bus(motor, goal_ticks, speed_ticks_s)
        self._goal[dxl_id] = (goal, speed)
        if all(self._torque.values()):
            self.reality.set_goal(self._index[dxl_id], goal, speed)
            self._move_pending = self.run_moves

    def present(self, dxl_id: int) -> float:
        r = self.reality
        if self._read_t != r.data.time:  # one encoder sample per simulated instant
            self._read_t, self._reading = r.data.time, r.read_encoder()
        j = self._index[dxl_id]
        return float(mk.joint_to_ticks(self.config.motors[j], self._reading[j]))

    def moving(self, dxl_id: int) -> bool:
        if not self._torque[dxl_id]:
            return False
        r, j = self.reality, self._index[dxl_id]
        speed = abs(float(r.data.qvel[r.dadr[j]]))
        return bool(r.sp_speed[j] != 0.0) or speed > MOVING_THRESHOLD_RAD_S

    def error_bits(self, dxl_id: int) -> int:
        return 0

    def advance(self, dt_s: float) -> None:
        self._booted = True
        if self._move_pending:
            self._move_pending = False
            self._run_move()
        self._run(max(float(dt_s), 0.0))

    def _run(self, seconds: float) -> None:
        """Advance the physics by ``seconds`` (whole time steps, as TwinReality does: the time
        owed is carried over) in chunks of at most CHUNK_S, forwarding touches after each."""
        r = self.reality
        if self._t_goal < r.data.time - r.model.opt.timestep:  # time ran elsewhere: owe nothing
            self._t_goal = float(r.data.time)
        self._t_goal += seconds
        while r.data.time < self._t_goal - 1e-12:
            r.advance(min(CHUNK_S, self._t_goal - r.data.time))
            self._forward_touches()

    def _run_move(self) -> None:
        """The rest of a move, as ``TwinReality.move`` runs it after setting the goals."""
        r = self.reality
        t_limit = r.data.time + MOVE_LIMIT_S
        while not r.ramps_done() and r.data.time < t_limit:
            self._run_exact(RAMP_CHECK_S)
        self._run_exact(r.settle_s)

    def _run_exact(self, seconds: float) -> None:
        self._t_goal = float(self.reality.data.time)
        self._run(seconds)

    # -- touches ---------------------------------------------------------------------------------
    def _forward_touches(self) -> None:
        r, sink = self._reality, self.touch_sink
        step = float(r.model.opt.timestep)
        while r.touches:
            touch: Touch = r.touches.pop(0)
            if self._pressed and sink is not None:
                # the last press ended before this chunk began (a new press needs the finger off
                # for longer than a chunk): its last contact is the one seen at the chunk start
                sink.release(self._seen_contact_t + step)
            self._pressed = True
            self._log.append((touch.px, touch.py, touch.t))
            if sink is not None:
                sink.press(touch.px, touch.py, touch.t)
        self._seen_contact_t = r.last_contact_t
        if self._pressed and r.data.time - r.last_contact_t > DEBOUNCE_S:
            self._pressed = False
            if sink is not None:
                sink.release(r.last_contact_t + step)

    # -- helpers, for tests through VirtualBus.call_model ----------------------------------------
    def touch_log(self) -> list[tuple[float, float, float]]:
        """Every touch forwarded so far: (px, py, t [simulated s])."""
        return list(self._log)

    def sim_time(self) -> float:
        """Simulated seconds of the twin."""
        return float(self.reality.data.time)

    def close(self) -> None:
        """Close the touch sink (the bus process closes it by exiting)."""
        if self.touch_sink is not None and hasattr(self.touch_sink, "close"):
            self.touch_sink.close()


def _loads(text: str) -> dict:
    return tomllib.loads(text)
