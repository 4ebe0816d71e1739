"""The twin's physics for two arms alike (NICO's right arm with its finger, the WidowX with a
stylus; the nominal profile of each): a press at the screen's centre touches its centre pixel at
the first contact and the glass stops the tip, a tip held above it touches nothing, encoders
read whole ticks of the arm's servos, and a goal outside the limits is refused before anything
moves, naming the joint."""

import numpy as np
import pytest

from jaxcal.backends.twin import TwinProfile, make_twin
from jaxcal.errors import LimitError
from jaxcal.kinematics.reach import reach_for
from jaxcal.robot.description import load_robot
from jaxcal.robot.nominal_scene import nominal_screen_frame
from jaxcal.robot.servo_table import MotorConfig

pytestmark = pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")

#: how far under the glass each arm's goal lies to press it: the nominal twin's servos sag
#: under gravity (NICO's finger ends about 1 mm above its goal, the WidowX's stylus 15 mm)
PRESS_M = {"nico-right": 0.003, "wx250s": 0.025}
#: the pad's size in pixels, about: the centre pixel is touched within it
PAD_PX = {"nico-right": 40, "wx250s": 30}


@pytest.fixture(scope="module", params=sorted(PRESS_M))
def arm(request):
    desc = load_robot(request.param)
    arm, screen = make_twin(TwinProfile.nominal(desc), seed=0)
    frame = nominal_screen_frame(desc)
    centre = frame.to_sim(np.array([[960.0, 540.0]]))[0]
    reach = reach_for(desc.model(), desc)
    return request.param, desc, arm, screen, frame, centre, reach


def _goal(reach, point):
    q, res = reach.solve_glass(np.asarray(point, float)[None])
    assert res[0] < 1e-4
    return q[0]


def test_a_press_at_the_centre_touches_the_centre_pixel_and_the_glass_stops_the_tip(arm):
    name, desc, robot_arm, screen, frame, centre, reach = arm
    press = centre - PRESS_M[name] * frame.normal
    robot_arm.move_to(_goal(reach, centre + 0.03 * frame.normal), 2.0)
    screen.flush()
    robot_arm.move_to(_goal(reach, press), 2.0)
    touch = screen.wait_touch(0.1)
    assert touch is not None
    assert abs(touch.px - 960) < PAD_PX[name] and abs(touch.py - 540) < PAD_PX[name]
    assert screen.wait_touch(0.0) is None  # one touch per press
    # the glass stopped the pad on its surface (within 1 mm; the goal is mm under it)
    reality = robot_arm._reality
    pad_bottom = reality.fingertip()[2] - reality.pad_radius_m
    assert abs(pad_bottom - centre[2]) < 1e-3, (pad_bottom, centre[2], press[2])


def test_no_touch_while_the_tip_stays_above_the_glass(arm):
    _, _, robot_arm, screen, frame, centre, reach = arm
    robot_arm.move_to(_goal(reach, centre + 0.05 * frame.normal), 2.0)
    screen.flush()
    robot_arm.move_to(_goal(reach, centre + 0.02 * frame.normal), 2.0)  # 2 cm above
    assert screen.wait_touch(0.5) is None


def test_encoders_read_whole_ticks_of_the_arms_servos(arm):
    _, desc, robot_arm, *_ = arm
    # a tick in joint radians: a servo turn's share, over the servo degrees per joint degree
    tick = 2 * np.pi / desc.ticks_per_rev / MotorConfig.from_description(desc).deg_scales
    ticks = robot_arm.read_joints() / tick
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)


def test_a_goal_outside_the_limits_is_refused_before_anything_moves(arm):
    _, desc, robot_arm, *_ = arm
    before = robot_arm._reality.data.time
    q = robot_arm.read_joints()
    k = desc.n_joints // 2
    beyond = q.copy()
    beyond[k] = robot_arm.upper[k] + 0.05
    with pytest.raises(LimitError, match=desc.joint_names[k]):
        robot_arm.move_to(beyond, 2.0)
    with pytest.raises(LimitError, match="too fast"):
        robot_arm.move_to(np.clip(q + 0.5, robot_arm.lower, robot_arm.upper), 0.05)
    assert robot_arm._reality.data.time == before
