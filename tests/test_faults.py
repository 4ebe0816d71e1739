"""Touchscreen faults through evdev's own reader (the twin's fault sink writing into a FIFO), and
what the calibration does with them: ghosts skipped, a press whose events were lost pressed
again, a miss recorded as one (``python -m jaxcal.bench faults`` runs the whole matrix)."""

import os

import numpy as np
import pytest
from evdev import ecodes as e

from jaxcal.backends.evdev.screen import EvdevTouchscreen
from jaxcal.backends.twin.faults import GHOST_MIN_PX, FaultyTouchSink
from jaxcal.backends.twin.serve import touch_axes
from jaxcal.errors import InvalidValueError

RES = (1920, 1080)


def _presses(tmp_path, fault):
    """Press 0 with ``fault``, then a plain press 1: what the reader reports for each."""
    tmp_path.mkdir()
    path = tmp_path / "touch.events"
    os.mkfifo(path)
    absinfo = touch_axes(RES)
    sink = FaultyTouchSink(path, absinfo, RES, faults={0: fault} if fault else {}, seed=1)
    sink.open()
    ax, ay = absinfo[e.ABS_MT_POSITION_X], absinfo[e.ABS_MT_POSITION_Y]
    screen = EvdevTouchscreen.from_path(path, ax, ay, RES)
    try:
        seen = []
        for i, (px, py) in enumerate([(500.0, 400.0), (900.0, 700.0)]):
            screen.flush()
            sink.press(px, py, 10.0 * i + 1.0)
            sink.release(10.0 * i + 1.2)
            got = []
            while (t := screen.wait_touch(0.2)) is not None:
                got.append((round(t.px, 6), round(t.py, 6)))
            seen.append((got, screen.events_lost()))
        return seen
    finally:
        screen.close()
        sink.close()


def test_each_touch_fault_reaches_the_reader_as_real_hardware_would(tmp_path):
    plain = [([(500.0, 400.0)], 0), ([(900.0, 700.0)], 0)]
    assert _presses(tmp_path / "none", None) == plain
    (ghost, real), lost = _presses(tmp_path / "ghost", "ghost")[0]
    assert real == (500.0, 400.0) and lost == 0
    assert np.hypot(ghost[0] - 500, ghost[1] - 400) >= GHOST_MIN_PX  # before it, far away
    assert _presses(tmp_path / "double", "double")[0] == ([(500.0, 400.0), (502.0, 402.0)], 0)
    # the next press is a new contact although the lift never came
    assert _presses(tmp_path / "lost_up", "lost_up") == plain
    # the touch-down is gone; the reader knows that it lost events; the next press is whole
    assert _presses(tmp_path / "syn", "syn_dropped") == [([], 1), ([(900.0, 700.0)], 0)]
    assert _presses(tmp_path / "miss", "miss") == [([], 0), ([(900.0, 700.0)], 0)]
    # a new device node at the path: the reader opens it again
    assert _presses(tmp_path / "unplug", "unplug") == [([], 1), ([(900.0, 700.0)], 0)]


def test_unknown_fault_names_the_choices(tmp_path):
    with pytest.raises(InvalidValueError, match=r"unknown touch faults \['smudge'\]; valid"):
        FaultyTouchSink(tmp_path / "x", touch_axes(RES), RES, faults={0: "smudge"})
