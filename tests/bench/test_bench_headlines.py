"""The headline rows of each benchmark's JSON record (``jaxcal.bench.headlines``): one record per
benchmark shaped as its ``main`` emits it (small, figures from BENCHMARKS.md), the exact rows;
records with parts left out (``--quick``, ``--skip-pybullet``, ``--physics 0``, ``--only``,
``--no-one-process``, ...) give fewer rows and no error; an unknown benchmark; the machine line."""

from __future__ import annotations

import copy

import pytest

from jaxcal.bench.__main__ import BENCHMARKS
from jaxcal.bench.headlines import HEADLINES, headline, machine_line

JOINTS = ("shoulder_z", "shoulder_y", "arm_x", "elbow_y", "wrist_z", "wrist_x")
MACHINE = {
    "platform": "Linux-6.8-x86_64-with-glibc2.39",
    "cpu": "AMD EPYC 7B13",
    "cpu_count": 2,
    "python": "3.11.7",
    "jax_backend": "cpu",
    "jax_devices": ["cpu"],
    "xla_flags": "--xla_cpu_use_fusion_emitters=false",
    "x64": False,
}
VERSIONS = {"jax": "0.10.2", "jaxlib": "0.10.2", "mujoco": "4.0.1", "numpy": "2.2.6"}


def record(name: str, **figures) -> dict:
    """As ``jaxcal.bench._common.emit`` prints it."""
    head = {"benchmark": name, "utc": "2026-12-18T10:11:12Z", "machine": MACHINE}
    return {**head, "versions": VERSIONS, **figures}


def per_joint(*values) -> dict:
    return dict(zip(JOINTS, values))


def without(rec: dict, *paths: str) -> dict:
    """A deep copy of ``rec`` without the keys at ``paths`` ("a/b")."""
    out = copy.deepcopy(rec)
    for path in paths:
        *parents, last = path.split("/")
        d = out
        for k in parents:
            d = d[k]
        del d[last]
    return out


# -- kinematics: bench_fk, bench_ik, bench_pybullet and the ratios of main ---------------------


def fk_part(us: dict[int, tuple[float, float]], jac: tuple[float, float]) -> dict:
    """``bench_fk``: per batch (chain, MJX) us per configuration; the Jacobian at the largest."""
    big = max(us)
    out = {}
    for i, method in enumerate(("chain", "mjx")):
        row = {}
        for b, v in us.items():
            row[f"fk_batch{b}_us_per_config"] = v[i]
            row[f"fk_batch{b}_compile_s"] = 0.05 * (i + 1)
        row[f"fk_jac_batch{big}_us_per_config"] = jac[i]
        out[method] = row
    out["chain_speedup_vs_mjx_batch_large"] = us[big][1] / us[big][0]
    out["chain_speedup_vs_mjx_batch1"] = us[1][1] / us[1][0]
    out["default_method"] = "chain"
    return out


def ik_part(n: int, rates: dict[int, float]) -> dict:
    return {
        "n_targets": n,
        "success_rate": 0.9997,
        "residual_mean_mm": 0.0022,
        "residual_p95_mm": 0.0075,
        "residual_max_mm": 0.84,
        "reported_vs_recomputed_max_mm": 1.2e-6,
        "iterations_mean": 3.4,
        "iterations_max": 48,
        "limit_violations": 0.0,
        **{f"solves_per_s_batch{b}": v for b, v in rates.items()},
    }


PYBULLET = {
    "available": True,
    "n_targets": 10_000,
    "settings": "maxNumIterations=300, residualThreshold=1e-4, link endeffector, no limits",
    "success_rate": 0.65,
    "residual_mean_mm": 0.74,
    "residual_p95_mm": 4.4,
    "residual_max_mm": 14.6,
    "limit_violations": 0.009,
    "solves_per_s": 1294.2,
}
KINEMATICS = record(
    "kinematics",
    fk=fk_part({1: (7.1, 128.0), 100: (0.51, 2.4), 10_000: (0.052, 1.63)}, (0.32, 12.4)),
    ik=ik_part(10_000, {1000: 270_123.0, 1: 3630.4}),
    pybullet=PYBULLET,
    ratio_jaxcal_over_pybullet_batch1000=208.7,
    ratio_jaxcal_over_pybullet_batch1=2.806,
)
KINEMATICS_ROWS = [
    ("FK batch 1, chain", "7.1 us (MJX 128 us, 18x)"),
    ("FK batch 10,000, chain", "0.052 us (MJX 1.63 us, 31.3x)"),
    ("IK success < 0.1 mm", "99.97 % of 10,000 (PyBullet 65.00 % of 10,000)"),
    ("IK residual mean/p95/max", "0.0022 / 0.0075 / 0.84 mm (PyBullet 0.74 / 4.4 / 14.6 mm)"),
    ("IK limit violations", "0.00 % (PyBullet 0.90 %)"),
    ("IK batch 1", "3,630 solves/s (PyBullet 1,290/s, 2.81x)"),
    ("IK batch 1,000", "270,000 solves/s (209x PyBullet)"),
]
# --quick: FK at batch 1 only, 200 targets (the IK batch clipped to 200), the batch-1000 ratio null
KINEMATICS_QUICK = record(
    "kinematics",
    fk=fk_part({1: (7.4, 130.0)}, (0.9, 20.0)),
    ik=ik_part(200, {200: 51_000.0, 1: 3100.0}),
    pybullet={**PYBULLET, "n_targets": 200},
    ratio_jaxcal_over_pybullet_batch1000=None,
    ratio_jaxcal_over_pybullet_batch1=2.4,
)
# on a GPU: --targets 100000 --ik-batches 1000,10000,100000 --skip-pybullet
KINEMATICS_GPU = record(
    "kinematics",
    fk=fk_part({1: (30.0, 90.0), 100: (0.3, 1.0), 10_000: (0.003, 0.01)}, (0.01, 0.2)),
    ik=ik_part(100_000, {1000: 2.1e6, 10_000: 9.5e6, 100_000: 1.234e7, 1: 900.0}),
    pybullet={"available": False, "reason": "--skip-pybullet"},
)


# -- twin_fidelity -------------------------------------------------------------------------------


def joint_diffs(ks_mean: float) -> dict:
    out = {"real_median_abs": per_joint(0.2, 0.5, 0.8, 0.5, 0.9, 0.0)}
    for key in ("", "_z_from_table"):
        out[f"twin_median_abs{key}"] = per_joint(0.1, 0.4, 0.7, 0.4, 0.1, 0.1)
        out[f"ks_statistic{key}"] = per_joint(0.15, 0.68, 0.27, 0.92, 0.31, 0.24)
        out[f"ks_mean{key}"] = ks_mean + 0.08 * bool(key)
    return out


TWIN = record(
    "twin_fidelity",
    profile_id="9bef03c51984",
    replay_2s={
        "fitted_mean_mm": 4.11,
        "heldout_mean_mm": 4.55,
        "heldout_median_mm": 4.11,
        "misses_fitted": 0,
        "misses_heldout": 0,
        "band_heldout_mean_mm": 4.0,
    },
    real_repeatability_2s={
        "pairs": 24,
        "mean_mm": 3.84,
        "median_mm": 2.33,
        "max_mm": 14.9,
        "pairs_within_one_session": 6,
    },
    heldout_mean_mm_screen_relocated_per_session=4.09,
    m1_paper_style_mm={"real": 8.3, "twin_replay": 7.4, "paper_m1_mm": 11.5},
    per_row_diff_correlation_2s=per_joint(0.04, 0.81, -0.52, 0.59, -0.13, 0.2),
    joint_median_abs_diff_2s_nico_deg={
        "twin": per_joint(0.19, 0.5, 0.67, 0.44, 0.04, 0.08),
        "real": per_joint(0.21, 0.48, 0.77, 0.45, 0.04, 0.03),
        "within_0.3": True,
    },
    joint_diffs_1second=joint_diffs(0.43),
    joint_diffs_3seconds=joint_diffs(0.48),
    profile_kinematics_mm={
        "real_readbacks_fitted": 9.2,
        "twin_contacts_fitted": 4.11,
        "real_readbacks_heldout": 8.8,
        "twin_contacts_heldout": 4.55,
    },
    wall_s=61.0,
)
TWIN_ROWS = [
    ("replay 2 s, fitted rows", "4.11 mm"),
    ("replay 2 s, held out", "4.55 mm (median 4.11 mm, <= 4 mm: not met)"),
    ("replay misses", "0 fitted + 0 held out"),
    ("real NICO vs itself", "3.84 mm mean (median 2.33 mm, 24 pairs)"),
    ("2-s joint medians", "within +-0.3 NICO deg: met"),
    ("KS mean, 1 s / 3 s", "0.43 / 0.48"),
    ("M1 paper-style, real", "8.3 mm (twin 7.4 mm, paper 11.5 mm)"),
    ("held out, screen per session", "4.09 mm"),
]
# no pairs of rows with the same goals: _repeatability's figures are None
TWIN_NO_PAIRS = {
    **TWIN,
    "real_repeatability_2s": {
        "pairs": 0,
        "mean_mm": None,
        "median_mm": None,
        "max_mm": None,
        "pairs_within_one_session": 0,
    },
}


# -- calibration: figures_of per duration, PAPER_M1 ----------------------------------------------


def error_stats(mean: float, std: float) -> dict:
    """As ``jaxcal.experiments.metrics.error_stats``."""
    quadrant = {"mean_mm": mean, "std_mm": std, "n": 30}
    return {
        "mean_mm": mean,
        "std_mm": std,
        "median_mm": mean * 0.9,
        "p95_mm": mean * 2,
        "max_mm": mean * 3,
        "per_quadrant": {q: dict(quadrant) for q in ("Q1", "Q2", "Q3", "Q4")},
    }


def calibration_run(mean, std, grid, true_mean, misses, wall) -> dict:
    def metric(m, g):
        return {"all": error_stats(m, std), "random": error_stats(m, std), "grid": g}

    return {
        "touches": 250,
        "misses": misses,
        "height_misses": 0,
        "located_metric": metric(mean, {"mean_mm": grid, "n": 36}),
        "true_metric": metric(true_mean, {"mean_mm": grid + 0.1, "n": 36}),
        "wall_s": wall,
    }


PAPER_M1 = {
    "source": "Gavura et al., Table 1 (2 s, random targets per quadrant) and Sec. 4.1 (grid)",
    "per_quadrant_2s_mm": {
        "Q1": [7.8, 4.5],
        "Q2": [10.0, 2.7],
        "Q3": [14.6, 5.3],
        "Q4": [13.4, 6.6],
    },
    "mean_2s_mm": [11.5, 5.8],
    "grid_mean_mm": {"1": 21.6, "2": 11.7},
}
CALIBRATION = record(
    "calibration",
    profile_id="9bef03c51984",
    m1_on_twin={
        "1s": calibration_run(5.1, 3.1, 5.0, 5.2, 5, 70.1),
        "2s": calibration_run(6.7, 3.9, 6.8, 6.9, 4, 75.3),
        "3s": calibration_run(5.7, 3.3, 6.3, 5.8, 6, 80.0),
    },
    paper_m1=PAPER_M1,
)
CALIBRATION_ROWS = [
    ("M1 at 1 s", "5.1 +- 3.1 mm (grid 5 mm, misses 5/250, paper grid 21.6 mm)"),
    (
        "M1 at 2 s",
        "6.7 +- 3.9 mm (grid 6.8 mm, misses 4/250, paper 11.5 +- 5.8 mm, paper grid 11.7 mm)",
    ),
    ("M1 at 3 s", "5.7 +- 3.3 mm (grid 6.3 mm, misses 6/250)"),
    ("M1, true pixel pitch", "1 s: 5.2, 2 s: 6.9, 3 s: 5.8 mm"),
    ("wall", "1 s: 70.1, 2 s: 75.3, 3 s: 80 s"),
]
CALIBRATION_3S = {**CALIBRATION, "m1_on_twin": {"3s": CALIBRATION["m1_on_twin"]["3s"]}}


# -- training, predictor, paper ------------------------------------------------------------------


def training_model(err, first, scan, loop) -> dict:
    return {
        "cv_heldout_err_mm": err,
        "scan_vmap_first_call_s": first,
        "scan_vmap_cv_s": scan,
        "python_loop_cv_s": loop,
        "python_loop_first_fold_s": loop / 4,
        "speedup": loop / scan,
    }


CONFIG = {"epochs": 200, "batch": 16, "lr": 1e-3, "b1": 0.9, "b2": 0.999, "eps": 1e-7, "folds": 5}
TRAINING = record(
    "training",
    rows=245,
    config=CONFIG,
    quick=False,
    m2=training_model(5.1, 3.0, 0.127, 7.6),
    m3=training_model(4.5, 2.2, 0.134, 7.7),
)
TRAINING_ROWS = [
    ("schedule", "200 epochs (batch 16, 5 folds, 245 rows)"),
    ("M2 CV, scan + vmap", "0.127 s (Python loop 7.6 s, 59.8x)"),
    ("M2 first call", "3 s"),
    ("M2 held-out error", "5.1 mm"),
    ("M3 CV, scan + vmap", "0.134 s (Python loop 7.7 s, 57.5x)"),
    ("M3 first call", "2.2 s"),
    ("M3 held-out error", "4.5 mm"),
]
TRAINING_QUICK = {**TRAINING, "config": {**CONFIG, "epochs": 2}, "quick": True}


def predictor_model(one, batch, eager) -> dict:
    return {
        "jit_one_us": one,
        "jit_batch1000_us": batch,
        "eager_one_us": eager,
        "checked_one_us": one + 6.0,
        "checked_batch_n": 912,
        "checked_batch_us": batch * 2,
    }


PREDICTOR = record(
    "predictor",
    m1=predictor_model(19.5, 67.6, 69.0),
    m2=predictor_model(11.0, 112.9, 6536.2),
    m3=predictor_model(7.7, 146.5, 5384.0),
)
PREDICTOR_ROWS = [
    ("M1 one touch, jit", "19.5 us (eager 69 us, checked 25.5 us)"),
    ("M1 1,000 touches, jit", "67.6 us"),
    ("M2 one touch, jit", "11 us (eager 6,540 us, checked 17 us)"),
    ("M2 1,000 touches, jit", "113 us"),
    ("M3 one touch, jit", "7.7 us (eager 5,380 us, checked 13.7 us)"),
    ("M3 1,000 touches, jit", "146 us"),
]
PAPER = record(
    "paper",
    wall_s=91.3,
    target_s=120.0,
    workers=2,
    twin_mean_mm={"M1": 7.0, "M2": 3.3, "M3": 3.2},
    twin_m1_by_duration_mm={"1s": 7.9, "2s": 4.3, "3s": 7.2},
    replay_mean_mm={"m1": 5.4, "m2": 5.3, "m3": 4.6},
    baseline_one_process_wall_s=122.4,
    same_figures_as_baseline=True,
    baseline_tree_wall_s=112.2,
    baseline_tree_max_diff_mm=0.0123,
)
PAPER_ROWS = [
    ("wall", "91.3 s (2 workers, target <= 120 s: met)"),
    ("one process", "122 s (same figures: yes)"),
    ("baseline checkout", "112 s (largest difference 0.0123 mm)"),
    ("twin Table 1 mean", "M1: 7, M2: 3.3, M3: 3.2 mm"),
    ("twin M1 by duration", "1 s: 7.9, 2 s: 4.3, 3 s: 7.2 mm"),
    ("real 2-s replay mean", "M1: 5.4, M2: 5.3, M3: 4.6 mm"),
]


# -- refine, relocate ----------------------------------------------------------------------------

REFINE = record(
    "refine",
    fit_rows=40,
    fit_steps=39,
    fit_converged=True,
    fit_first_call_s=7.0,
    fit_steady_s=0.0172,
    fit_compile_s=6.98,
    vmap100_first_call_s=18.9,
    vmap100_steady_s=4.4,
    vmap100_converged=100,
    speed_groups=["joint_offset", "fingertip", "screen_position", "screen_rotation"],
    groups=["joint_offset", "fingertip", "joint_gain_error", "body_offset"],
    real_heldout_converged=True,
    real_noise_mm=2.9,
    real_heldout_forward_mm=3.69,
    real_heldout_forward_median_mm=3.13,
    real_heldout_forward_from_goal_mm=6.77,
    real_cv5_forward_mm=3.5,
    real_params_plausible=True,
    real_params_max_abs_z=1.83,
    real_params_implausible=[],
    real_cv5_plausible=[True, True, True, True, True],
    real_unidentifiable=["screen_position[2]"],
    real_goal_fit_converged=True,
    real_goal_heldout_forward_mm=4.55,
    real_goal_params_plausible=True,
    real_inverse_mm=6.58,
    real_inverse_xy_mm=5.21,
    real_inverse_press_mm=2.1,
    real_inverse_fixed_point_um=0.4,
    ik_posture_difference_deg=[4.6, 8.4, 5.0, 6.1, 7.2, 5.5],
    m1_same_split_inverse_mm=5.59,
    m1_same_split_inverse_xy_mm=5.53,
    baselines={"twin_geometry_fit_heldout_mm": 4.4, "m3_cv5_inverse_mm": 4.6, "note": "..."},
)
REFINE_ROWS = [
    ("one fit", "0.0172 s (first call 7 s, 40 touches, 39 steps)"),
    ("100 fits, one vmap", "4.4 s (first call 18.9 s, 100/100 converged)"),
    ("real, held out", "3.69 mm (median 3.13 mm)"),
    ("real, 5-fold", "3.5 mm"),
    ("parameters plausible", "yes (largest 1.8 sigma, folds 5/5)"),
    ("fed the goals alone", "6.77 mm"),
    ("fitted to the goals", "4.55 mm"),
    ("px -> C_S, 3-D / x-y", "6.58 / 5.21 mm (M1 5.59 / 5.53 mm)"),
]


def relocate_curve(start: float, goal: dict) -> dict:
    """``relocation_curve``: each transform's mean falling by 0.2 mm per touch count."""
    ks = [3, 4, 6, 10, 15, 20]
    kinds = ("rigid", "similarity", "affine", "session_affine")
    curve = {
        t: {str(k): {"mean_mm": start + i - 0.2 * j, "sessions_mm": []} for j, k in enumerate(ks)}
        for i, t in enumerate(kinds)
    }
    return {"touches": ks, "curve": curve, "touches_for_goal": goal}


def relocate_means(relocated, none, rigid3, affine, all_rows, best) -> dict:
    """``summarise`` of ``relocate``: the session means of every figure."""
    means = {
        "relocated": relocated,
        "no_relocation": none,
        "rigid3": rigid3,
        "rigid3_touch": rigid3 + 1.0,
        "session_affine": affine,
        "relocated_k4": relocated - 0.5,
        "relocated_k5": relocated - 0.7,
        "relocated_all_rows": all_rows,
        "session_affine_loo": affine + 0.6,
        "rigid3_best_triple": best,
    }
    out = {f"{k}_mean_mm": v for k, v in means.items()}
    by = {f"{k}_mean_mm": v for k, v in means.items()}
    return {"training": {"epochs": 200}, **out, "by_duration": {"1second": by, "3seconds": by}}


SESSIONS = ["1second/grid", "1second/random_ne", "3seconds/random_sw"]
RELOCATE = record(
    "relocate",
    model="m4",
    n_sessions=9,
    session_names=SESSIONS,
    **relocate_means(12.5, 31.9, 11.9, 7.4, 10.5, 10.3),
    goal_mm=8.0,
    goal_met=False,
    height="not fitted: the 1-s and 3-s sessions record no target z",
    sessions=[{"name": s, "n": 24, "relocated_mm": 12.0} for s in SESSIONS],
    kinds={
        "m3": {
            **relocate_means(12.2, 30.7, 12.4, 7.4, 10.6, 10.4),
            "sessions": [],
            "curve": relocate_curve(10.2, {"affine": 18, "session_affine": None}),
        }
    },
    curve=relocate_curve(10.0, {"rigid": None, "affine": 15, "session_affine": 18}),
    wall_s=439.0,
)
RELOCATE_ROWS = [
    ("re-located from 3 touches", "M4: 12.5, M3: 12.2 mm (goal <= 8 mm: not met)"),
    ("no re-location", "M4: 31.9, M3: 30.7 mm"),
    ("session affine (floor)", "M4: 7.4, M3: 7.4 mm"),
    ("rigid, 3 / 6 / 10 / 20 touches", "M4: 10 / 9.6 / 9.4 / 9, M3: 10.2 / 9.8 / 9.6 / 9.2 mm"),
    (
        "affine (prior), 3 / 6 / 10 / 20 touches",
        "M4: 12 / 11.6 / 11.4 / 11, M3: 12.2 / 11.8 / 11.6 / 11.2 mm",
    ),
    (
        "session's own affine, 3 / 6 / 10 / 20 touches",
        "M4: 13 / 12.6 / 12.4 / 12, M3: 13.2 / 12.8 / 12.6 / 12.2 mm",
    ),
    ("touches for the goal", "M4: 15 (affine), M3: 18 (affine) (of 3-20)"),
    ("sessions", "9 (wall 439 s)"),
]


# -- faults, load, fleet -------------------------------------------------------------------------


def fault_row(name: str, trials: int, survived: int, shift: float | None, changed=0) -> dict:
    """``run_row``: ``max_shift_px`` only where a trial returned (not where all raised)."""
    row = {"row": name, "trials": trials, "survived": survived, "lost": 0, "hangs": 0}
    row["changed"] = changed
    row["notes"] = [f"touch {k}: retried (40 s)" for k in range(trials)]
    return row if shift is None else {**row, "max_shift_px": shift}


FAULTS = record(
    "faults",
    rows=[
        fault_row("bus/reply-lost", 2, 2, 0.0),
        fault_row("bus/overload", 2, 1, 41.0, changed=3),
        fault_row("touch/ghost", 2, 2, 0.0),
        fault_row("touch/unplug", 2, 0, None),
        fault_row("process/kill-9", 20, 20, 0.0),
        fault_row("disk/model-full", 2, 2, 0.0),
    ],
    all_survived=False,
    wall_s=2700.0,
    reference_touches={"bus": 13, "evdev": 13, "twin": 13},
)
FAULTS_ROWS = [
    ("fault rows", "6 (bus 2, touch 2, process 1, disk 1)"),
    ("survived", "27/30 trials"),
    ("lost touches", "0"),
    ("touches landed elsewhere", "3"),
    ("hangs", "0"),
    ("largest touch shift", "41 px"),
    ("all survived", "no (bus/overload 1/2, touch/unplug 0/2)"),
    ("wall", "2,700 s"),
]
# --only with a prefix no row has: no rows, no reference run
FAULTS_NONE = record("faults", rows=[], all_survived=True, wall_s=0.0123, reference_touches={})


def mark(t: float, rss: float, peak: float) -> dict:
    return {"t_s": t, "rss_mib": rss, "peak_rss_mib": peak}


def load_record(touches: int, first: int, per_first: float, per_all: float) -> dict:
    resume = {"rc": 0, "first_touch_s": 21.0, "at_first": mark(180.0, 737.2, 841.0)}
    return record(
        "load",
        touches=touches,
        first=first,
        fresh={"rc": -9, "first_touch_s": 20.1, "at_first": mark(300.2, 700.1, 800.2)},
        resume={**resume, "at_last": mark(3000.0, 757.4, 841.0), "total_s": 3010.0},
        resume_finished={**resume, "at_last": mark(2900.0, 760.0, 845.0), "total_s": 2901.0},
        replay={
            "before_first_touch_s": 20.0,
            f"s_per_touch_over_first_{first}": per_first,
            f"s_per_touch_over_all_{touches}": per_all,
            "growth_ratio": per_all / per_first,
            "resume_of_the_killed_run_catch_up_s": 180.0,
        },
        files={
            "journal_records": 82_653,
            "journal_touch_records": touches + 4,
            "journal_mib": 17.7,
            "journal_read_s": 2.1,
            "dataset_rows": touches + 4,
            "recording_mib": 6.3,
            "recording_touch_rows": touches - 2000,
            "recording_miss_rows": 2004,
            "recording_rows": touches + 4,
        },
        wall_s=3420.0,
    )


LOAD = load_record(10_000, 1000, 0.157, 0.133)
LOAD_ROWS = [
    ("touches", "10,000 (killed after 1,000, resumed)"),
    ("memory at touch 1,000", "737 MiB (peak 841 MiB)"),
    ("memory at touch 10,000", "757 MiB (peak 841 MiB)"),
    ("replay per touch, first 1,000", "157 ms"),
    ("replay per touch, all 10,000", "133 ms (growth 0.85)"),
    ("journal", "82,653 records (10,004 touches, 17.7 MiB)"),
    ("dataset / recording rows", "10,004 / 10,004"),
    ("wall", "3,420 s"),
]


def held_out(mean, median, p95, worst, robots) -> dict:
    return {
        "robots": robots,
        "mean_mm": mean,
        "median_mm": median,
        "p95_mm": p95,
        "worst_mm": worst,
    }


KINEMATIC_FLEET = {
    "robots": 1000,
    "touches": 40,
    "held_out_touches": 20,
    "noise_mm": 1.49,
    "robots_short_of_touches": 0,
    "generate_s": 16.0,
    "first_call_s": 137.7,
    "steady_s": 94.8,
    "steady_runs_s": [92.6, 97.0],
    "robots_per_s": 10.54,
    "converged": 1000,
    "steps_max": 58,
    "held_out": held_out(2.33, 2.28, 3.05, 5.36, 1000),
    "parameter_errors": {"joint_offset_rms_deg": [1.5, 1.43, 0.7, 1.43, 0.91, 1.41]},
    "one_device_check": None,
    "noise_source": "touches from the profiles' kinematics plus Gaussian noise of 1.490 mm",
}
FLEET = record(
    "fleet",
    devices=1,
    platform="cpu",
    groups=["joint_offset", "joint_gain_error", "body_offset"],
    linear_solver="qr",
    guess="one screen guess for the fleet (the scene's); each robot's screen fitted",
    physics_vs_kinematic={"ks_statistic": 0.187, "ks_pvalue": 0.2012, "median_ratio": 1.027},
    physics={
        "robots": 32,
        "severities": [0.3, 1.7],
        "touches_per_robot": [60, 49],
        "collect_s": 325.0,
        "fit_s": 48.0,
        "converged": 32,
        "noise_mm_median": 1.49,
        "held_out": held_out(2.44, 2.22, 3.68, 4.29, 32),
    },
    kinematic=KINEMATIC_FLEET,
)
FLEET_ROWS = [
    ("kinematic fleet", "1,000 robots x 40 touches (noise 1.49 mm)"),
    ("fit, steady", "94.8 s = 10.5 robots/s (first call 138 s)"),
    ("converged", "1,000/1,000 kinematic, 32/32 physics"),
    ("held out, kinematic", "2.33 mm mean (median 2.28 mm, p95 3.05 mm, worst 5.36 mm)"),
    ("physics fleet", "32 robots (collect 325 s, fit 48 s, noise 1.49 mm)"),
    ("held out, physics", "2.44 mm mean (median 2.22 mm, p95 3.68 mm, worst 4.29 mm)"),
    ("KS physics vs kinematic", "D = 0.187, p = 0.2"),
    ("devices", "1 cpu"),
]
# --physics 0 on 8 GPUs: no physics fleet, no KS test; the one-device check
FLEET_GPU = record(
    "fleet",
    devices=8,
    platform="gpu",
    groups=FLEET["groups"],
    linear_solver="qr",
    guess=FLEET["guess"],
    kinematic={
        **KINEMATIC_FLEET,
        "one_device_check": {
            "robots": 32,
            "devices": 8,
            "max_abs_diff": {"joint_offset": 1.2e-10, "screen_position": 3.4e-11},
            "noise_max_abs_diff_mm": 1e-12,
        },
    },
)


def startup_run(wall, compilations, hits, peak) -> dict:
    return {"wall_s": wall, "compilations": compilations, "cache_hits": hits, "peak_rss_mb": peak}


STARTUP = record(
    "startup",
    startup={
        "this": {"import_jax_s": 4.21, "import_jaxcal_s": 0.084, "cli_help_s": 0.31},
        "baseline": {"import_jax_s": 4.19, "import_jaxcal_s": 5.52, "cli_help_s": 8.1},
    },
    main_job={
        "this": {"first": startup_run(41.2, 24, 0, 930.4), "second": startup_run(22.5, 0, 24, 925)},
        "baseline": {
            "first": startup_run(65.1, 151, 0, 1112),
            "second": startup_run(63.0, 151, 0, 1109),
        },
    },
    table1_max_diff_mm=0.0,
)
STARTUP_ROWS = [
    ("import jax / jaxcal", "4.21 / 0.084 s (before 4.19 / 5.52 s)"),
    ("jaxcal --help", "0.31 s (before 8.1 s)"),
    ("main job, first run", "41.2 s (24 compilations, before 65.1 s, 151 compilations)"),
    ("main job, second run", "22.5 s (24 cache hits, before 63 s)"),
    ("main job, peak memory", "930 MB (before 1,112 MB)"),
    ("Table 1 vs before", "largest difference 0.0e+00 mm"),
]


def move_figures(ms, sim_ms, us, mj_us) -> dict:
    return {
        "ms_per_move": ms,
        "ms_per_sim_s": sim_ms,
        "us_per_step": us,
        "mj_step_us_per_step": mj_us,
    }


TWIN_MOVE = record(
    "twin_move",
    current={
        "all": move_figures(17.3, 5.5, 11.07, 8.77),
        "touch": {"ms_per_move": 19.1},
        "air": {"ms_per_move": 16.4},
    },
    baseline={"all": move_figures(22.4, 7.1, 14.29, 9.46)},
    speedup={"ms_per_move": 1.2948},
    same_touches=True,
)
TWIN_MOVE_ROWS = [
    ("2-s move", "17.3 ms (before 22.4 ms, 1.3x, same touches: yes)"),
    ("touching / in the air", "19.1 / 16.4 ms"),
    ("per simulated second", "5.5 ms (before 7.1 ms)"),
    ("per step", "11.1 us (mj_step 8.77 us, before 14.3 us)"),
]


# -- the tests -----------------------------------------------------------------------------------

FULL = {
    "kinematics": (KINEMATICS, KINEMATICS_ROWS),
    "twin_fidelity": (TWIN, TWIN_ROWS),
    "calibration": (CALIBRATION, CALIBRATION_ROWS),
    "training": (TRAINING, TRAINING_ROWS),
    "predictor": (PREDICTOR, PREDICTOR_ROWS),
    "paper": (PAPER, PAPER_ROWS),
    "refine": (REFINE, REFINE_ROWS),
    "relocate": (RELOCATE, RELOCATE_ROWS),
    "faults": (FAULTS, FAULTS_ROWS),
    "load": (LOAD, LOAD_ROWS),
    "fleet": (FLEET, FLEET_ROWS),
    "startup": (STARTUP, STARTUP_ROWS),
    "twin_move": (TWIN_MOVE, TWIN_MOVE_ROWS),
}


@pytest.mark.parametrize("name", FULL)
def test_a_full_record_gives_its_headline_rows(name):
    rec, rows = FULL[name]
    assert rec["benchmark"] == name
    assert headline(rec) == rows
    assert 3 <= len(rows) <= 8


def test_every_registered_benchmark_has_a_headline():
    assert set(HEADLINES) == set(BENCHMARKS) == set(FULL)


PARTIAL = {
    "startup, no baseline, no main job": (
        record("startup", startup={"this": STARTUP["startup"]["this"]}),
        [("import jax / jaxcal", "4.21 / 0.084 s"), ("jaxcal --help", "0.31 s")],
    ),
    "kinematics --quick": (
        KINEMATICS_QUICK,
        [
            ("FK batch 1, chain", "7.4 us (MJX 130 us, 17.6x)"),
            ("IK success < 0.1 mm", "99.97 % of 200 (PyBullet 65.00 % of 200)"),
            (
                "IK residual mean/p95/max",
                "0.0022 / 0.0075 / 0.84 mm (PyBullet 0.74 / 4.4 / 14.6 mm)",
            ),
            ("IK limit violations", "0.00 % (PyBullet 0.90 %)"),
            ("IK batch 1", "3,100 solves/s (PyBullet 1,290/s, 2.4x)"),
            ("IK batch 200", "51,000 solves/s"),
        ],
    ),
    "kinematics on a GPU, --skip-pybullet": (
        KINEMATICS_GPU,
        [
            ("FK batch 1, chain", "30 us (MJX 90 us, 3x)"),
            ("FK batch 10,000, chain", "0.003 us (MJX 0.01 us, 3.33x)"),
            ("IK success < 0.1 mm", "99.97 % of 100,000"),
            ("IK residual mean/p95/max", "0.0022 / 0.0075 / 0.84 mm"),
            ("IK limit violations", "0.00 %"),
            ("IK batch 1", "900 solves/s"),
            ("IK batch 1,000", "2.1 M solves/s"),
            ("IK batch 100,000", "12.3 M solves/s"),
        ],
    ),
    "twin_fidelity, no repeated goals": (
        TWIN_NO_PAIRS,
        [row for row in TWIN_ROWS if row[0] != "real NICO vs itself"],
    ),
    "calibration --durations 3": (
        CALIBRATION_3S,
        [CALIBRATION_ROWS[2], ("M1, true pixel pitch", "3 s: 5.8 mm"), ("wall", "3 s: 80 s")],
    ),
    "training --quick": (
        TRAINING_QUICK,
        [("schedule", "2 epochs (batch 16, 5 folds, 245 rows, quick run)"), *TRAINING_ROWS[1:]],
    ),
    "paper --no-one-process": (
        without(
            PAPER,
            "baseline_one_process_wall_s",
            "same_figures_as_baseline",
            "baseline_tree_wall_s",
            "baseline_tree_max_diff_mm",
        ),
        [row for row in PAPER_ROWS if row[0] not in ("one process", "baseline checkout")],
    ),
    "refine, a record cut short (speed figures only)": (
        {k: v for k, v in REFINE.items() if not k.startswith(("real", "m1", "baselines"))},
        REFINE_ROWS[:2],
    ),
    "relocate --compare ''": (
        {**RELOCATE, "kinds": {}},
        [
            ("re-located from 3 touches", "M4: 12.5 mm (goal <= 8 mm: not met)"),
            ("no re-location", "M4: 31.9 mm"),
            ("session affine (floor)", "M4: 7.4 mm"),
            ("rigid, 3 / 6 / 10 / 20 touches", "M4: 10 / 9.6 / 9.4 / 9 mm"),
            ("affine (prior), 3 / 6 / 10 / 20 touches", "M4: 12 / 11.6 / 11.4 / 11 mm"),
            ("session's own affine, 3 / 6 / 10 / 20 touches", "M4: 13 / 12.6 / 12.4 / 12 mm"),
            ("touches for the goal", "M4: 15 (affine) (of 3-20)"),
            ("sessions", "9 (wall 439 s)"),
        ],
    ),
    "faults --only nothing": (FAULTS_NONE, [("wall", "0.0123 s")]),
    "faults, a record from before the changed count": (
        {**FAULTS, "rows": [{k: r[k] for k in r if k != "changed"} for r in FAULTS["rows"]]},
        [row for row in FAULTS_ROWS if row[0] != "touches landed elsewhere"],
    ),
    "faults, a row without shifts": (
        {**FAULTS, "rows": FAULTS["rows"][3:4]},
        [
            ("fault rows", "1 (touch 1)"),
            ("survived", "0/2 trials"),
            ("lost touches", "0"),
            ("touches landed elsewhere", "0"),
            ("hangs", "0"),
            ("all survived", "no (touch/unplug 0/2)"),
            ("wall", "2,700 s"),
        ],
    ),
    "load --touches 200 --first 60": (
        load_record(200, 60, 0.084, 0.079),
        [
            ("touches", "200 (killed after 60, resumed)"),
            ("memory at touch 60", "737 MiB (peak 841 MiB)"),
            ("memory at touch 200", "757 MiB (peak 841 MiB)"),
            ("replay per touch, first 60", "84 ms"),
            ("replay per touch, all 200", "79 ms (growth 0.94)"),
            ("journal", "82,653 records (204 touches, 17.7 MiB)"),
            ("dataset / recording rows", "204 / 204"),
            ("wall", "3,420 s"),
        ],
    ),
    "load, no memory marks": (
        without(LOAD, "resume/at_first", "resume/at_last"),
        [row for row in LOAD_ROWS if not row[0].startswith("memory")],
    ),
    "fleet --physics 0 on 8 GPUs": (
        FLEET_GPU,
        [
            *FLEET_ROWS[:2],
            ("converged", "1,000/1,000 kinematic"),
            FLEET_ROWS[3],
            ("devices", "8 gpu (one device: within 1.2e-10)"),
        ],
    ),
}


@pytest.mark.parametrize("case", PARTIAL)
def test_parts_left_out_leave_their_rows_out(case):
    rec, rows = PARTIAL[case]
    assert headline(rec) == rows


@pytest.mark.parametrize("name", sorted(HEADLINES))
def test_no_figure_is_made_up_for_a_bare_record(name):
    assert headline({"benchmark": name}) == []
    assert headline(record(name, wrong={"shape": [1, 2]})) == []


@pytest.mark.parametrize("name", ["nope", None])
def test_an_unknown_benchmark_gets_one_row(name):
    rec = {"benchmark": name} if name else {}
    assert headline(rec) == [("figures", f"no headline defined for {name}")]


def test_machine_line():
    line = "cpu AMD EPYC 7B13 (2 cores), 1 device, jax 0.10.2, 2026-12-18"
    assert machine_line(KINEMATICS) == line
    assert machine_line(without(KINEMATICS, "utc")) == line.removesuffix(", 2026-12-18")
    gpu = {**MACHINE, "jax_backend": "gpu", "jax_devices": ["NVIDIA H100 80GB HBM3"] * 8}
    rec = {**FLEET_GPU, "machine": gpu, "utc": "2026-12-19T01:02:03Z"}
    assert machine_line(rec) == "gpu NVIDIA H100 80GB HBM3, 8 devices, jax 0.10.2, 2026-12-19"
    assert machine_line({"benchmark": "fleet"}) == "machine not recorded"
