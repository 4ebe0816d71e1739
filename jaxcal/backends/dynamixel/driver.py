"""``DynamixelArm``: an arm on a Dynamixel bus, through the real ``dynamixel_sdk``.

Frames and units: joint angles [rad] in the servo table's joint order (the robot description's),
raw goals/positions in ticks (see :mod:`jaxcal.robot.motor`), speeds in [rad/s] at the joint.

Behaviour worth knowing:

- Opening pings every servo, makes it answer every instruction (status return level 2), reads
  its model number and checks it against the config's type (Seed Robotics boards are accepted as
  they answer), and sets the return delay (default 0 us; an EEPROM write, done only when it differs;
  on Protocol 2.0 skipped while torque is on, since the EEPROM is locked then). The torque state
  is read, not changed.
- A move is ONE sync-write packet (goal and speed of every joint), then the present positions are
  polled (one group read per poll) until every joint is within ``tolerance_ticks`` of its goal and
  stopped. A joint that stops short (NICO's servos do under load) ends the move once the nominal
  duration has passed and nothing moved for ``settle_s``; at ``duration + timeout_margin_s`` the
  move ends regardless. Neither is an error: ``read_joints`` tells where the arm is.
- Errors: communication failures are retried (every call is idempotent), then raise
  ``CommError``; error bits raise ``ServoError``. After a servo error the arm holds where it is:
  every servo's goal becomes its last read position (nothing pushes on towards the old goal), and
  torque stays on -- an arm with its torque off falls onto the screen. The exception: an
  overheating servo gets its torque off (it must cool; the others keep holding). An overloaded
  servo's own alarm shutdown (the MX default) cuts its torque; the others keep holding. After
  either, the next ``move_to`` first re-enables every servo holding its present position. The
  port stays open after a runtime error (to inspect or recover); it is closed by ``close()`` /
  the context manager, and on any failure while opening.
- ``close()`` leaves the torque as it is (the arm keeps holding).
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from jaxcal.backends.base import Arm
from jaxcal.backends.dynamixel import control_table as ct
from jaxcal.backends.dynamixel.client import DxlClient, ServoError, log
from jaxcal.backends.dynamixel.mounting import disagreements, mounting_errors
from jaxcal.errors import HardwareError, InvalidValueError
from jaxcal.robot.description import RobotDescription, load_robot
from jaxcal.robot.motor import MAX_TICK
from jaxcal.robot.servo_models import expected_model_number
from jaxcal.robot.servo_table import MotorConfig


@dataclasses.dataclass(frozen=True)
class ServoState:
    """One poll of every servo, joint order.

    Attributes:
        ticks: present positions [ticks], shape (n,).
        moving: the servos' moving flags, shape (n,).
        temperature_c: [deg C], shape (n,).
    """

    ticks: np.ndarray
    moving: np.ndarray
    temperature_c: np.ndarray


def _as_config(config, robot: RobotDescription) -> MotorConfig:
    if config is None:
        return MotorConfig.from_description(robot)
    if isinstance(config, MotorConfig):
        return config
    if isinstance(config, str | os.PathLike):
        return MotorConfig.from_json(config, robot.joint_names)
    raise InvalidValueError(f"config must be a MotorConfig, a path or None, got {type(config)}")


def _default(values, robot: RobotDescription, joints, what: str) -> np.ndarray:
    missing = [j for j in joints if j not in robot.joint_names]
    if missing:
        raise InvalidValueError(
            f"no default {what} for {missing}: robot {robot.name!r} has the joints "
            f"{list(robot.joint_names)}; pass {what} explicitly"
        )
    return np.array([values[robot.joint_names.index(j)] for j in joints], dtype=float)


class DynamixelArm(Arm):
    """An arm on a Dynamixel bus.

    Args:
        port: serial device of the bus (``/dev/ttyUSB0``, or a virtual bus's pty).
        config: a MotorConfig, the path of a NICO JSON config, or None (the robot's servo
            table).
        protocol: 1.0 (NICO's MX servos) or 2.0 (X series); default: the robot's.
        baudrate: [bit/s].
        lower, upper: joint limits [rad] (default: the robot's model's); always intersected
            with the config's angle limits converted to joint space.
        max_speed: joint speed limits [rad/s] (default: the robot's ``max_speed_rad_s``).
        tolerance_ticks: a joint within this many ticks of its goal has arrived.
        poll_interval_s, settle_s, timeout_margin_s: see the module docstring [s].
        retries: extra attempts of failed idempotent calls.
        return_delay_us: servo return delay to set at open [us] (2 us steps), None = leave it.
        robot: the arm's description (a shipped name or a path; default ``nico-right``).
        shadow_tolerance_ticks: a shadow servo that reads more than this off its primary is a
            fault (a slipped horn, a stripped gear, a shadow that stopped following).
    """

    def __init__(
        self,
        port: str,
        config: MotorConfig | str | os.PathLike | None = None,
        protocol: float | None = None,
        baudrate: int = 1_000_000,
        *,
        lower=None,
        upper=None,
        max_speed=None,
        tolerance_ticks: int = 2,
        poll_interval_s: float = 0.005,
        settle_s: float = 0.1,
        timeout_margin_s: float = 1.0,
        retries: int = 3,
        return_delay_us: int | None = 0,
        robot: RobotDescription | str | None = None,
        shadow_tolerance_ticks: int = 20,
    ):
        robot = robot if isinstance(robot, RobotDescription) else load_robot(robot)
        self.robot = robot
        protocol = float(robot.protocol if protocol is None else protocol)
        self.config = _as_config(config, robot)
        todo = [
            f"servos.joints.{m.joint}: {', '.join(m.todo)}" for m in self.config.motors if m.todo
        ]
        if todo:
            raise InvalidValueError(
                f"the servo table of robot {robot.name!r} ({self.config.source}) still has "
                f"TODOs: {'; '.join(todo)}. Fill them in from the arm's servos and delete each "
                "todo list (see docs/new_robot.md); the twin needs none of them"
            )
        self.table = ct.table_for(protocol)
        joints = self.config.joints
        for m in self.config.motors:  # a type that cannot speak this protocol fails here
            expected_model_number(m.type, protocol)
        model = robot.model()
        lo = _default(model.lower, robot, joints, "lower") if lower is None else lower
        hi = _default(model.upper, robot, joints, "upper") if upper is None else upper
        speed = robot.max_speed_rad_s
        speed = _default(speed, robot, joints, "max_speed") if max_speed is None else max_speed
        lo, hi = self.config.within_limits(lo, hi)
        if np.any(lo > hi):
            raise InvalidValueError(
                f"joint limits and the config's angle limits do not overlap for "
                f"{[j for j, a, b in zip(joints, lo, hi) if a > b]}"
            )
        super().__init__(joints, lo, hi, speed)
        self.protocol = float(protocol)
        self.tolerance_ticks = int(tolerance_ticks)
        self.poll_interval_s = float(poll_interval_s)
        self.settle_s = float(settle_s)
        self.timeout_margin_s = float(timeout_margin_s)
        self.shadow_tolerance_ticks = int(shadow_tolerance_ticks)
        self._shadows = {sid: m for m in self.config.motors for sid, _ in m.shadows}
        names = {m.id: m.joint for m in self.config.motors}
        names.update({sid: f"{m.joint} shadow" for sid, m in self._shadows.items()})
        self.bus = DxlClient(port, protocol, baudrate, retries, names)
        self._last_ticks = None  # the present positions last read [ticks]
        self.bus.open()
        try:
            self._setup(return_delay_us)
        except BaseException:
            self.bus.close()
            raise

    # -- opening --------------------------------------------------------------------------------
    def _setup(self, return_delay_us: int | None) -> None:
        t, bus, torque = self.table, self.bus, []
        servos = [(m.id, m.type) for m in self.config.motors]
        servos += [(sid, m.type) for sid, m in self._shadows.items()]  # a shadow: its primary's
        for dxl_id, kind in servos:
            bus.ping(dxl_id)
            self._ensure_status_return(dxl_id)
            number = bus.read(dxl_id, t.model_number)
            expected = expected_model_number(kind, self.protocol)
            if expected is None:
                log.info("%s: %s answers model number %d (accepted)", bus.who(dxl_id), kind, number)
            elif number != expected:
                raise HardwareError(
                    f"{bus.who(dxl_id)} answers model number {number} ({ct.model_name(number)}), "
                    f"but the config ({self.config.source}) says {kind}, model number "
                    f"{expected} on Protocol {self.protocol}"
                )
            torque_on = bool(bus.read(dxl_id, t.torque_enable))
            torque.append(torque_on)
            if t.operating_mode is not None:
                mode = bus.read(dxl_id, t.operating_mode)
                if mode != ct.P2_POSITION_MODE:
                    raise HardwareError(
                        f"{bus.who(dxl_id)} is in operating mode {mode}; jaxcal needs position "
                        f"control (mode {ct.P2_POSITION_MODE})"
                    )
            if return_delay_us is not None:
                units = min(max(int(return_delay_us) // 2, 0), 254)
                if bus.read(dxl_id, t.return_delay) != units:
                    if self.protocol == 2.0 and torque_on:
                        log.warning(
                            "%s: torque on, EEPROM locked: return delay left as is", bus.who(dxl_id)
                        )
                    else:
                        bus.write(dxl_id, t.return_delay, units)
        errors = mounting_errors(
            lambda i, name: bus.read(i, getattr(t, name)), self.config, self.protocol
        )
        if errors:
            raise HardwareError(
                f"the servos on {bus.who(None)} are not mounted as the servo table "
                f"({self.config.source}) says: " + "; ".join(errors)
            )
        self._torque = all(torque)  # one limp servo: the first move_to enables them all
        self._reader = bus.group_reader((*self.config.ids, *self._shadows), *t.state_block)

    def _ensure_status_return(self, dxl_id: int) -> None:
        reg = self.table.status_return_level
        try:
            level = self.bus.read(dxl_id, reg)
        except ServoError:
            raise
        except HardwareError:  # level 0 answers PING only
            level = None
        if level != ct.STATUS_RETURN_ALL:
            self.bus.write(dxl_id, reg, ct.STATUS_RETURN_ALL, reply=False)
            if self.bus.read(dxl_id, reg) != ct.STATUS_RETURN_ALL:
                raise HardwareError(f"{self.bus.who(dxl_id)}: cannot set status return level 2")

    # -- state ----------------------------------------------------------------------------------
    def read_state(self) -> ServoState:
        """One group read of every servo (raises CommError / ServoError)."""
        self._check_open()
        return self._guard(self._poll)

    def _poll(self) -> ServoState:
        t = self.table
        start, _ = t.state_block
        replies = self._reader.read()
        rows = {}
        for dxl_id in (*self.config.ids, *self._shadows):
            data = replies[dxl_id]
            pos = ct.from_bytes(
                data[t.present_position.address - start :][: t.present_position.size],
                signed=self.protocol == 2.0,
            )
            if not 0 <= pos <= MAX_TICK:
                raise HardwareError(
                    f"{self.bus.who(dxl_id)}: present position {pos} not in 0..4095"
                )
            moving, temp = (data[r.address - start] for r in (t.moving, t.present_temperature))
            rows[dxl_id] = (pos, moving, temp)
        ticks, moving, temp = (np.array(c) for c in zip(*(rows[i] for i in self.config.ids)))
        self._last_ticks = ticks.astype(np.int64)
        if self._shadows:
            off = disagreements(
                {i: r[0] for i, r in rows.items()}, self.config, self.shadow_tolerance_ticks
            )
            if off:
                raise ServoError(
                    f"shadow servos disagree with their primaries: {'; '.join(off.values())} "
                    f"(more than {self.shadow_tolerance_ticks} ticks): a slipped horn or a "
                    "stripped gear? "
                    "The arm holds where it is",
                    next(iter(off)),
                    ("shadow disagreement",),
                )
        return ServoState(ticks.astype(np.int64), moving.astype(bool), temp.astype(float))

    def _guard(self, fn):
        try:
            return fn()
        except ServoError as exc:
            self._stop_on_error(exc)
            raise

    def _stop_on_error(self, exc: ServoError) -> None:
        """What a servo error leaves the arm doing (see the module docstring): holding where it
        is; an overheating servo limp."""
        bus, t = self.bus, self.table
        try:
            if self._last_ticks is not None:  # nothing pushes on towards the old goal
                lo, hi = self.config.tick_limits()
                hold = np.clip(self._last_ticks, lo, hi)
                self._send_goals(hold, self._speed_units(self.max_speed / 4))
            if exc.shutdown:  # the next move_to enables every servo again, holding
                self._torque = False
            # overheating: off, to cool. (An overload's alarm shutdown cuts that servo's torque
            # itself; switching it back on while the overload stands would only trip it again.)
            if "overheating" in exc.conditions:
                self._write_through_error(exc.dxl_id, t.torque_enable, 0)
        except HardwareError as inner:
            log.error("%s: holding after %s failed: %s", bus.who(exc.dxl_id), exc, inner)

    def _write_through_error(self, dxl_id: int, reg, value: int) -> None:
        """A write to a servo that reports an error: it executes the instruction and answers
        with the standing error bits, which are no news here."""
        try:
            self.bus.write(dxl_id, reg, value)
        except ServoError:
            pass

    # -- Arm hooks ------------------------------------------------------------------------------
    def _read(self) -> np.ndarray:
        return self.config.ticks_to_joints(self._guard(self._poll).ticks)

    def _send_goals(self, goal_ticks: np.ndarray, speed_units: np.ndarray) -> None:
        """ONE sync-write packet: goal and speed of every joint (checked against the ticks'
        angle limits first; nothing is sent if any is outside)."""
        goal_ticks = self.config.check_ticks(np.asarray(goal_ticks, dtype=np.int64))
        if np.any(speed_units < 1):
            raise AssertionError("speed 0 means 'maximum' to a Dynamixel: never sent")
        start, size = self.table.goal_block
        data = {
            m.id: self.table.encode_goal_block(int(g), int(s))
            for m, g, s in zip(self.config.motors, goal_ticks, speed_units)
        }
        self.bus.sync_write(start, size, data)

    def _speed_units(self, joint_rad_s) -> np.ndarray:
        motor = np.abs(np.asarray(joint_rad_s, dtype=float)) * self.config.deg_scales
        return np.array([self.table.speed_units(w) for w in motor], dtype=np.int64)

    def _move(self, q_goal: np.ndarray, speeds: np.ndarray, duration: float) -> None:
        goal = self.config.joints_to_ticks(q_goal)
        self._send_goals(goal, self._speed_units(speeds))
        self._guard(lambda: self._wait(goal, duration))

    def _wait(self, goal: np.ndarray, duration: float) -> None:
        t0 = time.monotonic()
        ref, ref_t = None, t0
        while True:
            state = self._poll()
            now = time.monotonic()
            err = np.abs(state.ticks - goal)
            if np.all(err <= self.tolerance_ticks) and not np.any(state.moving):
                return
            if ref is None or np.any(np.abs(state.ticks - ref) > self.tolerance_ticks):
                ref, ref_t = state.ticks, now
            if now - t0 >= duration and now - ref_t >= self.settle_s:
                log.info("move ended short of the goal by %s ticks (stopped)", err.tolist())
                return
            if now - t0 >= duration + self.timeout_margin_s:
                log.warning(
                    "move timed out %.2f s after its duration, %s ticks from the goal",
                    self.timeout_margin_s,
                    err.tolist(),
                )
                return
            time.sleep(self.poll_interval_s)

    def _set_torque(self, enabled: bool) -> None:
        t, first_error = self.table, None
        if enabled:  # hold where the arm is: goal = present (clipped into the limits) first
            lo, hi = self.config.tick_limits()
            present = self._guard(self._poll).ticks
            goal = np.clip(present, lo, hi)
            if np.any(goal != present):
                log.warning("present ticks %s outside the angle limits: holding %s", present, goal)
            self._send_goals(goal, self._speed_units(self.max_speed / 2))
        for dxl_id in self.config.ids:  # every servo, even after one failed
            try:
                self.bus.write(dxl_id, t.torque_enable, int(enabled))
            except HardwareError as exc:
                first_error = first_error or exc
        if first_error is not None:
            raise first_error

    def _close(self) -> None:
        self.bus.close()
