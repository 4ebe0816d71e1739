"""Our NICO MJCF against the public URDF, the motor config and the real recorded data."""

import json

import mujoco
import numpy as np
import pytest
import yourdfpy
from conftest import FK_PARITY_M
from support import nico_right as C

import jaxcal
from jaxcal.data.nico2d import nico_deg_to_rad, rad_to_nico_deg
from jaxcal.robot import load_robot


def load_urdf(path):
    return yourdfpy.URDF.load(
        str(path), load_meshes=False, build_collision_scene_graph=False, load_collision_meshes=False
    )


def test_joint_order_and_limits_match_the_urdf_and_motor_config(nico):
    assert nico.joint_names == C.JOINT_NAMES
    np.testing.assert_allclose(nico.lower, C.JOINT_LOWER_RAD)
    np.testing.assert_allclose(nico.upper, C.JOINT_UPPER_RAD)
    m = nico.mj_model
    # position actuators, one per joint, same order, ctrlrange = joint range
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)] == list(
        C.JOINT_NAMES
    )
    np.testing.assert_allclose(m.actuator_ctrlrange, np.c_[nico.lower, nico.upper])
    assert list(m.actuator_trnid[:, 0]) == list(nico.joint_ids)
    home = nico.keyframe("home")
    assert np.all(home >= nico.lower) and np.all(home <= nico.upper)


def test_compiler_uses_radians():
    text = load_robot("nico-right").model_path.read_text()
    assert '<compiler angle="radian"' in text


def test_fingertip_matches_urdf_endeffector(nico, nico_urdf_path):
    """FK of our `fingertip` site = the URDF `endeffector` frame (yourdfpy), 1,000 configs."""
    urdf = load_urdf(nico_urdf_path)
    assert tuple(urdf.actuated_joint_names) == C.JOINT_NAMES
    qs = nico.sample_configurations(1000, seed=1)
    fk = jaxcal.ForwardKinematics(nico, "fingertip")
    ours = np.asarray(fk.position(qs))
    ref = np.empty_like(ours)
    for i, q in enumerate(qs):
        urdf.update_cfg(q)
        ref[i] = urdf.get_transform("endeffector", "world")[:3, 3]
    err = np.linalg.norm(ours - ref, axis=1)
    assert err.max() < FK_PARITY_M, err.max()
    # and MuJoCo's own kinematics agrees with the chain
    d = mujoco.MjData(nico.mj_model)
    for q, p in zip(qs[:50], ours[:50]):
        d.qpos[nico.qpos_adr] = q
        mujoco.mj_kinematics(nico.mj_model, d)
        np.testing.assert_allclose(d.site("fingertip").xpos, p, atol=1e-12)


def test_fk_of_recorded_goals_reproduces_commanded_targets(nico, nico_dataset_path):
    """The 245 recorded 2-s joint goals came from PyBullet IK on the commanded targets: our FK of
    them must land on those targets (measured 0.41 mm mean; IK residual and rounding of the
    recorded degrees to 3 decimals explain the rest)."""
    from jaxcal.data.nico2d import load_2s_runs

    runs = load_2s_runs(nico_dataset_path / "model1" / "2seconds")
    assert len(runs) == 245
    fk = jaxcal.ForwardKinematics(nico)
    err = np.linalg.norm(np.asarray(fk.position(runs.q_goal)) - runs.target_m, axis=1)
    assert err.mean() < 0.5e-3, err.mean()
    assert np.median(err) < 0.5e-3


def test_motor_table_matches_shared_config(nico_urdf_path):
    config_path = nico_urdf_path.parents[1] / "nico_humanoid_upper_rh7d_ukba.json"
    motors = json.loads(config_path.read_text())["motors"]
    for spec in load_robot("nico-right").servos:
        entry = motors[spec.joint]
        assert (entry["id"], entry["type"], entry["offset"], entry["orientation"]) == (
            spec.id,
            spec.type,
            spec.offset_deg,
            spec.orientation,
        )
        assert tuple(entry["angle_limit"]) == spec.angle_limit_deg


def test_urdf_limits_contain_ours(nico, nico_urdf_path):
    urdf = load_urdf(nico_urdf_path)
    for name, lo, hi in zip(C.JOINT_NAMES, nico.lower, nico.upper):
        lim = urdf.joint_map[name].limit
        assert lim.lower <= lo + 1e-9 and hi <= lim.upper + 1e-9


def test_nico_degrees_round_trip_and_conventions():
    deg = np.array([10.0, 20.0, 30.0, 180.0, 90.0, 180.0])
    q = nico_deg_to_rad(deg)
    np.testing.assert_allclose(q[3], np.pi)  # elbow 180 = straight = pi in the URDF convention
    np.testing.assert_allclose(q[4], np.deg2rad(45.0))  # wrist_z: motor degrees / 2
    np.testing.assert_allclose(q[5], np.deg2rad(45.0))  # wrist_x: motor degrees / 4
    np.testing.assert_allclose(rad_to_nico_deg(q), deg)
    with pytest.raises(jaxcal.ShapeError, match=r"\(\.\.\., 6\)"):
        nico_deg_to_rad(np.zeros(5))


def test_scene_contains_arm_and_screen():
    m = mujoco.MjModel.from_xml_path(str(load_robot("nico-right").scene_path))
    for site in ("fingertip", "screen_center", "screen_px_origin"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    # home hovers above the screen surface, inside the screen's footprint
    tip, centre = d.site("fingertip").xpos, d.site("screen_center").xpos
    assert tip[2] - centre[2] > 0.05
    assert abs(tip[0] - centre[0]) < 0.13 and abs(tip[1] - centre[1]) < 0.24
