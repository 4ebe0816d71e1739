"""The jaxcal command line: convert and lint end to end (in process and as a console script)."""

import shutil
import subprocess
import sys

import mujoco
import pytest

from jaxcal.cli import main


def test_convert_then_lint_round_trip(tmp_path, nico_urdf_path, capsys):
    out = tmp_path / "nico.xml"
    assert main(["convert", str(nico_urdf_path), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames kept as sites: " in text and "endeffector" in text
    model = mujoco.MjModel.from_xml_path(str(out))
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "endeffector") >= 0
    assert main(["lint", str(out)]) == 0
    assert "0 error(s)" in capsys.readouterr().out


def test_lint_reports_fused_frame_of_the_raw_urdf(nico_urdf_path, capsys):
    assert main(["lint", str(nico_urdf_path)]) == 0  # warnings only
    assert "[fused-frame]" in capsys.readouterr().out
    assert main(["lint", "--strict", str(nico_urdf_path)]) == 1


def test_errors_are_clear_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "arm.txt"
    bad.write_text("x")
    assert main(["lint", str(bad)]) == 2
    assert "valid extensions" in capsys.readouterr().err
    assert main(["convert", str(tmp_path / "missing.urdf"), "-o", str(tmp_path / "o.xml")]) == 2
    assert "error" in capsys.readouterr().err
    assert main([]) == 2
    with pytest.raises(SystemExit):
        main(["calibrate-everything"])


def test_console_script_is_installed():
    exe = shutil.which("jaxcal") or str(
        __import__("pathlib").Path(sys.executable).with_name("jaxcal")
    )
    proc = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "convert" in proc.stdout and "lint" in proc.stdout


def test_python_dash_m_jaxcal_is_the_same_command():
    proc = subprocess.run(
        [sys.executable, "-m", "jaxcal", "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0 and "calibrate" in proc.stdout and "usage: jaxcal" in proc.stdout


def test_user_errors_are_one_line_and_nothing_is_left_behind(tmp_path, capsys):
    """Every missing option named at once, no run folder made; a missing or bad file, a bad
    profile: one line each, no traceback; --version."""
    out = tmp_path / "run"
    assert main(["calibrate", "--backend", "dynamixel", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert all(f"--{k}" in err for k in ("port", "touch")) and "Traceback" not in err
    assert "--config" not in err  # optional: the robot description's servo table
    assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[screen\n")
    assert main(["calibrate", "--out", str(out), "--profile", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not valid TOML" in err and len(err.strip().splitlines()) == 1 and not out.exists()
    assert (
        main(["train", "--model", "m3", "--data", str(tmp_path / "no.parquet"), "--out", "m"]) == 2
    )
    assert "no such file" in capsys.readouterr().err
    assert main(["calibrate", "--out", str(out), "--ik", "sideways"]) == 2
    err = capsys.readouterr().err
    assert "'sideways'" in err and all(k in err for k in ("posture", "starts", "posture+starts"))
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("jaxcal ")


def test_ctrl_c_during_calibrate_says_where_and_how_to_go_on(tmp_path, capsys, monkeypatch):
    import jaxcal.cli.commands as commands

    def interrupted_run(out, *args, progress, **kwargs):  # stands in for a run at touch 41
        progress("touch", 41, 250)
        raise KeyboardInterrupt

    monkeypatch.setattr(commands, "calibrate", interrupted_run)
    argv = ["calibrate", "--backend", "twin", "--out", str(tmp_path / "r")]
    assert main(argv) == 130
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert "interrupted at touch 41/250" in err
    assert f"continue with: jaxcal calibrate --backend twin --out {tmp_path / 'r'} --resume" in err
