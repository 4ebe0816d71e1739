"""The evdev touchscreen reader against real input_event records in pipes, FIFOs and socketpairs.

The test machines have no uinput, so every stream is written by ``jaxcal.backends.evdev.events``
and parsed by evdev's own C reader (``EventIO.read``), as on a real screen."""

import errno
import logging
import os
import select
import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from evdev import AbsInfo
from evdev import ecodes as e
from evdev.eventio import EventIO

from jaxcal.backends.base import Touch
from jaxcal.backends.evdev import EvdevTouchscreen
from jaxcal.backends.evdev.evemu import (
    EvemuRecording,
    format_evemu,
    parse_evemu,
    read_evemu,
    write_evemu,
)
from jaxcal.backends.evdev.events import (
    RECORD,
    TouchEventWriter,
    axis,
    encode_touch,
    event,
    pack_events,
    px_to_axis,
    replay,
    tap_events,
    touch_absinfo,
    write_records,
)
from jaxcal.errors import HardwareError, InvalidValueError

DATA = Path(__file__).resolve().parents[1] / "data"
RES = (1920, 1080)
AX, AY = axis(0, 13760, resolution=40), axis(0, 7740, resolution=40)
ABS = touch_absinfo(AX, AY)
X, Y, TID, SLOT = e.ABS_MT_POSITION_X, e.ABS_MT_POSITION_Y, e.ABS_MT_TRACKING_ID, e.ABS_MT_SLOT
UNIT_PX = 0.5 * (RES[0] - 1) / (AX.max - AX.min)  # half an axis unit [px]


def frame(t, *evs, syn=True):
    """One frame at time t [s]: (code, value) for EV_ABS, (type, code, value) otherwise."""
    out = [event(t, *((e.EV_ABS, *ev) if len(ev) == 2 else ev)) for ev in evs]
    return out + ([event(t, e.EV_SYN, e.SYN_REPORT, 0)] if syn else [])


def down(t, tid, x, y, slot=0):
    return frame(t, (SLOT, slot), (TID, tid), (X, x), (Y, y), (e.EV_KEY, e.BTN_TOUCH, 1))


def up(t, slot=0):
    return frame(t, (SLOT, slot), (TID, -1), (e.EV_KEY, e.BTN_TOUCH, 0))


def px(x, y):
    return (x / AX.max * (RES[0] - 1), y / AY.max * (RES[1] - 1))


def records(events):
    return [(ev.sec, ev.usec, ev.type, ev.code, ev.value) for ev in events]


def drain(screen, timeout=0.05):
    touches = []
    while (touch := screen.wait_touch(timeout)) is not None:
        touches.append(touch)
    return touches


@pytest.fixture
def pipe():
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        try:
            os.close(fd)
        except OSError:
            pass


@pytest.fixture
def screen(pipe):
    with EvdevTouchscreen.from_fd(pipe[0], AX, AY, RES) as s:
        yield s


def send(pipe, *events):
    write_records(pipe[1], pack_events(ev for evs in events for ev in evs))


def test_scripted_taps_one_touch_each_at_right_pixel_and_time(pipe, screen):
    targets = [(0, 0), (1919, 1079), (959.5, 539.5), (12.3, 1070.8)] + [
        (17.0 + 97.3 * k, 13.0 + 53.1 * k) for k in range(16)
    ]
    with TouchEventWriter(pipe[1], ABS, RES) as writer:
        for k, (x, y) in enumerate(targets):
            writer.tap(x, y, 100.0 + 0.5 * k, moves=4, jitter_px=2.0, rng=k)
    touches = drain(screen)
    assert len(touches) == len(targets) and screen.stats.touches == len(targets)
    for k, (touch, (x, y)) in enumerate(zip(touches, targets)):
        ex, ey = screen.to_px(px_to_axis(x, AX, RES[0]), px_to_axis(y, AY, RES[1]))
        assert touch.px == pytest.approx(ex, abs=1e-9) and touch.py == pytest.approx(ey, abs=1e-9)
        assert abs(touch.px - x) <= min(UNIT_PX, 0.5) + 1e-9 and abs(touch.py - y) <= 0.5
        assert touch.t == pytest.approx(100.0 + 0.5 * k, abs=1e-6)
    assert screen.stats.clamped == 0 and screen.stats.bounces == 0


def test_encode_touch_is_a_protocol_b_tap(pipe, screen):
    data = encode_touch(959.5, 539.5, 7.25, 42, ABS, RES, moves=2, jitter_px=0.0)
    assert len(data) % RECORD.size == 0
    recs = [RECORD.unpack_from(data, i) for i in range(0, len(data), RECORD.size)]
    codes = [(typ, code, value) for _, _, typ, code, value in recs]
    abs_, key, syn = e.EV_ABS, e.EV_KEY, (e.EV_SYN, e.SYN_REPORT, 0)
    assert codes == [
        (abs_, SLOT, 0),
        (abs_, TID, 42),
        (abs_, X, 6880),
        (abs_, Y, 3870),
        (key, e.BTN_TOUCH, 1),
        (abs_, e.ABS_X, 6880),
        (abs_, e.ABS_Y, 3870),
        syn,
        (abs_, TID, -1),
        (key, e.BTN_TOUCH, 0),
        syn,
    ]  # no jitter: the move frames change nothing, so none is sent
    assert recs[0][:2] == (7, 250000) and recs[-1][:2] == (7, 330000)  # hold_s = 0.08 s
    write_records(pipe[1], data)
    assert drain(screen) == [Touch(959.5, 539.5, 7.25)]
    # a tracking id replaced in one frame is a lift and a new contact: a bounce (debounce 0.05 s)
    send(pipe, down(8.0, 1, 100, 100), frame(8.01, (TID, 2), (X, 200)), up(8.1))
    assert drain(screen) == [Touch(*px(100, 100), 8.0)] and screen.stats.bounces == 1


def test_move_frames_do_not_create_touches(pipe, screen):
    moves = [frame(1.01 + 0.01 * k, (X, 5000 + 40 * k), (Y, 3000 - 30 * k)) for k in range(30)]
    send(pipe, down(1.0, 7, 5000, 3000), *moves, up(1.5))
    assert drain(screen) == [Touch(*px(5000, 3000), 1.0)]


def test_only_the_first_fingers_touch_down(pipe, screen):
    send(
        pipe,
        down(1.0, 10, 1000, 1000),  # first finger: reported
        down(1.01, 11, 9000, 5000, slot=1),  # second finger: ignored
        frame(1.05, (SLOT, 0), (TID, -1)),  # first lifts (BTN_TOUCH stays 1)
        frame(1.06, (SLOT, 0), (TID, 12), (X, 4000), (Y, 4000)),  # second is still down: ignored
        frame(1.08, (TID, -1), (SLOT, 1), (TID, -1), (e.EV_KEY, e.BTN_TOUCH, 0)),
        # two fingers in one frame while none is down: the lower slot wins
        frame(
            2.0,
            (SLOT, 3),
            (TID, 20),
            (X, 7000),
            (Y, 700),
            (SLOT, 2),
            (TID, 21),
            (X, 8000),
            (Y, 800),
            (e.EV_KEY, e.BTN_TOUCH, 1),
        ),
        frame(2.1, (SLOT, 2), (TID, -1), (SLOT, 3), (TID, -1), (e.EV_KEY, e.BTN_TOUCH, 0)),
    )
    assert drain(screen) == [Touch(*px(1000, 1000), 1.0), Touch(*px(8000, 800), 2.0)]
    assert screen.stats.ignored == 3


def test_bounce_is_one_press_unless_debounce_is_off(pipe):
    taps = [down(1.0, 1, 2000, 2000), up(1.05), down(1.07, 2, 2003, 1998), up(1.12)]
    taps += [down(1.2, 3, 2001, 2001), up(1.25)]  # 80 ms after the lift: a new press
    with EvdevTouchscreen.from_fd(pipe[0], AX, AY, RES) as screen:
        send(pipe, *taps)
        assert [t.t for t in drain(screen)] == [1.0, 1.2]
        assert screen.stats.bounces == 1
    r, w = os.pipe()
    with EvdevTouchscreen.from_fd(r, AX, AY, RES, debounce_s=0.0, owns_fd=True) as screen:
        send((r, w), *taps)
        assert [t.t for t in drain(screen)] == [1.0, 1.07, 1.2]
    os.close(w)


def test_syn_dropped_mid_press_recovers_without_phantom_touch(pipe, screen, caplog):
    dropped = frame(1.02, (X, 3100), (TID, 99), syn=False) + [
        event(1.03, e.EV_SYN, e.SYN_DROPPED, 0),
        *frame(1.04, (TID, 5), (X, 9999), (Y, 1)),  # ends the dropped stretch: all ignored
    ]
    moves = [frame(1.05 + 0.01 * k, (X, 3000 + k), (Y, 2000)) for k in range(5)]
    with caplog.at_level(logging.WARNING):
        send(pipe, down(1.0, 4, 3000, 2000), dropped, *moves, up(1.2), down(1.5, 6, 500, 600))
        assert drain(screen) == [Touch(*px(3000, 2000), 1.0), Touch(*px(500, 600), 1.5)]
    assert screen.stats.dropped == 1 and "SYN_DROPPED" in caplog.text
    # the touch-down frame itself lost: that press is not reported, the next one is
    lost = frame(2.0, (TID, 7), (X, 100), syn=False) + [event(2.0, e.EV_SYN, e.SYN_DROPPED, 0)]
    lost += frame(2.0, (Y, 200))
    send(pipe, lost, frame(2.01, (X, 110), (Y, 210)), up(2.1), down(2.5, 8, 700, 800), up(2.6))
    assert drain(screen) == [Touch(*px(700, 800), 2.5)]
    assert screen.stats.dropped == 2


def test_touch_down_waits_for_both_axes(pipe, screen):
    send(pipe, frame(1.0, (SLOT, 0), (TID, 3), (X, 4000), (e.EV_KEY, e.BTN_TOUCH, 1)))
    assert screen.wait_touch(0.05) is None  # y unknown yet
    send(pipe, frame(1.008, (Y, 5000)), up(1.1))
    assert drain(screen) == [Touch(*px(4000, 5000), 1.0)]
    # a slot keeps its values: a new press at the same y sends only x (kernel dedup)
    send(pipe, frame(2.0, (TID, 4), (X, 100), (e.EV_KEY, e.BTN_TOUCH, 1)), up(2.1))
    assert drain(screen) == [Touch(*px(100, 5000), 2.0)]
    # a press lifted before y was ever known is incomplete, not a touch
    r, w = os.pipe()
    with EvdevTouchscreen.from_fd(r, AX, AY, RES, owns_fd=True) as fresh:
        send((r, w), frame(3.0, (TID, 5), (X, 10)), up(3.1))
        assert drain(fresh) == [] and fresh.stats.incomplete == 1
    os.close(w)


def test_out_of_range_values_are_clamped_and_counted(pipe, screen, caplog):
    with caplog.at_level(logging.WARNING):
        send(pipe, down(1.0, 1, AX.max + 500, -20), up(1.1), down(2.0, 2, 6880, 3870), up(2.1))
        assert drain(screen) == [Touch(1919.0, 0.0, 1.0), Touch(959.5, 539.5, 2.0)]
    assert screen.stats.clamped == 1 and "clamped" in caplog.text
    assert screen.to_px(AX.max + 500, -20)[0] > 1919  # the mapping itself does not clamp


class SimClock:
    """A simulated clock for a module's ``time`` and ``select``: time passes only while the code
    blocks (``sleep``, or ``select`` with nothing to read), by exactly the time it asked for, so
    a wait's length is checked without the wall clock of a busy machine. ``select`` looks
    without blocking; ``waits`` records every blocking time asked for."""

    def __init__(self, start: float = 100.0):
        self.start = self.now = start
        self.waits: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.waits.append(seconds)
        self.now += seconds

    def select(self, rlist, wlist, xlist, timeout=None):
        assert timeout is not None, "a wait without a timeout"
        assert len(self.waits) < 100, f"still polling after 100 waits: {self.waits[:5]} ..."
        ready = select.select(rlist, wlist, xlist, 0)
        if not any(ready):
            self.sleep(timeout)
        return ready

    def install(self, monkeypatch, module) -> None:
        monkeypatch.setattr(
            module, "time", SimpleNamespace(monotonic=self.monotonic, sleep=self.sleep)
        )
        monkeypatch.setattr(module, "select", SimpleNamespace(select=self.select))


def test_timeouts_return_none_after_the_timeout(pipe, screen, monkeypatch):
    from jaxcal.backends.evdev import touchscreen as screen_module

    # on the wall clock only a lower bound: None not before the timeout (10 ms of slack for a
    # select that wakes a clock tick early)
    t0 = time.monotonic()
    assert screen.wait_touch(0.2) is None
    assert time.monotonic() - t0 >= 0.19
    # how long a wait lasts, on a simulated clock: exactly its timeout, then None
    clock = SimClock()
    clock.install(monkeypatch, screen_module)
    assert screen.wait_touch(0.2) is None
    assert clock.now - clock.start == pytest.approx(0.2, abs=1e-9)
    assert sum(clock.waits) == pytest.approx(0.2, abs=1e-9)
    send(pipe, down(1.0, 1, 10, 10)[:-1])  # a touch-down frame without its SYN_REPORT
    start = clock.now
    assert screen.wait_touch(0.0) is None  # reads the frame, never blocks
    assert clock.now == start
    assert screen.wait_touch(0.1) is None  # an incomplete frame is no touch: the timeout ends it
    assert clock.now - start == pytest.approx(0.1, abs=1e-9)
    # the frame was read and kept: its SYN_REPORT makes the touch at once, without a wait
    send(pipe, down(1.0, 1, 10, 10)[-1:])
    start = clock.now
    assert screen.wait_touch(5.0) == Touch(*px(10, 10), 1.0) and clock.now == start
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidValueError, match="timeout"):
            screen.wait_touch(bad)


def test_flush_drops_pending_taps_and_the_press_in_progress(pipe, screen):
    with TouchEventWriter(pipe[1], ABS, RES) as writer:
        for k in range(3):
            writer.tap(100 + k, 200, 1.0 + k)
        screen.flush()
        assert screen.wait_touch(0.02) is None
        send(pipe, frame(5.0, (TID, 50), (X, 1000), (e.EV_KEY, e.BTN_TOUCH, 1)))  # no y yet
        screen.flush()
        send(pipe, frame(5.01, (Y, 1000)), up(5.1))
        writer.tap(300, 400, 6.0)
        touches = drain(screen)
    assert len(touches) == 1 and touches[0].t == 6.0
    assert screen.stats.suppressed == 4


def test_single_touch_fallback(pipe):
    ax, ay = axis(100, 4000), axis(200, 3000)
    absinfo = {e.ABS_X: ax, e.ABS_Y: ay}
    with EvdevTouchscreen.from_fd(pipe[0], ax, ay, (800, 480), multitouch=False) as screen:
        evs = [
            tap_events(
                10 + 90 * k,
                400 - 40 * k,
                1.0 + k,
                0,
                absinfo,
                (800, 480),
                moves=3,
                rng=k,
                multitouch=False,
            )
            for k in range(5)
        ]
        assert not any(ev.code in (X, Y, TID) for ev in evs[0])
        send(pipe, *evs)
        touches = drain(screen)
        half_unit = 0.5 * 799 / 3900  # [px]
        assert [t.px for t in touches] == pytest.approx([10, 100, 190, 280, 370], abs=half_unit)
        assert [t.py for t in touches] == pytest.approx([400, 360, 320, 280, 240], abs=0.5)
        assert [t.t for t in touches] == [1.0, 2.0, 3.0, 4.0, 5.0]
        assert screen.multitouch is False and screen.size_mm is None


def test_socketpair_and_fifo_sources(tmp_path):
    a, b = socket.socketpair()
    with a, b, EvdevTouchscreen.from_fd(a.fileno(), AX, AY, RES) as screen:
        with TouchEventWriter(b.fileno(), ABS, RES) as writer:
            assert writer.tap(640, 360, 3.0, moves=2) == 0
            assert screen.wait_touch(1.0).t == 3.0
            assert writer.press(100, 200, 4.0) == 1  # the finger stays down
            assert screen.wait_touch(1.0) == Touch(*screen.to_px(717, 1435), 4.0)
            writer.release(4.5)
            assert screen.wait_touch(0.05) is None
    fifo = tmp_path / "touch.fifo"
    os.mkfifo(fifo)
    with EvdevTouchscreen.from_path(fifo, AX, AY, RES) as screen:  # before any writer
        assert screen.wait_touch(0.05) is None
        with TouchEventWriter(os.open(fifo, os.O_WRONLY), ABS, RES, close_fd=True) as writer:
            writer.tap(10, 20, 4.0)
            assert screen.wait_touch(1.0) == Touch(*screen.to_px(72, 143), 4.0)
        # the writer has gone and the node with it (unplugged): a source at a path is looked
        # for there again within the wait
        fifo.unlink()
        with pytest.raises(HardwareError, match=r"unplugged, and not back within the 0.2 s"):
            screen.wait_touch(0.2)
        assert screen.events_lost() == 1
        os.mkfifo(fifo)  # plugged in again: a new node at the path
        with TouchEventWriter(os.open(fifo, os.O_RDWR), ABS, RES, close_fd=True) as writer:
            writer.tap(30, 40, 5.0)
            back = screen.wait_touch(1.0)
            assert back.t == 5.0 and abs(back.px - 30) < 0.5 and abs(back.py - 40) < 0.5
            assert screen.events_lost() == 1  # until the next flush
        screen.flush()
        assert screen.events_lost() == 0
        fd = screen.fileno()
    with pytest.raises(OSError):
        os.fstat(fd)  # closed with the screen
    with pytest.raises(HardwareError, match="missing.fifo"):
        EvdevTouchscreen.from_path(tmp_path / "missing.fifo", AX, AY, RES)


def test_writer_keeps_records_whole_through_a_full_pipe(pipe, screen):
    n = 400  # about 190 KB of records: the pipe (64 KiB) fills and the writer waits
    os.set_blocking(pipe[1], False)  # the writer waits with select on EAGAIN
    writer = TouchEventWriter(pipe[1], ABS, RES)
    thread = threading.Thread(
        target=lambda: [writer.tap(k % 1920, k % 1080, k, moves=3) for k in range(n)]
    )
    thread.start()
    touches = []
    while len(touches) < n and (touch := screen.wait_touch(2.0)) is not None:
        touches.append(touch)
    thread.join(5.0)
    assert [t.t for t in touches] == list(range(n))
    assert all(abs(t.px - k % 1920) <= 0.5 for k, t in enumerate(touches))
    with pytest.raises(InvalidValueError, match="whole number"):
        write_records(pipe[1], b"\0" * 25)


def test_end_of_stream_after_pending_touches_and_close(pipe):
    screen = EvdevTouchscreen.from_fd(pipe[0], AX, AY, RES)
    send(pipe, down(1.0, 1, 10, 10), up(1.1))
    os.close(pipe[1])
    assert screen.wait_touch(1.0).t == 1.0
    with pytest.raises(HardwareError, match="ended"):
        screen.wait_touch(1.0)
    screen.close()
    screen.close()  # idempotent
    with pytest.raises(HardwareError, match="closed"):
        screen.wait_touch(0.0)
    os.fstat(pipe[0])  # from_fd without owns_fd leaves the fd to its owner


def test_evemu_fixture_parsed_replayed_and_read_back(pipe):
    rec = read_evemu(DATA / "touchscreen_1920x1080.evemu")
    assert rec.name == "ILITEK ILITEK-TP" and rec.ids == (0x03, 0x222A, 0x01, 0x110)
    assert rec.props == [e.INPUT_PROP_DIRECT]
    assert rec.bits[e.EV_KEY] == [e.BTN_TOUCH] and rec.bits[e.EV_MSC] == [e.MSC_TIMESTAMP]
    assert sorted(rec.bits[e.EV_ABS]) == sorted(rec.absinfo) == [0, 1, SLOT, X, Y, TID]
    assert rec.absinfo[X] == AbsInfo(0, 0, 13760, 0, 0, 40) and rec.absinfo[TID].max == 65535
    assert len(rec.events) == 92 and rec.events[16].value == -1
    with EvdevTouchscreen.from_fd(pipe[0], rec.absinfo[X], rec.absinfo[Y], RES) as screen:
        assert screen.size_mm == (344.0, 193.5)
        replay(rec.events, pipe[1])
        touches = drain(screen)
        assert touches == [
            Touch(959.5, 539.5, 0.000001),
            Touch(*px(1376, 774), 0.912345),
            Touch(*px(10320, 5805), 1.80321),  # the second finger is ignored
            Touch(*px(12040, 6966), 2.7),  # its bounce at 2.781 is the same press
            Touch(*px(2752, 6962), 3.5),  # y kept by slot 0 (not sent again)
        ]
        assert screen.stats.bounces == 1 and screen.stats.ignored == 1


def test_evemu_write_parse_round_trip(tmp_path):
    events = []
    for k in range(4):
        events += tap_events(100 * k + 0.3, 50 * k, 10 + 0.25 * k, k, ABS, RES, moves=3, rng=k)
    events.insert(7, event(10.01, e.EV_SYN, e.SYN_DROPPED, 0))
    path = tmp_path / "taps.evemu"
    write_evemu(path, EvemuRecording(absinfo=ABS, events=events, name="twin #1"))
    back = read_evemu(path)
    key = [(ev.sec, ev.usec, ev.type, ev.code, ev.value) for ev in events]
    assert [(ev.sec, ev.usec, ev.type, ev.code, ev.value) for ev in back.events] == key
    assert back.absinfo == {c: a._replace(value=0) for c, a in ABS.items()}
    assert back.name == "twin #1" and back.props == [e.INPUT_PROP_DIRECT]
    assert set(back.bits[e.EV_KEY]) == {e.BTN_TOUCH} and set(back.bits[e.EV_ABS]) == set(ABS)
    text = path.read_text()
    assert text.startswith("# EVEMU 1.3\n") and "E: 10.000000 0003 0039 0000\t" in text
    assert "E: 10.080000 0003 0039 -001\t# EV_ABS / ABS_MT_TRACKING_ID   -1" in text
    fixture = read_evemu(DATA / "touchscreen_1920x1080.evemu")
    again = parse_evemu(format_evemu(fixture))
    assert records(again.events) == records(fixture.events)
    again.events = fixture.events
    assert again == fixture  # name, ids, props, bits, absinfo
    with pytest.raises(InvalidValueError, match=r"bad.evemu:2"):
        parse_evemu("N: x\nE: 0.1 0003\n", "bad.evemu")


def test_replay_honours_timestamps(pipe, screen, monkeypatch):
    from jaxcal.backends.evdev import events as events_module

    events = [ev for k in range(3) for ev in tap_events(10, 10, 0.1 * k, k, ABS, RES, hold_s=0.05)]
    stamps = [ev.timestamp() for ev in events if (ev.type, ev.code) == (e.EV_SYN, e.SYN_REPORT)]
    # the pace, on a simulated clock (it moves only in replay's sleeps): each frame is written
    # when its time stamp less the first's, divided by the speed, has passed
    clock, written = SimClock(), []
    write = events_module.write_records
    with monkeypatch.context() as m:
        clock.install(m, events_module)
        m.setattr(
            events_module, "write_records", lambda fd, d: (written.append(clock.now), write(fd, d))
        )
        replay(events, pipe[1], realtime=True, speed=2.0)  # 0.25 s of events at double speed
    due = [clock.start + (t - stamps[0]) / 2.0 for t in stamps]
    assert len(stamps) == 6  # 3 taps: a down and an up frame each
    assert written == pytest.approx(due, abs=1e-9)
    assert [round(t.t, 6) for t in drain(screen)] == [0.0, 0.1, 0.2]
    # on the wall clock only a lower bound: the last frame is due 0.125 s after the first, and
    # time.sleep never wakes early (15 ms of slack for the clocks' resolution)
    r, w = os.pipe()
    try:
        t0 = time.monotonic()
        replay(events, w, realtime=True, speed=2.0)
        assert time.monotonic() - t0 >= 0.11
    finally:
        os.close(r)
        os.close(w)


def test_mm_mapping_from_resolution(pipe):
    with EvdevTouchscreen.from_fd(pipe[0], AX, AY, RES) as screen:
        assert screen.size_mm == (344.0, 193.5)
        assert screen.to_mm(Touch(1919, 1079, 0)) == pytest.approx((344.0, 193.5))
        assert screen.to_mm(Touch(959.5, 539.5, 0)) == pytest.approx((172.0, 96.75))
    ax0, ay0 = axis(0, 4095), axis(0, 4095, resolution=20)
    with EvdevTouchscreen.from_fd(pipe[0], ax0, ay0, RES) as screen:
        assert screen.size_mm is None
        with pytest.raises(InvalidValueError, match="resolution"):
            screen.to_mm(Touch(1, 1, 0))


def test_open_errors_name_the_path(tmp_path):
    missing = tmp_path / "event42"
    with pytest.raises(HardwareError, match=str(missing)):
        EvdevTouchscreen.open(missing)
    with pytest.raises(HardwareError, match="/dev/null.*not an input event device"):
        EvdevTouchscreen.open("/dev/null")
    with pytest.raises(InvalidValueError, match="max > min"):
        EvdevTouchscreen.from_fd(0, axis(0, 10), AbsInfo(0, 5, 5, 0, 0, 0), RES)


class FakeDevice(EventIO):
    """InputDevice's methods over a pipe; events still go through evdev's real reader."""

    path = "/dev/input/event99"

    def __init__(self, fd, caps, props=(), absinfo=None, keys=(), name="Fake Panel"):
        self.fd, self.name, self.caps, self.props = fd, name, caps, list(props)
        self._abs, self.keys, self.grabbed, self.closed, self.resyncs = absinfo or {}, keys, 0, 0, 0

    def capabilities(self, verbose=False, absinfo=True):
        return {t: list(c) for t, c in self.caps.items()}

    def input_props(self, verbose=False):
        return self.props

    def absinfo(self, code):
        return self._abs.get(code, AbsInfo(0, 0, 0, 0, 0, 0))

    def active_keys(self, verbose=False):
        self.resyncs += 1
        return list(self.keys)

    def grab(self):
        self.grabbed += 1

    def ungrab(self):
        self.grabbed -= 1

    def close(self):
        self.closed += 1


def test_from_device_rejects_a_non_touch_device(pipe):
    keyboard = FakeDevice(pipe[0], {e.EV_SYN: [0], e.EV_KEY: [e.KEY_A, e.KEY_B]}, name="Keyboard")
    with pytest.raises(HardwareError) as info:
        EvdevTouchscreen.from_device(keyboard)
    msg = str(info.value)
    assert "/dev/input/event99" in msg and "'Keyboard'" in msg and "not a touchscreen" in msg
    assert "KEY_A" in msg and "EV_KEY" in msg and "ABS_MT_POSITION_X" in msg
    assert keyboard.grabbed == 0


def test_from_device_reads_grabs_resyncs_and_closes(pipe, caplog):
    caps = {e.EV_ABS: list(ABS), e.EV_KEY: [e.BTN_TOUCH]}
    dev = FakeDevice(pipe[0], caps, [e.INPUT_PROP_DIRECT], ABS, keys=[e.BTN_TOUCH])
    screen = EvdevTouchscreen.from_device(dev, resolution_px=RES)
    assert dev.grabbed == 1 and screen.multitouch and screen.size_mm == (344.0, 193.5)
    # a finger was down at open: its lift comes, no touch; then a new tap is reported
    send(pipe, frame(1.0, (X, 50), (Y, 60)), up(1.05), down(1.5, 9, 6880, 3870), up(1.6))
    assert drain(screen) == [Touch(959.5, 539.5, 1.5)]
    # SYN_DROPPED while a finger is down (device says BTN_TOUCH): nothing until it lifts
    lost = frame(2.0, (TID, 10), (X, 100), (Y, 100), syn=False)
    send(pipe, lost + [event(2.0, e.EV_SYN, e.SYN_DROPPED, 0)] + frame(2.0, (Y, 200)))
    send(pipe, frame(2.01, (X, 110)), up(2.2), down(2.5, 11, 1376, 774), up(2.6))
    assert drain(screen) == [Touch(*px(1376, 774), 2.5)] and dev.resyncs == 2
    screen.close()
    screen.close()
    assert dev.grabbed == 0 and dev.closed == 1
    # single touch (ABS_X/ABS_Y + BTN_TOUCH), no INPUT_PROP_DIRECT: accepted with a warning
    st = FakeDevice(pipe[0], {e.EV_ABS: [0, 1], e.EV_KEY: [e.BTN_TOUCH]}, [], ABS)
    with caplog.at_level(logging.WARNING):
        with EvdevTouchscreen.from_device(st, grab=False) as screen:
            assert screen.multitouch is False and st.grabbed == 0
    assert "INPUT_PROP_DIRECT" in caplog.text


def test_a_device_grabbed_by_another_program_is_busy(pipe):
    class Grabbed(FakeDevice):
        def grab(self):
            raise OSError(errno.EBUSY, os.strerror(errno.EBUSY))

    dev = Grabbed(pipe[0], {e.EV_ABS: list(ABS), e.EV_KEY: [e.BTN_TOUCH]}, [], ABS)
    with pytest.raises(HardwareError, match=r"event99.*cannot grab it.*another program grabbing"):
        EvdevTouchscreen.from_device(dev)


def test_a_device_unplugged_and_plugged_in_again_is_opened_again(monkeypatch):
    """``open(path)``: the node's reads end (unplugged); a new device at the same path is opened
    and grabbed within the wait, and the touches go on; the lost press is counted."""
    from jaxcal.backends.evdev import touchscreen as screen_module

    caps = {e.EV_ABS: list(ABS), e.EV_KEY: [e.BTN_TOUCH]}
    pipes, devices = [os.pipe(), os.pipe()], []

    def plug(path):
        if len(devices) == 2:
            raise FileNotFoundError(path)
        devices.append(FakeDevice(pipes[len(devices)][0], caps, [e.INPUT_PROP_DIRECT], ABS))
        return devices[-1]

    monkeypatch.setattr(screen_module.evdev, "InputDevice", plug)
    screen = EvdevTouchscreen.open("/dev/input/event99", resolution_px=RES)
    try:
        send(pipes[0], down(1.0, 1, 100, 100), up(1.1))
        assert drain(screen) == [Touch(*px(100, 100), 1.0)] and screen.events_lost() == 0
        os.close(pipes[0][1])  # unplugged: the old node's reads end
        send(pipes[1], down(3.0, 2, 200, 300), up(3.1))  # the new node's first press
        assert screen.wait_touch(1.0) == Touch(*px(200, 300), 3.0)
        assert devices[0].closed == 1 and devices[1].grabbed == 1 and screen.events_lost() == 1
        os.close(pipes[1][1])  # unplugged for good: not back within the wait
        with pytest.raises(HardwareError, match="unplugged, and not back within the 0.2 s wait"):
            screen.wait_touch(0.2)
    finally:
        screen.close()
        for r, _ in pipes:
            os.close(r)
