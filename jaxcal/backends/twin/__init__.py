"""The digital twin of an arm: MuJoCo physics of its robot description's model deformed by a
hidden profile, behind the same ``Arm`` and ``Touchscreen`` interfaces as the real robot.

    arm, screen = make_twin()                       # NICO's right arm, its default profile
    arm, screen = make_twin("profile.toml", seed=3)
    arm, screen = make_twin(robot="wx250s")         # another arm, its default profile

What a profile holds never leaves the twin: the objects expose only the interface (the reality
is a private attribute), and datasets record the profile's ``id`` hash, not its values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxcal.backends.base import Arm, Touch, Touchscreen
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.backends.twin.profile import default_profile as default_profile
from jaxcal.backends.twin.random_profile import random_profile
from jaxcal.backends.twin.reality import TwinReality
from jaxcal.backends.twin.servos import bus_command, servo_grid
from jaxcal.errors import InvalidValueError
from jaxcal.robot.description import RobotDescription, load_robot
from jaxcal.robot.motor import MAX_TICK, ticks_to_joint
from jaxcal.robot.servo_table import MotorConfig

__all__ = [
    "TwinArm",
    "TwinTouchscreen",
    "TwinProfile",
    "make_twin",
    "default_profile",
    "random_profile",
]


class TwinArm(Arm):
    """The twin's arm: moves in simulated time (``move_to`` returns at once in wall time).

    Goals and speeds are quantised as a Dynamixel bus carries them (integer goal ticks of the
    robot's servo table, integer speed units of ``protocol``), like the real servos only take
    them, and the speeds are those a Dynamixel driver computes: from the last read-back rounded
    to the servos' own tick grid (NICO's elbow's is 0.38 tick off the twin encoder's). So this
    arm and a ``DynamixelArm`` on ``jaxcal twin serve`` command the physics identically."""

    def __init__(self, reality: TwinReality, protocol: float | None = None):
        # the same limits as a DynamixelArm: the model's within the servos' whole-tick range
        robot = reality.profile.robot
        config = MotorConfig.from_description(robot)
        model = robot.model()
        lower, upper = config.within_limits(model.lower, model.upper)
        super().__init__(robot.joint_names, lower, upper, robot.max_speed_rad_s)
        self._reality = reality
        self._protocol = float(robot.protocol if protocol is None else protocol)
        self._config = config
        ends = np.array(
            [[float(ticks_to_joint(m, t)) for m in config.motors] for t in (0, MAX_TICK)]
        )
        self._encoder_range = (ends.min(axis=0), ends.max(axis=0))
        self._last_read = None

    def _read(self) -> np.ndarray:
        # the encoder saturates at its last tick, as the bus serves it (a link pushed past it)
        self._last_read = np.clip(self._reality.read_encoder(), *self._encoder_range)
        return self._last_read.copy()

    def _move(self, q_goal, speeds, duration) -> None:
        if self._last_read is not None:  # move_to read the joints just before
            speeds = np.abs(q_goal - servo_grid(self._last_read, self._config)) / duration
        q_goal, speeds = bus_command(q_goal, speeds, self._config, protocol=self._protocol)
        self._reality.move(q_goal, speeds, duration)

    def _set_torque(self, enabled: bool) -> None:
        self._reality.set_torque(enabled)

    def _close(self) -> None:
        pass

    @property
    def sim_time(self) -> float:
        """Simulated seconds since the twin started."""
        return float(self._reality.data.time)


class TwinTouchscreen(Touchscreen):
    """The twin's touchscreen: touches come from first contacts of the finger during moves."""

    def __init__(self, reality: TwinReality):
        self._reality = reality
        w, h = (int(v) for v in reality.resolution)
        self.resolution_px = (w, h)
        self.size_mm = None  # like most real panels through evdev: unknown unless reported

    def wait_touch(self, timeout: float) -> Touch | None:
        if not self._reality.touches and timeout > 0:
            self._reality.hold(timeout)  # time passes, the arm holds still
        return self._reality.touches.pop(0) if self._reality.touches else None

    def flush(self) -> None:
        self._reality.touches.clear()


def make_twin(
    profile: TwinProfile | str | Path | None = None,
    seed: int | None = None,
    q_start=None,
    session: int = 1,
    robot: RobotDescription | str | None = None,
) -> tuple[TwinArm, TwinTouchscreen]:
    """An arm and a touchscreen sharing one simulated reality.

    Args:
        profile: a profile (its robot is the twin's), a TOML path (a profile of ``robot``), or
            None for ``robot``'s default profile.
        seed: seed of the twin's noise (default: the profile's).
        q_start: initial joints [rad] (default: the ``home`` keyframe).
        session: which session this is (from 1): where the profile's screen moves put the
            screen (:mod:`jaxcal.backends.twin.moves`; no moves: the same twin in every one).
        robot: the arm (a description, a shipped robot's name or a description's path; default
            ``nico-right``) of a profile given by its path or of the default profile."""
    if profile is None:
        profile = default_profile(robot)
    elif not isinstance(profile, TwinProfile):
        profile = TwinProfile.load(profile, robot)
    elif robot is not None and _name(robot) != profile.robot.name:
        raise InvalidValueError(
            f"the profile is of robot {profile.robot.name!r}, not {_name(robot)!r}"
        )
    reality = TwinReality(profile, q_start=q_start, seed=seed, session=session)
    return TwinArm(reality), TwinTouchscreen(reality)


def _name(robot: RobotDescription | str) -> str:
    return (robot if isinstance(robot, RobotDescription) else load_robot(robot)).name
