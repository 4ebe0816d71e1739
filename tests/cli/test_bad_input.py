"""Bad input gets a clear error naming the file or field and what was expected, never a traceback.

Item by item (the rest are tested where their code is):

- malformed, unsupported URDF/MJCF, missing files: tests/modelio/test_lint.py (malformed XML,
  unknown extension, missing file), tests/modelio/test_convert.py (floating joint, duplicate
  names, missing URDF), here through ``jaxcal convert`` and ``RobotModel.from_xml``;
- missing meshes: tests/modelio/test_convert.py::test_missing_mesh_is_reported_and_skipped;
- wrong joint counts or names: here (robot models, arm commands), tests/backends/test_dynamixel.py
  (motor configs), tests/models/test_predictor_inputs.py (pixel arrays);
- NaN/inf joints or targets: here (arm goals), tests/kinematics/test_ik.py (IK targets),
  tests/models/test_predictor_inputs.py (checked predictors);
- pixels off the screen: tests/models/test_predictor_inputs.py (checked predictors), here
  (relocation);
- unreachable targets: here (the calibration refuses the goal before it is sent);
- model files corrupt, truncated, of another robot, kind or format version: here and
  tests/models/test_models.py;
- datasets with missing or extra columns, NaN rows, missing sidecar: here;
- profiles with unknown keys or out-of-range values: tests/backends/test_twin.py;
- a motor config naming servos the bus lacks: tests/backends/test_dynamixel.py (missing servo);
- a serial port that does not exist or is busy: tests/backends/test_dynamixel.py; an input
  device that does not exist, is not a touchscreen or is grabbed:
  tests/backends/test_evdev_screen.py;
- a float64 computation called with JAX in float32: here.
"""

import json

import numpy as np
import pytest

import jaxcal
from jaxcal.cli import main as cli
from jaxcal.data.dataset import COLUMNS, CalibrationDataset
from jaxcal.errors import InvalidValueError, JaxcalError, LimitError, ModelError, ShapeError
from jaxcal.geometry.heights import HeightGrid
from jaxcal.models.io import ModelFileError, load_model, read_header, save_model
from jaxcal.models.m1 import M1

PX = np.array([[100.0, 100.0], [1800.0, 100.0], [100.0, 1000.0], [1800.0, 1000.0]])
GRID = HeightGrid(np.array([0.3, 0.4]), np.array([-0.1, 0.1]), np.full((2, 2), 0.06))


def _cli_error(capsys, *args) -> str:
    assert cli(list(args)) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "error:" in err, err
    return err


def _dataset(n=4) -> CalibrationDataset:
    rows = []
    for i in range(n):
        rows.append(
            {"index": i, "set": "grid", "status": "touch", "target_px": [100.0 * i, 50.0],
             "c_s": [0.3, 0.0, 0.06], "j_s": [0.0] * 6, "j_r": [0.0] * 6,
             "c_r": [100.0 * i + 3, 52.0], "duration_s": 2.0, "ik_residual_m": 0.0,
             "t_touch_s": float(i), "wall_start": 0.0, "wall_end": 1.0}
        )  # fmt: skip
    return CalibrationDataset.from_records({"robot": "test"}, rows)


def test_model_files_truncated_foreign_newer_or_of_another_robot(tmp_path):
    path = save_model(tmp_path / "m1.eqx", M1.fit(PX, PX / 5000.0, GRID), robot_sha256="a" * 64)
    raw = path.read_bytes()
    header, body = read_header(path), raw.split(b"\n", 1)[1]
    (tmp_path / "short.eqx").write_bytes(raw[:-40])
    with pytest.raises(ModelFileError, match=r"short\.eqx: its m1 parameters are truncated"):
        load_model(tmp_path / "short.eqx")
    (tmp_path / "newer.eqx").write_bytes(
        json.dumps({**header, "format": "jaxcal-model/2"}).encode() + b"\n" + body
    )
    with pytest.raises(ModelFileError, match=r"format 'jaxcal-model/2', this jaxcal reads only"):
        load_model(tmp_path / "newer.eqx")
    with pytest.raises(ModelFileError, match=r"holds a m1 model, not m3"):
        load_model(path, "m3")
    assert load_model(path)[1]["robot_mjcf_sha256"] == "a" * 64


def test_a_model_of_another_robot_is_refused_before_the_run(tmp_path):
    from jaxcal.calib.procedure import CalibrationConfig, CalibrationResult
    from jaxcal.robot.nominal_scene import nominal_screen_frame
    from jaxcal.runs.collect import evaluate

    path = save_model(tmp_path / "m1.eqx", M1.fit(PX, PX / 5000.0, GRID), robot_sha256="b" * 64)
    collection = CalibrationResult(nominal_screen_frame(), None, None, 0, _dataset())
    with pytest.raises(InvalidValueError, match=r"another robot model \(MJCF sha256 bbbbbbbbbbbb"):
        evaluate(
            tmp_path / "ev", path, collection, "twin", CalibrationConfig(),
            load_model=load_model, n_random=4, n_edge=0,
        )  # fmt: skip
    assert not (tmp_path / "ev" / "journal.jsonl").exists()
    mine = save_model(tmp_path / "wx.eqx", M1.fit(PX, PX / 5000.0, GRID), robot="wx250s")
    assert load_model(mine)[1]["robot_name"] == "wx250s"
    with pytest.raises(InvalidValueError, match=r"robot 'wx250s', this run's is 'nico-right'"):
        evaluate(
            tmp_path / "ev2", mine, collection, "twin", CalibrationConfig(),
            load_model=load_model, n_random=4, n_edge=0,
        )  # fmt: skip
    assert not (tmp_path / "ev2" / "journal.jsonl").exists()


def test_datasets_with_missing_or_extra_columns_nan_rows_or_no_sidecar(tmp_path, capsys):
    import pyarrow.parquet as pq

    ds = _dataset()
    path = ds.save(tmp_path / "ok.parquet")
    table = pq.read_table(path)
    pq.write_table(table.drop(["c_r"]), tmp_path / "missing.parquet")
    pq.write_table(table.append_column("notes", table.column("set")), tmp_path / "extra.parquet")
    for name in ("missing", "extra"):
        (tmp_path / f"{name}.json").write_text("{}")
    with pytest.raises(InvalidValueError, match=r"missing\.parquet: columns missing \['c_r'\]"):
        CalibrationDataset.load(tmp_path / "missing.parquet")
    with pytest.raises(InvalidValueError, match=r"unknown \['notes'\]; a jaxcal dataset has"):
        CalibrationDataset.load(tmp_path / "extra.parquet")
    cols = {k: v.copy() for k, v in ds.columns.items()}
    cols["c_r"][2] = np.nan
    with pytest.raises(InvalidValueError, match=r"rows \[2\] have status 'touch' but NaN or inf"):
        CalibrationDataset(ds.meta, cols)
    (tmp_path / "ok.json").unlink()
    err = _cli_error(capsys, "train", "--model", "m1", "--data", str(path), "--out", "x.eqx")
    assert "ok.json: no such file" in err
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    (tmp_path / "junk.json").write_text("{}")
    with pytest.raises(InvalidValueError, match=r"junk\.parquet: not a readable Parquet file"):
        CalibrationDataset.load(tmp_path / "junk.parquet")
    assert set(COLUMNS) == set(ds.columns)


def test_robot_files_and_joint_names(tmp_path, capsys):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    assert "bad.urdf" in _cli_error(capsys, "convert", str(bad), "-o", str(tmp_path / "o.xml"))
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match=r"MuJoCo cannot compile .*broken\.xml"):
        jaxcal.RobotModel.from_xml(broken)
    with pytest.raises(ModelError, match=r"model file not found: .*nothing\.xml"):
        jaxcal.RobotModel.from_xml(tmp_path / "nothing.xml")
    nico = jaxcal.load_nico()
    with pytest.raises(JaxcalError, match=r"r_elbow_z"):
        jaxcal.RobotModel.from_mj_model(nico.mj_model, [*nico.joint_names[:3], "r_elbow_z"])


def test_arm_commands_of_the_wrong_size_or_not_finite():
    from jaxcal.backends.twin import make_twin

    arm, _ = make_twin()
    q = arm.read_joints()
    with pytest.raises(ShapeError, match=r"q_goal must have shape \(6,\)"):
        arm.move_to(q[:5], 1.0)
    with pytest.raises(LimitError, match="NaN or inf"):
        arm.move_to(np.where(np.arange(6) == 2, np.inf, q), 1.0)
    with pytest.raises(LimitError, match="duration must be a positive number"):
        arm.move_to(q, float("nan"))


def test_targets_out_of_reach_are_noted_and_warned(caplog):
    """The arm touches the nearest pose it reaches; the dataset's metadata names the targets."""
    from types import SimpleNamespace

    from jaxcal.calib.procedure import UNREACHABLE_M, Calibration, CalibrationConfig

    res = np.array([1e-6, 2 * UNREACHABLE_M, np.nan, 1e-4])
    cal = SimpleNamespace(
        aim=SimpleNamespace(
            solve_glass=lambda c: (np.zeros((4, 6)), res),
            solve=lambda c, q_init: (np.zeros((4, 6)), res),
        ),
        cfg=CalibrationConfig(),
        meta={},
        touch_one=lambda i, *a: {"index": i},
        progress=lambda *a: None,
    )
    with caplog.at_level("WARNING", logger="jaxcal.calib.procedure"):
        Calibration.touch_all(cal, lambda px: np.zeros((len(px), 3)), [("grid", np.ones((4, 2)))])
    assert [u["touch"] for u in cal.meta["unreachable"]] == [1, 2]
    assert "2 of 4 targets are out of the arm's reach" in caplog.text


def test_float64_computations_called_in_float32_name_the_line_to_add(tmp_path):
    """Library functions never switch float64 on for the caller's process: a calibration run,
    the refinement and M4's fit, called from a program that left JAX in float32, raise the
    error that names the line to add, before anything is written."""
    import subprocess
    import sys

    script = f"""
import jaxcal, jax
from pathlib import Path
from jaxcal.errors import Float64Required
from jaxcal.runs.collect import calibrate
from jaxcal.models import M1
from jaxcal.models.m4_fit import fit_m4
from jaxcal.refine import Refinement, TouchModel
from jaxcal.robot.nominal_scene import nominal_screen_frame
out = Path({str(tmp_path / "run")!r})
calls = [
    lambda: calibrate(out, "twin", target_map=M1.from_calibration),
    lambda: Refinement(TouchModel(jaxcal.load_nico(), nominal_screen_frame())),
    lambda: fit_m4(None),
]
for call in calls:
    try:
        call()
    except Float64Required as exc:
        print(exc)
print("written:", out.exists(), "x64:", jax.config.jax_enable_x64)
"""
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    lines = run.stdout.splitlines()
    assert run.returncode == 0 and len(lines) == 4, run.stdout + run.stderr
    for line, what in zip(lines, ("a calibration run", "the refinement", "fitting m4")):
        assert line.startswith(what) and 'jax.config.update("jax_enable_x64", True)' in line
    assert lines[3] == "written: False x64: False"


def test_a_missing_motor_config_is_refused_before_the_refinement_runs(tmp_path, capsys):
    from conftest import require_shared

    from jaxcal.paths import nico_dataset

    data = require_shared(nico_dataset)
    gone = tmp_path / "nico_motors.json"
    argv = [
        "refine",
        "--data",
        str(data),
        "--out",
        str(tmp_path / "r"),
        "--motor-config",
        str(gone),
    ]
    assert cli(argv) == 2
    out, err = capsys.readouterr()
    assert f"cannot read NICO motor config {gone}" in err and "Traceback" not in err
    assert "refining from" not in out + err  # refused before the fit
