"""What a user sees of a run: the Rerun recording (the run's 3-D scene, the screen in pixels, the
errors, the joints, training curves and refinement iterations, logged from the callbacks the
models and the refinement expose), its parts written by worker processes, and the refinement's
figures. Host code around the pure numerics; nothing below it logs.

May import (tests/test_architecture.py): models, refine, fleet, calib, backends, kinematics,
robot, modelio, data, geometry, errors, paths, fileio."""
