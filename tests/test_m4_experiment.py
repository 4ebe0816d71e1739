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
            "--touches", "12", "--eval-random", "8", "--eval-edge", "2", "--no-record",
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
