"""Example 4: adding a controller means writing one class; the simulators stay as they are.

A minimal tracker in the robot frame (a proportional law on the along-track and cross-track
errors, reference speed and turn rate as feedforward) implements the Controller interface
(`name`, `reset`, `step`, `speed_state`) and runs in the sampled simulator on the same plant,
reference and initial state as the flatness controller of the scenario.
Run: python examples/python/04_custom_controller.py
"""

import math

import flatrack
from flatrack import Command, DifferentialDrive, Measurement
from flatrack.core import trajectories
from flatrack.simulation.sampled import simulate_sampled


class CrossTrackController:
    """v = v_r cos(e_th) + k_x e_x, omega = omega_r + k_y v_r e_y + k_th sin(e_th) (robot-frame errors)."""

    name = "cross-track"

    def __init__(self, trajectory, robot: DifferentialDrive, k_x=2.0, k_y=4.0, k_th=3.0):
        self.trajectory, self.robot = trajectory, robot
        self.k_x, self.k_y, self.k_th = k_x, k_y, k_th
        self.reset()

    def reset(self, t0=0.0, u0=0.0, *, robots=None):
        if robots is not None:
            raise ValueError("this example controller drives one robot")
        self.v = float(u0)

    @property
    def speed_state(self):
        return self.v

    def step(self, t, m: Measurement, *, outer_update=True) -> Command:
        (xr, yr), (vxr, vyr), (axr, ayr) = self.trajectory.derivatives(t, 2)
        v_r = math.hypot(vxr, vyr)
        th_r = math.atan2(vyr, vxr)
        omega_r = (vxr * ayr - vyr * axr) / max(v_r ** 2, 1e-9)
        c, s = math.cos(m.theta), math.sin(m.theta)
        e_x = c * (xr - m.x) + s * (yr - m.y)
        e_y = -s * (xr - m.x) + c * (yr - m.y)
        e_th = math.atan2(math.sin(th_r - m.theta), math.cos(th_r - m.theta))
        self.v = v_r * math.cos(e_th) + self.k_x * e_x
        omega = omega_r + self.k_y * v_r * e_y + self.k_th * math.sin(e_th)
        wl, wr = self.robot.wheel_speeds(self.v, omega)
        return Command(self.v, omega, float(wl), float(wr), 0.0, 0.0, 0.0, m.x - xr, m.y - yr)


robot = DifferentialDrive.preset("paper_cases")
scenario = flatrack.scenario_from_dict({
    "name": "custom controller", "trajectory": {"kind": "circle", "center": [0, 0], "radius": 2.0, "speed": 1.0},
    "robot": {"preset": "paper_cases", "initial": {"x": 2.2, "y": 0.0, "theta": 1.4, "u": 1.0}},
    "controller": {"a": 2.0}, "simulation": {"mode": "sampled", "duration": 15.0, "rate_hz": 100.0}})
mine = simulate_sampled(scenario, controller=CrossTrackController(scenario.trajectory, robot))
flat = simulate_sampled(scenario)
for label, res in (("cross-track", mine), ("flatness", flat)):
    print(f"{label:12s} final error {res.metrics['final_error_m']:.2e} m, "
          f"max deviation {res.metrics['max_deviation_m']:.3f} m")
assert mine.info["controller"] == "cross-track"
assert mine.metrics["final_error_m"] < 0.02 and flat.metrics["final_error_m"] < 1e-3
