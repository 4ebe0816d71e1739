"""The refinement library on synthetic touches made by a known robot and screen: the residual
Jacobian against finite differences and across both FK paths, known-answer recovery, one vmapped
call equal to separate fits, and clear errors for wrong inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from support.refine_synth import DEG, synthetic_touches, truth_theta

import jaxcal
from jaxcal.errors import InvalidValueError
from jaxcal.refine import (
    Prior,
    Refinement,
    ResidualSettings,
    TouchData,
    TouchModel,
    priors_of,
)
from jaxcal.refine.groups import GROUPS, parameter_names
from jaxcal.refine.observe import observe, outliers
from jaxcal.refine.touch_model import prior_arrays
from jaxcal.robot import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame


@pytest.fixture(scope="module")
def nico_model():
    return TouchModel(jaxcal.load_nico(), nominal_screen_frame())


@pytest.fixture(scope="module")
def nico_ref(nico_model):
    """The default groups' fit, compiled once for the tests that use it."""
    return Refinement(nico_model)


@pytest.fixture(scope="module")
def offsets_ref(nico_model):
    """A fit of the joint offsets and the pixel pitch only (screen pose and fingertip known)."""
    model = TouchModel(
        nico_model.robot, nominal_screen_frame(), groups=("joint_offset", "pixel_pitch")
    )
    return Refinement(model)


@pytest.fixture(scope="module")
def forty(nico_model):
    """The truth (seed 0) and 40 touches of it with 0.3 mm of touch noise: the known-answer
    tests' data, made once (the offsets-only model sees the same truth and makes the same
    touches: its screen, fingertip and pitch come from the same theta)."""
    theta = truth_theta(nico_model, seed=0)
    pitch_mm = float(nico_model.pitch0.mean() * 1e3)
    return theta, synthetic_touches(nico_model, theta, 40, noise_px=0.3 / pitch_mm, seed=5)


def test_residual_jacobian_matches_finite_differences(nico_model):
    model = TouchModel(
        nico_model.robot,
        nominal_screen_frame(),
        groups=GROUPS,
        settings=ResidualSettings(robust="huber", robust_mm=0.5, goal_press_mm=2.0),
    )
    theta = truth_theta(model)
    data = synthetic_touches(model, theta, 8, noise_px=3.0)
    ref = Refinement(model)
    # away from the truth, where the Huber and one-sided terms are active
    at = {g: v * 1.3 + 1e-4 for g, v in theta.items()}
    J = ref.residual_jacobian(at, data)
    flat = np.asarray(ref.flatten(at))
    fixed = {g: at[g] for g in GROUPS if g not in model.groups}

    f_jit = jax.jit(lambda x: model.residuals(ref.unflatten(x), data, ref.prior_arrays(), fixed))

    def f(x):
        return np.asarray(f_jit(x))

    eps = 1e-7
    J_fd = np.stack(
        [(f(flat + eps * e) - f(flat - eps * e)) / (2 * eps) for e in np.eye(len(flat))], axis=1
    )
    assert J.shape == (4 * 8 + len(flat), len(flat))
    np.testing.assert_allclose(J, J_fd, rtol=1e-5, atol=1e-5 * np.abs(J_fd).max())


def test_chain_and_mjx_paths_give_the_same_jacobian(nico_model):
    theta = truth_theta(nico_model, seed=3)
    data = synthetic_touches(nico_model, theta, 4, seed=4)
    J = {}
    for method in ("chain", "mjx"):
        model = TouchModel(nico_model.robot, nominal_screen_frame(), groups=GROUPS, method=method)
        J[method] = Refinement(model).residual_jacobian(theta, data)
    np.testing.assert_allclose(J["mjx"], J["chain"], rtol=0, atol=1e-9 * np.abs(J["chain"]).max())


def test_forty_touches_recover_the_joint_offsets_where_the_screen_and_tip_are_known(
    offsets_ref, forty
):
    """Known answer: with the screen and the fingertip known, 40 touches with 0.3 mm of touch
    noise recover all six joint offsets within 0.2 deg (measured: 0.09 deg at most)."""
    model = offsets_ref.model
    theta, data = forty
    known = {g: theta[g] for g in GROUPS if g not in model.groups}
    out = offsets_ref.fit(data, init=known)
    assert bool(out.converged)
    err_deg = np.abs(np.asarray(out.theta["joint_offset"] - theta["joint_offset"])) / DEG
    assert err_deg.max() < 0.2, err_deg


def test_forty_touches_fit_arm_and_screen_and_predict_new_touches(nico_model, nico_ref, forty):
    """Known answer with the default groups (joint offsets, fingertip, screen pose and pitch all
    unknown): the arm's middle joints come back within 0.1 deg, and new touches are predicted
    to about the noise. shoulder_z's offset and the screen's turn about the vertical, and the
    last wrist joint's offset and the fingertip, move the touches almost alike on one plane:
    those are left partly to their priors (measured: up to 0.35 and 0.9 deg off)."""
    theta, data = forty
    out = nico_ref.fit(data)
    assert bool(out.converged)
    err_deg = np.abs(np.asarray(out.theta["joint_offset"] - theta["joint_offset"])) / DEG
    assert err_deg[1:4].max() < 0.1, err_deg
    glass, _ = nico_model.row_residuals(out.theta, data)
    assert float(jnp.linalg.norm(glass, axis=1).mean()) < 0.6
    new = synthetic_touches(nico_model, theta, 40, seed=9)  # noise-free, other points
    glass, plane = nico_model.row_residuals(out.theta, new)
    assert float(jnp.linalg.norm(glass, axis=1).max()) < 0.5
    # the pad within 1 mm of resting on the glass (measured: 0.7 mm at most)
    assert float(jnp.abs(plane).max()) < 1.0 * nico_model.settings.plane_weight


def test_forty_touches_recover_the_screen_pose_once_the_unobservable_pairs_are_pinned(
    nico_model, nico_ref, forty
):
    """Known answer for the screen: with the two directions one plane of touches cannot see
    pinned by tight priors at the truth (shoulder_z's offset, which trades against the screen's
    turn about the vertical, and wrist_x's, which trades against the fingertip), 40 noisy touches
    put the fitted screen within 1 mm of the true one where the arm touched (measured: 0.3 mm)
    and within 1.5 mm at the panel's far corners, extrapolated (measured: 1.2 mm), its normal
    within 0.5 deg (measured: 0.3 deg; the plane rests on the pad's height, weighted 0.2), and
    every joint offset within 0.2 deg."""
    theta, data = forty
    priors = priors_of(load_robot("nico-right"))
    off = priors["joint_offset"]
    sd = np.asarray(off.sd).copy()
    sd[[0, 5]] = 1e-6
    mean = np.asarray(theta["joint_offset"]).copy()
    mean[1:5] = 0.0
    priors["joint_offset"] = Prior(mean, sd, off.lower, off.upper)
    # priors are an argument of the compiled fit: the default groups' fit takes them as they are
    ref = nico_ref
    out = ref.pure(data, ref.initial(), prior_arrays(priors, nico_model.settings.noise_mm))
    assert bool(out.converged)
    err_deg = np.abs(np.asarray(out.theta["joint_offset"] - theta["joint_offset"])) / DEG
    assert err_deg.max() < 0.2, err_deg
    fitted, true = nico_model.screen_frame(out.theta), nico_model.screen_frame(theta)
    w, h = true.resolution_px

    def gap_mm(px):
        return np.linalg.norm(fitted.to_sim(px) - true.to_sim(px), axis=1) * 1e3

    touched = np.asarray(data.px)[np.asarray(data.touched) > 0]
    assert gap_mm(touched).max() < 1.0, gap_mm(touched).max()
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    assert gap_mm(corners).max() < 1.5, gap_mm(corners)
    tilt = np.degrees(np.arccos(np.clip(fitted.normal @ true.normal, -1, 1)))
    assert tilt < 0.5, tilt


def test_one_vmapped_call_equals_separate_fits(nico_model, nico_ref):
    """Bootstrap resamples as row weights: one jitted, vmapped call equals a fit per resample.
    (40 touches, as the other tests of the default fit: the separate fits reuse its program.)"""
    theta = truth_theta(nico_model, seed=2)
    data = synthetic_touches(nico_model, theta, 40, noise_px=0.5, seed=6)
    ref = nico_ref
    rng = np.random.default_rng(0)
    weights = np.stack([np.bincount(rng.integers(0, 40, 40), minlength=40) for _ in range(3)])
    batch = data.with_weight(weights)
    axes = jax.tree.map(lambda _: None, data).replace(weight=0)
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
    priors = priors_of(load_robot("nico-right"))
    del priors["skew"]
    with pytest.raises(InvalidValueError, match="no prior for group 'skew'"):
        Refinement(nico_model, priors)
    names = parameter_names(GROUPS, nico_model.joint_names, nico_model.bodies)
    assert len(names) == 6 + 6 + 12 + 3 + 3 + 3 + 2 + 1 + 6 + 6
    assert "joint_offset[r_elbow_y]" in names and "servo_blend[r_wrist_x]" in names
    model = TouchModel(nico_model.robot, nominal_screen_frame(), groups=("gravity_compliance",))
    with pytest.raises(InvalidValueError, match="gravity torques"):
        Refinement(model).fit(TouchData.from_arrays(np.zeros((2, 6)), np.zeros((2, 2))))


def test_observability_names_what_one_plane_of_touches_cannot_separate(
    nico_ref, offsets_ref, forty
):
    """Turning the arm about shoulder_z's vertical axis and turning the screen about the
    vertical move every touch alike, and so do the last wrist joint's offset and the fingertip
    offset: the report names both combinations (singular value ~0) and leaves them to the
    prior; with the screen and fingertip known, no joint offset is weak."""
    theta, data = forty
    ref = nico_ref
    obs = observe(ref, ref.fit(data).theta, data)
    combos = [{n for n, _ in w["combination"]} for w in obs.weak]
    assert any({"joint_offset[r_shoulder_z]", "screen_rotation.z"} <= c for c in combos), combos
    assert any({"joint_offset[r_wrist_x]", "fingertip.x"} <= c for c in combos), combos
    assert min(w["singular_value"] for w in obs.weak) < 1e-8
    left = dict(zip(obs.names, obs.left_to_prior, strict=True))
    assert left["joint_offset[r_shoulder_z]"] and not left["joint_offset[r_shoulder_y]"]
    assert np.all(obs.sd <= obs.prior_sd * (1 + 1e-9))  # a posterior is never wider than its prior

    ref = offsets_ref
    known = {g: theta[g] for g in GROUPS if g not in ref.model.groups}
    obs = observe(ref, ref.fit(data, init=known).theta, data)
    assert not obs.weak and obs.condition_number < 100 and not obs.left_to_prior[:6].any()


def test_posterior_sd_matches_the_scatter_of_repeated_noisy_fits(offsets_ref):
    """Coverage: 40 noise draws of the same 40 touches (1 mm per axis, the model's noise),
    fitted in one vmapped call with the screen's pose and the fingertip known (so that the joint
    offsets are determined by the touches, not the prior): for every parameter the touches
    determine, the spread of the fits agrees within 0.65-1.4 times with what the reported
    posterior covariance predicts for it (the sample sd of 40 fits is itself good to ~11 %)."""
    ref = offsets_ref
    model = ref.model
    theta = truth_theta(model, seed=1)
    known = {g: theta[g] for g in GROUPS if g not in model.groups}
    base = synthetic_touches(model, theta, 40, seed=7)
    pitch = model.pitch0 * 1e3  # mm/px
    rng = np.random.default_rng(3)
    noisy_px = np.asarray(base.px)[None] + rng.normal(0, 1.0, (40, base.n_rows, 2)) / pitch
    batch = base.replace(px=jnp.asarray(noisy_px))
    init = {**ref.initial(), **known}
    axes = jax.tree.map(lambda _: None, base).replace(px=0)
    out = jax.vmap(ref.pure, in_axes=(axes, None, None))(batch, init, ref.prior_arrays())
    assert bool(np.all(out.converged))
    fits = np.stack(
        [np.asarray(ref.flatten({g: out.theta[g][k] for g in GROUPS})) for k in range(40)]
    )
    one = base.replace(px=jnp.asarray(noisy_px[0]))
    obs = observe(ref, ref.fit(one, init=known).theta, one)
    data_bound = ~obs.left_to_prior
    assert data_bound[:6].all()  # every joint offset
    # a MAP estimate scatters less than the posterior by the prior's share of the information:
    # its covariance is C J_n' J_n C (C the posterior covariance, J_n the Jacobian of the rows
    # that carry noise: here the glass rows; the synthetic read-backs rest exactly on the glass)
    J_d = ref.residual_jacobian(ref.fit(one, init=known).theta, one)[: 2 * one.n_rows]
    C = obs.covariance
    sampling_sd = np.sqrt(np.diag(C @ J_d.T @ J_d @ C))
    assert np.all(sampling_sd <= obs.sd * (1 + 1e-9))
    ratio = fits.std(axis=0)[data_bound] / sampling_sd[data_bound]
    assert np.all((ratio > 0.65) & (ratio < 1.4)), dict(zip(obs.names, ratio.round(2)))


def test_a_robust_loss_discounts_planted_outliers_and_reports_them(nico_model, nico_ref):
    """Known answer with bad rows: four of 40 touches moved 15 mm on the glass (a finger that
    slipped, a second finger). The Huber fit predicts new touches better than the plain one
    and reports exactly the planted rows as outliers."""
    theta = truth_theta(nico_model, seed=4)
    pitch_mm = float(nico_model.pitch0.mean() * 1e3)
    data = synthetic_touches(nico_model, theta, 40, noise_px=0.3 / pitch_mm, seed=11)
    bad = np.array([3, 11, 25, 38])
    px = np.asarray(data.px).copy()
    px[bad] += np.array([15.0, -9.0]) / pitch_mm
    dirty = data.replace(px=jnp.asarray(px))
    new = synthetic_touches(nico_model, theta, 40, seed=12)  # 40: programs compiled already
    err = {}
    huber = TouchModel(
        nico_model.robot,
        nominal_screen_frame(),
        settings=ResidualSettings(robust="huber", robust_mm=2.0),
    )
    for robust, ref in (("none", nico_ref), ("huber", Refinement(huber))):
        model = ref.model
        out = ref.fit(dirty)
        assert bool(out.converged)
        glass, _ = model.row_residuals(out.theta, new)
        err[robust] = float(jnp.linalg.norm(glass, axis=1).mean())
        if robust == "huber":
            idx, mm = outliers(ref, out.theta, dirty)
            assert sorted(idx.tolist()) == bad.tolist() and mm.min() > 10
    assert err["huber"] < 0.5 * err["none"], err


def test_refinements_of_one_structure_share_one_compiled_fit(offsets_ref, forty):
    """A cross-validation builds a refinement per fold: those of one robot, screen guess,
    groups and settings run one program (the touch noise is an argument), which fits each as
    its own program would; any other robot, guess or setting gets its own."""
    import dataclasses

    model = offsets_ref.model
    robot, groups = model.robot, model.groups

    def ref(guess=None, robot=robot, settings=None):
        return Refinement(
            TouchModel(robot, guess or nominal_screen_frame(), groups=groups, settings=settings)
        )

    again = ref()
    assert again.pure is offsets_ref.pure
    assert again.with_noise(0.7).pure is offsets_ref.pure
    frame = nominal_screen_frame()
    moved = dataclasses.replace(frame, origin=frame.origin + np.array([0.001, 0.0, 0.0]))
    heavier = ResidualSettings(plane_weight=2.0 * model.settings.plane_weight)
    others = [ref(guess=moved), ref(robot=jaxcal.load_nico()), ref(settings=heavier)]
    assert len({id(r.pure) for r in others} | {id(offsets_ref.pure)}) == 4
    _, data = forty
    for r in (again, others[0]):  # the shared program fits as the refinement's own would
        init, pri = r.initial(), r.prior_arrays()
        shared, own = r.pure(data, init, pri), jax.jit(r._fit)(data, init, pri)
        for g in r.model.groups:
            np.testing.assert_array_equal(np.asarray(shared.theta[g]), np.asarray(own.theta[g]))
