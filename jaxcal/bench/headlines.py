"""The headline figures of a benchmark's JSON record (the last stdout line of ``python -m
jaxcal.bench NAME``) as short (label, value-with-unit) rows, for the summary table and the
generated tables of BENCHMARKS.md; and a one-line description of the machine that ran it.

A row's value is a spec, ``"main | extra | extra"``, shown ``main (extra, extra)``; its figures
are ``<path/in/the/record>`` or ``<path:style>`` (:data:`STYLES`; by default 3 significant
digits, counts exactly). A figure the run left out (``--quick``, ``--only``, ``--physics 0``, ...)
drops its part, or its row where it is in the main part: no number is defaulted. No jax here.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable

from jaxcal.bench._specs import (
    Specs,
    _duration,
    _ends,
    _expand,
    _filler,
    _getter,
    _is_num,
    _join,
    _keys,
    _le,
    _series,
)

# -- the rows of each benchmark ------------------------------------------------------------------
# "_" keys: figures derived by the benchmark's function below; {name}: filled in by it.

# fmt: off
FK: Specs = [("FK batch {b:,}, chain", "<fk/chain/fk_batch{b}_us_per_config> us | MJX"
    " <fk/mjx/fk_batch{b}_us_per_config> us | <fk/chain_speedup_vs_mjx_{ratio}>x")]
IK: Specs = [
    ("IK success < 0.1 mm",
        "<ik/success_rate:pct> of <ik/n_targets>"
        " | PyBullet <pybullet/success_rate:pct> of <pybullet/n_targets>"),
    ("IK residual mean/p95/max", "<ik/residual_mean_mm> / <ik/residual_p95_mm> /"
        " <ik/residual_max_mm> mm | PyBullet <pybullet/residual_mean_mm> /"
        " <pybullet/residual_p95_mm> / <pybullet/residual_max_mm> mm"),
    ("IK limit violations",
        "<ik/limit_violations:pct> | PyBullet <pybullet/limit_violations:pct>"),
    ("IK batch 1", "<ik/solves_per_s_batch1:rate> solves/s | PyBullet"
        " <pybullet/solves_per_s:rate>/s | <ratio_jaxcal_over_pybullet_batch1>x"),
    ("posture, the procedure's IK", "largest jump <posture_max_jump_deg_per_mm> deg/mm"
        " | <posture_jump_share:pct> of neighbours over 2 deg | grid <posture/spacing_mm> mm,"
        " <posture/reached_share:pct> reached"),
    ("posture, the earlier solver", "largest jump <posture_starts/max_jump_deg_per_mm> deg/mm"
        " | <posture_starts/jump_share:pct> of neighbours over 2 deg"
        " | <posture_starts/reached_share:pct> reached"),
]
IK_BATCH: Specs = [("IK batch {b:,}", "<ik/solves_per_s_batch{b}:rate> solves/s"
    " | <ratio_jaxcal_over_pybullet_batch{b}>x PyBullet")]
TWIN_FIDELITY: Specs = [
    ("replay 2 s, fitted rows", "<replay_2s/fitted_mean_mm> mm"),
    ("replay 2 s, held out", "<replay_2s/heldout_mean_mm> mm | median"
        " <replay_2s/heldout_median_mm> mm | <= <replay_2s/band_heldout_mean_mm> mm: <_met:met>"),
    ("replay misses", "<replay_2s/misses_fitted> fitted + <replay_2s/misses_heldout> held out"),
    ("real NICO vs itself", "<real_repeatability_2s/mean_mm> mm mean | median"
        " <real_repeatability_2s/median_mm> mm | <real_repeatability_2s/pairs> pairs"),
    ("twin vs itself, driver's path", "<driver_repeat/as_fitted/mean_mm> mm mean | median"
        " <driver_repeat/as_fitted/median_mm> mm | read-back noise off"
        " <driver_repeat/readback_noise_off/mean_mm> mm | <driver_repeat/goals> goals"),
    ("2-s joint medians",
        "within +-0.3 NICO deg: <joint_median_abs_diff_2s_nico_deg/within_0.3:met>"),
    ("KS mean, 1 s / 3 s", "<joint_diffs_1second/ks_mean> / <joint_diffs_3seconds/ks_mean>"),
    ("M1 paper-style, real", "<m1_paper_style_mm/real> mm | twin"
        " <m1_paper_style_mm/twin_replay> mm | paper <m1_paper_style_mm/paper_m1_mm> mm"),
    ("held out, screen per session", "<heldout_mean_mm_screen_relocated_per_session> mm"),
    ("held out, over noise seeds", "<noise_seeds/heldout_mean_mm/min> to"
        " <noise_seeds/heldout_mean_mm/max> mm | mean <noise_seeds/heldout_mean_mm/mean> mm"
        " | <noise_seeds/seeds> seeds"),
    ("M1 paper-style twin, over noise seeds", "<noise_seeds/m1_paper_style_mm/min> to"
        " <noise_seeds/m1_paper_style_mm/max> mm | mean <noise_seeds/m1_paper_style_mm/mean> mm"
        " | <noise_seeds/seeds> seeds"),
]
CALIBRATION: Specs = [("M1 at {d}", "<m1_on_twin/{k}/located_metric/all/mean_mm> +-"
    " <m1_on_twin/{k}/located_metric/all/std_mm> mm | grid"
    " <m1_on_twin/{k}/located_metric/grid/mean_mm> mm | misses"
    " <m1_on_twin/{k}/misses>/<m1_on_twin/{k}/touches> | paper <_paper/{k}> mm"
    " | paper grid <_grid/{k}> mm")]
CALIBRATION_ALL: Specs = [("M1, true pixel pitch", "<_mm>"), ("wall", "<_s>")]
TRAINING: Specs = [
    ("held out one run at a time", "M1 <cross_session_m1_mm> mm | M2 <cross_session_m2_mm> mm"
        " | M3 <cross_session_m3_mm> mm"),
    ("schedule", "<config/epochs> epochs | batch <config/batch>"
        " | <config/folds> folds | <rows> rows | <_quick>"),
]
TRAINING_MODEL: Specs = [
    ("{K} CV, scan + vmap",
        "<{k}/scan_vmap_cv_s> s | Python loop <{k}/python_loop_cv_s> s | <{k}/speedup>x"),
    ("{K} first call", "<{k}/scan_vmap_first_call_s> s"),
    ("{K} held-out error", "<{k}/cv_heldout_err_mm> mm"),
]
PREDICTOR_MODEL: Specs = [
    ("{K} one touch, jit",
        "<{k}/jit_one_us> us | eager <{k}/eager_one_us> us | checked <{k}/checked_one_us> us"),
    ("{K} 1,000 touches, jit", "<{k}/jit_batch1000_us> us"),
]
PAPER: Specs = [
    ("wall", "<wall_s> s | <workers> workers | target <= <target_s> s: <_met:met>"),
    ("one process", "<baseline_one_process_wall_s> s | same figures: <same_figures_as_baseline>"),
    ("baseline checkout", "<baseline_tree_wall_s> s | largest difference"
        " <baseline_tree_max_diff_mm> mm"),
    ("twin Table 1 mean", "<_twin_mean_mm>"),
    ("twin M1 by duration", "<_twin_m1_by_duration_mm>"),
    ("real 2-s replay mean", "<_replay_mean_mm>"),
]
REFINE: Specs = [
    ("one fit", "<fit_steady_s> s | first call <fit_first_call_s> s | <fit_rows> touches"
        " | <fit_steps> steps"),
    ("100 fits, one vmap", "<vmap100_steady_s> s | first call <vmap100_first_call_s> s"
        " | <vmap100_converged>/100 converged"),
    ("real, each run held out", "<real_cross_session_forward_mm> mm"),
    ("real, held out",
        "<real_heldout_forward_mm> mm | median <real_heldout_forward_median_mm> mm"),
    ("real, 5-fold", "<real_cv5_forward_mm> mm"),
    ("parameters plausible", "<real_params_plausible> | largest <real_params_max_abs_z:2>"
        " sigma | folds <_folds/0>/<_folds/1>"),
    ("fed the goals alone", "<real_heldout_forward_from_goal_mm> mm"),
    ("fitted to the goals", "<real_goal_heldout_forward_mm> mm"),
    ("px -> C_S, 3-D / x-y", "<real_inverse_mm> / <real_inverse_xy_mm> mm | M1"
        " <m1_same_split_inverse_mm> / <m1_same_split_inverse_xy_mm> mm"),
]
RELOCATE = {  # figure (its "_mean_mm" per model) -> label (the rest: the record's JSON)
    "relocated": "re-located from 3 touches", "no_relocation": "no re-location",
    "session_affine": "session affine (floor)",
}
CURVE_KS = (3, 6, 10, 20)  # the relocation curve's touch counts shown
CURVE_TRANSFORMS = {
    "rigid": "rigid",
    "affine": "affine (prior)",
    "session_affine": "session's own affine",
}
FAULTS: Specs = [
    ("fault rows", "<_rows> | <_groups>"), ("survived", "<_survived>/<_trials> trials"),
    ("lost touches", "<_lost>"), ("touches landed elsewhere", "<_changed>"), ("hangs", "<_hangs>"),
    ("largest touch shift", "<_shift> px"),
    ("all survived", "<all_survived> | <_short>"), ("wall", "<wall_s> s"),
]
LOAD: Specs = [
    ("touches", "<touches> | killed after <first>, resumed"),
    ("memory at touch {first:,}",
        "<resume/at_first/rss_mib> MiB | peak <resume/at_first/peak_rss_mib> MiB"),
    ("memory at touch {n:,}",
        "<resume/at_last/rss_mib> MiB | peak <resume/at_last/peak_rss_mib> MiB"),
    ("replay per touch, first {first:,}", "<replay/s_per_touch_over_first_{first}:ms> ms"),
    ("replay per touch, all {n:,}",
        "<replay/s_per_touch_over_all_{n}:ms> ms | growth <replay/growth_ratio:2>"),
    ("journal", "<files/journal_records> records | <files/journal_touch_records> touches"
        " | <files/journal_mib> MiB"),
    ("dataset / recording rows", "<files/dataset_rows> / <files/recording_rows>"),
    ("wall", "<wall_s> s"),
]
HELD_OUT = ("<{p}/held_out/mean_mm> mm mean | median <{p}/held_out/median_mm> mm"
    " | p95 <{p}/held_out/p95_mm> mm | worst <{p}/held_out/worst_mm> mm")
FLEET: Specs = [
    ("kinematic fleet", "<kinematic/robots> robots x <kinematic/touches> touches"
        " | noise <kinematic/noise_mm> mm"),
    ("fit, steady", "<kinematic/steady_s> s = <kinematic/robots_per_s:rate> robots/s"
        " | first call <kinematic/first_call_s> s"),
    ("converged", "<_converged>"),
    ("held out, kinematic", HELD_OUT.format(p="kinematic")),
    ("physics fleet", "<physics/robots> robots | collect <physics/collect_s> s"
        " | fit <physics/fit_s> s | noise <physics/noise_mm_median> mm"),
    ("held out, physics", HELD_OUT.format(p="physics")),
    ("KS physics vs kinematic",
        "D = <physics_vs_kinematic/ks_statistic>, p = <physics_vs_kinematic/ks_pvalue:2>"),
    ("devices", "<devices> <platform> | one device: within <_diff:sci>"),
]
# fmt: on
STARTUP: Specs = [
    (
        "import jax / jaxcal",
        "<startup/this/import_jax_s> / <startup/this/import_jaxcal_s> s"
        " | before <startup/baseline/import_jax_s> / <startup/baseline/import_jaxcal_s> s",
    ),
    ("jaxcal --help", "<startup/this/cli_help_s> s | before <startup/baseline/cli_help_s> s"),
    (
        "main job, first run",
        "<main_job/this/first/wall_s> s | <main_job/this/first/compilations>"
        " compilations | before <main_job/baseline/first/wall_s> s,"
        " <main_job/baseline/first/compilations> compilations",
    ),
    (
        "main job, second run",
        "<main_job/this/second/wall_s> s | <main_job/this/second/cache_hits>"
        " cache hits | before <main_job/baseline/second/wall_s> s",
    ),
    (
        "main job, peak memory",
        "<main_job/this/first/peak_rss_mb> MB | before <main_job/baseline/first/peak_rss_mb> MB",
    ),
    ("Table 1 vs before", "largest difference <table1_max_diff_mm:sci> mm"),
]
TWIN_MOVE: Specs = [
    (
        "2-s move",
        "<current/all/ms_per_move> ms | before <baseline/all/ms_per_move> ms"
        " | <speedup/ms_per_move:2>x | same touches: <same_touches>",
    ),
    (
        "touches vs before",
        "largest difference <touch_diff/max_px> px | <touch_diff/moves_with_other_counts>"
        " moves touching more or less often",
    ),
    ("touching / in the air", "<current/touch/ms_per_move> / <current/air/ms_per_move> ms"),
    (
        "per simulated second",
        "<current/all/ms_per_sim_s> ms | before <baseline/all/ms_per_sim_s> ms",
    ),
    (
        "per step",
        "<current/all/us_per_step> us | mj_step <current/all/mj_step_us_per_step> us"
        " | before <baseline/all/us_per_step> us",
    ),
]


def _kinematics(r: dict):
    g = _getter(r)
    fk = _ends(g("fk/chain"), r"fk_batch(\d+)_us_per_config")
    rows = [x for b in fk for x in _expand(FK, b=b, ratio="batch1" if b == 1 else "batch_large")]
    timed = _ends(g("ik"), r"solves_per_s_batch(\d+)", above=1)  # batch 1: its own row
    return r, rows + IK + [x for b in timed for x in _expand(IK_BATCH, b=b)]


def _twin_fidelity(r: dict):
    g = _getter(r)
    met = _le(g("replay_2s/heldout_mean_mm"), g("replay_2s/band_heldout_mean_mm"))
    return {**r, "_met": met}, TWIN_FIDELITY


def _calibration(r: dict):
    fill, g = _filler(r)
    runs = _keys(g("m1_on_twin"))
    derived = {
        f"_{unit}": _series(fill, ((_duration(k), f"m1_on_twin/{k}/{path}") for k in runs), unit)
        for path, unit in (("true_metric/all/mean_mm", "mm"), ("wall_s", "s"))
    }  # the paper's M1: its Table 1 at 2 s, its grids at 1 and 2 s
    derived["_paper"] = {"2s": fill("<paper_m1/mean_2s_mm/0> +- <paper_m1/mean_2s_mm/1>")}
    derived["_grid"] = {k: g(f"paper_m1/grid_mean_mm/{k[:-1]}") for k in runs}
    rows = [x for k in runs for x in _expand(CALIBRATION, d=_duration(k), k=k)]
    return {**r, **derived}, rows + CALIBRATION_ALL


def _per_model(r: dict, table: Specs) -> Specs:
    """``table``'s rows for each model kind (``m1``, ``m2``, ...) that ``r`` has figures of."""
    kinds = [k for k, v in r.items() if re.fullmatch(r"m\d+", k) and isinstance(v, dict)]
    return [x for k in kinds for x in _expand(table, K=k.upper(), k=k)]


def _training(r: dict):
    quick = "quick run" if r.get("quick") is True else None
    return {**r, "_quick": quick}, TRAINING + _per_model(r, TRAINING_MODEL)


def _predictor(r: dict):
    return r, _per_model(r, PREDICTOR_MODEL)


def _paper(r: dict):
    fill, g = _filler(r)
    names = {"twin_mean_mm": str, "twin_m1_by_duration_mm": _duration, "replay_mean_mm": str.upper}
    series = {
        f"_{key}": _series(fill, ((name(k), f"{key}/{k}") for k in _keys(g(key))), "mm")
        for key, name in names.items()
    }
    return {**r, **series, "_met": _le(g("wall_s"), g("target_s"))}, PAPER


def _refine(r: dict):
    cv5 = r.get("real_cv5_plausible")
    ok = isinstance(cv5, list) and all(isinstance(p, bool) for p in cv5)
    return {**r, "_folds": [sum(cv5), len(cv5)] if ok else None}, REFINE


def _relocate(r: dict):
    fill, g = _filler(r)
    kinds = _keys(g("kinds"))
    models = [(str(g("model") or "?").upper(), ""), *((k.upper(), f"kinds/{k}/") for k in kinds)]
    side = {
        f"_{key}": _series(fill, ((name, f"{p}{key}_mean_mm") for name, p in models), "mm")
        for key in RELOCATE
    }
    rows = [(label, f"<_{key}>") for key, label in RELOCATE.items()]
    rows[0] = (rows[0][0], "<_relocated> | goal <= <goal_mm> mm: <goal_met:met>")
    ks = [k for k in CURVE_KS if g(f"curve/curve/rigid/{k}") is not None]
    for t, label in CURVE_TRANSFORMS.items():
        body = _join(
            fill(f"{name}: " + " / ".join(f"<{p}curve/curve/{t}/{k}/mean_mm>" for k in ks))
            for name, p in models
        )
        side[f"_curve_{t}"] = f"{body} mm" if ks and body else None
        rows.append((f"{label}, {' / '.join(map(str, ks))} touches", f"<_curve_{t}>"))
    reach = []
    for name, p in models:
        got = {t: k for t, k in (g(f"{p}curve/touches_for_goal") or {}).items() if k is not None}
        if g(f"{p}curve/touches_for_goal") is not None:
            best = min(got.items(), key=lambda tk: tk[1]) if got else None
            reach.append(f"{name}: {best[1]} ({best[0]})" if best else f"{name}: none")
    side["_reach"] = _join(reach)
    counts = g("curve/touches")
    side["_counts"] = (
        f"of {counts[0]}-{counts[-1]}" if isinstance(counts, list) and counts else None
    )
    rows.append(("touches for the goal", "<_reach> | <_counts>"))
    return {**r, **side}, [*rows, ("sessions", "<n_sessions> | wall <wall_s> s")]


def _faults(r: dict):
    rows = [x for x in r.get("rows") or [] if isinstance(x, dict)]
    if not rows:
        return r, FAULTS[-1:]  # no fault row ran: the wall time alone
    keys = ("survived", "trials", "lost", "hangs")
    summed = (*keys, "changed")  # records before the changed count have none: the row drops
    sums = {
        f"_{k}": sum(x[k] for x in rows) for k in summed if all(_is_num(x.get(k)) for x in rows)
    }
    short = [x for x in rows if [x.get(k) for k in keys] != [x.get("trials")] * 2 + [0, 0]]
    groups = Counter(str(x.get("row")).split("/")[0] for x in rows)
    shifts = [x["max_shift_px"] for x in rows if _is_num(x.get("max_shift_px"))]
    derived = {
        "_rows": len(rows),
        "_groups": _join(f"{k} {n}" for k, n in groups.items()),
        "_shift": max(shifts, default=None),
        "_short": _join(f"{x.get('row')} {x.get('survived')}/{x.get('trials')}" for x in short),
    }
    return {**r, **sums, **derived}, FAULTS


def _load(r: dict):
    n, first = (x if isinstance(x, int) else None for x in (r.get("touches"), r.get("first")))
    return r, _expand(LOAD, n=n, first=first)


def _fleet(r: dict):
    fill, g = _filler(r)
    diffs = g("kinematic/one_device_check/max_abs_diff")
    diffs = [v for v in diffs.values() if _is_num(v)] if isinstance(diffs, dict) else []
    fleets = (fill(f"<{p}/converged>/<{p}/robots> {p}") for p in ("kinematic", "physics"))
    return {**r, "_diff": max(diffs, default=None), "_converged": _join(fleets)}, FLEET


HEADLINES: dict[str, Callable[[dict], tuple[dict, Specs]]] = {
    "kinematics": _kinematics,
    "twin_fidelity": _twin_fidelity,
    "calibration": _calibration,
    "training": _training,
    "predictor": _predictor,
    "paper": _paper,
    "refine": _refine,
    "relocate": _relocate,
    "faults": _faults,
    "load": _load,
    "fleet": _fleet,
    "startup": lambda r: (r, STARTUP),
    "twin_move": lambda r: (r, TWIN_MOVE),
}


def headline(record: dict) -> list[tuple[str, str]]:
    """The figures that matter of one benchmark's JSON record (``record["benchmark"]`` names
    it), as (label, value-with-unit) rows, in a fixed order."""
    name = record.get("benchmark")
    pick = HEADLINES.get(name) if isinstance(name, str) else None
    if pick is None:
        return [("figures", f"no headline defined for {name}")]
    source, specs = pick(record)
    fill, _ = _filler(source)
    return [(label, value) for label, spec in specs if (value := fill(spec))]


def machine_line(record: dict) -> str:
    """One line about the machine of ``record``: the CPU (its model and cores) or the
    accelerator's device kind, the device count, the jax version and the date, where recorded."""
    devices = _getter(record)("machine/jax_devices")
    n = len(devices) if isinstance(devices, list) else None
    fill, g = _filler({**record, "_n": n, "_s": "" if n == 1 else "s"})
    backend = g("machine/jax_backend")
    if backend == "cpu" or backend is None:
        kind = fill("cpu <machine/cpu> | <machine/cpu_count> cores")
    else:
        kind = _join((str(backend), _join(dict.fromkeys(map(str, devices or [])), " + ")), " ")
    date = g("utc") or g("date") or g("machine/date")  # emit's "utc": 2026-12-18T10:00:00Z
    parts = (kind, fill("<_n> device<_s>"), fill("jax <versions/jax>"), date and str(date)[:10])
    return _join(parts) or "machine not recorded"
