"""The shared vocabulary of calibration, models and refinement: the screen frame (touch pixels
<-> simulator frame), the height grid and the workspace (the reachable part of the screen).
Arrays in, arrays out; imports nothing of jaxcal but errors.

May import (tests/test_architecture.py): errors, paths, fileio."""

from jaxcal.geometry.heights import HeightGrid as HeightGrid
from jaxcal.geometry.heights import bilinear as bilinear
from jaxcal.geometry.screen import ScreenFrame as ScreenFrame
from jaxcal.geometry.screen import estimate_frame as estimate_frame
from jaxcal.geometry.screen import locate_screen as locate_screen
