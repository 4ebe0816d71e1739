"""The benchmarks run and print their JSON line (figures are not asserted: timing belongs to the
benchmark output, not to tests)."""

import json
import subprocess
import sys


def test_kinematics_benchmark_quick_runs_and_reports():
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal.bench", "kinematics", "--quick"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout.strip().splitlines()[-1])
    assert record["benchmark"] == "kinematics"
    assert {"machine", "versions", "fk", "ik", "pybullet"} <= set(record)
    for method in ("chain", "mjx"):
        assert record["fk"][method]["fk_batch1_us_per_config"] > 0
    ik = record["ik"]
    assert ik["n_targets"] == 1000 and 0 <= ik["success_rate"] <= 1
    assert ik["limit_violations"] == 0.0  # a correctness figure, not a timing
    assert ik["reported_vs_recomputed_max_mm"] < 1e-3


def test_unknown_benchmark_lists_choices():
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal.bench", "nope"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and "valid choices: ['kinematics', 'twin_fidelity']" in proc.stderr
