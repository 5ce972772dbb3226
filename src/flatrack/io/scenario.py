"""Scenario files (TOML): loading and validation into a :class:`~flatrack.simulation.scenario.Scenario`.

A scenario names a reference trajectory, the robot (its geometry is required:
``wheel_radius`` and ``track_width``, or a documented ``preset``) and its
initial state, the controller and the simulation settings, and optionally the
sensor-in-the-loop sections or a synthesized model; the schema is documented
in ``docs/scenarios.md``; each key's default and range is its declaration in
:mod:`flatrack.core.parameters`. Every problem is reported as one
:class:`~flatrack.errors.ScenarioError` naming the file and the dotted key.

The sections are explicit: the core tables here, the sensing tables in
:mod:`flatrack.io.sensing_sections`; a ``[robot] model`` is read by the
``parse_model`` function the caller passes (:func:`flatrack.load_scenario`
passes the synthesis front end's), so this module depends on no layer above it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig, Limits
from flatrack.core.limits import MAX_PLAN_POSES, count_text
from flatrack.core.parameters import param, read_table
from flatrack.core.path_timing import HEADINGS
from flatrack.core.robot import ROBOT_PRESETS, DifferentialDrive, robot_preset
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.extras import MissingExtraError, require
from flatrack.io.robust_sections import parse_calibration, parse_outer_loop
from flatrack.io.plant_section import parse_plant
from flatrack.io.sensing_sections import parse_sensing
from flatrack.io.tune_section import parse_tune
from flatrack.io.tables import POLE_MAX, Section, is_finite_number, read_toml, show_value
from flatrack.simulation.scenario import InitialState, MetricSettings, Scenario, SimulationSettings

__all__ = ["load_scenario", "scenario_from_dict", "robot_controller", "TRAJECTORY_KINDS", "ModelParser"]

TRAJECTORY_KINDS = ("sinusoid", "figure_eight", "superellipse", "polynomial", "circle",
                    "waypoints", "expression", "csv", "path")

#: Reads the model keys of a ``[robot]`` table (``model``, ``model_params``, ``model_initial``).
ModelParser = Callable[[Section], Any]


def _given(sec: Section, names, **number_options) -> dict:
    """The numbers among ``names`` that the table gives (absent keys are left to the factory's defaults)."""
    return {n: v for n in names if (v := sec.number(n, None, **number_options.get(n, {}))) is not None}


def _pair(sec: Section, name: str) -> dict:
    value = sec.numbers(name, None, length=2)
    return {} if value is None else {name: value}


def _waypoints(sec: Section) -> tr.Trajectory:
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
    boundary = sec.string("boundary", None, choices=("natural", "clamped", "not-a-knot"))
    return tr.waypoints(points, times=times, speed=speed, **({} if boundary is None else {"boundary": boundary}))


def _expression(sec: Section) -> tr.Trajectory:
    # SymPy only for expression references; imported before the keys are read, so that a missing
    # SymPy is its own one-line error (flatrack.extras), not an error of a key.
    from flatrack.io import expressions, references  # noqa: F401, PLC0415

    parts = {}
    for axis in ("x", "y"):
        text = sec.string(axis)
        try:
            references.parse_component(text)
        except FlatrackError as exc:
            raise sec.error(axis, str(exc)) from None
        parts[axis] = text
    return references.expression(parts["x"], parts["y"])


def _csv(sec: Section) -> tr.Trajectory:
    from flatrack.io import references  # noqa: PLC0415

    path = sec.path("file")
    try:
        return references.from_csv(path)
    except FlatrackError as exc:
        raise sec.error("file", str(exc)) from None


def _path_points(sec: Section) -> list:
    """``points`` (inline [x, y] or [x, y, heading]) or ``file`` (a CSV of x, y[, heading]) of a path."""
    from flatrack.io import references  # noqa: PLC0415

    if sec.has("points") == sec.has("file"):
        raise sec.error("points", "give exactly one of points (a list of [x, y] or [x, y, heading]) or file (CSV)")
    if sec.has("file"):
        try:
            return references.path_points_from_csv(sec.path("file"))
        except FlatrackError as exc:
            raise sec.error("file", str(exc)) from None
    raw = sec.raw("points")
    if not isinstance(raw, list) or len(raw) < 2:
        raise sec.error("points", "must be a list of at least two [x, y] or [x, y, heading] entries")
    if len(raw) > MAX_PLAN_POSES:
        raise sec.error("points", f"has {count_text(len(raw))} points, more than the cap of "
                                  f"{count_text(MAX_PLAN_POSES)}")
    width = len(raw[0]) if isinstance(raw[0], list) else 0
    for i, p in enumerate(raw):
        if not isinstance(p, list) or len(p) not in (2, 3) or len(p) != width or \
                not all(is_finite_number(c) for c in p):
            raise sec.error(f"points[{i}]", f"must be [x, y] or [x, y, heading] like points[0], with finite "
                                            f"numbers (|c| <= 1e9), got {show_value(p)}")
    return raw


def _path(sec: Section, robot: DifferentialDrive, limits: Limits) -> tr.Trajectory:
    """A ``kind = "path"`` table, timed under the robot's geometry and limits (of ``[robot]``)."""
    # TOPP-RA before the keys are read: a missing extra is its own one-line error.
    require("toppra", feature='[trajectory] kind = "path"')
    points = _path_points(sec)
    options = _given(sec, ("tolerance", "lateral_accel_max", "limit_fraction", "smoothing_window"),
                     tolerance={"lo": 0.0, "hi": 1e3}, lateral_accel_max={"positive": True, "allow_inf": True},
                     limit_fraction={"positive": True, "hi": 1.0},
                     smoothing_window={"positive": True, "hi": 1.0})
    headings = sec.string("headings", None, choices=HEADINGS)
    traj = tr.from_path(points, robot, limits, **options, **({} if headings is None else {"headings": headings}))
    if sec.has("file"):
        traj.spec["file"] = str(sec.path("file"))
    return traj


def _trajectory(sec: Section, robot: DifferentialDrive | None = None, limits: Limits | None = None) -> tr.Trajectory:
    """The ``[trajectory]`` table: only the keys given reach the factory, which holds the defaults.

    ``robot`` and ``limits`` are those of ``[robot]``, for ``kind = "path"`` (timed under them).
    """
    kind = sec.string("kind", choices=TRAJECTORY_KINDS)
    try:
        if kind == "sinusoid":
            traj = tr.sinusoid(**_given(sec, ("speed", "amplitude", "omega", "phase")), **_pair(sec, "offset"))
        elif kind == "figure_eight":
            traj = tr.figure_eight(**_given(sec, ("x_amplitude", "y_amplitude", "period"),
                                            period={"positive": True}), **_pair(sec, "center"))
        elif kind == "superellipse":
            # Below 2 the curve is not C2 at the axes (corners at 1): the controller needs the
            # reference acceleration.
            traj = tr.superellipse(**_given(sec, ("radius", "period", "exponent"), radius={"positive": True},
                                            period={"positive": True}, exponent={"lo": 2.0, "hi": 64.0}),
                                   **_pair(sec, "center"))
        elif kind == "polynomial":
            traj = tr.polynomial(sec.numbers("x"), sec.numbers("y"))
        elif kind == "circle":
            traj = tr.circle(radius=sec.number("radius", positive=True), speed=sec.number("speed"),
                             **_given(sec, ("phase",)), **_pair(sec, "center"))
        elif kind == "waypoints":
            traj = _waypoints(sec)
        elif kind == "expression":
            traj = _expression(sec)
        elif kind == "path":
            traj = _path(sec, robot, limits)
        else:
            traj = _csv(sec)
    except (ScenarioError, MissingExtraError):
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
        # A Hurwitz failure names the gain its condition bounds (kd > 0 -> controller.kd).
        key = getattr(exc, "key", given[0]) if given[0] == "kp" else given[0]
        raise sec.error(key, str(exc)) from None
    if pid == "pd" and gains.is_pid:
        raise sec.error("type", "is pd but ki or three poles were given")
    if pid == "pid" and not gains.is_pid:
        raise sec.error("type", "is pid but no ki (or only two poles) was given")
    return gains


def _robot_geometry(rob: Section) -> DifferentialDrive:
    """``wheel_radius`` and ``track_width`` (m), or a documented ``preset``: one or the other, never assumed."""
    if rob.has("preset"):
        name = rob.string("preset", choices=tuple(ROBOT_PRESETS))
        for key in ("wheel_radius", "track_width"):
            if rob.has(key):
                raise rob.error(key, f"give either preset or wheel_radius and track_width, not both")
        return DifferentialDrive.preset(name)
    for key in ("wheel_radius", "track_width"):
        if not rob.has(key):
            raise rob.error(key, "is required (the robot's geometry in m; or give robot.preset = "
                                 f"{' or '.join(repr(n) for n in ROBOT_PRESETS)})")
    return DifferentialDrive(wheel_radius=param("robot.wheel_radius").read(rob),
                             track_width=param("robot.track_width").read(rob))


def _robot_limits(rob: Section) -> dict:
    """The ``[robot]`` limits (m/s, rad/s, m/s^2, rad/s) by name: given ones, else the preset's, else none."""
    # A preset brings its documented limits (a robot's geometry without its limits commands
    # wheel speeds it cannot reach); a limit given in [robot] overrides the preset's.
    preset = robot_preset(rob.string("preset")) if rob.has("preset") else None
    return {k: param(f"robot.{k}").read(rob) if preset is None or rob.has(k) else getattr(preset, k)
            for k in ("v_max", "omega_max", "a_max", "wheel_speed_max")}


def _controller_config(ctl: Section, robot: DifferentialDrive, lim: dict) -> ControllerConfig:
    """The ``[controller]`` gains, direction, eps and integral bound with the robot and its limits."""
    gains = _gains(ctl)
    limits = Limits(**lim, integral_max=param("controller.integral_max").read(ctl))
    return ControllerConfig(gains=gains, robot=robot, direction=param("controller.direction").read(ctl),
                            eps=param("controller.eps").read(ctl), limits=limits)


def robot_controller(rob: Section, ctl: Section) -> ControllerConfig:
    """A :class:`ControllerConfig` from a ``[robot]`` table (geometry or preset, limits; no model, no
    initial state) and a ``[controller]`` table (gains, direction, eps, integral bound), read as a
    scenario's are; the caller finishes both sections (they may hold keys of its own)."""
    return _controller_config(ctl, _robot_geometry(rob), _robot_limits(rob))


def _simulation(sec: Section) -> SimulationSettings:
    settings = SimulationSettings(**read_table(sec, "simulation"))
    sec.finish()
    return settings


def _build(source: str, **fields) -> Scenario:
    """The :class:`Scenario`; its own consistency checks become errors naming the file and key."""
    try:
        return Scenario(source=source, **fields)
    except ValueError as exc:
        key, _, message = str(exc).partition(": ")
        raise ScenarioError(source, key, message) from None


def scenario_from_dict(data: Mapping, source: str = "<dict>", base_dir: Path | None = None, *,
                       parse_model: ModelParser | None = None) -> Scenario:
    """Validate a scenario table (as loaded from TOML) and build the :class:`Scenario`.

    ``parse_model`` reads a ``[robot] model`` (see :func:`flatrack.load_scenario`,
    which passes the synthesis front end's); without it such a table is refused.
    """
    top = Section(source, "", data, base_dir)
    name = top.string("name", Path(source).stem if source != "<dict>" else "scenario")
    top.string("description", "")
    trajectory_table = top.table("trajectory")
    # A path is timed under the robot's limits: read once [robot] is.
    timed_path = trajectory_table.raw("kind", None) == "path"
    trajectory = None if timed_path else _trajectory(trajectory_table)

    rob = top.table("robot", {})
    model = None
    if rob.has("model"):
        if parse_model is None:
            raise rob.error("model", "synthesized models are read by flatrack.load_scenario")
        model = parse_model(rob)
        # A synthesized model is not a wheeled robot: the geometry only fills the controller
        # configuration, whose wheel speeds such runs report as NaN.
        robot = DifferentialDrive.preset("paper_cases")
        initial = InitialState()
        lim = {}
    else:
        init = rob.table("initial", {})
        initial = InitialState(**read_table(init, "robot.initial"))
        init.finish()
        robot, lim = _robot_geometry(rob), _robot_limits(rob)
    rob.finish()

    ctl = top.table("controller")
    controller = _controller_config(ctl, robot, lim)
    velocity = param("controller.velocity").read(ctl)
    outer_loop = parse_outer_loop(ctl)
    ctl.finish()
    if timed_path:
        trajectory = _trajectory(trajectory_table, robot, controller.limits)

    simulation = _simulation(top.table("simulation", {}))
    if timed_path and not top.table("simulation", {}).has("duration"):
        # The whole path, rest to rest, to its last sample time: a sample past the reference's end
        # would be a step after it (the at_end rule), not a step on it.
        rate = simulation.rate_hz if simulation.mode == "sampled" else simulation.output_rate_hz
        simulation = replace(simulation, duration=math.floor(trajectory.t_span[1] * rate) / rate)
    # Within the reference's span: a duration beyond it is refused by name (Scenario), not by the
    # extrapolated polynomial growing past REFERENCE_MAX.
    span = trajectory.t_span
    bad = tr.first_nonfinite(trajectory, simulation.duration if span is None else min(simulation.duration, span[1]))
    if bad is not None:
        axis = "xy"[bad[1]]
        key = f"trajectory.{axis}" if axis in data["trajectory"] else "trajectory"
        what = "is not finite" if not bad[3] else f"exceeds {tr.REFERENCE_MAX:g} in magnitude"
        raise ScenarioError(source, key, f"reference {what} at t = {bad[0]:g} s "
                                         f"({'position' if bad[2] == 0 else f'derivative {bad[2]}'} of {axis})")
    met = top.table("metrics", {})
    metrics = MetricSettings(**read_table(met, "metrics"))
    met.finish()
    sensing = parse_sensing(top, velocity)
    if sensing is None and velocity == "estimated":
        raise ScenarioError(source, "controller.velocity", '"estimated" needs an estimator: add [sensors] '
                                                           "or [estimator] (plain runs use the state)")
    calibration = parse_calibration(top)
    if calibration is not None:
        if sensing is None or sensing.sensors.ideal:
            raise ScenarioError(source, "calibration", "needs [sensors] (it learns from positioning fixes and "
                                                       "encoders)")
        sensing = replace(sensing, calibration=calibration)
    plant, controller, simulation = parse_plant(top, controller, simulation, sensing)
    tune = parse_tune(top)
    top.finish()
    return _build(source, name=name, trajectory=trajectory, initial=initial, controller=controller,
                  simulation=simulation, metrics=metrics, sensing=sensing, model=model, plant=plant,
                  outer_loop=outer_loop, tune=tune, raw=dict(data))


def load_scenario(path: str | Path, *, parse_model: ModelParser | None = None) -> Scenario:
    """Load and validate a scenario TOML file (see :func:`scenario_from_dict`).

    Raises
    ------
    ScenarioError
        One line naming the file and key for any problem.
    """
    path = Path(path)
    return scenario_from_dict(read_toml(path), source=str(path), base_dir=path.parent, parse_model=parse_model)
