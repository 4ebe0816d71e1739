"""The continuous-posture IK (``jaxcal.kinematics.ik_posture``, the procedure's default through
``FingerReach``): its hand clearance equals MuJoCo's geometry, its solutions reach the target
finger-down, they are stationary points of the secondary task on the self-motion manifold, they
move continuously along a line over the screen where the earlier solver jumps, a pointing tool
(the WidowX) stays within its tilt, and the earlier solver stays selectable by name."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.errors import InvalidValueError
from jaxcal.kinematics.ik_posture import PostureOptions
from jaxcal.kinematics.reach import IK_METHODS, WORKSPACE_TOL_M, hand_clearance, reach_for
from jaxcal.robot.description import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame


@pytest.fixture(scope="module")
def nico():
    desc = load_robot("nico-right")
    robot = desc.model()
    return desc, robot, reach_for(robot, desc)


def _line(desc, n=240, height=0.0, span=(0.05, 0.95), row=0.65):
    """``n`` targets on a line along the screen's x over ``span`` of it, at ``row`` of its
    height, ``height`` above the glass."""
    frame = nominal_screen_frame(desc)
    w, h = frame.resolution_px
    s = np.linspace(*span, n)
    return frame.to_sim(np.c_[s * w, np.full(n, row * h)]) + height * frame.normal


def test_the_clearance_in_jax_equals_mujocos_geometry(nico):
    desc, robot, reach = nico
    ik = reach.posture_ik
    q = np.clip(robot.sample_configurations(20, seed=3), ik.lower, ik.upper)
    want = hand_clearance(robot, q, *reach.hand)
    assert ik._one_pass  # NICO's hand geoms all lie on the fingertip's chain
    chain = reach.fk.chain
    for one_pass in (False, True):  # each geom's own FK, and one pass of the tool's chain

        def clearance(x, one_pass=one_pass):
            poses = chain.body_poses(x, ik._params) if one_pass else None
            zp = ik._pad.z(x, ik._params, poses)
            return jnp.min(jnp.stack([g.z(x, ik._params, poses) - zp for g in ik._clear]))

        got = np.asarray(jax.vmap(clearance)(jnp.asarray(q)))
        np.testing.assert_allclose(got, want, atol=2e-6)


def test_solutions_reach_finger_down_and_are_stationary_on_the_self_motion_manifold(nico):
    desc, robot, reach = nico
    pts = _line(desc, 24)
    q, res = reach.solve_glass(pts)
    assert np.all(res < WORKSPACE_TOL_M) and np.all(reach.finger_lowest(q))
    assert np.all((q >= reach.solver.lower) & (q <= reach.solver.upper))
    ik = reach.posture_ik
    # the secondary objective's gradient has no component along the free joints' null space
    for qk in q[::6]:
        qk = jnp.asarray(qk)
        e = ik._secondary(qk, ik._params)
        grad = np.asarray(jax.jacfwd(ik._secondary)(qk, ik._params).T @ e)
        J = np.asarray(reach.fk.position_and_jacobian(np.asarray(qk))[1])
        free = ~np.isclose(np.asarray(qk), ik.lower, atol=1e-6) & ~np.isclose(
            np.asarray(qk), ik.upper, atol=1e-6
        )
        Jf = J[:, free]
        N = np.eye(free.sum()) - np.linalg.pinv(Jf) @ Jf
        assert np.linalg.norm(N @ grad[free]) < 0.02 * max(np.linalg.norm(grad), 1e-3)


def test_the_posture_moves_continuously_along_a_line_where_the_earlier_solver_jumps(nico):
    desc, robot, reach = nico
    pts = _line(desc, 240, height=0.01)  # 240 targets 1.8 mm apart
    step_mm = 1e3 * np.linalg.norm(pts[1] - pts[0])
    q, res = reach.solve_glass(pts)
    ok = reach.reached(q, res)
    assert ok.all()
    both = ok[1:] & ok[:-1]
    jump = np.degrees(np.abs(np.diff(q, axis=0))).max(axis=1)[both]
    assert jump.max() / step_mm < 2.0  # degrees per mm
    old = reach_for(robot, desc, ik="starts")
    q_s, res_s = old.solve_glass(pts)
    ok_s = old.reached(q_s, res_s)
    both_s = ok_s[1:] & ok_s[:-1]
    assert np.degrees(np.abs(np.diff(q_s, axis=0))).max(axis=1)[both_s].max() > 5.0


@pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")
def test_a_pointing_tool_stays_within_its_tilt():
    desc = load_robot("wx250s")
    robot = desc.model()
    reach = reach_for(robot, desc)
    frame = nominal_screen_frame(desc)
    rng = np.random.default_rng(0)
    px = rng.uniform(0.1, 0.9, (40, 2)) * frame.resolution_px
    q, res = reach.solve_glass(frame.to_sim(px))
    assert np.all(res < WORKSPACE_TOL_M)
    assert np.all(reach.finger_lowest(q))  # within the tool's max_tilt_deg


def test_the_solver_is_chosen_by_name_and_a_wrong_name_lists_the_choices(nico):
    desc, robot, reach = nico
    assert reach.ik == IK_METHODS[0] == "posture"
    assert reach_for(robot, desc, ik="starts").ik == "starts"
    with pytest.raises(InvalidValueError, match="posture\\+starts"):
        reach_for(robot, desc, ik="nearest")
    with pytest.raises(InvalidValueError, match="polish_iters"):
        PostureOptions(iters=10, polish_iters=10)
