"""Safety at the driver boundary: whatever goal a model or a user asks for (inside or far outside
the joint limits, NaN, inf, any duration) and whatever the bus does meanwhile (dropped,
corrupted and rejected packets), no goal outside the arm's joint limits and no speed above its
speed limits is ever written to the bus. Property-tested with hypothesis against the real
dynamixel_sdk on the virtual bus; every goal and speed packet the servos received is decoded
and checked, and the violations are counted (asserted zero)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from jaxcal.backends.dynamixel import (
    DynamixelArm,
    KinematicServos,
    MotorConfig,
    VirtualBus,
    table_for,
)
from jaxcal.errors import JaxcalError

CFG = MotorConfig.default()
TIME_SCALE = 40.0  # a 1 s move takes 25 ms of wall time


@pytest.fixture(scope="module")
def vbus():
    with VirtualBus(KinematicServos.from_config(CFG), time_scale=TIME_SCALE) as bus:
        yield bus


def _violations(log, arm: DynamixelArm, protocol: float) -> list[str]:
    """Every goal position and goal speed in the bus's WRITE and SYNC_WRITE packets, decoded to
    joint space and checked against the arm's limits (one tick and one speed unit of rounding
    allowed)."""
    t = table_for(protocol)
    tick = np.abs(CFG.ticks_to_joints(np.full(6, 2049)) - CFG.ticks_to_joints(np.full(6, 2048)))
    scale = np.asarray(CFG.deg_scales, float)
    unit = t.units_to_rad_s(1) / scale  # one speed unit in joint space [rad/s]
    out = []
    for ins in log:
        if ins.name == "SYNC_WRITE":
            start, _, data = ins.sync_write()
            blocks = {i: (start, d) for i, d in data.items()}
        elif ins.name == "WRITE":
            w = 1 if protocol == 1.0 else 2
            blocks = {ins.id: (ins.address(), ins.params[w:])}
        else:
            continue
        for dxl_id, (addr, data) in blocks.items():
            if dxl_id not in CFG.ids:
                continue
            j = CFG.ids.index(dxl_id)
            regs = ((t.goal_position, "goal"), (t.goal_speed, "speed"))
            for reg, what in regs:
                lo = reg.address - addr
                if lo < 0 or lo + reg.size > len(data):
                    continue  # the packet does not write this register
                value = int.from_bytes(data[lo : lo + reg.size], "little")
                if what == "goal":
                    ticks = np.full(6, 2048)
                    ticks[j] = value
                    q = CFG.ticks_to_joints(ticks)[j]
                    if not (arm.lower[j] - tick[j] <= q <= arm.upper[j] + tick[j]):
                        out.append(f"{CFG.joints[j]} goal {q:.4f} rad")
                else:
                    speed = t.units_to_rad_s(value) / scale[j]
                    if not speed <= arm.max_speed[j] + unit[j]:
                        out.append(f"{CFG.joints[j]} speed {speed:.3f} rad/s")
    return out


# a goal: fractions of each joint's range about its middle; most inside, some with one joint far
# out or not a number at all
_inside = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)
_bad = st.tuples(
    _inside,
    st.integers(0, 5),
    st.one_of(st.floats(1.0, 3.0), st.floats(-3.0, -1.0), st.sampled_from([np.nan, np.inf, 1e6])),
).map(lambda a: [*a[0][: a[1]], a[2], *a[0][a[1] + 1 :]])


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,  # the same examples on every run
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    protocol=st.sampled_from([1.0, 2.0]),
    goals=st.lists(
        st.tuples(
            st.one_of(_inside, _inside, _bad),
            st.one_of(st.floats(2.0, 8.0), st.floats(2.0, 8.0), st.floats(0.005, 0.3)),
        ),
        min_size=1,
        max_size=3,
    ),
    faults=st.tuples(st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)),
)
def test_no_goal_outside_the_limits_and_no_speed_above_them_reaches_the_bus(
    vbus, protocol, goals, faults
):
    vbus.reset(
        servos=KinematicServos.from_config(CFG, protocol), protocol=protocol, time_scale=TIME_SCALE
    )
    sent = refused = 0
    arm = DynamixelArm(vbus.port, CFG, protocol=protocol, settle_s=0.02, timeout_margin_s=0.3)
    try:
        arm.set_torque(True)
        corrupt, drop, reject = faults
        vbus.inject(corrupt=corrupt, drop=drop, reject=reject)
        mid, half = (arm.lower + arm.upper) / 2, (arm.upper - arm.lower) / 2
        for fractions, duration in goals:
            goal = mid + np.asarray(fractions, float) * half
            try:
                arm.move_to(goal, duration)
                sent += 1
            except JaxcalError as exc:  # refused (limits, speed, NaN) or a bus error: both fine
                refused += 1
                event(f"refused: {type(exc).__name__}")
    except JaxcalError:
        refused += 1  # the faults took the bus down while opening: nothing can have moved
    finally:
        arm.close()
    assert sent + refused >= 1
    event(f"moves sent: {min(sent, 2)}+" if sent >= 2 else f"moves sent: {sent}")
    assert _violations(vbus.log(), arm, protocol) == []


def test_the_checker_sees_goals_and_speeds_outside_the_limits(vbus):
    """The property above can fail: a goal outside the limits and a speed above them, written
    past the driver's checks (straight through its bus client), are both counted."""
    vbus.reset(servos=KinematicServos.from_config(CFG, 1.0), protocol=1.0, time_scale=TIME_SCALE)
    arm = DynamixelArm(vbus.port, CFG, protocol=1.0, settle_s=0.02, timeout_margin_s=0.3)
    t = table_for(1.0)
    try:
        ticks = CFG.joints_to_ticks(arm.read_joints())
        lo, hi = CFG.tick_limits()
        beyond = hi[3] + 40 if hi[3] + 40 <= 4095 else lo[3] - 40
        arm.bus.write(CFG.ids[3], t.goal_position, int(beyond))
        arm.bus.write(CFG.ids[0], t.goal_speed, t.speed_max_units)  # about 12 rad/s
        assert 0 <= ticks[3] <= 4095
    finally:
        arm.close()
    found = _violations(vbus.log(), arm, 1.0)
    assert len(found) == 2, found
    assert found[0].startswith("r_elbow_y goal") and found[1].startswith("r_shoulder_z speed")
