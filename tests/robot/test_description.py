"""Robot descriptions: NICO's right arm as data gives today's numbers, and a wrong description is
refused with its path in the file and the valid choices."""

import re
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import require_shared
from support import nico_right as C
from support.nico_right import nico_right_with

from jaxcal.calib.config import CalibrationConfig
from jaxcal.cli import main as cli
from jaxcal.errors import InvalidValueError, ModelError, NameNotFoundError
from jaxcal.paths import shared_path
from jaxcal.refine.groups import priors_of
from jaxcal.robot.assembly import MissingMeshWarning
from jaxcal.robot.description import SHIPPED, load_robot, robot_names
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.robot.servo_table import MotorConfig

NICO = SHIPPED["nico-right"]


def test_nico_right_as_data_gives_todays_numbers():
    d = load_robot("nico-right")
    assert d.name == "nico-right" and d.joint_names == C.JOINT_NAMES
    assert d.max_speed_rad_s == C.MAX_JOINT_SPEED_RAD_S
    motor_json = require_shared(shared_path, "nico", "nico_humanoid_upper_rh7d_ukba.json")
    assert (
        MotorConfig.from_description(d).motors
        == MotorConfig.from_json(motor_json, C.JOINT_NAMES).motors
    )
    robot = d.model()
    np.testing.assert_array_equal(robot.lower, C.JOINT_LOWER_RAD)
    np.testing.assert_array_equal(robot.upper, C.JOINT_UPPER_RAD)
    assert d.tool.site == "fingertip" and d.tool.pad_geom == "right_index_pad"
    assert d.tool.clearance_geoms == ("right_palm", "right_wrist", "right_lower_arm")
    assert d.tool.min_clearance_m == 0.004  # the procedure's, unless set in its config
    assert CalibrationConfig().min_clearance_m is None
    assert d.height_grid == (4, 9)  # the paper's; the procedure's unless set in its config
    assert CalibrationConfig().grid_shape is None
    assert d.search_block_m == 0.005 and CalibrationConfig().search_block_m is None
    assert (d.protocol, d.ticks_per_rev) == (1.0, 4096)
    frame, ours = nominal_screen_frame(d), nominal_screen_frame()
    np.testing.assert_array_equal(frame.origin, ours.origin)
    np.testing.assert_array_equal(frame.u, ours.u)
    np.testing.assert_array_equal(frame.v, ours.v)
    assert frame.resolution_px == ours.resolution_px == d.screen.resolution_px
    deg = np.pi / 180  # the priors jaxcal had in code before they were data, unit by unit
    want = {  # group: (shape, sd, lower, upper)
        "joint_offset": (6, 2 * deg, -10 * deg, 10 * deg),
        "joint_gain_error": (6, 0.01, -0.05, 0.05),
        "body_offset": ((4, 3), 0.002, -0.01, 0.01),
        "fingertip": (3, 0.005, -0.02, 0.02),
        "screen_position": (3, 0.03, -0.15, 0.15),
        "screen_rotation": (3, 0.05, -0.3, 0.3),
        "pixel_pitch": (2, 0.005, -0.03, 0.03),
        "skew": (1, 0.2 * deg, -1 * deg, 1 * deg),
        "servo_blend": (6, 0.5, -0.25, 1.25),
        "gravity_compliance": (6, 0.02, -0.02, 0.1),
    }
    got = priors_of(d)
    assert set(got) == set(want)
    for g, (shape, sd, lower, upper) in want.items():
        p = got[g]
        assert p.mean.shape == np.zeros(shape).shape and not p.mean.any(), g
        np.testing.assert_allclose(
            [p.sd, p.lower, p.upper],
            np.broadcast_to(np.array([sd, lower, upper])[:, None], (3, p.mean.size)).reshape(
                3, *p.mean.shape
            ),
            rtol=1e-12,
            err_msg=g,
        )


def test_the_shipped_robots_are_listed_by_name_and_on_the_command_line(capsys):
    assert robot_names() == ["nico-left", "nico-right", "wx250s"] == sorted(SHIPPED)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissingMeshWarning)  # the WidowX's, tested below
        assert cli(["robots"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^nico-right +NICO humanoid's right arm", out, re.M), out
    assert re.search(r"^wx250s +Trossen WidowX 250", out, re.M), out


def test_a_model_without_its_meshes_loads_with_shapes_and_a_warning_naming_the_files(tmp_path):
    require_shared(shared_path, "robots", "trossen_wx250s", "wx250s.xml")
    copy = tmp_path / "wx250s.toml"  # a fresh path: loaded (and warned of) here, not cached
    text = SHIPPED["wx250s"].read_text()
    copy.write_text(
        text.replace('"wx250s-twin.toml"', f'"{SHIPPED["wx250s"].parent}/wx250s-twin.toml"')
    )
    with pytest.warns(MissingMeshWarning, match=r"wx250s_1_base\.stl.*wx250s_7_gripper\.stl"):
        d = load_robot(copy)
    assert d.search_block_m == 0.012  # its servos' deadbands: a descent's lag wanders more
    m = d.model(scene=True).mj_model
    shapes = {
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g): int(m.geom_type[g])
        for g in range(m.ngeom)
    }
    assert shapes["wx250s/upper_arm_link/wx250s_3_upper_arm"] == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert shapes["stylus_tip"] == mujoco.mjtGeom.mjGEOM_SPHERE  # the tool the description adds
    assert mujoco.mjtGeom.mjGEOM_MESH not in shapes.values()
    # the kinematics are the model's: the stylus's tip at home where the gripper frame puts it
    dd = mujoco.MjData(m)
    dd.qpos[:] = m.key_qpos[0]
    mujoco.mj_kinematics(m, dd)
    g = dd.body("wx250s/gripper_link")
    tip = g.xpos + g.xmat.reshape(3, 3) @ np.array(d.tool.pos_m)
    np.testing.assert_allclose(dd.site("fingertip").xpos, tip, atol=1e-12)


def test_the_identity_follows_the_files(tmp_path):
    d = load_robot("nico-right")
    assert load_robot(NICO).sha256 == d.sha256  # by name and by path: one robot
    model = tmp_path / "arm.xml"
    model.write_text(d.model_path.read_text().replace("<compiler", "<!-- copy -->\n<compiler", 1))
    text = NICO.read_text().replace('model = "nico_right_arm.xml"', f'model = "{model}"')
    text = text.replace('scene = "scene.xml"', f'scene = "{d.scene_path}"')
    text = text.replace('"nico-right-twin.toml"', f'"{d.twin.default_profile}"')
    (tmp_path / "copy.toml").write_text(text)
    assert load_robot(tmp_path / "copy.toml").sha256 != d.sha256


def _with(tmp_path, old: str, new: str) -> Path:
    return nico_right_with(tmp_path / "robot.toml", old, new)


@pytest.mark.parametrize(
    "old, new, error, message",
    [
        ("schema = 1", "schema = 1\ncolour = 3", InvalidValueError, r"unknown key colour; valid"),
        (
            "min_clearance_m = 0.004",
            "min_clearence_m = 0.004",
            InvalidValueError,
            r"tool.min_clearance_m is missing; did you mean min_clearence_m",
        ),
        ('site = "fingertip"', 'site = "fingertop"', NameNotFoundError, r"fingertop.*fingertip"),
        ('"r_wrist_x"]', '"r_wrist_y"]', NameNotFoundError, r"r_wrist_y.*r_wrist_x"),
        ("direction = -1", "direction = 0", InvalidValueError, r"r_wrist_z.direction must be 1"),
        ("id = 33", "id = 31", InvalidValueError, r"servo ids repeat"),
        ('model = "MX-64"', 'model = "MX-65"', InvalidValueError, r"unknown motor type 'MX-65'"),
        ("r_wrist_x = 0.55", "", InvalidValueError, r"joints.max_speed_rad_s.r_wrist_x is missing"),
        (
            "r_wrist_x = 0.55",
            "r_wrist_x = 0.55\nr_wrist_y = 0.5",
            InvalidValueError,
            r"max_speed_rad_s has r_wrist_y, which joints.names does not list",
        ),
        (
            "limit_deg = [-5.0, 70.0]",
            "limit_deg = [70.0, -5.0]",
            InvalidValueError,
            r"servos.joints.r_arm_x: r_arm_x: angle_limit \(70.0, -5.0\) not \[lo<hi\]",
        ),
        ("schema = 1", "schema = 2", InvalidValueError, r"schema 2 is not supported"),
        (
            "min_clearance_m = 0.004",
            "min_clearance_m = 0.004\npos_m = [0.0, 0.0, 0.0]",
            InvalidValueError,
            r"tool.pos_m places a tool the model lacks: it needs tool.body",
        ),
        ('finger_body = "right_index"', 'finger_body = "right_thumb"', NameNotFoundError, "thumb"),
        ("height_grid = [4, 9]", "height_grid = [4]", InvalidValueError, r"needs 2 values"),
        (
            "direction = -1",
            "direction = -1\nshadows = [{ id = 31, direction = -1 }]",
            InvalidValueError,
            r"a shadow has its primary's id 31",
        ),
        ('active_geom = "screen_active"', 'active_geom = "glass"', NameNotFoundError, "glass"),
        ("skew_deg = { sd = 0.2,", "skew_deg = { sd = '0.2',", InvalidValueError, "a number"),
        ("ticks_per_rev = 4096", "ticks_per_rev = 1024", InvalidValueError, r"1024.*have 4096"),
        ('gripper = "right_index"', 'gripper = "right_thumb"', NameNotFoundError, "right_index"),
        ("links = {", "colour = 1\nlinks = {", InvalidValueError, r"unknown key visual.colour"),
        (
            'urdf_tip_link = "endeffector"  # its link at the fingertip site',
            "",
            InvalidValueError,
            "urdf and urdf_tip_link come together",
        ),
    ],
)
def test_a_wrong_description_names_the_problem_and_the_choices(tmp_path, old, new, error, message):
    with pytest.raises(error, match=message):
        load_robot(_with(tmp_path, old, new))


def test_a_missing_robot_or_model_is_a_clear_error(tmp_path):
    with pytest.raises(
        InvalidValueError,
        match="no robot 'nico-middle': give one of nico-left, nico-right, wx250s or",
    ):
        load_robot("nico-middle")
    gone = tmp_path / "gone.toml"
    gone.write_text(NICO.read_text())  # its model, nico_right_arm.xml, is not beside it
    with pytest.raises(ModelError, match="gone.toml: the model file .*nico_right_arm.xml does not"):
        load_robot(gone)
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = [")
    with pytest.raises(InvalidValueError, match="cannot read the robot description"):
        load_robot(bad)
