"""Scenario files (TOML): loading, validation and the :class:`Scenario` value.

A scenario names a reference trajectory, the robot and its initial state,
the controller and the simulation settings; the schema is documented in
``docs/scenarios.md``. Every problem is reported as one
:class:`~flatrack.errors.ScenarioError` naming the file and the dotted key.

Extensions (sensor-based operation, synthesized models) add sections through
:func:`register_section`; their parsers receive a :class:`Section` reader.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from flatrack.core import trajectories as tr
from flatrack.control.flatness import DIRECTIONS, ControllerConfig, Limits
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.core.gains import Gains
from flatrack.core.robot import DifferentialDrive
from flatrack.io.tables import POLE_MAX, Section, is_finite_number, read_toml, show_value

__all__ = ["Scenario", "InitialState", "SimulationSettings", "MetricSettings",
           "load_scenario", "scenario_from_dict", "register_section", "TRAJECTORY_KINDS", "MODES"]

TRAJECTORY_KINDS = ("sinusoid", "figure_eight", "superellipse", "polynomial", "circle",
                    "waypoints", "expression", "csv")
MODES = ("continuous", "sampled")


@dataclass(frozen=True)
class InitialState:
    """Initial state of system Q: position (m), heading (rad, CCW), speed state u (m/s)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    u: float = 0.0


@dataclass(frozen=True)
class SimulationSettings:
    """How to simulate.

    Attributes
    ----------
    duration : float
        Horizon, s.
    mode : {"continuous", "sampled"}
        ``continuous``: the closed loop as one ODE (DOP853, ``rtol``/``atol``).
        ``sampled``: the controller at ``rate_hz`` with zero-order hold of
        ``(v, omega)``, the plant integrated by fixed-step RK4 with
        ``substeps`` steps per sample.
    rate_hz : float
        Controller rate in sampled mode, Hz.
    substeps : int
        RK4 steps per controller sample.
    rtol, atol : float
        Integrator tolerances in continuous mode (atol in m, rad, m/s).
    output_rate_hz : float
        Output grid in continuous mode, Hz.
    """

    duration: float = 20.0
    mode: str = "continuous"
    rate_hz: float = 1000.0
    substeps: int = 1
    rtol: float = 1e-11
    atol: float = 1e-12
    output_rate_hz: float = 100.0


@dataclass(frozen=True)
class MetricSettings:
    """Metric settings: settling band (m) and steady-state window (s, None = last quarter)."""

    settling_band: float = 0.01
    steady_state_window: float | None = None


@dataclass(frozen=True)
class Scenario:
    """A complete, validated simulation scenario (immutable).

    Attributes
    ----------
    name : str
    trajectory : Trajectory
        The reference ``p_d(t)``.
    trajectory_spec : dict
        The ``[trajectory]`` table as given (for reports and the C backend).
    initial : InitialState
    controller : ControllerConfig
        Gains, direction, eps, limits; ``controller.robot`` is the robot
        geometry the controller assumes.
    simulation : SimulationSettings
    metrics : MetricSettings
    source : str
        File path, or ``"<dict>"``.
    extras : dict
        Parsed extension sections by name (e.g. ``"sensors"``).
    raw : dict
        The whole table as loaded.
    """

    name: str
    trajectory: tr.Trajectory
    trajectory_spec: dict
    initial: InitialState
    controller: ControllerConfig
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    metrics: MetricSettings = field(default_factory=MetricSettings)
    source: str = "<dict>"
    extras: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict)

    @property
    def robot(self) -> DifferentialDrive:
        return self.controller.robot

    def replace(self, **changes) -> "Scenario":
        """A copy with fields replaced (dataclasses.replace)."""
        return replace(self, **changes)


SectionParser = Callable[[Section], Any]
_SECTIONS: dict[str, SectionParser] = {}


def register_section(name: str, parser: SectionParser) -> None:
    """Allow a top-level table ``[name]``; ``parser(section)`` returns its value for ``Scenario.extras``."""
    _SECTIONS[name] = parser


def _load_extensions() -> None:
    """Import the optional modules that register scenario sections."""
    import importlib

    for module in ("flatrack.io.sensing_sections", "flatrack.synthesis.scenario"):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise


def _trajectory(sec: Section) -> tr.Trajectory:
    kind = sec.string("kind", choices=TRAJECTORY_KINDS)
    try:
        if kind == "sinusoid":
            traj = tr.sinusoid(speed=sec.number("speed", 1.0), amplitude=sec.number("amplitude", 1.0),
                               omega=sec.number("omega", 0.5), phase=sec.number("phase", 0.0),
                               offset=sec.numbers("offset", [0.0, 0.0], length=2))
        elif kind == "figure_eight":
            traj = tr.figure_eight(x_amplitude=sec.number("x_amplitude", 2.0),
                                   y_amplitude=sec.number("y_amplitude", 1.0),
                                   period=sec.number("period", 20.0, positive=True),
                                   center=sec.numbers("center", [0.0, 0.0], length=2))
        elif kind == "superellipse":
            traj = tr.superellipse(radius=sec.number("radius", 2.0, positive=True),
                                   period=sec.number("period", 10.0, positive=True),
                                   # Below 2 the curve is not C2 at the axes (corners at 1):
                                   # the controller needs the reference acceleration.
                                   exponent=sec.number("exponent", 16.0, lo=2.0, hi=64.0),
                                   center=sec.numbers("center", [0.0, 0.0], length=2))
        elif kind == "polynomial":
            traj = tr.polynomial(sec.numbers("x"), sec.numbers("y"))
        elif kind == "circle":
            traj = tr.circle(center=sec.numbers("center", [0.0, 0.0], length=2),
                             radius=sec.number("radius", positive=True), speed=sec.number("speed"),
                             phase=sec.number("phase", 0.0))
        elif kind == "waypoints":
            raw_points = sec.raw("points")
            if not isinstance(raw_points, list) or len(raw_points) < 2:
                raise sec.error("points", "must be a list of at least two [x, y] pairs")
            points = []
            for i, p in enumerate(raw_points):
                if not isinstance(p, list) or len(p) != 2 or not all(is_finite_number(c) for c in p):
                    raise sec.error(f"points[{i}]", f"must be [x, y] with finite numbers (|c| <= 1e9 m), "
                                                    f"got {show_value(p)}")
                points.append([float(c) for c in p])
            times = sec.numbers("times", None)
            speed = sec.number("speed", None, positive=True)
            if (times is None) == (speed is None):
                raise sec.error("times", "give exactly one of times or speed")
            if times is not None and len(times) != len(points):
                raise sec.error("times", f"must have one time per point ({len(points)})")
            traj = tr.waypoints(points, times=times, speed=speed,
                                boundary=sec.string("boundary", "natural",
                                                    choices=("natural", "clamped", "not-a-knot")))
        elif kind == "expression":
            parts = {}
            for axis in ("x", "y"):
                text = sec.string(axis)
                try:
                    parts[axis] = tr.parse_component(text)
                except FlatrackError as exc:
                    raise sec.error(axis, str(exc)) from None
            traj = tr.SymbolicTrajectory(parts["x"], parts["y"],
                                         name=f"x = {sec.data['x']}, y = {sec.data['y']}")
        else:  # csv
            path = sec.path("file")
            try:
                traj = tr.from_csv(path)
            except FlatrackError as exc:
                raise sec.error("file", str(exc)) from None
    except ScenarioError:
        raise
    except (FlatrackError, ValueError) as exc:
        raise ScenarioError(sec.source, sec.prefix, str(exc)) from None
    sec.finish()
    return traj


def _gains(sec: Section) -> Gains:
    given = [k for k in ("a", "kp", "poles") if sec.has(k)]
    if len(given) != 1:
        raise sec.error("a", "give exactly one of a, kp/kd(/ki), or poles")
    pid = sec.string("type", None, choices=("pd", "pid"))
    try:
        if given[0] == "a":
            a = sec.number("a", positive=True, max_abs=POLE_MAX)
            gains = Gains.triple_root(a) if pid == "pid" else Gains.double_root(a)
        elif given[0] == "kp":
            gains = Gains(kp=sec.number("kp"), kd=sec.number("kd"), ki=sec.number("ki", 0.0))
        else:
            raw = sec.raw("poles")
            if not isinstance(raw, list) or len(raw) not in (2, 3):
                raise sec.error("poles", "must be a list of 2 (PD) or 3 (PID) poles")
            poles = []
            for i, p in enumerate(raw):
                if is_finite_number(p, POLE_MAX):
                    poles.append(complex(p))
                elif isinstance(p, list) and len(p) == 2 and all(is_finite_number(c, POLE_MAX) for c in p):
                    poles.append(complex(p[0], p[1]))
                else:
                    raise sec.error(f"poles[{i}]", f"must be a number or [real, imag], each at most "
                                                   f"{POLE_MAX:g} in magnitude")
            gains = Gains.from_poles(poles)
    except ScenarioError:
        # Already names its key; ScenarioError is a ValueError, so it must not be re-wrapped.
        raise
    except ValueError as exc:
        raise sec.error(given[0], str(exc)) from None
    if pid == "pd" and gains.is_pid:
        raise sec.error("type", "is pd but ki or three poles were given")
    if pid == "pid" and not gains.is_pid:
        raise sec.error("type", "is pid but no ki (or only two poles) was given")
    if not gains.is_hurwitz:
        raise sec.error(given[0], f"gains {gains.describe()} do not stabilise the error "
                                  f"(Criterion 1: poles {', '.join(f'{p:.3g}' for p in gains.poles)})")
    return gains


def scenario_from_dict(data: Mapping, source: str = "<dict>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario table (as loaded from TOML) and build the :class:`Scenario`."""
    _load_extensions()
    top = Section(source, "", data, base_dir)
    name = top.string("name", Path(source).stem if source != "<dict>" else "scenario")
    top.string("description", "")
    traj_sec = top.table("trajectory")
    trajectory = _trajectory(traj_sec)

    rob = top.table("robot", {})
    init = rob.table("initial", {})
    initial = InitialState(x=init.number("x", 0.0), y=init.number("y", 0.0),
                           theta=init.number("theta", 0.0), u=init.number("u", 0.0))
    init.finish()
    robot = DifferentialDrive(wheel_radius=rob.number("wheel_radius", 0.05, positive=True, hi=10.0),
                              track_width=rob.number("track_width", 0.26, positive=True, hi=100.0))
    lim = {k: rob.number(k, math.inf, positive=True, allow_inf=True)
           for k in ("v_max", "omega_max", "a_max", "wheel_speed_max")}
    extras: dict[str, Any] = {}
    if rob.has("model"):
        if "robot.model" not in _SECTIONS:
            raise rob.error("model", "synthesized models are not available in this installation")
        extras["model"] = _SECTIONS["robot.model"](rob)
    rob.finish()

    ctl = top.table("controller")
    gains = _gains(ctl)
    limits = Limits(**lim, integral_max=ctl.number("integral_max", math.inf, positive=True, allow_inf=True))
    controller = ControllerConfig(gains=gains,
                                  direction=ctl.string("direction", "forward", choices=DIRECTIONS),
                                  eps=ctl.number("eps", 1e-3, positive=True, hi=10.0),
                                  limits=limits, robot=robot)
    if ctl.has("velocity"):
        extras["velocity"] = ctl.string("velocity", choices=("state", "estimated"))
    ctl.finish()

    sim = top.table("simulation", {})
    simulation = SimulationSettings(
        duration=sim.number("duration", 20.0, positive=True, hi=1e6),
        mode=sim.string("mode", "continuous", choices=MODES),
        rate_hz=sim.number("rate_hz", 1000.0, positive=True, hi=1e6),
        substeps=sim.number("substeps", 1, lo=1, hi=1000, integer=True),
        rtol=sim.number("rtol", 1e-11, lo=1e-14, hi=1e-2),
        atol=sim.number("atol", 1e-12, lo=1e-16, hi=1e-2),
        output_rate_hz=sim.number("output_rate_hz", 100.0, positive=True, hi=1e5))
    sim.finish()
    if simulation.mode == "sampled" and simulation.duration * simulation.rate_hz > 5e7:
        raise sim.error("rate_hz", "duration * rate_hz exceeds 5e7 samples")
    if simulation.duration * simulation.output_rate_hz > 5e7:
        raise sim.error("output_rate_hz", "duration * output_rate_hz exceeds 5e7 samples")
    span = trajectory.t_span
    if span is not None and (simulation.duration > span[1] + 1e-9 or span[0] > 1e-9):
        raise ScenarioError(source, "simulation.duration",
                            f"the reference is defined on [{span[0]:g}, {span[1]:g}] s; "
                            f"duration {simulation.duration:g} s leaves it")
    bad = tr.first_nonfinite(trajectory, simulation.duration)
    if bad is not None:
        axis = "xy"[bad[1]]
        key = f"trajectory.{axis}" if traj_sec.has(axis) else "trajectory"
        what = "is not finite" if not bad[3] else f"exceeds {tr.REFERENCE_MAX:g} in magnitude"
        raise ScenarioError(source, key, f"reference {what} at t = {bad[0]:g} s "
                                         f"({'position' if bad[2] == 0 else f'derivative {bad[2]}'} of {axis})")

    met = top.table("metrics", {})
    metrics = MetricSettings(settling_band=met.number("settling_band", 0.01, positive=True),
                             steady_state_window=met.number("steady_state_window", None, positive=True))
    met.finish()

    for section_name, parser in _SECTIONS.items():
        if "." not in section_name and top.has(section_name):
            extras[section_name] = parser(top.table(section_name))
    top.finish()
    return Scenario(name=name, trajectory=trajectory, trajectory_spec=dict(data["trajectory"]),
                    initial=initial, controller=controller, simulation=simulation, metrics=metrics,
                    source=source, extras=extras, raw=dict(data))


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        One line naming the file and key for any problem.
    """
    path = Path(path)
    return scenario_from_dict(read_toml(path), source=str(path), base_dir=path.parent)
