"""Re-location's file side: one session's touches read from a dataset or a NICO-format folder
(:func:`read_session`), and a model file relocated into a copy whose header records the fit
(:func:`relocate_model`, what ``jaxcal relocate`` runs). The fit itself is
:mod:`jaxcal.models.relocate`'s."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from jaxcal.data.dataset import CalibrationDataset
from jaxcal.data.nico2d import load_2s_runs, load_xy_runs
from jaxcal.errors import InvalidValueError, JaxcalError, ShapeError
from jaxcal.models.io import load_predictor
from jaxcal.models.relocate_fit import (
    MIN_TOUCHES,
    STRETCH_SD,
    WHY_THREE,
    fit_relocation,
    spanning_touches,
)
from jaxcal.runs.folder import RunFolder


@dataclasses.dataclass(frozen=True)
class Session:
    """The touches of one session (one screen placement): its ``name``, the ``source`` it was
    read from, ``px`` (n, 2) touches [px] (NaN where a row has none; row i is line i of the
    session's files) and ``target_m`` (n, 3) simulator targets [m] (z NaN where not recorded);
    ``meta``: the dataset's metadata (its robot; empty for NICO-format folders, NICO's)."""

    name: str
    source: str
    px: np.ndarray
    target_m: np.ndarray
    meta: dict = dataclasses.field(default_factory=dict)


def read_session(path) -> Session:
    """One session's touches: a jaxcal dataset (.parquet, its touched rows; others NaN) or a
    NICO-format folder of one session (2-s ``*_cartesian_targets.txt`` or 1-s / 3-s
    ``*_position_target.txt`` files, e.g. ``model1/1second/exp_random/ne``)."""
    path = Path(path)
    if not path.exists():
        raise InvalidValueError(f"{path}: no such file or folder")
    try:
        return _read_session(path)
    except (OSError, ValueError) as exc:  # a malformed file; our own errors pass through
        if isinstance(exc, JaxcalError):
            raise
        raise InvalidValueError(f"{path}: cannot read it as a session: {exc}") from None


def _read_session(path: Path) -> Session:
    if path.is_dir() and RunFolder(path).dataset.is_file():  # a run folder: its dataset
        path = RunFolder(path).dataset
    if path.is_file():
        if path.suffix not in (".parquet", ".json"):
            raise InvalidValueError(f"{path}: a session is a jaxcal dataset (.parquet) or a folder")
        ds = CalibrationDataset.load(path)
        px = np.where(ds.touched[:, None], ds.c_r, np.nan)
        return Session(path.stem, str(path), px, np.asarray(ds.c_s, float), ds.meta)
    if any(path.rglob("*_cartesian_targets.txt")):
        runs = load_2s_runs(path)
        names, px, target = runs.session, runs.touch_px, runs.target_m
    elif any(path.rglob("*_position_target.txt")):
        names, xy, px = load_xy_runs(path)
        target = np.c_[xy, np.full(len(xy), np.nan)]
    else:
        raise InvalidValueError(
            f"{path}: no NICO session files (*_cartesian_targets.txt or *_position_target.txt); "
            "give a session folder, a run folder of jaxcal calibrate or a jaxcal dataset (.parquet)"
        )
    sessions = list(dict.fromkeys(names.tolist()))
    if len(sessions) != 1:
        raise InvalidValueError(
            f"{path} holds {len(sessions)} sessions {sessions}; the screen may stand elsewhere "
            "in each: give the folder of one of them"
        )
    return Session(sessions[0], str(path), np.asarray(px, float), np.asarray(target, float))


def _rows(touches, px) -> np.ndarray:
    rows, n = np.asarray(list(touches)), len(px)
    if rows.ndim != 1 or not np.issubdtype(rows.dtype, np.integer):
        raise InvalidValueError(f"touches must be row numbers (integers), got {touches!r}")
    if len(rows) < MIN_TOUCHES:
        raise InvalidValueError(
            f"{len(rows)} touches given; a relocation needs at least {MIN_TOUCHES}: {WHY_THREE}"
        )
    if len(set(rows.tolist())) != len(rows):
        raise InvalidValueError(f"touches {rows.tolist()} repeat a row")
    out = rows[(rows < 0) | (rows >= n)]
    if len(out):
        raise InvalidValueError(f"rows {out.tolist()} do not exist: valid rows are 0..{n - 1}")
    missed = [int(i) for i in rows if not np.all(np.isfinite(px[i]))]
    if missed:
        raise InvalidValueError(f"rows {missed} have no touch (NaN): choose touched rows")
    return rows


def relocate_model(
    model_path,
    px,
    targets,
    out_path,
    *,
    height=False,
    touches=None,
    transform: str = "rigid",
    n_touches: int = MIN_TOUCHES,
    stretch_sd: float | None = STRETCH_SD,
) -> dict:
    """Fit the relocation of the model in ``model_path`` to touches ``px`` (n, 2) [px] of the
    moved screen and their ``targets`` (n, 2|3) [m], and write ``out_path``: a copy of the model
    file whose header records it. ``touches``: the rows to fit (default the ``n_touches`` of
    :func:`spanning_touches`); ``transform`` and ``stretch_sd`` as :func:`fit_relocation`'s.
    A file already relocated is relocated again from its relocated predictor, and the copy
    records the composition (``new.then(old)``). Returns the fit's report (see
    :func:`fit_relocation`) with ``rows``, ``relocation`` (this fit) and ``composed`` (the
    file's); refuses to write a fit that did not converge."""
    model_path, out_path = Path(model_path), Path(out_path)
    if out_path.resolve() == model_path.resolve():
        raise InvalidValueError(f"output {out_path} would overwrite the model; give another one")
    predict = load_predictor(model_path)
    px, t = np.asarray(px, dtype=float), np.asarray(targets, dtype=float)
    if px.ndim != 2 or px.shape[1] != 2 or t.ndim != 2 or len(t) != len(px):
        raise ShapeError(f"px (n, 2) and targets (n, 2|3) expected; got {px.shape}, {t.shape}")
    rows = spanning_touches(px, n_touches) if touches is None else _rows(touches, px)
    reloc, report = fit_relocation(
        predict, px[rows], t[rows], transform=transform, height=height, stretch_sd=stretch_sd
    )
    if not report["converged"]:
        raise InvalidValueError(
            f"the relocation fit did not converge in {report['steps']} steps on rows "
            f"{rows.tolist()}; nothing written (try other touches)"
        )
    old = predict.relocation
    composed = reloc if old is None else reloc.then(old)
    report.update(rows=rows.tolist(), relocation=reloc.to_dict(), composed=composed.to_dict())
    keep = ("rows", "n_touches", "transform", "height", "angle_deg", "shift_px", "stretch")
    keep += ("dz_mm", "residual_mm")
    fits = [*predict.header.get("relocation_fits", []), {k: report[k] for k in keep}]
    header = {**predict.header, "relocation": composed.to_dict(), "relocation_fits": fits}
    raw = model_path.read_bytes()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_bytes(json.dumps(header).encode() + raw[raw.index(b"\n") :])
    return {**report, "out": str(out_path)}
