"""Example 5: adding a plant means writing one class; the controller never sees the difference.

A robot whose wheels follow their commands with a first-order lag (a motor time constant)
implements the Plant interface (`reset`, `advance` returning the true state) on top of the
shipped RK4 unicycle step, and runs under the scenario's flatness controller. The lag is
what the controller's model lacks, so the tracking error no longer follows the closed form.
Run: python examples/python/05_custom_plant.py
"""

import math
from dataclasses import replace

import flatrack
from flatrack.apps.report import paper_scenario_path
from flatrack.simulation.plants import PlantState, rk4_unicycle
from flatrack.simulation.sampled import simulate_sampled


class LaggingWheels:
    """Wheel speeds approach their commands with time constant ``tau`` (s); geometry r, d in m."""

    def __init__(self, wheel_radius, track_width, tau=0.05):
        self.r, self.d, self.tau = wheel_radius, track_width, tau

    def reset(self, x, y, theta, wheel_left, wheel_right, *, dt, steps):
        self.state = PlantState(x, y, theta, 0.5 * self.r * (wheel_left + wheel_right), 0.0,
                                wheel_left, wheel_right, 0.0, 0.0)
        return self.state

    def advance(self, command, dt):
        s, keep = self.state, math.exp(-dt / self.tau)
        wl = command.wheel_left + (s.wheel_left - command.wheel_left) * keep
        wr = command.wheel_right + (s.wheel_right - command.wheel_right) * keep
        v, omega = 0.5 * self.r * (wl + wr), self.r * (wr - wl) / self.d
        x, y, theta = rk4_unicycle(s.x, s.y, s.theta, v, omega, dt)
        self.state = PlantState(x, y, theta, v, omega, wl, wr, s.wheel_angle_left + wl * dt,
                                s.wheel_angle_right + wr * dt)
        return self.state


scenario = flatrack.load_scenario(paper_scenario_path("case4_cubic_polynomial_A.toml"))
scenario = scenario.replace(simulation=replace(scenario.simulation, mode="sampled", rate_hz=200.0))
robot = scenario.robot
ideal = simulate_sampled(scenario)
lagging = simulate_sampled(scenario, plant=LaggingWheels(robot.wheel_radius, robot.track_width, tau=0.05))
for label, res in (("ideal wheels", ideal), ("50 ms wheel lag", lagging)):
    print(f"{label:16s} steady-state error {res.metrics['steady_state_mean_error_m']:.2e} m")
assert lagging.info["plant"] == "LaggingWheels"
assert ideal.metrics["steady_state_mean_error_m"] < 1e-3 < lagging.metrics["max_deviation_m"]
