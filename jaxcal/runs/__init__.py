"""Run folders: everything that reads or writes the files of a run. Collections (the paper's
procedure, evaluations, spread and active collections) into a run folder that
:class:`~jaxcal.runs.folder.RunFolder` alone names the files of; the refinement job and its
exports; training a model from recorded touches; re-locating a model file for a moved screen.
The numerics they run are the pure layers' below (kinematics, models, refinement).

May import (tests/test_architecture.py): recording, models, refine, fleet, calib, backends,
kinematics, robot, modelio, data, geometry, errors, paths, fileio."""
