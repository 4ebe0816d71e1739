"""M4 on the real NICO data (``python -m jaxcal.experiments.m4 --replay PATH``): 5-fold held
out, each fold's M4 refined and trained on the other folds' rows only, the held-out rows' pixel ->
simulator target x, y error against the commanded targets, beside M3 on the same folds."""

from __future__ import annotations

import json
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.data.dataset import from_nico
from jaxcal.experiments.figures import (
    fig_boxplot,
    fig_contour,
    fig_joints,
    fig_sim_deviations,
)
from jaxcal.experiments.metrics import (
    error_stats,
    joint_diffs_deg,
    nico_quadrants,
)
from jaxcal.models.m4_fit import fit_m4
from jaxcal.models.train import TrainConfig, cross_validate, fold_of
from jaxcal.robot.description import load_recorded


@eqx.filter_jit
def _predict_std(model, px):  # one compilation for every fold's model (same structure)
    return model.predict(px, return_std=True)


def run_replay(path: Path, out: Path, seed: int = 0, log=print) -> dict:
    """5-fold held-out M4 (and M3 on the same folds) on the real NICO 2-s runs."""
    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = from_nico(path)
    cfg = TrainConfig()
    folds = fold_of(len(ds), cfg.folds, seed)
    pred = np.full((len(ds), 3), np.nan)
    physics = np.full((len(ds),), np.nan)
    for f in range(cfg.folds):
        model, rep = fit_m4(ds.select(folds != f), seed=seed)
        held = folds == f
        c, std, _ = _predict_std(model, jnp.asarray(ds.c_r[held]))
        pred[held] = np.asarray(c)
        physics[held] = np.asarray(std)
        log(f"fold {f}: {json.dumps({k: rep[k] for k in ('physics_xy_error_mm', 'weight_decay')})}")
    err = np.linalg.norm(pred[:, :2] - ds.c_s[:, :2], axis=1) * 1e3
    m3 = cross_validate("m3", ds.c_r, ds.c_s, cfg, seeds=(seed,), fold_seed=seed)
    m3_err = m3.heldout_err_m[0] * 1e3
    quad = nico_quadrants(ds)
    results = {
        "model": "m4",
        "backend": "replay",
        "data": str(path),
        "seed": seed,
        "n_eval": int(len(ds)),
        **error_stats(err, quad),
        "m3_same_folds_mean_mm": float(m3_err.mean()),
        "predicted_std_mm_median": float(np.median(physics) * 1e3),
        "evaluation": "5-fold held-out x, y error against the commanded targets",
    }
    which = f"real NICO, {len(ds)} touches of the 2-s sessions, the same 5 held-out folds"
    fig_boxplot(
        out / "fig7_errors.png", {"M3": m3_err, "M4": err}, title="x, y error", subtitle=which
    )
    fig_contour(
        out / "fig8_contour.png",
        ds.c_r,
        err,
        title="M4 held-out error at the touches",
        subtitle=which,
    )
    fig_sim_deviations(
        out / "fig4_deviations.png",
        ds.c_s[:, :2],
        pred[:, :2],
        "M4: commanded targets and held-out predictions",
        which,
    )
    fig_joints(
        out / "fig6_joints.png",
        {"2 s (real)": joint_diffs_deg(ds)},
        joints=load_recorded(ds.meta).joint_names,
        title="real NICO",
        subtitle=f"{len(ds)} touches",
    )
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results
