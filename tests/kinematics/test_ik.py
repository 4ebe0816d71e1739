"""Batched IK: accuracy on reachable targets, limits, determinism, unreachable targets, rest pose,
other arms, and input validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import IK_SUCCESS_M
from support.arm_models import generic_arm

import jaxcal
from jaxcal.bench.kinematics import screen_targets
from jaxcal.kinematics.ik import IKOptions, IKSolver


@pytest.fixture(scope="module")
def solver():
    fk = jaxcal.ForwardKinematics(jaxcal.load_nico())
    return IKSolver(fk)


def test_reachable_targets_are_solved_within_limits(solver):
    targets = screen_targets(solver.fk, 500)
    res = solver.solve(targets)
    assert res.q.shape == (500, 6) and res.residual.shape == (500,)
    # residual reported = true FK error, recomputed independently
    p = np.asarray(solver.fk.position(res.q))
    np.testing.assert_allclose(
        np.linalg.norm(p - targets, axis=1), np.asarray(res.residual), atol=1e-12
    )
    assert np.mean(np.asarray(res.residual) < IK_SUCCESS_M) >= 0.995
    np.testing.assert_array_equal(np.asarray(res.converged), np.asarray(res.residual) < 1e-5)
    q = np.asarray(res.q)
    assert np.all(q >= solver.fk.robot.lower) and np.all(q <= solver.fk.robot.upper)


def test_deterministic_and_batch_independent(solver):
    targets = screen_targets(solver.fk, 64, seed=1)
    a = solver.solve(targets)
    b = solver.solve(targets)
    np.testing.assert_array_equal(np.asarray(a.q), np.asarray(b.q))
    # a target's solution does not depend on what else is in the batch
    single = solver.solve(targets[7])
    np.testing.assert_allclose(np.asarray(single.q), np.asarray(a.q[7]), atol=1e-12)
    # a fresh solver with the same options gives the same answers
    again = IKSolver(solver.fk).solve(targets)
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(a.q))


def test_unreachable_target_is_a_result_not_an_exception(solver):
    far = np.array([[2.0, 0.0, 0.1], [0.3, -0.1, 0.07]])
    res = solver.solve(far)
    assert not bool(res.converged[0]) and bool(res.converged[1])
    # the best it can do: at least the distance from the shoulder reach (~0.5 m) to the target
    assert float(res.residual[0]) > 1.0
    q = np.asarray(res.q[0])
    assert np.all(q >= solver.fk.robot.lower) and np.all(q <= solver.fk.robot.upper)


def test_rest_pose_pulls_redundancy_without_costing_accuracy():
    robot = jaxcal.load_nico()
    fk = jaxcal.ForwardKinematics(robot)
    rest = robot.keyframe("home")
    targets = screen_targets(fk, 100, seed=2)
    free = IKSolver(fk).solve(targets)
    pulled = IKSolver(fk, IKOptions(rest_gain=0.2, max_iters=96), rest_q=rest).solve(targets)
    assert np.mean(np.asarray(pulled.residual) < IK_SUCCESS_M) >= 0.99
    d_free = np.linalg.norm(np.asarray(free.q) - rest, axis=1)
    d_pulled = np.linalg.norm(np.asarray(pulled.q) - rest, axis=1)
    assert np.median(d_pulled) < np.median(d_free)


def test_compaction_off_gives_the_same_answers_on_easy_targets(solver):
    targets = screen_targets(solver.fk, 64, seed=6)  # the batch size other tests compile too
    plain = IKSolver(solver.fk, IKOptions(compaction=False)).solve(targets)
    fast = solver.solve(targets)
    assert bool(np.all(plain.converged)) and bool(np.all(fast.converged))
    np.testing.assert_allclose(np.asarray(fast.q), np.asarray(plain.q), atol=1e-12)


def test_q_init_is_used_first(solver):
    targets = screen_targets(solver.fk, 64, seed=3)  # the batch size other tests compile too
    first = solver.solve(targets)
    # starting at a solution converges at once, to that solution
    again = solver.solve(targets, q_init=first.q)
    np.testing.assert_allclose(np.asarray(again.q), np.asarray(first.q), atol=1e-12)
    assert int(np.max(np.asarray(again.iterations))) == 1


def test_jit_and_vmap_compose(solver):
    # 64 targets: the direct solve below reuses the program the other tests compiled
    targets = jnp.asarray(screen_targets(solver.fk, 64, seed=4)).reshape(8, 8, 3)
    direct = solver.solve(targets)
    res = jax.jit(lambda t: solver.solve(t).q)(targets)
    assert res.shape == (8, 8, 6)
    np.testing.assert_allclose(np.asarray(res), np.asarray(direct.q), atol=1e-12)
    # inside the caller's jax.vmap (under jit): one row of 8 targets a call, mapped over rows
    mapped = jax.jit(jax.vmap(solver.solve))(targets)
    assert mapped.q.shape == (8, 8, 6) and mapped.residual.shape == (8, 8)
    np.testing.assert_allclose(np.asarray(mapped.q), np.asarray(direct.q), atol=1e-12)
    np.testing.assert_allclose(np.asarray(mapped.residual), np.asarray(direct.residual), atol=1e-12)
    np.testing.assert_array_equal(np.asarray(mapped.converged), np.asarray(direct.converged))
    assert bool(np.all(np.asarray(direct.converged)))
    # and one target at a time (the single-target program of the tests above)
    for i, j in ((0, 0), (3, 5), (7, 2)):
        one = solver.solve(targets[i, j])
        np.testing.assert_allclose(np.asarray(one.q), np.asarray(mapped.q[i, j]), atol=1e-12)


def test_other_arm_and_mjx_path():
    robot = generic_arm()
    qs = robot.sample_configurations(20, seed=9)
    # the targets from the chain for both paths (they agree to 1e-9 m,
    # tests/kinematics/test_kinematics.py): MJX called op by op costs seconds per new batch shape
    targets = np.asarray(jaxcal.ForwardKinematics(robot, "tip", method="chain").position(qs))
    for method in ("chain", "mjx"):
        fk = jaxcal.ForwardKinematics(robot, "tip", method=method)
        # one compiled loop (no compaction phases): MJX loops compile slowly on the CPU
        res = IKSolver(fk, IKOptions(table_size=1024, compaction=False)).solve(targets)
        assert np.mean(np.asarray(res.residual) < IK_SUCCESS_M) >= 0.95, method


def test_calibrated_params_change_the_solution(solver):
    """IK through a model with a joint offset hits the target in that model."""
    fk = solver.fk
    p0 = fk.nominal_params()
    params = p0.replace(q_offset=p0.q_offset.at[1].set(0.05))
    targets = screen_targets(fk, 20, seed=5)
    res = solver.solve(targets, params=params)
    err = np.linalg.norm(np.asarray(fk.position(res.q, params)) - targets, axis=1)
    assert np.mean(err < IK_SUCCESS_M) >= 0.95


def test_validation_errors(solver):
    with pytest.raises(jaxcal.ShapeError, match=r"\(\.\.\., 3\)"):
        solver.solve(np.zeros((4, 2)))
    with pytest.raises(jaxcal.InvalidValueError, match="NaN"):
        solver.solve(np.array([0.3, np.nan, 0.1]))
    with pytest.raises(jaxcal.ShapeError, match=r"\(\.\.\., 6\)"):
        solver.solve(np.zeros(3), q_init=np.zeros(4))
    with pytest.raises(jaxcal.InvalidValueError, match="tol"):
        IKOptions(tol=0)
    with pytest.raises(jaxcal.InvalidValueError, match="rest_gain"):
        IKOptions(rest_gain=2.0)
    with pytest.raises(jaxcal.InvalidValueError, match="outside the joint limits"):
        IKSolver(solver.fk, rest_q=np.full(6, 10.0))


def test_arm_limits_give_goals_the_arm_accepts():
    from jaxcal.backends.twin import TwinProfile, make_twin

    arm, _ = make_twin(TwinProfile.nominal())
    fk = jaxcal.ForwardKinematics(jaxcal.load_nico())
    solver = IKSolver(fk, limits=(arm.lower, arm.upper))
    q = np.asarray(solver.solve(screen_targets(fk, 200, seed=8)).q, dtype=float)
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    with pytest.raises(jaxcal.ShapeError, match="limits"):
        IKSolver(fk, limits=(arm.lower[:5], arm.upper))
