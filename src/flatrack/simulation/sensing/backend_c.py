"""The sensor-in-the-loop batch on the compiled C core (``ftk_simulate_sensing_batch``).

The C loop (``c/src/ftk_sensing.c``) repeats the Python stages operation for
operation; the random numbers are not drawn in C: :func:`run_batch` draws
them exactly as the Python loop does (:func:`~flatrack.simulation.sensing.stages.draw_sensors`
from each robot's seed, and the plant's disturbance stream) and hands the
arrays to C, so that both consume the same numbers and a robot's run agrees
with the Python loop to rounding (1e-9 m is promised and tested).

It applies to the flatness law (PD or PID) and to its disturbance observer
(:class:`~flatrack.control.observer.ObserverController`) on the scenario's
reference and robot geometry -- the scenario's own controller, one given, or
the blocks of a :class:`~flatrack.control.composite.SideBySide`, which
:func:`run_blocks` runs as one C batch each -- with or without the online
calibration (``[calibration]``), on the kinematic plant built from
``[disturbances]``; :func:`unsupported` says why not otherwise, and
:func:`flatrack.simulation.sensing.loop.simulate_batch` then runs the Python
loop and notes it in ``info["notes"]``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flatrack.control.common import SPAN_SLACK as _SPAN_SLACK
from flatrack.control.composite import SideBySide
from flatrack.control.flatness import FlatnessController
from flatrack.control.observer import ObserverConfig, ObserverController
from flatrack.core import limits
from flatrack.core.law import LIMIT_FLAGS
from flatrack.errors import FlatrackError
from flatrack.simulation import backend_c as core
from flatrack.simulation.sensing.calibration import calibrates, calibration_results
from flatrack.simulation.sensing.config import DisturbanceSpec, SensingConfig
from flatrack.simulation.sensing.sensors import draw_normal
from flatrack.simulation.sensing.stages import MEASUREMENT_NAMES, draw_sensors

__all__ = ["unsupported", "run_batch", "run_blocks", "config_values", "plant_values", "CONFIG_FIELDS",
           "PLANT_FIELDS"]

#: Fields of ftk_plant_params, in order (all ftk_real: an (R, 8) array casts to them).
PLANT_FIELDS = _PLANT = ("wheel_radius", "track_width", "longitudinal_slip", "lateral_slip_s", "accel_std", "accel_time_constant_s",
          "wheel_speed_max", "wheel_accel_max")
_SERIES = {("truth", "x"): "x", ("truth", "y"): "y", ("truth", "theta"): "theta", ("truth", "u"): "u",
           ("estimate", "x"): "x_hat", ("estimate", "y"): "y_hat", ("estimate", "theta"): "theta_hat",
           ("estimate", "speed"): "speed_hat", ("estimate", "fix_age"): "fix_age"}
_COMMANDS = ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y", "wheel_left_applied",
             "wheel_right_applied")
_FLAGS = ("saturated", "near_singular", "actuator_saturated")


def _controller_reason(scenario, controller) -> str | None:
    """Why the C loop cannot run ``controller`` (not a SideBySide) on ``scenario``, or None."""
    name = getattr(controller, "name", type(controller).__name__)
    if type(controller) not in (FlatnessController, ObserverController):
        return f"controller {name!r} (the C loop has the flatness law, PD/PID, and its disturbance observer)"
    if controller.trajectory is not scenario.trajectory:
        return f"controller {name!r} follows another reference than the scenario's"
    if controller.config.robot != scenario.controller.robot:
        return f"controller {name!r} assumes another robot geometry than the scenario's"
    if controller.config.wheel_speed_feedback:
        return "wheel-speed feedback (Python only)"
    if getattr(controller, "monitor", None) is not None:
        return "the closed-form monitor (Python only)"
    return None


def unsupported(scenario, controller=None, plant=None) -> str | None:
    """Why the C loop cannot run this batch, or None if it can.

    ``controller`` (default the scenario's, :func:`~flatrack.simulation.controllers.make_controller`)
    may be a :class:`FlatnessController` or an :class:`ObserverController` on the scenario's
    reference and robot, or a :class:`SideBySide` of them.
    """
    if not core.available():
        return "the C extension is not built"
    if controller is not None:
        for ctl in ([c for c, _ in controller.blocks] if isinstance(controller, SideBySide) else [controller]):
            reason = _controller_reason(scenario, ctl)
            if reason is not None:
                return reason
    elif scenario.outer_loop is not None and not isinstance(scenario.outer_loop, ObserverConfig):
        return f"outer loop controller.{scenario.outer_loop.key} (the C loop has the PD/PID law and the observer)"
    if plant is not None or scenario.plant is not None:
        kind = getattr(plant if plant is not None else scenario.plant, "kind", None)
        return f"plant {kind or type(plant).__name__!r} (the C loop has the kinematic plant only)"
    if scenario.controller.wheel_speed_feedback:
        return "wheel-speed feedback (Python only)"
    span = scenario.trajectory.t_span
    if span is not None and not (span[0] - _SPAN_SLACK <= 0.0 and scenario.simulation.duration <= span[1] + _SPAN_SLACK):
        return "the run leaves the reference's time span"
    return None


def _observer_of(scenario, controller) -> ObserverConfig | None:
    """The disturbance observer of the run's outer loop (the controller's, else the scenario's), if any."""
    if controller is None:
        return scenario.outer_loop if isinstance(scenario.outer_loop, ObserverConfig) else None
    return controller.observer if isinstance(controller, ObserverController) else None


#: The calibration's settings that are copied as they are into ftk_calibration_config.
_CALIBRATION_KEYS = ("window_s", "forgetting", "prior_m2", "min_distance_m", "min_turn_rad")
#: The flat fields of ftk_sensing_config in order (dotted paths into the struct; the vector files use it).
CONFIG_FIELDS = (("sensors.ideal",)
                 + tuple(f"sensors.{sensor}.{key}" for sensor in ("lps", "gyro", "accel", "mag", "encoders")
                         for key in ("enabled", "rate_hz", "noise_std", "latency_s", "stuck_from_s"))
                 + ("sensors.lps_bias[0]", "sensors.lps_bias[1]", "sensors.gyro_bias_walk", "sensors.mag_hard_iron[0]",
                    "sensors.mag_hard_iron[1]", "sensors.mag_soft_iron[0]", "sensors.mag_soft_iron[1]",
                    "sensors.mag_soft_iron[2]", "sensors.mag_soft_iron[3]", "sensors.encoder_ticks_per_rev")
                 + tuple(f"estimator.{key}" for key in (
                     "heading", "position", "position_gain", "speed_gain", "gate_m", "heading_gate_sigma",
                     "complementary_tau_s", "bias_tau_s", "use_magnetometer", "use_course", "course_min_speed",
                     "initial_heading_std", "gyro_bias_std", "estimated_velocity"))
                 + ("duration", "inner_rate_hz", "outer_rate_hz", "predict_between", "substeps",
                    "disturbance_accel[0]", "disturbance_accel[1]", "actuator_delay_s", "settling_band_m",
                    "steady_state_window_s", "observer.bandwidth", "observer.order")
                 + ("calibration.enabled",) + tuple(f"calibration.{key}" for key in _CALIBRATION_KEYS)
                 + ("calibration.scale_min", "calibration.scale_max"))
#: Codes of the C enums ftk_heading_filter and ftk_position_mode.
HEADING_CODE = {"ekf": 0, "complementary": 1, "truth": 2}
POSITION_CODE = {"odometry": 0, "imu": 1, "hold": 2, "truth": 3}


def config_values(scenario, sc: SensingConfig, dist: DisturbanceSpec, inner: float, outer: float,
                  controller=None) -> dict:
    """The ftk_sensing_config of a run as numbers by :data:`CONFIG_FIELDS` path.

    ``controller`` (a FlatnessController or ObserverController, default the scenario's) gives the
    observer (order 0: none).
    """
    sens, est, loops = sc.sensors, sc.estimator, sc.loops
    v: dict = {"sensors.ideal": int(sens.ideal)}
    for name, spec, enabled in (("lps", sens.lps, sens.lps.enabled), ("gyro", sens.gyro, True),
                                ("accel", sens.accel, True), ("mag", sens.mag, sens.mag.enabled),
                                ("encoders", sens.encoders, True)):
        stuck = spec.faults.stuck_from_s
        v.update({f"sensors.{name}.enabled": int(enabled), f"sensors.{name}.rate_hz": spec.rate_hz,
                  f"sensors.{name}.noise_std": getattr(spec, "noise_std", 0.0),
                  f"sensors.{name}.latency_s": getattr(spec, "latency_s", 0.0),
                  f"sensors.{name}.stuck_from_s": math.inf if stuck is None else stuck})
    for i in range(2):
        v[f"sensors.lps_bias[{i}]"] = sens.lps.bias[i]
        v[f"sensors.mag_hard_iron[{i}]"] = sens.mag.hard_iron[i]
        v[f"disturbance_accel[{i}]"] = float(dist.accel[i])
    for i, value in enumerate(c for row in sens.mag.soft_iron for c in row):
        v[f"sensors.mag_soft_iron[{i}]"] = value
    v["sensors.gyro_bias_walk"] = sens.gyro.bias_walk
    v["sensors.encoder_ticks_per_rev"] = sens.encoders.ticks_per_rev
    v["estimator.heading"] = HEADING_CODE[est.heading]
    v["estimator.position"] = POSITION_CODE[est.position]
    for key in ("position_gain", "speed_gain", "gate_m", "heading_gate_sigma", "complementary_tau_s", "bias_tau_s",
                "course_min_speed", "initial_heading_std"):
        v[f"estimator.{key}"] = getattr(est, key)
    v["estimator.use_magnetometer"], v["estimator.use_course"] = int(est.use_magnetometer), int(est.use_course)
    v["estimator.gyro_bias_std"] = math.hypot(sens.gyro.bias, sens.gyro.bias_std)  # the Python EKF's prior
    v["estimator.estimated_velocity"] = int(est.velocity == "estimated")
    # The metrics' window as tracking_metrics takes it: a quarter of the run unless given.
    t_end = int(round(scenario.simulation.duration * inner)) * (1.0 / inner)
    window = scenario.metrics.steady_state_window
    v.update({"duration": scenario.simulation.duration, "inner_rate_hz": inner, "outer_rate_hz": outer,
              "predict_between": int(loops.between == "predict"), "substeps": loops.substeps,
              "actuator_delay_s": float(dist.actuator_delay_s), "settling_band_m": scenario.metrics.settling_band,
              "steady_state_window_s": t_end / 4.0 if window is None else float(min(window, t_end))})
    observer = _observer_of(scenario, controller)
    v["observer.bandwidth"] = 0.0 if observer is None else observer.bandwidth
    v["observer.order"] = 0 if observer is None else observer.order
    cal = sc.calibration
    v["calibration.enabled"] = int(cal is not None)
    for key in _CALIBRATION_KEYS:
        v[f"calibration.{key}"] = 0.0 if cal is None else float(getattr(cal, key))
    v["calibration.scale_min"], v["calibration.scale_max"] = (0.0, 0.0) if cal is None else map(float, cal.scale_range)
    return v


def _fill_config(c, values: dict) -> None:
    for path, value in values.items():
        target, name = c, path
        while "." in name:
            head, name = name.split(".", 1)
            target = getattr(target, head)
        if name.endswith("]"):
            field, index = name[:-1].split("[")
            getattr(target, field)[int(index)] = value
        else:
            setattr(target, name, value)


def plant_values(scenario, dist: DisturbanceSpec, r: int) -> np.ndarray:
    """ftk_plant_params of each robot: the true geometry and the disturbances (per robot where given)."""
    robot = scenario.controller.robot
    values = {"wheel_radius": robot.wheel_radius * np.asarray(dist.wheel_radius_scale, float),
              "track_width": robot.track_width * np.asarray(dist.track_width_scale, float)}
    for key in _PLANT[2:]:
        values[key] = np.asarray(getattr(dist, key), float)
    return np.ascontiguousarray(np.column_stack([np.broadcast_to(values[k], (r,)) for k in _PLANT]), dtype=np.float64)


class _Binder:
    """Points ftk_draws / ftk_series fields at numpy arrays, keeping the arrays alive."""

    def __init__(self):
        self.keep: list = []

    def robot_major(self, target, array: np.ndarray | None, channels: int, flags: bool = False) -> None:
        """A (samples, R, channels) draw array, copied robot-major: each robot reads its samples in order."""
        if array is None:
            return
        array = np.ascontiguousarray(np.swapaxes(array.reshape(array.shape[0], array.shape[1], -1), 0, 1))
        samples = array.shape[1]
        if flags:
            self.flags(target, array, 1, samples, True)
        else:
            self.real(target, array, channels, samples * channels, True)

    def real(self, target, array: np.ndarray | None, sample_stride: int, robot_stride: int, const: bool) -> None:
        if array is None:
            return
        array = np.ascontiguousarray(array, dtype=np.float64)
        self.keep.append(array)
        target.data = core.ffi.cast("const double *" if const else "double *", core.ffi.from_buffer(array))
        target.sample_stride, target.robot_stride = sample_stride, robot_stride

    def flags(self, target, array: np.ndarray | None, sample_stride: int, robot_stride: int, const: bool) -> None:
        if array is None:
            return
        array = np.ascontiguousarray(array)
        assert array.dtype == np.bool_ or array.dtype == np.uint8
        self.keep.append(array)
        kind = "const unsigned char *" if const else "unsigned char *"
        target.data = core.ffi.cast(kind, core.ffi.from_buffer(array.view(np.uint8)))
        target.sample_stride, target.robot_stride = sample_stride, robot_stride


def _bind_draws(b: _Binder, d, draws, disturbance) -> None:
    """The draws for C: the (samples, R, channels) arrays robot-major, the (R, ...) ones as they are."""
    for name, noise in (("lps", draws.lps_noise), ("gyro", draws.gyro_noise), ("accel", draws.accel_noise),
                        ("mag", draws.mag_noise)):
        b.robot_major(getattr(d, f"{name}_noise"), noise, 2)
    b.real(d.gyro_bias, draws.gyro_bias, 0, 1, True)
    b.real(d.accel_bias, draws.accel_bias, 0, 2, True)
    b.real(d.encoder_offset, draws.encoder_offset, 0, 2, True)
    b.robot_major(d.disturbance_noise, disturbance, 2)
    for name, prefix, channels in (("lps", "lps", 2), ("gyro", "gyro", 1), ("accel", "accel", 2), ("mag", "mag", 1),
                                   ("encoders", "encoder", 2)):
        valid, outlier = draws.faults.get(name, (None, None))
        b.robot_major(getattr(d, f"{prefix}_valid"), valid, 1, flags=True)
        b.robot_major(getattr(d, f"{prefix}_outlier"), outlier, channels)


#: The groups of recorded series (BatchResult attributes) a run can ask for.
SERIES_GROUPS = ("truth", "estimate", "commands", "measurements")


def _bind_record(b: _Binder, rec, n_samples: int, r: int, draws, groups) -> dict:
    """Output arrays (N, R) of the series ``groups`` and the measurement arrays; returns them by name."""
    out: dict = {}
    names = [name for (group, _), name in _SERIES.items() if group in groups]
    names += list(_COMMANDS) if "commands" in groups else []
    for name in names:
        out[name] = np.empty((n_samples, r))
        b.real(getattr(rec, name), out[name], r, 1, False)
    for name in _FLAGS + ("limits",) if "commands" in groups else ():
        out[name] = np.zeros((n_samples, r), np.uint8)
        b.flags(getattr(rec, name), out[name], r, 1, False)
    counts = {k: len(v) for k, v in draws.times.items()}
    used = draws.used if "measurements" in groups else dict.fromkeys(draws.used, False)
    if used["lps"]:
        out["lps"] = np.empty((counts["lps"], r, 2))
        b.real(rec.lps, out["lps"], 2 * r, 2, False)
        out["lps_valid"] = np.zeros((counts["lps"], r), np.uint8)
        b.flags(rec.lps_valid, out["lps_valid"], r, 1, False)
    if used["gyro"]:
        out["gyro"] = np.empty((counts["gyro"], r))
        b.real(rec.gyro, out["gyro"], r, 1, False)
    if used["mag"]:
        out["mag"] = np.empty((counts["mag"], r))
        b.real(rec.mag, out["mag"], r, 1, False)
    if used["encoders"]:
        out["odometry"] = np.empty((max(counts["encoders"] - 1, 0), r))
        b.real(rec.odometry, out["odometry"], r, 1, False)
    return out


def _measurements(out: dict, draws) -> dict:
    """The raw sensor outputs in the layout of the Python loop's BatchResult.measurements."""
    m = {name: np.array([]) for name in MEASUREMENT_NAMES}
    steps = {name: np.nonzero(mask)[0] for name, mask in draws.masks.items()}
    if draws.used["lps"]:
        m.update(lps_step=steps["lps"], lps=out["lps"], lps_valid=out["lps_valid"].astype(bool))
    if draws.used["gyro"]:
        m.update(gyro_step=steps["gyro"], gyro=out["gyro"])
    if draws.used["mag"]:
        m.update(mag_step=steps["mag"], mag=out["mag"])
    if draws.used["encoders"] and len(steps["encoders"]) > 1:
        m.update(encoder_step=steps["encoders"][1:], odometry_speed=out["odometry"])
    return m


def _metrics(m, rejected: int, band: float, window: float) -> dict:
    """The metrics dict of one robot (the keys and order of the Python loop's) from ftk_sensing_metrics."""
    out = core.tracking_metrics_dict(m.tracking, band, window)
    out.update({"time_without_fix_s": float(m.time_without_fix_s), "longest_fix_gap_s": float(m.longest_fix_gap_s),
                "fixes_rejected": int(rejected), "peak_error_m": float(m.peak_error_m),
                "heading_rms_error_rad": float(m.heading_rms_error_rad),
                "heading_max_error_rad": float(m.heading_max_error_rad),
                "position_estimate_rms_m": float(m.position_estimate_rms_m),
                "time_actuator_saturated_s": float(m.time_actuator_saturated_s),
                "max_wheel_speed_rad_s": float(m.max_wheel_speed_rad_s),
                "max_abs_omega_rad_s": float(m.max_abs_omega_rad_s), "outputs_finite": bool(m.outputs_finite)})
    return out


def _part(dist: DisturbanceSpec, part: slice, r: int) -> DisturbanceSpec:
    """The disturbances of the robots ``part`` of a batch of ``r`` (per-robot arrays sliced)."""
    changes = {f: value[part] for f, value in vars(dist).items() if isinstance(value, np.ndarray) and value.shape == (r,)}
    return replace(dist, **changes) if changes else dist


def _join(parts: list[dict]) -> dict:
    """Per-robot arrays of the blocks joined along the robot axis (1); the shared 1-D ones (steps) kept."""
    return {k: parts[0][k] if np.ndim(parts[0][k]) < 2 else np.concatenate([p[k] for p in parts], axis=1)
            for k in parts[0]}


def run_blocks(scenario, sc: SensingConfig, dist: DisturbanceSpec, seeds: np.ndarray, t: np.ndarray, inner: float,
               outer: float, threads: int | None = None, series: bool = True, controller=None):
    """:func:`run_batch` for a controller, or for each block of a :class:`SideBySide` (robots are
    independent: the blocks' results joined in robot order are those of one batch)."""
    if not isinstance(controller, SideBySide):
        runs = [run_batch(scenario, sc, dist, seeds, t, inner, outer, threads, series, controller)]
    else:
        r = len(seeds)
        if controller.robots != r:
            raise FlatrackError(f"SideBySide runs {controller.robots} robots, the batch has {r}")
        runs = [run_batch(scenario, sc, _part(dist, part, r), seeds[part], t, inner, outer, threads, series, ctl)
                for (ctl, _), part in zip(controller.blocks, controller.parts)]
    truth, estimate, commands, measured = (_join([run[i] for run in runs]) for i in range(4))
    rejected = np.concatenate([run[4] for run in runs])
    metrics = [m for run in runs for m in run[5]]
    info = dict(runs[0][6])
    if len(runs) > 1:
        info["c_batches"] = len(runs)
    if runs[0][7] is not None:
        more, info["calibration"] = _calibration_outputs(_join([run[7] for run in runs]))
        measured.update(more)
    return truth, estimate, commands, measured, rejected, metrics, info


def _calibration_outputs(cal: dict) -> tuple[dict, dict]:
    """:func:`~flatrack.simulation.sensing.calibration.calibration_results` of the C record: a row at each
    fix (its arrival time, s) that updated some robot of the batch, and the final scales."""
    rows = np.any(cal["used"].astype(bool), axis=1)
    final = [cal[name][-1] if len(cal[name]) else np.ones(cal[name].shape[1]) for name in ("radius_scale",
                                                                                          "track_scale")]
    return calibration_results(cal["t"][rows], cal["radius_scale"][rows], cal["track_scale"][rows], *final)


def run_batch(scenario, sc: SensingConfig, dist: DisturbanceSpec, seeds: np.ndarray, t: np.ndarray, inner: float,
              outer: float, threads: int | None = None, series: bool = True, controller=None):
    """Simulate the robots of ``seeds`` in C (``controller``: a FlatnessController or ObserverController
    that :func:`unsupported` accepts; default the scenario's).

    Returns ``(truth, estimate, commands, measurements, rejected, metrics, info, calibration)``: the
    recorded series (empty dicts unless ``series``), the fixes rejected (R,), the metrics dict of each
    robot (computed in C as the run goes), run details, and the calibration's record (``t`` (s) of
    each fix, ``radius_scale``, ``track_scale`` and ``used`` per fix and robot; None without one). Raises FlatrackError if the C core rejects an
    input or a robot's state stops being finite (the caller then runs the Python loop).
    """
    ffi, lib = core.ffi, core.lib
    r, n_samples = len(seeds), len(t)
    scfg = ffi.new("ftk_sensing_config *")
    values = config_values(scenario, sc, dist, inner, outer, controller)
    _fill_config(scfg, values)
    sizes = ffi.new("ftk_sensing_sizes *")
    core.check_status(lib.ftk_sensing_check(scfg, sizes), f"{scenario.name}: sensing configuration")
    draws = draw_sensors(sc, seeds, t, inner)
    counts = {k: len(v) for k, v in draws.times.items()}
    if sizes.steps != n_samples - 1 or any(getattr(sizes, k) != counts[k] for k in counts):
        raise FlatrackError(f"{scenario.name}: the C and Python sensor schedules disagree")
    plants = plant_values(scenario, dist, r)
    disturbance = None
    if np.any(plants[:, _PLANT.index("accel_std")] > 0):
        disturbance = draw_normal(draws.generators["disturbance"], n_samples, 2)
    b = _Binder()
    d = ffi.new("ftk_sensing_draws *")
    _bind_draws(b, d, draws, disturbance)
    rec = ffi.new("ftk_sensing_record *")
    groups = set(SERIES_GROUPS if series is True else (series or ()))
    unknown = groups - set(SERIES_GROUPS)
    if unknown:
        raise ValueError(f"unknown series {', '.join(sorted(unknown))} (of {', '.join(SERIES_GROUPS)})")
    out = _bind_record(b, rec, n_samples, r, draws, groups)
    calibration = None
    if calibrates(sc):
        count = len(draws.times["lps"])
        calibration = {"t": draws.times["lps"], "radius_scale": np.ones((count, r)), "track_scale": np.ones((count, r)),
                       "used": np.zeros((count, r), np.uint8)}
        b.real(rec.radius_scale, calibration["radius_scale"], r, 1, False)
        b.real(rec.track_scale, calibration["track_scale"], r, 1, False)
        b.flags(rec.calibration_used, calibration["used"], r, 1, False)
    cfg = core.c_config(scenario.controller if controller is None else controller.config)
    ref = core.prepare_reference(scenario, "auto", scenario.simulation.duration)
    ini = ffi.new("ftk_initial *")
    i0 = scenario.initial
    ini.x, ini.y, ini.theta, ini.u = i0.x, i0.y, i0.theta, i0.u
    workspace = np.empty(max(r * sizes.workspace, 1))
    summaries = ffi.new("ftk_sensing_summary[]", r)
    threads = core.default_threads() if threads is None else limits.check_threads(threads)
    status = lib.ftk_simulate_sensing_batch(cfg, ref.traj, scfg, ini, r,
                                            ffi.cast("ftk_plant_params *", ffi.from_buffer(plants)), d, rec,
                                            ffi.cast("double *", ffi.from_buffer(workspace)), len(workspace),
                                            summaries, min(threads, r))
    if ref.error:
        err = ref.error[0]
        raise err if isinstance(err, FlatrackError) else FlatrackError(
            f"{scenario.name}: the reference failed during the C run ({err})")
    core.check_status(status, f"{scenario.name}: C sensor loop")
    rejected = np.array([summaries[i].fixes_rejected for i in range(r)], dtype=int)
    band, window = values["settling_band_m"], values["steady_state_window_s"]
    metrics = [_metrics(summaries[i].metrics, rejected[i], band, window) for i in range(r)]
    info = {"reference": ref.source, "threads": min(threads, r)}
    truth = {key: out[name] for (group, key), name in _SERIES.items() if group == "truth" and name in out}
    estimate = {key: out[name] for (group, key), name in _SERIES.items() if group == "estimate" and name in out}
    commands = {}
    if "commands" in groups:
        commands = {name: out[name] for name in _COMMANDS}
        commands.update({name: out[name].astype(bool) for name in _FLAGS})
        commands.update(core.limit_flags(out["limits"]))
    measured = _measurements(out, draws) if "measurements" in groups else {}
    return truth, estimate, commands, measured, rejected, metrics, info, calibration
