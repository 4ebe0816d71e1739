"""The twin's fast stepping (``TwinReality._steps``: a move's steps counted ahead and run in one
loop, the deadband control in place, contacts scanned only when there are any, screen moves
checked only once armed) against a plain reference: each time step on its own, by the control
law's formula, ramps checked every 0.05 s, every contact looked at in Python, and the MJCF's
contact pairs in full (no ``[twin] unreachable_from_table`` exclusion). Both twins get the same
commands and must give the same touches (pixels and times equal, touch-down joints within
1e-9 rad) and end in the same state."""

import dataclasses

import mujoco
import numpy as np
import pytest

from jaxcal.backends.twin import TwinProfile, default_profile
from jaxcal.backends.twin.reality import DEBOUNCE_S, MoveReport, TwinReality

#: two recorded 2-s goals of the real NICO (rows 0 and 60 of nico-2d-calibration) and poses 3 cm
#: above them (``replay.approach_poses``) [rad]: both come down onto the screen
ABOVE_A = np.array([-0.0637, 0.342, 0.4439, 1.5826, 1.0534, 0.7428])
GOAL_A = np.array([-0.0269, 0.3104, 0.4433, 1.6717, 1.0734, 0.7287])
ABOVE_B = np.array([0.5615, 0.2787, 0.2604, 1.528, 0.9371, 0.7401])
GOAL_B = np.array([0.5962, 0.2532, 0.2683, 1.619, 0.9622, 0.7244])
#: the screen is bumped after the first touch, once the finger is off the glass
BUMPED = default_profile().replace(
    screen_move=[{"session": 1, "after_touches": 1, "shift_m": [0.01, -0.006], "yaw_rad": 0.02}]
)
TOL_RAD = 1e-9


class Reference(TwinReality):
    """The twin stepped plainly: what ``move`` and ``_run_until`` did before the fast path."""

    def move(self, q_goal, speeds, duration):
        speeds = np.where(speeds > 0, speeds, np.abs(q_goal - self.setpoint) / max(duration, 1e-9))
        for j in range(6):
            if q_goal[j] != self.setpoint[j]:
                self.set_goal(j, float(q_goal[j]), float(speeds[j]) if speeds[j] > 0 else np.inf)
        self._move_log = []
        contact = False
        t_limit = self.data.time + 10.0 * max(duration, 0.1) + 1.0
        while not self.ramps_done() and self.data.time < t_limit:
            contact |= self._run_until(self.data.time + 0.05)
        contact |= self._run_until(self.data.time + self.settle_s)
        log, self._move_log = tuple(self._move_log), None
        return MoveReport(
            tuple(t for t, _ in log), contact, self.data.time, tuple(q for _, q in log)
        )

    def _run_until(self, t_end):
        m, d = self.model, self.data
        touched, target = False, None
        while d.time < t_end - 1e-12:
            pending = self._pending_moves
            if (
                pending
                and self.n_touches >= pending[0].after_touches
                and d.time - self.last_contact_t > DEBOUNCE_S
            ):
                self.move_screen(pending.pop(0))
            self._k += 1
            if self.torque_on:
                if self.ramps_done():
                    target = self.to_true(self.setpoint)
                else:
                    target = self.to_true(self._ramp(np.array([[float(self._k)]]))[0][0])
                err = target - d.qpos[self.qadr]
                d.ctrl[:] = target - np.clip(err, -self.band, self.band)
            mujoco.mj_step(m, d)
            for i in range(d.ncon):
                c = d.contact[i]
                pair = {int(c.geom1), int(c.geom2)}
                if self.screen in pair and pair & self.finger and c.dist <= 0:
                    touched = True
                    if d.time - self.last_contact_t > DEBOUNCE_S:
                        self._register(c.pos.copy())
                    self.last_contact_t = d.time
                    break
        if target is not None:
            self._sync_setpoints(target)
        return touched


def _pair(profile, monkeypatch):
    fast = TwinReality(profile, seed=3)
    robot = profile.robot  # the same arm with every contact pair computed
    every_pair = dataclasses.replace(robot.twin, unreachable_from_table=())
    ref = Reference(
        TwinProfile(profile.values, dataclasses.replace(robot, twin=every_pair)), seed=3
    )
    assert fast.model.nexclude == 2 and ref.model.nexclude == 0
    return fast, ref


def _same_state(fast, ref):
    assert fast.data.time == ref.data.time and fast._k == ref._k
    np.testing.assert_allclose(fast.data.qpos, ref.data.qpos, rtol=0, atol=TOL_RAD)
    np.testing.assert_allclose(fast.data.qvel, ref.data.qvel, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(fast.read_encoder(), ref.read_encoder())
    np.testing.assert_allclose(fast.setpoint, ref.setpoint, rtol=0, atol=TOL_RAD)
    np.testing.assert_array_equal(fast.sp_speed, ref.sp_speed)
    assert fast.touches == ref.touches and fast.n_touches == ref.n_touches
    np.testing.assert_array_equal(fast.model.body_pos, ref.model.body_pos)


def _same_report(a: MoveReport, b: MoveReport):
    assert a.touches == b.touches and a.contact == b.contact and a.t_end == b.t_end
    assert len(a.touch_q) == len(b.touch_q)
    for qa, qb in zip(a.touch_q, b.touch_q):
        np.testing.assert_allclose(qa, qb, rtol=0, atol=TOL_RAD)


def _both(fast, ref, action):
    out = action(fast), action(ref)
    _same_state(fast, ref)
    return out


def _move(q, duration=2.0):
    return lambda r: r.move(q, np.abs(q - r.setpoint) / duration, duration)


def test_moves_touches_and_a_screen_bump_as_the_plain_loop(monkeypatch):
    fast, ref = _pair(BUMPED, monkeypatch)
    _same_state(fast, ref)
    reports = []
    for q in (ABOVE_A, GOAL_A, ABOVE_A, ABOVE_B, GOAL_B, ABOVE_B):
        reports.append(_both(fast, ref, _move(q)))
        _same_report(*reports[-1])
    assert len(reports[1][0].touches) == 1 and len(reports[4][0].touches) == 1  # A, then B
    assert not fast._pending_moves  # the bump happened, on both (body_pos compared)
    assert not np.array_equal(fast.model.body_pos, TwinReality(BUMPED).model.body_pos)


def test_torque_off_and_on_as_the_plain_loop(monkeypatch):
    fast, ref = _pair(default_profile(), monkeypatch)
    for q in (ABOVE_A, GOAL_A):
        _same_report(*_both(fast, ref, _move(q)))
    _both(fast, ref, lambda r: r.set_torque(False))
    _both(fast, ref, lambda r: r.hold(0.3))  # limp: the arm sags onto the glass
    _same_report(*_both(fast, ref, _move(ABOVE_B, 0.2)))  # no torque: runs to its time limit
    _both(fast, ref, lambda r: r.set_torque(True))
    for q in (ABOVE_A, GOAL_A, ABOVE_A):
        _same_report(*_both(fast, ref, _move(q)))


def test_goals_in_odd_chunks_of_time_as_the_plain_loop(monkeypatch):
    """Set-points given per servo and time advanced in small uneven chunks, as the virtual bus
    of ``jaxcal twin serve`` does (``TwinServos``)."""
    fast, ref = _pair(default_profile(), monkeypatch)
    for q in (ABOVE_A, GOAL_A, ABOVE_B):
        for r in (fast, ref):
            for j in range(6):
                r.set_goal(j, float(q[j]), abs(q[j] - r.setpoint[j]) / 1.5 + 1e-3)
        for chunk in [0.013, 0.0071, 0.002, 0.05] * 12:
            assert _both(fast, ref, lambda r, c=chunk: r.advance(c)) in ((True, True), (False,) * 2)
        _both(fast, ref, lambda r: r.advance(1.0))
    assert fast.touches, "the finger came down on the screen"


@pytest.mark.parametrize("seed", range(3))
def test_bodies_left_out_of_table_contacts_never_come_near_it(seed):
    """The exclusion changes no contact: at any joint angles within the limits and any body
    offsets of a profile (<= 0.02 m a coordinate, here the worst), the lowest point of every
    geom of the description's ``[twin] unreachable_from_table`` stays 0.1 m above the table's
    top."""
    rng = np.random.default_rng(seed)
    profile = default_profile()
    twin = profile.robot.twin
    worst = {b: [float(x) for x in rng.uniform(-0.02, 0.02, 2)] + [-0.02] for b in twin.bodies}
    m = TwinReality._build(profile.replace(geometry={"body_offset_m": worst}))
    d = mujoco.MjData(m)
    table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
    top = m.geom_pos[table][2] + m.geom_size[table][2]
    bodies = [
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in twin.unreachable_from_table
    ]
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    assert len(geoms) == 2 and all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in geoms)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    for _ in range(2000):
        d.qpos[: m.njnt] = rng.uniform(lo, hi)
        mujoco.mj_kinematics(m, d)
        for g in geoms:
            axis_z = abs(d.geom_xmat[g].reshape(3, 3)[2, 2])
            lowest = d.geom_xpos[g][2] - axis_z * m.geom_size[g][1] - m.geom_size[g][0]
            assert lowest > top + 0.1
