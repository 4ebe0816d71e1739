"""A full disk while writing the journal, a model file or a dataset: a clear error that names the
file and the cause, and nothing already recorded lost (the old file stays whole; the journal's
records before the failed one stay readable and a resume drops the torn tail)."""

import errno
import os

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.calib.journal import Journal, JournalError, read_journal
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.fileio import WriteError, atomic_write
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models import io as model_io
from jaxcal.models.io import load_model, save_model
from jaxcal.models.m1 import M1


def _full(*_):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_atomic_write_replaces_whole_or_keeps_the_old_file(tmp_path):
    p = tmp_path / "a.bin"
    with atomic_write(p) as f:
        f.write(b"first")
    assert p.read_bytes() == b"first"
    plain = tmp_path / "plain.bin"
    plain.write_bytes(b"")  # the permissions open() gives a new file here
    assert p.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777
    plain.unlink()
    with pytest.raises(WriteError, match=r"a\.bin: No space left on device \(the disk is full"):
        with atomic_write(p) as f:
            f.write(b"second, half of it")
            _full()
    assert p.read_bytes() == b"first"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.bin"]  # no temporary file left
    with pytest.raises(ZeroDivisionError):  # other errors pass through, nothing left behind
        with atomic_write(p) as f:
            f.write(b"third")
            raise ZeroDivisionError
    assert p.read_bytes() == b"first" and len(list(tmp_path.iterdir())) == 1


def test_a_model_file_written_to_a_full_disk_keeps_the_old_model(tmp_path, monkeypatch):
    px = np.array([[100.0, 100.0], [1800.0, 100.0], [100.0, 1000.0], [1800.0, 1000.0]])
    grid = HeightGrid(np.array([0.3, 0.4]), np.array([-0.1, 0.1]), np.full((2, 2), 0.06))
    model = M1.fit(px, px / 5000.0, grid)
    path = save_model(tmp_path / "m1.eqx", model)
    before = path.read_bytes()

    def half_then_full(f, tree):
        f.write(b"\x00" * 10)
        _full()

    monkeypatch.setattr(model_io.eqx, "tree_serialise_leaves", half_then_full)
    with pytest.raises(
        WriteError, match=r"model file .*m1\.eqx: No space left.*keeps what it held"
    ):
        save_model(path, model)
    monkeypatch.undo()
    assert path.read_bytes() == before
    back, _ = load_model(path)
    np.testing.assert_array_equal(back(jnp.asarray(px)), model(jnp.asarray(px)))


def test_a_journal_append_on_a_full_disk_is_a_clear_error_and_loses_nothing(tmp_path):
    path = tmp_path / "journal.jsonl"
    j = Journal(path)
    j.append({"kind": "start", "n": 1}, durable=True)
    j.append({"kind": "touch", "n": 2}, durable=True)

    class FullDisk:  # writes what fits (half a line), then the disk is full
        def __init__(self, f):
            self.f = f

        def write(self, s):
            self.f.write(s[: len(s) // 2])
            self.f.flush()
            _full()

        def __getattr__(self, name):
            return getattr(self.f, name)

    j._f = FullDisk(j._f)
    with pytest.raises(JournalError, match=r"journal\.jsonl: No space left.*kept.*--resume"):
        j.append({"kind": "touch", "n": 3}, durable=True)
    j._f.f.close()
    assert [r["n"] for r in read_journal(path)[0]] == [1, 2]  # the torn half-line is dropped
    again = Journal(path)  # a resume: the torn tail is cut off, appending goes on
    again.append({"kind": "touch", "n": 3}, durable=True)
    again.close()
    assert [r["n"] for r in read_journal(path)[0]] == [1, 2, 3]


def test_a_dataset_saved_to_a_full_disk_keeps_the_old_one(tmp_path, monkeypatch):
    recs = [
        {"index": i, "set": "s", "status": "touch", "target_px": [100.0 + i, 200.0],
         "c_s": [0.3, 0.0, 0.0], "j_s": [0.0] * 6, "c_r": [100.0 + i, 200.0]}
        for i in range(3)
    ]  # fmt: skip
    ds = CalibrationDataset.from_records({"resolution_px": [1920, 1080]}, recs)
    path = ds.save(tmp_path / "d.parquet")
    import pyarrow.parquet as pq

    monkeypatch.setattr(pq, "write_table", _full)
    with pytest.raises(WriteError, match=r"dataset .*d\.parquet: No space left"):
        ds.select(np.array([True, False, False])).save(path)
    monkeypatch.undo()
    assert len(CalibrationDataset.load(path)) == 3
