"""Configuration of sensor-based operation: sensors, estimator, loops, disturbances.

These immutable values are what the scenario sections ``[sensors]``,
``[estimator]``, ``[loops]`` and ``[disturbances]`` parse into (see
:mod:`flatrack.io.sensing_sections` and ``docs/sensors.md``). All quantities are
SI: m, s, rad, rad/s; positions and headings in the world frame, heading
counter-clockwise from the x axis. The field defaults (and the ranges the
parsers accept) are the declarations of :mod:`flatrack.core.parameters`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flatrack.core.numbers import MAX_MAGNITUDE
from flatrack.core.parameters import check_value, default, param, table
from flatrack.errors import ScenarioError
from flatrack.simulation.sensing.calibration import CalibrationSpec

__all__ = ["Faults", "LpsSpec", "GyroSpec", "AccelSpec", "MagSpec", "EncoderSpec", "SensorSuite",
           "EstimatorSpec", "LoopSpec", "DisturbanceSpec", "SensingConfig", "HEADING_FILTERS",
           "POSITION_ESTIMATORS", "BETWEEN_MODES", "SOFT_IRON_MAX_CONDITION", "soft_iron_problem"]

HEADING_FILTERS = param("estimator.heading").choices
POSITION_ESTIMATORS = param("estimator.position").choices
BETWEEN_MODES = param("loops.between").choices

#: Largest condition number (largest over smallest singular value) of a soft-iron matrix: one
#: body axis reading a million times the other is no magnetometer (the C core's
#: ``FTK_SOFT_IRON_MAX_CONDITION``).
SOFT_IRON_MAX_CONDITION = 1e6


def soft_iron_problem(matrix) -> str | None:
    """What is wrong with a soft-iron matrix ``[[a, b], [c, d]]``, or None.

    Entries finite and within :data:`~flatrack.core.numbers.MAX_MAGNITUDE` (so that the sums
    below cannot overflow), and invertible with a condition number ``k`` of at most
    :data:`SOFT_IRON_MAX_CONDITION`: for a 2x2 matrix ``(a^2 + b^2 + c^2 + d^2) / |det| = k + 1/k``,
    so the test needs no square root and reads the same in C (``ftk_sensing.c``).
    """
    try:
        (a, b), (c, d) = ((float(x) for x in row) for row in matrix)
    except (TypeError, ValueError):
        return "must be a 2x2 matrix [[a, b], [c, d]] of finite numbers"
    if not all(abs(x) <= MAX_MAGNITUDE for x in (a, b, c, d)):
        return f"must be a 2x2 matrix of finite numbers at most {MAX_MAGNITUDE:g} in magnitude"
    det = abs(a * d - b * c)
    k = SOFT_IRON_MAX_CONDITION
    if not (det > 0 and a * a + b * b + c * c + d * d <= (k + 1.0 / k) * det):
        return f"must be invertible, with a condition number of at most {k:g}"
    return None


def _check_fields(spec, name: str) -> None:
    """Every number of ``spec`` declared in table ``name`` under the rule of a scenario file's numbers.

    For specs built in Python (the parsers read the same declarations): the range of
    :mod:`flatrack.core.parameters` and the policy caps, :func:`~flatrack.core.parameters.check_value`.
    """
    for key, p in table(name).items():
        value = getattr(spec, key, None)
        if p.kind not in ("number", "integer", "vector") or value is None or value is p.default:
            continue
        for item in (value if p.kind == "vector" else (value,)):
            check_value(p.name, np.asarray(item) if isinstance(item, (list, tuple)) else item)


@dataclass(frozen=True)
class Faults:
    """Faults of one sensor (applied to each sample it produces).

    Attributes
    ----------
    dropout_prob : float
        Probability that a sample is missing (independent per sample).
    outages : tuple of (float, float)
        Time intervals ``[start, end)`` in s during which the sensor delivers nothing.
    outlier_prob : float
        Probability that a sample carries an outlier.
    outlier_std : float
        Standard deviation of the outlier added to each channel, in the sensor's unit.
    stuck_from_s : float or None
        From this time (s) on the sensor repeats its last output (a stuck sensor
        reports valid-looking but frozen data).
    """

    dropout_prob: float = default("sensors.*.dropout_prob")
    outages: tuple[tuple[float, float], ...] = default("sensors.*.outages")
    outlier_prob: float = default("sensors.*.outlier_prob")
    outlier_std: float = default("sensors.*.outlier_std")
    stuck_from_s: float | None = default("sensors.*.stuck_from_s")

    def __post_init__(self):
        _check_fields(self, "sensors.*")


@dataclass(frozen=True)
class LpsSpec:
    """Local positioning system: position of the robot centre, world frame.

    Attributes
    ----------
    rate_hz : float
        Fix rate, Hz.
    noise_std : float
        White noise standard deviation per axis, m.
    latency_s : float
        Age of a fix when it arrives, s (rounded to the inner-loop step).
    bias : (float, float)
        Constant offset of every fix (e.g. a surveying error of the anchors), m.
    faults : Faults
        ``outlier_std`` in m.
    """

    enabled: bool = default("sensors.lps.enabled")
    rate_hz: float = default("sensors.lps.rate_hz")
    noise_std: float = default("sensors.lps.noise_std")
    latency_s: float = default("sensors.lps.latency_s")
    bias: tuple[float, float] = default("sensors.lps.bias")
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self):
        _check_fields(self, "sensors.lps")


@dataclass(frozen=True)
class GyroSpec:
    """MEMS rate gyroscope about the vertical axis.

    Each sample is the mean turn rate over the last inner-loop step plus a
    bias and white noise. The bias starts at ``bias + N(0, bias_std^2)`` and
    follows a random walk of ``bias_walk`` rad/s per square-root second.

    Attributes
    ----------
    rate_hz : float
        Sample rate, Hz (at most the inner-loop rate).
    noise_std : float
        White noise standard deviation per sample, rad/s.
    bias : float
        Deterministic initial bias, rad/s.
    bias_std : float
        Standard deviation of the random initial bias, rad/s.
    bias_walk : float
        Bias random-walk intensity, rad/s/sqrt(s).
    latency_s : float
        Sample age, s.
    faults : Faults
        ``outlier_std`` in rad/s.
    """

    rate_hz: float = default("sensors.gyro.rate_hz")
    noise_std: float = default("sensors.gyro.noise_std")
    bias: float = default("sensors.gyro.bias")
    bias_std: float = default("sensors.gyro.bias_std")
    bias_walk: float = default("sensors.gyro.bias_walk")
    latency_s: float = default("sensors.gyro.latency_s")
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self):
        _check_fields(self, "sensors.gyro")


@dataclass(frozen=True)
class AccelSpec:
    """Accelerometer, body frame: longitudinal and lateral specific force, m/s^2.

    Longitudinal: rate of the ground speed; lateral: centripetal ``v omega``.
    Each channel carries white noise and a constant random bias.
    """

    rate_hz: float = default("sensors.accel.rate_hz")
    noise_std: float = default("sensors.accel.noise_std")
    bias_std: float = default("sensors.accel.bias_std")
    latency_s: float = default("sensors.accel.latency_s")
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self):
        _check_fields(self, "sensors.accel")


@dataclass(frozen=True)
class MagSpec:
    """Magnetometer in the horizontal plane; the field points along world +x with unit norm.

    The body-frame reading is ``soft_iron @ R(-theta) @ (1, 0) + hard_iron + noise``;
    the heading is ``atan2(-m_y, m_x)``. Hard- and soft-iron terms are unknown
    to the estimator (they are a disturbance of the heading measurement).

    Attributes
    ----------
    noise_std : float
        White noise per channel, in units of the field norm (~ rad of heading).
    hard_iron : (float, float)
        Constant body-frame offset, field units.
    soft_iron : ((float, float), (float, float))
        Body-frame distortion matrix (identity = none).
    """

    enabled: bool = default("sensors.mag.enabled")
    rate_hz: float = default("sensors.mag.rate_hz")
    noise_std: float = default("sensors.mag.noise_std")
    hard_iron: tuple[float, float] = default("sensors.mag.hard_iron")
    soft_iron: tuple[tuple[float, float], tuple[float, float]] = default("sensors.mag.soft_iron")
    latency_s: float = default("sensors.mag.latency_s")
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self):
        _check_fields(self, "sensors.mag")
        problem = soft_iron_problem(self.soft_iron)
        if problem is not None:
            raise ScenarioError("<python>", "sensors.mag.soft_iron", problem)


@dataclass(frozen=True)
class EncoderSpec:
    """Incremental wheel encoders; the count is the wheel angle quantised to ticks.

    Wheel speed = tick increment over the last sample interval x 2 pi / ticks_per_rev.
    Encoders see wheel rotation, not ground motion: slip and a wrong wheel
    radius go unnoticed by odometry.
    """

    rate_hz: float = default("sensors.encoders.rate_hz")
    ticks_per_rev: int = default("sensors.encoders.ticks_per_rev")
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self):
        _check_fields(self, "sensors.encoders")


@dataclass(frozen=True)
class SensorSuite:
    """All sensors. ``ideal = True`` (no ``[sensors]`` section): measurements equal the truth."""

    ideal: bool = False
    seed: int = default("sensors.seed")
    lps: LpsSpec = field(default_factory=LpsSpec)
    gyro: GyroSpec = field(default_factory=GyroSpec)
    accel: AccelSpec = field(default_factory=AccelSpec)
    mag: MagSpec = field(default_factory=MagSpec)
    encoders: EncoderSpec = field(default_factory=EncoderSpec)


@dataclass(frozen=True)
class EstimatorSpec:
    """State estimation.

    Attributes
    ----------
    heading : {"ekf", "complementary", "truth"}
        Heading fusion: a two-state EKF (heading, gyro bias) fusing the gyro,
        the magnetometer heading and the course over ground from consecutive
        fixes; a complementary filter (gyro integration corrected towards the
        same measurements with time constants); or the true heading.
    position : {"odometry", "imu", "hold", "truth"}
        Prediction between fixes: dead reckoning with the encoder speed and
        the estimated heading; accelerometer-integrated speed; none (the last
        fix is held: gain 1 and no gate); or the true position.
    position_gain : float
        Fraction of the fix innovation applied on each fix, (0, 1].
    speed_gain : float
        ``imu`` only: gain correcting the speed from the along-track innovation.
    gate_m : float
        Fixes farther than this from the prediction are rejected (outliers), m.
    heading_gate_sigma : float
        EKF: heading measurements with ``|innovation| > gate * sigma`` are rejected.
    complementary_tau_s : float
        Complementary filter: time constant of the magnetometer/course correction, s.
    bias_tau_s : float
        Complementary filter: time constant of the gyro-bias estimate, s.
    use_magnetometer, use_course : bool
        Which absolute heading measurements the filter uses.
    course_min_speed : float
        Course from fixes is used only above this speed, m/s.
    initial_heading_std : float
        Prior standard deviation of the heading (EKF), rad; the estimator starts
        at the scenario's initial state.
    velocity : {"state", "estimated"}
        Velocity in the PD derivative term: controller state ``u`` along the
        estimated heading, or the estimator's speed along the estimated heading.
    """

    heading: str = default("estimator.heading")
    position: str = default("estimator.position")
    position_gain: float = default("estimator.position_gain")
    speed_gain: float = default("estimator.speed_gain")
    gate_m: float = default("estimator.gate_m")
    heading_gate_sigma: float = default("estimator.heading_gate_sigma")
    complementary_tau_s: float = default("estimator.complementary_tau_s")
    bias_tau_s: float = default("estimator.bias_tau_s")
    use_magnetometer: bool = default("estimator.use_magnetometer")
    use_course: bool = default("estimator.use_course")
    course_min_speed: float = default("estimator.course_min_speed")
    initial_heading_std: float = default("estimator.initial_heading_std")
    velocity: str = default("controller.velocity")

    def __post_init__(self):
        _check_fields(self, "estimator")


@dataclass(frozen=True)
class LoopSpec:
    """Multi-rate loop timing.

    Attributes
    ----------
    inner_rate_hz : float or None
        Inner (linearising) loop and estimator rate, Hz; ``None`` = gyro rate.
        All sensors are sampled on this grid.
    outer_rate_hz : float or None
        Outer (PD/PID) loop rate, Hz; ``None`` = positioning rate.
    between : {"hold", "predict"}
        Between outer updates the outer-loop acceleration is held (``hold``) or
        re-evaluated at the inner rate from the estimator's predicted position
        (``predict``).
    substeps : int
        RK4 plant steps per inner step.
    """

    inner_rate_hz: float | None = default("loops.inner_rate_hz")
    outer_rate_hz: float | None = default("loops.outer_rate_hz")
    between: str = default("loops.between")
    substeps: int = default("loops.substeps")

    def __post_init__(self):
        _check_fields(self, "loops")


@dataclass(frozen=True)
class DisturbanceSpec:
    """The true plant where it differs from the controller's model.

    Numeric fields may also be numpy arrays of shape (R,) in batch simulations
    (one value per robot).

    Attributes
    ----------
    wheel_radius_scale, track_width_scale : float
        True wheel radius / track width over the controller's nominal value.
    longitudinal_slip : float
        Fraction of the wheel rim speed lost at the ground, [0, 0.9].
    lateral_slip_s : float
        Sideways speed = ``lateral_slip_s * v * omega`` (m/s; proportional to the
        centripetal acceleration; positive drifts outward of the turn), s.
    accel : (float, float)
        Constant disturbance acceleration, world frame, m/s^2.
    accel_std : float
        White disturbance acceleration per axis, m/s^2.
    accel_time_constant_s : float
        The disturbance acts on a drift velocity that decays with this time
        constant (the wheels' grip), s.
    wheel_speed_max : float
        Actuator wheel-speed limit, rad/s (inf: none).
    wheel_accel_max : float
        Actuator wheel-acceleration limit, rad/s^2 (inf: none).
    actuator_delay_s : float
        Delay between command and wheel response, s (rounded to the inner step).
    """

    wheel_radius_scale: float = default("disturbances.wheel_radius_scale")
    track_width_scale: float = default("disturbances.track_width_scale")
    longitudinal_slip: float = default("disturbances.longitudinal_slip")
    lateral_slip_s: float = default("disturbances.lateral_slip_s")
    accel: tuple[float, float] = default("disturbances.accel")
    accel_std: float = default("disturbances.accel_std")
    accel_time_constant_s: float = default("disturbances.accel_time_constant_s")
    wheel_speed_max: float = default("disturbances.wheel_speed_max")
    wheel_accel_max: float = default("disturbances.wheel_accel_max")
    actuator_delay_s: float = default("disturbances.actuator_delay_s")

    def __post_init__(self):
        _check_fields(self, "disturbances")


@dataclass(frozen=True)
class SensingConfig:
    """Everything the sensor-in-the-loop simulator needs beyond the core scenario.

    ``calibration``: the online wheel-radius and track-width calibration
    (:mod:`flatrack.simulation.sensing.calibration`), or None.
    """

    sensors: SensorSuite = field(default_factory=lambda: SensorSuite(ideal=True))
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    loops: LoopSpec = field(default_factory=LoopSpec)
    disturbances: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    calibration: CalibrationSpec | None = None
