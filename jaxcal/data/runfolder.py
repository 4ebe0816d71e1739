"""The files of a run folder, named here and nowhere else.

A calibration run (``jaxcal calibrate``, :func:`jaxcal.calib.run.calibrate`, ``evaluate``,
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
