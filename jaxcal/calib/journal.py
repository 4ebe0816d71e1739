"""The append-only journal of a calibration run, and the I/O layer that makes resuming exact.

Every exchange with the hardware (read joints, move, wait for a touch, flush, torque) and every
touch record is appended to ``journal.jsonl`` as one JSON line, flushed at once (touch records
are also fsync'ed). A run killed at any moment leaves a journal whose complete lines are valid;
a torn last line is dropped when the run resumes.

Resuming re-runs the procedure from the start with the journal's I/O answers in place of the
hardware's, so the procedure reaches exactly the state it had (the same targets, models and
records) and then continues live: no touch is lost or repeated. The arm is not commanded while
the journal is replayed (it is wherever it was left; the next live move starts from there) --
except on a backend that restarts from scratch, the twin, which is *re-enacted*: every logged
command is sent to it again and its answers are checked against the journal, so the twin is in
the state it had when the run was killed.

A hardware failure (a servo that stops answering, an error bit, an unplugged screen) ends the
run: the failed call is journaled as a ``fault`` record outside the sequence, and a resumed run
makes that call again live, so the run goes on once the cause is fixed.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from jaxcal.backends.base import Arm, Touch, Touchscreen
from jaxcal.errors import HardwareError, JaxcalError
from jaxcal.fileio import describe


class JournalError(JaxcalError):
    """A journal cannot be used to resume this run (another configuration, a backend that does
    not reproduce it, a corrupt line before the end)."""


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"not JSON-serialisable: {type(x)}")


def read_journal(path: Path) -> tuple[list[dict], int]:
    """The journal's complete records and the byte length they cover (a torn tail is not)."""
    records, good = [], 0
    if not path.exists():
        return records, 0
    data = path.read_bytes()
    pos = 0
    while pos < len(data):
        end = data.find(b"\n", pos)
        if end < 0:
            break  # torn last line: the process died while writing it
        try:
            records.append(json.loads(data[pos:end]))
        except json.JSONDecodeError:
            if data.find(b"\n", end + 1) >= 0:
                raise JournalError(f"{path}: corrupt line at byte {pos} before the end") from None
            break
        pos = good = end + 1
    return records, good


class Journal:
    """Append-only JSON-lines file. ``Journal(path)`` opens (creating or continuing) it."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.records, good = read_journal(self.path)
        if self.path.exists() and self.path.stat().st_size != good:
            with open(self.path, "r+b") as f:  # drop the torn tail before appending
                f.truncate(good)
        self._f = open(self.path, "a", encoding="utf-8")

    def append(self, record: dict, durable: bool = False) -> None:
        line = json.dumps(record, default=_jsonable, allow_nan=False) + "\n"
        try:
            self._f.write(line)
            self._f.flush()
            if durable:
                os.fsync(self._f.fileno())
        except OSError as exc:
            # what the line got onto the disk is a torn tail, which a resume drops; every
            # record before it is whole
            raise JournalError(
                f"cannot append to the journal {self.path}: {describe(exc)}. The records "
                "before are kept; make room, then resume the run (--resume)"
            ) from exc

    def close(self) -> None:
        try:
            self._f.close()
        except OSError:  # what a failed append left buffered: a torn tail, dropped on resume
            pass

    def of_kind(self, kind: str) -> list[dict]:
        return [r for r in self.records if r.get("kind") == kind]


class JournaledIO:
    """The procedure's only path to the hardware: each call is logged, or answered from the
    journal while a resumed run catches up (see the module docstring)."""

    def __init__(self, arm: Arm, screen: Touchscreen, journal: Journal, reenact: bool):
        self.arm, self.screen, self.journal, self.reenact = arm, screen, journal, reenact
        # every record after the run's header is in the sequence: I/O and results alike
        self._backlog = [r for r in journal.records if r.get("kind") not in ("start", "fault")]
        self._seq = 0

    @property
    def replaying(self) -> bool:
        return self._seq < len(self._backlog)

    def _call(self, op: str, args: dict, live):
        seq = self._seq
        self._seq += 1
        if seq < len(self._backlog):
            logged = self._backlog[seq]
            if (
                logged.get("kind") != "io"
                or logged["op"] != op
                or logged["args"] != json.loads(json.dumps(args, default=_jsonable))
            ):
                raise JournalError(
                    f"journal record #{seq} was {logged.get('op', logged.get('kind'))}"
                    f"({logged.get('args')}), the resumed run asks "
                    f"for {op}({args}): the run's configuration or code changed"
                )
            if self.reenact:
                try:
                    again, error = live(), None
                except HardwareError as exc:
                    again, error = None, str(exc)
                same = error == logged.get("error") and (
                    error is not None
                    or json.loads(json.dumps(again, default=_jsonable)) == logged["result"]
                )
                if not same:
                    raise JournalError(
                        f"re-enacting journal I/O #{seq} {op}: the backend answered "
                        f"{again if error is None else error}, the journal says "
                        f"{logged.get('error') or logged['result']} (another profile or seed?)"
                    )
            if logged.get("error") is not None:  # a journal written before faults ended runs
                raise HardwareError(logged["error"])
            return logged["result"]
        try:
            result = live()
        except HardwareError as exc:
            # the run ends here. The failure is journaled for the record, outside the sequence:
            # a resumed run makes this call again, live (the fault may have been cleared)
            self._seq = seq
            self.journal.append(
                {"kind": "fault", "seq": seq, "op": op, "args": args, "error": str(exc)},
                durable=True,
            )
            raise
        self.journal.append({"kind": "io", "seq": seq, "op": op, "args": args, "result": result})
        return json.loads(json.dumps(result, default=_jsonable))

    def read_joints(self) -> np.ndarray:
        return np.asarray(self._call("read", {}, lambda: self.arm.read_joints().tolist()), float)

    def move_to(self, q: np.ndarray, duration: float) -> None:
        q = np.asarray(q, float)
        self._call(
            "move",
            {"q": q.tolist(), "duration": float(duration)},
            lambda: self.arm.move_to(q, duration),
        )

    def wait_touch(self, timeout: float) -> Touch | None:
        def live():
            t = self.screen.wait_touch(timeout)
            return None if t is None else [t.px, t.py, t.t]

        r = self._call("wait", {"timeout": float(timeout)}, live)
        return None if r is None else Touch(*r)

    def flush(self) -> None:
        self._call("flush", {}, self.screen.flush)

    def events_lost(self) -> int:
        """Presses the screen may have lost since the last flush (see
        :meth:`Touchscreen.events_lost`)."""
        return int(self._call("lost", {}, lambda: int(self.screen.events_lost())))

    def set_torque(self, on: bool) -> None:
        self._call("torque", {"on": bool(on)}, lambda: self.arm.set_torque(on))

    def confirm(self, prompt: str, ask) -> None:
        """Ask the user (``ask(prompt)``, e.g. to place the finger); not asked again on resume."""
        self._call("confirm", {"prompt": prompt}, lambda: ask(prompt))

    @contextlib.contextmanager
    def teach(self):
        """The arm's teach mode (torque off) while a live run needs it; a resumed run catching
        up neither switches torque nor asks (the journal has what the user did)."""
        self.set_torque(False)
        try:
            yield
        finally:
            self.set_torque(True)

    def log(self, kind: str, durable: bool = False, **fields: Any) -> None:
        """A non-I/O record (a step's result, a touch): written once; while a resumed run
        catches up it is checked against the journal's, not written again."""
        seq = self._seq
        self._seq += 1
        if seq < len(self._backlog):
            if self._backlog[seq].get("kind") != kind:
                raise JournalError(
                    f"journal record #{seq} is a {self._backlog[seq].get('kind')!r}, the resumed "
                    f"run writes a {kind!r}: the run's configuration or code changed"
                )
            return
        self.journal.append({"kind": kind, "seq": seq, **fields}, durable=durable)


#: what to do when a metadata field differs on resume
_META_FIX = {
    "float64": "enable float64 as the run did: jax.config.update('jax_enable_x64', True) "
    "before calibrate (jaxcal calibrate always does)",
    "software_version": "resume with the jaxcal version that started the run",
    "mjcf_sha256": "resume with the robot model that started the run",
    "robot_name": "resume with the robot that started the run",
    "robot_sha256": "resume with the robot description (and model files) that started the run",
    "robot_ref": "resume with --robot naming the robot that started the run",
}


def check_same_meta(path, saved: dict, now: dict) -> None:
    """Raise :class:`JournalError` naming every metadata field in which this process (``now``)
    differs from the run's journal ``path`` (``saved``), and how to match it."""
    fields = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k))
    if not fields:
        return
    diffs = "; ".join(f"{k}: {saved.get(k)!r} in the run, {now.get(k)!r} now" for k in fields)
    fixes = " ".join(_META_FIX[k] + "." for k in fields if k in _META_FIX)
    raise JournalError(f"{path} was written with other settings: {diffs}. {fixes}".rstrip())
