"""FK: chain vs MJX vs MuJoCo, gradients vs finite differences, input validation."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import IMPL_PARITY_M
from support.arm_models import generic_arm

import jaxcal
from jaxcal.kinematics.params import KinematicParams


def random_params(fk, seed, scale=1.0):
    m = fk.robot.mj_model
    rng = np.random.default_rng(seed)
    n = fk.n_joints
    return KinematicParams(
        q_offset=jnp.asarray(rng.normal(0, 0.02 * scale, n)),
        q_gain=jnp.asarray(1 + rng.normal(0, 0.02 * scale, n)),
        body_pos_delta=jnp.asarray(rng.normal(0, 0.003 * scale, (m.nbody, 3))),
        site_pos_delta=jnp.asarray(rng.normal(0, 0.003 * scale, (m.nsite, 3))),
    )


@pytest.fixture(scope="module", params=["nico", "generic"])
def case(request):
    robot = jaxcal.load_nico() if request.param == "nico" else generic_arm()
    frame = "fingertip" if request.param == "nico" else "tip"
    return robot, frame


def test_chain_equals_mjx_float64(case):
    robot, frame = case
    chain = jaxcal.ForwardKinematics(robot, frame, method="chain")
    mjx = jaxcal.ForwardKinematics(robot, frame, method="mjx")
    qs = jnp.asarray(robot.sample_configurations(200, seed=3))
    assert qs.dtype == jnp.float64
    for params in (None, random_params(chain, 0)):
        pc, Rc = jax.jit(chain.pose)(qs, params)
        pm, Rm = jax.jit(mjx.pose)(qs, params)
        assert np.abs(np.asarray(pc - pm)).max() < IMPL_PARITY_M
        assert np.abs(np.asarray(Rc - Rm)).max() < 1e-9


def test_chain_equals_mujoco_with_deviations(case):
    """Independent check of the parameter semantics: edit the MjModel itself, run mj_kinematics."""
    robot, frame = case
    fk = jaxcal.ForwardKinematics(robot, frame)
    params = random_params(fk, 1)
    model = robot.mj_model.__copy__()
    model.body_pos[1:] += np.asarray(params.body_pos_delta)[1:]
    model.site_pos[:] += np.asarray(params.site_pos_delta)
    data = mujoco.MjData(model)
    kind, idx = robot.frame_id(frame)
    for q in robot.sample_configurations(20, seed=4):
        data.qpos[:] = model.qpos0
        data.qpos[robot.qpos_adr] = np.asarray(params.joint_angles(jnp.asarray(q)))
        mujoco.mj_kinematics(model, data)
        ref = data.site_xpos[idx] if kind == "site" else data.xpos[idx]
        np.testing.assert_allclose(np.asarray(fk.position(q, params)), ref, atol=1e-12)


# The MJX path is left out: its derivatives equal the chain's (tests/refine/test_refine.py
# compares the whole identification Jacobian of both paths, joint offsets included, to 1e-9), and
# the chain's are checked here; an MJX compilation costs 10-15 s of the suite
def test_jacobians_match_finite_differences(case):
    robot, frame = case
    fk = jaxcal.ForwardKinematics(robot, frame, method="chain")
    params = random_params(fk, 2)
    q = jnp.asarray(robot.sample_configurations(1, seed=5)[0])
    eps = 1e-6
    pos = jax.jit(fk.position)

    def fd(f, x):
        x = np.asarray(x, dtype=float)
        cols = []
        for i in range(x.size):
            dx = np.zeros_like(x).ravel()
            dx[i] = eps
            dx = dx.reshape(x.shape)
            cols.append(
                (np.asarray(f(jnp.asarray(x + dx))) - np.asarray(f(jnp.asarray(x - dx))))
                / (2 * eps)
            )
        out = np.stack(cols, axis=-1)
        return out.reshape(out.shape[:-1] + x.shape)

    # with respect to the joint angles: analytic (chain), jacfwd, jacrev vs central differences
    J_fd = fd(lambda x: pos(x, params), q)
    _, J = jax.jit(fk.position_and_jacobian)(q, params)
    np.testing.assert_allclose(np.asarray(J), J_fd, atol=1e-8)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.jacrev(pos))(q, params)), J_fd, atol=1e-8)
    # with respect to every geometric parameter calibration fits
    grads = jax.jit(jax.jacfwd(pos, argnums=1))(q, params)
    for field in ("q_offset", "q_gain", "body_pos_delta", "site_pos_delta"):

        def f(value, field=field):
            return pos(q, params.replace(**{field: value}))

        np.testing.assert_allclose(
            np.asarray(getattr(grads, field)),
            fd(f, getattr(params, field)),
            atol=1e-8,
            err_msg=field,
        )


def test_offsets_gains_and_site_move_the_frame_as_documented(nico):
    fk = jaxcal.ForwardKinematics(nico)
    q = jnp.asarray(nico.keyframe("home"))
    p0 = fk.nominal_params()
    off = p0.replace(q_offset=p0.q_offset.at[0].set(0.1))
    np.testing.assert_allclose(
        np.asarray(fk.position(q, off)), np.asarray(fk.position(q.at[0].add(0.1))), atol=1e-12
    )
    gain = p0.replace(q_gain=p0.q_gain.at[3].set(1.05))
    np.testing.assert_allclose(
        np.asarray(fk.position(q, gain)),
        np.asarray(fk.position(q.at[3].multiply(1.05))),
        atol=1e-12,
    )
    # nominal params = no params
    np.testing.assert_allclose(np.asarray(fk.position(q, p0)), np.asarray(fk.position(q)))
    # a site offset is in its body's frame: the fingertip moves by exactly that offset turned
    # into the world by the body's orientation (MuJoCo's, for these joint angles), whatever
    # the posture; another site's offset leaves it where it was
    kind, site = nico.frame_id("fingertip")
    assert kind == "site"
    m = nico.mj_model
    data = mujoco.MjData(m)
    body = m.site_bodyid[site]
    d = np.array([0.004, -0.003, 0.002])  # [m]
    moved = p0.replace(site_pos_delta=p0.site_pos_delta.at[site].set(d))
    others = [i for i in range(m.nsite) if i != site]
    other = p0.replace(site_pos_delta=p0.site_pos_delta.at[jnp.array(others)].set(d))
    for qi in (np.asarray(q), *nico.sample_configurations(4, seed=6)):
        data.qpos[:] = m.qpos0
        data.qpos[nico.qpos_adr] = qi
        mujoco.mj_kinematics(m, data)
        R = data.xmat[body].reshape(3, 3)
        assert np.abs(R @ d - d).max() > 1e-3  # the body is turned: the test tells frames apart
        step = np.asarray(fk.position(qi, moved)) - np.asarray(fk.position(qi))
        np.testing.assert_allclose(step, R @ d, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fk.position(qi, other), fk.position(qi), rtol=0, atol=0)


def test_batch_shapes_and_jit(nico):
    fk = jaxcal.ForwardKinematics(nico)
    q = jnp.asarray(nico.sample_configurations(12, seed=0)).reshape(3, 4, 6)
    p, R = fk.pose(q)
    assert p.shape == (3, 4, 3) and R.shape == (3, 4, 3, 3)
    p1, J = jax.jit(fk.position_and_jacobian)(q)
    assert J.shape == (3, 4, 3, 6)
    np.testing.assert_allclose(np.asarray(p1), np.asarray(p))
    assert fk.position(q[0, 0]).shape == (3,)
    # rotation matrices are orthonormal
    RtR = np.einsum("...ji,...jk->...ik", np.asarray(R), np.asarray(R))
    np.testing.assert_allclose(RtR, np.broadcast_to(np.eye(3), RtR.shape), atol=1e-12)


def test_auto_uses_chain_where_possible_and_mjx_behind_a_ball_joint():
    robot = generic_arm()
    assert jaxcal.ForwardKinematics(robot, "tip").method == "chain"
    side = jaxcal.ForwardKinematics(robot, "side_tip")
    assert side.method == "mjx"
    with pytest.raises(jaxcal.JaxcalError, match="ball joint"):
        jaxcal.ForwardKinematics(robot, "side_tip", method="chain")
    q = jnp.asarray(robot.sample_configurations(3, seed=0))
    assert side.position(q).shape == (3, 3)


def test_bad_input_errors(nico):
    with pytest.raises(jaxcal.NameNotFoundError, match="Available frame .*fingertip"):
        jaxcal.ForwardKinematics(nico, "fingertipp")
    with pytest.raises(
        jaxcal.InvalidValueError, match=r"valid choices: \['auto', 'chain', 'mjx'\]"
    ):
        jaxcal.ForwardKinematics(nico, method="pybullet")
    fk = jaxcal.ForwardKinematics(nico)
    with pytest.raises(jaxcal.ShapeError, match=r"\(\.\.\., 6\)"):
        fk.position(np.zeros(5))
    with pytest.raises(jaxcal.ShapeError):
        fk.position(np.float64(1.0))
    with pytest.raises(jaxcal.InvalidValueError, match="NaN"):
        fk.position(np.array([0, 0, np.nan, 2, 0, 0]))
    with pytest.raises(jaxcal.NameNotFoundError, match="r_shoulder_z"):
        jaxcal.RobotModel.from_mj_model(nico.mj_model, ["r_shoulder_q"])
    with pytest.raises(jaxcal.ModelError, match="not found"):
        jaxcal.RobotModel.from_xml("/nonexistent/arm.xml")
