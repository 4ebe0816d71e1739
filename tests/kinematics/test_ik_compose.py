"""IK inside the user's JAX: a first call under ``jax.jit``, retraces with new shapes, ``vmap``,
``jacfwd`` / ``jacrev`` by implicit differentiation (against finite differences), a predictor and
the IK in one jitted controller, and eager use afterwards."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import IK_SUCCESS_M
from support.arm_models import GENERIC_ARM

import jaxcal
from jaxcal.bench.kinematics import screen_targets
from jaxcal.kinematics.ik import IKOptions, IKSolver

SHIPPED_M3 = jaxcal.shipped_model("nico_twin_m3")


def _central_fd(f, x, h):
    """d f / d x by central differences, (out..., x...)."""
    x = np.asarray(x, float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x).ravel()
        e[i] = h
        e = e.reshape(x.shape)
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1).reshape(np.shape(cols[0]) + x.shape)


@pytest.fixture(scope="module")
def nico_ik():
    fk = jaxcal.ForwardKinematics(jaxcal.load_nico())
    return IKSolver(fk)


def test_first_call_inside_the_users_jit_then_new_shapes_vmap_and_eager(nico_ik):
    """The start grid is never a tracer kept on the solver (the first solve runs under jit)."""
    ik = IKSolver(nico_ik.fk)  # fresh: nothing cached by an eager call yet
    t = jnp.asarray(screen_targets(ik.fk, 6, seed=11))
    g = jax.jit(lambda x: ik.solve(x).q)
    q2 = g(t[:2])
    q3 = g(t[:3])  # another shape: a new trace
    qv = jax.vmap(lambda x: ik.solve(x).q)(t[:4])  # vmap over single targets
    eager = ik.solve(t)  # eager after all that
    np.testing.assert_allclose(q2, eager.q[:2], atol=1e-12)
    np.testing.assert_allclose(q3, eager.q[:3], atol=1e-12)
    np.testing.assert_allclose(qv, eager.q[:4], atol=1e-12)
    assert np.all(np.asarray(eager.residual) < IK_SUCCESS_M)


def test_nico_derivative_moves_the_fingertip_as_asked_in_both_modes(nico_ik):
    """NICO is redundant (6 joints, 3-D target): d q / d target is the minimum-norm tangent, so
    FK o IK has the identity as derivative (checked against finite differences of FK o IK), both
    modes agree, and the tangent has no component in the Jacobian's null space."""
    ik, fk = nico_ik, nico_ik.fk
    t = screen_targets(fk, 3, seed=12)
    jf = jax.jacfwd(lambda x: ik.solve(x).q)(jnp.asarray(t[0]))
    jr = jax.jacrev(lambda x: ik.solve(x).q)(jnp.asarray(t[0]))
    assert jf.shape == (6, 3)
    np.testing.assert_allclose(jf, jr, atol=1e-10)
    q = ik.solve(t[0]).q
    _, J = fk.position_and_jacobian(q)
    J = np.asarray(J)
    np.testing.assert_allclose(J @ np.asarray(jf), np.eye(3), atol=1e-9)
    null = np.eye(6) - np.linalg.pinv(J) @ J
    np.testing.assert_allclose(null @ np.asarray(jf), 0, atol=1e-9)
    fd = _central_fd(lambda x: fk.position(ik.solve(x).q), t[0], 1e-3)
    np.testing.assert_allclose(fd, np.eye(3), atol=2e-3)  # the solver's tol (1e-5 m) / 1e-3 m
    # batched: the Jacobian of a batch is block diagonal, one block per target
    jb = jax.jacfwd(lambda x: ik.solve(x).q)(jnp.asarray(t))
    assert jb.shape == (3, 6, 3, 3)
    np.testing.assert_allclose(jb[0, :, 0], jf, atol=1e-10)
    np.testing.assert_allclose(jb[0, :, 1], 0, atol=0)


@pytest.fixture(scope="module")
def three_joint_ik():
    """Three commanded joints for a 3-D target: the solution is locally unique, so the implicit
    derivative is the derivative of the solution itself."""
    model = mujoco.MjModel.from_xml_string(GENERIC_ARM)
    robot = jaxcal.RobotModel.from_mj_model(model, ("j0", "j1", "j3"))
    fk = jaxcal.ForwardKinematics(robot, "tip")
    return IKSolver(fk, IKOptions(tol=1e-12, max_iters=200, table_size=512, compaction=False))


def test_implicit_derivative_equals_finite_differences_of_the_solution(three_joint_ik):
    ik, fk = three_joint_ik, three_joint_ik.fk
    q0 = np.array([0.3, -0.4, 0.9])
    t0 = np.asarray(fk.position(q0))
    sol = ik.solve(t0, q_init=q0)
    assert bool(sol.converged)
    np.testing.assert_allclose(sol.q, q0, atol=1e-9)

    def q_of(t):
        return ik.solve(t, q_init=q0).q

    jf = np.asarray(jax.jacfwd(q_of)(jnp.asarray(t0)))
    jr = np.asarray(jax.jacrev(q_of)(jnp.asarray(t0)))
    fd = _central_fd(q_of, t0, 1e-5)
    np.testing.assert_allclose(jf, jr, atol=1e-10)
    np.testing.assert_allclose(jf, fd, rtol=1e-5, atol=1e-6)

    # with respect to the kinematic parameters: a joint offset and a body origin
    p0 = fk.nominal_params()

    def q_of_params(x):
        params = p0.replace(
            q_offset=p0.q_offset.at[1].set(x[0]),
            body_pos_delta=p0.body_pos_delta.at[2, 0].set(x[1]),
        )
        return ik.solve(jnp.asarray(t0), q_init=q0, params=params).q

    x0 = np.array([0.02, 0.01])
    gf = np.asarray(jax.jacfwd(q_of_params)(jnp.asarray(x0)))
    gr = np.asarray(jax.jacrev(q_of_params)(jnp.asarray(x0)))
    fdp = _central_fd(q_of_params, x0, 1e-5)
    np.testing.assert_allclose(gf, gr, atol=1e-10)
    np.testing.assert_allclose(gf, fdp, rtol=1e-5, atol=1e-6)
    assert np.abs(gf[1, 0] + 1) < 0.05  # an offset on joint 1 is undone by joint 1 (mostly)


def test_predictor_and_ik_in_one_jitted_controller(nico_ik):
    """touch pixel -> predictor -> IK -> joint command, jitted, retraced, vmapped and
    differentiated, then used eagerly again."""
    predict = jaxcal.load_predictor(SHIPPED_M3)
    ik, fk = nico_ik, nico_ik.fk

    @jax.jit
    def controller(px):
        return ik.solve(predict(px)).q

    px = jnp.array([[900.0, 500.0], [1200.0, 600.0], [700.0, 450.0]])
    q1 = controller(px[0])  # one touch
    q3 = controller(px)  # a batch: retraced
    qv = jax.jit(jax.vmap(controller))(px[:2])
    assert q1.shape == (6,) and q3.shape == (3, 6)
    np.testing.assert_allclose(q1, q3[0], atol=1e-12)
    np.testing.assert_allclose(qv, q3[:2], atol=1e-12)
    reached = np.asarray(fk.position(q3))
    np.testing.assert_allclose(reached, np.asarray(predict(px)), atol=IK_SUCCESS_M)

    # d joints / d pixel, both modes; through FK it is the predictor's own d target / d pixel
    jf = np.asarray(jax.jit(jax.jacfwd(controller))(px[0]))
    jr = np.asarray(jax.jit(jax.jacrev(controller))(px[0]))
    np.testing.assert_allclose(jf, jr, atol=1e-12)
    _, J = fk.position_and_jacobian(q1)
    dtarget = np.asarray(jax.jacfwd(predict)(px[0]))
    np.testing.assert_allclose(np.asarray(J) @ jf, dtarget, rtol=1e-7, atol=1e-12)

    # eager use of both pieces afterwards
    eager = ik.solve(np.asarray(predict(px)))
    np.testing.assert_allclose(eager.q, q3, atol=1e-12)
