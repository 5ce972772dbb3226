"""Example 2: the stateful controller in a robot loop at 100 Hz, with wheel-speed commands.

The "robot" here is the unicycle model advanced between samples; on a real robot the
measurement comes from localisation and the command goes to the wheel drives.
Run: python examples/python/02_robot_loop.py
"""

import math

from flatrack import ControllerConfig, DifferentialDrive, Gains, Limits, Measurement, FlatnessController
from flatrack.core import trajectories
from flatrack.simulation.plants import rk4_unicycle

reference = trajectories.figure_eight(x_amplitude=2.0, y_amplitude=1.0, period=20.0)
config = ControllerConfig(gains=Gains.double_root(1.6), direction="forward", eps=1e-3,
                          limits=Limits(v_max=1.5, wheel_speed_max=30.0),
                          robot=DifferentialDrive(wheel_radius=0.05, track_width=0.26))
controller = FlatnessController(config, reference)
controller.reset(t0=0.0, u0=0.5)

x, y, theta = 1.8, -0.1, math.pi / 2
dt = 0.01
for k in range(2001):
    t = k * dt
    cmd = controller.step(t, Measurement(x, y, theta))
    if k % 500 == 0:
        print(f"t={t:5.1f} s  e=({cmd.e_x:+.4f}, {cmd.e_y:+.4f}) m  "
              f"wheels L/R = {cmd.wheel_left:6.2f} / {cmd.wheel_right:6.2f} rad/s")
    x, y, theta = rk4_unicycle(x, y, theta, cmd.v, cmd.omega, dt)
final = math.hypot(cmd.e_x, cmd.e_y)
print(f"final error {final:.2e} m")
assert final < 0.01
