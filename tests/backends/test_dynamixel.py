"""DynamixelArm and the NICO motor config: conversions by hand, then the real dynamixel_sdk end to
end against the virtual bus (Protocol 1.0 and 2.0), including its error paths."""

import dataclasses
import json
import logging
import math
import time

import numpy as np
import pytest
from conftest import require_shared
from support.nico_right import JOINT_LOWER_RAD, JOINT_NAMES, JOINT_UPPER_RAD, TICK_RAD

from jaxcal.backends.dynamixel import (
    CommError,
    DynamixelArm,
    KinematicServos,
    ServoError,
    ServoFault,
    VirtualBus,
    table_for,
)
from jaxcal.errors import HardwareError, InvalidValueError, LimitError
from jaxcal.paths import shared_path
from jaxcal.robot import load_robot
from jaxcal.robot.motor import Motor
from jaxcal.robot.servo_table import MotorConfig

CFG = MotorConfig.default()
TIME_SCALE = 20.0  # a 1 s move takes 50 ms of wall time


# -- conversions ----------------------------------------------------------------------------------
def test_round_trip_all_joints():
    rng = np.random.default_rng(0)
    lo, hi = CFG.joint_limits_rad()
    q = rng.uniform(lo, hi, size=(500, 6))
    back = CFG.ticks_to_joints(CFG.joints_to_ticks(q))
    assert np.all(np.abs(back - q) <= np.array(TICK_RAD) / 2 + 1e-12)
    for i, motor in enumerate(CFG.motors):  # every tick inside the limits maps back to itself
        ticks = np.full((1, 6), 2048)
        lo_t, hi_t = motor.tick_limits()
        for t in range(lo_t, hi_t + 1, 7):
            ticks[0, i] = t
            assert CFG.joints_to_ticks(CFG.ticks_to_joints(ticks))[0, i] == t


def test_elbow_straight_is_inside_the_motor_limit():
    elbow = CFG.motor("r_elbow_y")
    # NICO 180 deg, offset -136: m = (180 - 136) * +1 = 44 deg, inside [-86, 45]
    assert elbow.offset_deg == -136 and elbow.angle_limit_deg == (-86, 45)
    q = np.array([0.5, 0.5, 0.5, math.pi, 0.0, 0.0])
    ticks = CFG.joints_to_ticks(q)
    assert ticks[3] == round(2048 + 44 * 4096 / 360) == 2549
    CFG.check_ticks(ticks)
    lo, hi = CFG.joint_limits_rad()
    assert lo[3] <= math.pi <= hi[3]
    assert hi[3] == pytest.approx(math.radians(180 + 1), abs=1e-9)  # m = 45 deg = tick 2560


def test_wrist_scales_and_indirect_orientation():
    q = np.deg2rad([0, 0, 0, 90, 10, 10])
    ticks = CFG.joints_to_ticks(q)
    # wrist_z: scale 2, indirect: d = 20, m = -20 -> 2048 - 227.6 = 1820
    # wrist_x: scale 4, direct: d = 40, m = 40 -> 2048 + 455.1 = 2503
    assert ticks[4] == round(2048 - 20 * 4096 / 360) == 1820
    assert ticks[5] == round(2048 + 40 * 4096 / 360) == 2503
    direct = Motor("j", 1, "MX-64", 10.0, "direct", (-180, 180))
    indirect = dataclasses.replace(direct, orientation="indirect")
    one = MotorConfig((direct,)), MotorConfig((indirect,))
    t_d, t_i = (c.joints_to_ticks([math.radians(25)])[0] for c in one)
    assert t_d - 2048 == -(t_i - 2048) == round(35 * 4096 / 360)  # m = +-(25 + 10)


def test_tick_range_and_limits():
    with pytest.raises(InvalidValueError, match=r"0\.\.4095"):
        CFG.ticks_to_joints([2048, 2048, 2048, 2048, 2048, 4096])
    with pytest.raises(InvalidValueError, match="r_wrist_x"):
        CFG.joints_to_ticks([0.5, 0.5, 0.5, 2.0, 0.0, math.radians(45.5)])  # m = 182 deg
    with pytest.raises(LimitError, match=r"r_elbow_y \(id 5\) tick 2561"):
        CFG.check_ticks([2048, 2048, 2048, 2561, 2048, 2048])
    lo, hi = CFG.joint_limits_rad()
    # wrist_x: +-180 motor deg / 4; +180 deg is tick 4096, not encodable: tick 4095 is the limit
    assert hi[5] == pytest.approx(math.radians((4095 - 2048) * 360 / 4096 / 4), abs=1e-12)
    assert lo[5] == pytest.approx(math.radians(-180 / 4), abs=1e-12)


def test_default_config_matches_the_nico_json():
    path = require_shared(shared_path, "nico", "nico_humanoid_upper_rh7d_ukba.json")
    from_file = MotorConfig.from_json(path, JOINT_NAMES)
    assert from_file.motors == CFG.motors
    assert [s.id for s in load_robot("nico-right").servos] == list(from_file.ids)
    left = MotorConfig.from_json(path, joints=["l_elbow_y", "l_wrist_x"])
    assert left.motor("l_elbow_y").orientation == "indirect"
    assert left.motor("l_wrist_x").deg_scale == 4.0
    # l_elbow_y straight: m = -(180 - 136) = -44, inside [-45, 86]
    assert left.motors[0].tick_limits()[0] <= round(2048 - 44 * 4096 / 360)


def test_config_errors_name_the_choices(tmp_path):
    good = {"id": 1, "type": "MX-64", "offset": 0, "orientation": "direct", "angle_limit": [-9, 9]}
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"motors": {"a": good, "b": {**good, "id": 2, "type": "AX-12"}}}))
    with pytest.raises(InvalidValueError, match=r"valid choices: \['a', 'b'\]"):
        MotorConfig.from_json(path, joints=["a", "c"])
    with pytest.raises(InvalidValueError, match=r"AX-12.*MX-28.*MX-64"):
        MotorConfig.from_json(path, joints=["b"])
    with pytest.raises(InvalidValueError, match="valid choices"):
        CFG.motor("elbow")
    path.write_text(json.dumps({"motors": {"a": {**good, "orientation": "sideways"}}}))
    with pytest.raises(InvalidValueError, match="direct"):
        MotorConfig.from_json(path, joints=["a"])
    path.write_text("[]")
    with pytest.raises(InvalidValueError, match="not a NICO motor config"):
        MotorConfig.from_json(path, joints=["a"])


def test_speed_units_never_zero():
    p1, p2 = table_for(1.0), table_for(2.0)
    # 1 rad/s = 9.549 rpm -> 83.8 units of 0.114 rpm, 41.7 units of 0.229 rpm
    assert p1.speed_units(1.0) == 84 and p2.speed_units(1.0) == 42
    assert p1.speed_units(0.0) == 1 and p1.speed_units(1e3) == 1023
    assert p1.goal_block == (30, 4) and p2.goal_block == (112, 8)
    assert p1.encode_goal_block(2549, 84) == [0xF5, 0x09, 84, 0]  # goal first, then speed
    assert p2.encode_goal_block(2549, 42) == [42, 0, 0, 0, 0xF5, 0x09, 0, 0]  # speed, then goal


# -- the arm over the virtual bus -----------------------------------------------------------------
@pytest.fixture(scope="module")
def vbus():
    with VirtualBus(KinematicServos.from_config(CFG), time_scale=TIME_SCALE) as bus:
        yield bus


@dataclasses.dataclass
class Bench:
    bus: VirtualBus
    protocol: float

    @property
    def table(self):
        return table_for(self.protocol)

    def arm(self, config=CFG, **kwargs) -> DynamixelArm:
        kwargs = {"settle_s": 0.05, "timeout_margin_s": 0.5, "poll_interval_s": 0.002, **kwargs}
        return DynamixelArm(self.bus.port, config, protocol=self.protocol, **kwargs)

    def register(self, dxl_id, name):
        return self.bus.read_register(dxl_id, name)

    def writes(self):
        return [i for i in self.bus.log() if i.name in ("WRITE", "SYNC_WRITE")]


def _reset(vbus, protocol, **servo_kwargs):
    vbus.reset(
        servos=KinematicServos.from_config(CFG, protocol, **servo_kwargs),
        protocol=protocol,
        time_scale=TIME_SCALE,
    )
    return Bench(vbus, protocol)


@pytest.fixture(params=[1.0, 2.0], ids=["P1.0", "P2.0"])
def bench(vbus, request):
    return _reset(vbus, request.param)


@pytest.fixture
def p1(vbus):
    return _reset(vbus, 1.0)


def _target(arm):
    q0 = arm.read_joints()
    return q0, q0 + np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.2])


def test_open_pings_checks_models_and_configures(bench):
    with bench.arm() as arm:
        log = bench.bus.log()
        pings = [i.id for i in log if i.name == "PING"]
        assert pings == list(CFG.ids)
        model_reads = [i.id for i in log if i.name == "READ" and i.address() == 0]
        assert model_reads == list(CFG.ids)  # the model number (address 0) of every servo
        assert [bench.register(i, "return_delay") for i in CFG.ids] == [0] * 6  # was 250
        assert not arm._torque  # servos power up limp; opening does not change that
        lo, hi = CFG.joint_limits_rad()  # where KinematicServos.from_config starts
        assert np.allclose(arm.read_joints(), (lo + hi) / 2, atol=max(TICK_RAD))


def test_move_reaches_goal_in_one_sync_write_with_nicos_speeds(bench):
    with bench.arm() as arm:
        arm.set_torque(True)
        q0, q1 = _target(arm)
        bench.bus.clear_log()
        arm.move_to(q1, duration=1.0)
        goal = CFG.joints_to_ticks(q1)
        present = [bench.register(i, "present_position") for i in CFG.ids]
        assert np.all(np.abs(np.array(present) - goal) <= 2)
        assert np.allclose(arm.read_joints(), q1, atol=2 * max(TICK_RAD))

        writes = bench.writes()
        assert [w.name for w in writes] == ["SYNC_WRITE"]  # ONE packet: goals and speeds
        start, size, data = writes[0].sync_write()
        t = bench.table
        assert (start, size) == t.goal_block
        scale = CFG.deg_scales
        rpm = np.abs(q1 - q0) / 1.0 * scale * 60 / (2 * np.pi)
        expected_speed = np.clip(np.rint(rpm / t.speed_rpm_per_unit), 1, 1023)
        for m, g, s in zip(CFG.motors, goal, expected_speed):
            assert data[m.id] == bytes(t.encode_goal_block(int(g), int(s)))
        reads = {i.name for i in bench.bus.log()} - {"SYNC_WRITE"}
        assert reads == {"BULK_READ" if bench.protocol == 1.0 else "SYNC_READ"}


def test_joint_that_does_not_move_gets_speed_one_not_zero(p1):
    with p1.arm() as arm:
        arm.set_torque(True)
        q0 = arm.read_joints()
        q1 = q0.copy()
        q1[0] += 0.1
        p1.bus.clear_log()
        arm.move_to(q1, 0.5)
        (write,) = p1.writes()
        speeds = [d[2] | d[3] << 8 for d in write.sync_write()[2].values()]
        assert speeds[1:] == [1] * 5 and speeds[0] > 1


def test_first_move_enables_torque_holding_the_present_position(p1):
    with p1.arm() as arm:
        q0, q1 = _target(arm)
        arm.move_to(q1, 1.0)
        first, _move = [w for w in p1.writes() if w.name == "SYNC_WRITE"]
        held = [d[0] | d[1] << 8 for d in first.sync_write()[2].values()]
        assert held == list(CFG.joints_to_ticks(q0))  # goal = present before torque on
        assert [p1.register(i, "torque_enable") for i in CFG.ids] == [1] * 6


def test_teach_mode_turns_torque_off_and_back_on_without_a_jump(bench):
    with bench.arm() as arm:
        arm.set_torque(True)
        with arm.teach():
            assert [bench.register(i, "torque_enable") for i in CFG.ids] == [0] * 6
            bench.bus.call_model("set_present", 5, 2300)  # the user bends the elbow
            guided = arm.read_joints()
            assert CFG.joints_to_ticks(guided)[3] == 2300
        assert [bench.register(i, "torque_enable") for i in CFG.ids] == [1] * 6
        assert bench.register(5, "goal_position") == 2300
        time.sleep(0.05)  # 1 s simulated: nothing moves
        assert np.allclose(arm.read_joints(), guided)


def test_limits_refuse_before_anything_is_sent(bench):
    with bench.arm() as arm:
        arm.set_torque(True)
        q0 = arm.read_joints()
        bench.bus.clear_log()
        outside = q0.copy()
        outside[3] = arm.upper[3] + 0.01
        with pytest.raises(LimitError, match="r_elbow_y"):
            arm.move_to(outside, 2.0)
        assert bench.bus.log() == []  # nothing at all on the bus
        fast = q0.copy()
        fast[0] += 0.5
        with pytest.raises(LimitError, match="too fast"):
            arm.move_to(fast, 0.1)  # 5 rad/s > 2.2
        assert bench.writes() == []  # the current position was read, nothing written


def test_arm_limits_are_the_known_limits_within_the_motor_limits(p1):
    with p1.arm() as arm:
        cfg_lo, cfg_hi = CFG.joint_limits_rad()
        assert np.all(arm.lower >= cfg_lo) and np.all(arm.upper <= cfg_hi)
        assert np.all(arm.lower >= JOINT_LOWER_RAD) and np.all(arm.upper <= JOINT_UPPER_RAD)
        # every known limit is a commandable tick (0..4095; +180 motor deg is not)
        for limits in (JOINT_LOWER_RAD, JOINT_UPPER_RAD):
            ticks = CFG.joints_to_ticks(np.asarray(limits))
            assert np.all((ticks >= 0) & (ticks <= 4095))
        assert arm.joint_names == JOINT_NAMES


def test_a_servo_that_stops_short_ends_the_move_without_error(vbus, caplog):
    bench = _reset(vbus, 1.0, offset_ticks={5: -40})  # the elbow sags 40 ticks under load
    with bench.arm() as arm:
        arm.set_torque(True)
        q1 = arm.read_joints() + np.array([0.1, 0.1, 0.1, 0.2, 0.1, 0.05])
        caplog.clear()
        t0 = time.monotonic()
        with caplog.at_level(logging.INFO, logger="jaxcal.backends.dynamixel"):
            arm.move_to(q1, 0.2)  # ends once 0.2 s (duration) passed and nothing moved for 0.05
        # a lower bound only: the driver waits at least the duration before it calls a joint
        # stopped; that it ended as stopped (not at the timeout, 0.5 s later) says its log
        assert time.monotonic() - t0 >= 0.2
        ended = [r.getMessage() for r in caplog.records if r.name == "jaxcal.backends.dynamixel"]
        assert ended == ["move ended short of the goal by [0, 0, 0, 40, 0, 0] ticks (stopped)"]
        short = CFG.joints_to_ticks(arm.read_joints()) - CFG.joints_to_ticks(q1)
        assert short[3] == -40 and np.all(short[[0, 1, 2, 4, 5]] == 0)


def test_close_releases_the_port(bench):
    with bench.arm() as arm:
        assert bench.bus.slave_held()
    assert not arm.bus.is_open and not bench.bus.slave_held()
    with pytest.raises(HardwareError, match="closed"):
        arm.read_joints()


# -- faults ---------------------------------------------------------------------------------------
def test_corrupted_and_dropped_replies_are_retried(bench):
    with bench.arm() as arm:
        q = arm.read_joints()
        bench.bus.clear_log()
        bench.bus.inject(corrupt=2, ids=[5])
        assert np.array_equal(arm.read_joints(), q)
        group = "BULK_READ" if bench.protocol == 1.0 else "SYNC_READ"
        assert [i.name for i in bench.bus.log()] == [group] * 3
        bench.bus.inject(drop=1)
        assert np.array_equal(arm.read_joints(), q)


def test_instructions_corrupted_on_the_way_are_retried(bench):
    bench.bus.inject(reject=3)  # the first pings arrive garbled: the servo says so, we resend
    with bench.arm() as arm:
        arm.read_joints()
    bad = [i for i in bench.bus.log() if i.name == "PING"][:4]
    assert [i.id for i in bad] == [21] * 4


def test_persistent_corruption_names_the_servo_and_the_port_closes(bench):
    with pytest.raises(CommError, match=r"servo id 5 \(r_elbow_y\).*4 attempts") as err:
        with bench.arm() as arm:
            bench.bus.inject(corrupt=1000, ids=[5])
            arm.read_joints()
    assert err.value.dxl_id == 5
    assert not arm.bus.is_open and not bench.bus.slave_held()


@pytest.mark.parametrize(
    "fault, name", [(ServoFault.OVERLOAD, "overload"), (ServoFault.OVERHEATING, "overheating")]
)
def test_a_shutdown_fault_leaves_that_servo_limp_and_the_others_holding(bench, fault, name):
    """Overload: its own alarm cut its torque (the driver writes none); overheating: the driver
    switches it off to cool. Either way every goal becomes where the servo is."""
    with bench.arm() as arm:
        arm.set_torque(True)
        _, q1 = _target(arm)
        bench.bus.set_error_bits(3, fault)
        bench.bus.clear_log()
        with pytest.raises(ServoError, match=rf"servo id 3 \(r_arm_x\).*{name}") as err:
            arm.move_to(q1, 1.0)
        assert err.value.dxl_id == 3 and err.value.shutdown
        torque = {i: bench.register(i, "torque_enable") for i in CFG.ids}
        assert torque == {i: int(i != 3) for i in CFG.ids}  # the rest of the arm holds
        writes = bench.writes()
        holds = [w for w in writes if w.name == "SYNC_WRITE"]
        assert holds and writes.index(holds[-1]) >= len(writes) - 2  # goals = where it is
        present = {i: bench.register(i, "present_position") for i in CFG.ids}
        goal = {i: bench.register(i, "goal_position") for i in CFG.ids}
        assert all(abs(goal[i] - present[i]) <= 2 for i in CFG.ids), (goal, present)
        torque_writes = [w.params[-1] for w in writes if w.name == "WRITE" and w.id == 3]
        assert torque_writes == ([0] if fault == ServoFault.OVERHEATING else [])
        assert not arm._torque  # the next move re-enables every servo first
        bench.bus.set_error_bits(3, 0)
        arm.move_to(q1, 1.0)
        assert bench.register(3, "torque_enable") == 1


def test_angle_limit_bit_raises_without_touching_torque(p1):
    with p1.arm() as arm:
        arm.set_torque(True)
        q1 = arm.read_joints()
        start = CFG.joints_to_ticks(q1)[0]
        p1.bus.write_register(21, "max_position", start + 10)  # the servo's CCW limit is tighter
        q1[0] += 0.1  # +58 ticks: within the config, beyond the servo's own limit
        with pytest.raises(ServoError, match=r"id 21 \(r_shoulder_z\).*angle limit") as err:
            arm.move_to(q1, 1.0)
        assert not err.value.shutdown
        assert [p1.register(i, "torque_enable") for i in CFG.ids] == [1] * 6


def test_wrong_model_number_is_a_clear_error_and_releases_the_port(bench):
    wrong = dataclasses.replace(
        CFG, motors=(dataclasses.replace(CFG.motors[0], type="MX-28"), *CFG.motors[1:])
    )
    number = 310 if bench.protocol == 1.0 else 311
    with pytest.raises(
        HardwareError,
        match=rf"id 21 \(r_shoulder_z\).*model number {number}.*"
        r"MX-28",
    ):
        bench.arm(wrong)
    assert not bench.bus.slave_held()


def test_missing_servo_is_named_and_releases_the_port(p1):
    extra = dataclasses.replace(
        CFG, motors=(*CFG.motors[:5], dataclasses.replace(CFG.motors[5], id=77))
    )
    with pytest.raises(CommError, match=r"servo id 77 \(r_wrist_x\).*ping.*no status packet"):
        p1.arm(extra, retries=1)
    assert not p1.bus.slave_held()


def test_a_port_another_driver_holds_is_busy(p1):
    with p1.arm():
        with pytest.raises(CommError, match=r"port /dev/pts/\d+ is busy: another program holds"):
            p1.arm()
    with p1.arm():  # the first one let it go
        pass


@pytest.mark.parametrize("level", [0, 1])  # 0: PING only, 1: PING and reads
def test_status_return_level_is_repaired_at_open(p1, level):
    p1.bus.write_register(1, "status_return_level", level)
    with p1.arm(retries=1):
        assert p1.register(1, "status_return_level") == 2


def test_p2_eeprom_is_left_alone_while_torque_is_on(vbus, caplog):
    bench = _reset(vbus, 2.0)
    bench.bus.write_register(5, "torque_enable", 1)
    with caplog.at_level("WARNING", logger="jaxcal.backends.dynamixel"), bench.arm() as arm:
        assert bench.register(5, "return_delay") == 250  # not written (it would be refused)
        assert bench.register(3, "return_delay") == 0
        assert not arm._torque  # only one servo holds: the first move enables all
    assert "id 5 (r_elbow_y)" in caplog.text and "EEPROM" in caplog.text


def test_p2_servo_not_in_position_mode_is_refused(vbus):
    bench = _reset(vbus, 2.0)
    bench.bus.write_register(3, "operating_mode", 1)  # velocity control
    with pytest.raises(HardwareError, match=r"id 3 \(r_arm_x\).*operating mode 1"):
        bench.arm()
    assert not bench.bus.slave_held()


def test_missing_port_is_a_hardware_error():
    with pytest.raises(HardwareError, match="/dev/nonexistent-dxl"):
        DynamixelArm("/dev/nonexistent-dxl")
