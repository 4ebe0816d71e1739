"""The fault benchmark's process and disk rows, and its reference runs (see
:mod:`jaxcal.bench.faults`)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from jaxcal import fileio
from jaxcal.bench import _fault_rigs as R
from jaxcal.calib import journal as J
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.fileio import WriteError
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models import io as model_io
from jaxcal.models.m1 import M1
from jaxcal.runs.collect import calibrate
from jaxcal.runs.folder import RunFolder

BOUND_S = 900.0  # a trial past this is a hang [s] (a bus trial takes about 2 min)
#: ``jaxcal calibrate`` for :data:`~jaxcal.bench._fault_rigs.SMALL` on the twin
CLI = [
    sys.executable,
    "-m",
    "jaxcal.cli",
    "calibrate",
    "--backend",
    "twin",
    "--grid",
    "2",
    "3",
    "--lines",
    "3",
    "0",
    "0",
    "0",
    "0",
    "0",
    "0",
    "--random-per-quadrant",
    "1",
]

_twin: dict = {}


def reference(rig: str, arm: R.FaultArm):
    """The fault-free run's dataset of ``arm`` on ``rig`` (``twin``, ``evdev`` or ``bus``)."""
    with R.scratch(f"ref-{rig}") as tmp:
        out = Path(tmp) / "run"
        kw = {"target_map": M1.from_calibration, "record": False}
        spec = arm.spec()
        if rig == "twin":
            res = calibrate(out, spec, R.SMALL, **kw)
            _twin["records"] = len(J.read_journal(RunFolder(out).journal)[0])
            return res.dataset
        if rig == "evdev":
            return calibrate(out, spec, R.SMALL, open_with=R.evdev_rig(tmp, arm), **kw).dataset
        with R.BusRig(arm) as bus:
            return calibrate(out, spec, R.SMALL, open_with=bus.open_with, **kw).dataset


def _touch_records(out: Path) -> int:
    return sum(r.get("kind") == "touch" for r in J.read_journal(RunFolder(out).journal)[0])


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def kill_trial(ref, rng, arm: R.FaultArm) -> dict:
    """SIGKILL after a random number of journal records (0: a random moment of the start)."""
    with R.scratch("kill") as tmp:
        out = Path(tmp) / "run"
        args = CLI + arm.cli() + ["--out", str(out)]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        at = int(rng.integers(0, _twin["records"]))
        log = open(Path(tmp) / "stderr.txt", "wb")
        with log, subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=log) as p:
            if at == 0:
                time.sleep(float(rng.uniform(0.0, 3.0)))
            while at and p.poll() is None and _lines(RunFolder(out).journal) < at:
                time.sleep(0.002)
            finished = p.poll() is not None
            p.send_signal(signal.SIGKILL)
            p.wait()
        before = _touch_records(out) if out.exists() else 0
        done = subprocess.run(
            args + ["--resume"] if RunFolder(out).run_file.exists() else args,
            env=env,
            capture_output=True,
            text=True,
            timeout=BOUND_S,
        )
        if done.returncode != 0:
            return {"survived": False, "lost": len(ref), "note": done.stderr[-300:]}
        ds = CalibrationDataset.load(RunFolder(out).dataset)
        s = R.score(ds, ref)
        repeated = _touch_records(out) - len(ref)
        return {
            "survived": s["identical"] and repeated == 0,
            "lost": s["lost"] + abs(repeated),
            "note": f"killed at record {at} ({before} touches journaled)"
            + (" after it had finished" if finished else ""),
        }


class _Killed(BaseException):
    """The process dying: nothing catches it."""


@contextlib.contextmanager
def _journal_fault(after_touches: int, fault: str):
    """Journal.append meets ``fault`` after ``after_touches`` touch records: ``torn`` writes
    half of the next touch record and dies; ``full`` points the file at ``/dev/full``."""
    real, seen = J.Journal.append, {"n": 0}

    def append(self, record, durable=False):
        if record.get("kind") == "touch":
            if seen["n"] == after_touches:
                if fault == "torn":
                    self._f.write(json.dumps(record)[:40])
                    self._f.flush()
                    raise _Killed
                self._f.close()
                self._f = open("/dev/full", "a", encoding="utf-8")  # the kernel's ENOSPC
            seen["n"] += 1
        return real(self, record, durable)

    J.Journal.append = append
    try:
        yield
    finally:
        J.Journal.append = real


def journal_trial(fault: str, k: int, ref, arm: R.FaultArm) -> dict:
    with R.scratch(f"journal-{fault}") as tmp:
        out = Path(tmp) / "run"
        note = ""
        try:
            with _journal_fault(k, fault):
                calibrate(out, arm.spec(), R.SMALL, target_map=M1.from_calibration, record=False)
            return {"survived": False, "lost": 0, "note": "the fault did not fire"}
        except _Killed:
            note = "killed mid-line"
        except J.JournalError as exc:
            note = str(exc)[:120]
            if "disk is full" not in str(exc):
                return {"survived": False, "lost": 0, "note": note}
        res = calibrate(out, resume=True, target_map=M1.from_calibration, record=False)
        s = R.score(res.dataset, ref)
        repeated = _touch_records(out) - len(ref)
        ok = s["identical"] and repeated == 0
        return {"survived": ok, "lost": s["lost"] + abs(repeated), "note": note}


def model_trial(k: int) -> dict:
    """A model file rewritten onto a full disk keeps the model it held, and no stray file."""
    with R.scratch("model") as tmp:
        px = np.array([[100.0, 100.0], [1800.0, 100.0], [100.0, 1000.0], [1800.0, 1000.0]])
        grid = HeightGrid(np.array([0.3, 0.4]), np.array([-0.1, 0.1]), np.full((2, 2), 0.06))
        path = model_io.save_model(Path(tmp) / "m1.eqx", M1.fit(px, px / 5000.0, grid))
        before = path.read_bytes()
        real = fileio.tempfile.mkstemp

        def full_disk(**kw):
            _, name = real(**kw)
            return os.open("/dev/full", os.O_WRONLY), name

        fileio.tempfile.mkstemp = full_disk
        try:
            model_io.save_model(path, M1.fit(px + k, px / 4000.0, grid))
            return {"survived": False, "lost": 1, "note": "no error"}
        except WriteError as exc:
            note = str(exc)[-110:]
        finally:
            fileio.tempfile.mkstemp = real
        kept = path.read_bytes() == before and model_io.load_model(path)[1]["kind"] == "m1"
        alone = sorted(p.name for p in Path(tmp).iterdir()) == ["m1.eqx"]
        return {"survived": kept and alone, "lost": int(not kept), "note": note}


def rows(ref, rng, arm: R.FaultArm) -> list:
    """(name, rig, trial(k)) of the process and disk rows of ``arm``; ``ref()`` gives the
    twin's reference."""
    return [
        ("process/kill-9", "twin", lambda k: kill_trial(ref(), rng, arm)),
        ("process/torn-line", "twin", lambda k: journal_trial("torn", k, ref(), arm)),
        ("disk/journal-full", "twin", lambda k: journal_trial("full", k, ref(), arm)),
        ("disk/model-full", "twin", model_trial),
    ]
