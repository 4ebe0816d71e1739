"""The refinement from outside: ``jaxcal refine`` on a dataset file, what it writes, the target
map it hands out, the step-by-step loop, the predicted-error map's arithmetic, spread targets,
and bad input."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from support.refine_synth import DEG, synthetic_touches, truth_theta

import jaxcal
from jaxcal.calib.targets import spread_targets
from jaxcal.cli import main as cli
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError
from jaxcal.geometry.workspace import compute_workspace
from jaxcal.kinematics.reach import FingerReach
from jaxcal.modelio import lint_model
from jaxcal.refine import Refinement, TouchModel
from jaxcal.refine.aim import RefinedTargets, load_refined
from jaxcal.refine.errormap import _DRAWS, error_map
from jaxcal.refine.groups import parameter_names, parse_groups
from jaxcal.robot import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.robot.servo_table import MotorConfig


@pytest.fixture(scope="module")
def robot():
    return jaxcal.load_nico()


@pytest.fixture(scope="module")
def truth(robot):
    model = TouchModel(robot, nominal_screen_frame())
    return model, truth_theta(model, seed=4)


def _dataset(model, theta, n, noise_px, seed, path):
    """A dataset file of ``n`` synthetic touches whose screen guess is the nominal one."""
    data = synthetic_touches(model, theta, n, noise_px=noise_px, seed=seed)
    q, px, goal = (np.asarray(a) for a in (data.q, data.px, data.q_goal))
    recs = [
        {
            "index": i,
            "set": "spread",
            "status": "touch",
            "target_px": px[i].tolist(),
            "j_s": goal[i].tolist(),
            "j_r": q[i].tolist(),
            "c_r": px[i].tolist(),
        }
        for i in range(n)
    ]
    meta = {"screen": nominal_screen_frame().to_dict(), "resolution_px": [1920, 1080]}
    return CalibrationDataset.from_records(meta, recs).save(path)


def test_iterate_is_the_jitted_fit_step_by_step(truth):
    model, theta = truth
    # 40 touches, as the dataset `jaxcal refine` fits below: its fit and steps are these programs
    data = synthetic_touches(model, theta, 40, noise_px=0.5, seed=2)
    ref = Refinement(model)
    seen = []
    a = ref.fit(data)
    b = ref.iterate(data, callback=lambda i, c, th: seen.append((i, c)))
    assert bool(a.converged) and bool(b.converged)
    np.testing.assert_allclose(float(b.cost), float(a.cost), rtol=1e-9)
    for g in model.groups:  # far inside the posterior sd (1e-3 rad, mm scales)
        np.testing.assert_allclose(b.theta[g], a.theta[g], atol=1e-6)
    steps = [i for i, _ in seen]
    assert steps == list(range(len(steps))) and len(steps) == int(b.steps) + 1
    costs = [c for _, c in seen]
    assert costs[-1] < costs[0] and all(c2 <= c1 * (1 + 1e-12) for c1, c2 in zip(costs, costs[1:]))


def test_jaxcal_refine_writes_a_model_that_recovers_the_truth(truth, tmp_path, capsys):
    model, theta = truth
    path = _dataset(model, theta, 40, 0.3, 7, tmp_path / "touches.parquet")
    out = tmp_path / "refined"
    assert cli(["refine", "--data", str(path), "--out", str(out), "--no-record"]) == 0
    printed = capsys.readouterr().out
    assert "iteration   1" in printed and "refined:" in printed
    report = json.loads((out / "report.json").read_text())
    for key in (
        "converged",
        "cost",
        "forward_mm",
        "condition_number",
        "unidentifiable",
        "parameters",
        "outliers",
        "error_map",
        "plausible",
    ):
        assert key in report, key
    assert report["converged"] and report["forward_mm"] < 0.5, report["forward_mm"]
    assert report["forward_mm_before"] > 5 * report["forward_mm"]
    # every parameter's 95 % interval is value +- 1.96 sd, and each sd puts the truth within 4 of
    # it: a calibrated sd leaves |error| > 4 sd at 6.3e-5 a parameter, 1.5e-3 for the 23 (union
    # bound, whatever their correlation); tests/refine/test_refine_intervals.py checks the coverage
    params = report["parameters"]
    names = [p["name"] for p in params]
    value, sd = (np.array([p[k] for p in params]) for k in ("value", "sd"))
    ci95 = np.array([p["ci95"] for p in params])
    np.testing.assert_allclose(ci95, np.c_[value - 1.96 * sd, value + 1.96 * sd], rtol=1e-12)
    true = np.concatenate([np.ravel(theta[g]) for g in report["groups"]])
    assert (
        names == parameter_names(report["groups"], model.joint_names, model.bodies)
        and len(true) == 23
    )
    z = (value - true) / sd
    assert np.all(np.abs(z) < 4), dict(zip(names, z.round(1), strict=True))
    # shoulder_z against the screen's yaw: named, as one plane of touches cannot separate them
    assert any("r_shoulder_z" in u and "screen_rotation.z" in u for u in report["unidentifiable"])
    for name in (
        "refined.xml",
        "params.json",
        "refined.json",
        "residuals.png",
        "error_map.png",
        "spectrum.png",
    ):
        assert (out / name).is_file(), name
    assert not [f for f in lint_model(out / "refined.xml") if f.severity == "error"]
    # the target map lands the true finger on the wanted pixels
    targets, doc = load_refined(out / "refined.json")
    assert doc["groups"] == list(parse_groups("default"))
    frame = model.screen_frame(theta)
    px = np.array([[700.0, 400.0], [1100.0, 650.0], [900.0, 300.0]])
    c_s = targets(px)
    assert targets.last_error_m.max() < 2e-5
    q, _ = targets.reach.solve_glass(c_s)
    tip = np.asarray(model.fingertip(theta, jnp.asarray(q)))
    landed = frame.to_px(tip - (model.pad_radius_m - targets.press_m) * frame.normal)
    err_mm = np.linalg.norm(landed - px, axis=1) * frame.pitch_mm.mean()
    assert err_mm.max() < 0.5, err_mm
    # the exported offsets of the joints the touches pin down (not shoulder_z / wrist_x, see
    # above) whose true offset stands clear of zero (shoulder_y's -0.17 deg lies within 3 of its
    # sd of it): within 4 of the report's sd of the truth (6.3e-5 a joint for a calibrated sd),
    # a bound below each true offset, so that the nominal (zero) offsets fail on every one
    checked = [2, 3, 4]  # r_arm_x, r_elbow_y, r_wrist_z
    tol = 4 * sd[[names.index(f"joint_offset[{model.joint_names[k]}]") for k in checked]]
    true_off = np.asarray(theta["joint_offset"])[checked]
    assert np.all(np.abs(true_off) > tol), (np.rad2deg(true_off), np.rad2deg(tol))
    off = np.asarray(targets.theta["joint_offset"])[checked] - true_off
    assert np.all(np.abs(off) < tol), (np.rad2deg(off), np.rad2deg(tol))


def test_refinement_commands_refuse_bad_input(tmp_path, capsys):
    assert cli(["refine", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    assert "not a calibration dataset" in capsys.readouterr().err
    assert (
        cli(
            [
                "refine",
                "--data",
                str(tmp_path),
                "--out",
                str(tmp_path / "o"),
                "--params",
                "offsets,bogus",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "invalid parameter group 'bogus'" in err and "servo" in err and "joint_offset" in err
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(InvalidValueError, match="not a refined model"):
        load_refined(tmp_path / "x.json")
    with pytest.raises(InvalidValueError, match="cannot read"):
        load_refined(tmp_path / "missing.json")


def test_error_map_gaussian_arithmetic(truth):
    """With no parameter uncertainty, the map is the scatter's: a 2-D Gaussian of sd s per axis
    has E|e| = s sqrt(pi / 2) and 95 % of |e| below s sqrt(-2 ln 0.05) (Rayleigh)."""
    model, theta = truth
    ref = Refinement(model)
    p = len(ref.flatten(theta))
    emap = error_map(ref, theta, np.zeros((p, p)), 2.0, shape=(4, 3))
    ok = np.isfinite(emap.mean_mm)
    assert ok.sum() >= 6
    draws = np.linalg.norm(_DRAWS, axis=1)
    np.testing.assert_allclose(emap.mean_mm[ok], 2.0 * draws.mean(), rtol=1e-9)
    assert abs(draws.mean() - np.sqrt(np.pi / 2)) < 0.03
    assert abs(np.quantile(draws, 0.95) - np.sqrt(-2 * np.log(0.05))) < 0.05
    # a parameter's uncertainty adds to it: the screen's position known to 1 mm only
    cov = np.zeros((p, p))
    i = ref.model.groups.index("screen_position")
    k = sum(int(np.prod(model.shapes[g])) for g in ref.model.groups[:i])
    cov[k, k] = (1e-3) ** 2
    wider = error_map(ref, theta, cov, 2.0, shape=(4, 3))
    assert np.all(wider.mean_mm[ok] > emap.mean_mm[ok])


def test_spread_targets_cover_the_reachable_screen(robot):
    frame = nominal_screen_frame()
    # within the servos' whole-tick range, as the arm and the refined targets reach (the IK
    # built for those limits is the one the other tests here use: built and compiled once)
    tick_lo, tick_hi = MotorConfig.default().joint_limits_rad()
    tool = load_robot().tool
    lower, upper = np.maximum(robot.lower, tick_lo), np.minimum(robot.upper, tick_hi)
    reach = FingerReach(robot, lower, upper, 0.004, tool.pad_geom, tool.clearance_geoms)
    ws = compute_workspace(
        reach.solver,
        frame,
        0.05,
        80.0,
        tol_m=1e-3,
        accept=reach.finger_lowest,
        solve_glass=reach.solve_glass,
    )
    px = spread_targets(ws, frame, 12)
    assert px.shape == (12, 2) and len(np.unique(px, axis=0)) == 12
    assert np.all(ws.contains(px, 60.0))
    np.testing.assert_array_equal(px, spread_targets(ws, frame, 12))
    xy = frame.to_sim(px)[:, :2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(12)
    assert d.min() > 0.02  # 12 points over ~ 20 x 25 cm stay at least 2 cm apart
    with pytest.raises(InvalidValueError, match="n >= 1"):
        spread_targets(ws, frame, 0)


def test_refined_targets_compose_with_a_known_offset(robot):
    """A robot whose elbow is 2 deg off: the refined target map aims so that the real finger
    (the true kinematics) lands where the nominal one would have aimed."""
    model = TouchModel(robot, nominal_screen_frame())
    theta = {g: jnp.zeros(model.shapes[g]) for g in truth_theta(model)}
    theta["joint_offset"] = jnp.zeros(6).at[3].set(2 * DEG)
    targets = RefinedTargets(model, theta)
    px = np.array([[960.0, 540.0], [600.0, 700.0]])
    c_s = targets(px)
    q, _ = targets.reach.solve_glass(c_s)
    np.testing.assert_allclose(targets.fingertip(q), targets.points(px), atol=2e-5)
    assert np.linalg.norm(c_s - targets.points(px), axis=1).min() > 3e-3  # it did correct
