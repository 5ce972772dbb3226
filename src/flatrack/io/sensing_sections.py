"""Scenario sections for sensor-based operation.

The top-level tables ``[sensors]``, ``[estimator]``, ``[loops]`` and
``[disturbances]``, read into a
:class:`~flatrack.simulation.sensing.config.SensingConfig` by
:func:`parse_sensing`; a scenario with any of them runs the sensor-in-the-loop
simulator. The schema is documented in ``docs/sensors.md``.
"""

from __future__ import annotations

import math
from dataclasses import replace

from flatrack.io.tables import Section
from flatrack.simulation.sensing.config import (BETWEEN_MODES, HEADING_FILTERS, POSITION_ESTIMATORS, AccelSpec,
                                                DisturbanceSpec, EncoderSpec, EstimatorSpec, Faults, GyroSpec,
                                                LoopSpec, LpsSpec, MagSpec, SensingConfig, SensorSuite)

__all__ = ["parse_sensors", "parse_estimator", "parse_loops", "parse_disturbances", "parse_sensing", "SECTIONS"]

SECTIONS = ("sensors", "estimator", "loops", "disturbances")


def _faults(sec: Section) -> Faults:
    outages = []
    raw = sec.raw("outages", [])
    if not isinstance(raw, list):
        raise sec.error("outages", "must be a list of [start, end] pairs in s")
    for i, item in enumerate(raw):
        ok = (isinstance(item, list) and len(item) == 2 and
              all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in item))
        if not ok or not item[1] > item[0]:
            raise sec.error(f"outages[{i}]", f"must be [start, end] with start < end in s, got {item!r}")
        outages.append((float(item[0]), float(item[1])))
    return Faults(dropout_prob=sec.number("dropout_prob", 0.0, lo=0.0, hi=1.0),
                  outages=tuple(outages),
                  outlier_prob=sec.number("outlier_prob", 0.0, lo=0.0, hi=1.0),
                  outlier_std=sec.number("outlier_std", 0.0, lo=0.0),
                  stuck_from_s=sec.number("stuck_from_s", None, lo=0.0))


def _rate(sec: Section, default: float) -> float:
    return sec.number("rate_hz", default, positive=True, hi=1e5)


def parse_sensors(sec: Section) -> SensorSuite:
    """``[sensors]``: ``seed`` and the tables ``lps``, ``gyro``, ``accel``, ``mag``, ``encoders``."""
    seed = sec.number("seed", 0, lo=0, hi=2 ** 63 - 1, integer=True)

    s = sec.table("lps", {})
    lps = LpsSpec(enabled=s.boolean("enabled", True), rate_hz=_rate(s, 10.0),
                  noise_std=s.number("noise_std", 0.02, lo=0.0), latency_s=s.number("latency_s", 0.05, lo=0.0, hi=10.0),
                  bias=tuple(s.numbers("bias", [0.0, 0.0], length=2)), faults=_faults(s))
    s.finish()

    s = sec.table("gyro", {})
    gyro = GyroSpec(rate_hz=_rate(s, 200.0), noise_std=s.number("noise_std", 0.005, lo=0.0),
                    bias=s.number("bias", 0.0), bias_std=s.number("bias_std", 0.005, lo=0.0),
                    bias_walk=s.number("bias_walk", 1e-4, lo=0.0), latency_s=s.number("latency_s", 0.0, lo=0.0, hi=10.0),
                    faults=_faults(s))
    s.finish()

    s = sec.table("accel", {})
    accel = AccelSpec(rate_hz=_rate(s, 200.0), noise_std=s.number("noise_std", 0.05, lo=0.0),
                      bias_std=s.number("bias_std", 0.02, lo=0.0), latency_s=s.number("latency_s", 0.0, lo=0.0, hi=10.0),
                      faults=_faults(s))
    s.finish()

    s = sec.table("mag", {})
    hard = tuple(s.numbers("hard_iron", [0.0, 0.0], length=2))
    soft_raw = s.raw("soft_iron", [[1.0, 0.0], [0.0, 1.0]])
    if not (isinstance(soft_raw, list) and len(soft_raw) == 2 and all(
            isinstance(row, list) and len(row) == 2 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in row)
            for row in soft_raw)):
        raise s.error("soft_iron", "must be a 2x2 matrix [[a, b], [c, d]] of finite numbers")
    soft = tuple(tuple(float(c) for c in row) for row in soft_raw)
    if abs(soft[0][0] * soft[1][1] - soft[0][1] * soft[1][0]) < 1e-6:
        raise s.error("soft_iron", "must be invertible")
    mag = MagSpec(enabled=s.boolean("enabled", True), rate_hz=_rate(s, 50.0),
                  noise_std=s.number("noise_std", 0.02, lo=0.0), hard_iron=hard, soft_iron=soft,
                  latency_s=s.number("latency_s", 0.0, lo=0.0, hi=10.0), faults=_faults(s))
    s.finish()

    s = sec.table("encoders", {})
    enc = EncoderSpec(rate_hz=_rate(s, 200.0),
                      ticks_per_rev=s.number("ticks_per_rev", 1024, lo=1, hi=1e9, integer=True),
                      faults=_faults(s))
    s.finish()
    sec.finish()
    return SensorSuite(ideal=False, seed=seed, lps=lps, gyro=gyro, accel=accel, mag=mag, encoders=enc)


def parse_estimator(sec: Section) -> EstimatorSpec:
    """``[estimator]``; the derivative-term velocity is ``[controller] velocity``."""
    spec = EstimatorSpec(
        heading=sec.string("heading", "ekf", choices=HEADING_FILTERS),
        position=sec.string("position", "odometry", choices=POSITION_ESTIMATORS),
        position_gain=sec.number("position_gain", 0.5, positive=True, hi=1.0),
        speed_gain=sec.number("speed_gain", 0.1, lo=0.0, hi=1.0),
        gate_m=sec.number("gate_m", 1.0, positive=True, allow_inf=True),
        heading_gate_sigma=sec.number("heading_gate_sigma", 5.0, positive=True, allow_inf=True),
        complementary_tau_s=sec.number("complementary_tau_s", 1.0, positive=True),
        bias_tau_s=sec.number("bias_tau_s", 20.0, positive=True),
        use_magnetometer=sec.boolean("use_magnetometer", True),
        use_course=sec.boolean("use_course", True),
        course_min_speed=sec.number("course_min_speed", 0.2, lo=0.0),
        initial_heading_std=sec.number("initial_heading_std", 0.05, positive=True),
    )
    sec.finish()
    return spec


def parse_loops(sec: Section) -> LoopSpec:
    """``[loops]``: ``inner_rate_hz``, ``outer_rate_hz``, ``between``, ``substeps``."""
    spec = LoopSpec(inner_rate_hz=sec.number("inner_rate_hz", None, positive=True, hi=1e5),
                    outer_rate_hz=sec.number("outer_rate_hz", None, positive=True, hi=1e5),
                    between=sec.string("between", "hold", choices=BETWEEN_MODES),
                    substeps=sec.number("substeps", 2, lo=1, hi=100, integer=True))
    sec.finish()
    return spec


def parse_disturbances(sec: Section) -> DisturbanceSpec:
    """``[disturbances]``: model mismatch, slip, disturbance acceleration, actuator limits and delay."""
    spec = DisturbanceSpec(
        wheel_radius_scale=sec.number("wheel_radius_scale", 1.0, lo=0.5, hi=2.0),
        track_width_scale=sec.number("track_width_scale", 1.0, lo=0.5, hi=2.0),
        longitudinal_slip=sec.number("longitudinal_slip", 0.0, lo=0.0, hi=0.9),
        lateral_slip_s=sec.number("lateral_slip_s", 0.0, lo=-10.0, hi=10.0),
        accel=tuple(sec.numbers("accel", [0.0, 0.0], length=2)),
        accel_std=sec.number("accel_std", 0.0, lo=0.0),
        accel_time_constant_s=sec.number("accel_time_constant_s", 1.0, positive=True),
        wheel_speed_max=sec.number("wheel_speed_max", math.inf, positive=True, allow_inf=True),
        wheel_accel_max=sec.number("wheel_accel_max", math.inf, positive=True, allow_inf=True),
        actuator_delay_s=sec.number("actuator_delay_s", 0.0, lo=0.0, hi=10.0),
    )
    sec.finish()
    return spec


def parse_sensing(top: Section, velocity: str | None) -> SensingConfig | None:
    """The sensing configuration of a scenario table, or None when it has none of :data:`SECTIONS`.

    Without ``[sensors]`` the sensors are ideal and the estimator defaults to
    the truth (unless ``[estimator]`` says otherwise); ``velocity`` is the
    ``[controller] velocity`` key (``"state"`` or ``"estimated"``), if given.
    """
    parsers = {"sensors": parse_sensors, "estimator": parse_estimator, "loops": parse_loops,
               "disturbances": parse_disturbances}
    given = {name: parsers[name](top.table(name)) for name in SECTIONS if top.has(name)}
    if not given:
        return None
    sensors = given.get("sensors", SensorSuite(ideal=True))
    if "estimator" in given:
        estimator = given["estimator"]
    elif sensors.ideal:
        estimator = EstimatorSpec(heading="truth", position="truth")
    else:
        estimator = EstimatorSpec()
    if velocity is not None:
        estimator = replace(estimator, velocity=velocity)
    return SensingConfig(sensors=sensors, estimator=estimator, loops=given.get("loops", LoopSpec()),
                         disturbances=given.get("disturbances", DisturbanceSpec()))
