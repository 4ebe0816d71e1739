"""``python -m jaxcal.bench relocate``: a model trained on the real NICO 2-s sessions, re-located
onto each 1-s and 3-s session (the screen stood elsewhere there) from three of its own touches.

Procedure: train ``--model`` (default m3; ``--compare`` m1 beside it) on all 245 rows of the 2-s
sessions; for each of the nine 1-s and 3-s sessions (1 s: grid, random ne / nw / se / sw; 3 s:
random ne / nw / se / sw) choose three touches by the rule of
:func:`jaxcal.models.relocate_fit.spanning_touches` (the largest triangle), fit the relocation
through the model (:func:`jaxcal.models.relocate_fit.fit_relocation`) and score the x, y error
|prediction - commanded target| [mm] on the session's other rows. Baselines on the same rows:

- ``no_relocation``: the 2-s model as it is.
- ``rigid3`` (output reading): the 2-D rigid map (Procrustes, proper rotation) from the model's
  outputs at the three touches to their targets, applied to its outputs.
- ``rigid3_touch`` (no model): the 2-D rigid map (rotation or mirror image) from the three
  touches in mm (pixel pitch of the twin's default profile, fitted on the real 2-s touches:
  docs/twin_profile.md) to their targets.
- ``session_affine``: the affine map pixel -> target x, y fitted on the whole session (all its
  rows, in sample): a floor that no map from three touches can be expected to beat.

Investigation (same session, each fit scored on the rows it did not use, unless said):
four and five spread touches; every row (in sample, scored on the three-touch rest): the floor
of a rigid relocation; the session affine held out (leave-one-out); the singular values of the
affine map from the all-row relocated outputs to the targets (1, 1 for a rigid move); the best
of all three-touch ``rigid3`` maps, each scored on its own rest (an oracle: no rule for choosing
three touches beats it, in the output reading, which follows the relocation within 0.5 mm on
average here). Means are over the nine session means. The 1-s and 3-s files record no target z,
so the height option cannot be fitted here.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from jaxcal.backends.twin import default_profile
from jaxcal.bench._common import add_real_data_robot, check_real_data_robot, emit
from jaxcal.data.nico2d import load_xy_runs
from jaxcal.errors import check_choice
from jaxcal.models.io import KINDS, load_predictor, save_model
from jaxcal.models.relocate_fit import TRANSFORMS, fit_relocation, spanning_touches
from jaxcal.paths import nico_dataset
from jaxcal.runs.relocation import Session
from jaxcal.runs.training import train_model, training_data

FOLDERS = ("1second", "3seconds")
GOAL_MM = 8.0


def nico_sessions(root: Path | None = None) -> list[Session]:
    """The 1-s and 3-s sessions of the real NICO data, named ``1second/grid``, ..."""
    root = Path(root) if root is not None else nico_dataset() / "model1"
    out = []
    for folder in FOLDERS:
        names, xy, px = load_xy_runs(root / folder)
        for name in dict.fromkeys(names.tolist()):
            k = names == name
            target = np.c_[xy[k], np.full(k.sum(), np.nan)]
            out.append(Session(f"{folder}/{name}", str(root / folder), px[k], target))
    return out


def procrustes(a, b, *, mirror: bool = False):
    """The 2-D rigid map (rotation; with ``mirror`` the best of rotation or mirror image) +
    translation that brings points ``a`` (n, 2) closest to ``b`` (n, 2), as a function."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = 1.0 if mirror else np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, d]) @ vt
    return lambda p: (np.asarray(p) - ca) @ rot + cb


def _affine(px, xy):
    A = np.c_[np.ones(len(px)), px]
    W = np.linalg.lstsq(A, xy, rcond=None)[0]
    return lambda p: np.c_[np.ones(len(p)), p] @ W


def _loo_affine_mm(px, xy) -> np.ndarray:
    A = np.c_[np.ones(len(px)), px]
    H = A @ np.linalg.pinv(A)
    r = (xy - H @ xy) / (1.0 - np.diag(H))[:, None]  # leave-one-out residuals of least squares
    return np.linalg.norm(r, axis=1) * 1e3


def best_triple_rigid3_mm(out, xy) -> float:
    """The best of every three-touch ``rigid3`` map (outputs ``out`` (n, 2) -> targets ``xy``),
    each scored on the other rows [mm]: what no rule for choosing three touches can beat."""
    tri = np.array(list(itertools.combinations(range(len(out)), 3)))
    a, b = out[tri], xy[tri]  # (T, 3, 2)
    ca, cb = a.mean(1, keepdims=True), b.mean(1, keepdims=True)
    u, _, vt = np.linalg.svd(np.swapaxes(a - ca, 1, 2) @ (b - cb))
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ (np.eye(2) * np.stack([np.ones_like(d), d], -1)[:, None]) @ vt
    err = np.linalg.norm((out[None] - ca) @ rot + cb - xy[None], axis=-1)  # (T, n)
    used = np.zeros(err.shape, bool)
    np.put_along_axis(used, tri, True, axis=1)
    return float(np.min(np.where(used, 0.0, err).sum(1) / (~used).sum(1)) * 1e3)


def _moved(predict, reloc, px):
    """``relocated(predict, reloc)(px)`` without compiling a new function per relocation."""
    return reloc.apply_out(predict(reloc.apply_px(px)))


def _mm(pred, xy) -> float:
    return float(np.linalg.norm(np.asarray(pred)[:, :2] - xy, axis=1).mean() * 1e3)


def score_session(predict, session: Session, *, pitch_mm, investigate: bool = True) -> dict:
    """One session's figures [mm] (see the module docstring) for a loaded predictor."""
    px, xy = session.px, session.target_m[:, :2]
    rows = spanning_touches(px)
    rest = np.setdiff1d(np.arange(len(px)), rows)
    reloc, rep = fit_relocation(predict, px[rows], xy[rows])
    out = np.asarray(predict(px))[:, :2]
    touch_mm = px * np.asarray(pitch_mm) * 1e-3
    fig = {
        "name": session.name,
        "n": len(px),
        "rows": rows.tolist(),
        "relocated_mm": _mm(_moved(predict, reloc, px[rest]), xy[rest]),
        "no_relocation_mm": _mm(out[rest], xy[rest]),
        "rigid3_mm": _mm(procrustes(out[rows], xy[rows])(out[rest]), xy[rest]),
        "rigid3_touch_mm": _mm(
            procrustes(touch_mm[rows], xy[rows], mirror=True)(touch_mm[rest]), xy[rest]
        ),
        "session_affine_mm": _mm(_affine(px, xy)(px[rest]), xy[rest]),
        "angle_deg": rep["angle_deg"],
        "shift_px": rep["shift_px"],
        "shift_mm": rep["shift_mm"],
        "fit_residual_mm": rep["residual_mm"],
        "converged": rep["converged"],
    }
    if not investigate:
        return fig
    for k in (4, 5):
        rk = spanning_touches(px, k)
        left = np.setdiff1d(np.arange(len(px)), rk)
        rl, _ = fit_relocation(predict, px[rk], xy[rk])
        fig[f"relocated_k{k}_mm"] = _mm(_moved(predict, rl, px[left]), xy[left])
    every, _ = fit_relocation(predict, px, xy)
    moved = np.asarray(_moved(predict, every, px))[:, :2]
    fig["relocated_all_rows_mm"] = _mm(moved[rest], xy[rest])
    fig["session_affine_loo_mm"] = float(_loo_affine_mm(px, xy)[rest].mean())
    fig["rigid3_best_triple_mm"] = best_triple_rigid3_mm(out, xy)
    A = np.c_[np.ones(len(px)), moved]
    W = np.linalg.lstsq(A, xy, rcond=None)[0]
    fig["stretch_all_rows"] = np.linalg.svd(W[1:]).S.round(3).tolist()
    return fig


CURVE_TOUCHES = (3, 4, 6, 8, 10, 12, 15, 18, 20)
OWN_AFFINE = "session_affine"  # the session's own affine px -> x, y from the same touches
PRIOR_SDS = (0.15, 0.6)  # the affine prior's sensitivity, beside the default


def _fit_and_score(predict, px, xy, used, transform, **prior) -> float:
    """Fit on the rows ``used`` (n,) bool, score on the others. The fit sees every row, the
    unused ones with weight 0 (the same least squares, and one compilation per session size
    instead of one per touch count); ``OWN_AFFINE``: the session's own affine map."""
    if transform == OWN_AFFINE:
        return _mm(_affine(px[used], xy[used])(px[~used]), xy[~used])
    rl, _ = fit_relocation(predict, px, xy, transform=transform, weights=used * 1.0, **prior)
    return _mm(np.asarray(_moved(predict, rl, px))[~used], xy[~used])


def relocation_curve(predict, sessions: list[Session], ks=CURVE_TOUCHES, loo: bool = True) -> dict:
    """The error [mm] on a session's other rows of the model re-located from its k spread
    touches (:func:`spanning_touches`), for each k of ``ks`` and each transform (and the
    session's own affine map from the same touches, no model), per session and their mean;
    ``loo`` (with ``loo``): each row predicted from all the others (the curve's end; a fit
    per row, the benchmark's longest part); ``touches_for_goal``:
    per transform the smallest k of ``ks`` whose mean meets :data:`GOAL_MM` (None: none does);
    ``prior``: the affine curve at other prior widths (``stretch_sd``); ``stretch_all_rows``:
    the root mean square of the entries of S - I of each session's all-row affine fit without
    a prior (what the default prior width rests on)."""
    kinds = (*TRANSFORMS, OWN_AFFINE)
    curve: dict = {t: {} for t in kinds}
    prior: dict = {str(sd): {} for sd in PRIOR_SDS}
    for k in ks:
        split = []
        for s in sessions:
            used = np.isin(np.arange(len(s.px)), spanning_touches(s.px, k))
            split.append((s.px, s.target_m[:, :2], used))
        for t in kinds:
            per = [_fit_and_score(predict, *a, t) for a in split]
            curve[t][str(k)] = {"mean_mm": float(np.mean(per)), "sessions_mm": per}
        for sd in PRIOR_SDS:
            per = [_fit_and_score(predict, *a, "affine", stretch_sd=sd) for a in split]
            prior[str(sd)][str(k)] = float(np.mean(per))
    held = {}
    for t in kinds if loo else ():
        per = []
        for s in sessions:
            px, xy, eye = s.px, s.target_m[:, :2], np.eye(len(s.px), dtype=bool)
            if t == OWN_AFFINE:  # least squares' leave-one-out residuals in closed form
                per.append(float(_loo_affine_mm(px, xy).mean()))
                continue
            per.append(float(np.mean([_fit_and_score(predict, px, xy, ~e, t) for e in eye])))
        held[t] = {"mean_mm": float(np.mean(per)), "sessions_mm": per}
    goal = {t: next((k for k in ks if curve[t][str(k)]["mean_mm"] <= GOAL_MM), None) for t in kinds}
    entries = []
    for s in sessions:
        free, _ = fit_relocation(
            predict, s.px, s.target_m[:, :2], transform="affine", stretch_sd=None
        )
        entries += (free.stretch - np.eye(2)).ravel().tolist()
    return {
        "touches": list(ks),
        "curve": curve,
        **({"loo": held} if loo else {}),
        "touches_for_goal": goal,
        "prior": prior,
        "stretch_all_rows_rms": float(np.sqrt(np.mean(np.square(entries)))),
    }


FIGURES = ("relocated", "no_relocation", "rigid3", "rigid3_touch", "session_affine")
MORE = (
    "relocated_k4",
    "relocated_k5",
    "relocated_all_rows",
    "session_affine_loo",
    "rigid3_best_triple",
)


def summarise(sessions: list[dict]) -> dict:
    """Means over sessions (all nine, and per duration folder) of each figure."""
    keys = [k for k in (*FIGURES, *MORE) if f"{k}_mm" in sessions[0]]
    out = {f"{k}_mean_mm": float(np.mean([s[f"{k}_mm"] for s in sessions])) for k in keys}
    out["by_duration"] = {
        folder: {
            f"{k}_mean_mm": float(np.mean([s[f"{k}_mm"] for s in group]))
            for k in keys
            if (group := [s for s in sessions if s["name"].startswith(folder + "/")])
        }
        for folder in FOLDERS
    }
    return out


def run_kind(
    kind: str,
    sessions: list[Session],
    tmp: Path,
    seed: int = 0,
    investigate=True,
    loo=True,
    ks=CURVE_TOUCHES,
):
    """Train ``kind`` on the 2-s sessions, save and load it, score every session."""
    data = training_data(nico_dataset() / "model1" / "2seconds")
    model, report = train_model(kind, data, seed=seed, cv=False)
    path = save_model(tmp / f"{kind}.eqx", model, domain=data.domain)
    predict = load_predictor(path)
    pitch = default_profile().get("screen", "pixel_pitch_mm")
    per = [score_session(predict, s, pitch_mm=pitch, investigate=investigate) for s in sessions]
    training = {k: v for k, v in report.items() if k != "hyper"}
    out = {"training": training, **summarise(per), "sessions": per}
    if investigate:
        out["curve"] = relocation_curve(predict, sessions, ks=ks, loo=loo)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench relocate")
    ap.add_argument("--model", default="m3", help=f"headline model kind {KINDS} (default m3)")
    ap.add_argument("--compare", default="m4,m1", help="further kinds, comma-separated ('' none)")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument(
        "--quick", action="store_true", help="smoke form: the curve at 3 and 6 touches, no LOO"
    )
    add_real_data_robot(ap)
    args = ap.parse_args(argv)
    check_real_data_robot(ap, args.robot)
    kinds = [args.model, *(k for k in args.compare.split(",") if k and k != args.model)]
    for k in kinds:
        check_choice("model kind", k, KINDS)
    jax.config.update("jax_enable_x64", True)  # as jaxcal relocate runs
    t0 = time.perf_counter()
    sessions = nico_sessions()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in kinds:
            ks, loo = ((3, 6), False) if args.quick else (CURVE_TOUCHES, kind == args.model)
            results[kind] = run_kind(kind, sessions, Path(tmp), args.seed, loo=loo, ks=ks)
            r = results[kind]
            print(f"# {kind}: session, n, rows, relocated / none / rigid3 / affine [mm]")
            for s in r["sessions"]:
                print(
                    f"#   {s['name']:20s} {s['n']:3d} {s['rows']} {s['relocated_mm']:5.1f} "
                    f"{s['no_relocation_mm']:5.1f} {s['rigid3_mm']:5.1f} "
                    f"{s['session_affine_mm']:5.1f}"
                )
            print(
                f"# {kind} mean: relocated {r['relocated_mean_mm']:.1f} mm (goal <= {GOAL_MM:g}), "
                f"no relocation {r['no_relocation_mean_mm']:.1f}, rigid3 "
                f"{r['rigid3_mean_mm']:.1f}, session affine {r['session_affine_mean_mm']:.1f}, "
                f"rigid floor (all rows) {r['relocated_all_rows_mean_mm']:.1f}",
                flush=True,
            )
            c = r["curve"]
            names = [*c["curve"]]
            print(f"# {kind} re-located from k spread touches, mean of the sessions' other rows")
            print("#   k   " + " ".join(f"{t:>14s}" for t in names))
            for k in c["touches"]:
                row = " ".join(f"{c['curve'][t][str(k)]['mean_mm']:14.2f}" for t in names)
                print(f"#   {k:<3d} {row}")
            if "loo" in c:
                print("#   loo " + " ".join(f"{c['loo'][t]['mean_mm']:14.2f}" for t in names))
            print(f"# {kind} touches for {GOAL_MM:g} mm: {c['touches_for_goal']}", flush=True)
    head = results[args.model]
    reach = [k for k in head["curve"]["touches_for_goal"].values() if k is not None]
    figures = {
        "model": args.model,
        "n_sessions": len(sessions),
        "session_names": [s.name for s in sessions],
        **{k: v for k, v in head.items() if k != "sessions"},
        "goal_mm": GOAL_MM,
        "goal_met": bool(head["relocated_mean_mm"] <= GOAL_MM),
        "touches_for_goal": min(reach) if reach else None,
        "height": "not fitted: the 1-s and 3-s sessions record no target z",
        "sessions": head["sessions"],
        "kinds": {k: v for k, v in results.items() if k != args.model},
        "wall_s": time.perf_counter() - t0,
    }
    emit("relocate", figures, ("optimistix",))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
