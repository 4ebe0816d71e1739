"""The M4 experiment's two extra evaluations on the twin: the same targets again with another
read-back noise seed (``--repeat``: the twin's repeatability), and after the screen moved
(``--move-screen``: the model re-located from a few touches)."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.experiments.common import TwinEvaluation
from jaxcal.experiments.metrics import screen_error_mm
from jaxcal.models.io import load_predictor
from jaxcal.runs.collect import evaluate
from jaxcal.runs.relocation import relocate_model


def load_m4(path):
    """An M4 model file as the evaluations load it: (the predictor, its header)."""
    f = load_predictor(path)
    return f, f.header


def repeatability(out, path, collection, how: TwinEvaluation, first) -> dict:
    """How far the twin itself repeats: the evaluation's targets given again, with the same
    simulator targets (the same model) and another twin noise seed. The mean distance between
    the two touches of a target over sqrt(2) is the mean error that the twin's own scatter
    alone leaves to any model (for a scatter alike on both axes and in both runs). ``how``:
    the first evaluation's (``first``: its dataset)."""
    again = evaluate(
        out / "repeat",
        path,
        collection,
        dataclasses.replace(how.twin, seed=how.twin.seed + 1),
        how.cfg,
        load_model=load_m4,
        n_random=how.n_random,
        n_edge=how.n_edge,
        targets_seed=how.twin.seed + 1000,
        record=False,
    )
    same = np.allclose(again.c_s, first.c_s, atol=1e-12, equal_nan=True)
    ok = first.touched & again.touched
    d = np.linalg.norm((again.c_r[ok] - first.c_r[ok]) * collection.screen.pitch_mm, axis=1)
    return {
        "same_simulator_targets": bool(same),
        "n": int(ok.sum()),
        "distance_mean_mm": float(d.mean()),
        "distance_median_mm": float(np.median(d)),
        "over_3mm": float((d > 3.0).mean()),
        "floor_mean_mm": float(d.mean() / np.sqrt(2)),
        "repeat_error_mean_mm": float(np.nanmean(screen_error_mm(again, collection.screen))),
    }


def moved_screen(out, path, collection, how: TwinEvaluation, record, err, log):
    """Session 2 (the screen moved): the model as it is, then re-located from three of those
    touches (the largest triangle's, :func:`jaxcal.models.relocate_fit.spanning_touches`), both on
    the same targets as the first evaluation ``how`` (``err``: its errors [mm])."""

    def moved(name, model_path):
        ev = evaluate(
            out / name,
            model_path,
            collection,
            dataclasses.replace(how.twin, session=2),
            how.cfg,
            load_model=load_m4,
            n_random=how.n_random,
            n_edge=how.n_edge,
            targets_seed=how.twin.seed + 1000,
            record=record,
            phase=f"relocation/{name}",
        )
        e = screen_error_mm(ev, collection.screen)
        return ev, e

    ev, before = moved("moved-before", path)
    hit = ev.touched & np.all(np.isfinite(ev.c_r), axis=1)
    rows = np.flatnonzero(hit)
    report = relocate_model(path, ev.c_r[rows], ev.c_s[rows], out / "m4_relocated.eqx")
    used = rows[report["rows"]]
    log(
        f"re-located from touches {used.tolist()}: {report['angle_deg']:.2f} deg, "
        f"{np.round(report['shift_mm'], 1).tolist()} mm"
    )
    _, after = moved("moved-after", out / "m4_relocated.eqx")
    return {
        "session1_mean_mm": float(np.nanmean(err)),
        "before_mean_mm": float(np.nanmean(before)),
        "after_mean_mm": float(np.nanmean(after)),
        "after_median_mm": float(np.nanmedian(after)),
        "relocation_touches": used.tolist(),
        "relocation": {k: report[k] for k in ("angle_deg", "shift_px", "shift_mm", "residual_mm")},
    }
