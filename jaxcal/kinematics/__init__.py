"""Pure-JAX kinematics: forward kinematics (chain and MJX), Jacobians, batched IK.

May import (tests/test_architecture.py): robot, modelio, data, geometry, errors, paths, fileio."""

from jaxcal.kinematics.fk import ForwardKinematics as ForwardKinematics
from jaxcal.kinematics.ik import IKOptions as IKOptions
from jaxcal.kinematics.ik import IKResult as IKResult
from jaxcal.kinematics.ik import IKSolver as IKSolver
from jaxcal.kinematics.params import KinematicParams as KinematicParams
