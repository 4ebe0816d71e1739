<!--
  NICO humanoid, right arm (6 DoF + fixed bent index finger), written for jaxcal.

  Kinematic figures (joint origins, orientations, axes, limits, fingertip frame) are taken from the
  public NICO URDF `nico_upper_rh6d_r.urdf` (MIT, (c) 2025 jgavura; see mjcf/nico/README.md), the
  joint limits are intersected with the NICO motor config `nico_humanoid_upper_rh7d_ukba.json`.
  Geometry, masses and actuator figures are our own nominal estimates (README: "What is nominal").

  Frames: the model frame is the NICO torso frame of the URDF (x forward, y left, z up) [m].
  Joint angles are the URDF's angles [rad]: e.g. r_elbow_y = pi is a straight elbow.
-->
<mujoco model="nico_right_arm">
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

      <body name="right_shoulder" pos="0 -0.04 0.23">
        <joint name="r_shoulder_z" axis="0 0 1" range="-0.4363 1.3963"/>
        <geom name="right_shoulder" fromto="0 0 0 -0.021 -0.023 0.033" size="0.022" mass="0.16"/>

        <body name="right_collarbone" pos="-0.021 -0.023 0.033">
          <joint name="r_shoulder_y" axis="0 -1 0" range="-0.5236 3.14005"/>
          <geom name="right_collarbone" fromto="0 0 0 0 -0.073 -0.023" size="0.022" mass="0.17"/>

          <body name="right_upper_arm" pos="0 -0.073 -0.023">
            <joint name="r_arm_x" axis="-1 0 0" range="0 1.2217"/>
            <geom name="right_upper_arm" fromto="0 0 -0.01 0 0 -0.16" size="0.024" mass="0.22"/>

            <body name="right_lower_arm" pos="0 0 -0.17" euler="0 3.14 0">
              <joint name="r_elbow_y" axis="0 1 0" range="0.8726 3.1416"/>
              <geom name="right_lower_arm" fromto="0 0 -0.01 0 0 -0.10" size="0.021" mass="0.18"/>

              <body name="right_wrist" pos="0 0 -0.105" euler="0 0 1.5707">
                <joint name="r_wrist_z" axis="0 0 1" range="-1.57002 1.5707"/>
                <geom name="right_wrist" fromto="0 0 -0.01 0 0 -0.09" size="0.018" mass="0.08"/>

                <body name="right_palm" pos="0 0 -0.10">
                  <joint name="r_wrist_x" axis="0 -1 0" range="-0.785398163 0.78501"/>
                  <geom name="right_palm" type="box" size="0.012 0.03 0.035" pos="0 0 -0.03" mass="0.10"/>

                  <!-- Bent index finger: fixed in NICO's touch experiments (URDF joint
                       r_indexfinger_x, type fixed, rpy 0 -1 0). -->
                  <body name="right_index" pos="0 -0.02 -0.06" euler="0 -1 0">
                    <geom name="right_index" fromto="0 0 0 0 0 -0.036" size="0.007" mass="0.009"
                          rgba="0.2 0.4 0.9 1"/>
                    <!-- Finger pad: the part that meets the screen, a sphere centred on the
                         fingertip so that a touch lands where FK puts the fingertip (the
                         screen reports the pad's contact point, which lies on the surface
                         normal through the centre). Our estimate: radius 4 mm. -->
                    <geom name="right_index_pad" type="sphere" pos="0 0 -0.05" size="0.004"
                          mass="0.001" rgba="0.2 0.4 0.9 1"/>
                    <!-- URDF link `endeffector` (joint endeffector_joint, xyz 0 0 -0.05). -->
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
    <position name="r_shoulder_z" joint="r_shoulder_z" class="mx64" ctrlrange="-0.4363 1.3963"/>
    <position name="r_shoulder_y" joint="r_shoulder_y" class="mx64" ctrlrange="-0.5236 3.14005"/>
    <position name="r_arm_x" joint="r_arm_x" class="mx64" ctrlrange="0 1.2217"/>
    <position name="r_elbow_y" joint="r_elbow_y" class="mx64" ctrlrange="0.8726 3.1416"/>
    <position name="r_wrist_z" joint="r_wrist_z" class="mx28" ctrlrange="-1.57002 1.5707"/>
    <position name="r_wrist_x" joint="r_wrist_x" class="mx28" ctrlrange="-0.785398163 0.78501"/>
  </actuator>

  <keyframe>
    <!-- Fingertip about 9 cm above the middle of the touchscreen (0.37, -0.03, 0.15) m, in the
         posture family of the recorded NICO touches (found with our IK, rest pose = their mean). -->
    <key name="home" qpos="0.46 0.55 0.45 1.68 1.05 0.58" ctrl="0.46 0.55 0.45 1.68 1.05 0.58"/>
  </keyframe>
</mujoco>
