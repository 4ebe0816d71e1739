"""M4: the physics inversion (known answer, implicit derivative against finite differences), the
whole model from synthetic touches (where its targets land on the true robot, its predicted
error, its file round trip, inside the user's jit/vmap/grad), and bad input."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from support.refine_synth import DEG, truth_theta

import jaxcal
from jaxcal.cli import main as cli
from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError
from jaxcal.models.io import load_predictor, save_model
from jaxcal.models.m4 import Physics
from jaxcal.models.m4_fit import ResidualConfig, fit_m4
from jaxcal.refine import TouchModel
from jaxcal.refine.aim import GlassTargets
from jaxcal.refine.groups import DEFAULT_GROUPS
from jaxcal.robot.nominal_scene import nominal_screen_frame

PX = np.array([[960.0, 540.0], [700.0, 650.0], [1200.0, 450.0]])


@pytest.fixture(scope="module")
def robot():
    return jaxcal.load_nico()


def _elbow(robot, ik):
    """A robot whose elbow is 2 deg off, its screen where the guess says; its physics inverted
    through the IK ``ik``."""
    guess = nominal_screen_frame()
    model = TouchModel(robot, guess)
    theta = {g: jnp.zeros(s) for g, s in model.shapes.items()}
    theta["joint_offset"] = jnp.zeros(6).at[3].set(2 * DEG)
    return Physics(model, guess, ik=ik), theta


@pytest.fixture(scope="module")
def elbow(robot):
    # the earlier IK here, whose inversion compiles several times faster; the default
    # (posture) IK's runs in test_posture_physics_lands_and_differentiates (CI's slow step)
    return _elbow(robot, "starts")


def _lands(physics, theta):
    P = np.asarray(physics.points(theta, jnp.asarray(PX)))
    glass = GlassTargets(physics.model.screen_frame(theta), physics.model.pad_radius_m, 0.006)
    np.testing.assert_allclose(P, glass(PX), atol=1e-12)
    C, q, miss = jax.jit(physics.target)(theta, jnp.asarray(PX), jnp.zeros(3))
    # the nominal IK the user runs on the returned targets (the posture IK: the procedure's own
    # host call) puts the refined fingertip on P
    if physics.ik == "starts":
        q_user = physics.solver.solve(C).q
    else:
        q_user, _ = physics.reach.solve_glass(np.asarray(C))
    np.testing.assert_allclose(q_user, q, atol=1e-9)
    tip = np.asarray(physics.model.fingertip(theta, q_user))
    np.testing.assert_allclose(tip, P, atol=2e-5)
    assert np.asarray(miss).max() < 2e-5
    assert np.linalg.norm(np.asarray(C) - P, axis=1).min() > 3e-3  # it did correct


def _differentiates(physics, theta):
    px = jnp.asarray(PX[:1])

    def c_of(p, off):
        th = {**theta, "joint_offset": theta["joint_offset"].at[3].add(off)}
        return physics.target(th, p, jnp.zeros(3))[0][0]

    d_px, d_off = jax.jit(jax.jacfwd(c_of, argnums=(0, 1)))(px, 0.0)
    d_px = d_px[:, 0, :]  # (3, 2)

    @jax.jit
    def rows(p, off):  # the targets of several pixels at once (one compiled function)
        th = {**theta, "joint_offset": theta["joint_offset"].at[3].add(off)}
        return physics.target(th, p, jnp.zeros(3))[0]

    h = 0.5
    steps = jnp.array([[h, 0], [-h, 0], [0, h], [0, -h]])
    c = rows(px + steps, 0.0)
    fd = jnp.stack([c[0] - c[1], c[2] - c[3]], axis=1) / (2 * h)
    # the IK converges to 1e-5 m: finite differences are good to about 1e-3 of the column
    np.testing.assert_allclose(d_px, fd, atol=2e-3 * float(jnp.abs(fd).max()))
    h = 1e-4
    same = jnp.broadcast_to(px, (4, 2))  # the shape compiled above
    fd = (rows(same, h) - rows(same, -h))[0] / (2 * h)
    np.testing.assert_allclose(d_off, fd, atol=2e-3 * float(jnp.abs(fd).max()))
    assert np.abs(np.asarray(d_off)).max() > 1e-2  # the elbow offset moves the target


def test_physics_targets_land_the_refined_finger_on_the_point(elbow):
    _lands(*elbow)


def test_physics_target_derivative_matches_finite_differences(elbow):
    _differentiates(*elbow)


@pytest.mark.slow
def test_posture_physics_lands_and_differentiates(robot):
    """The default IK's inversion: its targets land the refined finger through the procedure's
    own host IK, and their derivative (the posture IK's implicit one) matches differences."""
    physics, theta = _elbow(robot, "posture")
    assert physics.ik == "posture"
    _lands(physics, theta)
    _differentiates(physics, theta)


def test_physics_refuses_host_only_groups(robot):
    model = TouchModel(robot, nominal_screen_frame(), groups=("joint_offset", "gravity_compliance"))
    with pytest.raises(InvalidValueError, match="gravity_compliance"):
        Physics(model, nominal_screen_frame())


def _procedure_touches(model, guess, truth, n, seed):
    """Touches as the procedure makes them on a robot whose truth is ``truth``: targets whose
    nominal IK puts the true pad on the true glass (the true physics' own targets), those
    goals, read-backs equal to them and the true screen's pixels (0.3 px noise)."""
    rng = np.random.default_rng(seed)
    frame = model.screen_frame(truth)
    xy = np.c_[rng.uniform(0.30, 0.46, 2 * n), rng.uniform(-0.20, 0.08, 2 * n)]
    up = frame.normal
    z = frame.origin[2] - ((xy - frame.origin[:2]) @ up[:2]) / up[2]
    px = frame.to_px(np.c_[xy, z])
    true_physics = Physics(model, guess, press_m=0.0)
    c_s, q, miss = jax.jit(true_physics.target)(truth, jnp.asarray(px), jnp.zeros(3))
    keep = np.flatnonzero(np.asarray(miss) < 1e-5)[:n]
    assert len(keep) == n, f"only {len(keep)} of {n} synthetic touches settled"
    c_s, q, px = np.asarray(c_s)[keep], np.asarray(q)[keep], px[keep]
    seen = px + rng.normal(0, 0.3, px.shape)
    recs = [
        {"index": i, "set": "spread", "status": "touch", "target_px": px[i].tolist(),
         "c_s": c_s[i].tolist(), "j_s": q[i].tolist(), "j_r": q[i].tolist(),
         "c_r": seen[i].tolist()}
        for i in range(n)
    ]  # fmt: skip
    meta = {"screen": guess.to_dict(), "resolution_px": [1920, 1080]}
    return CalibrationDataset.from_records(meta, recs)


@pytest.fixture(scope="module")
def fitted(robot):
    guess = nominal_screen_frame()
    model = TouchModel(robot, guess)
    truth = truth_theta(model, seed=4)
    ds = _procedure_touches(model, guess, truth, 30, 5)
    # the refinement's groups (what the truth draws) rather than M4's default, which adds the
    # gains and links, and the earlier IK (whose inversion compiles several times faster): the
    # default posture IK's inversion is tested above (its targets, its derivative) and end to
    # end on the twin (tests/experiments/test_m4_experiment.py)
    m4, report = fit_m4(
        ds,
        groups=DEFAULT_GROUPS,
        press_m=0.0,
        cfg=ResidualConfig(steps=300, weight_decays=(1.0, 10.0)),
        ik="starts",
    )
    return model, truth, ds, m4, report


def test_m4_targets_land_on_the_true_robot(fitted):
    """Known answer: targets for new pixels, given to the nominal IK, land the *true* finger
    within a millimetre of the wanted pixel; the physics alone did most of the work."""
    model, truth, ds, m4, report = fitted
    assert report["refinement"]["converged"]
    assert report["physics_xy_error_mm"] < 1.0
    px = np.asarray(ds.c_r[:3]) + 40.0  # new pixels amid the touches
    c = jax.jit(lambda p: m4(p))(jnp.asarray(px))
    q = m4.physics.nominal_q(c)
    frame = model.screen_frame(truth)
    landed, _ = model.predict(truth, q)
    err_mm = np.linalg.norm((np.asarray(landed) - px) * frame.pitch_mm, axis=1)
    assert err_mm.max() < 1.0, err_mm
    # without correction (the wanted point handed to the nominal IK) it misses by much more
    q0 = m4.physics.nominal_q(jnp.asarray(frame.to_sim(px)))
    raw, _ = model.predict(truth, q0)
    assert np.linalg.norm((np.asarray(raw) - px) * frame.pitch_mm, axis=1).min() > 3.0


def test_m4_predicted_error_and_blend(fitted):
    _, _, ds, m4, report = fitted
    near = jnp.asarray(ds.c_r[:3])
    far = jnp.asarray([[40.0, 40.0], [1880.0, 1040.0]])  # corners, far from every touch
    out_near, std_near, w_near = jax.jit(lambda p: m4.predict(p, return_std=True))(near)
    _, std_far, w_far = jax.jit(lambda p: m4.predict(p, return_std=True))(far)
    assert np.all(np.asarray(std_near) > 0) and np.all(np.asarray(std_far) > np.max(std_near))
    # at a calibration touch the residual counts fully; the physics' answer and the data-driven
    # part mix as their held-out errors there say, and the predicted error bounds the mix's
    np.testing.assert_allclose(w_near, 1.0, atol=1e-9)
    b = np.asarray(m4.physics_weight(near))
    np.testing.assert_allclose(b, report["physics_weight_at_touches"], rtol=0.02)
    bound = b * float(m4.cv_mm) + (1 - b) * float(m4.data_mm)
    np.testing.assert_allclose(std_near, bound * 1e-3, rtol=0.05)
    alone = dataclasses.replace(m4, data=None, data_mm=None)
    want = b[:, None] * np.asarray(alone(near)) + (1 - b[:, None]) * np.asarray(m4.data(near))
    np.testing.assert_allclose(np.asarray(out_near), want, atol=1e-12)
    # far from them, the physics alone: no residual, no data-driven part
    assert np.all(np.asarray(w_far) < 0.01)
    assert np.all(np.asarray(m4.physics_weight(far)) > 0.99)
    # the physics is near exact on these synthetic touches: the mix leans on it, and the mix's
    # weight at the touches leans on the better part
    assert report["physics_weight_at_touches"] > 0.5
    assert report["residual_cv_xy_error_mm"] < report["data_cv_xy_error_mm"]


def test_m4_file_round_trip_composes_in_user_jit_vmap_grad(fitted, tmp_path):
    _, _, ds, m4, report = fitted
    path = save_model(tmp_path / "m4.eqx", m4, extra={"training": report})
    predict = load_predictor(path, "m4")
    px = jnp.asarray(ds.c_r[:4])
    np.testing.assert_allclose(predict(px), eqx.filter_jit(m4)(px), atol=1e-12)

    @jax.jit
    def controller(p):  # a user's function: a cost on the targets, differentiated
        return jnp.sum(jax.vmap(lambda x: predict(x[None])[0])(p) ** 2)

    g = jax.grad(controller)(px)
    h = 0.5
    e = jnp.zeros_like(px).at[1, 0].set(h)
    fd = (controller(px + e) - controller(px - e)) / (2 * h)
    np.testing.assert_allclose(g[1, 0], fd, rtol=5e-3)


def test_train_m4_refuses_data_without_joints(tmp_path, capsys):
    recs = [
        {"index": i, "set": "s", "status": "touch", "target_px": [100.0 + i, 200.0],
         "c_s": [0.3, 0.0, 0.0], "j_s": [0.0] * 6, "c_r": [100.0 + i, 200.0]}
        for i in range(12)
    ]  # fmt: skip
    meta = {"resolution_px": [1920, 1080]}
    path = CalibrationDataset.from_records(meta, recs).save(tmp_path / "d.parquet")
    rc = cli(["train", "--model", "m4", "--data", str(path), "--out", str(tmp_path / "m.eqx")])
    assert rc == 2
    assert "read-back joints" in capsys.readouterr().err
