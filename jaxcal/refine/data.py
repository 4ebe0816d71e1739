"""What a refinement reads: a calibration dataset (a run folder, a dataset file, or the real NICO
measurements) as :class:`~jaxcal.refine.model.TouchData`, and where its screen was believed to be.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxcal.data.dataset import CalibrationDataset, from_nico
from jaxcal.errors import InvalidValueError
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.refine.model import TouchData
from jaxcal.robot.scene import nominal_screen_frame


def load_dataset(path) -> CalibrationDataset:
    """A calibration run folder (its ``dataset.parquet``), a dataset file (``.parquet``), or a
    folder of the real NICO measurements (nico-2d-calibration, its root or the ``2seconds``
    folder: the 2-s runs, the ones with read-back joints)."""
    path = Path(path)
    if path.is_file() and path.suffix == ".parquet":
        return CalibrationDataset.load(path)
    if path.is_dir():
        if (path / "dataset.parquet").is_file():
            return CalibrationDataset.load(path / "dataset.parquet")
        for root in (path / "model1" / "2seconds", path / "2seconds", path):
            if root.is_dir() and any(root.rglob("*_cartesian_targets.txt")):
                return from_nico(root, duration_s=2.0)
    raise InvalidValueError(
        f"{path} is not a calibration dataset: give a run folder (with dataset.parquet), a "
        ".parquet dataset file, or the nico-2d-calibration folder"
    )


def touches_of(ds: CalibrationDataset, rows=None) -> TouchData:
    """The rows of ``ds`` a refinement can use (optionally only ``rows``, a boolean mask or
    indices): touches with their pixel, and misses (read-back joints, no pixel: the finger
    stayed above the glass). Rows without read-back joints (timeouts; the real 1-s and 3-s
    sessions) are refused: they say nothing about the arm."""
    sel = np.zeros(len(ds), bool)
    sel[np.arange(len(ds)) if rows is None else rows] = True
    usable = np.isin(ds.status, ("touch", "miss")) & np.all(np.isfinite(ds.j_r), axis=1)
    if not usable[sel].any():
        raise InvalidValueError(
            "none of the chosen rows has read-back joints (j_r): a refinement needs them; the "
            "real NICO data have them in the 2-s runs only"
        )
    sel &= usable
    px = np.where((ds.status[sel] == "touch")[:, None], ds.c_r[sel], np.nan)
    return TouchData.from_arrays(ds.j_r[sel], px)


def screen_guess_of(ds: CalibrationDataset) -> ScreenFrame:
    """Where the dataset's screen was believed to be: the screen its calibration located, else
    our scene's placement (with the dataset's resolution)."""
    if ds.meta.get("screen"):
        return ScreenFrame.from_dict(ds.meta["screen"])
    guess = nominal_screen_frame()
    res = tuple(int(r) for r in ds.meta.get("resolution_px") or guess.resolution_px)
    if res != tuple(guess.resolution_px):
        scale = np.array(guess.resolution_px, float) / np.array(res, float)
        return ScreenFrame(guess.origin, guess.u * scale[0], guess.v * scale[1], res)
    return guess
