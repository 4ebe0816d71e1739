"""NICO motor configuration (ids, types, offsets, orientations, angle limits) and the conversions
between joint angles [rad] and raw servo ticks.

NICO's convention (pypot-derived, as in NICO's ``nico_humanoid_*.json`` configs):

- NICO degrees ``d`` of a joint are joint degrees times the joint's NICO degree scale (2 for
  ``wrist_z``, 4 for ``wrist_x``, else 1; ``jaxcal.robot.constants.NICO_DEG_SCALE``).
- The raw motor angle ``m`` [deg] is ``m = (d + offset) * sign`` and ``d = sign * m - offset``,
  with ``sign = +1`` for ``"direct"`` and ``-1`` for ``"indirect"`` orientation.
- Raw ticks ``t = round(2048 + m * 4096 / 360)``: 0..4095 is -180..+179.91 deg (ROBOTIS: 2048 is
  the centre, 0.088 deg per tick). pypot itself scales by 4095 instead of 4096; the two differ by
  at most one tick (0.088 deg) at the ends of the range.
- ``angle_limit`` in the config is in raw motor degrees ``m`` (r_elbow_y: offset -136, NICO 180 deg
  = straight arm is m = 44, inside its limit [-86, 45]).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from jaxcal.errors import InvalidValueError, LimitError, ShapeError, check_choice
from jaxcal.robot.constants import JOINT_NAMES, NICO_DEG_SCALE, TICKS_PER_REV
from jaxcal.robot.description import RobotDescription, load_robot
from jaxcal.robot.servo_models import check_motor_type

#: Raw tick of motor angle 0 deg, and the valid tick range.
CENTER_TICK = TICKS_PER_REV // 2
MAX_TICK = TICKS_PER_REV - 1
ORIENTATIONS = ("direct", "indirect")


def default_deg_scale(joint: str) -> float:
    """NICO degrees per joint degree: from ``NICO_DEG_SCALE`` for the right arm's joints, else by
    role (``*wrist_z`` 2, ``*wrist_x`` 4, anything else 1)."""
    if joint in JOINT_NAMES:
        return float(NICO_DEG_SCALE[JOINT_NAMES.index(joint)])
    if joint.endswith("wrist_z"):
        return 2.0
    if joint.endswith("wrist_x"):
        return 4.0
    return 1.0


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
    """

    joint: str
    id: int
    type: str
    offset_deg: float
    orientation: str
    angle_limit_deg: tuple[float, float]
    deg_scale: float = 1.0

    def __post_init__(self):
        check_choice(f"orientation of {self.joint}", self.orientation, ORIENTATIONS)
        check_motor_type(self.type)
        if not 0 <= self.id <= 252:
            raise InvalidValueError(f"{self.joint}: Dynamixel id {self.id} not in 0..252")
        lo, hi = self.angle_limit_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InvalidValueError(f"{self.joint}: angle_limit {self.angle_limit_deg} not [lo<hi]")
        if not self.deg_scale > 0:
            raise InvalidValueError(f"{self.joint}: deg_scale {self.deg_scale} must be > 0")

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


@dataclasses.dataclass(frozen=True)
class MotorConfig:
    """The servos of one arm in joint order.

    Attributes:
        motors: one :class:`Motor` per joint, in ``joints`` order.
        source: where it came from (a motor-config JSON or a robot description).
    """

    motors: tuple[Motor, ...]
    source: str = ""

    def __post_init__(self):
        ids = [m.id for m in self.motors]
        if len(set(ids)) != len(ids):
            raise InvalidValueError(f"duplicate Dynamixel ids in {self.source}: {ids}")
        names = [m.joint for m in self.motors]
        if len(set(names)) != len(names):
            raise InvalidValueError(f"duplicate joints in {self.source}: {names}")

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def default(cls) -> MotorConfig:
        """NICO's right arm: the servo table of the ``nico-right`` description."""
        return cls.from_description(load_robot("nico-right"))

    @classmethod
    def from_description(cls, robot: RobotDescription) -> MotorConfig:
        """The servo table of a robot description, as the Dynamixel driver and the twin's
        servos read it."""
        motors = tuple(
            Motor(
                s.joint,
                s.id,
                s.model,
                s.offset_deg,
                "direct" if s.direction == 1 else "indirect",
                s.limit_deg,
                s.deg_scale,
            )
            for s in robot.servos
        )
        return cls(motors, source=str(robot.path))

    @classmethod
    def from_json(
        cls,
        path: str | os.PathLike,
        joints: Sequence[str] = JOINT_NAMES,
        deg_scale: Mapping[str, float] | None = None,
    ) -> MotorConfig:
        """Read NICO's JSON config (``{"motors": {name: {id, type, offset, orientation,
        angle_limit}}}``) and keep ``joints``, in that order. ``deg_scale`` overrides
        :func:`default_deg_scale` per joint. Raises InvalidValueError for unknown joints, types or
        orientations, and for a file that is not such a config."""
        try:
            with open(path) as f:
                doc = json.load(f)
        except (OSError, json.JSONDecodeError) as exc:
            raise InvalidValueError(f"cannot read NICO motor config {path}: {exc}") from exc
        table = doc.get("motors") if isinstance(doc, dict) else None
        if not isinstance(table, dict):
            raise InvalidValueError(f"{path} has no 'motors' table: not a NICO motor config")
        deg_scale = dict(deg_scale or {})
        motors = []
        for joint in joints:
            check_choice(f"joint (in {path})", joint, sorted(table))
            entry = table[joint]
            try:
                motors.append(
                    Motor(
                        joint=joint,
                        id=int(entry["id"]),
                        type=str(entry["type"]),
                        offset_deg=float(entry.get("offset", 0.0)),
                        orientation=str(entry.get("orientation", "direct")),
                        angle_limit_deg=tuple(float(v) for v in entry["angle_limit"]),
                        deg_scale=float(deg_scale.get(joint, default_deg_scale(joint))),
                    )
                )
            except (KeyError, TypeError, ValueError) as exc:
                if isinstance(exc, InvalidValueError):
                    raise
                raise InvalidValueError(f"{path}: motor {joint!r} is malformed: {exc!r}") from exc
        return cls(tuple(motors), source=str(path))

    # -- access ----------------------------------------------------------------------------------
    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(m.joint for m in self.motors)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(m.id for m in self.motors)

    @property
    def deg_scales(self) -> np.ndarray:
        return np.array([m.deg_scale for m in self.motors])

    def motor(self, joint: str) -> Motor:
        """The motor of ``joint``; InvalidValueError lists the joints."""
        check_choice("joint", joint, self.joints)
        return self.motors[self.joints.index(joint)]

    def by_id(self, dxl_id: int) -> Motor:
        """The motor with Dynamixel id ``dxl_id``; InvalidValueError lists the ids."""
        check_choice("Dynamixel id", dxl_id, self.ids)
        return self.motors[self.ids.index(dxl_id)]

    # -- conversions (arrays in joint order) -----------------------------------------------------
    def _check(self, x, what: str) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (len(self.motors),):
            raise ShapeError(f"{what} must have shape (..., {len(self.motors)}), got {x.shape}")
        return x

    def joints_to_ticks(self, q_rad) -> np.ndarray:
        """Joint angles [rad], shape (..., n) -> raw ticks (int64). Raises InvalidValueError for
        a result outside 0..4095 (not encodable)."""
        q = self._check(q_rad, "joint angles [rad]")
        t = np.stack([joint_to_ticks(m, q[..., i]) for i, m in enumerate(self.motors)], axis=-1)
        ticks = np.rint(t).astype(np.int64)
        bad = (ticks < 0) | (ticks > MAX_TICK)
        if np.any(bad):
            raise InvalidValueError(
                f"joint angles {q} give ticks {ticks} outside 0..{MAX_TICK} for "
                f"{[j for j, b in zip(self.joints, np.atleast_2d(bad).any(axis=0)) if b]}"
            )
        return ticks

    def ticks_to_joints(self, ticks) -> np.ndarray:
        """Raw ticks, shape (..., n) -> joint angles [rad]. Raises InvalidValueError for ticks
        outside 0..4095."""
        t = self._check(ticks, "ticks")
        if np.any((t < 0) | (t > MAX_TICK)):
            raise InvalidValueError(f"ticks {t} outside 0..{MAX_TICK}")
        return np.stack([ticks_to_joint(m, t[..., i]) for i, m in enumerate(self.motors)], axis=-1)

    def tick_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint allowed ticks (low, high), int arrays of shape (n,)."""
        lo, hi = zip(*(m.tick_limits() for m in self.motors))
        return np.array(lo), np.array(hi)

    def joint_limits_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """The config's angle limits in joint space [rad]: (lower, upper), shape (n,)."""
        lo, hi = zip(*(m.joint_limits_rad() for m in self.motors))
        return np.array(lo), np.array(hi)

    def within_limits(self, lower, upper) -> tuple[np.ndarray, np.ndarray]:
        """Joint limits ``lower``, ``upper`` (n,) [rad] narrowed to the config's angle limits
        (:meth:`joint_limits_rad`): the range an arm on these servos can really be sent to."""
        cfg_lo, cfg_hi = self.joint_limits_rad()
        return np.maximum(np.asarray(lower, float), cfg_lo), np.minimum(
            np.asarray(upper, float), cfg_hi
        )

    def check_ticks(self, ticks) -> np.ndarray:
        """Return ``ticks`` (int array, shape (n,)) if every tick is inside its motor's angle
        limit; else raise LimitError naming the joints."""
        ticks = np.asarray(ticks)
        if ticks.shape != (len(self.motors),):
            raise ShapeError(f"ticks must have shape ({len(self.motors)},), got {ticks.shape}")
        lo, hi = self.tick_limits()
        bad = (ticks < lo) | (ticks > hi)
        if np.any(bad):
            details = ", ".join(
                f"{m.joint} (id {m.id}) tick {t} not in [{a}, {b}]"
                for m, t, a, b, x in zip(self.motors, ticks, lo, hi, bad)
                if x
            )
            raise LimitError(f"goal outside the motor angle limits: {details}")
        return ticks
