"""``--robot`` on the commands that read recorded data (train, refine, relocate): data of another
robot are refused before any work, the message naming both robots; the robot the data record
is taken when ``--robot`` is left out (the real NICO data record none: ``nico-right``)."""

import pytest

from jaxcal.cli import main

pytestmark = pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")


@pytest.fixture(scope="module")
def real(nico_dataset_path):
    return nico_dataset_path / "model1" / "2seconds"


@pytest.mark.parametrize("command", ["train", "refine"])
def test_data_of_another_robot_are_refused_naming_both(command, real, tmp_path, capsys):
    argv = {
        "train": ["train", "--model", "m1", "--data", str(real), "--out", str(tmp_path / "m.eqx")],
        "refine": ["refine", "--data", str(real), "--out", str(tmp_path / "ref")],
    }[command]
    assert main([*argv, "--robot", "wx250s"]) == 2
    err = capsys.readouterr().err
    assert "is of robot 'nico-right'" in err and "'wx250s'" in err and "--robot nico-right" in err
    assert not list(tmp_path.iterdir())  # nothing written


def test_train_then_relocate_check_the_models_robot(real, tmp_path, capsys):
    model = tmp_path / "m1.eqx"
    argv = ["train", "--model", "m1", "--data", str(real), "--out", str(model)]
    assert main([*argv, "--robot", "nico-right"]) == 0  # the data's robot, named
    capsys.readouterr()
    session = real / "exp_random" / "ne"
    out = tmp_path / "moved.eqx"
    argv = ["relocate", "--model", str(model), "--data", str(session), "--out", str(out)]
    assert main([*argv, "--robot", "wx250s"]) == 2
    assert "the model" in capsys.readouterr().err and not out.exists()
