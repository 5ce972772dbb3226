<!--
  A 15.5 kg indoor differential-drive base for flatrack's MuJoCo plant
  (flatrack.simulation.mujoco_plant): the mobile base of the Hello Robot Stretch 2.

  Source of the figures: MuJoCo Menagerie, hello_robot_stretch/stretch.xml
  (github.com/google-deepmind/mujoco_menagerie), a description of the Hello Robot Stretch 2
  released under the Clear BSD License, Copyright (c) 2022 Hello Robot Inc. Figures carried
  over, written anew as MJCF; no file is copied. Only the base is modelled: no mast, lift,
  arm or head.

  Published figures used as given:
    base_link    15.0 kg; frame on the floor below the axle midpoint
    wheels       at x = 0, y = +-0.17035 m, axle 0.0508 m above the floor (rolling radius
                 0.0508 m), collision width 0.025 m, 0.15 kg each
    caster       a sphere of radius 0.02 m at x = -0.24 m touching the floor
    laser        0.24 kg at (0.004, 0, 0.1664) m
    motors       torque 3 N m at full command (motor gear 3, command range +-1) and joint
                 damping 0.3 N m s/rad: a stall torque of 3 N m and a no-load speed of
                 3 / 0.3 = 10 rad/s (0.508 m/s)

  Chosen figures (not published in the source):
    base_link inertia: a uniform box 0.34 x 0.33 x 0.15 m (the base's footprint) from 0.01 m to
    0.16 m above the floor, centred at x = -0.10 m, so the centre of mass sits 0.10 m behind
    the axle and the caster carries about 40 % of the weight; the wheels' inertia that of
    uniform discs; the laser's a small 1e-4 kg m^2; the speed servos' gain 2 N m s/rad (time
    constant about 10 ms with the robot's mass); the robot's limits used with it, 0.3 m/s and
    1.0 rad/s (in the scenario's [robot] table).

  Modelling choices as in turtlebot3_burger.xml (docs/physics.md): sphere wheel contacts;
  caster friction 0.01 with priority over the floor's; contact solref 0.004 s; the motor's
  torque-speed line as back-EMF joint damping plus a speed servo clamped at the stall torque.
-->
<mujoco model="stretch2_base">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic"/>

  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>

  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.7 0.7 0.7" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="4 4" texuniform="true"/>
  </asset>

  <default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" damping="0.3"/>
      <general gaintype="fixed" biastype="affine" gainprm="2" biasprm="0 0 -1.7"
               forcelimited="true" forcerange="-3 3" ctrllimited="true" ctrlrange="-10 10"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" friction="1 0.005 0.0001" material="floor"/>
    <light name="sun" directional="true" castshadow="false" pos="0 0 3" dir="0.3 0.3 -1"/>
    <body name="base_link" pos="0 0 0">
      <freejoint name="base"/>
      <inertial pos="-0.10 0 0.085" mass="15.0" diaginertia="0.16425 0.172625 0.280625"/>
      <geom class="visual" type="box" pos="-0.10 0 0.085" size="0.17 0.165 0.075" rgba="0.9 0.9 0.9 1"/>
      <geom name="caster" type="sphere" size="0.02" pos="-0.24 0 0.02" condim="3" solref="0.004 1"
            priority="1" friction="0.01 0 0" rgba="0.8 0 0 1"/>
      <body name="laser" pos="0.004 0 0.1664">
        <inertial pos="0 0 0" mass="0.24" diaginertia="1e-4 1e-4 1e-4"/>
        <geom class="visual" type="cylinder" size="0.035 0.02" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="link_left_wheel" pos="0 0.17035 0.0508">
        <joint name="joint_left_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.15" diaginertia="1.0458650e-04 1.9354800e-04 1.0458650e-04"/>
        <geom name="left_wheel_contact" type="sphere" size="0.0508" condim="3" solref="0.004 1"
              friction="1 0.005 0.0001" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.0508 0.0125" quat="0.70710678 0.70710678 0 0"
              rgba="0.4 0.4 0.4 1"/>
      </body>
      <body name="link_right_wheel" pos="0 -0.17035 0.0508">
        <joint name="joint_right_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.15" diaginertia="1.0458650e-04 1.9354800e-04 1.0458650e-04"/>
        <geom name="right_wheel_contact" type="sphere" size="0.0508" condim="3" solref="0.004 1"
              friction="1 0.005 0.0001" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.0508 0.0125" quat="0.70710678 0.70710678 0 0"
              rgba="0.4 0.4 0.4 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="left_wheel_servo" joint="joint_left_wheel" class="wheel"/>
    <general name="right_wheel_servo" joint="joint_right_wheel" class="wheel"/>
  </actuator>
</mujoco>
