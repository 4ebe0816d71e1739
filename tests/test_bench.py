"""The benchmarks run and print their JSON line (figures are not asserted: timing belongs to the
benchmark output, not to tests)."""

import json
import subprocess
import sys

import numpy as np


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


def test_training_benchmark_times_scan_and_loop_in_one_run(nico_dataset_path):
    record = _run("training", "--quick")
    for kind in ("m2", "m3"):
        r = record[kind]
        assert r["scan_vmap_cv_s"] > 0 and r["python_loop_cv_s"] > 0
        assert np.isfinite(r["cv_heldout_err_mm"])  # 2 epochs: a smoke run, not a fit


def test_predictor_benchmark_reports_latencies(nico_dataset_path):
    record = _run("predictor", "--quick")
    assert {"m1", "m2", "m3"} <= set(record)
    assert all(record[k]["jit_batch1000_us"] > 0 for k in ("m1", "m2", "m3"))
    assert all(record[k]["checked_batch_n"] > 100 for k in ("m1", "m2", "m3"))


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
