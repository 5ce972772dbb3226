"""Example 1: track the paper's circle (R = 5 m, centre (1, 4), 5 m/s) and check the closed form.

Run: python examples/python/01_track_circle.py
The same scenario runs in C in examples/c/01_track_circle.c.
"""

import flatrack
from flatrack.apps.report import paper_scenario_path

scenario = flatrack.load_scenario(paper_scenario_path("case6_circle_A.toml"))
result = flatrack.simulate(scenario)
m = result.metrics
print(f"{scenario.name}: max |e| {m['max_deviation_m']:.3f} m, settled within "
      f"{m['settling_band_m']} m after {m['settling_time_s']:.2f} s, "
      f"max |simulated - closed form| {m['closed_form_max_abs_diff_m']:.1e} m")
assert m["closed_form_max_abs_diff_m"] < 1e-8
