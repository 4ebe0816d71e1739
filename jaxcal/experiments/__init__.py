"""Experiments: ``python -m jaxcal.experiments.NAME`` (configurations under ``experiments/``).

May import (tests/test_architecture.py): cli, bench, runs, recording, models, refine, fleet,
calib, backends, kinematics, robot, modelio, data, geometry, errors, paths, fileio."""
