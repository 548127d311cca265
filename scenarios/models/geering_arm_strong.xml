<!--
  models/geering_arm.xml with four times the torque (ctrlrange +-100 / +-36 N m), the
  MJCF of scenarios/models/geering_arm_strong.toml.
-->
<mujoco model="geering_arm">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 0"/>

  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom contype="0" conaffinity="0"/>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="phi"/>
      <inertial pos="0.2 0 0" mass="10" diaginertia="1.2 1.2 1.2"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.4 0 0" size="0.03"/>
      <body name="link2" pos="0.4 0 0">
        <joint name="psi"/>
        <inertial pos="0.125 0 0" mass="15" diaginertia="0.195625 0.195625 0.195625"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0.25 0 0" size="0.03"/>
        <body name="hand" pos="0.25 0 0">
          <inertial pos="0 0 0" mass="6" diaginertia="0.01 0.01 0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="u1" joint="phi" ctrlrange="-100 100"/>
    <motor name="u2" joint="psi" ctrlrange="-36 36"/>
  </actuator>
</mujoco>
