"""``jaxcal robot init`` on an arm jaxcal has never seen: a 4-joint arm built here, with no
actuators, no keyframe and no screen. The description it writes loads, runs the procedure on
its twin and a refinement of the touches, and the Dynamixel backend refuses its servo table's
placeholders, naming each."""

import json

import numpy as np
import pytest

from jaxcal.backends.dynamixel import DynamixelArm
from jaxcal.backends.open import BackendSpec
from jaxcal.backends.twin import random_profile
from jaxcal.backends.twin.profile import TwinProfile
from jaxcal.calib.procedure import CalibrationConfig
from jaxcal.cli import main
from jaxcal.errors import InvalidValueError
from jaxcal.kinematics.fk import ForwardKinematics
from jaxcal.models.m1 import M1
from jaxcal.paths import REPO_ROOT
from jaxcal.robot.description import load_robot
from jaxcal.runs.collect import calibrate, collect_spread
from jaxcal.runs.refine_job import run_refinement

ARM = (REPO_ROOT / "docs" / "examples" / "my_arm.xml").read_text()  # the docs' example arm
JOINTS = ("turn", "lift", "bend", "tilt")


@pytest.fixture(scope="module")
def described(tmp_path_factory):
    """The arm's model file and the description `jaxcal robot init` writes for it."""
    root = tmp_path_factory.mktemp("pen4")
    (root / "pen4.xml").write_text(ARM)
    argv = ["robot", "init", str(root / "pen4.xml"), "--tip", "pen:0.085,0,0"]
    argv += ["--tip-axis", "1,0,0", "--out", str(root / "desc")]
    assert main(argv) == 0
    return root, root / "desc" / "pen4.toml"


def test_the_description_holds_the_chain_limits_tip_screen_and_todos(described, capsys):
    root, path = described
    desc = load_robot(path)
    assert desc.joint_names == JOINTS
    model = desc.model()
    np.testing.assert_allclose(model.lower, [-2.6, -1.5, -0.3, -2.2])
    np.testing.assert_allclose(model.upper, [2.6, 1.5, 2.7, 2.2])
    assert desc.tool.body == "pen" and desc.tool.pos_m == (0.085, 0.0, 0.0)
    assert desc.tool.axis == (1.0, 0.0, 0.0)
    assert desc.screen is not None and desc.screen.center_m[0] > 0.1  # in front of the base
    assert all(m.todo for m in desc.servos)
    # the twin's servos were added and home is above the screen's centre
    assert model.mj_model.nu == len(JOINTS)
    tip = np.asarray(ForwardKinematics(model).position(model.keyframe()))
    np.testing.assert_allclose(tip, np.add(desc.screen.center_m, [0, 0, 0.1]), atol=1e-3)
    with pytest.raises(InvalidValueError, match=r"servos\.joints\.turn: id, model.*tilt"):
        DynamixelArm("/dev/null", robot=desc)
    # an existing description is kept unless --force
    argv = ["robot", "init", str(root / "pen4.xml"), "--tip", "pen:0.085,0,0"]
    assert main(argv + ["--out", str(path.parent)]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.slow
def test_the_procedure_and_a_refinement_run_on_its_twin(described, tmp_path):
    _, path = described
    desc = load_robot(path)
    profile = random_profile(2, 1.0, base=TwinProfile.nominal(desc))
    profile_path = str(profile.save(tmp_path / "p.toml"))
    twin = BackendSpec("twin", profile=profile_path, robot=str(path))
    small = CalibrationConfig(
        grid_shape=(2, 3), line_counts=(3, 3, 0, 0, 0, 0, 0), random_per_quadrant=1
    )
    result = calibrate(tmp_path / "m1", twin, small, target_map=M1.from_calibration, record=False)
    summary = json.loads((tmp_path / "m1" / "summary.json").read_text())
    assert summary["misses"] == 0 and summary["unreachable"] == 0
    assert summary["m1_error_mm"]["mean"] < 5.0
    assert result.height_misses == 0
    collect_spread(tmp_path / "spread", twin, CalibrationConfig(), n_touches=24, record=False)
    report = run_refinement(
        tmp_path / "spread", tmp_path / "ref", record=False, figures=False, print_fn=lambda s: None
    )
    assert report["converged"]
    # the refined arm and screen predict the touches (24, 3 of them reference ones) several
    # times better than the nominal
    assert report["forward_mm"] < 0.5 * report["forward_mm_before"]
