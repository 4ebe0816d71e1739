"""Robots as data: descriptions (:func:`load_robot`: the joints, tool, servo table, screen and
priors of an arm), their MuJoCo models (:class:`RobotModel`), servo tables and servo models.

May import (tests/test_architecture.py): kinematics, modelio, data, geometry, errors, paths,
fileio."""

from jaxcal.robot.description import RobotDescription as RobotDescription
from jaxcal.robot.description import load_nico as load_nico
from jaxcal.robot.description import load_robot as load_robot
from jaxcal.robot.description import robot_names as robot_names
from jaxcal.robot.model import RobotModel as RobotModel
