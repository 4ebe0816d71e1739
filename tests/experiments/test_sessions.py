"""Cross-session validation (``jaxcal.experiments.sessions``): the folds are the sessions, a
session's rows are predicted by a model that never saw them (a session whose targets moved is
predicted as badly as it must be, where random folds would hide it), and the real data's
leave-one-run-out M1 equals an independent least-squares fit on the other runs."""

import numpy as np
import pytest

from jaxcal.data.dataset import from_nico
from jaxcal.errors import ShapeError
from jaxcal.experiments.sessions import leave_one_run_out, table
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models.train import TrainConfig, cross_validate

FAST = TrainConfig(epochs=300)


def _shifted_session(n=90, seed=0):
    """Pixels -> targets on one affine map, except the rows of session "c" (the panel's right
    third), whose targets lie 3 cm off it (as if the screen had moved there)."""
    rng = np.random.default_rng(seed)
    session = np.array(["a", "b", "c"] * (n // 3))
    lo = np.where(session[:, None] == "c", [1300, 0], [0, 0])
    hi = np.where(session[:, None] == "c", [1920, 1080], [1300, 1080])
    px = rng.uniform(lo, hi)
    xy = 0.2 + px @ np.array([[0.0, -2.5e-4], [-2.5e-4, 0.0]])
    xy[session == "c"] += [0.03, 0.0]
    return px, np.c_[xy, np.full(n, 0.07)], session


def test_the_folds_are_the_sessions_and_a_held_out_session_was_never_seen():
    px, c_s, session = _shifted_session()
    c_s = c_s[:, :2]  # M2 maps to x, y, its heights from a grid
    grid = HeightGrid(np.array([-0.4, 0.4]), np.array([-0.4, 0.4]), np.full((2, 2), 0.07))
    by_session = cross_validate("m2", px, c_s, FAST, grid=grid, groups=session)
    np.testing.assert_array_equal(by_session.folds, np.array([0, 1, 2] * 30))
    err = by_session.heldout_err_m[0]
    # "c" is predicted from "a" and "b" alone: the 3-cm shift is all its error ...
    assert err[session == "c"].mean() > 0.02
    # ... where random folds train on most of "c"'s rows and hide it
    random = cross_validate("m2", px, c_s, FAST, grid=grid).heldout_err_m[0]
    assert random[session == "c"].mean() < 0.7 * err[session == "c"].mean()
    with pytest.raises(ShapeError, match="one label per row"):
        cross_validate("m2", px, c_s, FAST, grid=grid, groups=session[:-1])


def test_leave_one_run_out_m1_equals_a_least_squares_fit_on_the_other_runs():
    ds = from_nico()
    got = leave_one_run_out(ds, kinds=("m1",), log=lambda *_: None)
    names = got["sessions"]
    assert len(names) == 12 and sum(got["rows"].values()) == len(ds) == 245
    for held in ("grid", names[5]):
        train = ds.set != held
        A = np.c_[np.ones(train.sum()), ds.c_r[train]]
        W = np.linalg.lstsq(A, ds.c_s[train, :2], rcond=None)[0]
        pred = np.c_[np.ones((~train).sum()), ds.c_r[~train]] @ W
        want = np.linalg.norm(pred - ds.c_s[~train, :2], axis=1).mean() * 1e3
        assert got["m1"]["per_session_mm"][held] == pytest.approx(want, rel=1e-9)
    assert got["m1"]["mean_mm"] == pytest.approx(
        np.mean(list(got["m1"]["per_session_mm"].values()))
    )
    assert f"| grid | {got['rows']['grid']} | {got['m1']['per_session_mm']['grid']:.2f} |" in table(
        got
    )
