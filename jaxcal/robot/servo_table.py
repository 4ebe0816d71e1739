"""An arm's servo table (:class:`MotorConfig`: one :class:`~jaxcal.robot.motor.Motor` per
joint, in joint order), from its robot description or from a NICO motor-config JSON, and the
conversions of whole joint vectors to ticks and back within its limits.

NICO's JSON (``nico_humanoid_*.json``, pypot-derived) keeps ``angle_limit`` in raw motor degrees
``m`` (r_elbow_y: offset -136, NICO 180 deg = straight arm is m = 44, inside its limit
[-86, 45]); its wrists' degree scales come from the joints' roles (2 for ``wrist_z``, 4 for
``wrist_x``). pypot itself scales ticks by 4095 instead of 4096; the two differ by at most one
tick (0.088 deg) at the ends of the range.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence

import numpy as np

from jaxcal.errors import InvalidValueError, LimitError, ShapeError, check_choice
from jaxcal.robot.description import RobotDescription, load_robot
from jaxcal.robot.motor import (
    MAX_TICK,
    Motor,
    joint_to_ticks,
    ticks_to_joint,
)


def default_deg_scale(joint: str) -> float:
    """NICO degrees per joint degree, by the joint's role in NICO's arms: ``*wrist_z`` 2,
    ``*wrist_x`` 4 (the wrists' gears), anything else 1."""
    if joint.endswith("wrist_z"):
        return 2.0
    if joint.endswith("wrist_x"):
        return 4.0
    return 1.0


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
        return cls.from_description(load_robot())

    @classmethod
    def from_description(cls, robot: RobotDescription) -> MotorConfig:
        """The servo table of a robot description, as the Dynamixel driver and the twin's
        servos read it."""
        return cls(robot.servos, source=str(robot.path))

    @classmethod
    def from_json(
        cls,
        path: str | os.PathLike,
        joints: Sequence[str],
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
