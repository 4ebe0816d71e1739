"""Where our NICO scene (``mjcf/nico/scene.xml``) puts things the calibration needs a guess of."""

from __future__ import annotations

import mujoco

from jaxcal.geometry.screen import ScreenFrame
from jaxcal.robot.constants import NICO_SCENE_XML


def nominal_screen_frame() -> ScreenFrame:
    """Where our scene (``mjcf/nico/scene.xml``) puts the screen: pixel frame site
    ``screen_px_origin``, pitch from the active area ``screen_active``, 1920 x 1080. A lab's
    rough knowledge of where it placed the screen: the auto reference mode aims there."""
    m = mujoco.MjModel.from_xml_path(str(NICO_SCENE_XML))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    site = d.site("screen_px_origin")
    R = site.xmat.reshape(3, 3)
    half = m.geom("screen_active").size  # body x along -px_y, body y along -px_x
    w, h = 1920, 1080
    return ScreenFrame(
        site.xpos.copy(), R[:, 0] * (2 * half[1] / w), R[:, 1] * (2 * half[0] / h), (w, h)
    )
