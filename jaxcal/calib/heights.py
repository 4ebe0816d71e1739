"""Old import path of the height grid, kept for notebooks: see :mod:`jaxcal.geometry.heights`."""

from jaxcal.geometry.heights import HeightGrid as HeightGrid
from jaxcal.geometry.heights import bilinear as bilinear
