"""Example 7: a robot loop on the wall clock: a fixed 50 Hz rate, stamped measurements, a stale-data stop.

A real loop runs on time, not on ``k * dt``: each tick is due at ``start + k * period`` on the
monotonic clock, the reference time is the time since the first command, and a measurement older
than a timeout (by its stamp, ``Measurement.stamp``) stops the robot. The "robot" is the unicycle
advanced over the real time between ticks, its localisation (every tick, 20 ms old) lost from
1.0 s to 1.5 s. ``flatrack ros2`` (docs/ros2.md) runs the same loop on ROS 2 topics.
Run: python examples/python/07_wall_clock_loop.py   (about 4 s)
"""

import math
import time

from flatrack import ControllerConfig, DifferentialDrive, FlatnessController, Gains, Limits, Measurement
from flatrack.core import trajectories
from flatrack.simulation.plants import rk4_unicycle

RATE_HZ, TIMEOUT_S, RUN_S, AGE_S = 50.0, 0.2, 4.0, 0.02     # Hz, s, s, s
LOST = (1.0, 1.5)                                            # s: no localisation in this window

robot = DifferentialDrive.preset("turtlebot3_burger")
reference = trajectories.circle(center=(0.0, 0.5), radius=0.5, speed=0.1, phase=-math.pi / 2)
controller = FlatnessController(ControllerConfig(Gains.double_root(1.0), robot,
                                                 limits=Limits.preset("turtlebot3_burger")), reference)

x, y, theta, v, omega = 0.0, 0.0, 0.0, 0.0, 0.0              # at rest on the circle's start
period = 1.0 / RATE_HZ
start = time.monotonic()
last_tick = start
measurement = None
stale_ticks, late, k = 0, [], 0
while True:
    due = start + k * period
    k += 1
    time.sleep(max(0.0, due - time.monotonic()))
    now = time.monotonic()
    late.append(now - due)
    x, y, theta = rk4_unicycle(x, y, theta, v, omega, now - last_tick)   # the robot moved meanwhile
    last_tick, elapsed = now, now - start
    if elapsed >= RUN_S:
        break
    if not LOST[0] <= elapsed < LOST[1]:
        measurement = Measurement(x, y, theta, stamp=now - AGE_S)         # localisation, AGE_S old
    if measurement is None:
        continue                                                          # no command before a pose
    if now - measurement.stamp > TIMEOUT_S:
        v = omega = 0.0                                                   # stale: stop, start over after
        stale_ticks += 1
        controller.reset(t0=elapsed, u0=0.0)
    else:
        command = controller.step(elapsed, measurement)
        v, omega = command.v, command.omega
v = omega = 0.0                                                           # and stop on exit
error = math.hypot(*(reference.position(elapsed) - (x, y)))
late.sort()
print(f"{k} ticks, late median {late[len(late) // 2] * 1e3:.2f} ms, max {late[-1] * 1e3:.2f} ms; "
      f"{stale_ticks} stale ticks (stopped); final error {error:.3f} m")
assert stale_ticks >= (LOST[1] - LOST[0] - TIMEOUT_S + AGE_S) * RATE_HZ - 2  # stopped for the outage
assert error < 0.1                                                        # and caught up after it
