<!-- A 4-joint arm that holds a pen: an example to try `jaxcal robot init` on (docs/new_robot.md).
     Its pen is the body "pen"; the tip is 8.5 cm along the pen's x axis. -->
<mujoco model="my_arm">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <geom name="base" type="cylinder" size="0.045 0.025" pos="0 0 0.025" mass="0.8"/>
      <body name="turret" pos="0 0 0.05">
        <joint name="turn" axis="0 0 1" range="-2.6 2.6"/>
        <geom name="turret" type="capsule" fromto="0 0 0.03 0 0 0.07" size="0.025" mass="0.3"/>
        <body name="arm" pos="0 0 0.07">
          <joint name="lift" axis="0 1 0" range="-1.5 1.5"/>
          <geom name="arm" type="capsule" fromto="0 0 0 0 0 0.2" size="0.02" mass="0.3"/>
          <body name="forearm" pos="0 0 0.2">
            <joint name="bend" axis="0 1 0" range="-0.3 2.7"/>
            <geom name="forearm" type="capsule" fromto="0 0 0 0.18 0 0" size="0.016" mass="0.2"/>
            <body name="pen" pos="0.18 0 0">
              <joint name="tilt" axis="0 1 0" range="-2.2 2.2"/>
              <geom name="pen" type="capsule" fromto="0 0 0 0.08 0 0" size="0.005" mass="0.04"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
