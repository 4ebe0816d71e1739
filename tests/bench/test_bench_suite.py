"""The benchmark suite (``python -m jaxcal.bench`` with no name) and BENCHMARKS.md's generated
tables (``python -m jaxcal.bench.report``)."""

import json
import subprocess
import sys

import pytest

from jaxcal.bench import report
from jaxcal.bench.headlines import headline
from jaxcal.bench.suite import SUITE
from jaxcal.errors import InvalidValueError


@pytest.mark.slow
def test_the_suite_runs_benchmarks_into_one_json_file_each_and_a_summary(tmp_path):
    """The kinematics benchmark's smoke form through the suite: its record, its log, the
    summary file and the table with its headline figures."""
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal.bench", "--quick", "--only", "kinematics",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    record = json.loads((tmp_path / "kinematics.json").read_text())
    assert record["benchmark"] == "kinematics" and record["ik"]["n_targets"] == 200
    assert record["ik"]["limit_violations"] == 0.0  # a correctness figure, not a timing
    assert record["ik"]["reported_vs_recomputed_max_mm"] < 1e-3
    assert record["posture"]["spacing_mm"] == 20.0 and record["posture"]["pairs"] > 100
    assert record["posture_jump_share"] == record["posture"]["jump_share"]
    for method in ("chain", "mjx"):
        assert record["fk"][method]["fk_batch1_us_per_config"] > 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["quick"] is True
    assert [(r["benchmark"], r["status"]) for r in summary["results"]] == [("kinematics", "ok")]
    assert (tmp_path / "kinematics.log").stat().st_size > 0
    label, _ = headline(record)[0]
    assert "kinematics" in proc.stdout and label in proc.stdout


def test_the_suite_refuses_unknown_names():
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal.bench", "--only", "kinematics,nope"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode != 0
    assert "unknown benchmark(s) ['nope']" in proc.stderr and "fleet" in proc.stderr
    from jaxcal.bench.__main__ import BENCHMARKS

    assert set(SUITE) == set(BENCHMARKS)  # the suite runs every registered benchmark


def test_benchmarks_md_matches_its_records():
    """Every generated block of BENCHMARKS.md is what its committed record gives."""
    text = report.DOCUMENT.read_text()
    names = [m.group(2) for m in report._BLOCK.finditer(text)]
    assert names, "BENCHMARKS.md has no generated block"
    assert report.stale_blocks(text) == []
    assert report.main(["--check"]) == 0


def test_a_stale_block_is_found_and_rewritten(tmp_path):
    records = tmp_path / "records"
    records.mkdir()
    record = {
        "benchmark": "unknown-one",
        "machine": {"cpu": "Test CPU", "jax_devices": ["cpu"]},
        "versions": {"jax": "0.0"},
    }
    (records / "x.json").write_text(json.dumps(record))
    doc = tmp_path / "B.md"
    doc.write_text("intro\n<!-- record: x -->\nold table\n<!-- /record -->\nafter\n")
    args = ["--records", str(records), "--file", str(doc)]
    assert report.main([*args, "--check"]) == 1
    assert report.main(args) == 0
    text = doc.read_text()
    assert text.startswith("intro\n<!-- record: x -->\nMeasured (`docs/benchmarks/x.json`)")
    assert "old table" not in text and text.endswith("<!-- /record -->\nafter\n")
    assert "Test CPU" in text and report.main([*args, "--check"]) == 0
    doc.write_text("<!-- record: missing -->\n<!-- /record -->\n")
    with pytest.raises(InvalidValueError, match="'missing'.*have \\['x'\\]"):
        report.stale_blocks(doc.read_text(), records)
    assert report.main(args) == 2
    assert report.main(["--file", str(tmp_path / "none.md")]) == 2
