"""flatrack: trajectory tracking of wheeled mobile robots by differential flatness.

The controller linearises the differential-drive robot exactly (a class C
static feedback after a class I dynamic extension) and tracks the reference
with a linear PD/PID loop per axis, so the tracking error obeys
``e'' + kd e' + kp e = 0`` from any initial state.

Quick start::

    import flatrack
    scenario = flatrack.load_scenario("circle.toml")
    result = flatrack.simulate(scenario)
    print(result.metrics["max_deviation_m"])
"""

from flatrack.control.flatness import Command, ControllerConfig, Limits, Measurement, TrackingController, control_law
from flatrack.errors import ExpressionError, FlatrackError, ScenarioError
from flatrack.core.gains import Gains
from flatrack.core.robot import DifferentialDrive
from flatrack.io.scenario import Scenario, load_scenario, scenario_from_dict
from flatrack.simulation.simulate import SimulationResult, simulate
from flatrack.core import trajectories

__version__ = "0.1.0"

__all__ = ["Command", "ControllerConfig", "Limits", "Measurement", "TrackingController", "control_law",
           "ExpressionError", "FlatrackError", "ScenarioError", "Gains", "DifferentialDrive", "Scenario",
           "load_scenario", "scenario_from_dict", "SimulationResult", "simulate", "trajectories",
           "__version__"]
