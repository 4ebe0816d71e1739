"""Turns a touchscreen's input events into one touch-down per press (no I/O, no evdev objects).

Rules (multitouch protocol B, with single-touch devices as slot 0):

* A frame is the events up to a ``SYN_REPORT``; decisions are taken at its end.
* The press to report is the first contact: a tracking id that appears while no finger is down
  (several in one frame: the lowest slot). Other fingers are ignored until every finger is up.
* Its touch-down is reported at the end of the first frame in which both its x and y are known
  (a slot keeps its last values, as the kernel does, which sends only changed values); ``t`` is the
  time of the frame in which the contact appeared [s].
* Lift: its tracking id becomes -1 or ``BTN_TOUCH 0`` (every finger up); or another id (its
  lift frame was lost): then it lifted after the frame before, which times the debounce.
* Debounce: a first contact less than ``debounce_s`` [s, event time] after the last lift is the same
  press bouncing, and is not reported.
* ``SYN_DROPPED``: events up to and including the next ``SYN_REPORT`` are dropped, then the state is
  resynchronised with :meth:`TouchTracker.resync` (default: every finger assumed lifted, positions
  unknown; with ``touching=True`` nothing is reported until every finger has lifted).
"""

from __future__ import annotations

import dataclasses
import math

from evdev import ecodes as e


@dataclasses.dataclass(frozen=True)
class RawTouch:
    """A touch-down in axis units, at time ``t`` [s] on the event clock."""

    x: int
    y: int
    t: float


@dataclasses.dataclass
class TrackerStats:
    """Counters. ``touches``: touch-downs recognised; ``bounces``: re-presses within the debounce
    time; ``ignored``: contacts other than the first finger; ``incomplete``: presses lifted (or
    resynchronised away) before x and y were known; ``dropped``: SYN_DROPPED recoveries;
    ``suppressed``: touch-downs discarded by ``flush``; ``clamped``: touches outside the axis range,
    clamped onto the panel (counted by the reader)."""

    touches: int = 0
    bounces: int = 0
    ignored: int = 0
    incomplete: int = 0
    dropped: int = 0
    suppressed: int = 0
    clamped: int = 0


class _Slot:
    __slots__ = ("tid", "x", "y")

    def __init__(self):
        self.tid, self.x, self.y = -1, None, None


class TouchTracker:
    """State machine from events to touch-downs.

    Args:
        multitouch: protocol B (ABS_MT_*); False: single touch (ABS_X/ABS_Y + BTN_TOUCH).
        debounce_s: presses this soon after a lift are bounces [s].
    """

    def __init__(self, multitouch: bool = True, debounce_s: float = 0.05):
        self.multitouch, self.debounce_s = multitouch, float(debounce_s)
        self.stats = TrackerStats()
        self.slots: dict[int, _Slot] = {}
        self.slot = 0  # current slot (ABS_MT_SLOT is sent only when it changes)
        self._frame: list[tuple[int, int, int]] = []
        self._dropping = False
        self._primary: int | None = None  # slot of the press being followed
        self._down_t = 0.0
        self._reported = True  # the primary's touch-down was reported (or must not be)
        self._last_up: float | None = None
        self._blocked = False  # after a resync with a finger down: wait until all are up
        self._st_tid = 0
        self._frame_t = -math.inf  # time of the last frame [s]

    def _s(self, slot: int) -> _Slot:
        return self.slots.setdefault(slot, _Slot())

    def feed(self, type: int, code: int, value: int, t: float) -> RawTouch | None:
        """One event at time ``t`` [s]; returns a touch-down at the SYN_REPORT completing it."""
        if type == e.EV_SYN:
            if code == e.SYN_DROPPED:
                self._frame.clear()
                self._dropping = True
            elif code == e.SYN_REPORT:
                if self._dropping:
                    self._dropping = False
                    self.stats.dropped += 1
                    return None  # the owner calls resync() next
                frame, self._frame = self._frame, []
                return self._apply(frame, t)
        elif not self._dropping:
            self._frame.append((type, code, value))
        return None

    @property
    def needs_resync(self) -> bool:
        """True between a SYN_DROPPED and the end of the SYN_REPORT it is waiting for."""
        return self._dropping

    def resync(self, touching: bool = False, slot: int = 0, x=None, y=None) -> None:
        """Reset after SYN_DROPPED (or at start on a real device): all fingers lifted, positions
        unknown except ``x``/``y`` for ``slot`` if given; ``touching``: a finger is down now,
        so report nothing until every finger has lifted."""
        self.slots = {slot: _Slot()}
        self.slots[slot].x, self.slots[slot].y = x, y
        self.slot = slot
        if self._primary is not None and not self._reported:
            self.stats.incomplete += 1
        self._primary, self._reported, self._last_up = None, True, None
        self._blocked = bool(touching)

    def suppress_pending(self) -> None:
        """Never report the present press (used by ``flush``)."""
        if self._primary is not None and not self._reported:
            self._reported = True
            self.stats.suppressed += 1

    def _lift(self, slot: int, t: float) -> None:
        if self._primary is not None and slot == self._primary:
            if not self._reported:
                self.stats.incomplete += 1
            self._primary, self._reported, self._last_up = None, True, t

    def _apply(self, frame, t: float) -> RawTouch | None:
        appeared, all_up = [], False
        prev_t, self._frame_t = self._frame_t, t
        for type, code, value in frame:
            if type == e.EV_KEY and code == e.BTN_TOUCH:
                if value == 0:
                    all_up = True
                elif not self.multitouch and self._s(0).tid < 0:
                    self._st_tid += 1
                    self._s(0).tid = self._st_tid
                    appeared.append(0)
            elif type != e.EV_ABS:
                continue
            elif not self.multitouch:
                if code in (e.ABS_X, e.ABS_Y):
                    setattr(self._s(0), "x" if code == e.ABS_X else "y", value)
            elif code == e.ABS_MT_SLOT:
                self.slot = value
            elif code == e.ABS_MT_TRACKING_ID:
                s = self._s(self.slot)
                if s.tid >= 0 and value != s.tid:
                    # replaced by a new id: its lift frame never came; it was last seen down
                    # in the frame before (a bounce only if that was within the debounce time)
                    self._lift(self.slot, t if value < 0 else prev_t)
                    if self.slot in appeared:
                        appeared.remove(self.slot)
                if value >= 0 and value != s.tid:
                    appeared.append(self.slot)
                elif value < 0:
                    self._blocked = False
                s.tid = value
            elif code in (e.ABS_MT_POSITION_X, e.ABS_MT_POSITION_Y):
                setattr(self._s(self.slot), "x" if code == e.ABS_MT_POSITION_X else "y", value)
        if all_up:
            for n, s in self.slots.items():
                if s.tid >= 0:
                    self._lift(n, t)
                s.tid = -1
            self._blocked, appeared = False, []
        if appeared and self._primary is None:
            down = {n for n, s in self.slots.items() if s.tid >= 0}
            if self._blocked or not down <= set(appeared):
                self.stats.ignored += len(appeared)
            else:
                self._primary, self._down_t = min(appeared), t
                self.stats.ignored += len(appeared) - 1
                bounce = self._last_up is not None and t - self._last_up < self.debounce_s
                self._reported = bounce
                self.stats.bounces += bounce
        elif appeared:
            self.stats.ignored += len(appeared)
        if self._primary is not None and not self._reported:
            s = self.slots[self._primary]
            if s.x is not None and s.y is not None:
                self._reported = True
                self.stats.touches += 1
                return RawTouch(s.x, s.y, self._down_t)
        return None
