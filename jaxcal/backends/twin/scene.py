"""The twin's MuJoCo model: our NICO scene (arm, table, touchscreen) deformed by a profile's
hidden truth (body offsets, a finger that gives way, the fingertip, the screen's pose, size and
pixel frame, the servos' stiffness and damping), with the twin's time step and contact
exclusions. :class:`~jaxcal.backends.twin.reality.TwinReality` simulates it."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.backends.twin.profile import BODIES, TwinProfile
from jaxcal.robot.constants import JOINT_NAMES, NICO_SCENE_XML

SURFACE_Z = 0.01  # touch surface above the screen body's origin [m] (scene.xml)
#: bodies whose geoms stay > 0.13 m above the table top (z 0.045 m) at any joint angles and body
#: offsets (<= 0.02 m), turned about z and a level axis only: no contacts (test_twin_speed.py)
UNREACHABLE_FROM_TABLE = ("right_shoulder", "right_collarbone")
#: the twin's time step [s] (the MJCF says 2 ms), chosen by a convergence test on the 245
#: recorded 2-s goals (docs/twin_profile.md, "The time step"): first touches at 4 ms lie 0.009 mm
#: (mean; max 0.13 mm) from those at 0.5 ms, well inside a pixel (0.27 mm); at 5 ms up to 0.9 mm.
#: Check descents repeat as at 2 ms, and the fidelity bench's held-out replay is unchanged
TIMESTEP_S = 0.004


def build_model(profile: TwinProfile) -> mujoco.MjModel:
    """The scene of ``profile``, compiled."""
    spec = mujoco.MjSpec.from_file(str(NICO_SCENE_XML))
    spec.option.timestep = TIMESTEP_S
    for body in UNREACHABLE_FROM_TABLE:  # pairs that never touch: skip their narrow phase
        spec.add_exclude(bodyname1="world", bodyname2=body)
    p = profile.get
    for body in BODIES:
        spec.body(body).pos = spec.body(body).pos + p("geometry", "body_offset_m")[body]
    k_finger = float(p("geometry", "finger_stiffness_n_per_m"))
    if k_finger > 0:  # NICO's printed finger gives way along its axis when it presses
        finger = spec.body("right_index")
        finger.add_joint(
            name="finger_flex",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, 0, 1],
            stiffness=k_finger,
            damping=2.0 * np.sqrt(k_finger * 0.01),
            range=[0.0, 0.02],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=0.001,
        )
        for key in spec.keys:
            key.qpos = list(key.qpos) + [0.0]
    tip = p("geometry", "fingertip_offset_m")  # the pad moves with the fingertip
    spec.site("fingertip").pos = spec.site("fingertip").pos + tip
    spec.geom("right_index_pad").pos = spec.geom("right_index_pad").pos + tip
    R = Rotation.from_euler(
        "xyz", [p("screen", "roll_rad"), p("screen", "pitch_rad"), p("screen", "yaw_rad")]
    )
    centre = p("screen", "center_m")
    screen = spec.body("touchscreen")
    screen.pos = centre - R.apply([0.0, 0.0, SURFACE_Z])
    screen.quat = R.as_quat(scalar_first=True)
    w_px, h_px = p("screen", "resolution_px")
    pitch = p("screen", "pixel_pitch_mm") * 1e-3
    half_x, half_y = h_px * pitch[1] / 2, w_px * pitch[0] / 2  # body x = -px_y, y = -px_x
    spec.geom("screen_active").size = [half_x, half_y, 0.0002]
    spec.site("screen_px_origin").pos = [half_x, half_y, SURFACE_Z]
    kp = p("servo", "kp")
    zeta = p("servo", "damping_ratio")
    for i, name in enumerate(JOINT_NAMES):
        act = spec.actuator(name)
        act.gainprm[0] = kp[i]
        act.biasprm[1] = -kp[i]
        act.biasprm[2] = zeta[i]  # positive: damping ratio (MuJoCo's dampratio convention)
        act.forcerange = act.forcerange  # unchanged: motor torque limits
    return spec.compile()
