"""Our NICO left-arm MJCF: the mirror image of the right arm (y -> -y, the same joint angle is the
mirrored motion), against the public URDF's left-arm links, the motor config's l_* servos and its
touchscreen scene (mjcf/nico/README.md, "Left arm")."""

import json
import tomllib

import mujoco
import numpy as np
import yourdfpy
from conftest import require_shared
from scipy.spatial.transform import Rotation

from jaxcal.paths import MJCF_DIR, nico_urdf, shared_path
from jaxcal.robot.description import load_robot
from jaxcal.robot.motor import Motor, joint_to_ticks, ticks_to_joint

NICO_DIR = MJCF_DIR / "nico"
LEFT_XML, RIGHT_XML = NICO_DIR / "nico_left_arm.xml", NICO_DIR / "nico_right_arm.xml"
LEFT_SCENE, RIGHT_SCENE = NICO_DIR / "scene_left.xml", NICO_DIR / "scene.xml"
LEFT_TOML = NICO_DIR / "nico-left.toml"
LEFT = ("l_shoulder_z", "l_shoulder_y", "l_arm_x", "l_elbow_y", "l_wrist_z", "l_wrist_x")
RIGHT = tuple("r" + j[1:] for j in LEFT)
DEG_SCALE = (1.0, 1.0, 1.0, 1.0, 2.0, 4.0)
#: the URDF's (fixed) left-arm joints, in our joint order
URDF_LEFT = (
    "l_shoulder_z_rjoint",
    "l_shoulder_y_rjoint",
    "l_upperarm_x_rjoint",
    "l_elbow_y_rjoint",
    "l_wrist_z_rjoint",
    "l_wrist_x_rjoint",
)
M = np.diag([1.0, -1.0, 1.0])  # the mirror about the torso's xz plane
MIRROR_M = 1e-9
LIMIT_DIGITS_RAD = 1e-5  # the printed limits round inward, to 5 decimals at most


def load_urdf(path):
    return yourdfpy.URDF.load(
        str(path), load_meshes=False, build_collision_scene_graph=False, load_collision_meshes=False
    )


def names(m, obj, n):
    return [mujoco.mj_id2name(m, obj, i) for i in range(n)]


def right_name(name: str) -> str:
    """The right arm's name of a left-arm element (left_palm -> right_palm, l_arm_x -> r_arm_x)."""
    if name.startswith("left_"):
        return "right_" + name.removeprefix("left_")
    return "r_" + name.removeprefix("l_") if name.startswith("l_") else name


def in_both_ranges(left, right, n, seed):
    lo = np.maximum(left.jnt_range[:, 0], right.jnt_range[:, 0])
    hi = np.minimum(left.jnt_range[:, 1], right.jnt_range[:, 1])
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, left.njnt))


def motor(joint, entry, deg_scale=1.0):
    """A motor config entry as jaxcal's Motor (the config has no gear scale: the wrists' 2, 4)."""
    return Motor(
        joint,
        entry["id"],
        entry["type"],
        float(entry["offset"]),
        entry["orientation"],
        tuple(entry["angle_limit"]),
        deg_scale,
    )


def left_motors(config_path):
    motors = json.loads(config_path.read_text())["motors"]
    return [motor(j, motors[j], s) for j, s in zip(LEFT, DEG_SCALE)]


def config_range_rad(motor):
    """The motor config's angle limit in joint angles: d = sign * m - offset, / deg_scale."""
    d = (motor.sign * np.array(motor.angle_limit_deg) - motor.offset_deg) / motor.deg_scale
    return tuple(np.sort(np.deg2rad(d)))


# -- (a) the mirror image of the right arm ---------------------------------------------------------
def test_left_arm_is_the_mirror_of_the_right_arm():
    """At the same joint angles, every body frame, geom, joint axis and the fingertip of the left
    arm are the mirror images of the right arm's (positions M p, rotations M R M, hinge axes -M a),
    and every physical figure is the right arm's."""
    left = mujoco.MjModel.from_xml_path(str(LEFT_XML))
    right = mujoco.MjModel.from_xml_path(str(RIGHT_XML))
    assert '<mujoco model="nico_left_arm">' in LEFT_XML.read_text()
    for obj, n in (
        (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
        (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
        (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
        (mujoco.mjtObj.mjOBJ_SITE, "nsite"),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
    ):
        mine = names(left, obj, getattr(left, n))
        assert [right_name(x) for x in mine] == names(right, obj, getattr(right, n))
    assert names(left, mujoco.mjtObj.mjOBJ_JOINT, left.njnt) == list(LEFT)
    assert {"left_index_pad", "left_palm"} <= set(names(left, mujoco.mjtObj.mjOBJ_GEOM, left.ngeom))
    for field in (
        "body_mass",
        "body_inertia",
        "geom_type",
        "geom_size",
        "geom_contype",
        "geom_conaffinity",
        "jnt_type",
        "dof_damping",
        "dof_armature",
        "dof_frictionloss",
        "actuator_gainprm",
        "actuator_biasprm",
        "actuator_forcerange",
        "actuator_trnid",
    ):
        np.testing.assert_array_equal(getattr(left, field), getattr(right, field), err_msg=field)
    # the limits: the right's except the servos' own last ticks (test_limits_... below)
    np.testing.assert_allclose(left.jnt_range, right.jnt_range, atol=2e-3)
    np.testing.assert_array_equal(left.actuator_ctrlrange, left.jnt_range)

    dl, dr = mujoco.MjData(left), mujoco.MjData(right)
    home = left.key("home").qpos
    np.testing.assert_array_equal(home, right.key("home").qpos)  # the mirror of the right's home
    qs = np.vstack([home, in_both_ranges(left, right, 500, seed=3)])
    err = 0.0
    for q in qs:
        dl.qpos[:] = dr.qpos[:] = q
        mujoco.mj_kinematics(left, dl)
        mujoco.mj_kinematics(right, dr)
        for a, b in (
            (dl.xpos, dr.xpos),
            (dl.site_xpos, dr.site_xpos),
            (dl.geom_xpos, dr.geom_xpos),
            (dl.xanchor, dr.xanchor),
        ):
            err = max(err, np.abs(a - b @ M).max())
        err = max(err, np.abs(dl.xaxis + dr.xaxis @ M).max())  # axes are pseudo-vectors
        for a, b in ((dl.xmat, dr.xmat), (dl.geom_xmat, dr.geom_xmat)):
            rot_l, rot_r = a.reshape(-1, 3, 3), b.reshape(-1, 3, 3)
            err = max(err, np.abs(rot_l - M @ rot_r @ M).max())
    assert err < MIRROR_M, err
    # and a positive step of each joint moves the fingertip as the mirror of the right's
    for i in range(6):
        dl.qpos[:] = dr.qpos[:] = home + 0.1 * np.eye(6)[i]
        mujoco.mj_kinematics(left, dl)
        mujoco.mj_kinematics(right, dr)
        tip_l, tip_r = dl.site("fingertip").xpos, dr.site("fingertip").xpos
        np.testing.assert_allclose(tip_l, M @ tip_r, atol=MIRROR_M)


# -- (b) the URDF's left-arm frames ----------------------------------------------------------------
def test_left_frames_match_the_urdf_left_arm():
    """The URDF's left arm is fixed at zero angles: there our body frames are its links' (yourdfpy).
    Its wrist frame is written turned by 2 x 1.5707 rad about the forearm (0 0 +1.5707 where the
    mirror has 0 0 -1.5707), so there the origins are equal and the rotations differ by exactly
    that turn; its finger origin, l_wrist_x axis and finger joint, written in the turned frame,
    agree with ours to the gap between 3.1414 and pi (4 um, 0.19 mrad, 9 um)."""
    urdf = load_urdf(require_shared(nico_urdf, "nico_upper_rh6d"))
    assert not any(j.startswith("l_") for j in urdf.actuated_joint_names)
    assert all(urdf.joint_map[j].type == "fixed" for j in (*URDF_LEFT, "grippel_rjoint"))
    urdf.update_cfg(np.zeros(len(urdf.actuated_joint_names)))
    left = mujoco.MjModel.from_xml_path(str(LEFT_XML))
    d = mujoco.MjData(left)
    mujoco.mj_kinematics(left, d)
    turn = Rotation.from_euler("z", -2 * 1.5707).as_matrix()
    for body, turned in (
        ("left_shoulder", False),
        ("left_collarbone", False),
        ("left_upper_arm", False),
        ("left_lower_arm", False),
        ("left_wrist", True),
        ("left_palm", True),
    ):
        ref = urdf.get_transform(body, "world")
        np.testing.assert_allclose(d.body(body).xpos, ref[:3, 3], atol=1e-12, err_msg=body)
        want = ref[:3, :3] @ turn if turned else ref[:3, :3]
        np.testing.assert_allclose(d.body(body).xmat.reshape(3, 3), want, atol=1e-12, err_msg=body)
    for ours, theirs in zip(LEFT, URDF_LEFT):
        j = urdf.joint_map[theirs]
        axis = urdf.get_transform(j.child, "world")[:3, :3] @ np.asarray(j.axis)
        tol = 2e-4 if ours == "l_wrist_x" else 1e-12
        np.testing.assert_allclose(d.joint(ours).xaxis, axis, atol=tol, err_msg=ours)
    grippel = urdf.get_transform("grippel", "world")
    assert np.linalg.norm(d.body("left_index").xpos - grippel[:3, 3]) < 4e-6
    # our bent finger is the URDF's straight left finger turned to +1 rad (its range: 0 .. 2.57)
    j = urdf.joint_map["grippel_rjoint"]
    assert (j.limit.lower, j.limit.upper) == (0.0, 2.57)
    bend = Rotation.from_rotvec(np.asarray(j.axis) * 1.0).as_matrix()
    tip = (
        grippel[:3, 3] + grippel[:3, :3] @ bend @ urdf.joint_map["endeffectol_joint"].origin[:3, 3]
    )
    assert np.linalg.norm(d.site("fingertip").xpos - tip) < 1e-5


# -- (c) the limits and the servo table ------------------------------------------------------------
def test_motor_config_implies_the_same_angle_is_the_mirrored_motion():
    """The config's l_* MX-64s count the other way than the right's ("indirect") and have the
    right's limits negated: in joint angles the two arms have the same ranges (asymmetric ones:
    l_arm_x -5 .. 70 deg), which the mirrored-motion convention requires; l_wrist_z is flipped as
    well; l_wrist_x ("direct" on both sides, +-180) carries no evidence either way."""
    path = require_shared(shared_path, "nico", "nico_humanoid_upper_rh7d_ukba.json")
    motors = json.loads(path.read_text())["motors"]
    for i, (lj, rj) in enumerate(zip(LEFT, RIGHT)):
        ml, mr = motors[lj], motors[rj]
        flipped = ml["orientation"] != mr["orientation"]
        assert flipped == (lj != "l_wrist_x"), lj
        assert ml["offset"] == mr["offset"] and ml["type"] == mr["type"]
        assert ml["angle_limit"] == [-mr["angle_limit"][1], -mr["angle_limit"][0]], lj
        if i < 4:
            assert ml["angle_limit"] != mr["angle_limit"]  # asymmetric: a real check
            ranges = [config_range_rad(motor(j, m)) for j, m in ((lj, ml), (rj, mr))]
            np.testing.assert_allclose(ranges[0], ranges[1], atol=1e-12)
    elbow = left_motors(path)[3]
    assert round(float(joint_to_ticks(elbow, np.pi))) == round(2048 - 44 * 4096 / 360)  # straight


def test_limits_are_the_mirrored_right_limits_within_the_left_servos():
    """Each left limit is the mirrored right URDF limit (the same value, in our convention), the
    l_* motor config's angle limit in joint angles and the encodable ticks 0..4095, whichever is
    tightest (printed inward to 1e-5 rad); every limit rounds to a tick inside the servo's angle
    limit."""
    config = require_shared(shared_path, "nico", "nico_humanoid_upper_rh7d_ukba.json")
    right_urdf = load_urdf(require_shared(nico_urdf))
    left = mujoco.MjModel.from_xml_path(str(LEFT_XML))
    np.testing.assert_array_equal(left.actuator_ctrlrange, left.jnt_range)
    for servo, rj, (lo, hi) in zip(left_motors(config), RIGHT, left.jnt_range):
        mech = right_urdf.joint_map[rj].limit
        cfg = config_range_rad(servo)
        enc = sorted(float(ticks_to_joint(servo, t)) for t in (0, 4095))
        want_lo = max(mech.lower, cfg[0], enc[0])
        want_hi = min(mech.upper, cfg[1], enc[1])
        assert want_lo <= lo <= want_lo + LIMIT_DIGITS_RAD, (servo.joint, lo, want_lo)
        assert want_hi - LIMIT_DIGITS_RAD <= hi <= want_hi, (servo.joint, hi, want_hi)
        tick_lo, tick_hi = servo.tick_limits()
        ticks = sorted(round(float(joint_to_ticks(servo, q))) for q in (lo, hi))
        assert tick_lo <= ticks[0] and ticks[1] <= tick_hi, (servo.joint, ticks)
    # where the left's own servos end elsewhere than the right's: l_shoulder_y reaches 180 deg
    # (motor -180 deg = tick 0), l_wrist_z stops one tick short of +90 deg
    assert left.jnt_range[1, 1] == 3.1415926 and left.jnt_range[4].tolist() == [-1.5707, 1.57002]


def test_servo_table_matches_the_motor_config():
    config = require_shared(shared_path, "nico", "nico_humanoid_upper_rh7d_ukba.json")
    motors = json.loads(config.read_text())["motors"]
    table = tomllib.loads(LEFT_TOML.read_text())
    assert table["joints"]["names"] == list(LEFT)
    for j, scale in zip(LEFT, DEG_SCALE):
        row, entry = table["servos"]["joints"][j], motors[j]
        direction = 1 if entry["orientation"] == "direct" else -1
        assert (row["id"], row["model"], row["direction"], row["offset_deg"]) == (
            entry["id"],
            entry["type"],
            direction,
            entry["offset"],
        ), j
        assert row["limit_deg"] == entry["angle_limit"] and row.get("deg_scale", 1.0) == scale
    d = load_robot(LEFT_TOML)
    assert d.name == "nico-left" and d.joint_names == LEFT
    assert [(s.id, s.orientation) for s in d.servos] == [
        (motors[j]["id"], motors[j]["orientation"]) for j in LEFT
    ]
    assert d.tool.pad_geom == "left_index_pad" and d.height_grid == (4, 9)
    right = load_robot("nico-right")
    assert d.priors == right.priors
    assert d.prior_bodies == tuple(b.replace("right_", "left_") for b in right.prior_bodies)
    robot = d.model()
    np.testing.assert_array_equal(robot.lower, robot.mj_model.jnt_range[:, 0])


# -- (d) the scene ---------------------------------------------------------------------------------
def test_left_scene_home_hovers_over_the_screen():
    """The scene compiles; home puts the fingertip above the active area, about 9 cm over the
    glass. The screen's place is the mirror of scene.xml's, its pixel frame is not: the same axes,
    so a mirrored touch lands at pixel x mirrored across the panel, pixel y unchanged."""
    frames = {}
    for key, path in (("left", LEFT_SCENE), ("right", RIGHT_SCENE)):
        m = mujoco.MjModel.from_xml_path(str(path))
        for site in ("fingertip", "screen_center", "screen_px_origin"):
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "screen") >= 0
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "touchscreen") >= 0
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        mujoco.mj_forward(m, d)
        origin = d.site("screen_px_origin")
        rot = origin.xmat.reshape(3, 3)
        tip = rot.T @ (d.site("fingertip").xpos - origin.xpos)  # in the pixel frame [m]
        half = m.geom_size[m.geom("screen_active").id][:2]  # along the robot's x and y
        frames[key] = (rot, origin.xpos.copy(), d.site("screen_center").xpos.copy(), tip, half)
    rot, origin, centre, tip, half = frames["left"]
    width, height = 2 * half[1], 2 * half[0]  # pixel x runs along -y, pixel y along -x
    assert 0 < tip[0] < width and 0 < tip[1] < height, tip
    assert 0.07 < -tip[2] < 0.11  # above the glass (z points into the screen)
    np.testing.assert_allclose(rot, [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], atol=1e-8)
    rot_r, origin_r, centre_r, tip_r, _ = frames["right"]
    np.testing.assert_allclose(rot, rot_r, atol=1e-15)  # the panel is not mirrored
    np.testing.assert_allclose(centre, M @ centre_r, atol=1e-15)  # its place is
    np.testing.assert_allclose(centre, [0.40, 0.02, 0.065], atol=1e-12)
    np.testing.assert_allclose(origin, origin_r + [0, 0.04, 0], atol=1e-15)
    np.testing.assert_allclose(tip, [width - tip_r[0], tip_r[1], tip_r[2]], atol=1e-12)
    np.testing.assert_allclose(load_robot(LEFT_TOML).screen.center_m, centre, atol=1e-12)
