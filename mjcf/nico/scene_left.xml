<!--
  NICO's left arm in front of its touchscreen, at the nominal place (jaxcal): scene.xml with the
  screen's place mirrored (y -> -y) for the left arm (nico_left_arm.xml).

  Nominal figures, all ours unless cited (see README.md, "Left arm"):
  - screen: the same panel as in scene.xml, 1920 x 1080 px, pixel pitch 0.248 mm (active area
    476.2 x 267.8 mm), lying flat on the table, touch surface at z = 0.065 m, centre at
    (0.40, +0.02) m: the mirror of the right arm's (0.40, -0.02), which came from the recorded
    right-arm touches; no left-arm recording was used.
  - only the place is mirrored, not the panel: a panel is no mirror image, so its pixel frame is
    the one of scene.xml: pixel x runs along -y of the robot, pixel y along -x (pixel (0, 0) is the
    far-left corner seen from the robot), z into the screen, a right-handed frame.
  - the paper gives 54 x 33 cm for the whole screen; our bezel box has that size.
  The calibration never trusts these numbers: it locates the screen (step 2 of the procedure).
-->
<mujoco model="nico_left_arm_touchscreen">
  <include file="nico_left_arm.xml"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <asset>
    <material name="table" rgba="0.55 0.42 0.3 1"/>
    <material name="bezel" rgba="0.08 0.08 0.08 1"/>
    <material name="panel" rgba="0.15 0.25 0.45 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.3 0 1.2" dir="0 0 -1"/>
    <!-- Table top at z = 0.045 m; the screen (2 cm thick) lies on it. -->
    <geom name="table" type="box" size="0.4 0.6 0.02" pos="0.35 0 0.025" material="table"
          contype="1" conaffinity="2"/>
    <body name="touchscreen" pos="0.40 0.02 0.055">
      <!-- Whole device (paper: 54 x 33 cm), contact surface at its top face. -->
      <geom name="screen" type="box" size="0.165 0.27 0.01" material="bezel" contype="1"
            conaffinity="2" friction="0.3 0.005 0.0001"/>
      <!-- Active area, visual only. -->
      <geom name="screen_active" type="box" size="0.1339 0.2381 0.0002" pos="0 0 0.0099"
            material="panel" contype="0" conaffinity="0"/>
      <site name="screen_center" pos="0 0 0.01" size="0.003"/>
      <!-- Pixel frame, as in scene.xml (not mirrored): origin at pixel (0, 0), the far-left
           corner seen from the robot; x along increasing px_x, y along increasing px_y, z into
           the screen (right-handed image convention). Units of the site frame: metres. -->
      <site name="screen_px_origin" pos="0.1339 0.2381 0.01" quat="0 0.70710678 -0.70710678 0"
            size="0.003"/>
    </body>
  </worldbody>
</mujoco>
