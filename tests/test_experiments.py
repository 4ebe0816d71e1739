"""The experiment entry points end to end (twin, small numbers of touches; replay on the real
data), and the results schema."""

import json
from pathlib import Path

import numpy as np
import pytest

from jaxcal.experiments.common import main

SCHEMA = {
    "model",
    "backend",
    "profile",
    "seed",
    "duration_s",
    "n_train",
    "n_eval",
    "mean_cm",
    "std_cm",
    "median_cm",
    "p95_cm",
    "max_cm",
    "per_quadrant",
    "misses",
    "wall_s",
}
SMOKE = Path(__file__).resolve().parents[1] / "experiments" / "smoke.toml"
FIGURES = ("fig4_deviations.png", "fig6_joints.png", "fig7_errors.png", "fig8_contour.png")


def _check_results(r: dict, n_eval: int):
    assert SCHEMA <= set(r), SCHEMA - set(r)
    assert r["n_eval"] == n_eval
    assert set(r["per_quadrant"]) == {"Q1", "Q2", "Q3", "Q4"}
    assert sum(q["n"] for q in r["per_quadrant"].values()) == n_eval - r["misses"]
    assert 0 < r["median_cm"] <= r["p95_cm"] <= r["max_cm"]
    for q in r["per_quadrant"].values():
        assert set(q) == {"mean_cm", "std_cm", "n"}


def test_m3_experiment_runs_end_to_end_on_the_twin(tmp_path, capsys):
    out = tmp_path / "m3"
    rc = main("m3", ["--out", str(out), "--config", str(SMOKE)])
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    _check_results(r, 12)
    from jaxcal.data.dataset import CalibrationDataset

    collected = CalibrationDataset.load(out / "collection" / "dataset.parquet")
    assert len(collected) == 6 + 6 + 8
    assert r["model"] == "m3" and r["backend"] == "twin" and r["n_train"] == collected.touched.sum()
    assert r["mean_cm"] < 5.0  # a network trained on 20 touches still lands within cm
    for f in FIGURES:
        assert (out / f).stat().st_size > 1000, f
    for f in (
        "m3.eqx",
        "collection/dataset.parquet",
        "collection/recording.rrd",
        "evaluation/dataset.parquet",
        "evaluation/recording.rrd",
    ):
        assert (out / f).exists(), f
    text = capsys.readouterr().out
    assert "Q1" in text and "mean" in text


@pytest.mark.parametrize(
    "kind,band_mm", [("m1", (4.5, 6.5)), ("m2", (4.0, 7.0)), ("m3", (3.5, 6.0))]
)
def test_replay_on_the_real_data(tmp_path, kind, band_mm, nico_dataset_path):
    out = tmp_path / kind
    rc = main(kind, ["--replay", str(nico_dataset_path / "model1" / "2seconds"), "--out", str(out)])
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    _check_results(r, 245)
    assert band_mm[0] < r["mean_cm"] * 10 < band_mm[1]  # issue 5's orientation figures
    assert r["per_quadrant"]["Q4"]["n"] >= 30
    assert np.isfinite(r["std_cm"])


def test_settings_file_with_an_unknown_key_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("grids = [2, 3]\n")
    with pytest.raises(SystemExit, match="unknown settings \\['grids'\\]"):
        main("m3", ["--config", str(bad), "--out", str(tmp_path / "x")])


def test_any_seed_and_generated_profile_runs(tmp_path):
    from jaxcal.cli import main as cli

    profile = tmp_path / "p.toml"
    assert cli(["twin", "profile", "--seed", "7", "--severity", "2", "-o", str(profile)]) == 0
    out = tmp_path / "run"
    rc = main(
        "m2",
        [
            "--config",
            str(SMOKE),
            "--profile",
            str(profile),
            "--seed",
            "3",
            "--out",
            str(out),
            "--no-record",
        ],
    )
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    _check_results(r, 12)
    from jaxcal.backends.twin import default_profile
    from jaxcal.backends.twin.profile import TwinProfile

    assert r["seed"] == 3 and r["profile"] == TwinProfile.load(profile).id
    assert r["profile"] != default_profile().id


PAPER_SMALL = {
    "grid_shape": (2, 3),
    "line_counts": (3, 3, 0, 0, 0, 0, 0),
    "random_per_quadrant": 2,
    "eval_random": 8,
    "eval_edge": 4,
}


def test_paper_experiment_in_worker_processes_equals_one_process(tmp_path):
    """The paper experiment's six twin runs in two worker processes (as its command line runs
    them): every figure and table written, and the 2-s collection a worker made is the one an
    in-process run of the same task makes."""
    from jaxcal.data.dataset import CalibrationDataset
    from jaxcal.experiments import paper

    # M1 (the other models' rows are the same loop, each a training, an evaluation in a worker
    # and a replay; their figure, M3's error contour, is test_m3_experiment's fig8_contour)
    r = paper.run(
        tmp_path / "paper", workers=2, sizes=PAPER_SMALL, models=("m1",),
        log=lambda *a: None,
    )  # fmt: skip
    assert r["workers"] == 2
    assert set(r["m1_by_duration"]) == {"1s", "2s", "3s"}
    assert set(r["table1_twin_2s"]) == {"M1"} and r["models"] == ["m1"]
    assert set(r["replay_real_2s"]) == {"m1"}
    for row in r["table1_twin_2s"].values():
        assert sum(q["n"] for q in row["per_quadrant"].values()) == 12 - row["misses"]
    for name in (
        "fig4_grid_1s.png",
        "fig4_grid_2s.png",
        "fig5_quadrants.png",
        "fig6_joints.png",
        "fig7_models.png",
        "results.json",
    ):
        assert (tmp_path / "paper" / name).stat().st_size > 0, name
    assert not (tmp_path / "paper" / "fig8_m3_contour.png").exists()  # M3 was not asked for
    paper._worker_setup(None)
    alone = paper._collect(tmp_path / "alone", 2.0, None, 0, False, paper.PAPER_SIZES | PAPER_SMALL)
    worker = CalibrationDataset.load(tmp_path / "paper" / "m1-2s" / "dataset.parquet")
    assert len(worker) == len(alone.dataset) > 0
    np.testing.assert_array_equal(worker.c_r, alone.dataset.c_r)
    np.testing.assert_array_equal(worker.j_r, alone.dataset.j_r)


def test_paper_experiment_refuses_unknown_sizes_and_no_workers(tmp_path):
    from jaxcal.errors import InvalidValueError
    from jaxcal.experiments import paper

    with pytest.raises(InvalidValueError, match="unknown sizes.*valid"):
        paper.run(tmp_path / "x", workers=1, sizes={"grid": (2, 2)})
    with pytest.raises(InvalidValueError, match="workers must be at least 1"):
        paper.run(tmp_path / "x", workers=0)
    with pytest.raises(InvalidValueError, match=r"unknown models \['m5'\]; valid choices"):
        paper.run(tmp_path / "x", workers=1, models=("m1", "m5"))
