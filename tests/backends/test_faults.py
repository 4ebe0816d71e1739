"""Touchscreen faults through evdev's own reader (the twin's fault sink writing into a FIFO), and
what the calibration does with them: ghosts skipped, a press whose events were lost pressed
again, a miss recorded as one (``python -m jaxcal.bench faults`` runs the whole matrix), and how
that benchmark scores a faulted run against the fault-free one."""

import os

import numpy as np
import pytest
from evdev import ecodes as e

from jaxcal.backends.evdev.touchscreen import EvdevTouchscreen
from jaxcal.backends.twin.serve import touch_axes
from jaxcal.backends.twin.touch_faults import GHOST_MIN_PX, FaultyTouchSink
from jaxcal.bench._fault_rigs import SAME_TOUCH_PX, TOUCH_NOISE_PX, score
from jaxcal.data.dataset import CalibrationDataset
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


def _run(c_r, order=None, status=None):
    """A dataset of len(c_r) records (record i: grid target (100 i, 50)), rows in ``order``."""
    order = range(len(c_r)) if order is None else order
    status = status or {}
    records = [
        {
            "index": i,
            "set": "grid",
            "status": status.get(i, "touch"),
            "target_px": [100.0 * i, 50.0],
            "c_r": None if status.get(i) == "miss" else list(c_r[i]),
        }
        for i in order
    ]
    return CalibrationDataset.from_records({}, records)


def test_the_fault_score_matches_records_by_identity_and_moves_against_the_noise():
    """``lost``: a record missing, repeated, no longer a touch (by index, set and target, not by
    row or position); ``changed``: a touch that is there but moved beyond the twin's noise."""
    c_r = np.array([[100.0 * i + 3, 60.0] for i in range(5)])
    ref = _run(c_r)

    def counts(ds, **kw):
        s = score(ds, ref, **kw)
        return s["lost"], s["changed"], s["changed_at"]

    assert score(_run(c_r), ref)["identical"] and counts(_run(c_r)) == (0, 0, [])
    assert counts(_run(c_r, order=[1, 0, 2, 3, 4])) == (0, 0, [])  # rows in another order

    def moved(dx):  # touch 2 landed dx px farther along px_x
        return _run(c_r + np.outer(np.arange(5) == 2, [dx, 0.0]))

    assert counts(moved(SAME_TOUCH_PX - 0.1)) == (0, 0, [])
    assert counts(moved(SAME_TOUCH_PX + 0.1)) == counts(moved(80.0)) == (0, 1, [2])  # 80: 20 mm
    assert counts(_run(c_r, order=[0, 1, 3, 4])) == (1, 0, [])  # one lost, the others matched
    assert counts(_run(c_r, order=[0, 1, 2, 2, 3, 4])) == (1, 0, [])  # repeated
    assert counts(_run(c_r, status={3: "miss"})) == (1, 0, [])
    assert counts(_run(c_r, status={3: "miss"}), expect_miss=3) == (0, 0, [])
    assert counts(_run(c_r), expect_miss=3) == (1, 0, [])  # the panel missed it: a miss
    swapped = c_r[[0, 2, 1, 3, 4]]  # two touches' pixels recorded for each other's targets
    assert counts(_run(swapped)) == (0, 2, [1, 2])
    # the tolerance is the noise of two draws of the twin's touch noise, rounded to whole
    # pixels: pure noise exceeds it about 4e-6 of the time (none of 200,000 pairs here), and
    # it stays far below a touch that landed elsewhere (2.1 mm at the panel's 0.248 mm/px)
    rng = np.random.default_rng(0)
    pairs = np.round(rng.normal(0.0, TOUCH_NOISE_PX, (2, 200_000, 2)) + [[[960.3, 540.6]]])
    assert np.mean(np.hypot(*(pairs[0] - pairs[1]).T) > SAME_TOUCH_PX) < 1e-4
    assert SAME_TOUCH_PX * 0.248 < 2.5
