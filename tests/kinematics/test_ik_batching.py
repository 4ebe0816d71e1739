"""Concrete batches in few compiled shapes: IK and FK compile once per shape class (not per batch
size, with or without ``q_init``), and the padding leaves every target's result unchanged (same
iterations, same solution, whatever the padding rows hold)."""

import contextlib

import jax
import numpy as np
import pytest

import jaxcal
from jaxcal.bench.kinematics import screen_targets
from jaxcal.kinematics.batching import batch_class
from jaxcal.kinematics.ik import IKOptions, IKSolver

_COMPILED = ("/jax/core/compile/backend_compile_duration",)
_CACHED = ("/jax/compilation_cache/cache_hits",)  # a new program, found in the disk cache
_events: list[str] = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: _events.append(event) if event in _COMPILED else None
)
jax.monitoring.register_event_listener(
    lambda event, **kw: _events.append(event) if event in _CACHED else None
)


@contextlib.contextmanager
def new_programs():
    """Counts the executables made in the block (compiled, or taken from the disk cache)."""
    seen = []
    start = len(_events)
    yield seen
    seen.extend(_events[start:])


@pytest.fixture(scope="module")
def fk():
    return jaxcal.ForwardKinematics(jaxcal.load_nico())


@pytest.fixture(scope="module")
def targets(fk):
    t = screen_targets(fk, 120, seed=21)
    far = np.random.default_rng(21).normal(0.0, 0.2, (40, 3))
    t[::3] += far  # a third of them unreachable or hard: the compaction phases matter
    return t


def test_shape_classes():
    sizes = (1, 2, 16, 17, 128, 129, 1024, 1025, 1296)
    assert [batch_class(n) for n in sizes] == [1, 16, 16, 32, 128, 256, 1024, 2048, 2048]
    assert [batch_class(n, fine=True) for n in sizes[:3]] == [16, 16, 16]


def test_ik_and_fk_compile_once_per_shape_class(fk, targets):
    # options no other test uses: the programs are this test's own
    solver = IKSolver(fk, IKOptions(max_iters=40, rest_gain=0.05), rest_q=fk.robot.keyframe("home"))
    q0 = fk.robot.sample_configurations(len(targets), seed=22)
    for n in (20, 100):  # compiles the 32- and the 128-row class
        solver.solve(targets[:n], q_init=q0[:n])
        fk.position(q0[:n])
        fk.position_and_jacobian(q0[:n])
    with new_programs() as seen:
        for n in (17, 25, 32, 65, 100, 128):
            solver.solve(targets[:n], q_init=q0[:n])
            solver.solve(targets[:n])  # no q_init: the same program
            solver.solve(targets[:n].reshape(-1, 1, 3), q_init=q0[0])  # other shapes, broadcast
            fk.position(q0[:n])
            fk.position_and_jacobian(q0[:n])
    assert not seen, seen


def _unpadded(solver, t, q0=None):
    """The solve of exactly these rows (the traced path: no padding)."""
    if q0 is None:
        return jax.jit(lambda x: solver.solve(x))(t)
    return jax.jit(lambda x, q: solver.solve(x, q_init=q))(t, q0)


#: (null-space pull, batch size, start given): one size per padding class, with and without
#: starts (each case compiles its own unpadded program: a few seconds each)
PADDING_CASES = [(False, 5, True), (False, 37, False), (False, 120, True), (True, 37, True)]


@pytest.mark.parametrize(("rest", "n", "start"), PADDING_CASES)
def test_padding_leaves_each_targets_result_unchanged(fk, targets, rest, n, start):
    kw = dict(rest_q=fk.robot.keyframe("home")) if rest else {}
    solver = IKSolver(fk, IKOptions(rest_gain=0.05 if rest else 0.0), **kw)
    q0 = fk.robot.sample_configurations(len(targets), seed=23)
    for qi in (q0[:n] if start else None,):
        t = targets[:n]
        padded = solver.solve(t, q_init=qi)  # a concrete batch: padded to its class
        plain = _unpadded(solver, t, qi)
        # the compaction continues the same targets: same iterations and outcome per target
        np.testing.assert_array_equal(np.asarray(padded.iterations), np.asarray(plain.iterations))
        np.testing.assert_array_equal(np.asarray(padded.converged), np.asarray(plain.converged))
        ok = np.asarray(plain.converged)
        # another batch size is another compiled program: equal to rounding
        np.testing.assert_allclose(np.asarray(padded.q)[ok], np.asarray(plain.q)[ok], atol=1e-12)
        np.testing.assert_allclose(
            np.asarray(padded.residual), np.asarray(plain.residual), rtol=1e-9, atol=1e-12
        )


def test_padding_rows_cannot_touch_the_real_ones(fk, targets):
    """The same compiled program with other values in the padding rows (far targets, other
    starts) gives the real rows' results bit for bit."""
    solver = IKSolver(fk)
    n, rows, nj = 37, batch_class(37), fk.n_joints
    rng = np.random.default_rng(24)
    grid = solver._grid(np.float64)
    base_t = np.r_[targets[:n], np.repeat(targets[:1], rows - n, axis=0)]
    q0 = fk.robot.sample_configurations(rows, seed=24)
    other_t = base_t.copy()
    other_t[n:] = rng.normal(0.0, 1.0, (rows - n, 3))
    other_q = q0.copy()
    other_q[n:] = fk.robot.sample_configurations(rows - n, seed=25)
    pad = (np.asarray(n, np.int32), np.asarray(True))
    a = solver._solve(base_t, q0, *grid, None, *pad)
    b = solver._solve(other_t, other_q, *grid, None, *pad)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x)[:n], np.asarray(y)[:n])
    assert solver.solve(targets[:n], q_init=q0[:n]).q.shape == (n, nj)


def test_alone_in_a_batch_or_padded_without_compaction(fk, targets):
    """Without compaction no result depends on the rest of the batch: a target alone (its own
    1-row class), in a batch (128-row class) and unpadded agree."""
    solver = IKSolver(fk, IKOptions(compaction=False))
    batch = solver.solve(targets[:100])
    plain = _unpadded(solver, targets[:100])
    for i in (0, 1, 7, 42, 99):
        one = solver.solve(targets[i])
        assert int(one.iterations) == int(batch.iterations[i]) == int(plain.iterations[i])
        if bool(one.converged):
            np.testing.assert_allclose(np.asarray(one.q), np.asarray(batch.q[i]), atol=1e-12)
            np.testing.assert_allclose(np.asarray(one.q), np.asarray(plain.q[i]), atol=1e-12)
