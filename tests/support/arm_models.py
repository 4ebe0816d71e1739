"""Small MJCF arms for the kinematics tests (written here, not NICO)."""

import mujoco

import jaxcal

#: A 5-joint arm with the cases the chain must honour: a slide joint, hinge anchors away from the
#: body origin, a non-zero joint reference, a body with two joints, non-trivial body rotations,
#: a joint that is not commanded, and a ball joint on a side branch.
GENERIC_ARM = """
<mujoco model="generic">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0.1 -0.05 0.2" euler="0.1 0.2 0.3">
      <joint name="j0" type="hinge" axis="0 0 1" range="-2 2"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.02"/>
      <body name="link1" pos="0 0 0.1" quat="0.9 0.1 -0.2 0.3">
        <joint name="j1" type="hinge" axis="0.3 1 0.1" pos="0.01 0.02 -0.03" ref="0.4"
               range="-1.5 1.5"/>
        <joint name="j2" type="slide" axis="1 0 0" range="-0.05 0.1"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="link2" pos="0.2 0 0" euler="0.5 -0.2 0.1">
          <joint name="passive" type="hinge" axis="0 1 0" range="-1 1"/>
          <joint name="j3" type="hinge" axis="0 1 0" pos="-0.02 0 0.01" range="-2 2"/>
          <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.015"/>
          <body name="tool" pos="0.15 0 0">
            <joint name="j4" type="hinge" axis="1 0 0" range="-3 3"/>
            <geom type="sphere" size="0.01"/>
            <site name="tip" pos="0.03 0.01 -0.02" euler="0.3 0.2 0.1"/>
          </body>
        </body>
        <body name="side" pos="0 0.1 0">
          <joint name="ball" type="ball"/>
          <geom type="sphere" size="0.01"/>
          <site name="side_tip" pos="0.05 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

COMMANDED = ("j0", "j1", "j2", "j3", "j4")


def generic_arm() -> jaxcal.RobotModel:
    return jaxcal.RobotModel.from_mj_model(mujoco.MjModel.from_xml_string(GENERIC_ARM), COMMANDED)
