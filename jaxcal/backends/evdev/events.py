"""Touchscreen event streams: ``struct input_event`` records, taps encoded as multitouch protocol B,
and their replay into a file descriptor (evemu files: :mod:`jaxcal.backends.evdev.evemu`).

A stream is what a Linux touchscreen's ``/dev/input/event*`` delivers: 24-byte records
(``struct input_event`` on 64-bit Linux: ``timeval`` sec and usec as two longs, then type u16, code
u16, value s32; ``struct`` format ``llHHi``). Writing them into a pipe, FIFO or socketpair gives a
source that :class:`jaxcal.backends.evdev.touchscreen.EvdevTouchscreen` reads with evdev's own C
reader, exactly like a real screen. The digital twin emits its touches this way
(:class:`TouchEventWriter`).

Axis convention (shared with the reader): an axis value ``v`` of an axis with ``min``/``max`` maps
to the pixel coordinate ``p = (v - min) / (max - min) * (n_px - 1)``: ``min`` is the centre of the
first pixel, ``max`` the centre of the last one. Nothing is clamped here (the kernel does not clamp
either).
"""

from __future__ import annotations

import os
import select
import struct
import time
from collections.abc import Iterable, Mapping

import numpy as np
from evdev import AbsInfo, InputEvent
from evdev import ecodes as e

from jaxcal.errors import HardwareError, InvalidValueError

#: ``struct input_event`` on 64-bit Linux (24 bytes).
RECORD = struct.Struct("llHHi")
#: Largest write that a pipe delivers atomically, rounded down to whole records (4080 bytes).
MAX_CHUNK = (select.PIPE_BUF // RECORD.size) * RECORD.size


def axis(min: int, max: int, resolution: int = 0, fuzz: int = 0, flat: int = 0) -> AbsInfo:
    """An axis description (evdev's ``AbsInfo``); ``resolution`` in units/mm, 0 = unknown."""
    if not max > min:
        raise InvalidValueError(f"axis needs max > min, got min={min}, max={max}")
    return AbsInfo(value=0, min=int(min), max=int(max), fuzz=fuzz, flat=flat, resolution=resolution)


def touch_absinfo(x: AbsInfo, y: AbsInfo, slots: int = 10) -> dict[int, AbsInfo]:
    """The axes of a multitouch screen: MT position, slot and tracking id, plus the single-touch
    ABS_X/ABS_Y the kernel emulates (same ranges as the MT axes)."""
    return {
        e.ABS_X: x,
        e.ABS_Y: y,
        e.ABS_MT_SLOT: axis(0, slots - 1),
        e.ABS_MT_POSITION_X: x,
        e.ABS_MT_POSITION_Y: y,
        e.ABS_MT_TRACKING_ID: axis(0, 65535),
    }


def axis_to_px(value: float, info: AbsInfo, n_px: int) -> float:
    """Axis value -> pixel coordinate [px] (module convention; not clamped). One rounding (the
    division, after an exact product of integers): a pixel that :func:`px_to_axis` maps to an
    axis value exactly comes back exactly."""
    return (value - info.min) * (n_px - 1) / (info.max - info.min)


def px_to_axis(p: float, info: AbsInfo, n_px: int) -> int:
    """Pixel coordinate [px] -> nearest axis value (inverse of :func:`axis_to_px`; not clamped)."""
    return int(round(info.min + p / (n_px - 1) * (info.max - info.min)))


def event(t: float, type: int, code: int, value: int) -> InputEvent:
    """An evdev ``InputEvent`` at time ``t`` [s] (microsecond resolution, like the kernel)."""
    sec, usec = divmod(int(round(t * 1e6)), 1_000_000)
    return InputEvent(sec, usec, type, code, int(value))


def pack_events(events: Iterable[InputEvent]) -> bytes:
    """Events -> ``struct input_event`` records."""
    return b"".join(RECORD.pack(ev.sec, ev.usec, ev.type, ev.code, ev.value) for ev in events)


def _xy_info(absinfo: Mapping[int, AbsInfo], multitouch: bool) -> tuple[AbsInfo, AbsInfo]:
    order = ((e.ABS_MT_POSITION_X, e.ABS_MT_POSITION_Y), (e.ABS_X, e.ABS_Y))
    for cx, cy in order if multitouch else order[::-1]:
        if cx in absinfo and cy in absinfo:
            return absinfo[cx], absinfo[cy]
    raise InvalidValueError(
        f"absinfo needs ABS_MT_POSITION_X/Y or ABS_X/Y; it has codes {sorted(absinfo)}"
    )


def tap_events(
    px: float,
    py: float,
    t: float,
    tracking_id: int,
    absinfo: Mapping[int, AbsInfo],
    resolution_px: tuple[int, int],
    *,
    moves: int = 0,
    jitter_px: float = 1.0,
    hold_s: float = 0.08,
    rng: np.random.Generator | int | None = None,
    multitouch: bool = True,
) -> list[InputEvent]:
    """The events of one tap at pixel (px, py) [px] touching down at time ``t`` [s].

    Multitouch (protocol B): down frame ``ABS_MT_SLOT 0, ABS_MT_TRACKING_ID id,
    ABS_MT_POSITION_X/Y, BTN_TOUCH 1, ABS_X/ABS_Y, SYN_REPORT``; then ``moves`` frames evenly spread
    over ``hold_s`` with Gaussian jitter of ``jitter_px`` [px] (only axes whose value changed are
    sent, as the kernel does); the up frame at ``t + hold_s``: ``ABS_MT_TRACKING_ID -1,
    BTN_TOUCH 0, SYN_REPORT``. ``multitouch=False`` gives a single-touch device's tap
    (ABS_X/ABS_Y, BTN_TOUCH). ``absinfo`` maps axis codes to ``AbsInfo`` (see
    :func:`touch_absinfo`).
    """
    if not hold_s > 0:
        raise InvalidValueError(f"hold_s must be > 0 s, got {hold_s}")
    ix, iy = _xy_info(absinfo, multitouch)
    w, h = resolution_px
    last = (px_to_axis(px, ix, w), px_to_axis(py, iy, h))
    evs = down_events(*last, t, tracking_id, multitouch)
    rng = np.random.default_rng(rng)
    for k in range(1, moves + 1):
        tk = t + hold_s * k / (moves + 1)
        jx, jy = rng.normal(0.0, jitter_px, 2) if jitter_px > 0 else (0.0, 0.0)
        new = (px_to_axis(px + jx, ix, w), px_to_axis(py + jy, iy, h))
        codes = ((e.ABS_MT_POSITION_X, e.ABS_X), (e.ABS_MT_POSITION_Y, e.ABS_Y))
        changed = [
            (c, v)
            for (mt, st), v, old in zip(codes, new, last)
            if v != old
            for c in ((mt, st) if multitouch else (st,))
        ]
        evs += _frame(tk, *((e.EV_ABS, c, v) for c, v in changed)) if changed else []
        last = new
    return evs + up_events(t + hold_s, multitouch)


def _frame(t: float, *items: tuple[int, int, int]) -> list[InputEvent]:
    return [event(t, *it) for it in items] + [event(t, e.EV_SYN, e.SYN_REPORT, 0)]


def down_events(x: int, y: int, t: float, tracking_id: int, multitouch=True) -> list[InputEvent]:
    """The touch-down frame at axis values (x, y) and time ``t`` [s] (see :func:`tap_events`)."""
    mt = [(e.ABS_MT_SLOT, 0), (e.ABS_MT_TRACKING_ID, tracking_id)] if multitouch else []
    mt += [(e.ABS_MT_POSITION_X, x), (e.ABS_MT_POSITION_Y, y)] if multitouch else []
    st = [(e.EV_KEY, e.BTN_TOUCH, 1), (e.EV_ABS, e.ABS_X, x), (e.EV_ABS, e.ABS_Y, y)]
    return _frame(t, *((e.EV_ABS, c, v) for c, v in mt), *st)


def up_events(t: float, multitouch=True) -> list[InputEvent]:
    """The lift frame at time ``t`` [s]: ``ABS_MT_TRACKING_ID -1`` (multitouch), ``BTN_TOUCH 0``."""
    mt = [(e.EV_ABS, e.ABS_MT_TRACKING_ID, -1)] if multitouch else []
    return _frame(t, *mt, (e.EV_KEY, e.BTN_TOUCH, 0))


def encode_touch(
    px: float,
    py: float,
    t: float,
    tracking_id: int,
    absinfo: Mapping[int, AbsInfo],
    resolution_px: tuple[int, int],
    **kw,
) -> bytes:
    """One tap as ``struct input_event`` records; arguments as :func:`tap_events`."""
    return pack_events(tap_events(px, py, t, tracking_id, absinfo, resolution_px, **kw))


def write_records(fd: int, data: bytes, timeout: float | None = 10.0) -> None:
    """Write whole records to ``fd`` in chunks of at most :data:`MAX_CHUNK` bytes.

    A pipe/FIFO delivers writes of up to PIPE_BUF bytes atomically, blocking or not, so the reader
    never sees part of a record (evdev's reader would silently drop it and lose alignment). A full
    non-blocking fd is waited on for up to ``timeout`` [s] per chunk, then HardwareError. A
    non-blocking *socket* may accept part of a chunk; keep socket fds blocking."""
    if len(data) % RECORD.size:
        raise InvalidValueError(
            f"{len(data)} bytes is not a whole number of {RECORD.size}-byte records"
        )
    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view[:MAX_CHUNK])
        except BlockingIOError:
            if not select.select([], [fd], [], timeout)[1]:
                raise HardwareError(f"event fd {fd}: nobody reads, write timed out") from None
            continue
        except BrokenPipeError as exc:
            raise HardwareError(f"event fd {fd}: the reader has closed it") from exc
        view = view[n:]


class TouchEventWriter:
    """Writes taps as protocol-B records into a file descriptor (pipe, FIFO, socketpair).

    Args:
        fd: writable file descriptor (whole records are written, see :func:`write_records`).
        absinfo: axis code -> AbsInfo of the emulated screen (see :func:`touch_absinfo`).
        resolution_px: (width, height) [px] of the screen the pixels refer to.
        close_fd: close ``fd`` in :meth:`close`.
    Tracking ids count up from ``first_tracking_id`` and wrap at 65536, like the kernel's.
    """

    def __init__(self, fd: int, absinfo, resolution_px, *, first_tracking_id=0, close_fd=False):
        self.fd, self.absinfo = fd, dict(absinfo)
        self.resolution_px = (int(resolution_px[0]), int(resolution_px[1]))
        _xy_info(self.absinfo, True)
        self._next_id, self._close_fd, self.closed = first_tracking_id, close_fd, False

    def _take_id(self) -> int:
        tid, self._next_id = self._next_id, (self._next_id + 1) % 65536
        return tid

    def tap(self, px: float, py: float, t: float, **kw) -> int:
        """Write one tap at (px, py) [px] touching down at ``t`` [s]; keyword arguments as
        :func:`tap_events`. Returns the tracking id used."""
        tid = self._take_id()
        self.write_events(tap_events(px, py, t, tid, self.absinfo, self.resolution_px, **kw))
        return tid

    def press(self, px: float, py: float, t: float) -> int:
        """Write only a touch-down frame at (px, py) [px], time ``t`` [s] (the finger stays down
        until :meth:`release`). Returns the tracking id."""
        ix, iy = _xy_info(self.absinfo, True)
        x, y = px_to_axis(px, ix, self.resolution_px[0]), px_to_axis(py, iy, self.resolution_px[1])
        tid = self._take_id()
        self.write_events(down_events(x, y, t, tid))
        return tid

    def release(self, t: float) -> None:
        """Write the lift frame at time ``t`` [s]."""
        self.write_events(up_events(t))

    def write_events(self, events: Iterable[InputEvent]) -> None:
        """Write arbitrary events (e.g. a recording) as records."""
        write_records(self.fd, pack_events(events))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self._close_fd:
                os.close(self.fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def replay(events: Iterable[InputEvent], fd: int, *, realtime: bool = False, speed: float = 1.0):
    """Write ``events`` into ``fd``: as fast as possible (default), or frame by frame at the pace of
    their timestamps divided by ``speed`` (``realtime=True``). A pipe buffers 64 KiB (about 2700
    records); longer replays need a reader running at the same time."""
    events = list(events)
    if not realtime:
        write_records(fd, pack_events(events))
        return
    if not speed > 0:
        raise InvalidValueError(f"speed must be > 0, got {speed}")
    start, t0, frame = time.monotonic(), None, []
    for ev in events:
        frame.append(ev)
        if ev.type == e.EV_SYN and ev.code == e.SYN_REPORT:
            t0 = ev.timestamp() if t0 is None else t0
            delay = (ev.timestamp() - t0) / speed - (time.monotonic() - start)
            if delay > 0:
                time.sleep(delay)
            write_records(fd, pack_events(frame))
            frame = []
    if frame:
        write_records(fd, pack_events(frame))
