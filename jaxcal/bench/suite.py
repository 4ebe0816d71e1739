"""``python -m jaxcal.bench`` with no name: every benchmark in turn, one JSON file each.

Each benchmark runs in its own process (``python -m jaxcal.bench NAME``, so that one's XLA
flags, memory and crashes stay its own); its output goes to ``OUT/NAME.log`` and its JSON line
to ``OUT/NAME.json``; ``OUT/summary.json`` lists every benchmark's status and wall time, and a
summary table of the headline figures (:mod:`jaxcal.bench.headlines`) ends the run. ``OUT``
defaults to ``logs/bench-<UTC time>``. To refresh the measured figures of BENCHMARKS.md, run
with ``--out docs/benchmarks`` and then ``python -m jaxcal.bench.report``.

``--quick`` runs every benchmark in its smoke form (small sizes: the same code paths, figures
that mean nothing; twin_fidelity and refine have no smaller form and run in full, the paper
experiment is left out); ``--only`` / ``--skip`` pick benchmarks by name. The full suite takes
about 50 min on a 2-core Intel Xeon and over 2 h on an AMD EPYC (the fault matrix and the load
run: 21 and 10 min on the first, 45 and 57 min on the second).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from rich.console import Console
from rich.table import Table

from jaxcal.bench.headlines import headline
from jaxcal.paths import REPO_ROOT

#: every benchmark in the order the suite runs them: (full-run arguments, smoke arguments;
#: None: no smoke form, left out of ``--quick``)
SUITE: dict[str, tuple[list[str], list[str] | None]] = {
    "kinematics": ([], ["--quick", "--skip-pybullet"]),
    "training": ([], ["--quick"]),
    "predictor": ([], ["--quick"]),
    "twin_fidelity": ([], []),
    "calibration": ([], ["--durations", "2"]),
    "refine": ([], ["--touches", "24"]),
    "relocate": ([], ["--compare", "", "--quick"]),
    "fleet": ([], "--robots 16 --physics 0 --touches 24 --held-out 8 --repeats 1".split()),
    "paper": ([], None),
    "faults": ([], ["--only", "disk/model", "--trials", "2"]),
    "load": ([], ["--touches", "200", "--first", "40"]),
    "startup": ([], ["--smoke", "--repeats", "1"]),
    "twin_move": ([], ["--goals", "2", "--repeats", "1", "--rounds", "1"]),
}


def _names(spec: str | None, what: str) -> list[str]:
    if not spec:
        return []
    names = [n.strip() for n in spec.split(",") if n.strip()]
    bad = [n for n in names if n not in SUITE]
    if bad:
        raise SystemExit(f"{what}: unknown benchmark(s) {bad}; valid choices: {list(SUITE)}")
    return names


def run_one(name: str, args: list[str], out: Path, timeout: float | None) -> dict:
    """Run one benchmark in a fresh process; its log and JSON record go under ``out``."""
    log = out / f"{name}.log"
    cmd = [sys.executable, "-m", "jaxcal.bench", name, *args]
    t0 = time.perf_counter()
    status, rc = "ok", None
    with open(log, "w") as fh:
        try:
            proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            status = f"timed out after {timeout:.0f} s"
    seconds = time.perf_counter() - t0
    record = _last_json(log)
    if status == "ok" and rc != 0:
        status = f"exit {rc}"
    if status == "ok" and record is None:
        status = "no JSON line"
    if record is not None:
        (out / f"{name}.json").write_text(json.dumps(record, indent=1) + "\n")
    return {
        "benchmark": name,
        "args": args,
        "status": status,
        "seconds": round(seconds, 1),
        "record": f"{name}.json" if record is not None else None,
    }


def _last_json(log: Path) -> dict | None:
    """The benchmark's JSON line: the last line of its output that parses as an object."""
    for line in reversed(log.read_text(errors="replace").splitlines()):
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):
            return record
    return None


def summary_table(results: list[dict], out: Path) -> Table:
    """One row per benchmark: status, wall time and its headline figures."""
    table = Table(title=f"jaxcal benchmarks ({out})")
    for col in ("benchmark", "status", "wall", "headline figures"):
        table.add_column(col)
    for r in results:
        rows = []
        if r["record"]:
            rows = headline(json.loads((out / r["record"]).read_text()))
        figures = "\n".join(f"{label}: {value}" for label, value in rows)
        table.add_row(r["benchmark"], r["status"], f"{r['seconds']:.0f} s", figures)
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m jaxcal.bench",
        description="Run every benchmark (or NAME alone: python -m jaxcal.bench NAME --help).",
    )
    ap.add_argument("--out", help="folder for the JSON files (default logs/bench-<UTC time>)")
    ap.add_argument("--only", help=f"comma-separated benchmarks, of {list(SUITE)}")
    ap.add_argument("--skip", help="comma-separated benchmarks to leave out")
    ap.add_argument("--quick", action="store_true", help="smoke forms (figures mean nothing)")
    ap.add_argument("--timeout", type=float, help="seconds each benchmark may run")
    args = ap.parse_args(argv)
    only, skip = _names(args.only, "--only"), _names(args.skip, "--skip")
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else REPO_ROOT / "logs" / f"bench-{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    console = Console()
    names = [n for n in (only or SUITE) if n not in skip]
    results = []
    for i, name in enumerate(names, 1):
        full, quick = SUITE[name]
        if args.quick and quick is None:
            results.append(
                {
                    "benchmark": name,
                    "args": None,
                    "status": "skipped: no smoke form",
                    "seconds": 0.0,
                    "record": None,
                }
            )
            continue
        bench_args = quick if args.quick else full
        console.print(f"[{i}/{len(names)}] {name} {' '.join(bench_args)}", highlight=False)
        r = run_one(name, bench_args, out, args.timeout)
        console.print(f"    {r['status']} in {r['seconds']:.0f} s", highlight=False)
        results.append(r)
        (out / "summary.json").write_text(
            json.dumps({"quick": args.quick, "results": results}, indent=1) + "\n"
        )
    console.print(summary_table(results, out))
    failed = [
        r["benchmark"]
        for r in results
        if r["status"] != "ok" and not r["status"].startswith("skipped")
    ]
    if failed:
        console.print(f"failed: {', '.join(failed)} (their logs are in {out})", highlight=False)
    return 1 if failed else 0
