"""Example 6: time a planner's path (poses every 5 cm, as a Nav2 nav_msgs/Path gives them) under a
TurtleBot3 Burger's limits, then track it with the stateful controller from rest.

Run: python examples/python/06_timed_path.py   (needs the [path] extra: pip install 'flatrack[path]')
"""

import math
from dataclasses import replace

import numpy as np

from flatrack import ControllerConfig, DifferentialDrive, FlatnessController, Gains, Limits, Measurement, trajectories
from flatrack.simulation.plants import rk4_unicycle

# An L-shaped corridor: 1.5 m east, a quarter turn of radius 0.6 m, 1.5 m north (m, world frame).
s = np.arange(0.0, 1.5, 0.05)
turn = np.linspace(-math.pi / 2, 0.0, 13)[1:]
path = np.vstack([np.column_stack([s, 0 * s]),
                  np.column_stack([1.5 + 0.6 * np.cos(turn), 0.6 + 0.6 * np.sin(turn)]),
                  np.column_stack([np.full(29, 2.1), 0.6 + np.arange(1, 30) * 0.05])])

robot = DifferentialDrive.preset("turtlebot3_burger")
# The preset's speed, turn-rate and wheel limits, and a tangential acceleration (it publishes none).
limits = replace(Limits.preset("turtlebot3_burger"), a_max=0.5)       # m/s^2
reference = trajectories.from_path(path, robot, limits, limit_fraction=0.9)
info = reference.info
print(f"{len(path)} poses, {info['length_m']:.2f} m: {info['duration_s']:.2f} s rest to rest "
      f"(TOPP-RA's optimum {info['optimal_duration_s']:.2f} s); largest share of each limit: "
      + ", ".join(f"{k} {v:.3f}" for k, v in info["ratios"].items()))

ctl = FlatnessController(ControllerConfig(Gains.double_root(1.5), robot, limits=limits), reference)
ctl.reset(t0=0.0, u0=0.0)                                   # from rest
x, y, theta = 0.0, 0.03, 0.0                                # 3 cm off the path's start (m, m, rad)
dt = 0.02                                                   # 50 Hz
worst_late = 0.0
for k in range(int(reference.t_span[1] / dt) + 1):
    t = k * dt
    cmd = ctl.step(t, Measurement(x, y, theta))
    assert max(abs(cmd.wheel_left), abs(cmd.wheel_right)) <= limits.wheel_speed_max * (1 + 1e-12)
    if t > 0.5 * reference.t_span[1]:
        worst_late = max(worst_late, math.hypot(cmd.e_x, cmd.e_y))
    x, y, theta = rk4_unicycle(x, y, theta, cmd.v, cmd.omega, dt)
print(f"tracking error over the second half: at most {worst_late * 100:.2f} cm")
assert worst_late < 0.01
