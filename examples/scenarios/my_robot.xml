<!--
  An example of a user's own robot for [plant] model = "my_robot.xml" (see
  mujoco_own_robot.toml): a 2 kg box on two wheels of radius 0.04 m, 0.20 m apart, and a rear
  ball caster; plain <velocity> servos (gain 0.5 N m s/rad) limited to 2 N m. No floor: the
  plant adds one at z = 0 when a model has none.
-->
<mujoco model="my_robot">
  <option timestep="0.001" integrator="implicitfast" cone="elliptic"/>
  <worldbody>
    <body name="chassis" pos="0 0 0.04">
      <freejoint/>
      <geom type="box" pos="-0.06 0 0.03" size="0.10 0.08 0.03" mass="2.0" contype="0" conaffinity="0"/>
      <geom name="caster" type="sphere" pos="-0.14 0 -0.03" size="0.01" mass="0" priority="1" friction="0.01 0 0"/>
      <body name="left_wheel" pos="0 0.10 0">
        <joint name="left_hinge" type="hinge" axis="0 1 0"/>
        <geom type="sphere" size="0.04" mass="0.1"/>
      </body>
      <body name="right_wheel" pos="0 -0.10 0">
        <joint name="right_hinge" type="hinge" axis="0 1 0"/>
        <geom type="sphere" size="0.04" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left_motor" joint="left_hinge" kv="0.5" forcerange="-2 2"/>
    <velocity name="right_motor" joint="right_hinge" kv="0.5" forcerange="-2 2"/>
  </actuator>
</mujoco>
