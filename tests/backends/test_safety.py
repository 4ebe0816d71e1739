"""Safety at the driver boundary: whatever goal a model or a user asks for (inside or far outside
the joint limits, NaN, inf, any duration) and whatever the bus does meanwhile (dropped,
corrupted and rejected packets), no goal outside the arm's joint limits and no speed above its
speed limits is ever written to the bus, and a legal goal does get there. Property-tested with
hypothesis against the real dynamixel_sdk on the virtual bus: every goal is classified by the
test itself (from the arm's limits and the servos' own registers, not through the driver), a
goal it calls illegal must be refused with LimitError before any goal packet is sent, a legal
one must be accepted (without faults) and must arrive; every goal and speed packet the servos
received is decoded and checked, and the violations are counted (asserted zero)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from jaxcal.backends.dynamixel import (
    DynamixelArm,
    KinematicServos,
    VirtualBus,
    table_for,
)
from jaxcal.errors import HardwareError, LimitError
from jaxcal.robot.servo_table import MotorConfig

CFG = MotorConfig.default()
TIME_SCALE = 40.0  # a 1 s move takes 25 ms of wall time
TICK = np.abs(CFG.ticks_to_joints(np.full(6, 2049)) - CFG.ticks_to_joints(np.full(6, 2048)))
# a goal this close (relative to the joint's range, or to the speed limit) to a limit is
# ambiguous: float rounding in the driver may put it either side
REL = 1e-6
# simulated seconds that bring every move to its end: the slowest is 8 s long (the longest
# duration drawn), up to 1.5 x that when a joint's speed rounds down to a whole speed unit
# (1.49 -> 1), or a hold after a servo error at a quarter of the speed limit over a whole range
# (4 x 3.14 / 1.1 = 11.4 s)
SETTLE_SIM_S = 60.0


@pytest.fixture(scope="module")
def vbus():
    with VirtualBus(KinematicServos.from_config(CFG), time_scale=TIME_SCALE) as bus:
        yield bus


def _packets(log, protocol: float) -> list[dict[int, dict[str, int]]]:
    """Per WRITE / SYNC_WRITE packet that writes a goal position or a goal speed: servo id ->
    {"goal": ticks, "speed": units}, the registers it writes only."""
    t = table_for(protocol)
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
        packet = {}
        for dxl_id, (addr, data) in blocks.items():
            for reg, what in ((t.goal_position, "goal"), (t.goal_speed, "speed")):
                lo = reg.address - addr
                if lo < 0 or lo + reg.size > len(data):
                    continue  # the packet does not write this register
                value = int.from_bytes(data[lo : lo + reg.size], "little")
                packet.setdefault(dxl_id, {})[what] = value
        if packet:
            out.append(packet)
    return out


def _violations(log, arm: DynamixelArm, protocol: float) -> list[str]:
    """Every goal position and goal speed in the bus's WRITE and SYNC_WRITE packets, decoded to
    joint space and checked against the arm's limits (one tick and one speed unit of rounding
    allowed)."""
    t = table_for(protocol)
    scale = np.asarray(CFG.deg_scales, float)
    unit = t.units_to_rad_s(1) / scale  # one speed unit in joint space [rad/s]
    out = []
    for packet in _packets(log, protocol):
        for dxl_id, values in packet.items():
            if dxl_id not in CFG.ids:
                continue
            j = CFG.ids.index(dxl_id)
            if "goal" in values:
                ticks = np.full(6, 2048)
                ticks[j] = values["goal"]
                q = CFG.ticks_to_joints(ticks)[j]
                if not (arm.lower[j] - TICK[j] <= q <= arm.upper[j] + TICK[j]):
                    out.append(f"{CFG.joints[j]} goal {q:.4f} rad")
            if "speed" in values:
                speed = t.units_to_rad_s(values["speed"]) / scale[j]
                if not speed <= arm.max_speed[j] + unit[j]:
                    out.append(f"{CFG.joints[j]} speed {speed:.3f} rad/s")
    return out


def _predict(arm: DynamixelArm, goal: np.ndarray, duration: float, q_from: np.ndarray) -> str:
    """The test's own verdict on a move from ``q_from``, from the arm's limits alone: "outside"
    (not finite, or outside the joint limits: refused before the bus is used), "too fast" (speed
    ``|goal - q_from| / duration`` above the limit: refused after one read), "valid", or
    "ambiguous" (within ``REL`` of a limit)."""
    if not np.all(np.isfinite(goal)):
        return "outside"
    margin = REL * (arm.upper - arm.lower)
    if np.any((goal < arm.lower - margin) | (goal > arm.upper + margin)):
        return "outside"
    speed = np.abs(goal - q_from) / duration
    if np.any(speed > arm.max_speed * (1 + REL)):
        return "too fast"
    near_limit = np.any((goal < arm.lower + margin) | (goal > arm.upper - margin))
    if near_limit or np.any(speed > arm.max_speed * (1 - REL)):
        return "ambiguous"
    return "valid"


def _at_rest(vbus) -> np.ndarray:
    """The present joint angles once no servo moves, read from the servos' registers: not
    through the driver, so these reads neither use up injected faults nor trust the code under
    test. A move that ended in a bus error may still be under way: the model is advanced (in
    simulated time, no waiting) to its end first."""
    vbus.advance(SETTLE_SIM_S)
    assert [vbus.read_register(i, "moving") for i in CFG.ids] == [0] * 6
    return CFG.ticks_to_joints(
        np.array([vbus.read_register(i, "present_position") for i in CFG.ids])
    )


def _move_and_check(vbus, arm: DynamixelArm, goal, duration: float, faulty: bool, log: list):
    """One ``move_to``, judged against the test's prediction (appends the bus's log to ``log``);
    returns (prediction, outcome: "accepted" or the exception's class name)."""
    goal = np.asarray(goal, float)
    q_from = _at_rest(vbus)  # what the driver reads next: the arm stands still
    predicted = _predict(arm, goal, duration, q_from)
    log.extend(vbus.log(clear=True))
    hardware = False
    try:
        arm.move_to(goal, duration)
        outcome = "accepted"
    except (LimitError, HardwareError) as exc:  # anything else fails the test
        outcome = type(exc).__name__
        hardware = isinstance(exc, HardwareError)
    new = vbus.log(clear=True)
    log.extend(new)
    goal_packets = [p for p in _packets(new, arm.protocol) if any("goal" in v for v in p.values())]
    what = f"{predicted} goal {goal.tolist()} in {duration} s from {q_from.tolist()}: {outcome}"
    if outcome == "LimitError":  # refused: no goal reached the bus (also for ambiguous ones)
        assert goal_packets == [], what
    if predicted in ("outside", "too fast"):
        # with faults, the read of the present position before the speed check may fail first
        may_fail_first = predicted == "too fast" and faulty
        assert outcome == "LimitError" or (may_fail_first and hardware), what
        assert goal_packets == [], what
    elif predicted == "valid":
        assert outcome == "accepted" or (faulty and hardware), what
    if outcome == "accepted":  # the goal arrived: the servos' registers and the last packet
        ticks = [vbus.read_register(i, "goal_position") for i in CFG.ids]
        assert np.all(np.abs(CFG.ticks_to_joints(np.array(ticks)) - goal) <= TICK), what
        assert goal_packets, what
        last = [goal_packets[-1][i]["goal"] for i in CFG.ids]
        assert np.all(np.abs(CFG.ticks_to_joints(np.array(last)) - goal) <= TICK), what
    return predicted, outcome


def _open(vbus, protocol: float) -> DynamixelArm:
    vbus.reset(
        servos=KinematicServos.from_config(CFG, protocol), protocol=protocol, time_scale=TIME_SCALE
    )
    arm = DynamixelArm(vbus.port, CFG, protocol=protocol, settle_s=0.02, timeout_margin_s=0.3)
    try:
        arm.set_torque(True)
    except BaseException:
        arm.close()
        raise
    return arm


def _goal(arm: DynamixelArm, fractions) -> np.ndarray:
    """A goal from fractions of each joint's range about its middle."""
    mid, half = (arm.lower + arm.upper) / 2, (arm.upper - arm.lower) / 2
    return mid + np.asarray(fractions, float) * half


# a goal: fractions of each joint's range about its middle; most inside, some with one joint far
# out or not a number at all
_NOT_A_GOAL = [np.nan, np.inf, 1e6]
_inside = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)
_bad = st.tuples(
    _inside,
    st.integers(0, 5),
    st.one_of(st.floats(1.0, 3.0), st.floats(-3.0, -1.0), st.sampled_from(_NOT_A_GOAL)),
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
    log = []
    arm = _open(vbus, protocol)
    try:
        corrupt, drop, reject = faults
        vbus.inject(corrupt=corrupt, drop=drop, reject=reject)
        faulty = faults != (0, 0, 0)
        for fractions, duration in goals:
            predicted, outcome = _move_and_check(
                vbus, arm, _goal(arm, fractions), duration, faulty, log
            )
            event(f"{predicted}: {outcome}")
    finally:
        arm.close()
    assert _violations(log, arm, protocol) == []


@pytest.mark.parametrize("protocol", [1.0, 2.0], ids=["P1.0", "P2.0"])
def test_the_predicted_share_of_goals_is_accepted(vbus, protocol):
    """No faults, goals drawn (seeded) as the property above draws them: every goal the test
    predicts valid is accepted and arrives, every other one is refused, and both kinds are a
    good part of the draw (the property above cannot pass by refusing everything)."""
    rng = np.random.default_rng(27)
    n, log, seen = 40, [], {"valid": 0, "outside": 0, "too fast": 0, "ambiguous": 0}
    accepted = 0
    arm = _open(vbus, protocol)
    try:
        for _ in range(n):
            fractions = rng.uniform(-1.0, 1.0, 6)
            if rng.integers(3) == 2:  # one joint far out or not a number, as _bad
                far = (rng.uniform(1.0, 3.0), rng.uniform(-3.0, -1.0), rng.choice(_NOT_A_GOAL))
                fractions[rng.integers(6)] = far[rng.integers(3)]
            duration = rng.uniform(2.0, 8.0) if rng.integers(3) < 2 else rng.uniform(0.005, 0.3)
            predicted, outcome = _move_and_check(
                vbus, arm, _goal(arm, fractions), duration, False, log
            )
            seen[predicted] += 1
            accepted += outcome == "accepted"
    finally:
        arm.close()
    assert seen["ambiguous"] == 0  # continuous draws do not land on a limit
    assert accepted == seen["valid"]
    # both kinds are a good part of the draw: this distribution, classified without a bus (2e5
    # draws), is 44 % valid, 33 % outside, 23 % too fast; the bounds are 2-2.5 standard
    # deviations of a 40-goal draw (this one is seeded)
    assert 0.25 * n <= seen["valid"] <= 0.65 * n, seen
    assert seen["outside"] >= 0.15 * n and seen["too fast"] >= 0.1 * n, seen
    assert _violations(log, arm, protocol) == []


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
    # a write retried after a late reply (a busy machine) is the same violation again
    found = list(dict.fromkeys(_violations(vbus.log(), arm, 1.0)))
    assert len(found) == 2, found
    assert found[0].startswith("r_elbow_y goal") and found[1].startswith("r_shoulder_z speed")
