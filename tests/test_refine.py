"""The refinement library on synthetic touches made by a known robot and screen: the residual
Jacobian against finite differences and across both FK paths, known-answer recovery, one vmapped
call equal to separate fits, and clear errors for wrong inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal.errors import InvalidValueError
from jaxcal.kinematics import IKSolver
from jaxcal.refine import Refinement, ResidualSettings, TouchData, TouchModel, nico_priors
from jaxcal.refine.params import GROUPS, parameter_names
from jaxcal.robot.scene import nominal_screen_frame

DEG = np.pi / 180


def truth_theta(model: TouchModel, seed: int = 0) -> dict:
    """A plausible robot and screen: offsets of about 1 deg, a fingertip 2 mm off, the screen
    5 mm and 1 deg away from the guess, its pitch 0.4 % off."""
    rng = np.random.default_rng(seed)
    th = {g: np.zeros(model.shapes[g]) for g in GROUPS}
    th["joint_offset"] = rng.normal(0, 1.0, model.shapes["joint_offset"]) * DEG
    th["fingertip"] = rng.normal(0, 0.002, 3)
    th["screen_position"] = rng.normal(0, 0.005, 3)
    th["screen_rotation"] = rng.normal(0, 1.0, 3) * DEG
    th["pixel_pitch"] = rng.normal(0, 0.004, 2)
    return {g: jnp.asarray(v) for g, v in th.items()}


def synthetic_touches(model: TouchModel, theta: dict, n: int, noise_px=0.0, seed: int = 1):
    """``n`` touches at well-spread points of the true glass: read-back joints that put the
    true pad on the glass (IK on the true kinematics) and the true screen's pixels there."""
    rng = np.random.default_rng(seed)
    frame = model.screen_frame(theta)
    xy = np.c_[rng.uniform(0.30, 0.46, 4 * n), rng.uniform(-0.20, 0.08, 4 * n)]
    # points of the true glass plane with these x, y, the pad's centre one radius above
    n_up = frame.normal
    z = frame.origin[2] - ((xy - frame.origin[:2]) @ n_up[:2]) / n_up[2]
    on_glass = np.c_[xy, z]
    centre = on_glass + model.pad_radius_m * n_up
    ik = IKSolver(model.fk)
    res = ik.solve(centre, params=model.kinematic_params(theta))
    ok = np.asarray(res.converged)
    q = np.asarray(res.q)[ok][:n]
    px = frame.to_px(on_glass[ok][:n]) + rng.normal(0, noise_px, (len(q), 2))
    assert len(q) == n, f"only {len(q)} of {n} synthetic targets reachable"
    return TouchData.from_arrays(q, px)


@pytest.fixture(scope="module")
def nico_model():
    return TouchModel(jaxcal.load_nico(), nominal_screen_frame())


def test_residual_jacobian_matches_finite_differences(nico_model):
    model = TouchModel(
        nico_model.robot,
        nominal_screen_frame(),
        groups=GROUPS,
        settings=ResidualSettings(robust="huber", robust_mm=0.5),
    )
    theta = truth_theta(model)
    data = synthetic_touches(model, theta, 8, noise_px=3.0)
    ref = Refinement(model)
    # away from the truth, where the Huber and one-sided terms are active
    at = {g: v * 1.3 + 1e-4 for g, v in theta.items()}
    J = ref.residual_jacobian(at, data)
    flat, unravel = jax.flatten_util.ravel_pytree({g: at[g] for g in model.groups})
    fixed = {g: at[g] for g in GROUPS if g not in model.groups}

    def f(x):
        return np.asarray(model.residuals(unravel(x), data, ref.prior_arrays(), fixed))

    eps = 1e-7
    J_fd = np.stack(
        [(f(flat + eps * e) - f(flat - eps * e)) / (2 * eps) for e in np.eye(len(flat))], axis=1
    )
    assert J.shape == (3 * 8 + len(flat), len(flat))
    np.testing.assert_allclose(J, J_fd, rtol=1e-5, atol=1e-5 * np.abs(J_fd).max())


def test_chain_and_mjx_paths_give_the_same_jacobian(nico_model):
    theta = truth_theta(nico_model, seed=3)
    data = synthetic_touches(nico_model, theta, 4, seed=4)
    J = {}
    for method in ("chain", "mjx"):
        model = TouchModel(nico_model.robot, nominal_screen_frame(), groups=GROUPS, method=method)
        J[method] = Refinement(model).residual_jacobian(theta, data)
    np.testing.assert_allclose(J["mjx"], J["chain"], rtol=0, atol=1e-9 * np.abs(J["chain"]).max())


def test_forty_touches_recover_the_joint_offsets_where_the_screen_and_tip_are_known(nico_model):
    """Known answer: with the screen and the fingertip known, 40 touches with 0.3 mm of touch
    noise recover all six joint offsets within 0.2 deg (measured: 0.09 deg at most)."""
    model = TouchModel(nico_model.robot, nominal_screen_frame(), groups=("joint_offset",))
    theta = truth_theta(model, seed=0)
    pitch_mm = float(model.pitch0.mean() * 1e3)
    data = synthetic_touches(model, theta, 40, noise_px=0.3 / pitch_mm, seed=5)
    known = {g: theta[g] for g in GROUPS if g != "joint_offset"}
    out = Refinement(model).fit(data, init=known)
    assert bool(out.converged)
    err_deg = np.abs(np.asarray(out.theta["joint_offset"] - theta["joint_offset"])) / DEG
    assert err_deg.max() < 0.2, err_deg


def test_forty_touches_fit_arm_and_screen_and_predict_new_touches(nico_model):
    """Known answer with the default groups (joint offsets, fingertip, screen pose and pitch all
    unknown): the arm's middle joints come back within 0.1 deg, and new touches are predicted
    to about the noise. shoulder_z's offset and the screen's turn about the vertical, and the
    last wrist joint's offset and the fingertip, move the touches almost alike on one plane:
    those are left partly to their priors (measured: up to 0.35 and 0.9 deg off)."""
    theta = truth_theta(nico_model, seed=0)
    pitch_mm = float(nico_model.pitch0.mean() * 1e3)
    data = synthetic_touches(nico_model, theta, 40, noise_px=0.3 / pitch_mm, seed=5)
    out = Refinement(nico_model).fit(data)
    assert bool(out.converged)
    err_deg = np.abs(np.asarray(out.theta["joint_offset"] - theta["joint_offset"])) / DEG
    assert err_deg[1:4].max() < 0.1, err_deg
    glass, _ = nico_model.row_residuals(out.theta, data)
    assert float(jnp.linalg.norm(glass, axis=1).mean()) < 0.6
    new = synthetic_touches(nico_model, theta, 40, seed=9)  # noise-free, other points
    glass, plane = nico_model.row_residuals(out.theta, new)
    assert float(jnp.linalg.norm(glass, axis=1).max()) < 0.5
    assert float(jnp.abs(plane).max()) < 0.5 * nico_model.settings.plane_weight


def test_one_vmapped_call_equals_separate_fits(nico_model):
    """Bootstrap resamples as row weights: one jitted, vmapped call equals a fit per resample."""
    theta = truth_theta(nico_model, seed=2)
    data = synthetic_touches(nico_model, theta, 20, noise_px=0.5, seed=6)
    ref = Refinement(nico_model)
    rng = np.random.default_rng(0)
    weights = np.stack([np.bincount(rng.integers(0, 20, 20), minlength=20) for _ in range(3)])
    batch = data.with_weight(weights)
    axes = TouchData(q=None, px=None, touched=None, weight=0)
    out = jax.vmap(ref.pure, in_axes=(axes, None, None))(batch, ref.initial(), ref.prior_arrays())
    for k in range(3):
        one = ref.fit(data.with_weight(weights[k]))
        for g in nico_model.groups:
            np.testing.assert_allclose(out.theta[g][k], one.theta[g], rtol=1e-7, atol=1e-10)
        assert bool(out.converged[k]) == bool(one.converged)


def test_wrong_inputs_get_clear_errors(nico_model):
    with pytest.raises(InvalidValueError, match="parameter group.*valid"):
        TouchModel(nico_model.robot, nominal_screen_frame(), groups=("joint_offsets",))
    with pytest.raises(InvalidValueError, match="no read-back joints"):
        TouchData.from_arrays(np.full((2, 6), np.nan), np.zeros((2, 2)))
    with pytest.raises(InvalidValueError, match="robust loss"):
        ResidualSettings(robust="l1")
    priors = nico_priors()
    del priors["skew"]
    with pytest.raises(InvalidValueError, match="no prior for group 'skew'"):
        Refinement(nico_model, priors)
    names = parameter_names(GROUPS, nico_model.joint_names)
    assert len(names) == 6 + 6 + 12 + 3 + 3 + 3 + 2 + 1 and "joint_offset[r_elbow_y]" in names
