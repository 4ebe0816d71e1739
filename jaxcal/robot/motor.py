"""One servo motor of an arm (:class:`Motor`: its Dynamixel id, model, zero offset, drive
direction, angle limit, gear scale and shadow servos) and the conversions between its joint's
angle [rad] and its raw ticks. The conventions are NICO's (pypot-derived), which fit any
Dynamixel arm:

- the joint's degrees ``d`` times ``deg_scale`` are the motor's "NICO degrees";
- the raw motor angle is ``m = (d + offset) * sign`` and ``d = sign * m - offset``, with
  ``sign = +1`` for ``"direct"`` and ``-1`` for ``"indirect"`` orientation (a description's
  ``direction``);
- raw ticks are ``t = round(2048 + m * 4096 / 360)``: 0..4095 is -180..+179.91 deg (ROBOTIS: 2048
  is the centre, 0.088 deg per tick).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.robot.servo_models import check_motor_type

#: Encoder resolution of the Dynamixel MX and X series [ticks per revolution] (ROBOTIS e-manual);
#: a robot description's ``servos.ticks_per_rev`` must equal it.
TICKS_PER_REV = 4096
#: Raw tick of motor angle 0 deg, and the valid tick range.
CENTER_TICK = TICKS_PER_REV // 2
MAX_TICK = TICKS_PER_REV - 1
ORIENTATIONS = ("direct", "indirect")
DRIVE_MODES = ("normal", "reverse")


def motor_deg_to_ticks(m_deg) -> np.ndarray:
    """Raw motor angle [deg] -> raw ticks, unrounded (float)."""
    return CENTER_TICK + np.asarray(m_deg, dtype=float) * TICKS_PER_REV / 360.0


def ticks_to_motor_deg(ticks) -> np.ndarray:
    """Raw ticks -> raw motor angle [deg]."""
    return (np.asarray(ticks, dtype=float) - CENTER_TICK) * 360.0 / TICKS_PER_REV


@dataclasses.dataclass(frozen=True)
class Motor:
    """One servo of the config.

    Attributes:
        joint: joint name.
        id: Dynamixel id.
        type: motor type ("MX-64", "MX-28", "SR-SEED28", ...).
        offset_deg: NICO offset [NICO deg].
        orientation: "direct" or "indirect".
        angle_limit_deg: (low, high) [raw motor deg].
        deg_scale: NICO degrees per joint degree.
        shadows: ``(id, direction)`` of the servos that follow this one (a WidowX's shoulder
            and elbow have two), ``direction`` relative to this one's.
        drive_mode: ``"normal"`` or ``"reverse"``: the X series' Drive_Mode bit 0, the direction
            the servo's firmware turns (Protocol 2.0); jaxcal's ticks are the same either way.
        todo: the fields still to fill in (a template's placeholders: ``jaxcal robot init``);
            hardware refuses a servo with any.
    """

    joint: str
    id: int
    type: str
    offset_deg: float
    orientation: str
    angle_limit_deg: tuple[float, float]
    deg_scale: float = 1.0
    shadows: tuple[tuple[int, int], ...] = ()
    drive_mode: str = "normal"
    todo: tuple[str, ...] = ()

    def __post_init__(self):
        check_choice(f"orientation of {self.joint}", self.orientation, ORIENTATIONS)
        check_choice(f"drive_mode of {self.joint}", self.drive_mode, DRIVE_MODES)
        check_motor_type(self.type)
        if not 0 <= self.id <= 252:
            raise InvalidValueError(f"{self.joint}: Dynamixel id {self.id} not in 0..252")
        lo, hi = self.angle_limit_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InvalidValueError(f"{self.joint}: angle_limit {self.angle_limit_deg} not [lo<hi]")
        if not self.deg_scale > 0:
            raise InvalidValueError(f"{self.joint}: deg_scale {self.deg_scale} must be > 0")
        for sid, sdir in self.shadows:
            if not 0 <= sid <= 252 or sdir not in (1, -1):
                raise InvalidValueError(
                    f"{self.joint}: a shadow is (id 0..252, direction 1 or -1), got {(sid, sdir)}"
                )
            if sid == self.id:
                raise InvalidValueError(f"{self.joint}: a shadow has its primary's id {sid}")

    @property
    def direction(self) -> int:
        """+1 (``"direct"``) or -1 (``"indirect"``)."""
        return 1 if self.orientation == "direct" else -1

    @property
    def sign(self) -> float:
        return 1.0 if self.orientation == "direct" else -1.0

    def tick_limits(self) -> tuple[int, int]:
        """The integer ticks inside ``angle_limit_deg`` and inside 0..4095: (low, high)."""
        lo, hi = motor_deg_to_ticks(self.angle_limit_deg)
        lo_t = max(math.ceil(float(lo) - 1e-9), 0)
        hi_t = min(math.floor(float(hi) + 1e-9), MAX_TICK)
        if lo_t > hi_t:
            raise InvalidValueError(f"{self.joint}: angle_limit {self.angle_limit_deg} is empty")
        return lo_t, hi_t

    def joint_limits_rad(self) -> tuple[float, float]:
        """Joint-space limits [rad] of :meth:`tick_limits`: every joint angle inside rounds to a
        tick inside the limits."""
        a, b = (float(ticks_to_joint(self, t)) for t in self.tick_limits())
        return min(a, b), max(a, b)


def joint_to_ticks(motor: Motor, q_rad) -> np.ndarray:
    """Joint angle [rad] -> raw ticks (float, unrounded)."""
    d = np.rad2deg(np.asarray(q_rad, dtype=float)) * motor.deg_scale
    return motor_deg_to_ticks((d + motor.offset_deg) * motor.sign)


def ticks_to_joint(motor: Motor, ticks) -> np.ndarray:
    """Raw ticks -> joint angle [rad]."""
    d = motor.sign * ticks_to_motor_deg(ticks) - motor.offset_deg
    return np.deg2rad(d / motor.deg_scale)
