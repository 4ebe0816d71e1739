"""``python -m jaxcal.experiments.m4`` on the twin, end to end and small: collect, train M4,
evaluate closed loop, evaluate again with another twin noise seed (the twin's repeatability).
(``--move-screen``'s parts, the moved twin screen and the re-location, are tested in
tests/calib/test_screen_move.py and tests/models/test_relocate.py.)"""

import json

import numpy as np
import pytest

from jaxcal.experiments import m4 as experiment


@pytest.mark.slow
def test_m4_experiment_on_the_twin_with_repeat(tmp_path):
    out = tmp_path / "m4"
    rc = experiment.main(
        [
            "--touches", "12", "--eval-random", "8", "--eval-edge", "2",
            "--repeat", "--out", str(out),
        ]
    )  # fmt: skip
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    assert r["model"] == "m4" and r["backend"] == "twin"
    assert r["n_train"] == 12 + r["reference_points"] and r["reference_points"] > 0
    assert r["n_eval"] == 10 and r["misses"] <= 2  # random targets come a quarter per quadrant
    # 12 touches, seed 0, the default twin: measured 3.27 mm (2026-12, 10 targets); the bound
    # leaves ~40 % for solver and platform drift, and an M4 twice as bad (6.5 mm) fails
    assert 0 < r["mean_mm"] < 4.5
    for name in ("m4.eqx", "fig4_deviations.png", "fig7_errors.png", "fig8_contour.png"):
        assert (out / name).stat().st_size > 0, name
    _check_repeatability(out, r["repeatability"])
    assert "screen_move" not in r
    assert r["training"]["refinement"]["steps"] >= 1
    # one recording: collection, the refinement's iterations, the residual network's training
    # curves (the chosen decay's folds and the deployed network), the evaluation
    from jaxcal.recording.read import read_recording

    got = read_recording(out / "recording.rrd")
    assert got["id"].startswith("m4-")
    found = got["entities"]
    for entity, columns in found.items():
        assert any(v for k, v in columns.items() if ":" in k), f"{entity} is empty"
    costs = found["/refinement/cost"]["Scalars:scalars"]
    assert len(costs) == r["training"]["refinement"]["steps"] + 1  # the start and every step
    assert costs[-1] <= costs[0]
    folds = [f"/training/M4_residual/fold_{f}" for f in range(1, 6)]
    for e in (*folds, "/training/M4_residual/all_rows", "/errors/collection", "/errors/evaluation"):
        assert e in found, (e, sorted(found))
    loss = found["/training/M4_residual/all_rows"]["Scalars:scalars"]
    assert len(loss) == 1000 and loss[-1] < loss[0]  # full-batch steps, loss down
    views = got["views"]
    assert ("TimeSeries", "/refinement/cost") in views and ("BarChart", "/training_chart") in views


def _check_repeatability(out, rp: dict):
    """The repeatability figures recomputed from the two evaluations' saved datasets, along
    another path than the experiment's (pixel differences times the panel pitch): the touches
    mapped into the located screen's metric (:meth:`ScreenFrame.to_sim`, world metres)."""
    from jaxcal.data.dataset import CalibrationDataset
    from jaxcal.geometry.screen import ScreenFrame

    first = CalibrationDataset.load(out / "evaluation" / "dataset.parquet")
    again = CalibrationDataset.load(out / "repeat" / "dataset.parquet")
    frame = ScreenFrame.from_dict(
        CalibrationDataset.load(out / "collection" / "dataset.parquet").meta["screen"]
    )
    # the same model, so the same simulator targets; the twin alone makes the touches differ
    np.testing.assert_array_equal(again.c_s, first.c_s)
    assert rp["same_simulator_targets"]
    ok = first.touched & again.touched
    assert rp["n"] == ok.sum() >= 6
    world = [frame.to_sim(ds.c_r[ok]) for ds in (first, again)]
    d = np.linalg.norm(world[1] - world[0], axis=1) * 1e3  # [mm]
    assert d.max() > 0  # another noise seed: some touch moved
    # the located frame is skewed by ~2 deg, the pitch path is not: they agree to ~0.2 % on the
    # mean (at most sin 2 deg = 3.5 % on a single pair)
    np.testing.assert_allclose(rp["distance_mean_mm"], d.mean(), rtol=0.02)
    np.testing.assert_allclose(rp["distance_median_mm"], np.median(d), rtol=0.04)
    assert rp["over_3mm"] == pytest.approx(np.mean(d > 3.0), abs=1 / ok.sum())
    np.testing.assert_allclose(rp["floor_mean_mm"], d.mean() / np.sqrt(2), rtol=0.02)
    hit = again.touched
    mine = np.linalg.norm(frame.to_sim(again.c_r[hit]) - frame.to_sim(again.target_px[hit]), axis=1)
    np.testing.assert_allclose(rp["repeat_error_mean_mm"], mine.mean() * 1e3, rtol=1e-12)
