"""Robot model files: URDF -> MJCF conversion that keeps fixed frames as sites, and a linter.

Needs only numpy, scipy, mujoco and yourdfpy.

May import (tests/test_architecture.py): kinematics, robot, data, geometry, errors, paths,
fileio."""

from .lint import Finding as Finding
from .lint import lint_model as lint_model
from .urdf_to_mjcf import ConversionReport as ConversionReport
from .urdf_to_mjcf import convert_urdf as convert_urdf
