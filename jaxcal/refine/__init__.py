"""Kinematic refinement: identify the arm and the screen from touches by gradients through the
kinematics (joint offsets and gains, link origins, the fingertip, the screen's pose and pixel
pitch), with priors in physical units.

The names load on first use (:mod:`jaxcal._lazy`): the command line reads the parameter groups
of :mod:`jaxcal.refine.groups` without importing JAX.

May import (tests/test_architecture.py): models, fleet, calib, backends, kinematics, robot,
modelio, data, geometry, errors, paths, fileio."""

from typing import TYPE_CHECKING

from jaxcal._lazy import lazy_exports

_EXPORTS = {
    "ResidualSettings": "jaxcal.refine.touch_model",
    "TouchData": "jaxcal.refine.touch_model",
    "TouchModel": "jaxcal.refine.touch_model",
    "GROUPS": "jaxcal.refine.groups",
    "Prior": "jaxcal.refine.groups",
    "priors_of": "jaxcal.refine.groups",
    "FitOutput": "jaxcal.refine.solve",
    "Refinement": "jaxcal.refine.solve",
    "SolverSettings": "jaxcal.refine.solve",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

if TYPE_CHECKING:  # what the lazy names are, for type checkers and editors
    from jaxcal.refine.groups import GROUPS as GROUPS
    from jaxcal.refine.groups import Prior as Prior
    from jaxcal.refine.groups import priors_of as priors_of
    from jaxcal.refine.solve import FitOutput as FitOutput
    from jaxcal.refine.solve import Refinement as Refinement
    from jaxcal.refine.solve import SolverSettings as SolverSettings
    from jaxcal.refine.touch_model import ResidualSettings as ResidualSettings
    from jaxcal.refine.touch_model import TouchData as TouchData
    from jaxcal.refine.touch_model import TouchModel as TouchModel
