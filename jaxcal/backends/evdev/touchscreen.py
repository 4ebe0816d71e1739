"""A Linux touchscreen read through python-evdev: one :class:`Touch` per press.

Sources: a real ``/dev/input/event*`` device (:meth:`EvdevTouchscreen.open`), or any file
descriptor carrying ``struct input_event`` records, such as the digital twin's FIFO
(:meth:`EvdevTouchscreen.from_fd`, :meth:`EvdevTouchscreen.from_path`). Both are parsed by evdev's
own C reader (``evdev.eventio.EventIO.read``); which presses become touches is decided by
:class:`jaxcal.backends.evdev.tracker.TouchTracker` (first finger, debounce, SYN_DROPPED).

Pixel convention (see :mod:`jaxcal.backends.evdev.events`): ``px = (v - min) / (max - min) *
(width - 1)``, origin top-left. The kernel does not clamp axis values; a touch outside
``[min, max]`` is clamped onto the panel, counted in ``stats.clamped`` and logged. Times are the
events' timestamps [s]: CLOCK_REALTIME on a real device (unless its clock was changed), the
writer's clock on a fd.

SYN_DROPPED recovery: events up to the next SYN_REPORT are dropped; then on a real device the state
is re-read (``active_keys`` for BTN_TOUCH; ``absinfo`` for the slot, and for ABS_X/ABS_Y of a
single-touch device). If a finger is down then, nothing is reported until every finger has lifted:
that press either was reported already or its touch-down was lost. Per-slot MT positions cannot be
re-read (python-evdev has no EVIOCGMTSLOTS); they are unknown until the next frame sends them. From
a fd every finger is assumed lifted and positions unknown until a new tracking id appears.

Unplugged (a read fails, or a FIFO's writer is gone): a source opened by path is opened again
there until it is back (within a wait, else HardwareError); it counts in :meth:`events_lost`.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import select
import time

import evdev
from evdev import AbsInfo
from evdev import ecodes as e
from evdev.eventio import EventIO

from jaxcal.backends.base import Touch, Touchscreen
from jaxcal.backends.evdev.caps import ST_XY, touch_axes_of
from jaxcal.backends.evdev.events import axis_to_px
from jaxcal.backends.evdev.tracker import TouchTracker, TrackerStats
from jaxcal.errors import HardwareError, InvalidValueError

log = logging.getLogger(__name__)
REPLUG_POLL_S = 0.05  # how often an unplugged source's path is tried again [s]


class FdEventReader(EventIO):
    """evdev's reader (``EventIO.read``: real ``InputEvent`` objects) on any file descriptor."""

    def __init__(self, fd: int):
        self.fd = fd


class EvdevTouchscreen(Touchscreen):
    """A touchscreen from evdev events. Build it with :meth:`open`, :meth:`from_device`,
    :meth:`from_fd` or :meth:`from_path`.

    Attributes:
        resolution_px: (width, height) [px] the axes are mapped to.
        size_mm: active area (width, height) [mm] = (max - min) / resolution, or None when the
            device reports resolution 0 (unknown).
        absinfo_x, absinfo_y: the position axes (evdev ``AbsInfo``; resolution in units/mm).
        multitouch: protocol B (ABS_MT_*) or single touch (ABS_X/ABS_Y + BTN_TOUCH).
        stats: counters (touches, bounces, ignored fingers, clamped, SYN_DROPPED, ...).
    """

    def __init__(
        self,
        reader: EventIO,
        absinfo_x: AbsInfo,
        absinfo_y: AbsInfo,
        resolution_px=(1920, 1080),
        *,
        multitouch=True,
        debounce_s=0.05,
        name="evdev",
        device=None,
        owns_fd=False,
    ):
        w, h = (int(v) for v in resolution_px)
        if w < 2 or h < 2:
            raise InvalidValueError(
                f"resolution_px must be at least (2, 2) px, got {resolution_px}"
            )
        for label, a in (("x", absinfo_x), ("y", absinfo_y)):
            if not a.max > a.min:
                raise InvalidValueError(f"{name}: {label} axis needs max > min, got {a}")
        if not (math.isfinite(debounce_s) and debounce_s >= 0):
            raise InvalidValueError(f"debounce_s must be a finite number >= 0 s, got {debounce_s}")
        self.resolution_px = (w, h)
        self.absinfo_x, self.absinfo_y = absinfo_x, absinfo_y
        self.multitouch, self.name = bool(multitouch), name
        rx, ry = absinfo_x.resolution, absinfo_y.resolution
        self.size_mm = (
            ((absinfo_x.max - absinfo_x.min) / rx, (absinfo_y.max - absinfo_y.min) / ry)
            if rx > 0 and ry > 0
            else None
        )
        self.tracker = TouchTracker(self.multitouch, debounce_s)
        self._reader, self._device, self._owns_fd = reader, device, owns_fd
        self._queue: collections.deque[Touch] = collections.deque()
        self._eof = self._closed = False
        self._grabbed = False
        #: reopens the source after an unplug (set by open/from_path): () -> (reader, device)
        self._reopen = None
        self._unplugged = False
        self._lost = 0  # possible lost presses since the last flush
        os.set_blocking(reader.fd, False)
        if device is not None:
            self._resync()

    # -- constructors ----------------------------------------------------------------------------
    @classmethod
    def open(cls, path, grab: bool = True, resolution_px=(1920, 1080), *, debounce_s=0.05):
        """Open a real touchscreen ``/dev/input/eventN``; ``grab`` keeps the desktop from also
        acting on the touches. Raises HardwareError for a missing, unreadable or non-touch
        device."""
        try:
            device = evdev.InputDevice(path)
        except FileNotFoundError:
            raise HardwareError(
                f"touchscreen {path}: no such device; touchscreens are /dev/input/event* "
                "(list them with `python -m evdev.evtest`)"
            ) from None
        except PermissionError:
            raise HardwareError(
                f"touchscreen {path}: permission denied; add the user to the 'input' group "
                "(or a udev rule) and log in again"
            ) from None
        except OSError as exc:
            raise HardwareError(f"touchscreen {path}: not an input event device ({exc})") from None
        try:
            screen = cls.from_device(device, grab, resolution_px, debounce_s=debounce_s)
        except BaseException:
            device.close()
            raise

        def reopen():
            dev = evdev.InputDevice(path)
            return dev, dev

        screen._reopen = reopen
        return screen

    @classmethod
    def from_device(cls, device, grab: bool = True, resolution_px=(1920, 1080), *, debounce_s=0.05):
        """Use an open ``evdev.InputDevice`` (or an object with its methods); closing the screen
        closes it. Needs ABS_MT_POSITION_X/Y and ABS_MT_SLOT (protocol B), else ABS_X/ABS_Y and
        BTN_TOUCH (single touch, also used for protocol-A devices); a device without
        INPUT_PROP_DIRECT (e.g. a touchpad) is accepted with a warning."""
        multitouch, codes = touch_axes_of(device)
        ax, ay = (device.absinfo(c) for c in codes)
        screen = cls(
            device,
            ax,
            ay,
            resolution_px,
            multitouch=multitouch,
            debounce_s=debounce_s,
            name=f"{device.path} ({device.name})",
            device=device,
        )
        if grab:
            try:
                device.grab()
            except OSError as exc:
                raise HardwareError(
                    f"{screen.name}: cannot grab it ({exc}); is another program grabbing it?"
                ) from None
            screen._grabbed = True
        return screen

    @classmethod
    def from_fd(
        cls,
        fd: int,
        absinfo_x: AbsInfo,
        absinfo_y: AbsInfo,
        resolution_px=(1920, 1080),
        *,
        multitouch=True,
        debounce_s=0.05,
        owns_fd=False,
        name=None,
    ):
        """Read ``struct input_event`` records from ``fd`` (pipe, FIFO, socketpair); the fd is made
        non-blocking and closed by :meth:`close` only if ``owns_fd``. When the writer closes its
        end, pending touches are still returned, then ``wait_touch`` raises HardwareError."""
        return cls(
            FdEventReader(fd),
            absinfo_x,
            absinfo_y,
            resolution_px,
            multitouch=multitouch,
            debounce_s=debounce_s,
            name=name or f"event fd {fd}",
            owns_fd=owns_fd,
        )

    @classmethod
    def from_path(
        cls, path, absinfo_x: AbsInfo, absinfo_y: AbsInfo, resolution_px=(1920, 1080), **kw
    ):
        """:meth:`from_fd` on a FIFO or a file of records at ``path`` (e.g. the twin's touch event
        path); opened read-only and non-blocking (a FIFO need not have a writer yet)."""
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            raise HardwareError(f"touch event path {path}: cannot open it ({exc})") from None
        screen = cls.from_fd(
            fd, absinfo_x, absinfo_y, resolution_px, owns_fd=True, name=str(path), **kw
        )
        screen._reopen = lambda: (FdEventReader(os.open(path, os.O_RDONLY | os.O_NONBLOCK)), None)
        return screen

    # -- mapping ---------------------------------------------------------------------------------
    @property
    def stats(self) -> TrackerStats:
        return self.tracker.stats

    def to_px(self, x: float, y: float) -> tuple[float, float]:
        """Axis values -> pixels [px] (convention in the module docstring; not clamped)."""
        w, h = self.resolution_px
        return axis_to_px(x, self.absinfo_x, w), axis_to_px(y, self.absinfo_y, h)

    def to_mm(self, touch: Touch) -> tuple[float, float]:
        """A touch's position [mm] from the panel's top-left pixel centre; needs ``size_mm``."""
        if self.size_mm is None:
            raise InvalidValueError(f"{self.name}: the device reports no resolution (units/mm)")
        w, h = self.resolution_px
        return touch.px * self.size_mm[0] / (w - 1), touch.py * self.size_mm[1] / (h - 1)

    def _touch(self, x: int, y: int, t: float) -> Touch:
        px, py = self.to_px(x, y)
        w, h = self.resolution_px
        cx, cy = min(max(px, 0.0), w - 1.0), min(max(py, 0.0), h - 1.0)
        if (cx, cy) != (px, py):
            self.stats.clamped += 1
            log.warning(
                "%s: touch at axis (%d, %d) outside x [%d, %d], y [%d, %d]; clamped to "
                "(%.1f, %.1f) px",
                self.name,
                x,
                y,
                self.absinfo_x.min,
                self.absinfo_x.max,
                self.absinfo_y.min,
                self.absinfo_y.max,
                cx,
                cy,
            )
        return Touch(cx, cy, t)

    # -- reading ---------------------------------------------------------------------------------
    def fileno(self) -> int:
        return self._reader.fd

    def _resync(self) -> None:
        dev = self._device
        if dev is None:
            self.tracker.resync()
            return
        try:
            touching = e.BTN_TOUCH in dev.active_keys()
            if self.multitouch:
                self.tracker.resync(touching, slot=max(dev.absinfo(e.ABS_MT_SLOT).value, 0))
            else:
                x, y = (dev.absinfo(c).value for c in ST_XY)
                self.tracker.resync(touching, x=x, y=y)
        except OSError as exc:
            raise HardwareError(f"{self.name}: cannot re-read the device state ({exc})") from None

    def _read(self) -> bool:
        """Read what is there (one read call); False when nothing was there."""
        try:
            events = list(self._reader.read())
        except BlockingIOError:
            return False
        except OSError as exc:
            if self._reopen is None:
                raise HardwareError(f"{self.name}: read failed ({exc}); unplugged?") from None
            self._unplug(f"read failed ({exc})")
            return False
        if not events:
            if self._reopen is None:
                self._eof = True
            else:  # a path's source ended: unplugged (a new one may appear at the path)
                self._unplug("the event source ended")
            return False
        for ev in events:
            dropping = self.tracker.needs_resync
            raw = self.tracker.feed(ev.type, ev.code, ev.value, ev.timestamp())
            if dropping and not self.tracker.needs_resync:
                log.warning(
                    "%s: SYN_DROPPED (events lost, reader too slow); resynchronised", self.name
                )
                self._lost += 1
                self._resync()
            if raw is not None:
                self._queue.append(self._touch(raw.x, raw.y, raw.t))
        return True

    def wait_touch(self, timeout: float | None) -> Touch | None:
        """The next touch-down (``t`` = event time [s]) within ``timeout`` wall seconds (None:
        no limit), else None. Raises HardwareError once a fd source has ended and nothing is
        pending, or when the device fails."""
        if timeout is not None and not (timeout >= 0 and math.isfinite(timeout)):
            raise InvalidValueError(
                f"timeout must be a finite number >= 0 s or None, got {timeout}"
            )
        self._check_open()
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._queue:
            if self._eof:
                raise HardwareError(f"{self.name}: the event source has ended (writer closed)")
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            if self._unplugged and not self._reconnect():
                if left == 0.0:
                    raise HardwareError(
                        f"{self.name}: unplugged, and not back within the {timeout:g} s wait; "
                        "plug it in again and resume"
                    )
                time.sleep(REPLUG_POLL_S if left is None else min(REPLUG_POLL_S, left))
                continue
            if select.select([self._reader.fd], [], [], left)[0]:
                self._read()
            elif left == 0.0:
                return None
        return self._queue.popleft()

    def events_lost(self) -> int:
        """SYN_DROPPED recoveries and unplugs since the last :meth:`flush`: each may have cost
        a press."""
        return self._lost

    def _unplug(self, why: str) -> None:
        if not self._unplugged:
            log.warning("%s: %s: unplugged? waiting for it to come back", self.name, why)
            self._unplugged = True
            self._lost += 1

    def _reconnect(self) -> bool:
        """Reopen an unplugged source at its path: True once it is back."""
        try:
            reader, device = self._reopen()
        except OSError:
            return False
        self._release()
        self._reader, self._device = reader, device
        os.set_blocking(reader.fd, False)
        if device is not None and self._grabbed:
            try:
                device.grab()
            except OSError as exc:
                log.warning("%s: back, but cannot grab it (%s)", self.name, exc)
        self._unplugged = False
        self._resync()  # what was down while it was away is not known
        log.warning("%s: back", self.name)
        return True

    def flush(self) -> None:
        """Drop pending touches and the events waiting to be read, including the touch-down of a
        press in progress (the events still update the state, so its lift is recognised)."""
        self._check_open()
        if self._unplugged:
            self._reconnect()
        while not (self._eof or self._unplugged) and select.select([self._reader.fd], [], [], 0)[0]:
            if not self._read():
                break
        self.tracker.suppress_pending()
        self.stats.suppressed += len(self._queue)
        self._queue.clear()
        self._lost = 0

    def close(self) -> None:
        """Ungrab and close (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._release()

    def _release(self) -> None:
        """Ungrab and close the present source."""
        if self._device is not None:
            try:
                if self._grabbed:
                    self._device.ungrab()
            except OSError:
                pass  # unplugged: nothing to release
            finally:
                self._device.close()
        elif self._owns_fd:
            os.close(self._reader.fd)

    def _check_open(self) -> None:
        if self._closed:
            raise HardwareError(f"{self.name}: the touchscreen is closed")
