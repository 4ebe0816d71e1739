"""What stands behind the virtual Dynamixel bus: the :class:`ServoModel` protocol and a simple
kinematic implementation.

The bus (``virtual_bus.py``) owns everything about the wire and the control tables (ids answering,
status return level, return delay, register memory, angle limits, alarm shutdown, fault
injection). A servo model only holds the physics, in raw servo units:

- positions in ticks (0..4095, 2048 = centre; fractions allowed, the bus rounds);
- speeds in ticks per second (``math.inf`` = as fast as the servo can: the bus passes that for a
  goal speed of 0);
- time in simulated seconds: the bus calls ``advance(dt)`` before it handles each packet and each
  control command, with ``dt`` = elapsed wall time x time scale (or a fixed step per packet).
  Nothing is called while the bus is idle, so one ``dt`` may cover seconds: integrate in
  substeps if the physics needs it;
- on its (re)start the bus calls ``set_torque(id, False)`` and ``set_goal(id, present, inf)`` for
  every servo (power-on: limp, goal = where it is);
- physical conditions as :class:`ServoFault` bits.

The models are pickled into the bus process, so keep them plain Python (no open handles).
"""

from __future__ import annotations

import enum
import math
import random
from collections.abc import Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from jaxcal.robot.servo_models import expected_model_number


class ServoFault(enum.IntFlag):
    """Physical conditions a servo reports (numerically the Protocol 1.0 error bits; the bus maps
    them to Protocol 2.0's Hardware Error Status)."""

    NONE = 0
    INPUT_VOLTAGE = 1
    OVERHEATING = 4
    OVERLOAD = 32


@runtime_checkable
class ServoModel(Protocol):
    """The servos behind a virtual bus (all positions in ticks, times in simulated seconds)."""

    def ids(self) -> Sequence[int]:
        """Ids of the servos that answer (any other id stays silent)."""
        ...

    def model_number(self, dxl_id: int) -> int:
        """Model number servo ``dxl_id`` reports (e.g. 310 = MX-64 on Protocol 1.0)."""
        ...

    def set_torque(self, dxl_id: int, enabled: bool) -> None:
        """Torque on (servo holds / tracks its goal) or off (limp)."""
        ...

    def set_goal(self, dxl_id: int, goal_ticks: int, speed_ticks_s: float) -> None:
        """New goal [ticks] and speed limit [ticks/s] (``math.inf``: no limit). Called whenever
        the goal or the speed register is written, with both current values."""
        ...

    def present(self, dxl_id: int) -> float:
        """Present encoder position [ticks]."""
        ...

    def moving(self, dxl_id: int) -> bool:
        """True while the servo is still travelling toward its goal."""
        ...

    def error_bits(self, dxl_id: int) -> int:
        """:class:`ServoFault` bits that hold now (0 = none)."""
        ...

    def advance(self, dt_s: float) -> None:
        """Advance the simulation by ``dt_s`` simulated seconds (>= 0)."""
        ...


#: No-load speed of an MX-64 at 12 V, 63 rpm, in ticks per second.
MX64_NO_LOAD_TICKS_S = 63.0 / 60.0 * 4096


class KinematicServos:
    """Servos that move toward their goal at the commanded speed and stop there exactly (plus an
    optional per-servo offset, like a servo stopping short under load, and optional read noise).

    Args:
        model_numbers: id -> model number, one entry per servo.
        initial_ticks: id -> start position [ticks] (default 2048).
        offset_ticks: id -> where the servo settles relative to its goal [ticks] (default 0).
        noise_ticks: standard deviation of the read noise [ticks] (default 0).
        max_speed_ticks_s: speed for "no limit" goals [ticks/s].
        seed: read-noise seed.
    """

    def __init__(
        self,
        model_numbers: Mapping[int, int],
        initial_ticks: Mapping[int, float] | None = None,
        *,
        offset_ticks: Mapping[int, float] | None = None,
        noise_ticks: float = 0.0,
        max_speed_ticks_s: float = MX64_NO_LOAD_TICKS_S,
        seed: int = 0,
    ):
        initial_ticks = initial_ticks or {}
        self._models = {int(i): int(n) for i, n in model_numbers.items()}
        self._pos = {i: float(initial_ticks.get(i, 2048.0)) for i in self._models}
        self._goal = dict(self._pos)
        self._speed = {i: max_speed_ticks_s for i in self._models}
        self._torque = {i: False for i in self._models}
        self._faults = {i: 0 for i in self._models}
        self.offset_ticks = {int(i): float(v) for i, v in (offset_ticks or {}).items()}
        self.noise_ticks = float(noise_ticks)
        self.max_speed_ticks_s = float(max_speed_ticks_s)
        self.time_s = 0.0
        self._rng = random.Random(seed)

    @classmethod
    def from_config(cls, config, protocol: float = 1.0, q_rad=None, **kwargs) -> KinematicServos:
        """Servos for a :class:`~jaxcal.robot.servo_table.MotorConfig`, at joint angles ``q_rad``
        (default: the middle of the config's joint limits). Seed Robotics boards answer with the
        MX-28 model number."""
        if q_rad is None:
            lo, hi = config.joint_limits_rad()
            q_rad = (lo + hi) / 2
        ticks = config.joints_to_ticks(np.asarray(q_rad, dtype=float))
        numbers = {
            m.id: expected_model_number(m.type, protocol)
            or expected_model_number("MX-28", protocol)
            for m in config.motors
        }
        initial = {m.id: float(t) for m, t in zip(config.motors, ticks)}
        return cls(numbers, initial, **kwargs)

    # -- ServoModel ------------------------------------------------------------------------------
    def ids(self) -> tuple[int, ...]:
        return tuple(self._models)

    def model_number(self, dxl_id: int) -> int:
        return self._models[dxl_id]

    def set_torque(self, dxl_id: int, enabled: bool) -> None:
        self._torque[dxl_id] = bool(enabled)

    def set_goal(self, dxl_id: int, goal_ticks: int, speed_ticks_s: float) -> None:
        self._goal[dxl_id] = float(goal_ticks)
        self._speed[dxl_id] = min(float(speed_ticks_s), self.max_speed_ticks_s)

    def present(self, dxl_id: int) -> float:
        noise = self._rng.gauss(0.0, self.noise_ticks) if self.noise_ticks > 0 else 0.0
        return self._pos[dxl_id] + noise

    def moving(self, dxl_id: int) -> bool:
        return self._torque[dxl_id] and abs(self._target(dxl_id) - self._pos[dxl_id]) > 1e-9

    def error_bits(self, dxl_id: int) -> int:
        return int(self._faults[dxl_id])

    def advance(self, dt_s: float) -> None:
        dt_s = max(float(dt_s), 0.0)
        self.time_s += dt_s
        for i in self._models:
            if not self._torque[i]:
                continue
            target, pos = self._target(i), self._pos[i]
            step = self._speed[i] * dt_s
            self._pos[i] = (
                target if abs(target - pos) <= step else pos + math.copysign(step, target - pos)
            )

    # -- test helpers (reach them through VirtualBus.call_model) ---------------------------------
    def set_present(self, dxl_id: int, ticks: float) -> None:
        """Put servo ``dxl_id`` at ``ticks`` (a hand guiding the limp arm in teach mode)."""
        self._pos[dxl_id] = float(ticks)

    def set_error_bits(self, dxl_id: int, bits: int) -> None:
        """Set the :class:`ServoFault` bits of servo ``dxl_id`` (0 clears them)."""
        self._faults[dxl_id] = int(bits)

    def state(self, dxl_id: int) -> dict:
        """Position, goal, speed [ticks/s], torque of servo ``dxl_id``."""
        return {
            "present": self._pos[dxl_id],
            "goal": self._goal[dxl_id],
            "speed_ticks_s": self._speed[dxl_id],
            "torque": self._torque[dxl_id],
        }

    def _target(self, dxl_id: int) -> float:
        return self._goal[dxl_id] + self.offset_ticks.get(dxl_id, 0.0)
