"""Known answers for NICO's right arm, written out by hand from their sources, so the tests can
check what the ``nico-right`` description and our MJCF produce against them.

- Joint order, axes and URDF limits: ``nico_upper_rh6d_r.urdf`` of the public NICO release.
- The limits are the URDF's intersected with the motor config's angle limits (converted to joint
  angles) and with the encodable ticks 0..4095: r_shoulder_y takes the config's -30 deg (URDF: -90)
  and stops at 179.9 deg; r_wrist_z's lower limit (-89.956 deg, an 'indirect' motor) and
  r_wrist_x's upper limit (44.978 deg) are the last encodable ticks.
- Speeds: a third of the MX-64's no-load 63 rpm at 12 V (ROBOTIS e-manual), lower at the wrist.
- The wrist gears: wrist_z = motor degrees / 2, wrist_x = motor degrees / 4 (the dataset README).
"""

import math
from pathlib import Path

from jaxcal.robot.description import SHIPPED, load_robot

JOINT_NAMES = ("r_shoulder_z", "r_shoulder_y", "r_arm_x", "r_elbow_y", "r_wrist_z", "r_wrist_x")
JOINT_LOWER_RAD = (-0.4363, -0.5236, 0.0, 0.8726, -1.57002, -0.785398163)
JOINT_UPPER_RAD = (1.3963, 3.14005, 1.2217, 3.1416, 1.5707, 0.78501)
MAX_JOINT_SPEED_RAD_S = (2.2, 2.2, 2.2, 2.2, 1.1, 0.55)
DEG_SCALE = (1.0, 1.0, 1.0, 1.0, 2.0, 4.0)
#: one encoder tick (4096 per turn) as a joint angle [rad], per joint
TICK_RAD = tuple(2 * math.pi / 4096 / s for s in DEG_SCALE)


def nico_right_with(path: Path, old: str, new: str) -> Path:
    """nico-right's description written to ``path`` with ``old`` replaced by ``new`` (its model
    files found where they are)."""
    d = load_robot("nico-right")
    text = SHIPPED["nico-right"].read_text()
    text = text.replace('model = "nico_right_arm.xml"', f'model = "{d.model_path}"')
    text = text.replace('scene = "scene.xml"', f'scene = "{d.scene_path}"')
    text = text.replace('"nico-right-twin.toml"', f'"{d.twin.default_profile}"')
    assert old in text, old
    path.write_text(text.replace(old, new, 1))
    return path
