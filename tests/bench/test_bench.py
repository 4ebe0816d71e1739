"""The benchmarks run and print their JSON line. Timings are not bounded (they belong to the
benchmark output, not to tests); what the figures are is checked: counts and sizes against the
inputs, units, the relations between figures of one record."""

import json
import subprocess
import sys

import numpy as np
import pytest


def test_unknown_benchmark_lists_choices(capsys):
    """In this process (``python -m jaxcal.bench`` itself runs in the tests around this one)."""
    from jaxcal.bench.__main__ import BENCHMARKS, main

    assert main(["nope"]) == 2
    err = capsys.readouterr().err
    assert f"unknown benchmark 'nope'; valid choices: {sorted(BENCHMARKS)}" in err
    every = {"calibration", "kinematics", "paper", "predictor", "refine", "training", "faults"}
    assert every | {"twin_fidelity"} <= set(BENCHMARKS)


def _run(*args):
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal.bench", *args], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_training_benchmark_times_scan_and_loop_in_one_run(nico_dataset_path):
    from jaxcal.data.dataset import from_nico
    from jaxcal.models.train import TrainConfig, fold_of

    record = _run("training", "--quick")
    ds = from_nico()  # the rows the benchmark trains on
    assert record["rows"] == len(ds) and record["quick"] is True
    assert record["config"] == TrainConfig(epochs=2).__dict__  # --quick: 2 epochs
    folds = fold_of(len(ds), 5, 0)
    for kind in ("m2", "m3"):
        r = record[kind]
        times = ("scan_vmap_first_call_s", "scan_vmap_cv_s", "python_loop_cv_s")
        assert all(np.isfinite(r[k]) and r[k] > 0 for k in (*times, "python_loop_first_fold_s"))
        # the speed-up is the two timings of this one run
        np.testing.assert_allclose(r["speedup"], r["python_loop_cv_s"] / r["scan_vmap_cv_s"])
        # the held-out error is in mm and of 2-epoch networks, near their initial output: the
        # error of predicting each fold's training mean, 110 mm on these rows, is the scale
        # (measured 103 mm for M2, 88 mm for M3); a figure in m or cm, or twice that, fails
        Y = ds.c_s[:, :2] if kind == "m2" else ds.c_s
        held = [np.linalg.norm(Y[folds == f] - Y[folds != f].mean(0), axis=1) for f in range(5)]
        mean_mm = np.concatenate(held).mean() * 1e3
        assert 0.5 * mean_mm < r["cv_heldout_err_mm"] < 1.2 * mean_mm, (kind, r, mean_mm)


def test_predictor_benchmark_reports_latencies(nico_dataset_path):
    from scipy.spatial import Delaunay

    from jaxcal.runs.training import training_data

    record = _run("predictor", "--quick")
    keys = ("jit_one_us", "jit_batch1000_us", "eager_one_us", "checked_one_us", "checked_batch_us")
    for kind in ("m1", "m2", "m3"):
        r = record[kind]
        assert set(r) == {*keys, "checked_batch_n"}, kind
        assert all(np.isfinite(r[k]) and r[k] > 0 for k in keys), (kind, r)
    # the checked batch: the benchmark's 1,000 random pixels that lie in the calibrated area,
    # counted here from the training touches' convex hull (measured 624)
    data = training_data(nico_dataset_path / "model1" / "2seconds")
    batch = np.random.default_rng(0).uniform([100, 100], [1800, 1000], (1000, 2))
    batch = batch.astype(np.float32)  # as the benchmark draws it
    inside = int((Delaunay(data.px).find_simplex(batch) >= 0).sum())
    assert 100 < inside < 1000
    assert [record[k]["checked_batch_n"] for k in ("m1", "m2", "m3")] == [inside] * 3


def test_twin_fidelity_relocates_a_session_by_a_proper_rotation():
    """The per-session re-location recovers a known in-plane rotation + shift exactly, and never
    mirrors (a mirror image of the touches would fit better than any rotation)."""
    from jaxcal.bench.twin_fidelity import _rigid_2d

    rng = np.random.default_rng(1)
    a = rng.normal(size=(20, 2))
    th = 0.3
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = a @ rot.T + [1.0, 2.0]
    np.testing.assert_allclose(_rigid_2d(a, b), b, atol=1e-12)
    mirrored = a * [1.0, -1.0]
    moved = _rigid_2d(a, mirrored)
    c = moved - moved.mean(0)
    a0 = a - a.mean(0)
    # a proper rotation keeps the signed area (orientation) of the point set
    cross = a0[:, 0] * np.roll(a0[:, 1], 1) - a0[:, 1] * np.roll(a0[:, 0], 1)
    cross_moved = c[:, 0] * np.roll(c[:, 1], 1) - c[:, 1] * np.roll(c[:, 0], 1)
    np.testing.assert_allclose(cross.sum(), cross_moved.sum(), rtol=1e-9)


def test_paper_style_m1_of_an_arm_that_goes_where_commanded_is_exact():
    """Rows whose arm reached its commanded targets exactly (IK on a flat screen at z = 6 cm) and
    whose touches are an affine image of those targets: the rebuilt M1 maps every touch back onto
    its target (0 mm); targets moved by (3, 4) mm after the fact are 5 mm off."""
    from jaxcal.bench.twin_fidelity import _ik, _paper_m1_mm

    rng = np.random.default_rng(0)
    xy = np.c_[rng.uniform(0.30, 0.42, 30), rng.uniform(-0.15, 0.05, 30)]
    q = _ik(np.c_[xy, np.full(len(xy), 0.06)])
    A = np.array([[-2.0, -3900.0], [-3950.0, 30.0]])  # px per m: rotated, scaled, skewed a bit
    px = (xy - [0.4, 0.0]) @ A.T + [960.0, 540.0]
    assert _paper_m1_mm(px, q, xy) < 0.01
    assert abs(_paper_m1_mm(px, q, xy + [0.003, 0.004]) - 5.0) < 0.01


def test_fault_matrix_reports_its_rows():
    """Two fast rows of ``python -m jaxcal.bench faults`` (a model file onto a full disk; the
    bus and touch rows each run whole calibrations, minutes: run by hand, BENCHMARKS.md)."""
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal.bench", "faults", "--only", "disk/model", "--trials", "2"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    record = json.loads(proc.stdout.strip().splitlines()[-1])
    assert record["benchmark"] == "faults" and record["all_survived"]
    (row,) = record["rows"]
    assert row["row"] == "disk/model-full" and row["trials"] == row["survived"] == 2
    assert "No space left on device" in row["notes"][0] and "keeps what it held" in row["notes"][0]
    assert "disk/model-full" in proc.stdout and "survived" in proc.stdout


def test_a_fault_row_counts_lost_data_failures_and_hangs():
    import time

    from jaxcal.bench.faults import run_row

    rng = np.random.default_rng(0)
    ok = run_row("ok", lambda k: {"survived": True, "lost": 0}, 2, 5.0, rng)
    assert (ok["trials"], ok["survived"], ok["lost"], ok["hangs"]) == (2, 2, 0, 0)
    lost = run_row("lost", lambda k: {"survived": True, "lost": 1}, 2, 5.0, rng)
    assert (lost["survived"], lost["lost"]) == (0, 2)

    def broken(k):
        raise RuntimeError("no")

    assert run_row("broken", broken, 1, 5.0, rng)["survived"] == 0
    hung = run_row("hung", lambda k: time.sleep(30), 1, 0.5, rng)
    assert (hung["survived"], hung["hangs"]) == (0, 1)
