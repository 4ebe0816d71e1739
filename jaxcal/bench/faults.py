"""``python -m jaxcal.bench faults [--robot NAME|PATH]``: the fault matrix of an arm (default
``nico-right``: its twin, served on its servo table's bus). Each row injects one fault into a
small calibration (:data:`jaxcal.bench._fault_rigs.SMALL`, 13 touches) at a random touch, and counts
per row: ``trials``; ``survived`` (the run finished, at once or after one ``--resume`` where
the fault ended it, with the policy's torque and a closed port after a hardware error, nothing
lost, and no touch changed unless the fault changed the arm's timeline); ``lost`` (records of
the fault-free reference run missing or repeated, touches no longer touches, matched by record
identity; see :func:`~jaxcal.bench._fault_rigs.score`); ``changed`` (touches that are there but
landed beyond the twin's noise, :data:`~jaxcal.bench._fault_rigs.SAME_TOUCH_PX`, from the
reference's: after a press made again or a resumed run the twin's gear play and servo band let
the arm meet the glass elsewhere, mm away, which is not a fault of the software; without such a
change of timeline a changed touch fails the trial: a ghost or another press recorded for it);
``hangs`` (a trial that ran past its bound).

Rows:

- ``bus/*`` on the twin served as hardware (real ``dynamixel_sdk``, virtual bus): replies lost
  (timeouts) or corrupted and instructions corrupted (two packets each: retried); a servo that
  stops answering; overload, overheating, input-voltage and (Protocol 1.0) angle-limit error
  bits; on an arm with shadow servos (``--robot wx250s``), a shadow that slips 60 ticks off its
  primary. The last five end the run; the fault is cleared and the run resumed.
- ``touch/*`` on the in-process twin read through evdev: ghost, double touch, lost touch-up,
  ``SYN_DROPPED``, a miss (the panel reports nothing: recorded as a miss, as the paper does;
  ``lost`` counts every other touch), unplugged and plugged in again.
- ``process/kill-9``: ``jaxcal calibrate`` killed with SIGKILL after a random number of
  journal records (any phase, a journal write included), then ``--resume``; the dataset must
  equal the uninterrupted run's. ``process/torn-line``: killed while writing a touch record.
- ``disk/journal-full``: the journal's next write meets a full disk (``/dev/full``: the
  kernel's ENOSPC); then resumed. ``disk/model-full``: a model file written to a full disk.

The last line of stdout is the JSON record.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxcal.bench import _fault_process as P
from jaxcal.bench import _fault_rigs as R
from jaxcal.bench._common import emit
from jaxcal.cli.options import add_robot
from jaxcal.errors import HardwareError
from jaxcal.models.m1 import M1
from jaxcal.runs.collect import calibrate

#: the bus faults; ``silent`` and ``limit`` stand for the arm's servos that take them
#: (:class:`~jaxcal.bench._fault_rigs.FaultArm`: NICO's ids 3 and 21)
BUS_FAULTS = {
    "reply-lost": {"drop": 2},
    "reply-corrupt": {"corrupt": 2},
    "instruction-corrupt": {"reject": 2},
    "servo-silent": {"drop": 10**9, "ids": "silent"},
    "overload": {"bits": 32},
    "overheating": {"bits": 4},
    "input-voltage": {"bits": 1},
    "angle-limit": {"limit": "limit"},
}
#: Protocol 1.0's rows: the angle-limit fault shuts a servo's own position limits around it,
#: which P2.0 keeps in EEPROM that a servo refuses to write while its torque is on (its bus
#: model then just clamps a goal, with no error bit to test)
P1_ONLY = ("angle-limit",)
#: an arm with shadow servos: its first shadow slips 60 ticks off its primary (a loose horn)
SHADOW_FAULT = "shadow-slip"
SHADOW_SLIP_TICKS = 60.0
#: the bus faults that end the run (the rest are retried)
ENDING = ("servo-silent", "overload", "overheating", "input-voltage", "angle-limit", SHADOW_FAULT)
TOUCH_FAULTS = ("ghost", "double", "lost_up", "syn_dropped", "miss", "unplug")


def _collect(out, open_with, arm: R.FaultArm, progress=None, resume=False):
    if resume:
        return calibrate(
            out, resume=True, target_map=M1.from_calibration, record=False, open_with=open_with
        )
    return calibrate(
        out,
        arm.spec(),
        R.SMALL,
        target_map=M1.from_calibration,
        record=False,
        progress=progress,
        open_with=open_with,
    )


def _at_touch(k: int, action):
    """A progress callback that runs ``action()`` once, when ``k`` touches are done."""
    done = {"fired": False}

    def progress(step, n, total):
        if step == "touch" and n == k and not done["fired"]:
            done["fired"] = True
            action()

    return progress


def touch_trial(kind: str, k: int, ref, arm: R.FaultArm) -> dict:
    with R.scratch("touch") as tmp:
        rig = R.evdev_rig(tmp, arm)

        def arm_fault():
            sink = rig.screen.sink
            sink.faults[sink.presses] = kind  # the next press: touch k's

        res = _collect(f"{tmp}/run", rig, arm, _at_touch(k, arm_fault))
        miss = k if kind == "miss" else None
        s = R.score(res.dataset, ref, expect_miss=miss, same_px=arm.same_touch_px)
        meta = res.dataset.meta
        note = f"ghosts {len(meta.get('ghosts', []))}, pressed again {meta.get('repressed', [])}"
        note += f", changed {s['changed_at']}" if s["changed"] else ""
        # a press made again, and a missed touch (the arm holds on the glass until the touch's
        # timeout), change the arm's timeline: later touches may land elsewhere
        timeline = bool(meta.get("repressed")) or kind == "miss"
        return {"survived": not s["changed"] or timeline, **s, "note": note}


def _inject(bus, kind: str, arm: R.FaultArm, undo: bool = False) -> None:
    if kind == SHADOW_FAULT:
        bus.call_model("set_slip", arm.shadow_id, 0.0 if undo else SHADOW_SLIP_TICKS)
        return
    f = BUS_FAULTS[kind]
    if "bits" in f:
        bus.set_error_bits(arm.silent_id, 0 if undo else f["bits"])
    elif "limit" in f:
        dxl = arm.limit_id
        if undo:
            bus.write_register(dxl, "min_position", 0)
            bus.write_register(dxl, "max_position", 4095)
        else:  # the servo's own limits shut around where it is: the next goal is refused
            at = bus.read_register(dxl, "present_position")
            bus.write_register(dxl, "min_position", at - 1)
            bus.write_register(dxl, "max_position", at + 1)
    elif undo:
        bus.inject()
    else:  # a silent servo: the arm's (BUS_FAULTS names its role)
        bus.inject(**({**f, "ids": [arm.silent_id]} if "ids" in f else f))


def _policy_holds(bus, kind: str, arm: R.FaultArm) -> bool:
    """Torque right after the run ended: every servo on, but an overheating one (off) and an
    overloaded one (its alarm holds it off while the overload stands); a slipped shadow stops
    the arm holding where it is (torque on)."""
    torque = {i: bus.read_register(i, "torque_enable") for i in arm.config.ids}
    limp = {arm.silent_id} if kind in ("overheating", "overload") else set()
    return all(v == int(i not in limp) for i, v in torque.items())


def _released(bus, within_s: float = 5.0) -> bool:
    """Whether the driver closed the port (the bus process notices a close within a poll of its
    pty, later on a busy machine)."""
    end = time.monotonic() + within_s
    while bus.slave_held():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def bus_trial(kind: str, k: int, ref, arm: R.FaultArm) -> dict:
    with R.scratch("bus") as tmp, R.BusRig(arm) as rig:
        out = f"{tmp}/run"
        try:
            fault = _at_touch(k, lambda: _inject(rig.bus, kind, arm))
            res = _collect(out, rig.open_with, arm, fault)
            ended = None
        except HardwareError as exc:
            ended = exc
        ok = (ended is not None) == (kind in ENDING)
        note = "retried" if ended is None else f"ended: {str(ended)[:90]}"
        if ended is not None:
            ids = (arm.silent_id, arm.limit_id, arm.shadow_id)
            named = any(f"id {i}" in str(ended) for i in ids if i is not None)
            closed = _released(rig.bus)
            policy = _policy_holds(rig.bus, kind, arm)
            ok = ok and named and closed and policy
            note += f" | servo named {named}, port closed {closed}, torque policy {policy}"
            _inject(rig.bus, kind, arm, undo=True)
            res = _collect(out, rig.open_with, arm, resume=True)
        s = R.score(res.dataset, ref, same_px=arm.same_touch_px)
        note += f" | changed {s['changed_at']}" if s["changed"] else ""
        # a resumed run changes the arm's timeline: later touches may land elsewhere
        ok = ok and (not s["changed"] or ended is not None)
        return {**s, "survived": ok, "note": note}


def run_row(name: str, trial, trials: int, bound_s: float, rng) -> dict:
    row = {"row": name, "trials": trials, "survived": 0, "lost": 0, "changed": 0, "hangs": 0}
    row["notes"] = []
    for _ in range(trials):
        k = int(rng.integers(1, 12))  # after touch 1 .. 11 of 13
        t0 = time.perf_counter()
        try:
            with R.bounded(bound_s):
                r = trial(k)
        except R.Hang as exc:
            row["hangs"] += 1
            row["notes"].append(f"touch {k}: {exc}")
            continue
        except Exception as exc:  # noqa: BLE001 - a trial that fails is a row that did not survive
            row["notes"].append(f"touch {k}: {type(exc).__name__}: {exc}"[:200])
            continue
        row["survived"] += int(r["survived"] and r["lost"] == 0)
        row["lost"] += r["lost"]
        row["changed"] += r.get("changed", 0)
        row["max_shift_px"] = max(row.get("max_shift_px", 0.0), r.get("max_shift_px", 0.0))
        row["notes"].append(f"touch {k}: {r.get('note', '')} ({time.perf_counter() - t0:.0f} s)")
    return row


def print_table(rows: list[dict]) -> None:
    head = ("fault", "trials", "survived", "lost", "changed", "hangs")
    print(f"{head[0]:28s} {head[1]:>6s} {head[2]:>8s} {head[3]:>5s} {head[4]:>7s} {head[5]:>5s}")
    for r in rows:
        counts = f"{r['trials']:6d} {r['survived']:8d} {r['lost']:5d} {r['changed']:7d}"
        print(f"{r['row']:28s} {counts} {r['hangs']:5d}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench faults")
    ap.add_argument("--trials", type=int, default=2, help="trials per bus/touch/disk row")
    ap.add_argument("--kill-trials", type=int, default=20, help="kill -9 trials (default 20)")
    ap.add_argument("--only", nargs="*", default=None, help="rows to run (prefixes: bus, touch)")
    ap.add_argument("--seed", type=int, default=0, help="where the faults fall")
    add_robot(ap, "the arm (default nico-right): its twin, servo table and bus protocol")
    args = ap.parse_args(argv)
    arm = R.FaultArm.of(args.robot)
    jax.config.update("jax_enable_x64", True)  # as jaxcal calibrate runs
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    refs: dict = {}

    def ref(rig: str):
        if rig not in refs:
            print(f"reference run on the {rig} rig ...", file=sys.stderr, flush=True)
            refs[rig] = P.reference(rig, arm)
        return refs[rig]

    plan = []
    bus = [k for k in BUS_FAULTS if k not in P1_ONLY or arm.desc.protocol == 1.0]
    bus += [SHADOW_FAULT] if arm.shadow_id is not None else []
    for kind in bus:
        fn = lambda k, kind=kind: bus_trial(kind, k, ref("bus"), arm)  # noqa: E731
        plan.append((f"bus/{kind}", "bus", fn))
    for kind in TOUCH_FAULTS:
        fn = lambda k, kind=kind: touch_trial(kind, k, ref("evdev"), arm)  # noqa: E731
        plan.append((f"touch/{kind}", "evdev", fn))
    plan += P.rows(lambda: ref("twin"), rng, arm)
    rows = []
    for name, _, fn in plan:
        if args.only is not None and not any(name.startswith(o) for o in args.only):
            continue
        trials = args.kill_trials if name == "process/kill-9" else args.trials
        print(f"{name} x {trials} ...", file=sys.stderr, flush=True)
        rows.append(run_row(name, fn, trials, P.BOUND_S, rng))
    print_table(rows)
    ok = all(r["survived"] == r["trials"] and r["lost"] == 0 and r["hangs"] == 0 for r in rows)
    emit(
        "faults",
        {
            "rows": rows,
            "all_survived": ok,
            "wall_s": time.perf_counter() - t0,
            "reference_touches": {k: int(len(v)) for k, v in refs.items()},
            **({} if args.robot is None else {"robot": arm.desc.name}),  # NICO's keys as they were
        },
    )
    return 0 if ok else 1
