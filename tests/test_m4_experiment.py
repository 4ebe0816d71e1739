"""``python -m jaxcal.experiments.m4`` on the twin, end to end and small: collect, train M4,
evaluate closed loop, evaluate again with another twin noise seed (the twin's repeatability),
move the screen and re-locate it from three touches."""

import json

import numpy as np

from jaxcal.experiments import m4 as experiment


def test_m4_experiment_on_the_twin_with_repeat_and_a_moved_screen(tmp_path):
    out = tmp_path / "m4"
    rc = experiment.main(
        [
            "--touches", "12", "--eval-random", "8", "--eval-edge", "4", "--no-record",
            "--repeat", "--move-screen", "20", "-10", "2", "--out", str(out),
        ]
    )  # fmt: skip
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    assert r["model"] == "m4" and r["backend"] == "twin"
    assert r["n_train"] == 12 + r["reference_points"] and r["reference_points"] > 0
    assert r["n_eval"] == 12 and r["misses"] <= 2
    assert 0 < r["mean_cm"] < 2.0  # 12 touches: well above the 40-touch figure, far below 2 cm
    for name in ("m4.eqx", "fig4_deviations.png", "fig7_errors.png", "fig8_contour.png"):
        assert (out / name).stat().st_size > 0, name
    rp = r["repeatability"]
    # the same model, so the same simulator targets; the twin alone makes the touches differ
    assert rp["same_simulator_targets"] and rp["n"] >= 10
    assert rp["distance_mean_mm"] > 0
    np.testing.assert_allclose(rp["floor_mean_mm"], rp["distance_mean_mm"] / np.sqrt(2))
    m = r["screen_move"]
    assert m["move"] == [20.0, -10.0, 2.0] and len(m["relocation_touches"]) == 3
    # 22 mm of move: the model as it was misses by about that, re-located it comes back
    assert m["before_mean_mm"] > 15.0 and m["after_mean_mm"] < 0.5 * m["before_mean_mm"]
