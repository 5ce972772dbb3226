"""Scenario sections for sensor-based operation.

The top-level tables ``[sensors]``, ``[estimator]``, ``[loops]`` and
``[disturbances]``, read into a
:class:`~flatrack.simulation.sensing.config.SensingConfig` by
:func:`parse_sensing`; a scenario with any of them runs the sensor-in-the-loop
simulator. The schema is documented in ``docs/sensors.md``; every key's default and
range is its declaration in :mod:`flatrack.core.parameters`.
"""

from __future__ import annotations

import math
from dataclasses import replace

from flatrack.core.parameters import param, read_table
from flatrack.io.tables import Section, is_finite_number
from flatrack.simulation.sensing.config import (AccelSpec, DisturbanceSpec, EncoderSpec, EstimatorSpec, Faults,
                                                GyroSpec, LoopSpec, LpsSpec, MagSpec, SensingConfig, SensorSuite,
                                                soft_iron_problem)

__all__ = ["parse_sensors", "parse_estimator", "parse_loops", "parse_disturbances", "parse_sensing", "SECTIONS"]

SECTIONS = ("sensors", "estimator", "loops", "disturbances")


def _outages(sec: Section) -> tuple:
    raw = sec.raw("outages", param("sensors.*.outages").default)
    if raw == ():
        return raw
    if not isinstance(raw, list):
        raise sec.error("outages", "must be a list of [start, end] pairs in s")
    outages = []
    for i, item in enumerate(raw):
        ok = (isinstance(item, list) and len(item) == 2 and
              all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in item))
        if not ok or not item[1] > item[0]:
            raise sec.error(f"outages[{i}]", f"must be [start, end] with start < end in s, got {item!r}")
        outages.append((float(item[0]), float(item[1])))
    return tuple(outages)


def _faults(sec: Section) -> Faults:
    return Faults(**read_table(sec, "sensors.*", outages=_outages(sec)))


def _soft_iron(sec: Section) -> tuple:
    identity = param("sensors.mag.soft_iron").default
    raw = sec.raw("soft_iron", identity)
    if raw is identity:
        return identity
    if not (isinstance(raw, list) and len(raw) == 2 and all(
            isinstance(row, list) and len(row) == 2 and all(is_finite_number(c, None) for c in row)
            for row in raw)):
        raise sec.error("soft_iron", "must be a 2x2 matrix [[a, b], [c, d]] of finite numbers")
    soft = tuple(tuple(float(c) for c in row) for row in raw)
    problem = soft_iron_problem(soft)
    if problem is not None:
        raise sec.error("soft_iron", problem)
    return soft


def _sensor(sec: Section, name: str, spec, readers: dict | None = None):
    """One sensor table ``[sensors] name``: its declared keys (``readers``: those read by hand) and its faults."""
    s = sec.table(name, {})
    given = {key: read(s) for key, read in (readers or {}).items()}
    value = spec(**read_table(s, f"sensors.{name}", **given), faults=_faults(s))
    s.finish()
    return value


def parse_sensors(sec: Section) -> SensorSuite:
    """``[sensors]``: ``seed`` and the tables ``lps``, ``gyro``, ``accel``, ``mag``, ``encoders``."""
    seed = param("sensors.seed").read(sec)
    lps = _sensor(sec, "lps", LpsSpec)
    gyro = _sensor(sec, "gyro", GyroSpec)
    accel = _sensor(sec, "accel", AccelSpec)
    mag = _sensor(sec, "mag", MagSpec, {"soft_iron": _soft_iron})
    enc = _sensor(sec, "encoders", EncoderSpec)
    sec.finish()
    return SensorSuite(ideal=False, seed=seed, lps=lps, gyro=gyro, accel=accel, mag=mag, encoders=enc)


def parse_estimator(sec: Section) -> EstimatorSpec:
    """``[estimator]``; the derivative-term velocity is ``[controller] velocity``."""
    spec = EstimatorSpec(**read_table(sec, "estimator"))
    sec.finish()
    return spec


def parse_loops(sec: Section) -> LoopSpec:
    """``[loops]``: ``inner_rate_hz``, ``outer_rate_hz``, ``between``, ``substeps``."""
    spec = LoopSpec(**read_table(sec, "loops"))
    sec.finish()
    return spec


def parse_disturbances(sec: Section) -> DisturbanceSpec:
    """``[disturbances]``: model mismatch, slip, disturbance acceleration, actuator limits and delay."""
    spec = DisturbanceSpec(**read_table(sec, "disturbances"))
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
