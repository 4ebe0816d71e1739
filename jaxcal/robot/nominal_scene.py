"""Where our NICO scene (``mjcf/nico/scene.xml``) puts things the calibration needs a guess of."""

from __future__ import annotations

import mujoco

from jaxcal.geometry.screen import ScreenFrame
from jaxcal.robot.constants import NICO_SCENE_XML


def nominal_screen_frame(robot=None) -> ScreenFrame:
    """Where a robot description's scene puts the screen (its ``[screen]``: the pixel frame's
    site, the active area's geom, the resolution); no description: our NICO scene
    (``mjcf/nico/scene.xml``: site ``screen_px_origin``, geom ``screen_active``, 1920 x 1080).
    A lab's rough knowledge of where it placed the screen: the auto reference mode aims there."""
    if robot is None:
        path, site_name, geom, (w, h) = (
            NICO_SCENE_XML,
            "screen_px_origin",
            "screen_active",
            (1920, 1080),
        )
    else:
        s = robot.screen
        path, site_name, geom, (w, h) = (
            robot.scene_path,
            s.origin_site,
            s.active_geom,
            s.resolution_px,
        )
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    site = d.site(site_name)
    R = site.xmat.reshape(3, 3)
    half = m.geom(geom).size  # body x along -px_y, body y along -px_x
    return ScreenFrame(
        site.xpos.copy(), R[:, 0] * (2 * half[1] / w), R[:, 1] * (2 * half[0] / h), (w, h)
    )
