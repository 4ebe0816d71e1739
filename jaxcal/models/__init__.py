"""Calibration models: touch pixels -> the simulator target that lands the real finger there.

May import (tests/test_architecture.py): refine, fleet, calib, backends, kinematics, robot,
modelio, data, geometry, errors, paths, fileio."""

from jaxcal.models.m1 import M1 as M1
