"""The replay backend plays the real NICO session back through the hardware interface."""

import numpy as np
import pytest

from jaxcal.backends.replay import ReplaySession, make_replay
from jaxcal.data.nico2d import load_2s_runs
from jaxcal.errors import InvalidValueError, LimitError


def test_real_session_plays_back(nico_dataset_path):
    runs = load_2s_runs(nico_dataset_path / "model1" / "2seconds")
    arm, screen = make_replay(ReplaySession.from_nico_2s(runs))
    for i in range(5):
        arm.move_to(runs.q_goal[i], 2.0)
        np.testing.assert_array_equal(arm.read_joints(), runs.q_read[i])
        touch = screen.wait_touch(1.0)
        assert (touch.px, touch.py) == tuple(runs.touch_px[i])
        assert screen.wait_touch(0.0) is None
    with pytest.raises(InvalidValueError, match="move 5 differs from the recording"):
        arm.move_to(runs.q_goal[7], 2.0)


def test_misses_limits_and_end_of_recording():
    q = np.tile(np.array([0.2, 0.5, 0.4, 1.8, 0.9, 0.5]), (2, 1))
    session = ReplaySession(q, q + 0.001, [[100.0, 200.0], [np.nan, np.nan]])
    arm, screen = make_replay(session)
    with pytest.raises(LimitError):
        arm.move_to(np.r_[q[0, :3], 0.1, q[0, 4:]], 2.0)  # elbow below its limit
    arm.move_to(q[0], 2.0)
    assert screen.wait_touch(0.0) is not None
    arm.move_to(q[1], 2.0)
    assert screen.wait_touch(0.0) is None  # a recorded miss
    with pytest.raises(InvalidValueError, match="only 2 moves"):
        arm.move_to(q[1], 2.0)
