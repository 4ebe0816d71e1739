"""Run the calibration procedure on many random twin profiles and print a table.

    python scripts/sweep_profiles.py --seeds 1-50 --severity 2            # the whole procedure
    python scripts/sweep_profiles.py --seeds 1-50 --severity 1.5 --step1   # step 1 only (locate)
    python scripts/sweep_profiles.py --seeds 1-8 --severity 1.5 2 --workers 2 --out logs/sweep
    python scripts/sweep_profiles.py --robot wx250s --seeds 1-20 --severity 2  # another arm
    python scripts/sweep_profiles.py --seeds 1-30 --step1 --ik posture+starts  # another IK

Each profile is ``jaxcal twin profile --robot R --seed S --severity V`` (drawn around the
robot's default profile) and runs as ``jaxcal calibrate --backend twin --robot R --profile p.toml
--ik IK --out DIR`` does (without
the Rerun recording unless ``--record``), in a fresh twin. One row per profile: seed, severity,
the step-1 search's attempts (descents and skipped pixels, from the journal), passed or failed,
where it failed and the error, touches, misses and M1's mean error. Exit status 1 if any failed.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import tempfile
import time
import traceback
from pathlib import Path

from jaxcal.backends.open import BackendSpec
from jaxcal.cli.options import add_robot

STEPS = {"locate": "step 1 (locate)", "heights": "height grid", "touch": "touches"}


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def _attempts(journal: Path) -> int:
    from jaxcal.calib.journal import read_journal

    records, _ = read_journal(journal)
    return sum(r.get("kind") == "reference_attempt" for r in records)


def _where(last) -> str:
    """Where a run stopped, from the last progress report (step, done, total)."""
    if last is None:
        return STEPS["locate"]
    step, done, total = last
    if done < total:
        return STEPS.get(step, step)
    return {
        "locate": "workspace / testing area",
        "heights": "targets",
        "touch": "dataset",
    }.get(step, step)


def run_one(job: tuple) -> dict:
    """One profile: ``(seed, severity, out_dir, step1, record, robot, ik)`` -> a row of the
    table."""
    import jax

    import jaxcal  # noqa: F401  (before any JAX computation)

    jax.config.update("jax_enable_x64", True)  # as `jaxcal calibrate` runs
    from jaxcal.backends.twin import default_profile, random_profile
    from jaxcal.calib.procedure import CalibrationConfig

    seed, severity, out_dir, step1, record, robot, ik = job
    out = Path(out_dir) / f"s{severity:g}-seed{seed}"
    out.mkdir(parents=True, exist_ok=True)
    base = default_profile(robot)
    profile_path = random_profile(seed, severity, base=base).save(out / "p.toml")
    row = {"seed": seed, "severity": severity, "ok": False, "where": "", "error": ""}
    last = None

    def progress(step, done, total):
        nonlocal last
        last = (step, done, total)

    t0 = time.time()
    run = out / "run"
    try:
        if step1:
            _locate_only(profile_path, run, progress, robot, CalibrationConfig(ik=ik))
        else:
            from jaxcal.models.m1 import M1
            from jaxcal.runs.collect import calibrate

            result = calibrate(
                run,
                BackendSpec("twin", profile=str(profile_path), robot=robot),
                CalibrationConfig(ik=ik),
                target_map=M1.from_calibration,
                record=record,
                progress=progress,
            )
            summary = json.loads((run / "summary.json").read_text())
            row.update(
                touches=summary["n_touches"],
                misses=summary["misses"],
                height_misses=result.height_misses,
                m1_mm=summary["m1_error_mm"]["mean"],
            )
        row["ok"] = True
    except Exception as exc:  # noqa: BLE001 - the table reports every failure
        row["where"] = _where(last)
        row["error"] = f"{type(exc).__name__}: {exc}"
        (out / "error.txt").write_text(traceback.format_exc())
    row["attempts"] = _attempts(run / "journal.jsonl")
    row["wall_s"] = time.time() - t0
    return row


def _locate_only(profile_path: Path, run: Path, progress, robot: str, cfg) -> None:
    """Step 1 as the procedure runs it with the settings ``cfg``, on a fresh twin of ``robot``,
    journaled into ``run``."""
    from jaxcal.backends.twin import make_twin
    from jaxcal.calib.journal import Journal, JournaledIO
    from jaxcal.calib.procedure import Calibration
    from jaxcal.robot.description import load_robot
    from jaxcal.robot.nominal_scene import nominal_screen_frame
    from jaxcal.runs.folder import RunFolder

    run.mkdir(parents=True, exist_ok=True)
    desc = load_robot(robot)
    arm, screen = make_twin(profile_path, robot=desc)
    journal = Journal(RunFolder(run).journal)
    try:
        io = JournaledIO(arm, screen, journal, reenact=True)
        cal = Calibration(
            io,
            desc.model(),
            cfg,
            {},
            nominal_screen_frame(desc),
            progress=progress,
        )
        cal.locate()
    finally:
        journal.close()


def _fmt(row: dict) -> str:
    result = "passed" if row["ok"] else "FAILED"
    extra = ""
    if row["ok"] and "touches" in row:
        m1 = "-" if row["m1_mm"] is None else f"{row['m1_mm']:.1f}"
        extra = f"{row['touches']:>5} {row['misses']:>5} {row['height_misses']:>5} {m1:>6}"
    elif not row["ok"]:
        extra = f"{row['where']}: {row['error'][:300]}"
    return (
        f"{row['seed']:>4} {row['severity']:>4g} {row['attempts']:>8} {result:>7} "
        f"{row['wall_s']:>6.0f}  {extra}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_robot(ap)
    ap.add_argument("--seeds", default="1-8", help="e.g. 1-50 or 1,3,5-8")
    ap.add_argument("--severity", type=float, nargs="+", default=[2.0])
    ap.add_argument("--step1", action="store_true", help="step 1 (locate) only")
    ap.add_argument("--ik", default="posture", help="the procedure's IK (as jaxcal calibrate --ik)")
    ap.add_argument("--record", action="store_true", help="write the Rerun recordings too")
    ap.add_argument("--workers", type=int, default=1, help="processes (spawned)")
    ap.add_argument("--out", default=None, help="run folders here (default: a temp folder)")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="sweep-"))
    jobs = [
        (s, v, str(out), args.step1, args.record, args.robot or "nico-right", args.ik)
        for v in args.severity
        for s in _seeds(args.seeds)
    ]
    what = ("step 1 only" if args.step1 else "whole procedure") + f", the {args.ik} IK"
    robot = args.robot or "nico-right"
    print(f"{len(jobs)} profiles of {robot}, {what}, run folders in {out}", flush=True)
    head = "seed  sev attempts  result wall_s"
    print(head + ("" if args.step1 else "  touch  miss hmiss  m1_mm"), flush=True)
    rows = []
    if args.workers > 1:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(args.workers) as pool:
            for row in pool.imap(run_one, jobs):
                rows.append(row)
                print(_fmt(row), flush=True)
    else:
        for job in jobs:
            rows.append(run_one(job))
            print(_fmt(rows[-1]), flush=True)
    failed = [r for r in rows if not r["ok"]]
    for v in args.severity:
        mine = [r for r in rows if r["severity"] == v]
        bad = [r["seed"] for r in mine if not r["ok"]]
        print(f"severity {v:g}: {len(mine) - len(bad)}/{len(mine)} passed; failed seeds: {bad}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
