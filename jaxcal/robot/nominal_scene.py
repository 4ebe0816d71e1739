"""Where a robot's scene puts the things the calibration needs a guess of."""

from __future__ import annotations

import mujoco

from jaxcal.errors import InvalidValueError
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.robot.description import RobotDescription, load_robot


def nominal_screen_frame(robot: RobotDescription | None = None) -> ScreenFrame:
    """Where a robot description's scene puts the screen (its ``[screen]``: the pixel frame's
    site, the active area's geom, the resolution; default: ``nico-right``'s). A lab's rough
    knowledge of where it placed the screen: the auto reference mode aims there."""
    robot = robot or load_robot()
    if robot.screen is None:
        raise InvalidValueError(f"robot {robot.name!r} ({robot.path}) describes no screen")
    s = robot.screen
    site_name, geom, (w, h) = s.origin_site, s.active_geom, s.resolution_px
    m = robot.model(scene=True).mj_model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    site = d.site(site_name)
    R = site.xmat.reshape(3, 3)
    half = m.geom(geom).size  # body x along -px_y, body y along -px_x
    return ScreenFrame(
        site.xpos.copy(), R[:, 0] * (2 * half[1] / w), R[:, 1] * (2 * half[0] / h), (w, h)
    )
