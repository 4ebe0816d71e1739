"""NICO right-arm constants shared by the twin, the hardware backends and the kinematics.

Sources (facts, cited where they come from):
- Joint order, origins, axes and URDF limits: ``nico_upper_rh6d_r.urdf`` of the public NICO release.
- The servo table (ids, motor types, offsets, orientations, motor-space angle limits) is data:
  the ``nico-right`` description (``mjcf/nico/nico-right.toml``, from the NICO motor config).
- NICO degree conventions (wrist_z = motor degrees / 2, wrist_x = motor degrees / 4, elbow 180 =
  straight): the README of the nico-2d-calibration dataset and the NICO motor config.
- Ticks per revolution and the Protocol 1.0 control table: the ROBOTIS MX-28/MX-64 e-manual.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaxcal.errors import ShapeError

#: Joint names of the right arm, in the order used everywhere in jaxcal (arrays, files, MJCF).
JOINT_NAMES: tuple[str, ...] = (
    "r_shoulder_z",
    "r_shoulder_y",
    "r_arm_x",
    "r_elbow_y",
    "r_wrist_z",
    "r_wrist_x",
)
N_JOINTS = len(JOINT_NAMES)

#: Name of the fingertip site in our MJCF (the URDF's fixed ``endeffector`` frame).
FINGERTIP_SITE = "fingertip"

#: Encoder resolution of MX-28 / MX-64 servos [ticks per revolution].
TICKS_PER_REV = 4096

#: Divisor from NICO (motor) degrees to joint degrees, per joint: the wrist gears reduce the motor
#: angle by 2 (wrist_z) and 4 (wrist_x).
NICO_DEG_SCALE: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 2.0, 4.0)

# Joint limits [rad] of our MJCF: the URDF's limits intersected with the motor config's angle
# limits (converted to joint angles) and with what a servo can be commanded (ticks 0..4095, i.e.
# motor angles -180 .. 180 - 360/4096 deg). r_shoulder_y takes the config's -30 deg (URDF: -90)
# and stops at 179.9 deg; r_wrist_z's lower limit (-89.956 deg; 'indirect' motor) and r_wrist_x's
# upper limit (44.978 deg) are the last encodable ticks: the URDF's 180 / -90 / +45 deg would be
# motor tick 4096, which does not exist.
JOINT_LOWER_RAD: tuple[float, ...] = (-0.4363, -0.5236, 0.0, 0.8726, -1.57002, -0.785398163)
JOINT_UPPER_RAD: tuple[float, ...] = (1.3963, 3.14005, 1.2217, 3.1416, 1.5707, 0.78501)

#: Maximum joint speed we ever command [rad/s]. MX-64 no-load speed is 63 rpm at 12 V (6.6 rad/s,
#: ROBOTIS e-manual); we stay at a third of it, and the wrist's gear reduction lowers it further.
MAX_JOINT_SPEED_RAD_S: tuple[float, ...] = (2.2, 2.2, 2.2, 2.2, 1.1, 0.55)


#: Root of the repository's MJCF sources.
MJCF_DIR = Path(__file__).resolve().parents[2] / "mjcf"
#: Our NICO right-arm MJCF and the scene (table + touchscreen) that includes it.
NICO_ARM_XML = MJCF_DIR / "nico" / "nico_right_arm.xml"
NICO_SCENE_XML = MJCF_DIR / "nico" / "scene.xml"


def nico_deg_to_rad(deg: np.ndarray) -> np.ndarray:
    """NICO (motor) degrees, shape (..., 6) in JOINT_NAMES order -> joint angles [rad]."""
    deg = np.asarray(deg, dtype=float)
    if deg.shape[-1:] != (N_JOINTS,):
        raise ShapeError(f"expected NICO degrees of shape (..., {N_JOINTS}), got {deg.shape}")
    return np.deg2rad(deg / np.asarray(NICO_DEG_SCALE))


def rad_to_nico_deg(q: np.ndarray) -> np.ndarray:
    """Joint angles [rad], shape (..., 6) -> NICO (motor) degrees."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (N_JOINTS,):
        raise ShapeError(f"expected joint angles of shape (..., {N_JOINTS}), got {q.shape}")
    return np.rad2deg(q) * np.asarray(NICO_DEG_SCALE)


#: One encoder tick expressed as a joint angle [rad], per joint (wrist ticks are finer).
TICK_RAD: tuple[float, ...] = tuple(2 * math.pi / TICKS_PER_REV / s for s in NICO_DEG_SCALE)
