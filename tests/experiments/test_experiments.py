"""The experiment entry points end to end (twin, small numbers of touches; replay on the real
data), and the results schema."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxcal.experiments.common import main
from jaxcal.experiments.workers import worker_setup

SCHEMA = {
    "model",
    "backend",
    "profile",
    "seed",
    "duration_s",
    "n_train",
    "n_eval",
    "mean_mm",
    "std_mm",
    "median_mm",
    "p95_mm",
    "max_mm",
    "per_quadrant",
    "misses",
    "wall_s",
}
SMOKE = Path(__file__).resolve().parents[2] / "experiments" / "smoke.toml"
CHROMIUM = "/usr/bin/chromium"
FIGURES = ("fig4_deviations.png", "fig6_joints.png", "fig7_errors.png", "fig8_contour.png")


def _check_results(r: dict, n_eval: int):
    assert SCHEMA <= set(r), SCHEMA - set(r)
    assert r["n_eval"] == n_eval
    assert set(r["per_quadrant"]) == {"Q1", "Q2", "Q3", "Q4"}
    assert sum(q["n"] for q in r["per_quadrant"].values()) == n_eval - r["misses"]
    assert 0 < r["median_mm"] <= r["p95_mm"] <= r["max_mm"]
    for q in r["per_quadrant"].values():
        assert set(q) == {"mean_mm", "std_mm", "n"}


@pytest.fixture(scope="module")
def m3_run(tmp_path_factory):
    import contextlib
    import io

    from jaxcal.cli import main as cli

    tmp = tmp_path_factory.mktemp("m3")
    profile = tmp / "p.toml"  # a generated robot and another seed, not the defaults
    assert cli(["twin", "profile", "--seed", "7", "--severity", "2", "-o", str(profile)]) == 0
    out = tmp / "m3"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        argv = ["--out", str(out), "--config", str(SMOKE), "--profile", str(profile)]
        rc = main("m3", [*argv, "--seed", "3"])
    return out, rc, text.getvalue(), profile


def test_m3_experiment_runs_end_to_end_on_the_twin(m3_run):
    from jaxcal.backends.twin import default_profile
    from jaxcal.backends.twin.profile import TwinProfile

    out, rc, text, profile = m3_run
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    _check_results(r, 12)
    assert r["seed"] == 3 and r["profile"] == TwinProfile.load(profile).id
    assert r["profile"] != default_profile().id
    from jaxcal.data.dataset import CalibrationDataset

    collected = CalibrationDataset.load(out / "collection" / "dataset.parquet")
    assert len(collected) == 6 + 6 + 8
    assert r["model"] == "m3" and r["backend"] == "twin" and r["n_train"] == collected.touched.sum()
    # 18 touches of a severity-2 profile (seed 7), experiment seed 3: measured 10.2 mm on 11 hit
    # targets (the collection's own M1: 7.5 mm); ~40 % over it for drift, an M3 twice as bad fails
    assert 0 < r["mean_mm"] < 14.0
    for f in FIGURES:
        assert (out / f).stat().st_size > 1000, f
    for f in ("m3.eqx", "collection/dataset.parquet", "evaluation/dataset.parquet"):
        assert (out / f).exists(), f
    assert not list(out.rglob("*/recording.rrd"))  # one recording for the whole run
    assert "Q1" in text and "[mm]" in text and "M3 paper, real" in text  # ours beside the paper


def test_m3_experiment_recording_shows_every_view(m3_run):
    """One recording: collection, training and evaluation, each view of its blueprint with
    data, its id the experiment's name and time, no empty entity."""
    from jaxcal.data.dataset import CalibrationDataset
    from jaxcal.recording.read import read_recording

    out = m3_run[0]
    got = read_recording(out / "recording.rrd")
    assert got["id"].startswith("m3-") and len(got["id"]) == len("m3-20261217-103000")
    found = got["entities"]
    for entity, columns in found.items():
        assert any(v for k, v in columns.items() if ":" in k), f"{entity} is empty"
    views = dict((origin, kind) for kind, origin in got["views"])
    for origin in ("/world", "/px", "/errors", "/joints", "/training_chart"):
        assert origin in views, (origin, views)
        assert any(e.startswith(origin + "/") for e in found), f"no data under {origin}"
    col = CalibrationDataset.load(out / "collection" / "dataset.parquet")
    ev = CalibrationDataset.load(out / "evaluation" / "dataset.parquet")
    for phase, ds in (("collection", col), ("evaluation", ev)):
        hit = ds.touched
        for e in (f"/px/{phase}/all/errors", f"/world/{phase}/all/errors"):
            arrows = found[e]
            assert len(arrows[next(k for k in arrows if k.endswith(":vectors"))][0]) == hit.sum()
            assert arrows[next(k for k in arrows if k.endswith(":colors"))], e  # by magnitude
        assert len(found[f"/errors/{phase}"]["Scalars:scalars"]) == hit.sum()
        assert f"/joints/{phase}/r_elbow_y" in found
    # the evaluation's touches follow the collection's on the one touch timeline
    steps = {p: found[f"/errors/{p}"]["@touch"] for p in ("collection", "evaluation")}
    assert len(steps["evaluation"]) == ev.touched.sum()
    assert max(steps["collection"]) < min(steps["evaluation"])
    curves = [e for e in found if e.startswith("/training/M3/")]
    assert {f"/training/M3/fold_{k}" for k in range(1, 6)} | {"/training/M3/all_rows"} == set(
        curves
    )
    loss = [v[0] for v in found[curves[0]]["Scalars:scalars"]]
    assert "epoch" in found[curves[0]]["timelines"] and len(loss) > 1 and loss[-1] < loss[0]
    # the final fit's curve again, static, for the view the viewer opens with
    chart = found["/training_chart/M3"]
    assert chart["timelines"] == [] and any(k.endswith(":values") for k in chart)


@pytest.mark.viewer  # apart from the suite (pytest -m viewer; CI runs it): 1.5 min of Chromium
def test_m3_recording_in_the_real_viewer_shows_every_view(m3_run, tmp_path):
    """The recording opened as a user opens it: Rerun's web viewer in a headless Chromium,
    every view of the blueprint shot on its own; none is empty on the timeline the viewer opens
    with, and the viewer logs no error (scripts/screenshot_recording.py)."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (CI installs it: apt-get install chromium)")
    pytest.importorskip("playwright", reason="playwright is not installed (the dev extra has it)")
    out = tmp_path / "shots"
    script = Path(__file__).resolve().parents[2] / "scripts" / "screenshot_recording.py"
    run = subprocess.run(
        [sys.executable, str(script), str(m3_run[0] / "recording.rrd"), "--out", str(out)]
        + ["--size", "1000x640"],  # fewer pixels for the software rasterizer
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads((out / "views.json").read_text())
    origins = {v["origin"] for v in report["views"]}
    assert {"/world", "/px", "/errors", "/joints", "/training_chart"} <= origins
    assert all(v["shows_data"] for v in report["views"] if v["timeline"] == "touch")
    assert (out / "overview.png").stat().st_size > 20_000


@pytest.mark.parametrize(
    "kind,band_mm", [("m1", (4.5, 6.5)), ("m2", (4.0, 7.0)), ("m3", (3.5, 6.0))]
)
def test_replay_on_the_real_data(tmp_path, kind, band_mm, nico_dataset_path):
    out = tmp_path / kind
    rc = main(kind, ["--replay", str(nico_dataset_path / "model1" / "2seconds"), "--out", str(out)])
    assert rc == 0
    r = json.loads((out / "results.json").read_text())
    _check_results(r, 245)
    assert band_mm[0] < r["mean_mm"] < band_mm[1]  # issue 5's orientation figures
    assert r["per_quadrant"]["Q4"]["n"] >= 30
    assert np.isfinite(r["std_mm"])


def test_settings_file_with_an_unknown_key_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("grids = [2, 3]\n")
    with pytest.raises(SystemExit, match="unknown settings \\['grids'\\]"):
        main("m3", ["--config", str(bad), "--out", str(tmp_path / "x")])


PAPER_SMALL = {
    "grid_shape": (2, 3),
    "line_counts": (3, 3, 0, 0, 0, 0, 0),
    "random_per_quadrant": 2,
    "eval_random": 8,
    "eval_edge": 4,
}


@pytest.mark.slow
def test_paper_experiment_in_worker_processes_equals_one_process(tmp_path, nico_dataset_path):
    """The paper experiment's six twin runs in two worker processes (as its command line runs
    them): every figure and table written, and the 2-s collection a worker made is the one an
    in-process run of the same task makes. (``nico_dataset_path``: its replay reads the real
    NICO rows from ../shared.)"""
    from jaxcal.data.dataset import CalibrationDataset
    from jaxcal.experiments import paper

    # M1 (the other models' rows are the same loop, each a training, an evaluation in a worker
    # and a replay; their figure, M3's error contour, is test_m3_experiment's fig8_contour)
    r = paper.run(
        tmp_path / "paper", workers=2, sizes=PAPER_SMALL, models=("m1",),
        log=lambda *a: None, record=True,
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
    # one recording: the workers' parts merged, each run a phase, one touch timeline
    from jaxcal.recording.read import read_recording

    assert not list((tmp_path / "paper").rglob("*.rrd"))[1:]  # only recording.rrd
    got = read_recording(tmp_path / "paper" / "recording.rrd")
    assert got["id"].startswith("paper-")
    found = got["entities"]
    runs = ("collection/1s", "collection/2s", "collection/3s", "evaluation/m1")
    steps = [found[f"/errors/{run}"]["@touch"] for run in runs]
    spans = sorted((min(st), max(st)) for st in steps)  # each run on its own stretch
    assert all(steps) and all(a[1] < b[0] for a, b in zip(spans, spans[1:])), spans
    assert "/px/evaluation/m1/all/errors" in found
    for entity, columns in found.items():
        assert any(v for k, v in columns.items() if ":" in k), f"{entity} is empty"
    worker_setup(None)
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
