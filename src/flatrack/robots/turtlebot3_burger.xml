<!--
  TurtleBot3 Burger for flatrack's MuJoCo plant (flatrack.simulation.mujoco_plant).

  Source of the figures: ROBOTIS TurtleBot3 description, turtlebot3_description/urdf/
  turtlebot3_burger.urdf (github.com/ROBOTIS-GIT/turtlebot3), licensed Apache-2.0; motor
  figures from the ROBOTIS e-Manual of the DYNAMIXEL XL430-W250 (12 V): stall torque 1.5 N m,
  no-load speed 61 rpm. Figures carried over, written anew as MJCF; no file is copied.

  Published figures used as given:
    base_link    0.82573504 kg, inertia about its centre of mass (kg m^2)
                 ixx 2.2124416e-03  iyy 2.1193702e-03  izz 2.0064271e-03
                 ixy -1.2294101e-05 ixz 3.4938785e-05  iyz -5.0120904e-06
                 base_link 0.010 m above the floor (base_footprint)
    wheels       radius 0.033 m, width 0.018 m, at x = 0, y = +-0.080 m, 0.023 m above base_link;
                 0.028498940 kg each, inertia 1.1175580e-05 / 2.0712558e-05 (axle) / 1.1192413e-05
                 (the products of inertia, below 1e-8, are dropped)
    caster       0.005 kg at x = -0.081 m (URDF placeholder inertia 0.001 kept)
    lidar        0.114 kg at (-0.032, 0, 0.172) m from base_link (URDF placeholder inertia 0.001 kept)
    limits       0.22 m/s, 2.84 rad/s (the robot's published maximum speeds; they live in the
                 scenario's [robot] table, not here)

  Modelling choices (docs/physics.md measures each):
    - centre of mass of base_link at the centre of its collision box, (-0.032, 0, 0.070) m from
      base_link, not at the URDF's inertial origin (0, 0, 0): there it would sit on the axle
      line, below the axle, and the caster would carry almost nothing;
    - wheel contact: a sphere of the wheel radius (one contact point, no scrub in turns); the
      URDF's cylinder is kept as a visual geom only;
    - caster: a 5 mm sphere touching the floor (in the URDF it floats about 2 mm above it) with
      its own friction 0.01 taking priority over the floor's (a ball caster rolls; MuJoCo would
      otherwise combine the two surfaces' frictions by their maximum, 1);
    - contacts of wheels and caster: solref 0.004 s (stiffer than the default 0.02 s, which lets
      the wheels sink 0.3 mm and shrinks the rolling radius by 0.4 %);
    - wheel servos: the motor's torque-speed line (stall torque 1.5 N m at 0 rad/s, zero torque
      at the no-load speed 61 rpm = 6.388 rad/s) is a voltage-limited motor: back-EMF as joint
      damping 1.5 / 6.388 = 0.2348 N m s/rad and a speed servo of gain 0.1 N m s/rad whose
      output (the voltage term) is clamped to the stall torque. Unloaded, the wheel speed then
      converges to the command; the gain (time constant about 6 ms with the robot's mass) is a
      choice, the XL430's internal loop gains are not published in these units.
-->
<mujoco model="turtlebot3_burger">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic"/>

  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>

  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.7 0.7 0.7" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="10 10" texuniform="true"/>
  </asset>

  <default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" damping="0.2348"/>
      <general gaintype="fixed" biastype="affine" gainprm="0.1" biasprm="0 0 0.1348"
               forcelimited="true" forcerange="-1.5 1.5" ctrllimited="true" ctrlrange="-6.388 6.388"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" friction="1 0.005 0.0001" material="floor"/>
    <light name="sun" directional="true" castshadow="false" pos="0 0 3" dir="0.3 0.3 -1"/>
    <body name="base_link" pos="0 0 0.010">
      <freejoint name="base"/>
      <inertial pos="-0.032 0 0.070" mass="0.82573504"
                fullinertia="2.2124416e-03 2.1193702e-03 2.0064271e-03 -1.2294101e-05 3.4938785e-05 -5.0120904e-06"/>
      <geom class="visual" type="box" pos="-0.032 0 0.070" size="0.070 0.070 0.0715" rgba="0.3 0.3 0.3 1"/>
      <body name="base_scan" pos="-0.032 0 0.172">
        <inertial pos="0 0 0" mass="0.114" diaginertia="0.001 0.001 0.001"/>
        <geom class="visual" type="cylinder" pos="0.015 0 -0.0065" size="0.055 0.01575" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="caster_back_link" pos="-0.081 0 -0.005">
        <inertial pos="0 0 0" mass="0.005" diaginertia="0.001 0.001 0.001"/>
        <geom name="caster" type="sphere" size="0.005" condim="3" solref="0.004 1" priority="1" friction="0.01 0 0"
              rgba="0.6 0.6 0.6 1"/>
      </body>
      <body name="wheel_left_link" pos="0 0.080 0.023">
        <joint name="wheel_left_joint" class="wheel"/>
        <inertial pos="0 0 0" mass="0.028498940" diaginertia="1.1175580e-05 2.0712558e-05 1.1192413e-05"/>
        <geom name="wheel_left_contact" type="sphere" size="0.033" condim="3" solref="0.004 1" friction="1 0.005 0.0001"
              rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.033 0.009" quat="0.70710678 0.70710678 0 0" rgba="0.2 0.2 0.2 1"/>
      </body>
      <body name="wheel_right_link" pos="0 -0.080 0.023">
        <joint name="wheel_right_joint" class="wheel"/>
        <inertial pos="0 0 0" mass="0.028498940" diaginertia="1.1175580e-05 2.0712558e-05 1.1192413e-05"/>
        <geom name="wheel_right_contact" type="sphere" size="0.033" condim="3" solref="0.004 1" friction="1 0.005 0.0001"
              rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.033 0.009" quat="0.70710678 0.70710678 0 0" rgba="0.2 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="wheel_left_servo" joint="wheel_left_joint" class="wheel"/>
    <general name="wheel_right_servo" joint="wheel_right_joint" class="wheel"/>
  </actuator>
</mujoco>
