<!--
  NICO humanoid, left arm (6 DoF + fixed bent index finger), written for jaxcal: the mirror image
  of nico_right_arm.xml about the torso's xz plane (y -> -y, M = diag(1, -1, 1)).

  Why a mirror: the public NICO URDF `nico_upper_rh6d.urdf` (MIT, (c) 2025 jgavura) holds the left
  arm's links but every left-arm joint there is type="fixed" (l_shoulder_z_rjoint,
  l_shoulder_y_rjoint, l_upperarm_x_rjoint, l_elbow_y_rjoint, l_wrist_z_rjoint, l_wrist_x_rjoint,
  grippel_rjoint), its finger is straight, and its l_shoulder_z limit is the negation of what the
  motor config allows. So (see mjcf/nico/README.md, "Left arm"):
  - taken from that URDF: the joint origins (`pos`) of shoulder ... palm (equal to the mirrored
    right ones digit for digit), the elbow's `euler 0 3.14 0`, the fingertip offset 0 0 -0.05
    (endeffectol_joint); its left joint axes agree with ours (below);
  - derived by the mirror: the joint limits (intersected with the l_* motor config and the
    encodable ticks, README), the finger's bend `euler 0 -1 0` (the right's; the URDF's left
    finger is straight, its grippel_rjoint range 0 .. 2.57 rad is the right's -2.57 .. 0
    mirrored), and the wrist's frame `euler 0 0 -1.5707` (the mirror of the right's 0 0 1.5707).
    The URDF writes 0 0 +1.5707 there: a frame turned by 2 x 1.5707 = 3.1414 rad about the
    forearm, in which it writes the l_wrist_x axis (0 1 0) and the finger's origin
    (0 -0.02 -0.06): the same axis and place as our 0 -1 0 and 0 0.02 -0.06 to 0.19 mrad and
    4 um (3.1414 is not pi).
  - geometry, masses, actuators: the right arm's, mirrored (their nominal status: README).

  Angle convention: the same joint angle is the mirrored motion. A point of this arm at angles q
  is M times the right arm's point at the same q; the hinge axes are the right's mirrored as
  pseudo-vectors (a_left = -M a_right). The URDF's left axes say the same (0 0 -1, 0 -1 0, 1 0 0,
  0 1 0, 0 0 -1, and 0 1 0 in its turned wrist frame), and so do NICO's motor config entries for
  the l_* servos (orientation "indirect" where the right's is "direct", angle limits the negated
  right ones: the same joint-angle ranges; l_elbow_y = pi is a straight elbow, as r_elbow_y;
  l_wrist_z flipped too). Only l_wrist_x's entry ("direct" on both sides, symmetric limits) says
  nothing either way: its sign is the one to check on the robot.

  Frames: the model frame is the NICO torso frame of the URDF (x forward, y left, z up) [m].
  Joint angles [rad] as NICO's motor degrees of the l_* servos (offset, orientation, scale 2 and 4
  on the wrist: nico-left.toml).
-->
<mujoco model="nico_left_arm">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast"/>

  <default>
    <default class="nico">
      <joint type="hinge" damping="0.3" armature="0.002" frictionloss="0.01"/>
      <!-- Arm geoms collide with the world (screen, table), never with each other. -->
      <geom type="capsule" contype="2" conaffinity="1" condim="3" friction="0.8 0.01 0.001"
            rgba="0.75 0.75 0.75 1"/>
      <site size="0.004" rgba="1 0.2 0.2 1"/>
      <default class="mx64">
        <position kp="100" dampratio="1" forcerange="-6 6"/>
      </default>
      <default class="mx28">
        <position kp="30" dampratio="1" forcerange="-2.5 2.5"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="torso" childclass="nico">
      <geom name="torso" type="box" size="0.04 0.06 0.1" pos="-0.025 0 0.13" rgba="0.27 0.27 0.27 1"
            contype="0" conaffinity="0" mass="0.8"/>
      <site name="torso" pos="0 0 0"/>

      <!-- Limits: the mirror of the right arm's URDF limits (the same ranges) intersected with
           the l_* motor config angle limits and the encodable ticks 0..4095 (README). -->
      <body name="left_shoulder" pos="0 0.04 0.23">
        <joint name="l_shoulder_z" axis="0 0 -1" range="-0.4363 1.3962634"/>
        <geom name="left_shoulder" fromto="0 0 0 -0.021 0.023 0.033" size="0.022" mass="0.16"/>

        <body name="left_collarbone" pos="-0.021 0.023 0.033">
          <joint name="l_shoulder_y" axis="0 -1 0" range="-0.5235987 3.1415926"/>
          <geom name="left_collarbone" fromto="0 0 0 0 0.073 -0.023" size="0.022" mass="0.17"/>

          <body name="left_upper_arm" pos="0 0.073 -0.023">
            <joint name="l_arm_x" axis="1 0 0" range="0 1.2217"/>
            <geom name="left_upper_arm" fromto="0 0 -0.01 0 0 -0.16" size="0.024" mass="0.22"/>

            <body name="left_lower_arm" pos="0 0 -0.17" euler="0 3.14 0">
              <joint name="l_elbow_y" axis="0 1 0" range="0.8726647 3.1416"/>
              <geom name="left_lower_arm" fromto="0 0 -0.01 0 0 -0.10" size="0.021" mass="0.18"/>

              <!-- The mirror of the right's euler 0 0 1.5707 (the URDF's 0 0 +1.5707 is this
                   frame turned by 3.1414 rad about z; header comment). -->
              <body name="left_wrist" pos="0 0 -0.105" euler="0 0 -1.5707">
                <joint name="l_wrist_z" axis="0 0 -1" range="-1.5707 1.57002"/>
                <geom name="left_wrist" fromto="0 0 -0.01 0 0 -0.09" size="0.018" mass="0.08"/>

                <body name="left_palm" pos="0 0 -0.10">
                  <joint name="l_wrist_x" axis="0 -1 0" range="-0.785398163 0.78501"/>
                  <geom name="left_palm" type="box" size="0.012 0.03 0.035" pos="0 0 -0.03" mass="0.10"/>

                  <!-- Bent index finger, fixed: the mirror of the right's (URDF r_indexfinger_x,
                       rpy 0 -1 0; a rotation about y is its own mirror). The URDF's left finger
                       (grippel_rjoint) sits at 0 -0.02 -0.06 in its turned frame, our
                       0 0.02 -0.06. -->
                  <body name="left_index" pos="0 0.02 -0.06" euler="0 -1 0">
                    <geom name="left_index" fromto="0 0 0 0 0 -0.036" size="0.007" mass="0.009"
                          rgba="0.2 0.4 0.9 1"/>
                    <!-- Finger pad: the part that meets the screen, a sphere centred on the
                         fingertip (as on the right arm). Our estimate: radius 4 mm. -->
                    <geom name="left_index_pad" type="sphere" pos="0 0 -0.05" size="0.004"
                          mass="0.001" rgba="0.2 0.4 0.9 1"/>
                    <!-- URDF link `endeffectol` (joint endeffectol_joint, xyz 0 0 -0.05). -->
                    <site name="fingertip" pos="0 0 -0.05"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="l_shoulder_z" joint="l_shoulder_z" class="mx64" ctrlrange="-0.4363 1.3962634"/>
    <position name="l_shoulder_y" joint="l_shoulder_y" class="mx64" ctrlrange="-0.5235987 3.1415926"/>
    <position name="l_arm_x" joint="l_arm_x" class="mx64" ctrlrange="0 1.2217"/>
    <position name="l_elbow_y" joint="l_elbow_y" class="mx64" ctrlrange="0.8726647 3.1416"/>
    <position name="l_wrist_z" joint="l_wrist_z" class="mx28" ctrlrange="-1.5707 1.57002"/>
    <position name="l_wrist_x" joint="l_wrist_x" class="mx28" ctrlrange="-0.785398163 0.78501"/>
  </actuator>

  <keyframe>
    <!-- The mirror of the right arm's home (the same angles): fingertip about 9 cm above the
         middle of the left touchscreen, at (0.37, 0.03, 0.15) m. -->
    <key name="home" qpos="0.46 0.55 0.45 1.68 1.05 0.58" ctrl="0.46 0.55 0.45 1.68 1.05 0.58"/>
  </keyframe>
</mujoco>
