"""The arm as recordings draw it: NICO from its URDF's meshes, each where an independent forward
kinematics (yourdfpy's) puts its link; the model's own shapes where the meshes are missing, and
the recording says so; every geom type tessellated to its size."""

import shutil

import mujoco
import numpy as np
import pytest
import trimesh
from conftest import require_shared
from support.nico_right import nico_right_with
from support.urdf_fixtures import shared_urdf

import jaxcal
from jaxcal.errors import InvalidValueError
from jaxcal.modelio.urdf_tree import resolve_mesh
from jaxcal.recording.arm_visual import _geom_mesh, arm_visual, body_poses
from jaxcal.recording.read import read_recording
from jaxcal.recording.run_recording import Recording
from jaxcal.robot.description import load_robot
from jaxcal.robot.model import RobotModel

URDF_LINES = (
    'urdf = "shared:nico/urdf/nico_upper_rh6d_r.urdf"  # what the MJCF was made from\n'
    'urdf_tip_link = "endeffector"  # its link at the fingertip site'
)


def _posed(visual, robot, q):
    """Each body's mesh vertices in the world at joints ``q``, by body name."""
    model = robot.mj_model
    ids = [model.body(m.body).id for m in visual.meshes]
    pos, quat = body_poses(model, mujoco.MjData(model), robot.qpos_adr, q, ids)
    out = {}
    for m, p, qt in zip(visual.meshes, pos[0], quat[0]):
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, qt[[3, 0, 1, 2]])
        out[m.body] = m.vertices @ R.reshape(3, 3).T + p
    return out


def test_nico_is_drawn_from_its_urdf_where_yourdfpy_puts_each_link():
    import yourdfpy

    path = shared_urdf("nico_upper_rh6d_r.urdf")
    robot = jaxcal.load_nico()
    visual = arm_visual(robot)
    assert visual.source == "arm: the meshes of nico_upper_rh6d_r.urdf"
    assert set(visual.from_urdf) == {m.body for m in visual.meshes}  # no shape stands in
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    links = {"gripper": "right_index"}  # the description's [visual] links
    rng = np.random.default_rng(3)
    for q in rng.uniform(robot.lower, robot.upper, (3, robot.n_joints)):
        urdf.update_cfg(dict(zip(robot.joint_names, q)))
        ours = _posed(visual, robot, q)
        for link in ("right_upper_arm", "right_lower_arm", "right_palm", "gripper"):
            mesh_file = urdf.link_map[link].visuals[0].geometry.mesh.filename
            mesh = trimesh.load(resolve_mesh(mesh_file, path.parent), force="mesh")
            T = urdf.get_transform(link, "world")
            theirs = mesh.vertices @ T[:3, :3].T + T[:3, 3]
            got = ours[links.get(link, link)]
            # the body's vertices start with this mesh's (the first visual of its first link)
            np.testing.assert_allclose(got[: len(theirs)], theirs, atol=1e-6, err_msg=link)


def test_the_fingertip_is_at_the_tip_of_the_finger_mesh():
    robot = jaxcal.load_nico()
    visual = arm_visual(robot)
    finger = next(m for m in visual.meshes if m.body == "right_index")
    tip = robot.mj_model.site("fingertip").pos
    assert np.min(np.linalg.norm(finger.vertices - tip, axis=1)) < 0.002  # the pad's 4 mm sphere
    assert finger.vertices[:, 2].min() == pytest.approx(tip[2], abs=0.003)  # no marker beyond


def test_missing_meshes_fall_back_to_the_models_shapes_and_the_recording_says_so(tmp_path):
    urdf = tmp_path / "nico.urdf"  # the URDF without its mesh folder
    shutil.copy(shared_urdf("nico_upper_rh6d_r.urdf"), urdf)
    text = nico_right_with(tmp_path / "robot.toml", "[visual]\n", f'[visual]\nurdf = "{urdf}"\n')
    robot = load_robot(text).model()
    visual = arm_visual(robot)
    assert visual.from_urdf == ()
    assert visual.source.startswith("arm: the model's shapes standing in for its meshes")
    assert "(not found: finger.stl, head.stl, left_collar.stl, ... (" in visual.source
    assert "right_upper_arm.stl" in visual.missing
    # the shapes: the upper arm's capsule, 16 cm long and 24 mm thick, in the body's frame
    upper = next(m for m in visual.meshes if m.body == "right_upper_arm")
    np.testing.assert_allclose(upper.vertices.min(0), [-0.024, -0.024, -0.184], atol=1e-3)
    np.testing.assert_allclose(upper.vertices.max(0), [0.024, 0.024, 0.014], atol=1e-3)
    rec = Recording(tmp_path / "r.rrd", "test-fallback")
    rec.arm(robot)
    rec.close()
    got = read_recording(tmp_path / "r.rrd")
    assert got["properties"]["arm"]["source"] == [visual.source]
    assert "right_upper_arm.stl" in got["properties"]["arm"]["missing"]
    assert got["entities"]["/world/arm/source"]["Points3D:labels"] == [[visual.source]]
    capsule = got["entities"]["/world/arm/right_upper_arm/mesh"]["Mesh3D:vertex_positions"][0]
    np.testing.assert_allclose(capsule, upper.vertices, atol=1e-7)


def test_without_the_shared_files_the_shapes_stand_in_and_say_where_the_urdf_was(monkeypatch):
    monkeypatch.setenv("JAXCAL_SHARED", "/nonexistent/shared")
    visual = arm_visual(jaxcal.load_nico())
    assert visual.from_urdf == ()
    assert "not found: shared:nico/urdf/nico_upper_rh6d_r.urdf" in visual.source


def test_visual_links_need_a_urdf(tmp_path):
    path = nico_right_with(tmp_path / "robot.toml", URDF_LINES, "")
    with pytest.raises(InvalidValueError, match=r"visual.links needs a URDF"):
        load_robot(path)


def test_every_geom_type_is_tessellated_to_its_size():
    xml = """<mujoco><asset><mesh name="tet" vertex="0 0 0  0.03 0 0  0 0.02 0  0 0 0.01"/>
    </asset><worldbody><body name="b" pos="0.1 0 0"><joint name="j" axis="0 0 1"/>
      <geom type="capsule" size="0.01 0.03" pos="0 0.1 0" euler="0.3 0 0"/>
      <geom type="box" size="0.01 0.02 0.03"/>
      <geom type="cylinder" size="0.015 0.02"/>
      <geom type="sphere" size="0.012"/>
      <geom type="ellipsoid" size="0.01 0.02 0.03"/>
      <geom type="mesh" mesh="tet" rgba="1 0 0 1"/>
      <geom type="box" size="1 1 1" group="3"/>
    </body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    names = {0: "capsule", 1: "box", 2: "cylinder", 3: "sphere", 4: "ellipsoid", 5: "mesh"}
    for g, kind in names.items():
        v = _geom_mesh(model, g, kind).vertices  # in the geom's frame
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        lo, hi = v.min(0) - centre, v.max(0) - centre
        assert np.all(hi <= half + 1e-9) and np.all(-lo <= half + 1e-9), kind
        assert np.all(hi >= 0.85 * half) and np.all(-lo >= 0.85 * half), kind  # not smaller
    robot = RobotModel.from_mj_model(model, ["j"])
    visual = arm_visual(robot)
    assert visual.source == "arm: the model's own geoms"
    (body,) = visual.meshes
    n = sum(len(_geom_mesh(model, g, k).vertices) for g, k in names.items())
    assert len(body.vertices) == n  # the collision box (group 3) is not drawn
    assert tuple(body.colors[-1]) == (255, 0, 0, 255)  # the mesh geom's own colour, last
    # the capsule sits where MuJoCo puts it in the body's frame
    cap = trimesh.Trimesh(body.vertices[: len(_geom_mesh(model, 0, "capsule").vertices)])
    np.testing.assert_allclose(cap.vertices.mean(0), model.geom_pos[0], atol=1e-4)
    axis = np.linalg.svd(cap.vertices - cap.vertices.mean(0), full_matrices=False)[2][0]
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, model.geom_quat[0])
    assert abs(axis @ R.reshape(3, 3)[:, 2]) == pytest.approx(1.0, abs=1e-6)  # along its z


@pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")
def test_the_widowx_without_its_meshes_shows_its_stand_ins_and_lists_the_files():
    robot = require_shared(lambda: load_robot("wx250s").model())
    visual = arm_visual(robot)
    assert visual.source.startswith("arm: the model's shapes standing in for its meshes")
    assert "(10 files)" in visual.source and len(visual.missing) == 10
    assert len(visual.meshes) >= 6  # every link of the arm carries its stand-in
