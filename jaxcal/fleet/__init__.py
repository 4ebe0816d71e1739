"""Fleets: many robots refined in one vmapped fit, sharded over every device
(:mod:`jaxcal.fleet.fit`); synthetic fleets from random twin profiles
(:mod:`jaxcal.fleet.synth`).

May import (tests/test_architecture.py): models, refine, calib, backends, kinematics, robot,
modelio, data, geometry, errors, paths, fileio."""

from jaxcal.fleet.fit import FleetFit as FleetFit
from jaxcal.fleet.fit import fit_fleet as fit_fleet
from jaxcal.fleet.fit import robot_mesh as robot_mesh
from jaxcal.fleet.fit import stack_touches as stack_touches
