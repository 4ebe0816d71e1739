"""The choice of a backend: a :class:`BackendSpec` (what ``jaxcal calibrate`` and the collection
functions of :mod:`jaxcal.runs` record in a run folder's ``run.json``) and :func:`open_backend`,
which turns it into an open arm and touchscreen.

- ``BackendSpec("twin", profile=PATH | None, seed=INT | None, session=INT | None)``: the arm's
  digital twin (:func:`jaxcal.backends.twin.make_twin`; no profile: the robot's default one;
  ``session``, default 1: which session of the profile's screen moves this run is).
- ``BackendSpec("dynamixel", port=DEVICE, touch=EVDEV_DEVICE, motor_config=MOTOR_JSON | None,
  protocol=1.0 | 2.0 | None)``: the real arm on a Dynamixel bus (its servo table: the robot
  description's, or NICO's motor-config JSON) and an evdev touchscreen.

Either one is of the arm ``robot`` names (a shipped description's name or a description's path;
None: ``nico-right``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from jaxcal.backends.base import Arm, Touchscreen
from jaxcal.backends.dynamixel import DynamixelArm
from jaxcal.backends.twin import default_profile, make_twin
from jaxcal.backends.twin.moves import check_session
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.robot.description import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame

BACKENDS = ("twin", "dynamixel")


@dataclasses.dataclass(frozen=True)
class BackendSpec:
    """Which backend a run opens, with its options (those another backend does not use stay
    None). Stored in ``run.json`` as :meth:`to_dict` gives it; a resumed run reads it back."""

    backend: str = "twin"
    profile: str | None = None  # twin: profile TOML (None: the default fitted profile)
    seed: int | None = None  # twin: noise seed (None: the profile's)
    session: int | None = None  # twin: which session of the profile's screen moves (None: 1)
    port: str | None = None  # dynamixel: the serial port
    motor_config: str | None = None  # dynamixel: the motor-config JSON
    touch: str | None = None  # dynamixel: the touchscreen's event device
    protocol: float | None = None  # dynamixel: 1.0 or 2.0 (None: the robot's)
    robot: str | None = None  # the arm: a description's name or path (None: nico-right)

    def __post_init__(self):
        for key in ("profile", "robot"):  # a Path is stored as its string
            if getattr(self, key) is not None:
                object.__setattr__(self, key, str(getattr(self, key)))

    @classmethod
    def of(cls, backend: BackendSpec | str) -> BackendSpec:
        """``backend`` as a spec: a spec as it is, a backend's name with no options."""
        if isinstance(backend, cls):
            return backend
        if isinstance(backend, str):
            return cls(backend)
        raise InvalidValueError(
            f"backend must be a BackendSpec or one of {', '.join(BACKENDS)}; got {backend!r}"
        )

    def to_dict(self) -> dict:
        """The run file's form (``config``: the motor config; ``session``, ``protocol`` and
        ``robot`` only when set, as run files had them before)."""
        out = {
            "backend": self.backend,
            "profile": self.profile,
            "seed": self.seed,
            "port": self.port,
            "touch": self.touch,
            "config": self.motor_config,
        }
        if self.session is not None:
            out["session"] = self.session
        if self.protocol is not None:
            out["protocol"] = self.protocol
        if self.robot is not None:
            out["robot"] = self.robot
        return out

    @classmethod
    def from_dict(cls, d: dict) -> BackendSpec:
        known = {"backend", "profile", "seed", "session", "port", "touch", "config", "protocol"}
        known.add("robot")
        unknown = sorted(set(d) - known)
        if unknown:
            raise InvalidValueError(
                f"backend spec: unknown keys {unknown}; valid: {', '.join(sorted(known))}"
            )
        d = dict(d)
        d["motor_config"] = d.pop("config", None)
        return cls(**d)


@dataclasses.dataclass
class OpenBackend:
    """An opened backend. ``meta``: what identifies it in the run's metadata;
    ``screen_guess``: where the screen roughly is (the twin: our scene's placement; hardware:
    None, the user teaches the reference points); ``reenact``: whether a resumed run replays
    the journaled moves on it (the twin, which restarts from home; not hardware)."""

    arm: Arm
    screen: Touchscreen
    meta: dict
    screen_guess: ScreenFrame | None
    reenact: bool

    def close(self) -> None:
        self.arm.close()
        self.screen.close()


def check_backend_session(backend: str, session) -> int:
    """The session a run of ``backend`` is (None: 1); only the twin has others."""
    if session is None:
        return 1
    if backend != "twin" and session != 1:
        raise InvalidValueError(
            f"session {session!r}: only the twin backend has sessions (its screen moves); "
            f"backend {backend!r} is whatever the hardware is"
        )
    return check_session(session)


#: what each option of the dynamixel backend is (``config`` may be left out: the servo table of
#: the robot's description)
DYNAMIXEL_OPTIONS = {
    "port": "the serial port, e.g. /dev/ttyUSB0",
    "touch": "the touchscreen's event device, /dev/input/eventN",
}


def check_spec(spec: BackendSpec) -> None:
    """What can be checked before anything is opened or a run folder made: the backend, its
    session, every option it needs (all the missing ones at once), the files it names."""
    check_choice("backend", spec.backend, BACKENDS)
    check_backend_session(spec.backend, spec.session)
    robot = load_robot(spec.robot)
    if spec.backend == "twin":
        if spec.profile:
            TwinProfile.load(spec.profile, robot)
        return
    given = spec.to_dict()
    missing = [f"--{k} ({what})" for k, what in DYNAMIXEL_OPTIONS.items() if not given[k]]
    if missing:
        raise InvalidValueError(f"backend 'dynamixel' needs {'; '.join(missing)}")
    named = [k for k in ("port", "touch", "config") if given[k]]
    absent = [f"--{k} {given[k]}" for k in named if not Path(given[k]).exists()]
    if absent:
        raise InvalidValueError(f"no such file or device: {'; '.join(absent)}")


def open_backend(spec: BackendSpec) -> OpenBackend:
    """Open the backend ``spec`` names (see the module docstring)."""
    check_spec(spec)
    session = check_backend_session(spec.backend, spec.session)
    robot = load_robot(spec.robot)
    if spec.backend == "twin":
        profile = TwinProfile.load(spec.profile, robot) if spec.profile else default_profile(robot)
        arm, screen = make_twin(profile, seed=spec.seed, session=session)
        meta = {"twin_profile_id": profile.id, "twin_seed": spec.seed}
        if session != 1:  # (session 1: the metadata every run had before sessions existed)
            meta["twin_session"] = session
        return OpenBackend(arm, screen, meta, nominal_screen_frame(robot), True)
    from jaxcal.backends.evdev.touchscreen import EvdevTouchscreen  # evdev: Linux only

    arm = DynamixelArm(spec.port, spec.motor_config, protocol=spec.protocol, robot=robot)
    try:
        screen = EvdevTouchscreen.open(spec.touch)
    except BaseException:
        arm.close()
        raise
    return OpenBackend(arm, screen, {"port": spec.port, "touch": spec.touch}, None, False)
