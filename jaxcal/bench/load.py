"""``python -m jaxcal.bench load``: a long collection on the twin (default 10,000 touches, in
simulated time) -- memory, files and resume time as it grows.

Three processes, one after the other, on one run folder:

1. a fresh run that dies (SIGKILL) right after touch ``--first`` (default 1,000) is journaled;
2. ``--resume`` of it: the time the replay takes to catch up with the first touches, memory
   (resident set and its peak, ``/proc/self/status``) at touch ``--first`` and at the last
   touch, and the total; it finishes the run;
3. ``--resume`` of the finished run: the replay of the whole journal (every touch), timed at
   touch ``--first`` and at the last (the growth ratio: seconds per touch over all touches
   divided by seconds per touch over the first ones; 1 is linear).

Then the journal, the dataset and the Rerun recording are read back and counted. The touches
are random targets aimed by M1 (``duration_s`` 1, direct approach: the move onto each target
and the lift); resuming the twin re-enacts its physics, so a resume costs about what the
collection did: the replay time per journaled touch is the figure to compare.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

from jaxcal.backends.open import BackendSpec
from jaxcal.bench._common import emit
from jaxcal.calib.journal import read_journal
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.options import add_robot
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.models.m1 import M1
from jaxcal.recording.read import read_recording
from jaxcal.runs.collect import calibrate
from jaxcal.runs.folder import RunFolder

SIZES = {"grid_shape": (2, 2), "line_counts": (0, 0, 0, 0, 0, 0, 0)}


def _status() -> dict:
    """Resident set and its peak [MiB] of this process."""
    out = {}
    for line in open("/proc/self/status"):
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out["rss_mib" if key == "VmRSS" else "peak_rss_mib"] = int(value.split()[0]) / 1024
    return out


def _child(phase: str, out: Path, touches: int, first: int, robot: str | None) -> None:
    jax.config.update("jax_enable_x64", True)
    cfg = CalibrationConfig(
        duration_s=1.0, approach="direct", random_per_quadrant=touches // 4, **SIZES
    )
    t0 = time.perf_counter()
    marks: dict = {}

    def progress(step, done, total):
        if step != "touch":
            return
        if done == 1:
            marks["first_touch_s"] = time.perf_counter() - t0
        if done == first:
            marks["at_first"] = {"t_s": time.perf_counter() - t0, **_status()}
            if phase == "fresh":
                print(json.dumps(marks), flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
        if done == total:
            marks["at_last"] = {"t_s": time.perf_counter() - t0, **_status()}

    kw = {"target_map": M1.from_calibration, "record": True, "progress": progress}
    if phase == "fresh":
        calibrate(out, BackendSpec("twin", robot=robot), cfg, **kw)
    else:
        calibrate(out, resume=True, **kw)
    marks["total_s"] = time.perf_counter() - t0
    print(json.dumps(marks), flush=True)


def _run_child(phase: str, out: Path, args) -> dict:
    cmd = [sys.executable, "-m", "jaxcal.bench", "load", "--child", phase, "--out", str(out)]
    cmd += ["--touches", str(args.touches), "--first", str(args.first)]
    cmd += ["--robot", args.robot] if args.robot else []
    print(f"{phase} ...", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"{phase} printed nothing (rc {proc.returncode}): {proc.stderr[-800:]}")
    return {"rc": proc.returncode, **json.loads(lines[-1])}


def _read_back(out: Path) -> dict:
    folder = RunFolder(out)
    t0 = time.perf_counter()
    records, _ = read_journal(folder.journal)
    journal_s = time.perf_counter() - t0
    ds = CalibrationDataset.load(folder.dataset)
    found = read_recording(folder.recording)["entities"]
    rows = {
        k: len(found.get(f"/px/collection/{k}", {}).get("@touch", [])) for k in ("touch", "miss")
    }
    return {
        "journal_records": len(records),
        "journal_touch_records": sum(r.get("kind") == "touch" for r in records),
        "journal_mib": folder.journal.stat().st_size / 2**20,
        "journal_read_s": journal_s,
        "dataset_rows": len(ds),
        "recording_mib": folder.recording.stat().st_size / 2**20,
        "recording_touch_rows": rows["touch"],
        "recording_miss_rows": rows["miss"],
        "recording_rows": rows["touch"] + rows["miss"],  # one per touch: dataset_rows
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench load")
    ap.add_argument("--touches", type=int, default=10_000, help="random targets (4 | N)")
    ap.add_argument("--first", type=int, default=1_000, help="touch the first run dies after")
    ap.add_argument("--out", help="run folder (default: a temporary one)")
    ap.add_argument("--child", choices=("fresh", "resume", "again"), help=argparse.SUPPRESS)
    add_robot(ap, "the arm on the twin (default nico-right)")
    args = ap.parse_args(argv)
    if args.touches % 4 or not 0 < args.first < args.touches:
        ap.error("--touches must be a multiple of 4 and more than --first (> 0)")
    if args.child:
        _child(args.child, Path(args.out), args.touches, args.first, args.robot)
        return 0
    jax.config.update("jax_enable_x64", True)  # as the children run (the record says so)
    with tempfile.TemporaryDirectory(prefix="jaxcal-load-") as tmp:
        out = Path(args.out or tmp) / "run"
        t0 = time.perf_counter()
        fresh = _run_child("fresh", out, args)
        resumed = _run_child("resume", out, args)
        again = _run_child("again", out, args)
        files = _read_back(out)
    # replay time per journaled touch, from the first touch on (what comes before it -- the
    # screen's location, the heights, the targets' IK -- is the same in every resume), over the
    # first touches and over all of them, in the one process that replays the whole journal
    t1, tk, tn = (
        again[k] if k == "first_touch_s" else again[k]["t_s"]
        for k in ("first_touch_s", "at_first", "at_last")
    )
    slope_first = (tk - t1) / (args.first - 1)
    slope_all = (tn - t1) / (args.touches - 1)
    replay = {
        "before_first_touch_s": t1,
        f"s_per_touch_over_first_{args.first}": slope_first,
        f"s_per_touch_over_all_{args.touches}": slope_all,
        "growth_ratio": slope_all / slope_first,
        "resume_of_the_killed_run_catch_up_s": resumed["at_first"]["t_s"],
    }
    print(
        f"memory at touch {args.first}: {resumed['at_first']['rss_mib']:.0f} MiB (peak "
        f"{resumed['at_first']['peak_rss_mib']:.0f}); at touch {args.touches}: "
        f"{resumed['at_last']['rss_mib']:.0f} MiB (peak {resumed['at_last']['peak_rss_mib']:.0f})"
    )
    print(
        f"replay: {slope_first * 1e3:.1f} ms per touch over {args.first} touches, "
        f"{slope_all * 1e3:.1f} ms over {args.touches}"
    )
    emit(
        "load",
        {
            "touches": args.touches,
            "first": args.first,
            "fresh": fresh,
            "resume": resumed,
            "resume_finished": again,
            "replay": replay,
            "files": files,
            "wall_s": time.perf_counter() - t0,
            **({} if args.robot is None else {"robot": args.robot}),  # NICO's keys as they were
        },
    )
    return 0
