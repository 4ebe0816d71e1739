"""The choice of a backend: :func:`open_backend` turns a backend spec (what ``jaxcal calibrate``
and :func:`jaxcal.calib.run.calibrate` record in a run folder's ``run.json``) into an open arm
and touchscreen.

Specs (a dict; unused keys may be None):

- ``{"backend": "twin", "profile": PATH | None, "seed": INT | None, "session": INT}``: the NICO
  digital twin (:func:`jaxcal.backends.twin.make_twin`; no profile: the default fitted one;
  ``session``, default 1: which session of the profile's screen moves this run is).
- ``{"backend": "dynamixel", "port": DEVICE, "config": MOTOR_JSON, "touch": EVDEV_DEVICE,
  "protocol": 1.0 | 2.0}``: the real arm on a Dynamixel bus and an evdev touchscreen.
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
from jaxcal.robot.scene import nominal_screen_frame

BACKENDS = ("twin", "dynamixel")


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


#: what each option of the dynamixel backend is
DYNAMIXEL_OPTIONS = {
    "port": "the serial port, e.g. /dev/ttyUSB0",
    "config": "NICO's motor-config JSON",
    "touch": "the touchscreen's event device, /dev/input/eventN",
}


def check_spec(spec: dict) -> None:
    """What can be checked before anything is opened or a run folder made: the backend, its
    session, every option it needs (all the missing ones at once), the files it names."""
    check_choice("backend", spec.get("backend"), BACKENDS)
    check_backend_session(spec["backend"], spec.get("session"))
    if spec["backend"] == "twin":
        if spec.get("profile"):
            TwinProfile.load(spec["profile"])
        return
    missing = [f"--{k} ({what})" for k, what in DYNAMIXEL_OPTIONS.items() if not spec.get(k)]
    if missing:
        raise InvalidValueError(f"backend 'dynamixel' needs {'; '.join(missing)}")
    absent = [f"--{k} {spec[k]}" for k in DYNAMIXEL_OPTIONS if not Path(spec[k]).exists()]
    if absent:
        raise InvalidValueError(f"no such file or device: {'; '.join(absent)}")


def open_backend(spec: dict) -> OpenBackend:
    """Open the backend ``spec`` names (see the module docstring)."""
    check_spec(spec)
    session = check_backend_session(spec["backend"], spec.get("session"))
    if spec["backend"] == "twin":
        profile = TwinProfile.load(spec["profile"]) if spec.get("profile") else default_profile()
        arm, screen = make_twin(profile, seed=spec.get("seed"), session=session)
        meta = {"twin_profile_id": profile.id, "twin_seed": spec.get("seed")}
        if session != 1:  # (session 1: the metadata every run had before sessions existed)
            meta["twin_session"] = session
        return OpenBackend(arm, screen, meta, nominal_screen_frame(), True)
    from jaxcal.backends.evdev.screen import EvdevTouchscreen  # evdev: Linux only

    arm = DynamixelArm(spec["port"], spec["config"], protocol=float(spec.get("protocol", 1.0)))
    try:
        screen = EvdevTouchscreen.open(spec["touch"])
    except BaseException:
        arm.close()
        raise
    return OpenBackend(arm, screen, {"port": spec["port"], "touch": spec["touch"]}, None, False)
