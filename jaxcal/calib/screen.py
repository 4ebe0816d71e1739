"""Old import path of the screen frame, kept for notebooks: see :mod:`jaxcal.geometry.screen`
and :func:`jaxcal.robot.scene.nominal_screen_frame`."""

from jaxcal.geometry.screen import ESTIMATE_SCALE_RANGE as ESTIMATE_SCALE_RANGE
from jaxcal.geometry.screen import ScreenFrame as ScreenFrame
from jaxcal.geometry.screen import estimate_frame as estimate_frame
from jaxcal.geometry.screen import locate_screen as locate_screen
from jaxcal.robot.scene import nominal_screen_frame as nominal_screen_frame
