"""The files of a run folder, named here and nowhere else.

A calibration run (``jaxcal calibrate``, :func:`jaxcal.runs.collect.calibrate`, ``evaluate``,
``collect_spread``, ``collect_active``) writes into one folder:

- ``run.json``: the backend and its options, the procedure's settings, the task;
- ``journal.jsonl``: every call to the hardware and its answer, append-only (resume replays it);
- ``dataset.parquet`` (and its ``dataset.json`` sidecar): the touches;
- ``recording.rrd``: the Rerun recording (an experiment's folder holds one of the whole run);
- ``summary.json``: the run's summary.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from jaxcal.data.dataset import CalibrationDataset, from_nico
from jaxcal.errors import InvalidValueError


@dataclasses.dataclass(frozen=True)
class RunFolder:
    """The folder ``path`` of a run, and the paths of its files."""

    path: Path

    RUN = "run.json"
    JOURNAL = "journal.jsonl"
    DATASET = "dataset.parquet"
    RECORDING = "recording.rrd"
    SUMMARY = "summary.json"

    def __post_init__(self):
        object.__setattr__(self, "path", Path(self.path))

    @property
    def run_file(self) -> Path:
        return self.path / self.RUN

    @property
    def journal(self) -> Path:
        return self.path / self.JOURNAL

    @property
    def dataset(self) -> Path:
        return self.path / self.DATASET

    @property
    def recording(self) -> Path:
        return self.path / self.RECORDING

    @property
    def summary(self) -> Path:
        return self.path / self.SUMMARY


def load_dataset(path) -> CalibrationDataset:
    """A calibration run folder (its ``dataset.parquet``), a dataset file (``.parquet``), or a
    folder of the real NICO measurements (nico-2d-calibration, its root or the ``2seconds``
    folder: the 2-s runs, the ones with read-back joints)."""
    path = Path(path)
    if path.is_file() and path.suffix == ".parquet":
        return CalibrationDataset.load(path)
    if path.is_dir():
        if RunFolder(path).dataset.is_file():
            return CalibrationDataset.load(RunFolder(path).dataset)
        for root in (path / "model1" / "2seconds", path / "2seconds", path):
            if root.is_dir() and any(root.rglob("*_cartesian_targets.txt")):
                return from_nico(root, duration_s=2.0)
    raise InvalidValueError(
        f"{path} is not a calibration dataset: give a run folder (with dataset.parquet), a "
        ".parquet dataset file, or the nico-2d-calibration folder"
    )
