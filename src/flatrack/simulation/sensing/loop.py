"""The multi-rate sensor-in-the-loop simulator, vectorised over a batch of robots.

One call advances R robots at once (numpy arrays of shape (R,)); robot ``i``
uses its own random streams from ``seeds[i]`` (see
:mod:`flatrack.simulation.sensing.sensors`), so its run is the same whether it is
simulated alone or in a batch.

Per inner step ``k`` (time ``t_k = k / inner_rate_hz``):

1. the interval sensors (gyro, accelerometer, encoders) report the motion of
   the last step ``[t_(k-1), t_k]`` (with their latency);
2. the estimator propagates heading and position over that step;
3. the absolute sensors (magnetometer, positioning fix with its latency)
   correct the estimate; a fix also yields the course over ground;
4. the outer loop (at ``outer_rate_hz``, or at every step with
   ``between = "predict"``) computes ``a = (a_x, a_y)`` from the estimated
   position and velocity; the inner loop computes ``(a_t, omega)`` from ``a``
   and the estimated heading at every step, exactly as
   :func:`flatrack.control.flatness.control_law` (same limits, anti-windup and
   singular-speed rule); the speed state ``u`` advances by explicit Euler;
5. the command becomes wheel speeds with the controller's *nominal* wheel
   radius and track width; the actuators apply delay, acceleration and speed
   limits; the plant turns wheel speeds into motion with its *true* geometry,
   slip and disturbance drift, integrated by RK4 with ``substeps`` steps.

The single-run entry point :func:`simulate_sensing` is what
:func:`flatrack.simulate` calls for scenarios with the sensing sections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from flatrack.errors import FlatrackError
from flatrack.core.metrics import tracking_metrics
from flatrack.io import limits
from flatrack.io.scenario import Scenario
from flatrack.simulation.simulate import SimulationResult
from flatrack.simulation.sensing.config import DisturbanceSpec, SensingConfig
from flatrack.simulation.sensing.estimators import ComplementaryHeading, HeadingEKF, PositionEstimator
from flatrack.simulation.sensing.sensors import Channel, draw_normal, draw_uniform, magnetometer_heading, robot_generators, sample_steps, wrap_angle

__all__ = ["BatchResult", "simulate_batch", "simulate_sensing", "SensingResult", "EXTRA_METRIC_KEYS"]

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


def simulate_batch(scenario: Scenario, seeds: Sequence[int] | None = None, *,
                   config: SensingConfig | None = None, disturbance_overrides: dict | None = None,
                   metrics: bool = True) -> BatchResult:
    """Simulate R robots with sensors, estimator, multi-rate loops and disturbances.

    Parameters
    ----------
    scenario : Scenario
        Core scenario (trajectory, initial state, controller, duration); its
        ``extras`` supply the sensing configuration unless ``config`` is given.
    seeds : sequence of int, optional
        One seed per robot; default the scenario's ``[sensors] seed``.
    config : SensingConfig, optional
    disturbance_overrides : dict, optional
        Per-robot values (arrays of shape (R,)) of :class:`DisturbanceSpec`
        fields, e.g. ``{"wheel_radius_scale": ...}`` for a mismatch study in one batch.
    metrics : bool
        Compute the per-robot metrics dicts.

    Returns
    -------
    BatchResult
    """
    sc = config or SensingConfig.from_extras(scenario.extras)
    sens, est, loops = sc.sensors, sc.estimator, sc.loops
    if seeds is None:
        seeds = [sens.seed]
    seeds = np.asarray(list(seeds), dtype=np.int64)
    R = len(seeds)
    if R == 0:
        raise FlatrackError("simulate_batch needs at least one seed")
    dist = _disturbances(sc.disturbances, disturbance_overrides, R)
    cfg = scenario.controller
    gains, lim = cfg.gains, cfg.limits
    r_nom, d_nom = cfg.robot.wheel_radius, cfg.robot.track_width
    ini = scenario.initial

    if sens.ideal:
        inner = loops.inner_rate_hz or scenario.simulation.rate_hz
        outer = loops.outer_rate_hz or inner
    else:
        inner = loops.inner_rate_hz or sens.gyro.rate_hz
        outer = loops.outer_rate_hz or (sens.lps.rate_hz if sens.lps.enabled else inner)
    duration = scenario.simulation.duration
    n = int(round(duration * inner))
    if n < 1:
        raise FlatrackError(f"{scenario.name}: duration {duration:g} s is shorter than one inner step")
    if n > limits.MAX_SAMPLES_PER_RUN or n * R > limits.MAX_BATCH_STEPS:
        raise FlatrackError(f"{scenario.name}: {n} steps x {R} robots is too large a batch (caps: "
                            f"{limits.MAX_SAMPLES_PER_RUN} steps per run, {limits.MAX_BATCH_STEPS} per batch)")
    dt = 1.0 / inner
    t = np.arange(n + 1) * dt
    ref = np.moveaxis(scenario.trajectory.derivatives(t, 2), -1, 0)   # (N, 3, 2)
    ref_rows = ref.reshape(n + 1, 6).tolist()

    def steps(seconds: float) -> int:
        return int(round(seconds * inner))

    ideal = sens.ideal
    gens = robot_generators(seeds)

    # --- sample schedules and noise, all drawn up front
    def schedule(rate):
        mask = sample_steps(rate, inner, n)
        return mask, t[mask]

    lps_mask, lps_times = schedule(sens.lps.rate_hz)
    gyro_mask, gyro_times = schedule(sens.gyro.rate_hz)
    acc_mask, acc_times = schedule(sens.accel.rate_hz)
    mag_mask, mag_times = schedule(sens.mag.rate_hz)
    enc_mask, enc_times = schedule(sens.encoders.rate_hz)
    outer_mask = sample_steps(outer, inner, n)
    if loops.between == "predict":
        outer_mask[:] = True

    lps_noise = draw_normal(gens["lps"], len(lps_times), 2)
    lps_ch = Channel(sens.lps.faults, gens["lps"], lps_times, 2)
    gyro_noise = draw_normal(gens["gyro"], len(gyro_times), 2)      # [:, :, 0] white, [:, :, 1] bias walk
    gyro_bias = sens.gyro.bias + sens.gyro.bias_std * draw_normal(gens["gyro"], 1, 1)[0, :, 0]
    gyro_ch = Channel(sens.gyro.faults, gens["gyro"], gyro_times, 1)
    acc_noise = draw_normal(gens["accel"], len(acc_times), 2)
    acc_bias = sens.accel.bias_std * draw_normal(gens["accel"], 1, 2)[0]
    acc_ch = Channel(sens.accel.faults, gens["accel"], acc_times, 2)
    mag_noise = draw_normal(gens["mag"], len(mag_times), 2)
    mag_ch = Channel(sens.mag.faults, gens["mag"], mag_times, 1)
    tick = 2.0 * math.pi / sens.encoders.ticks_per_rev
    enc_offset = tick * draw_uniform(gens["encoders"], 2).T          # unknown initial phase within a tick
    enc_ch = Channel(sens.encoders.faults, gens["encoders"], enc_times, 2)
    dist_noise = draw_normal(gens["disturbance"], n + 1, 2) if np.any(np.asarray(dist.accel_std) > 0) else None

    lat_lps, lat_gyro = steps(sens.lps.latency_s), steps(sens.gyro.latency_s)
    lat_acc, lat_mag = steps(sens.accel.latency_s), steps(sens.mag.latency_s)
    delay_act = steps(dist.actuator_delay_s)

    # --- state
    zeros = np.zeros(R)
    lo, hi = cfg.u_bounds
    u = np.full(R, min(max(ini.u, lo), hi))
    x, y, th = zeros + ini.x, zeros + ini.y, zeros + ini.theta
    ix = zeros.copy()
    iy = zeros.copy()
    wheel0 = u / r_nom
    wl_app, wr_app = wheel0.copy(), wheel0.copy()
    r_true = r_nom * np.asarray(dist.wheel_radius_scale, float)
    d_true = d_nom * np.asarray(dist.track_width_scale, float)
    slip_keep = 1.0 - np.asarray(dist.longitudinal_slip, float)
    lat_gain = np.asarray(dist.lateral_slip_s, float)
    drift_x, drift_y = zeros.copy(), zeros.copy()
    tau_d = np.asarray(dist.accel_time_constant_s, float)
    decay = np.exp(-dt / tau_d)
    acc_dx, acc_dy = (float(c) for c in dist.accel)
    acc_std = np.asarray(dist.accel_std, float)
    w_max = np.asarray(dist.wheel_speed_max, float)
    wa_max = np.asarray(dist.wheel_accel_max, float)
    limit_speed = bool(np.any(np.isfinite(w_max)))
    limit_accel = bool(np.any(np.isfinite(wa_max)))
    phi_l, phi_r = zeros.copy(), zeros.copy()

    N = n + 1
    H = {k: np.empty((N, R)) for k in ("x", "y", "theta", "u", "vg", "wg")}
    E = {k: np.empty((N, R)) for k in ("x", "y", "theta", "speed", "fix_age")}
    C = {k: np.empty((N, R)) for k in ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y",
                                       "wheel_left_applied", "wheel_right_applied")}
    F = {k: np.zeros((N, R), bool) for k in ("saturated", "near_singular", "actuator_saturated")}
    cmd_l = np.empty((N, R))
    cmd_r = np.empty((N, R))
    H["vg"][0] = 0.5 * r_true * (wl_app + wr_app) * slip_keep
    H["wg"][0] = 0.0

    # --- estimator
    truth_heading = ideal or est.heading == "truth"
    truth_position = ideal or est.position == "truth"
    if not truth_heading and est.heading == "ekf":
        heading = HeadingEKF(zeros + ini.theta, est.initial_heading_std,
                             math.hypot(sens.gyro.bias, sens.gyro.bias_std), sens.gyro.noise_std,
                             sens.gyro.bias_walk, est.heading_gate_sigma)
    elif not truth_heading:
        heading = ComplementaryHeading(zeros + ini.theta, est.complementary_tau_s, est.bias_tau_s)
    else:
        heading = None
    if est.position == "hold":
        # Without prediction the estimate is the last fix itself; a gate around a stale position
        # would reject the fixes of a moving robot.
        pos = PositionEstimator(zeros + ini.x, zeros + ini.y, u.copy(), 1.0, 0.0, np.inf)
    else:
        pos = PositionEstimator(zeros + ini.x, zeros + ini.y, u.copy(), est.position_gain,
                                est.speed_gain if est.position == "imu" else 0.0, est.gate_m)
    th_hat = zeros + ini.theta
    gyro_rate = zeros.copy()
    acc_long = zeros.copy()
    v_odo = u.copy()
    last_ticks = (np.floor((phi_l + enc_offset[:, 0]) / tick), np.floor((phi_r + enc_offset[:, 1]) / tick))
    last_enc_k = 0
    last_fix_k = np.zeros(R, int)          # the known initial posture counts as a fix at t = 0
    prev_fix_x, prev_fix_y = zeros + ini.x, zeros + ini.y
    prev_fix_valid = np.zeros(R, bool)
    prev_fix_k = np.zeros(R, int)
    last_raw_fix = None
    fixes_rejected = np.zeros(R, int)
    j_lps = j_gyro = j_acc = j_mag = j_enc = 0
    rec: dict[str, list] = {name: [] for name in ("lps_step", "lps", "lps_valid", "gyro_step", "gyro",
                                                  "mag_step", "mag", "encoder_step", "odometry_speed")}
    need_accel = est.position == "imu"
    use_mag = sens.mag.enabled and est.use_magnetometer and not truth_heading
    mag_var = max(sens.mag.noise_std, 1e-4) ** 2
    mag_interval = 1.0 / min(sens.mag.rate_hz, inner)
    fix_interval = 1.0 / min(sens.lps.rate_hz, inner)
    a_x = zeros.copy()
    a_y = zeros.copy()
    e_x = zeros.copy()
    e_y = zeros.copy()
    sat_prev = np.zeros(R, bool)
    last_outer_k = None
    pid = gains.is_pid
    kp, kd, ki = gains.kp, gains.kd, gains.ki
    forward = cfg.direction == "forward"
    half_nom = 0.5 * d_nom
    subst = loops.substeps
    h = dt / subst
    use_state_velocity = est.velocity != "estimated"

    for k in range(N):
        tk = t[k]
        H["x"][k], H["y"][k], H["theta"][k] = x, y, th
        # 1. interval sensors
        if ideal:
            gyro_rate = H["wg"][k]
        else:
            if gyro_mask[k]:
                kk = max(k - lat_gyro, 0)
                val = H["wg"][kk] + gyro_bias + sens.gyro.noise_std * gyro_noise[j_gyro, :, 0]
                if gyro_ch.trivial:
                    gyro_rate = val
                else:
                    val, ok = gyro_ch.apply(j_gyro, tk, val[:, None])
                    gyro_rate = np.where(ok, val[:, 0], gyro_rate)
                rec["gyro_step"].append(k)
                rec["gyro"].append(gyro_rate)
                if j_gyro + 1 < len(gyro_times):
                    step_s = gyro_times[j_gyro + 1] - gyro_times[j_gyro]
                    gyro_bias = gyro_bias + sens.gyro.bias_walk * math.sqrt(step_s) * gyro_noise[j_gyro, :, 1]
                j_gyro += 1
            if need_accel and acc_mask[k]:
                kk = max(k - lat_acc, 0)
                along = (H["vg"][kk] - H["vg"][max(kk - 1, 0)]) / dt
                lateral = H["vg"][kk] * H["wg"][kk]
                val = np.stack([along, lateral], 1) + acc_bias + sens.accel.noise_std * acc_noise[j_acc]
                val, ok = acc_ch.apply(j_acc, tk, val)
                acc_long = np.where(ok, val[:, 0], acc_long)
                j_acc += 1
            if enc_mask[k]:
                ticks_l = np.floor((phi_l + enc_offset[:, 0]) / tick)
                ticks_r = np.floor((phi_r + enc_offset[:, 1]) / tick)
                if k > last_enc_k:
                    scale = tick / ((k - last_enc_k) * dt)
                    wheel_l, wheel_r = (ticks_l - last_ticks[0]) * scale, (ticks_r - last_ticks[1]) * scale
                    if enc_ch.trivial:
                        v_odo = 0.5 * r_nom * (wheel_l + wheel_r)
                    else:
                        wheel, ok = enc_ch.apply(j_enc, tk, np.stack([wheel_l, wheel_r], 1))
                        v_odo = np.where(ok, 0.5 * r_nom * (wheel[:, 0] + wheel[:, 1]), v_odo)
                    rec["encoder_step"].append(k)
                    rec["odometry_speed"].append(v_odo)
                last_ticks, last_enc_k = (ticks_l, ticks_r), k
                j_enc += 1

        # 2. propagation over [t_(k-1), t_k]
        if k > 0:
            th_old = th_hat
            if truth_heading:
                th_hat = th.copy()
            else:
                heading.predict(gyro_rate, dt)
                th_hat = heading.theta
            if truth_position:
                pos.x, pos.y, pos.speed = x.copy(), y.copy(), H["vg"][k].copy()
            elif est.position == "odometry":
                pos.predict(v_odo, 0.5 * (th_old + th_hat), dt)
            elif est.position == "imu":
                pos.predict(pos.speed + acc_long * dt, 0.5 * (th_old + th_hat), dt)

        # 3. absolute measurements
        if not ideal and use_mag and mag_mask[k]:
            kk = max(k - lat_mag, 0)
            psi = magnetometer_heading(H["theta"][kk], mag_noise[j_mag], sens.mag.noise_std,
                                       sens.mag.hard_iron, sens.mag.soft_iron)
            psi, ok = mag_ch.apply(j_mag, tk, psi[:, None])
            rec["mag_step"].append(k)
            rec["mag"].append(psi[:, 0])
            reference = E["theta"][kk] if kk < k else None
            if isinstance(heading, HeadingEKF):
                heading.update(psi[:, 0], mag_var, ok, reference)
            else:
                heading.update(psi[:, 0], mag_interval, ok, reference)
            th_hat = heading.theta
        if not ideal and sens.lps.enabled and lps_mask[k]:
            kk = max(k - lat_lps, 0)
            noise = sens.lps.noise_std * lps_noise[j_lps]
            z = np.stack([H["x"][kk] + sens.lps.bias[0], H["y"][kk] + sens.lps.bias[1]], 1) + noise
            z, ok = lps_ch.apply(j_lps, tk, z)
            if last_raw_fix is not None:
                # A sensor that repeats itself exactly is stuck: its fix carries no information.
                ok = ok & ~np.all(z == last_raw_fix, axis=1)
            last_raw_fix = z.copy()
            rec["lps_step"].append(k)
            rec["lps"].append(z)
            rec["lps_valid"].append(ok)
            if not truth_position:
                ref_x = E["x"][kk] if kk < k else None
                ref_y = E["y"][kk] if kk < k else None
                accepted = pos.correct(z[:, 0], z[:, 1], ok, ref_x, ref_y, th_hat, fix_interval)
            else:
                accepted = ok
            fixes_rejected += (~accepted).astype(int)
            if not truth_heading and est.use_course:
                gap = kk - prev_fix_k
                dx, dy = z[:, 0] - prev_fix_x, z[:, 1] - prev_fix_y
                dist_m = np.hypot(dx, dy)
                span = gap * dt
                usable = (accepted & prev_fix_valid & (gap > 0) & (span <= 3.0 * fix_interval + 1e-9) &
                          (dist_m > np.maximum(est.course_min_speed * span, 6.0 * sens.lps.noise_std)))
                if np.any(usable):
                    course = np.arctan2(dy, dx) + np.where(pos.speed < 0, math.pi, 0.0)
                    # The chord between two fixes is parallel to the heading midway between them.
                    mid = np.clip(kk - gap // 2, 0, max(k - 1, 0))
                    reference = np.where(mid < k, E["theta"][mid, np.arange(R)], th_hat)
                    var = 2.0 * sens.lps.noise_std ** 2 / np.maximum(dist_m, 1e-9) ** 2 + 1e-6
                    if isinstance(heading, HeadingEKF):
                        heading.update(course, var, usable, reference)
                    else:
                        heading.update(course, fix_interval, usable, reference)
                    th_hat = heading.theta
            prev_fix_x = np.where(accepted, z[:, 0], prev_fix_x)
            prev_fix_y = np.where(accepted, z[:, 1], prev_fix_y)
            prev_fix_k = np.where(accepted, kk, prev_fix_k)
            prev_fix_valid = prev_fix_valid | accepted
            last_fix_k = np.where(accepted, k, last_fix_k)
            j_lps += 1
        elif ideal or truth_position:
            last_fix_k[:] = k
        E["x"][k], E["y"][k], E["theta"][k], E["speed"][k] = pos.x, pos.y, th_hat, pos.speed
        E["fix_age"][k] = (k - last_fix_k) * dt

        # 4. outer loop
        c, s = np.cos(th_hat), np.sin(th_hat)
        rx, ry, rvx, rvy, rax, ray = ref_rows[k]
        if outer_mask[k]:
            if pid and last_outer_k is not None:
                span = (k - last_outer_k) * dt
                imax = lim.integral_max
                ix = np.where(sat_prev, ix, np.clip(ix + e_x * span, -imax, imax))
                iy = np.where(sat_prev, iy, np.clip(iy + e_y * span, -imax, imax))
            if use_state_velocity:
                vx, vy = u * c, u * s
            else:
                vx, vy = pos.speed * c, pos.speed * s
            e_x = pos.x - rx
            e_y = pos.y - ry
            a_x = rax - kd * (vx - rvx) - kp * e_x - ki * ix
            a_y = ray - kd * (vy - rvy) - kp * e_y - ki * iy
            last_outer_k = k
            sat_prev = np.zeros(R, bool)
        # inner loop (the law of flatrack.control.flatness.control_law, vectorised)
        a_t = a_x * c + a_y * s
        sat = np.abs(a_t) > lim.a_max
        a_t = np.where(sat, np.copysign(lim.a_max, a_t), a_t)
        num = a_y * c - a_x * s
        if forward:
            sing = u < cfg.eps
            omega = num / np.maximum(u, cfg.eps)
        else:
            sing = np.abs(u) <= cfg.eps
            omega = np.where(sing, 0.0, num / np.where(sing, 1.0, u))
        big = np.abs(omega) > lim.omega_max
        omega = np.where(big, np.copysign(lim.omega_max, omega), omega)
        sat |= big
        v = np.clip(u, lo, hi)
        wind = ((u >= hi) & (a_t > 0)) | ((u <= lo) & (a_t < 0))
        u_dot = np.where(wind, 0.0, a_t)
        sat |= wind
        if math.isfinite(lim.wheel_speed_max):
            peak = np.maximum(np.abs(v - omega * half_nom), np.abs(v + omega * half_nom)) / r_nom
            over = peak > lim.wheel_speed_max
            scale = np.where(over, lim.wheel_speed_max / np.where(over, peak, 1.0), 1.0)
            v, omega = v * scale, omega * scale
            sat |= over
            u_dot = np.where(over & (u_dot * u > 0), 0.0, u_dot)
        finite = np.isfinite(v) & np.isfinite(omega) & np.isfinite(u_dot)
        if not finite.all():
            # Overflow from absurd inputs: hold the speed and stop turning rather than emit inf/NaN.
            v = np.where(finite, v, np.where(np.isfinite(u), np.clip(u, lo, hi), 0.0))
            omega = np.where(finite, omega, 0.0)
            u_dot = np.where(finite, u_dot, 0.0)
            sat |= ~finite
        sat_prev |= sat
        wl_c = (v - omega * half_nom) / r_nom
        wr_c = (v + omega * half_nom) / r_nom
        H["u"][k] = u
        C["v"][k], C["omega"][k], C["wheel_left"][k], C["wheel_right"][k] = v, omega, wl_c, wr_c
        C["a_t"][k], C["a_x"][k], C["a_y"][k] = a_t, a_x, a_y
        F["near_singular"][k] = sing
        cmd_l[k], cmd_r[k] = wl_c, wr_c

        # 5. actuators and plant over [t_k, t_(k+1)]
        if k - delay_act >= 0:
            tl, tr = cmd_l[k - delay_act], cmd_r[k - delay_act]
        else:
            tl, tr = wheel0, wheel0
        act = np.zeros(R, bool)
        if limit_accel:
            step_max = wa_max * dt
            nl = wl_app + np.clip(tl - wl_app, -step_max, step_max)
            nr = wr_app + np.clip(tr - wr_app, -step_max, step_max)
            act |= (nl != tl) | (nr != tr)
            tl, tr = nl, nr
        if limit_speed:
            nl, nr = np.clip(tl, -w_max, w_max), np.clip(tr, -w_max, w_max)
            act |= (nl != tl) | (nr != tr)
            tl, tr = nl, nr
        wl_app, wr_app = tl, tr
        C["wheel_left_applied"][k], C["wheel_right_applied"][k] = wl_app, wr_app
        F["actuator_saturated"][k] = act
        F["saturated"][k] = sat | act
        u = np.clip(u + u_dot * dt, lo, hi)
        if k == n:
            break
        vg = 0.5 * r_true * (wl_app + wr_app) * slip_keep
        wg = r_true * (wr_app - wl_app) / d_true * slip_keep
        # Sideways drift grows with the centripetal acceleration and points out of the turn.
        v_side = -lat_gain * vg * wg
        if dist_noise is not None:
            ax_d = acc_dx + acc_std * dist_noise[k, :, 0]
            ay_d = acc_dy + acc_std * dist_noise[k, :, 1]
        else:
            ax_d, ay_d = acc_dx, acc_dy
        drift_x = drift_x * decay + ax_d * tau_d * (1.0 - decay)
        drift_y = drift_y * decay + ay_d * tau_d * (1.0 - decay)
        for _ in range(subst):
            # omega is constant over the step, so the RK4 stages differ only in the heading
            th2 = th + 0.5 * h * wg
            th4 = th + h * wg
            c1, s1 = np.cos(th), np.sin(th)
            c2, s2 = np.cos(th2), np.sin(th2)
            c4, s4 = np.cos(th4), np.sin(th4)
            cm = (c1 + 4.0 * c2 + c4) / 6.0
            sm = (s1 + 4.0 * s2 + s4) / 6.0
            x = x + h * (vg * cm - v_side * sm + drift_x)
            y = y + h * (vg * sm + v_side * cm + drift_y)
            th = th4
        phi_l = phi_l + wl_app * dt
        phi_r = phi_r + wr_app * dt
        H["vg"][k + 1] = vg
        H["wg"][k + 1] = wg

    truth = {k: H[k] for k in ("x", "y", "theta", "u")}
    commands = dict(C)
    commands.update(F)
    info = {"mode": "sensors", "backend": "python", "inner_rate_hz": inner, "outer_rate_hz": outer,
            "between": loops.between, "substeps": subst,
            "heading_estimator": "truth" if truth_heading else est.heading,
            "position_estimator": "truth" if truth_position else est.position,
            "velocity": est.velocity, "ideal_sensors": ideal,
            "integrator": "RK4 (fixed step), wheel speeds held over each inner step"}
    result = BatchResult(t=t, seeds=seeds, truth=truth, estimate=E, commands=commands, reference=ref,
                         metrics=[], info=info)
    result.info["fixes_rejected"] = fixes_rejected.tolist()
    result.measurements = {name: np.array(values) for name, values in rec.items()}
    if metrics:
        result.metrics = _batch_metrics(scenario, result, sens, fixes_rejected)
    return result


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
    """A :class:`~flatrack.simulation.simulate.SimulationResult` with the estimator's view added.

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
    backend : {"python"}
        Sensor-based runs have only the Python implementation.
    seed : int, optional
        Overrides ``[sensors] seed``.
    """
    if backend != "python":
        raise FlatrackError(f"{scenario.name}: sensor-based scenarios run on the python backend only "
                            f"(got backend {backend!r})")
    if options:
        raise FlatrackError(f"unknown simulation option(s): {', '.join(sorted(options))}")
    sc = SensingConfig.from_extras(scenario.extras)
    seeds = [sc.sensors.seed if seed is None else int(seed)]
    batch = simulate_batch(scenario, seeds, config=sc)
    take = {k: v[:, 0] for k, v in batch.truth.items()}
    state = np.column_stack([take["x"], take["y"], take["theta"], take["u"]])
    cmds = {k: v[:, 0] for k, v in batch.commands.items()}
    commands = {k: cmds[k] for k in ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y",
                                     "saturated", "near_singular")}
    estimates = {"x_hat": batch.estimate["x"][:, 0], "y_hat": batch.estimate["y"][:, 0],
                 "theta_hat": batch.estimate["theta"][:, 0], "speed_hat": batch.estimate["speed"][:, 0],
                 "fix_age": batch.estimate["fix_age"][:, 0],
                 "actuator_saturated": cmds["actuator_saturated"].astype(float),
                 "wheel_left_applied": cmds["wheel_left_applied"], "wheel_right_applied": cmds["wheel_right_applied"]}
    info = dict(batch.info)
    info["seed"] = int(seeds[0])
    info["fixes_rejected"] = int(batch.info["fixes_rejected"][0])
    info["closed_form_applies"] = False
    info["notes"] = ["closed form shown for reference only: sensors, sampling and disturbances perturb the loop"]
    from flatrack.core.closed_form import closed_form_error, initial_error  # noqa: PLC0415

    lo, hi = scenario.controller.u_bounds
    ini = scenario.initial
    e0, de0 = initial_error((ini.x, ini.y), ini.theta, min(max(ini.u, lo), hi), batch.reference[0])
    closed = closed_form_error(scenario.controller.gains, e0, de0, batch.t - batch.t[0])
    return SensingResult(t=batch.t, state=state, reference=batch.reference, error=state[:, :2] - batch.reference[:, 0, :],
                         commands=commands, closed_form=closed, metrics=batch.metrics[0], scenario=scenario,
                         info=info, estimates=estimates)
