"""URDF -> MJCF conversion: the MJCF compiles, keeps fixed frames as sites, and its forward
kinematics equals the URDF's (yourdfpy) for every kept site and every body."""

import mujoco
import numpy as np
import pytest
import yourdfpy
from scipy.spatial.transform import Rotation
from support import urdf_fixtures as fx

from jaxcal.errors import ModelError, UnsupportedModelError
from jaxcal.modelio import ConversionReport, convert_urdf
from jaxcal.modelio.urdf_tree import DEFAULT_MIN_INERTIA, DEFAULT_MIN_MASS
from jaxcal.robot.model import name_to_id, names_of

FK_TOL_M = 1e-6  # site / body positions, converted MJCF vs the URDF [m]
ROT_TOL = 1e-6  # rotation-matrix entries


def compile_report(report: ConversionReport) -> mujoco.MjModel:
    if report.out_path is None:
        return mujoco.MjModel.from_xml_string(report.mjcf_text)
    return mujoco.MjModel.from_xml_path(str(report.out_path))


def fk_errors(urdf_path, report, n: int = 200, seed: int = 0) -> tuple[float, float]:
    """Largest position error [m] and rotation-matrix error over ``n`` random in-limit
    configurations, over all kept sites and all bodies named like a URDF link. Joints are matched
    by name; continuous joints are drawn in [-pi, pi]."""
    urdf = yourdfpy.URDF.load(str(urdf_path), load_meshes=False, build_scene_graph=True)
    model = compile_report(report)
    data = mujoco.MjData(model)
    joints = [urdf.joint_map[name] for name in urdf.actuated_joint_names]
    lo = np.array(
        [-np.pi if j.limit is None or j.limit.lower is None else j.limit.lower for j in joints]
    )
    hi = np.array(
        [np.pi if j.limit is None or j.limit.upper is None else j.limit.upper for j in joints]
    )
    adr = [model.jnt_qposadr[name_to_id(model, "joint", j.name)] for j in joints]
    frames = [("site", s) for s in report.sites]
    frames += [("body", b) for b in names_of(model, "body") if b in urdf.link_map]
    assert len(frames) >= len(urdf.link_map)  # every URDF link is a body or a site
    pos_err = rot_err = 0.0
    for q in np.random.default_rng(seed).uniform(lo, hi, size=(n, len(joints))):
        urdf.update_cfg(q)
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        for kind, name in frames:
            T_base_frame = urdf.get_transform(frame_to=name, frame_from=urdf.base_link)
            obj = data.site(name) if kind == "site" else data.body(name)
            pos_err = max(pos_err, np.abs(obj.xpos - T_base_frame[:3, 3]).max())
            rot_err = max(rot_err, np.abs(obj.xmat.reshape(3, 3) - T_base_frame[:3, :3]).max())
    return pos_err, rot_err


# ----------------------------------------------------------------------------------------- NICO


@pytest.mark.parametrize("name", fx.NICO_URDFS)
def test_nico_converts_with_fk_parity(name):
    path = fx.shared_urdf(name)
    report = convert_urdf(path)
    assert report.unresolved_meshes == []
    assert {"endeffector", "endeffectol", "sight"} <= set(report.sites)
    model = compile_report(report)
    assert model.nmesh == 14
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False)
    for j in urdf.actuated_joints:  # names, types and limits carried over
        jid = name_to_id(model, "joint", j.name)
        assert model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(model.jnt_range[jid], [j.limit.lower, j.limit.upper])
        np.testing.assert_allclose(model.jnt_actfrcrange[jid], [-30, 30])
    pos_err, rot_err = fk_errors(path, report, n=200)
    assert pos_err < FK_TOL_M and rot_err < ROT_TOL


def test_nico_endeffector_site_is_the_urdf_frame_not_the_com():
    path = fx.shared_urdf("nico_upper_rh6d_r.urdf")
    report = convert_urdf(path)
    model = compile_report(report)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)
    T_world_ee = urdf.get_transform(frame_to="endeffector", frame_from="world")
    site = data.site("endeffector")
    np.testing.assert_allclose(site.xpos, T_world_ee[:3, 3], atol=1e-9)
    # The link's centre of mass is 7.9 mm from its frame: the site must not sit there.
    com = data.body("endeffector").xipos
    assert np.linalg.norm(com - site.xpos) == pytest.approx(0.0079, abs=1e-4)
    # The fingertip in the palm frame (../shared/hw_notes.md): (0.0421, -0.0200, -0.0870) m.
    palm = data.body("right_palm")
    p_palm_ee = palm.xmat.reshape(3, 3).T @ (site.xpos - palm.xpos)
    np.testing.assert_allclose(p_palm_ee, [0.0421, -0.0200, -0.0870], atol=1e-4)


def test_nico_rh6d_finger_bounded_where_raw_mujoco_refuses():
    path = fx.shared_urdf("nico_upper_rh6d.urdf")
    with pytest.raises(ValueError, match="inertia"):
        mujoco.MjModel.from_xml_path(str(path))  # MuJoCo's own URDF import
    report = convert_urdf(path)
    assert ("gripper", "inertia", 0.0, DEFAULT_MIN_INERTIA) in report.bounded
    model = compile_report(report)
    gripper = name_to_id(model, "body", "gripper")
    assert model.body_inertia[gripper].min() >= DEFAULT_MIN_INERTIA
    assert model.body_mass[gripper] == pytest.approx(9e-6)  # above the mass floor: kept
    finger = name_to_id(model, "joint", "r_indexfinger_x")
    np.testing.assert_allclose(model.jnt_range[finger], [-2.57, 0])


# ------------------------------------------------------------------------------- small URDFs

PARITY_CASES = [
    fx.two_link_tool,
    fx.prismatic_arm,
    fx.continuous_arm,
    fx.missing_mesh_arm,
    fx.tiny_mass_arm,
    fx.rpy_chain,
]


@pytest.mark.parametrize("case", PARITY_CASES, ids=lambda c: c.__name__)
def test_small_urdf_fk_parity(case, tmp_path):
    path = fx.write(tmp_path, "robot.urdf", case())
    report = convert_urdf(path)
    pos_err, rot_err = fk_errors(path, report, n=50, seed=1)
    assert pos_err < FK_TOL_M and rot_err < ROT_TOL


def test_fixed_frame_link_becomes_a_site_in_its_parent(tmp_path):
    report = convert_urdf(fx.write(tmp_path, "robot.urdf", fx.two_link_tool()))
    assert report.sites == ["tool0"]
    model = compile_report(report)
    assert "tool0" not in names_of(model, "body")
    site = name_to_id(model, "site", "tool0")
    assert model.body(model.site_bodyid[site]).name == "link2"
    np.testing.assert_allclose(model.site_pos[site], [0.01, -0.02, 0.15])
    expected = Rotation.from_euler("xyz", [0, -1, 0]).as_quat(scalar_first=True)
    np.testing.assert_allclose(model.site_quat[site], expected, atol=1e-12)


def test_keep_frames_false_writes_bodies_only(tmp_path):
    report = convert_urdf(fx.write(tmp_path, "robot.urdf", fx.two_link_tool()), keep_frames=False)
    assert report.sites == []
    model = compile_report(report)
    assert model.nsite == 0 and "tool0" in names_of(model, "body")


def test_rpy_is_fixed_axis_xyz(tmp_path):
    text = fx.robot(
        "one",
        fx.link("a"),
        fx.link("b"),
        fx.joint("j", "revolute", "a", "b", xyz="0.1 0.2 0.3", rpy="0.3 -0.5 1.1"),
    )
    model = compile_report(convert_urdf(fx.write(tmp_path, "one.urdf", text)))
    b = name_to_id(model, "body", "b")
    # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll), i.e. extrinsic x-y-z.
    R = (
        Rotation.from_euler("z", 1.1)
        * Rotation.from_euler("y", -0.5)
        * Rotation.from_euler("x", 0.3)
    )
    q = model.body_quat[b]
    np.testing.assert_allclose(q * np.sign(q[0]), R.as_quat(scalar_first=True), atol=1e-12)
    np.testing.assert_allclose(model.body_pos[b], [0.1, 0.2, 0.3])


def test_prismatic_joint_is_a_slide_with_range(tmp_path):
    model = compile_report(convert_urdf(fx.write(tmp_path, "r.urdf", fx.prismatic_arm())))
    j = name_to_id(model, "joint", "slide")
    assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE and model.jnt_limited[j]
    np.testing.assert_allclose(model.jnt_range[j], [-0.05, 0.2])
    np.testing.assert_allclose(model.jnt_axis[j], [1, 0, 0])


def test_continuous_joint_is_an_unlimited_hinge(tmp_path):
    model = compile_report(convert_urdf(fx.write(tmp_path, "r.urdf", fx.continuous_arm())))
    j = name_to_id(model, "joint", "spin")
    assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and not model.jnt_limited[j]


def test_mimic_joint_is_an_equality_and_missing_limits_are_warned(tmp_path):
    report = convert_urdf(fx.write(tmp_path, "r.urdf", fx.mimic_gripper()))
    assert any("'left'" in w and "no limits" in w for w in report.warnings)
    model = compile_report(report)
    assert not model.jnt_limited[name_to_id(model, "joint", "left")]
    assert model.neq == 1 and model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert model.joint(model.eq_obj1id[0]).name == "right"
    assert model.joint(model.eq_obj2id[0]).name == "left"
    np.testing.assert_allclose(model.eq_data[0, :5], [0.01, -1, 0, 0, 0])


def test_missing_mesh_is_reported_and_skipped(tmp_path):
    report = convert_urdf(fx.write(tmp_path, "r.urdf", fx.missing_mesh_arm()))
    assert report.unresolved_meshes == ["meshes/not_there.stl"]
    assert any("not_there.stl" in w for w in report.warnings)
    model = compile_report(report)
    arm = name_to_id(model, "body", "arm")
    assert model.nmesh == 0 and model.body_geomnum[arm] == 1  # the sphere collision is kept


def test_meshes_resolve_relative_and_package_paths(tmp_path):
    fx.write_tetra_stl(tmp_path / "pkg" / "meshes" / "tetra.stl")
    urdf_dir = tmp_path / "pkg" / "urdf"
    urdf_dir.mkdir()
    out = tmp_path / "out" / "robot.xml"
    for filename, mesh_dir in [
        ("../meshes/tetra.stl", None),
        ("package://pkg/meshes/tetra.stl", None),
        ("package://other/tetra.stl", tmp_path / "pkg" / "meshes"),
    ]:
        path = fx.write(urdf_dir, "robot.urdf", fx.mesh_arm(filename))
        report = convert_urdf(path, out, mesh_dir=mesh_dir)
        assert report.unresolved_meshes == [] and report.out_path == out
        assert 'file="../pkg/meshes/tetra.stl"' in out.read_text()  # relative to the MJCF
        model = compile_report(report)  # from the written file
        arm = name_to_id(model, "body", "arm")
        assert model.nmesh == 1 and model.body_geomnum[arm] == 2  # one asset, two geoms
        visual, collision = model.body_geomadr[arm], model.body_geomadr[arm] + 1
        assert model.geom_contype[visual] == 0 and model.geom_contype[collision] == 1
        # scale 2: the tetrahedron's 0.02 m legs become 0.04 m (MuJoCo moves the mesh to its
        # principal frame, so compare distances between vertices: the longest edge is sqrt 2)
        v = model.mesh_vert
        longest = np.linalg.norm(v[:, None] - v[None], axis=-1).max()
        assert longest == pytest.approx(0.04 * np.sqrt(2), rel=1e-6)


def test_tiny_and_missing_masses_are_bounded_and_reported(tmp_path):
    path = fx.write(tmp_path, "r.urdf", fx.tiny_mass_arm())
    report = convert_urdf(path)
    assert ("finger", "mass", 1e-9, DEFAULT_MIN_MASS) in report.bounded
    assert ("finger", "inertia", 0.0, DEFAULT_MIN_INERTIA) in report.bounded
    assert ("ghost", "mass", 0.0, DEFAULT_MIN_MASS) in report.bounded
    model = compile_report(report)
    for body in ("finger", "ghost"):
        b = name_to_id(model, "body", body)
        assert model.body_mass[b] == pytest.approx(DEFAULT_MIN_MASS)
        assert model.body_inertia[b].min() >= DEFAULT_MIN_INERTIA
    custom = convert_urdf(path, min_mass=1e-3, min_inertia=1e-7)
    assert ("finger", "mass", 1e-9, 1e-3) in custom.bounded
    b = name_to_id(model := compile_report(custom), "body", "finger")
    assert model.body_mass[b] == pytest.approx(1e-3)
    base = name_to_id(model, "body", "base")  # static links are never bounded
    assert model.body_mass[base] == pytest.approx(0.1)


def test_duplicate_names_are_a_model_error(tmp_path):
    with pytest.raises(ModelError, match=r"duplicate link names: \['arm'\]"):
        convert_urdf(fx.write(tmp_path, "r.urdf", fx.duplicate_names()))


def test_floating_joint_is_unsupported(tmp_path):
    with pytest.raises(UnsupportedModelError, match="'free' has type 'floating'"):
        convert_urdf(fx.write(tmp_path, "r.urdf", fx.floating_base()))


def test_missing_urdf_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        convert_urdf(tmp_path / "nothing.urdf")
