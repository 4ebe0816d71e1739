"""The rigs the fault benchmark runs a calibration on, and how it scores a run.

- ``evdev``: the in-process twin with its touches through a FIFO and evdev's reader
  (:class:`~jaxcal.backends.twin.touch_faults.TwinEventScreen`), touchscreen faults injected there;
- ``bus``: the twin served as hardware (:class:`~jaxcal.backends.twin.serve.TwinServer`: the
  real ``dynamixel_sdk`` on a virtual bus, the touches through its FIFO), bus faults injected
  into the virtual bus;
- ``twin``: the plain in-process twin (process and disk faults).

Every rig runs the same small collection (:data:`SMALL`: 6 height nodes, 13 touches) of one
arm (:class:`FaultArm`: ``nico-right`` unless ``--robot`` names another).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import signal
import tempfile
from pathlib import Path

import numpy as np

from jaxcal.backends.dynamixel import DynamixelArm
from jaxcal.backends.open import BackendSpec, OpenBackend
from jaxcal.backends.twin import default_profile, make_twin
from jaxcal.backends.twin.serve import TwinServer
from jaxcal.backends.twin.touch_faults import TwinEventScreen
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.robot.description import RobotDescription, load_robot, robot_ref
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.robot.servo_table import MotorConfig

SMALL = CalibrationConfig(
    grid_shape=(2, 3), line_counts=(3, 0, 0, 0, 0, 0, 0), random_per_quadrant=1
)
SEED = 0  # the twin's noise seed
#: the driver over the "move" clock (see tests/backends/test_twin_hil.py): a wide arrival
#: tolerance, fast polls; nothing in the physics changes
DRIVER = {"tolerance_ticks": 32, "poll_interval_s": 0.001}
#: NICO's twin's touch noise [px, std per axis] (its default profile's ``touch_noise_px``)
TOUCH_NOISE_PX = float(default_profile().get("screen", "touch_noise_px"))
#: a touch of the faulted run has *changed* when it lands farther than this from the reference's
#: record of the same target [px]: two presses of one target that differ only in their noise
#: draws (a fault that shifts the timeline shifts the twin's draws) differ per axis by
#: N(0, 2 sigma^2), so by 5 sqrt(2) sigma at most but for a chance of exp(-12.5) = 4e-6 a touch,
#: plus up to 1 px per axis of the panel's rounding to whole pixels (the evdev FIFO carries whole
#: pixels exactly): 8.5 px = 2.1 mm at sigma = 1 px. Beyond it the touch itself moved: a ghost
#: taken for it (GHOST_MIN_PX, 400 px, away), or the arm meeting the glass elsewhere (after a
#: press made again or a resumed move, the twin's gear play and servo band put a link at
#: another rest angle: the first contact then lands up to 10 mm away)
SAME_TOUCH_PX = (5.0 * TOUCH_NOISE_PX + 1.0) * float(np.sqrt(2.0))


def same_touch_px(noise_px: float) -> float:
    """:data:`SAME_TOUCH_PX` for a twin whose touch noise is ``noise_px``."""
    return (5.0 * noise_px + 1.0) * float(np.sqrt(2.0))


@dataclasses.dataclass(frozen=True)
class FaultArm:
    """The arm the matrix runs on: its description, default twin profile and servo table, the
    servos the bus faults hit (``silent_id``: the third joint's, which stops answering or
    raises an error bit; ``limit_id``: the first joint's, whose own limits shut), and the first
    shadow servo (``shadow_id``, None without shadows), which the shadow row makes slip."""

    desc: RobotDescription

    @classmethod
    def of(cls, robot: str | None = None) -> FaultArm:
        return cls(load_robot(robot))

    @functools.cached_property
    def profile(self):
        return default_profile(self.desc)

    @functools.cached_property
    def config(self) -> MotorConfig:
        return MotorConfig.from_description(self.desc)

    @property
    def same_touch_px(self) -> float:
        return same_touch_px(float(self.profile.get("screen", "touch_noise_px")))

    @property
    def silent_id(self) -> int:
        return self.config.motors[2].id

    @property
    def limit_id(self) -> int:
        return self.config.motors[0].id

    @property
    def shadow_id(self) -> int | None:
        return next((sid for m in self.config.motors for sid, _ in m.shadows), None)

    def spec(self) -> BackendSpec:
        """The twin of this arm, as ``jaxcal calibrate --backend twin --robot R`` opens it."""
        return BackendSpec("twin", robot=robot_ref(self.desc))

    def cli(self) -> list[str]:
        return ["--robot", robot_ref(self.desc)]


class Hang(BaseException):
    """A trial ran past its time bound (raised by :func:`bounded`)."""


@contextlib.contextmanager
def bounded(seconds: float):
    """Raise :class:`Hang` in this (main) thread if the block runs longer than ``seconds``."""

    def ring(*_):
        raise Hang(f"no result within {seconds:.0f} s")

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def evdev_rig(workdir: Path, arm: FaultArm | None = None, faults: dict | None = None, profile=None):
    """``open_with`` for :func:`jaxcal.runs.collect.calibrate`: the in-process twin of ``arm``
    (default ``nico-right``) with ``profile`` (default: its default profile), its touches
    through evdev (``faults``: press index -> kind, shared and editable while it runs)."""
    count = {"n": 0}
    faults = {} if faults is None else faults
    profile = (arm or FaultArm.of()).profile if profile is None else profile

    def open_with(spec: BackendSpec) -> OpenBackend:
        twin_arm, screen = make_twin(profile, seed=spec.seed)
        count["n"] += 1
        path = Path(workdir) / f"touch-{count['n']}.events"
        ev = TwinEventScreen(screen, path, faults, seed=SEED)
        open_with.screen = ev
        meta = {"twin_profile_id": profile.id, "twin_seed": spec.seed}
        guess = nominal_screen_frame(profile.robot)
        return OpenBackend(twin_arm, ev, {**meta, "touch": "evdev FIFO"}, guess, True)

    return open_with


class BusRig:
    """The served twin; ``open_with`` opens a DynamixelArm on its port and its touch FIFO (a
    resume opens them again: the bus and the twin behind it live on, as hardware does)."""

    def __init__(self, arm: FaultArm):
        self.arm = arm
        self.server = TwinServer(arm.profile, seed=SEED, robot=arm.desc, time_mode="move")

    def __enter__(self):
        self.server.start()
        return self

    def __exit__(self, *exc):
        self.server.stop()
        return False

    def open_with(self, spec: BackendSpec) -> OpenBackend:
        desc = self.arm.desc
        arm = DynamixelArm(self.server.serial_port, robot=desc, **DRIVER)
        screen = self.server.touchscreen()
        meta = {"twin_profile_id": self.arm.profile.id, "served": "virtual bus + FIFO"}
        return OpenBackend(arm, screen, meta, nominal_screen_frame(desc), False)

    @property
    def bus(self):
        return self.server.bus


def scratch(prefix: str) -> tempfile.TemporaryDirectory:
    return tempfile.TemporaryDirectory(prefix=f"jaxcal-faults-{prefix}-")


def _key(ds, i: int) -> tuple:
    """A record's identity: its index in the collection, its target set and target pixel."""
    return int(ds.index[i]), str(ds.set[i]), tuple(float(v) for v in ds.target_px[i])


def score(ds, ref, expect_miss: int | None = None, same_px: float = SAME_TOUCH_PX) -> dict:
    """How the faulted run's dataset compares with the fault-free reference, record by record
    (matched by :func:`_key`: index, target set and target pixel, not by where they landed).
    ``lost``: the reference's records that are missing or repeated, its touches that are no
    longer touches, and records the reference does not have (the record ``expect_miss``, if
    given, must be a miss: what the panel reported); ``changed``: touches that are there but
    landed farther than ``same_px`` (:data:`SAME_TOUCH_PX`: the twin's noise) from the reference's
    (``changed_at``: their indices); ``max_shift_px``: the farthest a matched touch moved;
    ``identical``: the very same records and metadata."""
    rows: dict[tuple, list[int]] = {}
    for i in range(len(ds)):
        rows.setdefault(_key(ds, i), []).append(i)
    known = {_key(ref, i) for i in range(len(ref))}
    lost = sum(len(v) for k, v in rows.items() if k not in known)  # records of nothing
    changed, shift = [], 0.0
    for j in range(len(ref)):
        found = rows.get(_key(ref, j), [])
        if not found:
            lost += 1
            continue
        lost += len(found) - 1  # repeated
        i = found[0]
        if j == expect_miss:
            lost += int(ds.status[i] != "miss")
        elif ref.status[j] == "touch" and ds.status[i] != "touch":
            lost += 1
        elif ref.status[j] == "touch":
            d = float(np.hypot(*(ds.c_r[i] - ref.c_r[j])))
            if d > same_px:
                changed.append(int(ref.index[j]))
            shift = max(shift, d)
    same = len(ds) == len(ref) and ds.equals(ref)
    return {
        "lost": int(lost),
        "changed": len(changed),
        "changed_at": changed,
        "max_shift_px": shift,
        "identical": bool(same),
    }
