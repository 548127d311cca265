<!-- geering_arm.xml with joint damping = the viscous friction of geering_arm_friction.toml.

  The planar 2-link arm of Geering et al. (1986) in MJCF, for MuJoCo 2.2.2; the same arm
  as geering_arm.toml, which toparm checks this file against when it loads it (joint and
  actuator count, joint axes, ctrlrange = torque limits, damping = viscous friction, link
  capsules, gravity, and the mass matrix at several configurations).

  - Horizontal plane (x, y), hinge joints about z, gravity 0, no damping, armature,
    friction loss or joint limits: the open-loop dynamics are exactly the paper's.
  - Inertia given explicitly (inertiafromgeom="false"): link 1 is 10 kg at 0.2 m with
    izz 1.2 (1.6 about joint 1, as J1); link 2 is 15 kg at 0.125 m with izz
    0.43 - 15 * 0.125^2 = 0.195625 (J2 about joint 2); the hand + load is its own body,
    welded to link 2 at the tip: 6 kg with izz 0.01 (J3). ixx and iyy do not enter planar
    motion about z; they are set equal to izz to satisfy MuJoCo's triangle inequality.
  - Motors with gear 1, ctrllimited, ctrlrange = +-25 / +-9 N m (toml: torque_limit_Nm).
  - Links are capsules of radius 0.03 m (toml: radius_m) from joint to joint / tip, named
    as the toml's links. contype = conaffinity = 0: no geom collides by default; obstacles
    are added by toparm as static geoms with explicit <pair>s (reported, never solved).
-->
<mujoco model="geering_arm_friction">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 0"/>

  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom contype="0" conaffinity="0"/>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="phi" damping="1.5"/>
      <inertial pos="0.2 0 0" mass="10" diaginertia="1.2 1.2 1.2"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.4 0 0" size="0.03"/>
      <body name="link2" pos="0.4 0 0">
        <joint name="psi" damping="0.5"/>
        <inertial pos="0.125 0 0" mass="15" diaginertia="0.195625 0.195625 0.195625"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0.25 0 0" size="0.03"/>
        <body name="hand" pos="0.25 0 0">
          <inertial pos="0 0 0" mass="6" diaginertia="0.01 0.01 0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="u1" joint="phi" ctrlrange="-25 25"/>
    <motor name="u2" joint="psi" ctrlrange="-9 9"/>
  </actuator>
</mujoco>
