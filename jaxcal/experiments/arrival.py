"""Where the arm came from: ``python -m jaxcal.experiments.arrival [RUN ...]``.

A servo's deadband leaves an error that depends on the direction its joint arrived from, and a
controller knows the previous posture. This measures how much of the touches' error that
explains: each touch's x, y error is regressed on the arrival direction of every joint (the sign
of its goal minus the previous touch's goal), least squares with an intercept, and scored
in sample (R^2) and held out (10 folds: the mean error left with the regression against the
mean error left by the intercept alone).

- **Real NICO** (always): the 2-s rows in recorded order, each run on its own (a run's first
  row has no previous posture and is left out); the error is what the affine pixel -> target
  map fitted on all rows leaves (the part a calibration's simplest model does not explain).
- **Twin runs** (``RUN``: a run folder of ``python -m jaxcal.experiments.m1|m2|m3|m4``): its
  evaluation's touches in the order made, the error the run's model left (touch - wanted, on
  the located screen).

Material would be a held-out error clearly below the intercept's; the figures are printed and
written to ``arrival.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from jaxcal._cache import use_compilation_cache
from jaxcal.data.dataset import CalibrationDataset, from_nico
from jaxcal.errors import InvalidValueError, run_command
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.runs.folder import RunFolder

FOLDS = 10


def explained(err, goals, keep) -> dict:
    """The regression of ``err`` (n, 2) [mm] on the arrival signs of ``goals`` (n, n_joints),
    on the rows ``keep`` (n,) bool whose previous row is their previous posture."""
    signs = np.sign(np.diff(goals, axis=0, prepend=goals[:1]))
    e, d = err[keep], signs[keep]
    if len(e) < 2 * FOLDS:
        raise InvalidValueError(f"{len(e)} rows with a previous posture; at least {2 * FOLDS}")
    X = np.c_[np.ones(len(d)), d]
    W = np.linalg.lstsq(X, e, rcond=None)[0]
    r2 = 1.0 - np.sum((e - X @ W) ** 2) / np.sum((e - e.mean(0)) ** 2)
    folds = np.random.default_rng(0).permutation(len(e)) % FOLDS
    with_, without = np.zeros_like(e), np.zeros_like(e)
    for f in range(FOLDS):
        t = folds != f
        with_[~t] = e[~t] - X[~t] @ np.linalg.lstsq(X[t], e[t], rcond=None)[0]
        without[~t] = e[~t] - e[t].mean(0)
    return {
        "rows": int(len(e)),
        "r2_in_sample": float(r2),
        "shift_mm_per_joint": np.linalg.norm(W[1:], axis=1).tolist(),
        "mean_error_mm": float(np.linalg.norm(e, axis=1).mean()),
        "heldout_without_mm": float(np.linalg.norm(without, axis=1).mean()),
        "heldout_with_mm": float(np.linalg.norm(with_, axis=1).mean()),
    }


def real_nico(ds: CalibrationDataset | None = None) -> dict:
    """The real 2-s rows (see the module docstring)."""
    ds = ds if ds is not None else from_nico()
    A = np.c_[np.ones(len(ds)), ds.c_r]
    W = np.linalg.lstsq(A, ds.c_s[:, :2], rcond=None)[0]
    err = (ds.c_s[:, :2] - A @ W) * 1e3
    runs = np.asarray(ds.set)
    keep = np.r_[False, runs[1:] == runs[:-1]]  # the previous row is of the same run
    return explained(err, np.asarray(ds.j_s, float), keep)


def twin_run(folder) -> dict:
    """A twin experiment's evaluation (see the module docstring)."""
    folder = Path(folder)
    paths = [RunFolder(folder / sub).dataset for sub in ("evaluation", "collection")]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise InvalidValueError(
            f"{folder}: not a run folder of a twin experiment (no {', '.join(missing)}); give "
            "the --out folder of python -m jaxcal.experiments.m1|m2|m3|m4"
        )
    ev, col = (CalibrationDataset.load(p) for p in paths)
    frame = ScreenFrame.from_dict(col.meta["screen"])
    err = (frame.to_sim(ev.c_r) - frame.to_sim(ev.target_px))[:, :2] * 1e3
    touched = np.all(np.isfinite(err), axis=1)
    keep = np.r_[False, touched[1:]]
    return explained(np.where(touched[:, None], err, 0.0), np.asarray(ev.j_s, float), keep)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.experiments.arrival", description=__doc__)
    ap.add_argument("runs", nargs="*", help="run folders of twin experiments")
    ap.add_argument("--out", default="experiments/arrival", help="output folder")
    args = ap.parse_args(argv)
    use_compilation_cache()

    def work() -> int:
        result = {"real_2s": real_nico(), **{str(r): twin_run(r) for r in args.runs}}
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "arrival.json").write_text(json.dumps(result, indent=2))
        print("| data | rows | R^2 | held out, intercept | held out, with arrival |")
        print("|---|---|---|---|---|")
        for name, r in result.items():
            print(
                f"| {name} | {r['rows']} | {r['r2_in_sample']:.3f} | "
                f"{r['heldout_without_mm']:.2f} mm | {r['heldout_with_mm']:.2f} mm |"
            )
        return 0

    return run_command(ap.prog, work)


if __name__ == "__main__":
    raise SystemExit(main())
