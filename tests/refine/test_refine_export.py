"""The refinement's inputs and outputs: datasets in, a calibrated MJCF whose FK equals the fitted
model's, motor-config offsets that make the driver read the real angle, refusals; and the real
NICO 2-s data fitted and checked on their held-out rows."""

import json

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import require_shared
from support import nico_right as C

import jaxcal
from jaxcal.bench.refine import REAL_GROUPS
from jaxcal.data.dataset import from_nico
from jaxcal.modelio import lint_model
from jaxcal.paths import nico_dataset, shared_path
from jaxcal.refine import ResidualSettings, TouchModel
from jaxcal.refine.data import screen_guess_of, touches_of
from jaxcal.refine.groups import GROUPS, parse_groups
from jaxcal.refine.iterations import forward_errors_mm
from jaxcal.refine.noise import fit_with_noise
from jaxcal.refine.observe import observe, plausibility
from jaxcal.robot import RobotModel, load_robot
from jaxcal.robot.motor import joint_to_ticks, ticks_to_joint
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.robot.servo_table import MotorConfig
from jaxcal.runs.export import (
    ExportRefused,
    calibrated_model,
    check_exportable,
    motor_offsets,
    write_mjcf,
    write_motor_config,
    write_params_json,
)
from jaxcal.runs.folder import load_dataset

NICO_ARM_XML = load_robot("nico-right").model_path

DEG = np.pi / 180


def fitted_theta(model: TouchModel, seed=0) -> dict:
    rng = np.random.default_rng(seed)
    th = {g: jnp.zeros(model.shapes[g]) for g in GROUPS}
    th["joint_offset"] = jnp.asarray(rng.normal(0, 2.0, 6) * DEG)
    th["body_offset"] = jnp.asarray(rng.normal(0, 0.003, model.shapes["body_offset"]))
    th["fingertip"] = jnp.asarray(rng.normal(0, 0.004, 3))
    return th


def test_the_calibrated_mjcf_has_the_fitted_kinematics_and_lints_clean(tmp_path):
    robot = jaxcal.load_nico()
    model = TouchModel(robot, nominal_screen_frame(), groups=GROUPS)
    theta = fitted_theta(model)
    out = write_mjcf(model, theta, NICO_ARM_XML, tmp_path / "refined.xml")
    refined = RobotModel.from_xml(out, robot.joint_names)
    fk = jaxcal.ForwardKinematics(refined)
    q = robot.sample_configurations(200, seed=3)
    np.testing.assert_allclose(
        np.asarray(fk.position(q)), np.asarray(model.fingertip(theta, q)), rtol=0, atol=1e-9
    )
    assert not [f for f in lint_model(out) if f.severity == "error"]
    # gains cannot go into MJCF kinematics, nor a deflection that follows the pose's gravity
    # torque (an MJCF without it aims elsewhere): refused, with the reason, and nothing written
    for group, reason in (("joint_gain_error", "joint gains"), ("gravity_compliance", "gravity")):
        with pytest.raises(ExportRefused, match=reason):
            write_mjcf(model, {**theta, group: jnp.full(6, 0.01)}, NICO_ARM_XML, tmp_path / "x.xml")
        assert not (tmp_path / "x.xml").exists()


@pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")
def test_a_model_without_its_meshes_exports_and_compiles_with_the_fitted_kinematics():
    """The WidowX's MJCF comes without its meshes: the calibrated model (what a refinement's
    recording poses) compiles with stand-ins for them, and its tip is the fitted model's."""
    desc = jaxcal.load_robot("wx250s")
    robot = desc.model()
    model = TouchModel(robot, nominal_screen_frame(desc), groups=GROUPS)
    theta = fitted_theta(model, seed=1)
    refined = calibrated_model(model, theta, robot.source)
    site = refined.site(desc.tool.site).id
    data = mujoco.MjData(refined)
    adr = [refined.joint(n).qposadr[0] for n in robot.joint_names]
    for q in robot.sample_configurations(5, seed=2):
        data.qpos[adr] = q
        mujoco.mj_kinematics(refined, data)
        want = np.asarray(model.fingertip(theta, q[None]))[0]
        np.testing.assert_allclose(data.site_xpos[site], want, rtol=0, atol=1e-9)


def test_corrected_motor_offsets_make_the_driver_read_the_real_angle(tmp_path):
    robot = jaxcal.load_nico()
    model = TouchModel(robot, nominal_screen_frame())
    theta = fitted_theta(model, seed=1)
    path = require_shared(shared_path, "nico", "nico_humanoid_upper_rh7d_ukba.json")
    old = MotorConfig.from_json(path, C.JOINT_NAMES)
    rows = motor_offsets(model, theta, old)
    new = MotorConfig.from_json(
        write_motor_config(rows, path, tmp_path / "motors.json"), C.JOINT_NAMES
    )
    ticks = np.array([[1800.0, 2100.0, 2000.0, 2300.0, 2048.0, 1900.0]])
    for k, name in enumerate(model.joint_names):
        m_old, m_new = old.motor(name), new.motor(name)
        real = ticks_to_joint(m_old, ticks[0, k]) + float(theta["joint_offset"][k])
        # the corrected config reads the real angle (to the 4-decimal rounding of the file)
        assert abs(ticks_to_joint(m_new, ticks[0, k]) - real) < 1e-5
        # and the tick correction moves a read-back onto it
        corrected = ticks_to_joint(m_old, ticks[0, k] + rows[k]["ticks"])
        assert abs(corrected - real) < 1e-12
        assert abs(joint_to_ticks(m_new, real) - ticks[0, k]) < 1e-3
    other = json.loads((tmp_path / "motors.json").read_text())["motors"]["head_z"]
    assert other == json.loads(path.read_text())["motors"]["head_z"]


def test_exports_refuse_a_failed_fit():
    with pytest.raises(ExportRefused, match="did not converge"):
        check_exportable(False, 1.0)
    with pytest.raises(ExportRefused, match=r"12.00 mm off"):
        check_exportable(True, 12.0)
    check_exportable(True, 4.3)


def test_datasets_in(tmp_path):
    ds = load_dataset(require_shared(nico_dataset))
    assert len(ds) == 245 and np.isfinite(ds.j_r).all()
    data = touches_of(ds)
    assert data.n_rows == 245 and float(data.touched.sum()) == 245
    assert screen_guess_of(ds).resolution_px == (1920, 1080)
    with pytest.raises(Exception, match="not a calibration dataset"):
        load_dataset(tmp_path)
    with pytest.raises(Exception, match="read-back joints"):
        touches_of(from_nico(duration_s=1.0))
    goal = touches_of(ds, joints="goal")  # the touches as the goals alone say
    np.testing.assert_array_equal(goal.q, ds.j_s)
    np.testing.assert_array_equal(data.q, ds.j_r)
    with pytest.raises(Exception, match="joints.*valid choices.*readback"):
        touches_of(ds, joints="commanded")


def test_real_nico_two_second_rows_fit_and_hold_out(tmp_path):
    """The real 2-s rows: fit on the 125 grid and line rows, check on the 120 random-quadrant
    rows, with the benchmark's groups (the defaults, joint gains and link origins; the touch
    noise estimated by the fit). Measured 3.69 mm held out (python -m jaxcal.bench refine),
    every parameter in its range and within 3 sigma of its prior; the goal is 4.0 mm."""
    ds = load_dataset(require_shared(nico_dataset))
    train = np.array([not s.startswith("random") for s in ds.set])
    robot = jaxcal.load_nico()
    groups = parse_groups(REAL_GROUPS)
    ref, fit = fit_with_noise(
        robot, screen_guess_of(ds), groups, touches_of(ds, train, robot=robot), ResidualSettings()
    )
    assert bool(fit.converged)
    held_out = forward_errors_mm(ref.model, fit.theta, touches_of(ds, ~train, robot=robot))
    assert held_out.mean() < 4.0, held_out.mean()
    # the parameters with their intervals, as the user gets them
    obs = observe(ref, fit.theta, touches_of(ds, train, robot=robot))
    assert plausibility(ref, fit.theta, obs)["plausible"]
    doc = json.loads(write_params_json(obs, tmp_path / "params.json").read_text())
    names = [p["name"] for p in doc["parameters"]]
    assert len(names) == len(obs.value) and "servo_blend[r_shoulder_z]" in names
    # each interval is its parameter's 95 % one (whose coverage test_refine_intervals.py checks:
    # real touches come with no truth), and no posterior is wider than its prior, save by the
    # excess scatter observe() widens every sd by (sqrt(chi2/dof) where above 1): touches add
    # information, never take it away
    params = doc["parameters"]
    value, sd, prior_sd = (np.array([p[k] for p in params]) for k in ("value", "sd", "prior_sd"))
    ci95 = np.array([p["ci95"] for p in params])
    np.testing.assert_allclose(ci95, np.c_[value - 1.96 * sd, value + 1.96 * sd], rtol=1e-12)
    widest = prior_sd * np.sqrt(max(1.0, doc["chi2_per_dof"])) * (1 + 1e-9)
    bad = [p["name"] for p, s, w in zip(params, sd, widest, strict=True) if not 0 < s <= w]
    assert not bad, bad
    assert doc["condition_number"] > 1 and isinstance(doc["unidentifiable"], list)
