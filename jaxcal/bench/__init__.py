"""Benchmarks: ``python -m jaxcal.bench NAME``. Each prints one JSON object as its last stdout
line with the machine, the library versions and every figure it measured.

May import (tests/test_architecture.py): cli, experiments, runs, recording, models, refine,
fleet, calib, backends, kinematics, robot, modelio, data, geometry, errors, paths, fileio."""
