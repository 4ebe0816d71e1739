"""Cross-session validation on the real NICO data: ``python -m jaxcal.experiments.sessions``.

A calibration is used in later sessions, so a model is judged here on sessions it never saw:

- **2-s runs, leave one run out.** The 2-s data are 12 run files (the grid, seven lines, four
  quadrants of random targets). Each is held out in turn; M1 (the affine pixel -> x, y map of the
  commanded targets, heights from the grid run where it is in the training rows), M2, M3, M4
  (:func:`~jaxcal.models.m4_fit.fit_m4`) and the refinement's forward model (recorded joints ->
  touch) are fitted on the other 11 and scored on it. Inverse models: x, y error of the
  predicted simulator target against the commanded one [mm]; the forward model: distance on the
  glass between the predicted and the measured touch [mm].
- **1-s and 3-s sessions (the screen moved).** Models fitted on all 2-s rows are scored on each
  1-s and 3-s session as they are, without re-locating: what an unchanged calibration gives once
  the screen has moved (``jaxcal relocate`` and ``bench relocate`` re-locate from a few touches).
  Those sessions kept no joints, so the forward model is not scored there.

The mean over held-out sessions weights each session equally (``mean_mm``); ``row_mean_mm``
weights each touch. Both are printed and written to ``sessions.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal._cache import use_compilation_cache
from jaxcal.data.dataset import CalibrationDataset, from_nico
from jaxcal.errors import run_command
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models.m1 import M1
from jaxcal.models.m4_fit import fit_m4
from jaxcal.models.train import TrainConfig, cross_validate, fit_final
from jaxcal.refine.data import screen_guess_of, touches_of
from jaxcal.refine.groups import parse_groups
from jaxcal.refine.iterations import forward_errors_mm
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.touch_model import ResidualSettings
from jaxcal.robot import load_nico
from jaxcal.runs.training import nico_grid

#: the models scored; "refine" is the refinement's forward model (joints -> touch)
KINDS = ("m1", "m2", "m3", "m4", "refine")
#: the refinement's parameter groups (as ``bench refine``'s real-data figures)
REFINE_GROUPS = "default,gains,links"


def _xy_mm(pred, c_s) -> np.ndarray:
    return np.linalg.norm(np.asarray(pred)[:, :2] - np.asarray(c_s)[:, :2], axis=1) * 1e3


def session_summary(err: np.ndarray, session: np.ndarray, names=None) -> dict:
    """Per-row errors ``err`` [mm] grouped by ``session`` (a label per row; ``names``: the
    sessions to report, default every label in order of appearance): the mean of the sessions'
    means (``mean_mm``), the mean over rows and each session's mean."""
    names = list(dict.fromkeys(session)) if names is None else names
    per = {s: float(np.mean(err[session == s])) for s in names if np.any(session == s)}
    return {
        "mean_mm": float(np.mean(list(per.values()))),
        "row_mean_mm": float(np.mean(err)),
        "per_session_mm": per,
    }


def _m1(train: CalibrationDataset, px) -> np.ndarray:
    """M1 of ``train``'s rows at ``px``; where its rows hold no grid run (the grid is the run held
    out), its heights are flat at the rows' median target height (the x, y score uses none)."""
    grid = nico_grid(train)
    if grid is None:
        (x0, y0), (x1, y1) = train.c_s[:, :2].min(0), train.c_s[:, :2].max(0)
        z = np.full((2, 2), np.median(train.c_s[:, 2]))
        grid = HeightGrid(np.array([x0, x1]), np.array([y0, y1]), z)
    return np.asarray(M1.fit(train.c_r, train.c_s, grid)(px))


def _m4(train: CalibrationDataset, px, seed: int) -> np.ndarray:
    model, _ = fit_m4(train, seed=seed)
    return np.asarray(model.predict(jnp.asarray(px)))


def _refine_errors(robot, guess, train, test, groups) -> np.ndarray:
    ref, fit = fit_with_noise(
        robot, guess, groups, touches_of(train, robot=robot), ResidualSettings()
    )
    return forward_errors_mm(ref.model, fit.theta, touches_of(test, robot=robot))


def leave_one_run_out(
    ds: CalibrationDataset,
    kinds=KINDS,
    seed: int = 0,
    cfg: TrainConfig | None = None,
    log=print,
    refine_groups: str = REFINE_GROUPS,
) -> dict:
    """Each run (``ds.set``) of the 2-s data held out in turn, ``kinds`` fitted on the others
    (the refinement with the parameter groups ``refine_groups``): per kind, the mean over
    held-out runs, the mean over rows and each run's mean [mm]."""
    cfg = cfg or TrainConfig()
    names = list(dict.fromkeys(ds.set))  # in file order
    session = np.asarray(ds.set)
    out: dict = {"sessions": names, "rows": {s: int(np.sum(session == s)) for s in names}}
    for kind in kinds:
        t = time.perf_counter()
        if kind in ("m2", "m3"):  # every fold in one vmapped training
            # M2: x, y, its heights from the grid run (every fold's; the x, y score uses none)
            Y = ds.c_s[:, :2] if kind == "m2" else ds.c_s
            cv = cross_validate(
                kind, ds.c_r, Y, cfg, seeds=(seed,), grid=nico_grid(ds), groups=session
            )
            err = cv.heldout_err_m[0] * 1e3
        else:
            err = np.full(len(ds), np.nan)
            robot = load_nico() if kind == "refine" else None
            guess = screen_guess_of(ds) if kind == "refine" else None
            for s in names:
                held = session == s
                train = ds.select(~held)
                if kind == "m1":
                    err[held] = _xy_mm(_m1(train, ds.c_r[held]), ds.c_s[held])
                elif kind == "m4":
                    err[held] = _xy_mm(_m4(train, ds.c_r[held], seed), ds.c_s[held])
                else:
                    groups = parse_groups(refine_groups)
                    err[held] = _refine_errors(robot, guess, train, ds.select(held), groups)
        out[kind] = session_summary(err, session, names)
        took = time.perf_counter() - t
        log(f"{kind}: {out[kind]['mean_mm']:.2f} mm over the held-out runs ({took:.0f} s)")
    return out


def moved_screen_sessions(
    ds: CalibrationDataset, others, kinds=("m1", "m2", "m3", "m4"), seed: int = 0, log=print
) -> dict:
    """Models of ``kinds`` fitted on all of ``ds`` (the 2-s runs), scored as they are on each
    session of the datasets ``others`` (the 1-s and 3-s runs; the screen moved between)."""
    cfg = TrainConfig()
    px = np.vstack([o.c_r for o in others])
    c_s = np.vstack([o.c_s for o in others])
    label = np.concatenate([[f"{o.meta['duration_s']:g}s_{s}" for s in o.set] for o in others])
    names = list(dict.fromkeys(label))
    out: dict = {"sessions": names, "rows": {s: int(np.sum(label == s)) for s in names}}
    for kind in kinds:
        if kind == "m1":
            pred = _m1(ds, px)
        elif kind == "m4":
            pred = _m4(ds, px, seed)
        else:
            Y = ds.c_s[:, :2] if kind == "m2" else ds.c_s
            model, _ = fit_final(kind, ds.c_r, Y, cfg, seed=seed, grid=nico_grid(ds))
            pred = np.asarray(model(jnp.asarray(px)))
        out[kind] = session_summary(_xy_mm(pred, c_s), label, names)
        log(f"{kind} on the moved-screen sessions: {out[kind]['mean_mm']:.2f} mm")
    return out


def table(result: dict) -> str:
    """The held-out sessions' means as a Markdown table, one column per kind."""
    kinds = [k for k in KINDS if k in result]
    lines = [
        "| held-out session | rows | " + " | ".join(kinds) + " |",
        "|---|---|" + "---|" * len(kinds),
    ]
    for s in result["sessions"]:
        cells = [f"{result[k]['per_session_mm'][s]:.2f}" for k in kinds]
        lines.append(f"| {s} | {result['rows'][s]} | " + " | ".join(cells) + " |")
    lines.append(
        "| **mean** | | " + " | ".join(f"**{result[k]['mean_mm']:.2f}**" for k in kinds) + " |"
    )
    return "\n".join(lines)


def run(out: Path, seed: int = 0, kinds=KINDS, log=print) -> dict:
    jax.config.update("jax_enable_x64", True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ds = from_nico()
    results = {"seed": seed, "runs_2s": leave_one_run_out(ds, kinds, seed, log=log)}
    others = [from_nico(duration_s=d) for d in (1.0, 3.0)]
    inverse = tuple(k for k in kinds if k != "refine")
    if inverse:
        results["moved_screen"] = moved_screen_sessions(ds, others, inverse, seed, log=log)
    results["wall_s"] = time.perf_counter() - t0
    (out / "sessions.json").write_text(json.dumps(results, indent=2))
    log("2-s runs, each held out (x, y error [mm]; refine: joints -> touch on the glass [mm]):")
    log(table(results["runs_2s"]))
    if inverse:
        log("1-s and 3-s sessions (the screen moved), models of all 2-s rows, not re-located:")
        log(table(results["moved_screen"]))
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.experiments.sessions", description=__doc__)
    ap.add_argument("--out", default="experiments/sessions", help="output folder")
    ap.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    ap.add_argument(
        "--models",
        nargs="+",
        choices=KINDS,
        default=list(KINDS),
        help="models to score (default: all)",
    )
    args = ap.parse_args(argv)
    use_compilation_cache()
    return run_command(ap.prog, lambda: run(Path(args.out), args.seed, tuple(args.models)) and 0)


if __name__ == "__main__":
    raise SystemExit(main())
