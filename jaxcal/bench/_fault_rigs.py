"""The rigs the fault benchmark runs a calibration on, and how it scores a run.

- ``evdev``: the in-process twin with its touches through a FIFO and evdev's reader
  (:class:`~jaxcal.backends.twin.faults.TwinEventScreen`), touchscreen faults injected there;
- ``bus``: the twin served as hardware (:class:`~jaxcal.backends.twin.serve.TwinServer`: the
  real ``dynamixel_sdk`` on a virtual bus, the touches through its FIFO), bus faults injected
  into the virtual bus;
- ``twin``: the plain in-process twin (process and disk faults).

Every rig runs the same small collection (:data:`SMALL`: 6 height nodes, 13 touches).
"""

from __future__ import annotations

import contextlib
import signal
import tempfile
from pathlib import Path

import numpy as np

from jaxcal.backends.dynamixel import DynamixelArm
from jaxcal.backends.open import OpenBackend
from jaxcal.backends.twin import default_profile, make_twin
from jaxcal.backends.twin.faults import TwinEventScreen
from jaxcal.backends.twin.serve import TwinServer
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.robot.scene import nominal_screen_frame

SMALL = CalibrationConfig(
    grid_shape=(2, 3), line_counts=(3, 0, 0, 0, 0, 0, 0), random_per_quadrant=1
)
SEED = 0  # the twin's noise seed
#: the driver over the "move" clock (see tests/test_twin_hil.py): a wide arrival tolerance, fast
#: polls; nothing in the physics changes
DRIVER = {"tolerance_ticks": 32, "poll_interval_s": 0.001}
#: a touch of the faulted run is lost when it lands farther than this from the reference's [px,
#: 25 mm]: a run whose timeline a fault changed (a press made again, a resumed move) repeats the
#: rest within the twin's repeatability (its gear play: mm, rarely 1 cm), and a ghost taken
#: for the touch lands at least GHOST_MIN_PX (400 px) away
MATCH_PX = 100.0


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


def evdev_rig(workdir: Path, faults: dict | None = None):
    """``open_with`` for :func:`jaxcal.calib.run.calibrate`: the in-process twin, its touches
    through evdev (``faults``: press index -> kind, shared and editable while it runs)."""
    count = {"n": 0}
    faults = {} if faults is None else faults

    def open_with(spec: dict) -> OpenBackend:
        arm, screen = make_twin(default_profile(), seed=spec.get("seed"))
        count["n"] += 1
        path = Path(workdir) / f"touch-{count['n']}.events"
        ev = TwinEventScreen(screen, path, faults, seed=SEED)
        open_with.screen = ev
        meta = {"twin_profile_id": default_profile().id, "twin_seed": spec.get("seed")}
        return OpenBackend(arm, ev, {**meta, "touch": "evdev FIFO"}, nominal_screen_frame(), True)

    return open_with


class BusRig:
    """The served twin; ``open_with`` opens a DynamixelArm on its port and its touch FIFO (a
    resume opens them again: the bus and the twin behind it live on, as hardware does)."""

    def __init__(self):
        self.server = TwinServer(default_profile(), seed=SEED, protocol=1.0, time_mode="move")

    def __enter__(self):
        self.server.start()
        return self

    def __exit__(self, *exc):
        self.server.stop()
        return False

    def open_with(self, spec: dict) -> OpenBackend:
        arm = DynamixelArm(self.server.serial_port, protocol=1.0, **DRIVER)
        screen = self.server.touchscreen()
        meta = {"twin_profile_id": default_profile().id, "served": "virtual bus + FIFO"}
        return OpenBackend(arm, screen, meta, nominal_screen_frame(), False)

    @property
    def bus(self):
        return self.server.bus


def scratch(prefix: str) -> tempfile.TemporaryDirectory:
    return tempfile.TemporaryDirectory(prefix=f"jaxcal-faults-{prefix}-")


def score(ds, ref, expect_miss: int | None = None) -> dict:
    """How the faulted run's dataset compares with the fault-free reference: ``lost`` counts
    the reference's touches that are missing, repeated, no longer touches, or land farther than
    :data:`MATCH_PX` from where they did (the touch ``expect_miss``, if given, must be a miss:
    what the panel reported); ``max_shift_px``: the farthest a touch moved; ``identical``: the
    very same records and metadata."""
    lost, shift = abs(len(ds) - len(ref)), 0.0
    for i in range(min(len(ds), len(ref))):
        if i == expect_miss:
            lost += int(ds.status[i] != "miss")
        elif ref.status[i] == "touch" and ds.status[i] != "touch":
            lost += 1
        elif ref.status[i] == "touch":
            d = float(np.hypot(*(ds.c_r[i] - ref.c_r[i])))
            lost += int(d > MATCH_PX)
            shift = max(shift, d)
    same = len(ds) == len(ref) and ds.equals(ref)
    return {"lost": int(lost), "max_shift_px": shift, "identical": bool(same)}
