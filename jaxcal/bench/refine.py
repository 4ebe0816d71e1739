"""``python -m jaxcal.bench refine``: the kinematic refinement's speed and its real-data figures.

Speed (the refinement's jitted fit, :attr:`jaxcal.refine.Refinement.pure`): one fit of 40 real
touches (the first 40 grid and line rows of the 2-s runs), its first call (compile + run) and
its steady time; one vmapped call fitting 100 bootstrap resamples of them (row weights).

Real NICO (../shared, 245 two-second rows): fit on the 125 grid and line rows, check on the
120 random-quadrant rows (the twin bench's split), and 5-fold over all rows:

- ``real_cross_session_forward_mm`` (the headline): recorded joints -> touch with each of the 12
  runs held out in turn, fitted on the other 11, the mean of the runs' means [mm] (per run in
  ``real_cross_session_forward_per_run_mm``);
- ``real_heldout_forward_mm``: recorded joints -> touch, mean distance on the glass [mm];
- ``real_cv5_forward_mm``: the same, each row predicted by the fold that left it out;
- ``real_params_plausible``: every parameter of the held-out split's fit inside its range and
  within 3 sigma of its prior (per fold in ``real_cv5_plausible``);
- ``real_heldout_forward_from_goal_mm``: that model fed the joint goals alone (what commanding
  knows before the move), and ``real_goal_heldout_forward_mm``: a model fitted to the goals
  (``jaxcal refine --joints goal``), checked on them;
- ``real_inverse_mm``: touch pixel -> simulator target C_S through the goal-fitted model
  (:class:`jaxcal.refine.aim.RefinedTargets`, pressed as far as the training goals pressed,
  their median) against the recorded C_S of the held-out rows, 3-D and x-y; beside it M1 fitted
  on the same training rows (the baseline, same run). The recorded C_S went through the
  paper's IK (PyBullet), whose postures differ from our finger-down IK's for the same C_S
  (``ik_posture_difference_deg``: the median per joint): the refined model predicts the C_S
  for *our* IK, so this figure carries that difference too;
- ``baselines``, measured in the same run: ``twin_geometry_fit_heldout_mm``, the twin profile's
  geometry fit (:func:`jaxcal.experiments.twin_fit.fit_geometry` on the recorded read-backs,
  from the twin's noise base; its own priors and noise weighting) checked on the same held-out
  rows, and ``m3_cv5_inverse_mm``, M3's 5-fold cross-validation over all rows as ``python -m
  jaxcal.bench training`` runs it (that bench trains in float32, this one in float64).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.bench._common import add_real_data_robot, check_real_data_robot, emit, timeit
from jaxcal.data.dataset import from_nico
from jaxcal.data.nico2d import load_2s_runs
from jaxcal.experiments.sessions import leave_one_run_out
from jaxcal.experiments.twin_fit import fit_geometry
from jaxcal.experiments.twin_replay import NOISE_BASE
from jaxcal.models.m1 import M1
from jaxcal.models.train import TrainConfig, cross_validate, fold_of
from jaxcal.refine.aim import RefinedTargets
from jaxcal.refine.data import screen_guess_of, touches_of
from jaxcal.refine.groups import parse_groups
from jaxcal.refine.iterations import forward_errors_mm
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.observe import observe, plausibility
from jaxcal.refine.solve import Refinement
from jaxcal.refine.touch_model import ResidualSettings, TouchModel
from jaxcal.robot import load_nico
from jaxcal.runs.training import nico_grid

#: the groups of the real-data figures unless --params says otherwise
REAL_GROUPS = "default,gains,links"


def _speed(robot, guess, data, groups) -> dict:
    ref = Refinement(TouchModel(robot, guess, groups=groups, settings=ResidualSettings(2.0)))
    init, pri = ref.initial(), ref.prior_arrays()

    def one():
        return jax.block_until_ready(ref.pure(data, init, pri))

    t = time.perf_counter()
    out = one()
    first = time.perf_counter() - t
    steady = timeit(one, repeats=5)
    rng = np.random.default_rng(0)
    n = data.n_rows
    w = np.stack([np.bincount(rng.integers(0, n, n), minlength=n) for _ in range(100)])
    batch = data.with_weight(w)
    axes = jax.tree.map(lambda _: None, data).replace(weight=0)
    vfit = jax.jit(jax.vmap(ref.pure, in_axes=(axes, None, None)))

    def hundred():
        return jax.block_until_ready(vfit(batch, init, pri))

    t = time.perf_counter()
    vout = hundred()
    vfirst = time.perf_counter() - t
    vsteady = timeit(hundred, repeats=3)
    return {
        "fit_rows": n,
        "fit_steps": int(out.steps),
        "fit_converged": bool(out.converged),
        "fit_first_call_s": first,
        "fit_steady_s": steady,
        "fit_compile_s": first - steady,
        "vmap100_first_call_s": vfirst,
        "vmap100_steady_s": vsteady,
        "vmap100_converged": int(np.asarray(vout.converged).sum()),
    }


def _fit(robot, guess, data, groups):
    if np.array_equal(np.asarray(data.q), np.asarray(data.q_goal)):  # fitted to goals
        groups = tuple(g for g in groups if g != "servo_blend")
    ref, fit = fit_with_noise(robot, guess, groups, data, ResidualSettings())
    return ref, fit.theta, bool(fit.converged)


def _inverse(ref, theta, ds, train, test) -> dict:
    """Touch pixel -> C_S through the refined model on the held-out rows, against M1."""
    m = ref.model
    goal_h = np.asarray(m.predict(theta, jnp.asarray(ds.j_s[train]))[1]) - m.pad_radius_m
    press = float(-np.median(goal_h))
    targets = RefinedTargets(m, theta, press_m=press)
    pred = targets(ds.c_r[test])
    err = np.linalg.norm(pred - ds.c_s[test], axis=1) * 1e3
    ours, _ = targets.reach.solve_glass(ds.c_s[test])
    posture = np.median(np.abs(np.rad2deg(ours - ds.j_s[test])), axis=0)
    err_xy = np.linalg.norm(pred[:, :2] - ds.c_s[test, :2], axis=1) * 1e3
    m1 = M1.fit(ds.c_r[train], ds.c_s[train], nico_grid(ds))
    m1_pred = np.asarray(m1(ds.c_r[test]))
    return {
        "real_inverse_mm": float(err.mean()),
        "real_inverse_xy_mm": float(err_xy.mean()),
        "real_inverse_press_mm": press * 1e3,
        "real_inverse_fixed_point_um": float(targets.last_error_m.max() * 1e6),
        "ik_posture_difference_deg": posture.tolist(),
        "m1_same_split_inverse_mm": float(
            np.linalg.norm(m1_pred - ds.c_s[test], axis=1).mean() * 1e3
        ),
        "m1_same_split_inverse_xy_mm": float(
            np.linalg.norm(m1_pred[:, :2] - ds.c_s[test, :2], axis=1).mean() * 1e3
        ),
    }


def _goal_figures(robot, guess, ds, train, test, groups) -> dict:
    """The model to aim with: fitted to the joint goals alone, checked the same way; and the
    inverse through it."""
    ref, theta, conv = _fit(robot, guess, touches_of(ds, train, robot=robot, joints="goal"), groups)
    held = forward_errors_mm(ref.model, theta, touches_of(ds, test, robot=robot, joints="goal"))
    obs = observe(ref, theta, touches_of(ds, train, robot=robot, joints="goal"))
    plaus = plausibility(ref, theta, obs)
    return {
        "real_goal_fit_converged": conv,
        "real_goal_heldout_forward_mm": float(held.mean()),
        "real_goal_params_plausible": plaus["plausible"],
        **_inverse(ref, theta, ds, train, test),
    }


def _baselines(ds) -> dict:
    """The twin's geometry fit and M3, measured here (see the module docstring)."""
    t = time.perf_counter()
    _, geometry = fit_geometry(load_2s_runs(), NOISE_BASE)
    geometry_s = time.perf_counter() - t
    t = time.perf_counter()
    m3 = cross_validate("m3", ds.c_r, ds.c_s, TrainConfig(), grid=nico_grid(ds))
    return {
        "twin_geometry_fit_heldout_mm": geometry["kinematic_test_mean_mm"],
        "twin_geometry_fit_converged": bool(geometry["converged"]),
        "twin_geometry_fit_s": geometry_s,
        "m3_cv5_inverse_mm": m3.mean_err_m * 1e3,
        "m3_cv5_s": time.perf_counter() - t,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench refine", description=__doc__)
    ap.add_argument("--params", default=REAL_GROUPS, help="groups of the real-data fits")
    ap.add_argument("--touches", type=int, default=40, help="rows of the timed fit")
    ap.add_argument("--speed-params", default="default", help="groups of the timed fits")
    add_real_data_robot(ap)
    args = ap.parse_args(argv)
    check_real_data_robot(ap, args.robot)
    jax.config.update("jax_enable_x64", True)
    groups = parse_groups(args.params)
    robot = load_nico()
    ds = from_nico()
    guess = screen_guess_of(ds)
    train = np.array([not s.startswith("random") for s in ds.set])
    test = ~train
    speed_rows = np.flatnonzero(train)[: args.touches]
    speed_groups = parse_groups(args.speed_params)
    figures = _speed(robot, guess, touches_of(ds, speed_rows, robot=robot), speed_groups)
    figures["speed_groups"] = list(speed_groups)
    print(
        f"one {args.touches}-touch fit: {figures['fit_steady_s']:.3f} s steady; 100 vmapped: "
        f"{figures['vmap100_steady_s']:.2f} s"
    )

    ref, theta, conv = _fit(robot, guess, touches_of(ds, train, robot=robot), groups)
    test_data = touches_of(ds, test, robot=robot)
    held = forward_errors_mm(ref.model, theta, test_data)
    # what commanding sees: the goals alone (read-backs taken equal to them)
    goal_only = touches_of(ds, test, robot=robot)
    goal_only = goal_only.replace(q=goal_only.q_goal)
    held_goal = forward_errors_mm(ref.model, theta, goal_only)
    obs = observe(ref, theta, touches_of(ds, train, robot=robot))
    plaus = plausibility(ref, theta, obs)
    folds = fold_of(len(ds), 5, 0)
    cv_err = np.full(len(ds), np.nan)
    cv_plaus = []
    for f in range(5):
        r, th, _ = _fit(robot, guess, touches_of(ds, folds != f, robot=robot), groups)
        cv_err[folds == f] = forward_errors_mm(r.model, th, touches_of(ds, folds == f, robot=robot))
        o = observe(r, th, touches_of(ds, folds != f, robot=robot))
        cv_plaus.append(plausibility(r, th, o))
    loso = leave_one_run_out(ds, ("refine",), log=lambda *_: None, refine_groups=args.params)
    figures.update(
        {
            "groups": list(groups),
            "real_cross_session_forward_mm": loso["refine"]["mean_mm"],
            "real_cross_session_forward_per_run_mm": loso["refine"]["per_session_mm"],
            "real_heldout_converged": conv,
            "real_noise_mm": ref.model.settings.noise_mm,
            "real_heldout_forward_mm": float(held.mean()),
            "real_heldout_forward_median_mm": float(np.median(held)),
            "real_heldout_forward_from_goal_mm": float(held_goal.mean()),
            "real_cv5_forward_mm": float(np.nanmean(cv_err)),
            "real_params_plausible": plaus["plausible"],
            "real_params_max_abs_z": plaus["max_abs_z"],
            "real_params_implausible": plaus["outside_range"] + plaus["beyond_3_sigma"],
            "real_cv5_plausible": [p["plausible"] for p in cv_plaus],
            "real_unidentifiable": obs.unidentifiable(),
            **_goal_figures(robot, guess, ds, train, test, groups),
            "baselines": _baselines(ds),
        }
    )
    print(
        f"real NICO: each run held out in turn {figures['real_cross_session_forward_mm']:.2f} mm, "
        f"held out {figures['real_heldout_forward_mm']:.2f} mm, 5-fold "
        f"{figures['real_cv5_forward_mm']:.2f} mm, plausible {plaus['plausible']}; inverse "
        f"{figures['real_inverse_mm']:.2f} mm (M1 same split "
        f"{figures['m1_same_split_inverse_mm']:.2f} mm); the twin's geometry fit held out "
        f"{figures['baselines']['twin_geometry_fit_heldout_mm']:.2f} mm, M3 5-fold "
        f"{figures['baselines']['m3_cv5_inverse_mm']:.2f} mm"
    )
    emit("refine", figures, extra_versions=("optimistix", "lineax"))
    return 0
