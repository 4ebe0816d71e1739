"""The twin's MuJoCo model: the profile's robot in its scene (arm, table, touchscreen) deformed
by the profile's hidden truth (body offsets, a finger that gives way, the tool's tip, the screen's
pose, size and pixel frame, the servos' stiffness and damping), with the twin's time step and
contact exclusions. :class:`~jaxcal.backends.twin.reality.TwinReality` simulates it."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcal.backends.twin.profile import TwinProfile

#: the twin's time step [s] (the MJCF says 2 ms), chosen by a convergence test on the 245
#: recorded 2-s goals (docs/twin_profile.md, "The time step"): first touches at 4 ms lie 0.009 mm
#: (mean; max 0.13 mm) from those at 0.5 ms, well inside a pixel (0.27 mm); at 5 ms up to 0.9 mm.
#: Check descents repeat as at 2 ms, and the fidelity bench's held-out replay is unchanged
TIMESTEP_S = 0.004


def build_model(profile: TwinProfile) -> mujoco.MjModel:
    """The scene of ``profile``, compiled."""
    robot = profile.robot
    spec = robot.spec(scene=True)
    spec.option.timestep = TIMESTEP_S
    for body in robot.twin.unreachable_from_table:  # pairs that never touch: no narrow phase
        spec.add_exclude(bodyname1="world", bodyname2=body)
    _arm_only(spec, robot.joint_names)
    p = profile.get
    for body, offset in p("geometry", "body_offset_m").items():
        spec.body(body).pos = spec.body(body).pos + offset
    k_finger = float(p("geometry", "finger_stiffness_n_per_m"))
    if k_finger > 0:  # NICO's printed finger gives way along its axis when it presses
        finger = spec.body(robot.twin.finger_body)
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
    spec.site(robot.tool.site).pos = spec.site(robot.tool.site).pos + tip
    spec.geom(robot.tool.pad_geom).pos = spec.geom(robot.tool.pad_geom).pos + tip
    R = Rotation.from_euler(
        "xyz", [p("screen", "roll_rad"), p("screen", "pitch_rad"), p("screen", "yaw_rad")]
    )
    centre = p("screen", "center_m")
    origin = spec.site(robot.screen.origin_site)
    screen = origin.parent  # the screen's body
    surface = float(origin.pos[2])
    screen.pos = centre - R.apply([0.0, 0.0, surface])
    screen.quat = R.as_quat(scalar_first=True)
    w_px, h_px = p("screen", "resolution_px")
    pitch = p("screen", "pixel_pitch_mm") * 1e-3
    half_x, half_y = h_px * pitch[1] / 2, w_px * pitch[0] / 2  # body x = -px_y, y = -px_x
    spec.geom(robot.screen.active_geom).size = [half_x, half_y, 0.0002]
    origin.pos = [half_x, half_y, surface]
    kp = p("servo", "kp")
    zeta = p("servo", "damping_ratio")
    for i, name in enumerate(robot.joint_names):
        act = next(a for a in spec.actuators if a.target == name)  # nominal_kp found it
        act.gainprm[0] = kp[i]
        act.biasprm[1] = -kp[i]
        act.biasprm[2] = zeta[i]  # positive: damping ratio (MuJoCo's dampratio convention)
        act.forcerange = act.forcerange  # unchanged: motor torque limits
    return spec.compile()


def _arm_only(spec: mujoco.MjSpec, arm: tuple[str, ...]) -> None:
    """The twin drives the arm's joints: a model's other actuators (a gripper's) are removed and
    its other joints locked where its first keyframe has them (none: at zero)."""
    others = [k for k, a in enumerate(spec.actuators) if a.target not in arm]
    if not others:
        return
    for k in reversed(others):
        spec.delete(spec.actuators[k])
    for key in spec.keys:
        if len(key.ctrl):
            key.ctrl = [c for k, c in enumerate(key.ctrl) if k not in others]
    home = spec.compile()
    qpos = home.key_qpos[0] if home.nkey else home.qpos0
    for joint in spec.joints:
        if joint.name not in arm and joint.type in (
            mujoco.mjtJoint.mjJNT_HINGE,
            mujoco.mjtJoint.mjJNT_SLIDE,
        ):
            q = float(qpos[home.joint(joint.name).qposadr[0]])
            joint.range = [q - 1e-6, q + 1e-6]
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
