"""Example 3: load the example scenarios (waypoints with PID and limits; a text expression driven
back and forth), simulate them and save the standard outputs.

Run: python examples/python/03_custom_scenarios.py [OUT_DIR]
"""

import sys
from pathlib import Path

import flatrack
from flatrack.apps.plotting import plot_run

here = Path(__file__).resolve().parent.parent / "scenarios"
out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")
for name in ("waypoints_pid.toml", "expression_bidirectional.toml"):
    scenario = flatrack.load_scenario(here / name)
    result = flatrack.simulate(scenario)
    target = out / Path(name).stem
    target.mkdir(parents=True, exist_ok=True)
    result.write_metrics(target / "metrics.json")
    result.write_csv(target / "trajectory.csv")
    plot_run(result, target)
    m = result.metrics
    print(f"{scenario.name}: final |e| {m['final_error_m']:.2e} m, saturated {m['time_saturated_s']:.2f} s, "
          f"near u = 0 {m['time_near_singular_s']:.2f} s -> {target}")
