"""``python -m jaxcal.bench twin_move``: wall time of the twin's 2-s moves (``make_twin()``'s
``arm.move_to(q, 2.0)``, MuJoCo stepped in simulated time), and what of it is ``mj_step``.

The moves are those of :func:`jaxcal.experiments.twin_replay.replay_goals` on recorded 2-s goals of
the real NICO (nico-2d-calibration, ``--goals`` rows spread over the 245): from ``home`` to a
pose 3 cm above the goal and down onto the screen; a move that gives a touch counts as a
"touch" move, the others as "air" moves. Each measurement is a fresh Python process running
:data:`_CHILD` with ``PYTHONPATH`` naming the checkout to time (this one, and with ``--baseline
DIR`` the one in DIR, round after round, so that both see the same load of the machine): the
moves ``--repeats`` times (per move the fastest), then once more with ``mujoco.mj_step`` timed
on its own. Figures per kind of move: ms per 2-s move, ms per simulated second, us per time step
for the whole loop and for ``mj_step`` alone (the rest: Python). Both versions must give the
same touches (``same_touches``; else ``touch_diff``: how far apart).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from jaxcal.bench._common import add_real_data_robot, check_real_data_robot, emit
from jaxcal.data.nico2d import load_2s_runs
from jaxcal.experiments.twin_replay import approach_poses

#: the checkout this module belongs to (its ``jaxcal`` package's parent)
HERE = Path(__file__).resolve().parents[2]
KINDS = ("touch", "air", "all")

# the child: argv = goals .npz (above, q: (n, 6) [rad]), repeats. Prints one JSON line: the moves
# of ``repeats`` passes, then of one pass with mj_step timed; per move its wall time [s], the time
# mj_step took in it [s] (0 but in the last pass), time steps, simulated seconds, touches.
_CHILD = """
import gc, json, sys, time
import mujoco
import numpy as np
from jaxcal.backends.twin import make_twin

goals, repeats = np.load(sys.argv[1]), int(sys.argv[2])
arm, screen = make_twin()
r = arm._reality
d, dt = r.data, r.model.opt.timestep
home = r.model.key_qpos[0][r.qadr]
plan = [g for a, q in zip(goals["above"], goals["q"]) for g in (a, q, home)]
spent, step = [0.0], mujoco.mj_step


def timed_step(m, data):
    s = time.perf_counter()
    step(m, data)
    spent[0] += time.perf_counter() - s


def one_pass():
    out = []
    for q in plan:
        screen.flush()
        t0, m0, s0 = d.time, spent[0], time.perf_counter()
        arm.move_to(q, 2.0)
        wall = time.perf_counter() - s0
        touches = [[t.px, t.py, t.t] for t in r.touches]
        sim = d.time - t0
        out.append([wall, spent[0] - m0, round(sim / dt), sim, touches])
    return out


gc.collect()
gc.disable()
passes = [one_pass() for _ in range(repeats)]
mujoco.mj_step = timed_step
passes.append(one_pass())
mujoco.mj_step = step
print(json.dumps(passes))
"""


def _run_child(tree: Path, goals: Path, repeats: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(goals), str(repeats)],
        env=env,
        capture_output=True,
        text=True,
        cwd=goals.parent,  # nothing there to import
    )
    if proc.returncode != 0:
        raise RuntimeError(f"the twin_move child failed on {tree}:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _figures(runs: list[list]) -> dict:
    """Per kind of move, from the children's passes (``runs``: one list of passes per child
    run): the fastest wall time of each move over all timed passes, mj_step's over the last."""
    timed = [p for passes in runs for p in passes[:-1]]
    last = [passes[-1] for passes in runs]
    wall = np.min([[m[0] for m in p] for p in timed], axis=0)
    mj = np.min([[m[1] for m in p] for p in last], axis=0)
    steps = np.array([m[2] for m in last[0]], float)
    sim = np.array([m[3] for m in last[0]])
    touch = np.array([bool(m[4]) for m in last[0]])
    out = {}
    for kind, sel in zip(KINDS, (touch, ~touch, np.ones_like(touch))):
        if not sel.any():
            continue
        loop_us = wall[sel].sum() / steps[sel].sum() * 1e6
        mj_us = mj[sel].sum() / steps[sel].sum() * 1e6
        out[kind] = {
            "moves": int(sel.sum()),
            "ms_per_move": float(wall[sel].mean() * 1e3),
            "sim_s_per_move": float(sim[sel].mean()),
            "steps_per_move": float(steps[sel].mean()),
            "ms_per_sim_s": float(wall[sel].sum() / sim[sel].sum() * 1e3),
            "us_per_step": float(loop_us),
            "mj_step_us_per_step": float(mj_us),
            "python_us_per_step": float(loop_us - mj_us),
        }
    return out


def _touches(runs: list[list]) -> list:
    return [[m[4] for m in p] for passes in runs for p in passes]


def _touch_diff(cur: list[list], base: list[list]) -> dict:
    """How far the two versions' touches lie apart, move by move of the first pass: the largest
    pixel difference where both touched as often, and the moves whose touch counts differ."""
    a, b = [m[4] for m in cur[0][0]], [m[4] for m in base[0][0]]
    same = [(x, y) for x, y in zip(a, b, strict=True) if len(x) == len(y)]
    diffs = [abs(u[i] - v[i]) for x, y in same for u, v in zip(x, y) for i in (0, 1)]
    return {"max_px": max(diffs, default=0.0), "moves_with_other_counts": len(a) - len(same)}


def _line(name: str, f: dict) -> str:
    a = f["all"]
    parts = [f"{k} {f[k]['ms_per_move']:.1f} ms" for k in KINDS[:2] if k in f]
    return (
        f"{name}: {a['ms_per_move']:.1f} ms per 2-s move ({', '.join(parts)}), "
        f"{a['ms_per_sim_s']:.1f} ms per simulated s, {a['us_per_step']:.2f} us per step "
        f"= mj_step {a['mj_step_us_per_step']:.2f} + the rest {a['python_us_per_step']:.2f}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench twin_move")
    ap.add_argument("--goals", type=int, default=8, help="recorded 2-s goals (default: 8)")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes per run (default: 3)")
    ap.add_argument("--rounds", type=int, default=3, help="runs of each version (default: 3)")
    ap.add_argument("--baseline", type=Path, help="a checkout to time the same way, beside")
    add_real_data_robot(ap)
    args = ap.parse_args(argv)
    check_real_data_robot(ap, args.robot)
    if min(args.goals, args.repeats, args.rounds) < 1:
        ap.error("--goals, --repeats and --rounds must be at least 1")
    if args.baseline is not None and not (args.baseline / "jaxcal").is_dir():
        ap.error(f"--baseline {args.baseline}: no jaxcal package there")
    q_all = load_2s_runs().q_goal
    rows = np.linspace(0, len(q_all) - 1, min(args.goals, len(q_all))).round().astype(int)
    q = q_all[rows]
    trees = {"current": HERE} | ({"baseline": args.baseline} if args.baseline else {})
    runs: dict[str, list] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory(prefix="jaxcal-bench-twin-move-") as tmp:
        goals = Path(tmp) / "goals.npz"
        np.savez(goals, above=approach_poses(q), q=q)
        for _ in range(args.rounds):  # interleaved: both versions see the same load
            for name, tree in trees.items():
                runs[name].append(_run_child(tree, goals, args.repeats))
    figures = {name: _figures(r) for name, r in runs.items()}
    out = {
        "goals": len(q),
        "goal_rows": [int(i) for i in rows],
        "repeats": args.repeats,
        "rounds": args.rounds,
        "current_tree": str(HERE),
        **figures,
    }
    print("# " + _line("current", figures["current"]), flush=True)
    if args.baseline is not None:
        cur, base = figures["current"]["all"], figures["baseline"]["all"]
        out["baseline_tree"] = str(args.baseline.resolve())
        out["speedup"] = {k: base[k] / cur[k] for k in ("ms_per_move", "us_per_step")}
        out["same_touches"] = _touches(runs["current"]) == _touches(runs["baseline"])
        out["touch_diff"] = _touch_diff(runs["current"], runs["baseline"])
        print("# " + _line("baseline", figures["baseline"]), flush=True)
        print(
            f"# speed-up {out['speedup']['ms_per_move']:.2f}x per 2-s move; same touches: "
            f"{out['same_touches']} (largest difference {out['touch_diff']['max_px']:g} px, "
            f"{out['touch_diff']['moves_with_other_counts']} moves touching more or less often)",
            flush=True,
        )
    emit("twin_move", out)
    return 0
