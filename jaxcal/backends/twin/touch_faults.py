"""Touchscreen faults for the twin served as hardware (:class:`~jaxcal.backends.twin.serve.
TwinServer`): a touch sink that writes the twin's presses into its evdev FIFO with faults a real
panel and its USB link produce, so that they reach the calibration through evdev's own reader.

Faults (``FaultyTouchSink(..., faults={press_index: kind})``; presses count from 0, every press
the twin makes):

- ``ghost``: before the press, a tap somewhere else on the panel (a touch while the finger is
  still in the air: a charger's noise, a sleeve);
- ``double``: the press is followed by a second tap next to it 0.1 s after its lift;
- ``lost_up``: the press's lift frame never comes (the next press arrives while the reader still
  thinks the finger is down);
- ``syn_dropped``: the kernel's buffer overflowed: a ``SYN_DROPPED`` and the press's touch-down
  frame is lost;
- ``miss``: the panel does not see the press at all (nothing is written);
- ``unplug``: the panel is unplugged as the finger comes down and plugged in again at once: a
  new device node (FIFO) at the same path; the press is lost.

Needs python-evdev (Linux), as the evdev backend does; the twin itself does not.
"""

from __future__ import annotations

import os

import numpy as np
from evdev import ecodes as e

from jaxcal.backends.base import Touch, Touchscreen
from jaxcal.backends.evdev.events import down_events, event, px_to_axis
from jaxcal.backends.evdev.touchscreen import EvdevTouchscreen
from jaxcal.backends.twin.servos import FifoTouchSink
from jaxcal.backends.twin.touch_stream import touch_axes
from jaxcal.errors import InvalidValueError

TOUCH_FAULTS = ("ghost", "double", "lost_up", "syn_dropped", "miss", "unplug")
GHOST_MIN_PX = 400.0  # a ghost lands at least this far from the real press [px]
DOUBLE_DELAY_S = 0.1  # the second tap of a double, after the lift [s]
LIFT_S = 0.05  # TwinEventScreen lifts each press this long after its touch-down [s]


class FaultyTouchSink(FifoTouchSink):
    """A :class:`FifoTouchSink` that injects ``faults`` (press index -> kind, see the module
    docstring); ``seed`` places the ghosts. Picklable, like its base."""

    def __init__(self, path, absinfo, resolution_px, faults=None, seed: int = 0):
        super().__init__(path, absinfo, resolution_px)
        self.faults = {int(k): str(v) for k, v in dict(faults or {}).items()}
        bad = sorted(set(self.faults.values()) - set(TOUCH_FAULTS))
        if bad:
            raise InvalidValueError(f"unknown touch faults {bad}; valid: {list(TOUCH_FAULTS)}")
        self.seed = int(seed)
        self.presses = 0
        self._current: tuple[str | None, float, float] = (None, 0.0, 0.0)

    def press(self, px: float, py: float, t: float) -> None:
        self.open()
        kind = self.faults.get(self.presses)
        self._current = (kind, px, py)
        self.presses += 1
        if kind == "ghost":
            gx, gy = self._ghost_px(px, py)
            self._writer.press(gx, gy, t - 0.5)
            self._writer.release(t - 0.45)
        if kind == "syn_dropped":
            self._syn_dropped(px, py, t)
        elif kind == "unplug":
            self._replug()
        elif kind != "miss":
            self._writer.press(px, py, t)

    def release(self, t: float) -> None:
        self.open()
        kind, px, py = self._current
        self._current = (None, 0.0, 0.0)
        if kind in ("lost_up", "miss", "unplug"):
            return
        self._writer.release(t)
        if kind == "double":
            self._writer.press(px + 2.0, py + 2.0, t + DOUBLE_DELAY_S)
            self._writer.release(t + DOUBLE_DELAY_S + 0.05)

    def _ghost_px(self, px: float, py: float) -> tuple[float, float]:
        rng = np.random.default_rng([self.seed, self.presses])
        w, h = self.resolution_px
        while True:
            g = rng.uniform([0, 0], [w - 1, h - 1])
            if np.hypot(g[0] - px, g[1] - py) >= GHOST_MIN_PX:
                return float(np.round(g[0])), float(np.round(g[1]))

    def _syn_dropped(self, px: float, py: float, t: float) -> None:
        """The touch-down frame after a SYN_DROPPED: the reader discards it up to its
        SYN_REPORT, as the kernel's protocol says."""
        ix, iy = self.absinfo[e.ABS_MT_POSITION_X], self.absinfo[e.ABS_MT_POSITION_Y]
        w, h = self.resolution_px
        x, y = px_to_axis(px, ix, w), px_to_axis(py, iy, h)
        frame = down_events(x, y, t, self._writer._take_id())
        self._writer.write_events([event(t, e.EV_SYN, e.SYN_DROPPED, 0), *frame])

    def _replug(self) -> None:
        """A new FIFO at the path (the old one's reader sees its end), opened at once."""
        tmp = f"{self.path}.replug"
        os.mkfifo(tmp)
        os.replace(tmp, self.path)
        self.close()
        self.open()


class TwinEventScreen(Touchscreen):
    """The in-process twin's touchscreen (:func:`~jaxcal.backends.twin.make_twin`) read the way
    hardware is: each press the twin registers is written by a :class:`FaultyTouchSink` into a
    FIFO at ``path`` and read back by :class:`~jaxcal.backends.evdev.touchscreen.EvdevTouchscreen`
    (its tracker, debounce, SYN_DROPPED recovery, replug). Without faults it gives the twin's
    touches on the twin's timeline (event times to the microsecond); ``read_s``: how long a
    read waits for the events just written [wall s]."""

    def __init__(self, twin: Touchscreen, path, faults=None, seed: int = 0, read_s: float = 0.2):
        self.twin, self.read_s = twin, float(read_s)
        self.resolution_px, self.size_mm = twin.resolution_px, twin.size_mm
        absinfo = touch_axes(self.resolution_px)
        os.mkfifo(path)
        self.sink = FaultyTouchSink(path, absinfo, self.resolution_px, faults, seed)
        self.sink.open()
        ax, ay = absinfo[e.ABS_MT_POSITION_X], absinfo[e.ABS_MT_POSITION_Y]
        self.reader = EvdevTouchscreen.from_path(path, ax, ay, self.resolution_px)

    def _pump(self, timeout: float) -> bool:
        """The twin's touches within ``timeout`` into the FIFO; whether there were any."""
        touch = self.twin.wait_touch(timeout)
        pressed = touch is not None
        while touch is not None:
            self.sink.press(touch.px, touch.py, touch.t)
            self.sink.release(touch.t + LIFT_S)
            touch = self.twin.wait_touch(0.0)
        return pressed

    def wait_touch(self, timeout: float) -> Touch | None:
        self._pump(0.0)
        got = self.reader.wait_touch(0.0)
        if got is None:
            # the twin holds still for the timeout, as its own screen does; the reader waits for
            # what that wrote (nothing written: nothing to wait for, the FIFO holds all there is)
            pressed = self._pump(timeout)
            got = self.reader.wait_touch(self.read_s if pressed else 0.0)
        return got

    def flush(self) -> None:
        self._pump(0.0)
        self.reader.flush()

    def events_lost(self) -> int:
        return self.reader.events_lost()

    def close(self) -> None:
        self.reader.close()
        self.sink.close()
