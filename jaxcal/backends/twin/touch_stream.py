"""The twin's touch stream as hardware gives it: the evdev axes of its events
(:func:`touch_axes`), the FIFO the events go through and the evemu header beside it that names
the axes (:class:`TouchFiles`), and an evdev touchscreen reading them (:func:`open_touchscreen`).
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
from pathlib import Path

from jaxcal.errors import HardwareError, InvalidValueError

TOUCH_EVENTS = "touch.events"
TOUCH_AXES = "touch.evemu"
#: Axis units per pixel of the twin's touch stream.
AXIS_UNITS_PER_PX = 16


def _evdev():
    """``jaxcal.backends.evdev``'s events, evemu and touchscreen modules, imported on first use."""
    # evdev: Linux only (python-evdev); importing this module does not need it
    from jaxcal.backends.evdev import evemu, events, touchscreen

    return events, evemu, touchscreen


def touch_axes(resolution_px) -> dict:
    """The absinfo (axis code -> AbsInfo) of the twin's touch stream for ``(width, height)``."""
    ev, _, _ = _evdev()
    w, h = (int(v) for v in resolution_px)
    x, y = ev.axis(0, AXIS_UNITS_PER_PX * (w - 1)), ev.axis(0, AXIS_UNITS_PER_PX * (h - 1))
    return ev.touch_absinfo(x, y)


def _device_name(resolution_px) -> str:
    return f"jaxcal twin touchscreen ({int(resolution_px[0])}x{int(resolution_px[1])} px)"


def open_touchscreen(touch_path, absinfo_path, resolution_px=None, **kwargs):
    """An :class:`~jaxcal.backends.evdev.touchscreen.EvdevTouchscreen` on the twin's touch FIFO,
    with the axes of its evemu header (``resolution_px`` default: from the header's device name)."""
    from evdev import ecodes as e

    _, evemu, screen = _evdev()
    rec = evemu.read_evemu(absinfo_path)
    if resolution_px is None:
        m = re.search(r"\((\d+)x(\d+) px\)", rec.name)
        if m is None:
            raise InvalidValueError(f"{absinfo_path}: no '(WxH px)' in the device name; give it")
        resolution_px = (int(m[1]), int(m[2]))
    ax, ay = rec.absinfo[e.ABS_MT_POSITION_X], rec.absinfo[e.ABS_MT_POSITION_Y]
    return screen.EvdevTouchscreen.from_path(touch_path, ax, ay, resolution_px, **kwargs)


class TouchFiles:
    """The FIFO and the evemu header under a work folder (a temporary one by default)."""

    def __init__(self, workdir, resolution_px):
        _, evemu, _ = _evdev()
        self.temporary = workdir is None
        self.dir = Path(tempfile.mkdtemp(prefix="jaxcal-twin-") if workdir is None else workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.touch_path = self.dir / TOUCH_EVENTS
        self.absinfo_path = self.dir / TOUCH_AXES
        if self.touch_path.exists() or self.touch_path.is_symlink():
            if not stat.S_ISFIFO(self.touch_path.lstat().st_mode):
                raise HardwareError(f"{self.touch_path} exists and is not a FIFO; remove it")
            self.touch_path.unlink()  # left over from a server that was killed
        os.mkfifo(self.touch_path)
        self.absinfo = touch_axes(resolution_px)
        header = evemu.EvemuRecording(self.absinfo, [], _device_name(resolution_px))
        evemu.write_evemu(self.absinfo_path, header)

    def remove(self) -> None:
        if self.temporary:
            shutil.rmtree(self.dir, ignore_errors=True)
            return
        for p in (self.touch_path, self.absinfo_path):
            p.unlink(missing_ok=True)
