"""Readers of recorded data.

May import (tests/test_architecture.py): kinematics, robot, modelio, geometry, errors, paths,
fileio."""
