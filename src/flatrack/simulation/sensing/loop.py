"""The multi-rate sensor-in-the-loop simulator, vectorised over a batch of robots.

One call advances R robots at once (numpy arrays of shape (R,)); robot ``i``
uses its own random streams from ``seeds[i]`` (see
:mod:`flatrack.simulation.sensing.sensors`), so its run is the same whether it is
simulated alone or in a batch.

Per inner step ``k`` (time ``t_k = k / inner_rate_hz``) the stages of
:mod:`flatrack.simulation.sensing.stages` run in this order:

1. the interval sensors (gyro, accelerometer, encoders) report the motion of
   the last step ``[t_(k-1), t_k]`` (with their latency);
2. the estimator propagates heading and position over that step;
3. the absolute sensors (magnetometer, positioning fix with its latency)
   correct the estimate; a fix also yields the course over ground;
4. the outer loop (at ``outer_rate_hz``, or at every step with
   ``between = "predict"``) computes ``a = (a_x, a_y)`` from the estimated
   position and velocity; the inner loop computes ``(a_t, omega)`` from ``a``
   and the estimated heading at every step: both are the
   :class:`~flatrack.control.flatness.FlatnessController` (the law of
   :mod:`flatrack.core.law`) in its batch form; any other batch controller
   can be given;
5. the command becomes wheel speeds with the controller's *nominal* wheel
   radius and track width; the actuators apply delay, acceleration and speed
   limits; the plant turns wheel speeds into motion with its *true* geometry,
   slip and disturbance drift, integrated by RK4 with ``substeps`` steps
   (:class:`~flatrack.simulation.plants.KinematicUnicycle`, or any plant given);
6. the recorder keeps the truth, the estimate, the commands and the raw
   measurements.

The single-run entry point :func:`simulate_sensing` is what
:func:`flatrack.simulate` calls for scenarios with the sensing sections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from flatrack.control.interface import Measurement
from flatrack.core.law import LIMIT_FLAGS
from flatrack.core.metrics import tracking_metrics
from flatrack.core import limits
from flatrack.errors import FlatrackError
from flatrack.simulation.controllers import make_controller
from flatrack.simulation.plants import KinematicUnicycle
from flatrack.simulation.result import SimulationResult
from flatrack.simulation.scenario import Scenario
from flatrack.simulation.sensing.calibration import OnlineCalibration, calibrates, calibration_results
from flatrack.simulation.sensing.config import DisturbanceSpec, SensingConfig
from flatrack.simulation.sensing.sensors import sample_steps, wrap_angle
from flatrack.simulation.sensing.stages import Estimator, Recorder, Sensors, draw_sensors

__all__ = ["BatchResult", "simulate_batch", "simulate_sensing", "SensingResult", "EXTRA_METRIC_KEYS", "loop_rates"]

#: Metrics added to :data:`flatrack.core.metrics.METRIC_KEYS` by sensor-based runs.
EXTRA_METRIC_KEYS = ("time_without_fix_s", "longest_fix_gap_s", "fixes_rejected", "peak_error_m",
                     "heading_rms_error_rad", "heading_max_error_rad", "position_estimate_rms_m",
                     "time_actuator_saturated_s", "max_wheel_speed_rad_s", "max_abs_omega_rad_s",
                     "outputs_finite")


@dataclass
class BatchResult:
    """Time series of a batch of R robots on a common grid of N samples.

    Attributes
    ----------
    t : ndarray (N,)
        Time, s.
    seeds : ndarray (R,)
    truth : dict of ndarray (N, R)
        ``x``, ``y`` (m), ``theta`` (rad), ``u`` (m/s, controller speed state).
    estimate : dict of ndarray (N, R)
        ``x``, ``y`` (m), ``theta`` (rad), ``speed`` (m/s), ``fix_age`` (s since the
        last accepted fix arrived).
    commands : dict of ndarray (N, R)
        ``v``, ``omega``, ``wheel_left``, ``wheel_right`` (commanded, nominal
        geometry), ``a_t``, ``a_x``, ``a_y``, ``saturated`` (controller or actuator
        limit), ``near_singular``, ``actuator_saturated``, ``wheel_left_applied``,
        ``wheel_right_applied`` (rad/s).
    reference : ndarray (N, 3, 2)
    metrics : list of dict
        One metrics dict per robot.
    info : dict
    measurements : dict
        The raw sensor outputs at their sample steps: ``lps_step`` (n,),
        ``lps`` (n, R, 2) m, ``lps_valid`` (n, R); ``gyro_step``, ``gyro`` (rad/s);
        ``mag_step``, ``mag`` (heading, rad); ``encoder_step``, ``odometry_speed`` (m/s).
    physics : dict of ndarray (N, R)
        A physics plant's diagnostic columns (empty for the kinematic plant).
    monitor : dict of ndarray (N, R)
        A monitored controller's closed-form monitor (:mod:`flatrack.control.monitor`):
        ``residual_x``, ``residual_y``, ``band`` (m, NaN where not judged), ``judged``,
        ``flagged``; empty without a monitor.
    """

    t: np.ndarray
    seeds: np.ndarray
    truth: dict
    estimate: dict
    commands: dict
    reference: np.ndarray
    metrics: list
    info: dict = field(default_factory=dict)
    measurements: dict = field(default_factory=dict)
    physics: dict = field(default_factory=dict)
    monitor: dict = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        """True tracking error ``p - p_d``, shape (N, R, 2), m."""
        return np.stack([self.truth["x"] - self.reference[:, 0, 0:1],
                         self.truth["y"] - self.reference[:, 0, 1:2]], axis=-1)

    @property
    def error_norm(self) -> np.ndarray:
        """``|p - p_d|``, shape (N, R), m."""
        e = self.error
        return np.hypot(e[..., 0], e[..., 1])


def _disturbances(spec: DisturbanceSpec, overrides: dict | None, r: int) -> DisturbanceSpec:
    if not overrides:
        return spec
    names = {f.name for f in fields(DisturbanceSpec)}
    changes = {}
    for key, value in overrides.items():
        if key not in names:
            raise FlatrackError(f"unknown disturbance {key!r}")
        if key in ("accel", "actuator_delay_s"):
            raise FlatrackError(f"disturbance {key!r} cannot vary per robot within a batch")
        arr = np.asarray(value, float)
        if arr.shape not in ((), (r,)):
            raise FlatrackError(f"disturbance {key!r} must be a scalar or have shape ({r},)")
        changes[key] = arr
    return replace(spec, **changes)


def loop_rates(scenario: Scenario, config: SensingConfig | None = None) -> tuple[float, float]:
    """Inner and outer loop rates (Hz) at which :func:`simulate_batch` runs ``scenario``."""
    return _rates(scenario, config or scenario.sensing or SensingConfig())


def _rates(scenario: Scenario, sc: SensingConfig) -> tuple[float, float]:
    """Inner and outer loop rates, Hz (defaults: the gyroscope's and the positioning system's)."""
    sens, loops = sc.sensors, sc.loops
    if sens.ideal:
        inner = loops.inner_rate_hz or scenario.simulation.rate_hz
        return inner, loops.outer_rate_hz or inner
    inner = loops.inner_rate_hz or sens.gyro.rate_hz
    return inner, loops.outer_rate_hz or (sens.lps.rate_hz if sens.lps.enabled else inner)


def _plant(scenario: Scenario, dist: DisturbanceSpec, seeds, substeps: int) -> KinematicUnicycle:
    """The kinematic plant with the scenario's disturbances: true geometry, slip, drift, actuators."""
    robot = scenario.controller.robot
    return KinematicUnicycle(robot.wheel_radius * np.asarray(dist.wheel_radius_scale, float),
                             robot.track_width * np.asarray(dist.track_width_scale, float),
                             substeps=substeps, longitudinal_slip=dist.longitudinal_slip,
                             lateral_slip_s=dist.lateral_slip_s, accel=dist.accel, accel_std=dist.accel_std,
                             accel_time_constant_s=dist.accel_time_constant_s,
                             wheel_speed_max=dist.wheel_speed_max, wheel_accel_max=dist.wheel_accel_max,
                             actuator_delay_s=dist.actuator_delay_s, seeds=seeds)


def simulate_batch(scenario: Scenario, seeds: Sequence[int] | None = None, *,
                   config: SensingConfig | None = None, disturbance_overrides: dict | None = None,
                   metrics: bool = True, controller=None, plant=None, backend: str = "python",
                   threads: int | None = None, series=True) -> BatchResult:
    """Simulate R robots with sensors, estimator, multi-rate loops and disturbances.

    Parameters
    ----------
    scenario : Scenario
        Core scenario (trajectory, initial state, controller, duration); its
        ``sensing`` supplies the sensing configuration unless ``config`` is given.
    seeds : sequence of int, optional
        One seed per robot; default the scenario's ``[sensors] seed``.
    config : SensingConfig, optional
    disturbance_overrides : dict, optional
        Per-robot values (arrays of shape (R,)) of :class:`DisturbanceSpec`
        fields, e.g. ``{"wheel_radius_scale": ...}`` for a mismatch study in one batch.
    metrics : bool
        Compute the per-robot metrics dicts.
    controller : Controller, optional
        Any batch-capable controller (default the scenario's, see
        :func:`~flatrack.simulation.controllers.make_controller`).
    plant : Plant, optional
        Default: the scenario's ``plant`` if it has one, else the kinematic
        unicycle with the disturbances of the configuration.
    backend : {"python", "c", "auto"}
        ``"c"`` and ``"auto"``: the compiled C loop
        (:mod:`flatrack.simulation.sensing.backend_c`; the same runs to 1e-9 m)
        where it applies -- the flatness law (PD/PID) and its disturbance
        observer on the scenario's reference and robot, also side by side
        (:class:`~flatrack.control.composite.SideBySide`: one C batch per
        block), with or without the online calibration, on the kinematic
        plant -- and the Python loop otherwise, with the reason in
        ``info["notes"]``.
    threads : int, optional
        Worker threads of the C loop, 1 to :data:`~flatrack.core.limits.MAX_THREADS` (default: the
        CPUs available); another number is refused, whatever the backend.
    series : bool or collection of str
        The time series to keep: all (``True``), none (``False``: what a
        sweep needs, the C loop computes the metrics as it goes) or some of
        ``"truth"``, ``"estimate"``, ``"commands"``, ``"measurements"``; the
        C loop records only those (the others are empty dicts). The Python
        loop records everything.

    Returns
    -------
    BatchResult
    """
    if backend not in ("python", "c", "auto"):
        raise FlatrackError(f"unknown backend {backend!r} (python, c or auto)")
    if threads is not None:
        threads = limits.check_threads(threads)
    sc = config or scenario.sensing or SensingConfig()
    seeds = _seed_array(seeds, sc)
    dist = _disturbances(sc.disturbances, disturbance_overrides, len(seeds))
    inner, outer, t = _time_grid(scenario, sc, len(seeds))
    notes: list[str] = []
    run, c_metrics, extra = None, None, {}
    if backend != "python":
        run, c_metrics, extra, reason = _c_run(scenario, sc, dist, seeds, t, inner, outer, threads, series,
                                               controller, plant)
        if run is None:
            notes.append(f"sensor loop run in Python: {reason}")
    if run is None:
        run = _python_loop(scenario, sc, dist, seeds, t, inner, outer, controller, plant, disturbance_overrides)
    truth, estimate, commands, measured, rejected, ctl_name, plant_name, finish = run
    info = _batch_info(sc, inner, outer, "python" if not extra else "c", ctl_name, plant_name, extra)
    if notes:
        info["notes"] = notes
    result = BatchResult(t=t, seeds=seeds, truth=truth, estimate=estimate, commands=commands,
                         reference=np.moveaxis(scenario.trajectory.derivatives(t, 2), -1, 0), metrics=[],
                         info=info)
    result.info["fixes_rejected"] = rejected.tolist()
    result.measurements = measured
    if metrics:
        result.metrics = c_metrics if c_metrics is not None else _batch_metrics(scenario, result, sc.sensors,
                                                                                 rejected)
    if finish is not None:
        finish(result)
    return result


def _seed_array(seeds, sc: SensingConfig) -> np.ndarray:
    """One int64 seed per robot (R,); default the configuration's ``[sensors] seed``."""
    seeds = np.asarray(list([sc.sensors.seed] if seeds is None else seeds), dtype=np.int64)
    if len(seeds) == 0:
        raise FlatrackError("simulate_batch needs at least one seed")
    return seeds


def _time_grid(scenario: Scenario, sc: SensingConfig, robots: int) -> tuple[float, float, np.ndarray]:
    """``(inner rate Hz, outer rate Hz, inner-step times (n + 1,) s)``, the batch size checked against the caps."""
    inner, outer = _rates(scenario, sc)
    duration = scenario.simulation.duration
    n = int(round(duration * inner))
    if n < 1:
        raise FlatrackError(f"{scenario.name}: duration {duration:g} s is shorter than one inner step")
    if n > limits.MAX_SAMPLES_PER_RUN or n * robots > limits.MAX_BATCH_STEPS:
        raise FlatrackError(f"{scenario.name}: {n} steps x {robots} robots is too large a batch (caps: "
                            f"{limits.MAX_SAMPLES_PER_RUN} steps per run, {limits.MAX_BATCH_STEPS} per batch)")
    return inner, outer, np.arange(n + 1) * (1.0 / inner)


def _c_run(scenario, sc, dist, seeds, t, inner, outer, threads, series, controller, plant):
    """The batch on the C loop: ``(run, metrics, info extras, None)``, or ``(None, None, {}, why not)``."""
    from flatrack.simulation.sensing import backend_c as c_loop  # noqa: PLC0415 (compiled extension)

    reason = c_loop.unsupported(scenario, controller, plant)
    if reason is not None:
        return None, None, {}, reason
    ctl = controller if controller is not None else make_controller(scenario)
    try:
        truth, estimate, commands, measured, rejected, c_metrics, extra = c_loop.run_blocks(
            scenario, sc, dist, seeds, t, inner, outer, threads, series, ctl)
    except FlatrackError as exc:
        return None, None, {}, str(exc)
    run = (truth, estimate, commands, measured, rejected, getattr(ctl, "name", type(ctl).__name__),
           "KinematicUnicycle", None)
    return run, c_metrics, extra, None


def _batch_info(sc: SensingConfig, inner: float, outer: float, backend: str, controller: str, plant: str,
                extra: dict) -> dict:
    """``BatchResult.info``: the loop's rates, estimators, integrator, controller and plant."""
    return {"mode": "sensors", "backend": backend, "inner_rate_hz": inner,
            "outer_rate_hz": outer, "between": sc.loops.between, "substeps": sc.loops.substeps,
            "heading_estimator": "truth" if sc.sensors.ideal or sc.estimator.heading == "truth"
            else sc.estimator.heading,
            "position_estimator": "truth" if sc.sensors.ideal or sc.estimator.position == "truth"
            else sc.estimator.position,
            "velocity": sc.estimator.velocity, "ideal_sensors": sc.sensors.ideal,
            "integrator": "RK4 (fixed step), wheel speeds held over each inner step",
            "controller": controller, "plant": plant, **extra}


def _python_loop(scenario: Scenario, sc: SensingConfig, dist: DisturbanceSpec, seeds, t, inner: float,
                 outer: float, controller, plant, disturbance_overrides=None):
    """The staged loop in Python; returns the recorded series, the fixes rejected and the parts' names."""
    ctl = controller if controller is not None else make_controller(scenario)
    plant, state, rec, sensors, estimator, calib = _set_up(scenario, sc, dist, seeds, t, inner, ctl, plant,
                                                           disturbance_overrides)
    _run_steps(scenario, sc, t, inner, outer, ctl, plant, state, rec, sensors, estimator, calib)
    truth = {k: rec.truth[k] for k in ("x", "y", "theta", "u")}
    measured = {name: np.array(values) for name, values in rec.measurements.items()}
    return (truth, rec.estimate, rec.commands, measured, estimator.fixes_rejected,
            getattr(ctl, "name", type(ctl).__name__), type(plant).__name__, _finisher(rec, ctl, plant, calib))


def _loop_plant(scenario: Scenario, sc: SensingConfig, dist: DisturbanceSpec, seeds, plant,
                disturbance_overrides):
    """The plant given, else the scenario's own, else the kinematic unicycle with the disturbances."""
    if plant is None and scenario.plant is not None and (disturbance_overrides or dist != DisturbanceSpec()):
        raise FlatrackError(f"{scenario.name}: [disturbances] shape the kinematic plant; a {scenario.plant.kind} "
                            f"plant takes its physics from its own model")
    if plant is None:
        plant = (scenario.plant.make(scenario, robots=len(seeds), seeds=seeds) if scenario.plant is not None
                 else _plant(scenario, dist, seeds, sc.loops.substeps))
    return plant


def _set_up(scenario: Scenario, sc: SensingConfig, dist: DisturbanceSpec, seeds, t, inner: float, ctl, plant,
            disturbance_overrides):
    """Reset the controller; ``(plant, state, recorder, sensors, estimator, calibration)`` at ``t = 0``."""
    R, n, dt = len(seeds), len(t) - 1, 1.0 / inner
    cfg, ini = scenario.controller, scenario.initial
    ctl.reset(0.0, ini.u, robots=R)
    u0 = np.asarray(ctl.speed_state, float)
    plant = _loop_plant(scenario, sc, dist, seeds, plant, disturbance_overrides)
    zeros = np.zeros(R)
    wheel_left0, wheel_right0 = cfg.robot.wheel_speeds(u0, zeros)
    state = plant.reset(zeros + ini.x, zeros + ini.y, zeros + ini.theta, wheel_left0, wheel_right0,
                        dt=dt, steps=n)
    rec = Recorder(n + 1, R)
    sensors = Sensors(sc, draw_sensors(sc, seeds, t, inner), inner, cfg.robot.wheel_radius,
                      (state.wheel_angle_left, state.wheel_angle_right))
    estimator = Estimator(sc, (ini.x, ini.y, ini.theta, u0), inner)
    calib = OnlineCalibration(sc.calibration, R, n + 1, dt) if calibrates(sc) else None
    return plant, state, rec, sensors, estimator, calib


def _run_steps(scenario: Scenario, sc: SensingConfig, t, inner: float, outer: float, ctl, plant, state, rec,
               sensors, estimator, calib) -> None:
    """Run every inner step ``k = 0 .. n``, recording the truth, estimate and commands into ``rec``."""
    n, dt = len(t) - 1, 1.0 / inner
    outer_mask = sample_steps(outer, inner, n)
    if sc.loops.between == "predict":
        outer_mask[:] = True
    cfg = scenario.controller
    use_estimated_velocity = sc.estimator.velocity == "estimated"
    fixes = not sc.sensors.ideal and sc.sensors.lps.enabled
    feedback = bool(cfg.wheel_speed_feedback)
    # One flat body: a helper call per step would put call overhead into the hot loop.
    for k in range(n + 1):
        tk = t[k]
        rec.pose(k, state)
        sensors.interval(k, tk, rec, state)
        estimator.propagate(k, state, sensors)
        if estimator.use_mag:
            estimator.magnetometer(k, sensors.magnetometer(k, tk, rec), rec)
        reading = sensors.fix(k, tk, rec) if fixes else None
        estimator.fix(k, reading, rec)
        if calib is not None:
            calib.propagate(k, sensors.wheel_odo, estimator.theta, cfg.robot)
            calib.fix(k, reading, estimator.last_fix_k == k)
            calib.apply(sensors, cfg.robot)
        estimator.record(k, rec)
        pos, th_hat = estimator.position, estimator.theta
        velocity = {}
        if use_estimated_velocity:
            velocity = {"vx": pos.speed * np.cos(th_hat), "vy": pos.speed * np.sin(th_hat)}
        if feedback:
            wheels = sensors.wheel_odo or (state.wheel_left, state.wheel_right)
            velocity.update(wheel_left=wheels[0], wheel_right=wheels[1])
        command = ctl.step(tk, Measurement(pos.x, pos.y, th_hat, **velocity), outer_update=bool(outer_mask[k]))
        if calib is not None:
            command = calib.drive(command, cfg.robot)
        speed_state = ctl.speed_state
        watched = getattr(ctl, "monitor_output", None)
        if watched is not None:
            rec.monitor_step(k, watched)
        # The actuators' output at the last sample is recorded too; the motion after it is not.
        state = plant.advance(command, dt)
        rec.control(k, command, speed_state, state)


def _finisher(rec: Recorder, ctl, plant, calib):
    """The hook that adds to the finished result what only the Python loop knows."""

    def finish(result: BatchResult) -> None:
        """What only the Python loop knows: controller and plant diagnostics, the calibration, the monitor."""
        if rec.monitor:
            result.monitor = rec.monitor
            from flatrack.control.monitor import monitor_metrics  # noqa: PLC0415

            for i, met in enumerate(result.metrics):
                met.update(monitor_metrics(result.t, rec.monitor["flagged"][:, i], rec.monitor["judged"][:, i]))
        if hasattr(ctl, "diagnostics"):
            result.info["controller_diagnostics"] = ctl.diagnostics()  # e.g. the flat MPC's solves and fallbacks
        if calib is not None:
            h = calib.history
            measurements, result.info["calibration"] = calibration_results(
                h["t"], h["radius_scale"], h["track_scale"], calib.radius_scale, calib.track_scale)
            result.measurements.update(measurements)
        if hasattr(plant, "diagnostics"):
            extra = plant.diagnostics()
            for met, more in zip(result.metrics, extra.metrics):
                met.update(more)
            result.physics = extra.columns
            result.info["physics"] = extra.info

    return finish


def _batch_metrics(scenario: Scenario, res: BatchResult, sens, rejected: np.ndarray) -> list[dict]:
    t = res.t
    dt = np.diff(t)
    # Robot-major copies: one contiguous row per robot instead of strided columns.
    err = np.ascontiguousarray(np.moveaxis(res.error, 1, 0))               # (R, N, 2)
    c = {k: np.ascontiguousarray(v.T) for k, v in res.commands.items()}
    age = res.estimate["fix_age"].T
    heading_err = wrap_angle(res.estimate["theta"] - res.truth["theta"]).T
    pos_err = np.hypot(res.estimate["x"] - res.truth["x"], res.estimate["y"] - res.truth["y"]).T
    applied = np.maximum(np.abs(c["wheel_left_applied"]), np.abs(c["wheel_right_applied"]))
    finite = np.ones(err.shape[0], bool)
    for k in ("v", "omega", "wheel_left", "wheel_right"):
        finite &= np.all(np.isfinite(c[k]), axis=1)
    nominal = 2.0 / sens.lps.rate_hz if not sens.ideal else np.inf
    out = []
    for i in range(err.shape[0]):
        met = tracking_metrics(t, err[i], c["v"][i], c["omega"][i], c["a_x"][i], c["a_y"][i],
                               c["saturated"][i], c["near_singular"][i],
                               settling_band=scenario.metrics.settling_band,
                               steady_state_window=scenario.metrics.steady_state_window,
                               closed_form_diff=None)
        norm = np.hypot(err[i, :, 0], err[i, :, 1])
        ss = t >= t[-1] - met["steady_state_window_s"] - 1e-12
        without = age[i, :-1] > nominal + 1e-9
        met.update({
            "time_without_fix_s": float(np.sum(dt[without])),
            "longest_fix_gap_s": float(np.max(age[i])),
            "fixes_rejected": int(rejected[i]),
            "peak_error_m": float(np.max(norm[ss])),
            "heading_rms_error_rad": float(np.sqrt(np.mean(heading_err[i] ** 2))),
            "heading_max_error_rad": float(np.max(np.abs(heading_err[i]))),
            "position_estimate_rms_m": float(np.sqrt(np.mean(pos_err[i] ** 2))),
            "time_actuator_saturated_s": float(np.sum(dt[c["actuator_saturated"][i, :-1]])),
            "max_wheel_speed_rad_s": float(np.max(applied[i])),
            "max_abs_omega_rad_s": float(np.max(np.abs(c["omega"][i]))),
            "outputs_finite": bool(finite[i]),
        })
        out.append(met)
    return out


@dataclass
class SensingResult(SimulationResult):
    """A :class:`~flatrack.simulation.result.SimulationResult` with the estimator's view added.

    ``estimates`` holds ``x_hat``, ``y_hat`` (m), ``theta_hat`` (rad),
    ``speed_hat`` (m/s), ``fix_age`` (s), ``actuator_saturated`` and the applied
    wheel speeds (rad/s), each (N,); they are appended to ``trajectory.csv``.
    """

    estimates: dict = field(default_factory=dict)

    def columns(self) -> dict[str, np.ndarray]:
        cols = super().columns()
        for name, values in self.estimates.items():
            cols[name] = np.asarray(values, float)
        return cols


def simulate_sensing(scenario: Scenario, *, backend: str = "python", seed: int | None = None,
                     **options: Any) -> SensingResult:
    """Simulate one robot of a sensing scenario (what :func:`flatrack.simulate` calls).

    Parameters
    ----------
    scenario : Scenario
    backend : {"python", "c", "auto"}
        ``"c"`` / ``"auto"``: the compiled C loop where it applies (see
        :func:`simulate_batch`; ``info["backend"]`` says which ran).
    seed : int, optional
        Overrides ``[sensors] seed``.
    """
    if options:
        raise FlatrackError(f"unknown simulation option(s): {', '.join(sorted(options))}")
    sc = scenario.sensing or SensingConfig()
    seeds = [sc.sensors.seed if seed is None else int(seed)]
    batch = simulate_batch(scenario, seeds, config=sc, backend=backend, threads=1)
    take = {k: v[:, 0] for k, v in batch.truth.items()}
    state = np.column_stack([take["x"], take["y"], take["theta"], take["u"]])
    cmds = {k: v[:, 0] for k, v in batch.commands.items()}
    commands = {k: cmds[k] for k in ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y",
                                     "saturated", "near_singular") + LIMIT_FLAGS}
    estimates = {"x_hat": batch.estimate["x"][:, 0], "y_hat": batch.estimate["y"][:, 0],
                 "theta_hat": batch.estimate["theta"][:, 0], "speed_hat": batch.estimate["speed"][:, 0],
                 "fix_age": batch.estimate["fix_age"][:, 0],
                 "actuator_saturated": cmds["actuator_saturated"].astype(float),
                 "wheel_left_applied": cmds["wheel_left_applied"], "wheel_right_applied": cmds["wheel_right_applied"]}
    info = dict(batch.info)
    info["seed"] = int(seeds[0])
    info["fixes_rejected"] = int(batch.info["fixes_rejected"][0])
    info["closed_form_applies"] = False
    info["notes"] = list(batch.info.get("notes", [])) + [
        "closed form shown for reference only: sensors, sampling and disturbances perturb the loop"]
    from flatrack.core.closed_form import closed_form_error, initial_error  # noqa: PLC0415

    lo, hi = scenario.controller.u_bounds
    ini = scenario.initial
    e0, de0 = initial_error((ini.x, ini.y), ini.theta, min(max(ini.u, lo), hi), batch.reference[0])
    closed = closed_form_error(scenario.controller.gains, e0, de0, batch.t - batch.t[0])
    return SensingResult(t=batch.t, state=state, reference=batch.reference, error=state[:, :2] - batch.reference[:, 0, :],
                         commands=commands, closed_form=closed, metrics=batch.metrics[0], scenario=scenario,
                         info=info, estimates=estimates,
                         extra_columns={k: v[:, 0] for k, v in batch.physics.items()})
