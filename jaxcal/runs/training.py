"""From recorded touches to a saved model: what ``jaxcal train`` does.

Training data are the touched rows of a jaxcal dataset (``.parquet``) or of a folder in the real
NICO data format: inputs the real touch pixels C_R, outputs the simulator targets C_S that
produced them (x, y for M2; x, y, z for M3). M1 comes from the dataset's located screen and
height grid (or, on the real data, from an affine fit of the commanded targets; its grid is the
grid session's commanded targets).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from pathlib import Path

import numpy as np

from jaxcal.data.dataset import CalibrationDataset, from_nico
from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.geometry.heights import HeightGrid
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.models.inputs import InputDomain
from jaxcal.models.io import KINDS, save_model
from jaxcal.models.m1 import M1
from jaxcal.models.m2_m3 import HIDDEN
from jaxcal.models.m4_fit import fit_m4
from jaxcal.models.train import TrainConfig, cross_validate_and_fit, fit_final
from jaxcal.runs.folder import RunFolder

log = logging.getLogger(__name__)


@dataclasses.dataclass
class TrainingData:
    px: np.ndarray  # (n, 2) touch pixels
    c_s: np.ndarray  # (n, 3) simulator targets [m] (z NaN where not recorded)
    grid: HeightGrid | None
    screen: ScreenFrame | None
    source: str
    sets: np.ndarray  # (n,) target set / session name
    resolution_px: tuple[int, int]  # the screen's (width, height)
    dataset: CalibrationDataset | None = None  # the whole dataset (M4 needs the joints)

    @property
    def domain(self) -> InputDomain:
        """Where a model trained on these data is valid: the screen and the hull of the touches."""
        return InputDomain.from_touches(self.px, self.resolution_px)

    @property
    def robot_sha256(self) -> str | None:
        """The MJCF hash of the robot whose simulator targets these are (None: not recorded)."""
        return None if self.dataset is None else self.dataset.meta.get("mjcf_sha256")

    @property
    def robot_name(self) -> str | None:
        """The name of the robot description these touches were made with (None: not recorded,
        as in datasets made before descriptions and in the real NICO data)."""
        return None if self.dataset is None else self.dataset.meta.get("robot_name")

    @property
    def robot_ref(self) -> str | None:
        """How the run's metadata refers to its robot (a shipped name or a description path)."""
        return None if self.dataset is None else self.dataset.meta.get("robot_ref")

    @property
    def sha256(self) -> str:
        h = hashlib.sha256()
        for a in (self.px, self.c_s):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()


def nico_grid(ds: CalibrationDataset) -> HeightGrid | None:
    g = ds.select(ds.set == "grid")
    if len(g) == 0 or not np.all(np.isfinite(g.c_s)):
        return None
    return HeightGrid.from_points(g.c_s)


def training_data(path) -> TrainingData:
    """Read a calibration run folder (its dataset), a jaxcal dataset file or a NICO-format
    folder (2-s runs; 1-s / 3-s folders have no z, so only M1 and M2 with an external grid could
    use them: refused here)."""
    path = Path(path)
    if path.is_dir() and RunFolder(path).dataset.is_file():
        path = RunFolder(path).dataset
    if path.is_dir():
        if not any(path.rglob("*_cartesian_targets.txt")):
            raise InvalidValueError(
                f"{path}: neither a run folder (no dataset.parquet) nor a NICO 2-s folder (no "
                "*_cartesian_targets.txt); give a run folder of jaxcal calibrate, a jaxcal "
                "dataset (.parquet) or e.g. nico-2d-calibration/model1/2seconds"
            )
        ds = from_nico(path)
        grid, screen = nico_grid(ds), None
    elif path.suffix in (".parquet", ".json"):
        ds = CalibrationDataset.load(path)
        m = ds.meta
        grid = HeightGrid.from_dict(m["heights"]) if m.get("heights") else None
        screen = ScreenFrame.from_dict(m["screen"]) if m.get("screen") else None
    else:
        raise InvalidValueError(
            f"{path}: training data is a run folder, a .parquet dataset or a NICO folder"
        )
    hit = ds.touched & np.all(np.isfinite(ds.c_r), axis=1) & np.all(np.isfinite(ds.c_s[:, :2]), 1)
    untargeted = int((ds.touched & ~hit).sum())
    why = f" ({untargeted} touches have no simulator target: c_s x, y NaN)" if untargeted else ""
    if hit.sum() < 10:
        raise InvalidValueError(f"{path}: {int(hit.sum())} touched rows{why}; training needs >= 10")
    if untargeted:
        log.warning("%s: %s; left out", path, why.strip(" ()"))
    res = tuple(ds.meta.get("resolution_px") or (screen.resolution_px if screen else ()))
    if len(res) != 2:
        raise InvalidValueError(f"{path}: the data do not record the screen's resolution")
    return TrainingData(ds.c_r[hit], ds.c_s[hit], grid, screen, str(path), ds.set[hit], res, ds)


def train_model(
    kind: str,
    data: TrainingData,
    seed: int = 0,
    cv: bool = True,
    config: TrainConfig | None = None,
    curves: dict | None = None,
    progress=None,
):
    """(model, report): M1 built from the data; M2/M3 trained as in the paper (5-fold CV for the
    report, then on every row; ``config``: the training settings, default the paper's); M4
    refined and its residual trained (:func:`fit_m4`). ``curves``: a dict that M2/M3/M4 fill
    with their training loss per epoch (``"fold 1"`` .. and ``"all rows"``, the deployed model).
    ``progress(step, done, total)``: called as the training goes (the procedure's callback)."""
    check_choice("model", kind, KINDS)
    report: dict = {"kind": kind, "n_train": int(len(data.px)), "source": data.source, "seed": seed}
    if kind == "m4":
        if data.dataset is None:
            raise InvalidValueError("m4 needs the dataset's joints: load it with training_data")
        model, rep = fit_m4(data.dataset, seed=seed, curves=curves, progress=progress)
        return model, {**report, **rep}
    if kind in ("m1", "m2") and data.grid is None:
        raise InvalidValueError(f"{kind} needs a height grid: the data have none (no grid session)")
    if kind == "m1":
        if data.screen is not None:
            model = M1.from_calibration(data.screen, data.grid)
            report["fit"] = "located screen and measured height grid of the collection"
        else:
            model = M1.fit(data.px, data.c_s[:, :2], data.grid)
            report["fit"] = "affine least squares of the commanded targets (no located screen)"
        err = np.linalg.norm(np.asarray(model(data.px))[:, :2] - data.c_s[:, :2], axis=1)
        report["train_err_mm"] = float(err.mean() * 1e3)
        if progress is not None:  # built, not trained: one step
            progress("built from the collection", 1, 1)
        return model, report
    if kind == "m3" and not np.all(np.isfinite(data.c_s)):
        raise InvalidValueError("m3 needs the targets' z: these data did not record it")
    Y = data.c_s[:, :2] if kind == "m2" else data.c_s
    cfg = config or TrainConfig()
    report["hyper"] = {
        **dataclasses.asdict(cfg),
        "hidden": HIDDEN[kind],
        "activation": "relu",
        "loss": "mse of standardised outputs",
    }
    step = f"{cfg.folds} folds and all rows" if cv else "all rows"
    epochs = None if progress is None else (lambda done, total: progress(step, done, total))
    if cv:
        res, model, hist = cross_validate_and_fit(
            kind, data.px, Y, cfg, seed=seed, grid=data.grid, progress=epochs
        )
        report["cv_heldout_err_mm"] = float(res.mean_err_m * 1e3)
        if curves is not None:
            curves.update({f"fold {f + 1}": h for f, h in enumerate(res.history[0])})
    else:
        model, hist = fit_final(kind, data.px, Y, cfg, seed=seed, grid=data.grid)
    if curves is not None:
        curves["all rows"] = hist
    report["final_loss"] = float(hist[-1])
    return model, report


def save_trained(path, model, report: dict, data: TrainingData) -> Path:
    """Write a model trained on ``data`` (``report``: its training report) with what a model
    file records of its data: their hash, the calibrated area, the robot (its MJCF hash and
    description name) and the training report."""
    return save_model(
        path,
        model,
        hyper=report.get("hyper"),
        data_sha256=data.sha256,
        domain=data.domain,
        extra={"training": report, "robot_ref": data.robot_ref},
        robot_sha256=data.robot_sha256,
        robot=data.robot_name,
    )
