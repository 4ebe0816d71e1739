"""Kinematic refinement: identify the arm and the screen from touches by gradients through the
kinematics (joint offsets and gains, link origins, the fingertip, the screen's pose and pixel
pitch), with priors in physical units."""

from jaxcal.refine.model import ResidualSettings as ResidualSettings
from jaxcal.refine.model import TouchData as TouchData
from jaxcal.refine.model import TouchModel as TouchModel
from jaxcal.refine.params import GROUPS as GROUPS
from jaxcal.refine.params import Prior as Prior
from jaxcal.refine.params import nico_priors as nico_priors
from jaxcal.refine.solve import FitOutput as FitOutput
from jaxcal.refine.solve import Refinement as Refinement
from jaxcal.refine.solve import SolverSettings as SolverSettings
