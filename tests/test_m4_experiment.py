"""``python -m jaxcal.experiments.m4`` on the twin, end to end and small: collect, train M4,
evaluate closed loop, evaluate again with another twin noise seed (the twin's repeatability).
(``--move-screen``'s parts, the moved twin screen and the re-location, are tested in
tests/test_screen_move.py and tests/test_relocate.py.)"""

import json

import numpy as np

from jaxcal.experiments import m4 as experiment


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
    assert 0 < r["mean_mm"] < 20.0  # 12 touches: well above the 40-touch figure, far below 2 cm
    for name in ("m4.eqx", "fig4_deviations.png", "fig7_errors.png", "fig8_contour.png"):
        assert (out / name).stat().st_size > 0, name
    rp = r["repeatability"]
    # the same model, so the same simulator targets; the twin alone makes the touches differ
    assert rp["same_simulator_targets"] and rp["n"] >= 6
    assert rp["distance_mean_mm"] > 0
    np.testing.assert_allclose(rp["floor_mean_mm"], rp["distance_mean_mm"] / np.sqrt(2))
    assert "screen_move" not in r
    assert r["training"]["refinement"]["steps"] >= 1
    # one recording: collection, the refinement's iterations, the residual network's training
    # curves (the chosen decay's folds and the deployed network), the evaluation
    from jaxcal.calib.recording import read_recording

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
    assert ("TimeSeries", "/refinement/cost") in views and ("TimeSeries", "/training") in views
