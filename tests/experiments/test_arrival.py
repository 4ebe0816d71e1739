"""Where the arm came from: the arrival-direction regression recovers a known deadband-like
shift and finds none in noise; the real NICO rows and a wrong run folder."""

import numpy as np
import pytest

from jaxcal.errors import InvalidValueError
from jaxcal.experiments.arrival import explained, real_nico, twin_run


def _goals(n, seed):
    return np.cumsum(np.random.default_rng(seed).normal(0, 0.1, (n, 6)), axis=0)


def test_a_known_arrival_shift_is_recovered_and_noise_explains_nothing():
    goals = _goals(400, 1)
    signs = np.sign(np.diff(goals, axis=0, prepend=goals[:1]))
    rng = np.random.default_rng(2)
    shift = np.zeros((6, 2))
    shift[3] = [1.5, -0.5]  # the elbow's deadband: 1.58 mm the way it came
    noise = rng.normal(0, 0.5, (400, 2))
    keep = np.r_[False, np.ones(399, bool)]
    r = explained(signs @ shift + noise, goals, keep)
    assert abs(r["shift_mm_per_joint"][3] - np.hypot(1.5, 0.5)) < 0.1
    assert max(np.delete(r["shift_mm_per_joint"], 3)) < 0.1
    assert r["r2_in_sample"] > 0.8 and r["heldout_with_mm"] < 0.5 * r["heldout_without_mm"]
    plain = explained(noise, goals, keep)
    assert plain["r2_in_sample"] < 0.05
    assert plain["heldout_with_mm"] > 0.97 * plain["heldout_without_mm"]  # no material gain
    with pytest.raises(InvalidValueError, match="at least 20"):
        explained(noise, goals, np.r_[np.ones(10, bool), np.zeros(390, bool)])


def test_the_real_rows_and_a_folder_that_is_no_run(nico_dataset_path, tmp_path):
    r = real_nico()
    assert r["rows"] == 245 - 12  # each run's first row has no previous posture
    assert 0 <= r["r2_in_sample"] < 0.2  # not material on the real arm (BENCHMARKS.md)
    with pytest.raises(InvalidValueError, match="not a run folder of a twin experiment"):
        twin_run(tmp_path)
