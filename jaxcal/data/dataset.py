"""The calibration dataset: one record per touch, with the session's metadata.

Saved as Parquet (one row per touch, vectors as fixed-size lists) plus a JSON sidecar with the
metadata; :meth:`CalibrationDataset.load` gives back the same type. :func:`from_nico` reads the
real NICO measurements (nico-2d-calibration) into it, NICO degrees converted to radians.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from jaxcal.data.nico2d import load_2s_runs, load_xy_runs
from jaxcal.errors import InvalidValueError
from jaxcal.fileio import atomic_write
from jaxcal.paths import nico_dataset

STATUSES = ("touch", "miss", "timeout")

#: the trailing size of the per-joint columns: the arm's number of joints
JOINTS = -1
#: column -> (trailing shape, dtype); float columns use NaN for "not recorded"
COLUMNS: dict[str, tuple[tuple[int, ...], str]] = {
    "index": ((), "int64"),
    "set": ((), "str"),  # which target set: grid, line_*, random_Q1..Q4, edge, reference, ...
    "status": ((), "str"),  # touch | miss (no touch after the move) | timeout (move failed)
    "target_px": ((2,), "float64"),  # the target on the screen [px]
    "c_s": ((3,), "float64"),  # simulator target given to IK [m]
    "j_s": ((JOINTS,), "float64"),  # joint goals from IK [rad]
    "j_r": ((JOINTS,), "float64"),  # joints read back after the move [rad]
    "c_r": ((2,), "float64"),  # real touch [px], NaN for a miss
    "duration_s": ((), "float64"),
    "ik_residual_m": ((), "float64"),
    "t_touch_s": ((), "float64"),  # the screen's timestamp of the touch
    "wall_start": ((), "float64"),  # host clock (Unix s) when the move was commanded
    "wall_end": ((), "float64"),  # host clock when the touch record was written
}
#: columns that depend on the host's clock, not on what the robot did
WALL_CLOCK = ("wall_start", "wall_end")
#: the joints of a dataset that does not say (NICO's arm)
DEFAULT_JOINTS = 6


def _dims(shape: tuple[int, ...], n_joints: int) -> tuple[int, ...]:
    return tuple(n_joints if d == JOINTS else d for d in shape)


def _n_joints(meta: dict, records=()) -> int:
    """A dataset's number of joints: its metadata's, else its records', else NICO's."""
    if meta.get("n_joints"):
        return int(meta["n_joints"])
    for r in records:
        if isinstance(r.get("j_s"), list | tuple):
            return len(r["j_s"])
    return DEFAULT_JOINTS


@dataclasses.dataclass
class CalibrationDataset:
    """Touch records as columns (numpy arrays, one row per touch) plus ``meta``: robot, MJCF
    hash, screen resolution and pixel pitch if known, backend, software version, twin profile
    id, the located screen and the height grid of the session."""

    meta: dict
    columns: dict[str, np.ndarray]

    def __post_init__(self):
        unknown = set(self.columns) - set(COLUMNS)
        missing = set(COLUMNS) - set(self.columns)
        if unknown or missing:
            raise InvalidValueError(
                f"dataset columns: unknown {sorted(unknown)}, missing {sorted(missing)}; "
                f"valid: {list(COLUMNS)}"
            )
        n = len(self.columns["index"])
        j_s = np.asarray(self.columns["j_s"])
        joints = j_s.shape[1] if j_s.ndim == 2 else _n_joints(self.meta)
        for k, (shape, dtype) in COLUMNS.items():
            a = np.asarray(self.columns[k], dtype=object if dtype == "str" else dtype)
            shape = _dims(shape, joints)
            if a.shape != (n, *shape):
                raise InvalidValueError(
                    f"dataset column {k!r} has shape {a.shape}, not {(n, *shape)}"
                )
            self.columns[k] = a.astype(str) if dtype == "str" else a
        bad = set(self.columns["status"]) - set(STATUSES)
        if bad:
            raise InvalidValueError(f"dataset status {sorted(bad)}; valid: {list(STATUSES)}")
        touch = self.columns["status"] == "touch"
        rows = np.flatnonzero(touch & ~np.isfinite(self.columns["c_r"]).all(axis=1))
        if len(rows):
            raise InvalidValueError(
                f"dataset rows {rows[:10].tolist()}{' ...' * (len(rows) > 10)} have status "
                "'touch' but NaN or inf in 'c_r': a touch needs its pixels (a miss has status "
                "'miss')"
            )

    def __len__(self) -> int:
        return len(self.columns["index"])

    def __getattr__(self, name):
        cols = self.__dict__.get("columns", {})
        if name in cols:
            return cols[name]
        raise AttributeError(name)

    @classmethod
    def from_records(cls, meta: dict, records: list[dict]) -> CalibrationDataset:
        cols = {}
        joints = _n_joints(meta, records)
        for k, (shape, dtype) in COLUMNS.items():
            shape = _dims(shape, joints)
            vals = [np.nan if r.get(k) is None else r[k] for r in records]
            if shape:
                vals = [
                    np.full(shape, np.nan)
                    if np.isscalar(v)
                    else np.asarray([np.nan if x is None else x for x in v], float)
                    for v in vals
                ]
                cols[k] = np.asarray(vals, float).reshape(len(records), *shape)
            else:
                cols[k] = np.asarray(vals, dtype=object if dtype == "str" else dtype)
        return cls(dict(meta), cols)

    def select(self, mask) -> CalibrationDataset:
        return CalibrationDataset(dict(self.meta), {k: v[mask] for k, v in self.columns.items()})

    @property
    def touched(self) -> np.ndarray:
        return self.columns["status"] == "touch"

    def equals(self, other: CalibrationDataset, ignore=WALL_CLOCK) -> bool:
        """Same records (NaN equal to NaN) and metadata, ignoring host-clock columns."""
        if len(self) != len(other) or self.meta != other.meta:
            return False
        for k, (_, dtype) in COLUMNS.items():
            if k in ignore:
                continue
            a, b = self.columns[k], other.columns[k]
            if dtype == "str" or dtype == "int64":
                if not np.array_equal(a, b):
                    return False
            elif not np.array_equal(a, b, equal_nan=True):
                return False
        return True

    # -- files ----------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write ``path`` (.parquet) and ``path`` with suffix .json (metadata); returns the
        Parquet path."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path).with_suffix(".parquet")
        arrays = {}
        for k, (shape, dtype) in COLUMNS.items():
            a = self.columns[k]
            if shape:
                arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1)), a.shape[1])
            else:
                arrays[k] = pa.array(a.tolist() if dtype == "str" else a)
        # each file whole or not at all (a failed write keeps the old one): the journal the
        # dataset comes from stays the record
        with atomic_write(path, "dataset") as f:
            pq.write_table(pa.table(arrays), f)
        with atomic_write(path.with_suffix(".json"), "dataset metadata") as f:
            f.write(json.dumps(self.meta, indent=2, sort_keys=True).encode())
        return path

    @classmethod
    def load(cls, path) -> CalibrationDataset:
        import pyarrow.parquet as pq

        path = Path(path)
        if path.suffix not in (".parquet", ".json", ""):
            raise InvalidValueError(f"{path}: a dataset is a .parquet file with a .json sidecar")
        data, side = path.with_suffix(".parquet"), path.with_suffix(".json")
        for f in (data, side):
            if not f.is_file():
                raise InvalidValueError(
                    f"{f}: no such file; a dataset is NAME.parquet (the touches) with NAME.json "
                    "(its metadata) beside it"
                )
        try:
            table = pq.read_table(data)
        except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
            raise InvalidValueError(f"{data}: not a readable Parquet file ({exc})") from None
        try:
            meta = json.loads(side.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidValueError(f"{side}: the dataset's metadata is not JSON ({exc})") from None
        extra = sorted(set(table.column_names) - set(COLUMNS))
        missing = [k for k in COLUMNS if k not in table.column_names]
        if extra or missing:
            raise InvalidValueError(
                f"{data}: columns missing {missing}, unknown {extra}; a jaxcal dataset has "
                f"exactly {list(COLUMNS)}"
            )
        cols = {}
        for k, (shape, dtype) in COLUMNS.items():
            c = table.column(k)
            try:
                if shape:
                    flat = np.asarray(c.combine_chunks().flatten(), float)
                    cols[k] = flat.reshape(len(c), -1)
                else:
                    cols[k] = np.asarray(c.to_pylist(), dtype=object if dtype == "str" else dtype)
            except (TypeError, ValueError) as exc:
                raise InvalidValueError(
                    f"{data}: column {k!r} is not {dtype}{list(shape) if shape else ''} ({exc})"
                ) from None
        try:
            return cls(meta, cols)
        except InvalidValueError as exc:
            raise InvalidValueError(f"{data}: {exc}") from None


def file_sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def from_nico(root=None, duration_s: float = 2.0) -> CalibrationDataset:
    """The real NICO data (nico-2d-calibration ``model1/2seconds``, or the 1-s / 3-s folders
    with ``duration_s`` 1 or 3) as a dataset: C_S the commanded targets, C_R the touches, J_S and
    J_R in radians (2-s runs only; the 1-s and 3-s runs kept only x, y targets, touches and joint
    differences: z, J_S and J_R are NaN there). Target pixels were not recorded (NaN)."""
    meta = {
        "robot": "NICO (real), right arm",
        "source": "nico-2d-calibration (Gavura et al., Zenodo 10.5281/zenodo.17167890)",
        "backend": "nico-2d-calibration",
        "resolution_px": [1920, 1080],
        "pixel_pitch_mm": None,
        "duration_s": duration_s,
    }
    if duration_s == 2.0:
        runs = load_2s_runs(root)
        recorded = dict(
            set=runs.session, c_s=runs.target_m, j_s=runs.q_goal, j_r=runs.q_read, c_r=runs.touch_px
        )
    elif duration_s in (1.0, 3.0):
        folder = {1.0: "1second", 3.0: "3seconds"}[duration_s]
        base = Path(root) if root is not None else nico_dataset() / "model1" / folder
        session, target_xy, touch = load_xy_runs(base)
        recorded = dict(set=session, c_s=np.c_[target_xy, np.full(len(session), np.nan)], c_r=touch)
    else:
        raise InvalidValueError(f"NICO runs exist for duration_s 1, 2 or 3, not {duration_s}")
    n = len(recorded["set"])
    # every float column not recorded there is NaN ("not recorded")
    cols = {
        k: np.full((n, *_dims(shape, DEFAULT_JOINTS)), np.nan)
        for k, (shape, dtype) in COLUMNS.items()
        if dtype == "float64"
    }
    cols.update(
        recorded, index=np.arange(n), status=np.full(n, "touch"), duration_s=np.full(n, duration_s)
    )
    return CalibrationDataset(meta, cols)
