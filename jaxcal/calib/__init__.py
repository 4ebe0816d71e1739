"""The calibration procedure (the paper's six steps) and its data types.

May import (tests/test_architecture.py): backends, kinematics, robot, modelio, data, geometry,
errors, paths, fileio."""
