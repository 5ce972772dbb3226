"""What a simulation run is given: the :class:`Scenario` value and its settings.

A scenario names the reference trajectory, the robot's initial state, the
controller (gains, limits, robot geometry), the simulation settings and,
optionally, the sensor-in-the-loop configuration or a synthesized model. It
is the same value whether built in Python or loaded from TOML
(:func:`flatrack.load_scenario`), and it validates itself on construction and
on every :meth:`Scenario.replace`, so no simulator sees an inconsistent one.
The settings' defaults are the declarations of :mod:`flatrack.core.parameters`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from flatrack.control.common import SPAN_SLACK
from flatrack.core import parameters
from flatrack.core.law import ControllerConfig
from flatrack.core.parameters import default
from flatrack.core.limits import MAX_SAMPLES_PER_RUN, count_text
from flatrack.core.robot import DifferentialDrive
from flatrack.core.trajectories import Trajectory
from flatrack.simulation.sensing.config import SensingConfig

__all__ = ["Scenario", "InitialState", "SimulationSettings", "MetricSettings", "MODES", "MAX_SUBSTEPS",
           "MAX_SAMPLES"]

MODES = parameters.param("simulation.mode").choices
#: Largest number of RK4 substeps per controller sample (the C core's FTK_MAX_SUBSTEPS).
MAX_SUBSTEPS = parameters.MAX_SUBSTEPS
#: Largest number of samples (controller steps or output rows) of one run (see docs/limits.md).
MAX_SAMPLES = MAX_SAMPLES_PER_RUN


@dataclass(frozen=True)
class InitialState:
    """Initial state of system Q: position (m), heading (rad, CCW), speed state u (m/s).

    A heading outside [-pi, pi] is wrapped into it (through sin and cos, whose argument
    reduction is exact, unlike a remainder by the rounded 2 pi): at large angles the
    integrators lose the heading's fraction to rounding, differently in Python and C.

    Attributes
    ----------
    x, y : float
        Position of the axle midpoint, m, world frame.
    theta : float
        Heading, rad, CCW from the x axis.
    u : float
        Speed state (the speed along the heading), m/s.
    """

    x: float = default("robot.initial.x")
    y: float = default("robot.initial.y")
    theta: float = default("robot.initial.theta")
    u: float = default("robot.initial.u")

    def __post_init__(self):
        theta = self.theta
        if isinstance(theta, (int, float)) and math.isfinite(theta) and abs(theta) > math.pi:
            object.__setattr__(self, "theta", math.atan2(math.sin(theta), math.cos(theta)))


@dataclass(frozen=True)
class SimulationSettings:
    """How to simulate.

    Attributes
    ----------
    duration : float
        Horizon, s.
    mode : {"continuous", "sampled"}
        A name. ``continuous``: the closed loop as one ODE (DOP853, ``rtol``/``atol``).
        ``sampled``: the controller at ``rate_hz`` with zero-order hold of
        ``(v, omega)``, the plant integrated by fixed-step RK4 with
        ``substeps`` steps per sample.
    rate_hz : float
        Controller rate in sampled mode, Hz.
    substeps : int
        RK4 steps per controller sample (a count).
    rtol, atol : float
        Integrator tolerances in continuous mode (atol in m, rad, m/s).
    output_rate_hz : float
        Output grid in continuous mode, Hz.
    """

    duration: float = default("simulation.duration")
    mode: str = default("simulation.mode")
    rate_hz: float = default("simulation.rate_hz")
    substeps: int = default("simulation.substeps")
    rtol: float = default("simulation.rtol")
    atol: float = default("simulation.atol")
    output_rate_hz: float = default("simulation.output_rate_hz")


@dataclass(frozen=True)
class MetricSettings:
    """Metric settings.

    Attributes
    ----------
    settling_band : float
        The error below which the run counts as settled, m.
    steady_state_window : float or None
        Length of the final window the steady-state metrics average over, s; None: the
        last quarter of the run.
    """

    settling_band: float = default("metrics.settling_band")
    steady_state_window: float | None = default("metrics.steady_state_window")


def _check_number(key: str, value, *, positive: bool = False, integer: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{key}: must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"{key}: must be > 0, got {value!r}")
    if integer and value != int(value):
        raise ValueError(f"{key}: must be a whole number, got {value!r}")


@dataclass(frozen=True)
class Scenario:
    """A complete, validated simulation scenario (immutable).

    Attributes
    ----------
    name : str
    trajectory : Trajectory
        The reference ``p_d(t)`` of the axle midpoint.
    initial : InitialState
    controller : ControllerConfig
        Gains, direction, eps, limits; ``controller.robot`` is the robot
        geometry the controller assumes.
    simulation : SimulationSettings
    metrics : MetricSettings
    sensing : SensingConfig or None
        Sensors, estimator, loop rates and disturbances: present, the run is
        the sensor-in-the-loop simulation.
    model : ModelSpec or None
        A synthesized model (:class:`flatrack.synthesis.scenario.ModelSpec`)
        to simulate instead of the differential-drive robot.
    plant : PlantSpec or None
        The simulated robot (:class:`flatrack.simulation.plants.PlantSpec`);
        None: the kinematic unicycle.
    outer_loop : ObserverConfig or MPCConfig or None
        The outer loop replacing the law's own PD/PID (an
        :class:`~flatrack.control.observer.ObserverConfig` or
        :class:`~flatrack.control.mpc.MPCConfig`: anything whose
        ``make(config, trajectory)`` returns a controller); None: the flatness
        law. It needs a sampled or sensor-based run.
    source : str
        File path, or ``"<python>"``.
    tune : TuneSettings or None
        The ``[tune]`` table (:class:`flatrack.core.initial_error.TuneSettings`): what ``flatrack tune``
        assumes beyond the scenario, such as a stated initial-error distribution; runs ignore it.
    raw : dict
        The TOML table it was loaded from (empty when built in Python).

    Raises
    ------
    ValueError
        Inconsistent settings (sample counts over :data:`MAX_SAMPLES`, a
        duration outside the reference's time span, ...), naming the key.
    """

    name: str
    trajectory: Trajectory
    initial: InitialState
    controller: ControllerConfig
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    metrics: MetricSettings = field(default_factory=MetricSettings)
    sensing: SensingConfig | None = None
    model: Any = None
    plant: Any = None
    outer_loop: Any = None
    source: str = "<python>"
    raw: dict = field(default_factory=dict)
    tune: Any = None

    def __post_init__(self):
        if not isinstance(self.controller, ControllerConfig):
            raise ValueError(f"controller: must be a ControllerConfig, got {type(self.controller).__name__}")
        if not isinstance(self.trajectory, Trajectory):
            raise ValueError(f"trajectory: must be a Trajectory, got {type(self.trajectory).__name__}")
        ini = self.initial
        for name in ("x", "y", "theta", "u"):
            _check_number(f"robot.initial.{name}", getattr(ini, name))
        sim = self.simulation
        if sim.mode not in MODES:
            raise ValueError(f"simulation.mode: must be one of {', '.join(MODES)}, got {sim.mode!r}")
        for name in ("duration", "rate_hz", "rtol", "atol", "output_rate_hz"):
            _check_number(f"simulation.{name}", getattr(sim, name), positive=True)
        _check_number("simulation.substeps", sim.substeps, positive=True, integer=True)
        if sim.substeps > MAX_SUBSTEPS:
            raise ValueError(f"simulation.substeps: must be <= {MAX_SUBSTEPS}, got {sim.substeps}")
        if sim.mode == "sampled" and sim.duration * sim.rate_hz > MAX_SAMPLES:
            raise ValueError(f"simulation.rate_hz: duration * rate_hz exceeds {count_text(MAX_SAMPLES)} samples "
                             "(the cap per run)")
        if sim.duration * sim.output_rate_hz > MAX_SAMPLES:
            raise ValueError(f"simulation.output_rate_hz: duration * output_rate_hz exceeds {count_text(MAX_SAMPLES)} "
                             "samples (the cap per run)")
        span = self.trajectory.t_span
        if span is not None and (sim.duration > span[1] + SPAN_SLACK or span[0] > SPAN_SLACK):
            raise ValueError(f"simulation.duration: the reference is defined on [{span[0]:g}, {span[1]:g}] s; "
                             f"duration {sim.duration:g} s leaves it")
        if self.outer_loop is not None and self.sensing is None and sim.mode == "continuous":
            raise ValueError(f"controller.{getattr(self.outer_loop, 'key', 'outer_loop')}: needs "
                             f'simulation.mode = "sampled" (or the sensor sections); the continuous mode runs '
                             f"the law's own PD/PID")
        if self.sensing is not None and not isinstance(self.sensing, SensingConfig):
            raise ValueError(f"sensing: must be a SensingConfig, got {type(self.sensing).__name__}")
        if self.plant is not None and self.sensing is None and sim.mode == "continuous":
            raise ValueError('simulation.mode: a plant other than the kinematic unicycle runs sampled: set mode = '
                             '"sampled" (continuous mode integrates the kinematic closed loop as one ODE)')

    @property
    def robot(self) -> DifferentialDrive:
        """The robot geometry the controller assumes."""
        return self.controller.robot

    def replace(self, **changes) -> "Scenario":
        """A copy with fields replaced (validated again)."""
        return replace(self, **changes)
