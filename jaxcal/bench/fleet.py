"""``python -m jaxcal.bench fleet [--robots N] [--touches K] [--robot NAME|PATH]``: a fleet of
one arm's robots (default ``nico-right``) refined in one sharded solve
(:func:`jaxcal.fleet.fit.fit_fleet`).

1. A *physics* fleet (``--physics M`` robots, default 32; 0 skips it): random twin profiles
   (severity uniform in 0 .. ``--severity``) through the MuJoCo twin, spread over worker
   processes, ``K + H`` spread touches each (``--held-out H``); all refined in one fleet fit on
   their first ``K`` touches, timed twice: ``fit_first_call_s`` (compilation included) and
   ``fit_s`` (the same fit again, compiled: the fit alone). Its median fitted touch noise is
   the noise of step 2.
2. A *kinematic* fleet of ``N`` robots (other random profiles, same severities): touches from
   each profile's kinematics (:mod:`jaxcal.fleet.synth`) with that noise, refined in one fleet
   fit; timed (first call, then the median of ``--repeats`` steady calls): robots per second.
3. For both: each robot's held-out error (its last ``H`` touches predicted from their read-back
   joints by its fit, distance on the glass [mm]): the fleet's mean, 95th percentile and worst
   robot, and a two-sample Kolmogorov-Smirnov test of the two fleets' per-robot errors; for the
   kinematic fleet the recovered-parameter errors against the profiles (read after the fit).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from scipy import stats

from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin.profile import default_profile
from jaxcal.backends.twin.random_profile import random_profile
from jaxcal.bench._common import emit
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli.options import add_robot
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.experiments.workers import worker_pool
from jaxcal.fleet.fit import FLEET_GROUPS, fit_fleet, robot_mesh, stack_touches
from jaxcal.fleet.synth import fleet_touches, profile_theta, truth_model
from jaxcal.refine import Refinement, SolverSettings, TouchModel
from jaxcal.refine.data import touches_of, usable_rows
from jaxcal.refine.groups import parse_groups
from jaxcal.refine.solve import LINEAR_SOLVERS
from jaxcal.robot import load_robot
from jaxcal.robot.description import robot_ref
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.runs.collect import collect_spread
from jaxcal.runs.folder import RunFolder


def _refinement(robot, guess, groups, linear_solver: str) -> Refinement:
    settings = SolverSettings(linear_solver=linear_solver)
    return Refinement(TouchModel(robot, guess, groups=groups), solver=settings)


def _severities(n: int, top: float, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, top, n)


def _twin_robot(i: int, seed: int, severity: float, n: int, out: str, robot: str) -> str:
    """One physics robot (worker process): its profile around ``robot``'s default (a
    description's name or path), ``n`` spread touches on its twin."""
    folder = Path(out) / f"robot-{i:03d}"
    folder.mkdir(parents=True, exist_ok=True)
    base = default_profile(robot)
    path = random_profile(seed, severity=severity, base=base).save(folder / "profile.toml")
    cfg = CalibrationConfig(seed=seed)
    collect_spread(
        folder / "run",
        BackendSpec("twin", profile=str(path), seed=seed, robot=robot),
        cfg,
        n_touches=n,
        record=False,
    )
    return str(RunFolder(folder / "run").dataset)


def _split(data, k: int):
    """(the first ``k`` rows, the rest) of a stacked batch."""
    return jax.tree.map(lambda a: a[:, :k], data), jax.tree.map(lambda a: a[:, k:], data)


def held_out_mm(model: TouchModel, theta: dict, held) -> np.ndarray:
    """Per robot: the mean distance on the glass [mm] between its held-out touches and where
    its fit puts them (NaN: no held-out touch)."""
    glass = jax.vmap(lambda th, d: model.row_residuals(th, d)[0])(theta, held)
    err = np.linalg.norm(np.asarray(glass), axis=-1)
    w = np.asarray(held.touched * held.weight)
    with np.errstate(invalid="ignore"):
        return (err * w).sum(1) / w.sum(1)


def _distribution(err: np.ndarray) -> dict:
    ok = err[np.isfinite(err)]
    return {
        "robots": int(len(ok)),
        "mean_mm": float(ok.mean()),
        "median_mm": float(np.median(ok)),
        "p95_mm": float(np.percentile(ok, 95)),
        "worst_mm": float(ok.max()),
    }


def physics_fleet(args, robot, guess, groups) -> dict:
    n = args.touches + args.held_out
    sev = _severities(args.physics, args.severity, args.seed)
    seeds = [args.seed + 1 + i for i in range(args.physics)]
    with tempfile.TemporaryDirectory(prefix="jaxcal-fleet-") as tmp:
        t0 = time.perf_counter()
        with worker_pool(args.workers, str(Path(tmp) / "xla")) as pool:
            futures = [
                pool.submit(_twin_robot, i, s, float(v), n, tmp, robot_ref(args.desc))
                for i, (s, v) in enumerate(zip(seeds, sev, strict=True))
            ]
            paths = [f.result() for f in futures]
        collect_s = time.perf_counter() - t0
        robots = []
        for p in paths:
            ds = CalibrationDataset.load(p)
            robots.append(touches_of(ds, usable_rows(ds), robot=robot))
    batch = stack_touches(robots, rows=max(n, max(r.n_rows for r in robots)))
    fit_rows, held = _split(batch, args.touches)
    ref = Refinement(
        TouchModel(robot, guess, groups=groups), solver=SolverSettings(linear_solver=args.solver)
    )
    # the first call compiles the fleet fit; the second, on the same touches, is the fit alone
    t0 = time.perf_counter()
    out = jax.block_until_ready(fit_fleet(ref, fit_rows))
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fit_fleet(ref, fit_rows))
    fit_s = time.perf_counter() - t0
    err = held_out_mm(ref.model, out.fit.theta, held)
    noise = np.asarray(out.noise_mm)
    return {
        "robots": args.physics,
        "severities": sev.tolist(),
        "touches_per_robot": [int(np.asarray(r.touched).sum()) for r in robots],
        "collect_s": collect_s,
        "fit_s": fit_s,  # a steady call: no compilation
        "fit_first_call_s": first_s,
        "fit_compile_s": first_s - fit_s,  # the first call's compilation and first dispatch
        "converged": int(np.asarray(out.fit.converged).sum()),
        "noise_mm_median": float(np.median(noise)),
        "held_out": _distribution(err),
        "_err": err,
    }


def _parameter_errors(model: TouchModel, theta: dict, truth: dict) -> dict:
    """RMS over the fleet of fit minus truth, per group, in display units."""
    scale = {
        "joint_offset": ("deg", np.degrees(1.0)),
        "joint_gain_error": ("%", 100.0),
        "fingertip": ("mm", 1e3),
        "screen_position": ("mm", 1e3),
        "screen_rotation": ("deg", np.degrees(1.0)),
        "pixel_pitch": ("%", 100.0),
        "body_offset": ("mm", 1e3),
    }
    out = {}
    for g in model.groups:
        if g not in scale:
            continue
        unit, k = scale[g]
        d = np.asarray(theta[g]) - np.asarray(truth[g])
        out[f"{g}_rms_{unit}"] = (np.sqrt((d**2).mean(0)) * k).round(4).tolist()
    return out


def kinematic_fleet(args, robot, guess, groups, noise_mm: float) -> dict:
    gen = truth_model(robot, guess)
    sev = _severities(args.robots, args.severity, args.seed + 7)
    t0 = time.perf_counter()
    base = default_profile(args.desc)
    profiles = [
        random_profile(100_000 + args.seed + i, severity=float(v), base=base)
        for i, v in enumerate(sev)
    ]
    truths = [profile_theta(gen, p) for p in profiles]
    thetas = jax.tree.map(lambda *a: np.stack(a), *truths)
    n = args.touches + args.held_out
    data, counts = fleet_touches(gen, thetas, n, noise_mm, seed=args.seed)
    generate_s = time.perf_counter() - t0
    fit_rows, held = _split(data, args.touches)
    ref = Refinement(
        TouchModel(robot, guess, groups=groups), solver=SolverSettings(linear_solver=args.solver)
    )
    t0 = time.perf_counter()
    out = jax.block_until_ready(fit_fleet(ref, fit_rows))
    first_s = time.perf_counter() - t0
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fit_fleet(ref, fit_rows))
        runs.append(time.perf_counter() - t0)
    steady = float(np.median(runs))
    same = one_device_check(ref, fit_rows, out) if jax.device_count() > 1 else None
    err = held_out_mm(ref.model, out.fit.theta, held)
    # the truth in the fit's own bodies (the generator moves more of them)
    common = [gen.bodies.index(b) for b in ref.model.bodies]
    truth = {**thetas, "body_offset": np.asarray(thetas["body_offset"])[:, common]}
    return {
        "robots": args.robots,
        "touches": args.touches,
        "held_out_touches": args.held_out,
        "noise_mm": noise_mm,
        "robots_short_of_touches": int((counts < n).sum()),
        "generate_s": generate_s,
        "first_call_s": first_s,
        "steady_s": steady,
        "steady_runs_s": runs,
        "robots_per_s": args.robots / steady,
        "converged": int(np.asarray(out.fit.converged).sum()),
        "steps_max": int(np.asarray(out.fit.steps).max()),
        "held_out": _distribution(err),
        "parameter_errors": _parameter_errors(ref.model, out.fit.theta, truth),
        "one_device_check": same,
        "_err": err,
    }


def one_device_check(ref: Refinement, batch, out, robots: int = 32) -> dict:
    """The first ``robots`` robots fitted again on one device: the largest difference from the
    fleet's own (all devices) result, per group and for the noise."""
    k = min(robots, int(batch.q.shape[0]))
    first = jax.tree.map(lambda a: a[:k], batch)
    alone = fit_fleet(ref, first, mesh=robot_mesh(jax.devices()[:1]))
    theta = {
        g: float(np.abs(np.asarray(alone.fit.theta[g]) - np.asarray(out.fit.theta[g])[:k]).max())
        for g in ref.model.groups
    }
    noise = np.abs(np.asarray(alone.noise_mm) - np.asarray(out.noise_mm)[:k]).max()
    return {
        "robots": k,
        "devices": jax.device_count(),
        "max_abs_diff": theta,
        "noise_max_abs_diff_mm": float(noise),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench fleet")
    ap.add_argument("--robots", type=int, default=1000, help="kinematic fleet size")
    ap.add_argument("--touches", type=int, default=40, help="touches each robot is fitted on")
    ap.add_argument("--held-out", type=int, default=20, help="more touches each, for its error")
    ap.add_argument("--physics", type=int, default=32, help="physics-twin robots (0: none)")
    ap.add_argument("--severity", type=float, default=2.0, help="profiles' severity 0 .. this")
    ap.add_argument("--noise-mm", type=float, help="kinematic touch noise (default: measured)")
    ap.add_argument("--params", default="default,gains,links", help="groups the fleet fits")
    ap.add_argument("--solver", default="qr", choices=LINEAR_SOLVERS, help="LM linear solver")
    ap.add_argument("--workers", type=int, default=2, help="processes for the physics fleet")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    add_robot(ap)
    args = ap.parse_args(argv)
    if min(args.robots, args.touches, args.repeats, args.workers) < 1 or args.physics < 0:
        ap.error("--robots, --touches, --repeats and --workers must be >= 1, --physics >= 0")
    jax.config.update("jax_enable_x64", True)
    args.desc = load_robot(args.robot)
    if args.physics == 0 and args.noise_mm is None and args.desc.twin.touch_noise_mm is None:
        ap.error(
            f"--physics 0 takes the touch noise measured on the twin ([twin] touch_noise_mm of "
            f"the description), which {args.desc.name}'s lacks: give it with --noise-mm, or "
            "measure it with --physics N"
        )
    robot, guess = args.desc.model(), nominal_screen_frame(args.desc)
    groups = parse_groups(args.params) or FLEET_GROUPS
    figures: dict = {
        "devices": jax.device_count(),
        "platform": jax.devices()[0].platform,
        "groups": list(groups),
        "linear_solver": args.solver,
        "guess": "one screen guess for the fleet (the scene's); each robot's screen fitted",
    }
    phys = None
    if args.physics:
        phys = physics_fleet(args, robot, guess, groups)
        print(
            f"# physics fleet: {args.physics} twin robots, held-out error "
            f"{phys['held_out']['mean_mm']:.2f} mm mean, noise {phys['noise_mm_median']:.2f} "
            "mm",
            flush=True,
        )
    noise = args.noise_mm
    source = "--noise-mm"
    if noise is None:
        noise = phys["noise_mm_median"] if phys else args.desc.twin.touch_noise_mm
        source = "this run's physics fleet" if phys else "the description's twin.touch_noise_mm"
    kin = kinematic_fleet(args, robot, guess, groups, noise)
    kin["noise_source"] = (
        f"touches from the profiles' kinematics plus Gaussian noise of {noise:.3f} mm per axis "
        f"on the glass: the physics twin's fitted noise ({source})"
    )
    print(
        f"# kinematic fleet: {args.robots} robots x {args.touches} touches in "
        f"{kin['steady_s']:.2f} s steady ({kin['robots_per_s']:.0f} robots/s, first call "
        f"{kin['first_call_s']:.1f} s); held-out error {kin['held_out']['mean_mm']:.2f} mm "
        f"mean, p95 {kin['held_out']['p95_mm']:.2f}, worst {kin['held_out']['worst_mm']:.2f}",
        flush=True,
    )
    if kin["one_device_check"]:
        c = kin["one_device_check"]
        print(
            f"# {c['devices']} devices against one, first {c['robots']} robots: parameters "
            f"within {max(c['max_abs_diff'].values()):.1e}, noise within "
            f"{c['noise_max_abs_diff_mm']:.1e} mm",
            flush=True,
        )
    if phys:
        a, b = phys.pop("_err"), kin["_err"]
        ks = stats.ks_2samp(a[np.isfinite(a)], b[np.isfinite(b)])
        figures["physics_vs_kinematic"] = {
            "ks_statistic": float(ks.statistic),
            "ks_pvalue": float(ks.pvalue),
            "median_ratio": float(np.nanmedian(b) / np.nanmedian(a)),
        }
        figures["physics"] = phys
    kin.pop("_err")
    figures["kinematic"] = kin
    if args.robot is not None:  # NICO's records keep the keys they had
        figures["robot"] = args.desc.name
    emit("fleet", figures, extra_versions=("optimistix", "lineax"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
