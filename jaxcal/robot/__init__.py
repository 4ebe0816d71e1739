"""Robot descriptions: NICO constants and MuJoCo model loading.

May import (tests/test_architecture.py): kinematics, modelio, data, geometry, errors, paths,
fileio."""

from jaxcal.robot import constants as constants
from jaxcal.robot.description import RobotDescription as RobotDescription
from jaxcal.robot.description import load_robot as load_robot
from jaxcal.robot.description import robot_names as robot_names
from jaxcal.robot.model import RobotModel as RobotModel
from jaxcal.robot.model import load_nico as load_nico
