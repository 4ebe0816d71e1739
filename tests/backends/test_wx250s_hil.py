"""The WidowX 250 as hardware: ``DynamixelArm`` on Protocol 2.0 over the virtual bus (the real
dynamixel_sdk on a pty) with the arm's servo table, whose shoulder and elbow have a shadow servo
each (Secondary_ID: they execute their primary's writes, unanswered) mounted mirrored, and whose
wrist_angle servo is reversed (Drive_Mode). Over the bus the twin gives the touches and joints of
the in-process twin; a shadow that reads off its primary is a fault that stops the arm; drive
modes and secondary ids that differ from the servo table are refused at open."""

import numpy as np
import pytest
from support.touch_step import touch_step

from jaxcal.backends.dynamixel import DynamixelArm, VirtualBus
from jaxcal.backends.dynamixel import packets as pk
from jaxcal.backends.dynamixel.client import ServoError
from jaxcal.backends.twin import make_twin
from jaxcal.backends.twin.serve import TwinServer
from jaxcal.errors import HardwareError
from jaxcal.kinematics.reach import reach_for
from jaxcal.robot.description import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.robot.servo_table import MotorConfig

pytestmark = pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")

SEED = 3
#: as in test_twin_hil: a wide arrival tolerance under the "move" clock
DRIVER = {"tolerance_ticks": 32, "poll_interval_s": 0.001}
TICK_RAD = 2 * np.pi / 4096
PRIMARIES, SHADOWS = (1, 2, 4, 6, 7, 8), (3, 5)


@pytest.fixture(scope="module")
def robot():
    return load_robot("wx250s")


@pytest.fixture(scope="module")
def goals(robot):
    """Joint goals 2.5 cm into the nominal glass at three screen points (the default twin's arm
    sags about 1.5 cm there: a press), and 3 cm above them."""
    frame = nominal_screen_frame(robot)
    px = np.array([[960.0, 540.0], [700.0, 400.0], [1250.0, 650.0]])
    on = frame.to_sim(px) - 0.025 * frame.normal
    reach = reach_for(robot.model(), robot)
    q, res = reach.solve_glass(on)
    q_above, _ = reach.solve(on + [0.0, 0.0, 0.03], q_init=q)
    assert np.all(res < 1e-4)
    return q, q_above


def test_the_widowx_over_the_bus_touches_as_the_twin_and_its_shadows_follow(robot, goals):
    arm, screen = make_twin(seed=SEED, robot=robot)
    ref_touches, ref_joints = touch_step(arm, screen, goals, lift=True)
    ref_time = arm.sim_time
    assert all(t is not None for t in ref_touches), ref_touches  # each target presses the glass
    with TwinServer(seed=SEED, robot=robot, time_mode="move") as server:
        assert server.protocol == 2.0  # the robot's
        with DynamixelArm(server.serial_port, robot=robot, **DRIVER) as hw:
            hw_screen = server.touchscreen()
            try:
                touches, joints = touch_step(hw, hw_screen, goals, lift=True)
            finally:
                hw_screen.close()
            bus = server.bus
            # the shadows follow their primaries: the same register value under their own ids
            for sid, pid in ((3, 2), (5, 4)):
                assert bus.read_register(sid, "secondary_id") == pid
                shadow = bus.read_register(sid, "present_position")
                assert abs(shadow - bus.read_register(pid, "present_position")) <= 1
            assert bus.read_register(7, "drive_mode") & 1  # wrist_angle reversed
            writes = [i for i in bus.log() if i.instruction == pk.SYNC_WRITE]
            assert writes and all(set(i.sync_write()[2]) == set(PRIMARIES) for i in writes)
        sent, sim_time = server.touch_log(), server.sim_time()
    # the twin behind the bus made exactly the in-process touches on the same timeline ...
    assert [(px, py) for px, py, _ in sent] == [(t.px, t.py) for t in ref_touches]
    assert sim_time == pytest.approx(ref_time, abs=1e-9)
    # ... they came through the FIFO and evdev's reader, and the joints read back alike
    d_px = np.array([[t.px - r.px, t.py - r.py] for t, r in zip(touches, ref_touches)])
    assert np.max(np.abs(d_px)) <= 1.0, d_px
    assert np.max(np.abs(joints - ref_joints)) / TICK_RAD <= 1.0


@pytest.fixture()
def kinematic_bus(robot):
    config = MotorConfig.from_description(robot)
    with VirtualBus(protocol=2.0, config=config, time_scale=20.0) as bus:
        yield bus


def test_a_shadow_off_its_primary_is_a_fault_that_holds_the_arm(robot, kinematic_bus):
    bus = kinematic_bus
    with DynamixelArm(bus.port, robot=robot, **DRIVER) as arm:
        q0 = arm.read_joints()
        goal = q0 + np.radians([5.0, 3.0, -3.0, 0.0, 4.0, 0.0])
        arm.move_to(goal, 1.0)
        np.testing.assert_allclose(arm.read_joints(), goal, atol=3e-3)  # shadows agree
        bus.call_model("set_slip", 5, 60.0)  # the elbow's shadow reads 60 ticks off
        with pytest.raises(ServoError, match=r"servo id 5 reads \+60 ticks off .*servo id 4"):
            arm.move_to(q0, 1.0)
        bus.advance(1.0)  # the servos, as time passes
        held = [bus.read_register(i, "goal_position") for i in PRIMARIES]
        present = [bus.read_register(i, "present_position") for i in PRIMARIES]
        assert np.max(np.abs(np.subtract(held, present))) <= 2  # holding where it stood
        bus.call_model("set_slip", 5, 0.0)
        arm.move_to(q0, 1.0)  # a shadow back in line: the arm moves again
        np.testing.assert_allclose(arm.read_joints(), q0, atol=3e-3)


@pytest.mark.parametrize(
    ("dxl_id", "register", "value", "message"),
    [
        (7, "drive_mode", 0, r"servo id 7 \(wrist_angle\) has Drive_Mode 0.*reverse"),
        (3, "drive_mode", 0, r"servo id 3 \(shoulder's shadow\) has Drive_Mode 0.*reverse"),
        (2, "drive_mode", 1, r"servo id 2 \(shoulder\) has Drive_Mode 1.*normal"),
        (5, "secondary_id", 255, r"servo id 5 \(elbow's shadow\) has Secondary_ID 255, not 4"),
    ],
)
def test_a_servo_mounted_otherwise_than_the_servo_table_is_refused_at_open(
    robot, kinematic_bus, dxl_id, register, value, message
):
    kinematic_bus.write_register(dxl_id, register, value)
    with pytest.raises(HardwareError, match=message):
        DynamixelArm(kinematic_bus.port, robot=robot, **DRIVER)
    goals = [i for i in kinematic_bus.log() if i.instruction in (pk.SYNC_WRITE, pk.WRITE)]
    assert not [i for i in goals if i.address() in (112, 116)]  # no goal was ever sent


def test_a_reversed_servo_turns_its_shaft_the_other_way(robot, kinematic_bus):
    """What the Drive_Mode check guards against, in the fake as on the arm: with bit 0 cleared,
    the same goal register turns wrist_angle's shaft to the mirror position."""
    bus = kinematic_bus
    bus.write_register(7, "torque_enable", 1)
    bus.write_register(7, "goal_position", 2148)  # 100 ticks past the centre
    bus.advance(2.0)
    assert abs(bus.read_register(7, "present_position") - 2148) <= 1
    assert abs(bus.call_model("state", 7)["present"] - 2148) <= 1  # the joint, in table ticks
    bus.write_register(7, "torque_enable", 0)
    bus.write_register(7, "drive_mode", 0)
    bus.write_register(7, "torque_enable", 1)
    bus.write_register(7, "goal_position", 2148)
    bus.advance(2.0)
    assert abs(bus.call_model("state", 7)["present"] - 1948) <= 1  # the joint went the other way
