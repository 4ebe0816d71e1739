"""``python -m jaxcal.bench kinematics``: FK (chain vs MJX) and IK (jaxcal vs PyBullet) timings.

Measured in one run, on whatever JAX backend is default (CPU here, GPU on a lent machine):
- FK per configuration for MJX and the chain at batch 1, 100, 10,000; Jacobians at 10,000;
- IK on N reachable targets over the touchscreen area (FK of random in-limit configurations whose
  fingertip lies over the screen): success (< 0.1 mm), residual mean/p95/max, solves per second
  at batch 1 and 1,000;
- the same targets through PyBullet's ``calculateInverseKinematics`` on the shared NICO URDF with
  the paper's settings (300 iterations, residual threshold 1e-4, link ``endeffector``, no limits),
  its solutions scored with our FK (equal to the URDF's to 1e-15 m), and the speed ratio.

jaxcal's batch-1 rate is timed on the same targets PyBullet solves, one at a time (the first
``--pybullet-targets``, default all N; ``ik/batch1_n_targets`` = ``pybullet/n_targets``), so the
batch-1 ratio compares the two solvers on one set of targets.

The procedure's IK's posture continuity (``posture``, its default solver ``"posture"``;
``posture_max_jump_deg_per_mm`` and ``posture_jump_share`` at the top; ``posture_starts``, the
earlier ``"starts"`` solver, beside it): the solutions on a ``--posture-spacing-mm`` grid over the
screen at 0, 10 and 30 mm above the glass, neighbours compared (:mod:`jaxcal.kinematics.posture`),
in float64 as a calibration run computes.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import jaxcal
from jaxcal.bench._common import emit, timeit
from jaxcal.cli.options import add_robot
from jaxcal.kinematics.posture import JUMP_DEG, posture_jumps, screen_grid
from jaxcal.kinematics.reach import IK_METHODS, reach_for
from jaxcal.paths import SharedDataMissing
from jaxcal.robot.description import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame

SUCCESS_M = 1e-4
QUICK_TARGETS = 200  # --quick: a smoke test of every figure, at small sizes


def screen_box(z_margin: float = 0.02, robot=None) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box over the touchscreen's active area in ``robot``'s nominal scene (a
    description; default ``nico-right``) [m]: its footprint, and z within ``z_margin`` of the
    touch surface."""
    robot = robot or load_robot()
    m = robot.model(scene=True).mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "screen_active")
    centre, half = d.geom_xpos[g], m.geom_size[g]  # the screen lies flat: axes are aligned
    lo = centre - np.array([half[0], half[1], z_margin])
    hi = centre + np.array([half[0], half[1], z_margin])
    return lo, hi


def screen_targets(fk: jaxcal.ForwardKinematics, n: int, seed: int = 0) -> np.ndarray:
    """``n`` reachable targets over the screen: FK of random in-limit configurations (rejection
    sampling), shape (n, 3) [m]."""
    lo, hi = screen_box(robot=fk.robot.description)
    pos = jax.jit(fk.position)
    out, draws = [], 0
    while sum(len(o) for o in out) < n:
        qs = fk.robot.sample_configurations(200_000, seed=seed + draws)
        p = np.asarray(pos(qs))
        out.append(p[np.all((p >= lo) & (p <= hi), axis=1)])
        draws += 1
        if draws > 50:
            raise RuntimeError("the screen box is not reachable by this arm")
    return np.concatenate(out)[:n]


def bench_fk(robot, batches=(1, 100, 10_000)) -> dict:
    out: dict = {}
    for method in ("chain", "mjx"):
        fk = jaxcal.ForwardKinematics(robot, method=method)
        pos = jax.jit(fk.position)
        pj = jax.jit(fk.position_and_jacobian)
        row = {}
        for b in batches:
            q = jnp.asarray(robot.sample_configurations(b, seed=b), jnp.float32)
            t0 = time.perf_counter()
            pos(q).block_until_ready()
            compile_s = time.perf_counter() - t0
            sec = timeit(lambda q=q, pos=pos: pos(q).block_until_ready())
            row[f"fk_batch{b}_us_per_config"] = sec / b * 1e6
            row[f"fk_batch{b}_compile_s"] = compile_s
        q = jnp.asarray(robot.sample_configurations(batches[-1], seed=1), jnp.float32)
        pj(q)[1].block_until_ready()
        sec = timeit(lambda q=q, pj=pj: pj(q)[1].block_until_ready())
        row[f"fk_jac_batch{batches[-1]}_us_per_config"] = sec / batches[-1] * 1e6
        out[method] = row
    big = f"fk_batch{batches[-1]}_us_per_config"
    out["chain_speedup_vs_mjx_batch_large"] = out["mjx"][big] / out["chain"][big]
    out["chain_speedup_vs_mjx_batch1"] = (
        out["mjx"]["fk_batch1_us_per_config"] / out["chain"]["fk_batch1_us_per_config"]
    )
    out["default_method"] = jaxcal.ForwardKinematics(robot).method
    return out


def residual_stats(res: np.ndarray) -> dict:
    return {
        "success_rate": float(np.mean(res < SUCCESS_M)),
        "residual_mean_mm": float(res.mean() * 1e3),
        "residual_p95_mm": float(np.percentile(res, 95) * 1e3),
        "residual_max_mm": float(res.max() * 1e3),
    }


def bench_ik(fk, targets: np.ndarray, batches=(1000,), n_single: int = 200) -> dict:
    """Accuracy over all targets (solved in chunks of the first batch size) and throughput at
    batch 1 (the first ``n_single`` targets, one at a time) and at each batch size in
    ``batches`` (whole passes over the targets)."""
    solver = jaxcal.IKSolver(fk)
    t32 = jnp.asarray(targets, jnp.float32)

    def chunks(b):
        return [t32[i : i + b] for i in range(0, len(t32) - b + 1, b)]

    results = [solver.solve(c) for c in chunks(batches[0])]
    residuals = np.concatenate([np.asarray(r.residual) for r in results])
    iters = np.concatenate([np.asarray(r.iterations) for r in results])
    q_all = np.concatenate([np.asarray(r.q) for r in results])
    # Score independently of what the solver reports: FK of the returned joints.
    check = np.linalg.norm(np.asarray(fk.position(q_all)) - targets[: len(q_all)], axis=1)
    lower, upper = fk.robot.lower, fk.robot.upper
    out = {
        "n_targets": int(len(q_all)),
        **residual_stats(check),
        "reported_vs_recomputed_max_mm": float(np.abs(check - residuals).max() * 1e3),
        "iterations_mean": float(iters.mean()),
        "iterations_max": int(iters.max()),
        "limit_violations": float(np.mean(np.any((q_all < lower) | (q_all > upper), axis=1))),
    }
    for b in batches:
        parts = chunks(b)

        def run_all(parts=parts):
            for c in parts:
                solver.solve(c).q.block_until_ready()

        out[f"solves_per_s_batch{b}"] = len(parts) * b / timeit(run_all, repeats=3, min_time=0.0)
    singles = [t32[i : i + 1] for i in range(min(n_single, len(t32)))]

    def run_singles():
        for s in singles:
            solver.solve(s).q.block_until_ready()

    out["solves_per_s_batch1"] = len(singles) / timeit(run_singles, repeats=3, min_time=0.0)
    out["batch1_n_targets"] = len(singles)
    return out


def bench_pybullet(fk, targets: np.ndarray, urdf_path, tip_link: str) -> dict:
    try:
        import pybullet as pb
    except ImportError as exc:
        return {
            "available": False,
            "reason": f"pybullet not installed ({exc}); pip install -e '.[bench]'",
        }
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(urdf_path), useFixedBase=True, physicsClientId=cid)
        names = [
            pb.getJointInfo(body, j, physicsClientId=cid)[1].decode()
            for j in range(pb.getNumJoints(body, physicsClientId=cid))
        ]
        links = [
            pb.getJointInfo(body, j, physicsClientId=cid)[12].decode() for j in range(len(names))
        ]
        ee = links.index(tip_link)
        movable = [
            j
            for j in range(len(names))
            if pb.getJointInfo(body, j, physicsClientId=cid)[2] != pb.JOINT_FIXED
        ]
        order = [names[j] for j in movable]
        home = fk.robot.keyframe("home")
        start = {n: float(home[fk.robot.joint_names.index(n)]) for n in fk.robot.joint_names}
        sol = np.empty((len(targets), len(movable)))
        elapsed = 0.0
        for i, t in enumerate(targets):
            for j in movable:  # every solve from the same start (deterministic)
                pb.resetJointState(body, j, start.get(names[j], 0.0), physicsClientId=cid)
            t0 = time.perf_counter()
            sol[i] = pb.calculateInverseKinematics(
                body,
                ee,
                t.tolist(),
                maxNumIterations=300,
                residualThreshold=1e-4,
                physicsClientId=cid,
            )
            elapsed += time.perf_counter() - t0
    finally:
        pb.disconnect(cid)
    q = sol[:, [order.index(n) for n in fk.robot.joint_names]]
    res = np.linalg.norm(np.asarray(fk.position(q)) - targets, axis=1)
    lower, upper = fk.robot.lower, fk.robot.upper
    return {
        "available": True,
        "n_targets": len(targets),
        "settings": f"maxNumIterations=300, residualThreshold=1e-4, link {tip_link}, no limits",
        **residual_stats(res),
        "limit_violations": float(np.mean(np.any((q < lower) | (q > upper), axis=1))),
        "solves_per_s": len(targets) / elapsed,
    }


def bench_posture(robot, desc, spacing_mm: float, heights_mm, ik: str = IK_METHODS[0]) -> dict:
    """The procedure's IK (``FingerReach.solve_glass`` with the solver ``ik``) on a
    ``spacing_mm`` grid over the screen its description expects, at each of ``heights_mm`` above
    the glass: how far its posture jumps between neighbours (:mod:`jaxcal.kinematics.posture`),
    over the targets it reaches finger-down (the reachable screen area), their share and
    residual."""
    pts = screen_grid(nominal_screen_frame(desc), spacing_mm, np.asarray(heights_mm) * 1e-3)
    reach = reach_for(robot, desc, ik=ik)
    flat = pts.reshape(-1, 3)
    reach.solve_glass(flat)  # the grid's batch sizes compiled before the clock starts
    t = time.perf_counter()
    q, res = reach.solve_glass(flat)
    elapsed = time.perf_counter() - t
    ok = reach.reached(q, res)
    jumps = posture_jumps(q.reshape(*pts.shape[:-1], -1), ok.reshape(pts.shape[:-1]), spacing_mm)
    return {
        "solver": f"FingerReach.solve_glass, ik={ik!r}",
        "spacing_mm": spacing_mm,
        "heights_mm": list(heights_mm),
        "grid": list(pts.shape[:-1]),
        "reached_share": float(ok.mean()),
        "residual_mean_mm": float(res[ok].mean() * 1e3) if ok.any() else None,
        "jump_threshold_deg": JUMP_DEG,
        **jumps,
        "solve_s": elapsed,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench kinematics")
    ap.add_argument("--targets", type=int, default=10_000, help="IK targets (default 10,000)")
    ap.add_argument(
        "--pybullet-targets",
        type=int,
        default=None,
        help="how many of them PyBullet solves (default: all)",
    )
    ap.add_argument(
        "--ik-batches",
        default="1000",
        help="comma-separated IK batch sizes to time besides 1 (default 1000)",
    )
    ap.add_argument("--skip-pybullet", action="store_true", help="leave the baseline out")
    ap.add_argument(
        "--posture-spacing-mm",
        type=float,
        default=1.0,
        help="grid spacing of the posture-continuity check over the screen (default 1 mm)",
    )
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke test")
    add_robot(ap)
    args = ap.parse_args(argv)
    n = QUICK_TARGETS if args.quick else args.targets
    desc = load_robot(args.robot)
    robot = desc.model()
    fk = jaxcal.ForwardKinematics(robot)
    figures: dict = {"fk": bench_fk(robot, (1,) if args.quick else (1, 100, 10_000))}
    targets = screen_targets(fk, n, seed=11)
    batches = tuple(min(int(b), n) for b in args.ik_batches.split(","))
    n_pb = min(n, args.pybullet_targets or n)
    # batch 1 on the targets PyBullet solves (the same ones, as many), with or without it
    figures["ik"] = bench_ik(fk, targets, batches, n_single=n_pb)
    try:
        if args.skip_pybullet:
            figures["pybullet"] = {"available": False, "reason": "--skip-pybullet"}
        elif desc.urdf is None:
            figures["pybullet"] = {"available": False, "reason": f"no URDF of {desc.name}"}
        else:
            figures["pybullet"] = bench_pybullet(
                fk, targets[:n_pb], desc.urdf_path(), desc.urdf_tip_link
            )
    except SharedDataMissing as exc:
        figures["pybullet"] = {"available": False, "reason": str(exc)}
    pb = figures["pybullet"]
    if pb.get("available"):
        figures["ratio_jaxcal_over_pybullet_batch1000"] = (
            figures["ik"]["solves_per_s_batch1000"] / pb["solves_per_s"]
            if "solves_per_s_batch1000" in figures["ik"]
            else None
        )
        # the same targets, one at a time, for both (bench_ik's n_single = PyBullet's count)
        assert figures["ik"]["batch1_n_targets"] == pb["n_targets"]
        figures["ratio_jaxcal_over_pybullet_batch1"] = (
            figures["ik"]["solves_per_s_batch1"] / pb["solves_per_s"]
        )
    spacing, heights = (20.0, (0.0,)) if args.quick else (args.posture_spacing_mm, (0, 10, 30))
    # the procedure's default solver (the keys at the top) and the earlier one beside it, in
    # float64 as a calibration run computes
    with jax.enable_x64(True):
        posture = bench_posture(robot, desc, spacing, heights, IK_METHODS[0])
        figures["posture"] = posture
        figures["posture_starts"] = bench_posture(robot, desc, spacing, heights, "starts")
    figures["posture_max_jump_deg_per_mm"] = posture["max_jump_deg_per_mm"]
    figures["posture_jump_share"] = posture["jump_share"]
    if args.robot is not None:  # NICO's figures keep their keys
        figures["robot"] = desc.name
    emit("kinematics", figures, extra_versions=("pybullet",))
    return 0
