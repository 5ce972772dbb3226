"""The user-settable parameters of a scenario, each declared once.

Every parameter is one :class:`Param`: its TOML table and key, unit, default,
accepted range and a one-line meaning. The rest of the package is derived from
these declarations:

- the dataclasses that hold the values take their field defaults from here
  (:func:`default`): the sensing specs, ``SimulationSettings``, ``MetricSettings``,
  ``InitialState``, ``Limits``, ``ControllerConfig`` (``direction``, ``eps``,
  ``wheel_speed_feedback``), ``ObserverConfig``, ``MPCConfig``, ``CalibrationSpec`` and
  ``tracking_metrics``;
- the scenario parsers (:mod:`flatrack.io.scenario`,
  :mod:`flatrack.io.sensing_sections`, :mod:`flatrack.io.plant_section`,
  :mod:`flatrack.io.robust_sections`) read each value with :meth:`Param.read` or
  :func:`read_table`, which take default and range from the declaration;
- the parameter tables of ``docs/sensors.md`` and ``docs/scenarios.md`` are
  written by ``scripts/gen_parameter_docs.py`` from :func:`markdown_table`
  (a test fails when they differ);
- the C core's defaults (``ftk_config_default``, ``FTK_MAX_SUBSTEPS``) are
  checked against these declarations by ``tests/test_parameters.py``.

Units are SI (m, s, rad, m/s, rad/s, Hz); positions and headings in the world
frame, headings counter-clockwise from +x. A range is ``lo``/``hi`` with each
side open or closed; ``hi = inf`` closed means ``inf`` is accepted (no limit),
``None`` means unbounded on that side (beyond the policy caps of every scenario
number, ``docs/limits.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flatrack.core.limits import MAX_TUNE_DRAWS
from flatrack.core.numbers import number_problem
from flatrack.errors import ScenarioError

__all__ = ["Param", "PARAMETERS", "REQUIRED", "MAX_SUBSTEPS", "param", "default", "table", "read_table",
           "markdown_table", "TABLES", "check_value"]


class _Required:
    """Marker of a parameter without a default (the scenario must give it)."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a parameter that a scenario must give.
REQUIRED = _Required()

#: Kinds of value: a real number, a whole number, true/false, one of ``choices``,
#: a list of ``length`` numbers, a 2x2 matrix, a list of ``[start, end]`` intervals, a text.
KINDS = ("number", "integer", "boolean", "choice", "vector", "matrix", "intervals", "text")


@dataclass(frozen=True)
class Param:
    """One user-settable parameter.

    Attributes
    ----------
    table : str
        Dotted TOML table, e.g. ``"estimator"`` or ``"sensors.lps"``;
        ``"sensors.*"`` stands for each sensor table (the fault keys).
    key : str
        Key inside the table.
    default : object
        Value when the key is absent: a float, int, bool, str, tuple, None
        (meaning ``default_text``) or :data:`REQUIRED`.
    unit : str
        SI unit of the value, ``"-"`` for none.
    doc : str
        One-line meaning.
    kind : str
        One of :data:`KINDS`.
    lo, hi : float or None
        Range bounds (None: unbounded on that side); ``hi = inf`` with
        ``hi_open = False`` accepts ``inf`` (no limit).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    choices : tuple of str
        Accepted values of a ``choice``.
    length : int or None
        Number of entries of a ``vector``.
    default_text : str or None
        How the documentation states a default of None (e.g. "gyro rate").
    """

    table: str
    key: str
    default: Any
    unit: str
    doc: str
    kind: str = "number"
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None
    default_text: str | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "choice" and self.default not in self.choices + (None, REQUIRED):
            raise ValueError(f"{self.name}: default {self.default!r} is not one of {self.choices}")
        if self.default is None and self.default_text is None:
            raise ValueError(f"{self.name}: a default of None needs default_text")
        if isinstance(self.default, (int, float)) and not isinstance(self.default, bool) and \
                not self.contains(self.default):
            raise ValueError(f"{self.name}: default {self.default!r} is outside {self.range_text()}")

    @property
    def name(self) -> str:
        """Dotted name ``table.key``."""
        return f"{self.table}.{self.key}"

    @property
    def allows_inf(self) -> bool:
        """``inf`` is accepted (it means no limit)."""
        return self.hi == math.inf and not self.hi_open

    def contains(self, value: float) -> bool:
        """True if ``value`` is inside the declared range (the policy caps aside)."""
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            return False
        if self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi)):
            return False
        return not math.isinf(value) or self.allows_inf

    def range_text(self, number=lambda v: f"{v:g}") -> str:
        """The range in interval notation, e.g. ``(0, 1]`` (``number`` formats the bounds); ``""`` for other kinds."""
        if self.kind not in ("number", "integer"):
            return ""
        lo = "-inf" if self.lo is None else number(self.lo)
        hi = "inf" if self.hi is None else number(self.hi)
        left = "(" if self.lo is None or self.lo_open else "["
        right = ")" if self.hi is None or self.hi_open else "]"
        return f"{left}{lo}, {hi}{right}"

    def read(self, section) -> Any:
        """Read this parameter from a :class:`flatrack.io.tables.Section` of its table.

        The default and the range are this declaration's; errors name the dotted key
        and the bound that failed (:meth:`flatrack.io.tables.Section.number`). Kinds
        ``matrix`` and ``intervals`` have their own readers in the parsers.
        """
        # No default argument at all for a required key: the reader then reports "is required".
        given = () if self.default is REQUIRED else (self.default,)
        if self.kind == "boolean":
            return section.boolean(self.key, *given)
        if self.kind == "choice":
            return section.string(self.key, *given, choices=self.choices)
        if self.kind == "text":
            return section.string(self.key, *given)
        if self.kind == "vector":
            value = section.numbers(self.key, *given, length=self.length)
            return value if value is self.default else tuple(value)
        if self.kind not in ("number", "integer"):
            raise TypeError(f"{self.name}: a {self.kind} is read by its parser")
        positive = self.lo == 0 and self.lo_open
        value = section.number(self.key, *given, lo=None if positive else self.lo,
                               hi=self.hi if self.hi is not None and math.isfinite(self.hi) else None,
                               positive=positive, allow_inf=self.allows_inf, integer=self.kind == "integer")
        if value is not self.default and value is not None:
            if self.lo_open and not positive and not value > self.lo:
                raise section.error(self.key, f"must be > {self.lo:g}, got {value:g}")
            if self.hi_open and self.hi is not None and not value < self.hi:
                raise section.error(self.key, f"must be < {self.hi:g}, got {value:g}")
        return value


_INF = math.inf

#: Largest number of RK4 plant steps per controller sample or inner step: the C core's
#: FTK_MAX_SUBSTEPS (checked by tests/test_parameters.py), in both ``simulation`` and ``loops``.
MAX_SUBSTEPS = 1000


def _rate(table: str, default: float, doc: str) -> Param:
    return Param(table, "rate_hz", default, "Hz", doc, lo=0, lo_open=True, hi=1e5)


def _latency(table: str, default: float, doc: str) -> Param:
    return Param(table, "latency_s", default, "s", doc, lo=0, hi=10.0)


def _limit(table: str, key: str, unit: str, doc: str) -> Param:
    # inf: no limit. A [robot] preset brings its documented figures instead (core/robot.py).
    if table == "robot":
        doc += "; with `preset`, the preset's figure"
    return Param(table, key, _INF, unit, doc, lo=0, lo_open=True, hi=_INF)


_DECLARATIONS = (
    # ---- [robot]
    Param("robot", "wheel_radius", REQUIRED, "m", "r in eq. 39 (the robot's geometry is never assumed; or give "
          "`preset`)", lo=0, lo_open=True, hi=10.0),
    Param("robot", "track_width", REQUIRED, "m", "d, distance between the wheel contact points (eq. 37)",
          lo=0, lo_open=True, hi=100.0),
    _limit("robot", "v_max", "m/s", "limit on the speed state u"),
    _limit("robot", "omega_max", "rad/s", "limit on the turn rate"),
    _limit("robot", "a_max", "m/s^2", "limit on the tangential acceleration a_t"),
    _limit("robot", "wheel_speed_max", "rad/s", "limit on each wheel's angular speed ((v, omega) are scaled "
           "together, keeping the curvature)"),
    Param("robot.initial", "x", 0.0, "m", "initial position, x"),
    Param("robot.initial", "y", 0.0, "m", "initial position, y"),
    Param("robot.initial", "theta", 0.0, "rad", "initial heading (wrapped into [-pi, pi])"),
    Param("robot.initial", "u", 0.0, "m/s", "initial speed state u"),
    # ---- [controller]
    Param("controller", "direction", "forward", "-", "forward: u kept in [0, v_max], omega divides by max(u, eps); "
          "bidirectional (eq. 55): u in [-v_max, v_max], omega = 0 while abs(u) <= eps", kind="choice",
          choices=("forward", "bidirectional")),
    Param("controller", "eps", 1e-3, "m/s", "the singular-speed threshold", lo=0, lo_open=True, hi=10.0),
    _limit("controller", "integral_max", "m s", "clamp on each axis' error integral (PID)"),
    Param("controller", "velocity", "state", "-", "velocity in the derivative term: u (cos theta, sin theta), or "
          "the estimator's velocity (sensor-based scenarios)", kind="choice", choices=("state", "estimated")),
    Param("controller.observer", "bandwidth", REQUIRED, "rad/s", "omega_o: every pole of the estimation error at "
          "-omega_o", lo=0, lo_open=True, hi=1e4),
    Param("controller.observer", "order", 1, "-", "disturbance model: 1 constant (d' = 0), 2 ramp (d'' = 0)",
          kind="integer", lo=1, hi=2),
    Param("controller.mpc", "horizon", 20, "-", "number of prediction steps N", kind="integer", lo=1, hi=200),
    Param("controller.mpc", "dt", 0.05, "s", "prediction step h", lo=0, lo_open=True, hi=10.0),
    Param("controller.mpc", "deadline_s", 0.01, "s", "a solve taking longer (wall clock) is abandoned for the PD "
          "law", lo=0, lo_open=True, hi=10.0),
    Param("controller.mpc", "max_iter", 400, "-", "OSQP iteration limit", kind="integer", lo=1, hi=1e6),
    Param("controller.mpc", "tolerance", 1e-4, "-", "OSQP absolute and relative tolerance", lo=0, lo_open=True,
          hi=1.0),
    # ---- [simulation]
    Param("simulation", "duration", 20.0, "s", "horizon", lo=0, lo_open=True, hi=1e6),
    Param("simulation", "mode", "continuous", "-", "continuous: one ODE, DOP853 with `rtol`/`atol`, output at "
          "`output_rate_hz`; sampled: controller at `rate_hz`, zero-order hold of (v, omega), RK4 plant with "
          "`substeps` steps per sample", kind="choice", choices=("continuous", "sampled")),
    Param("simulation", "rate_hz", 1000.0, "Hz", "controller rate (sampled)", lo=0, lo_open=True, hi=1e6),
    Param("simulation", "substeps", 1, "-", "RK4 steps per sample (sampled)", kind="integer", lo=1,
          hi=MAX_SUBSTEPS),
    Param("simulation", "rtol", 1e-11, "-", "relative tolerance of the integrator (continuous)", lo=1e-14, hi=1e-2),
    Param("simulation", "atol", 1e-12, "m, rad, m/s", "absolute tolerance of the integrator (continuous)",
          lo=1e-16, hi=1e-2),
    Param("simulation", "output_rate_hz", 100.0, "Hz", "output grid (continuous)", lo=0, lo_open=True, hi=1e5),
    # ---- [metrics]
    Param("metrics", "settling_band", 0.01, "m", "settling time = first time after which abs(e) stays within the "
          "band", lo=0, lo_open=True),
    Param("metrics", "steady_state_window", None, "s", "length of the final window for the steady-state mean "
          "error", lo=0, lo_open=True, default_text="a quarter of the run"),
    # ---- [plant]
    Param("plant", "timestep", None, "s", "physics step (mujoco); the control period must be a whole number of "
          "them", lo=0, lo_open=True, hi=0.1, default_text="the model's"),
    Param("plant", "wheel_speed_feedback", 0.0, "-", "weight of the measured wheel speeds in the speed the "
          "controller's outer loop uses (any kind)", lo=0, hi=1.0),
    # Figures of the MJCF model (not keys of the file): checked when the model is loaded.
    Param("plant.model", "actuator_gear", 1.0, "-", "magnitude of each wheel actuator's `gear` in the MJCF (MuJoCo's "
          "default 1); the servo check divides by gear^2", lo=1e-4, hi=1e4),
    # ---- [sensors]
    Param("sensors", "seed", 0, "-", "seed of every random stream of the run", kind="integer", lo=0,
          hi=2 ** 63 - 1),
    Param("sensors.lps", "enabled", True, "-", "`false`: no fixes at all (dead reckoning only)", kind="boolean"),
    _rate("sensors.lps", 10.0, "fix rate"),
    Param("sensors.lps", "noise_std", 0.02, "m", "white noise per axis", lo=0),
    _latency("sensors.lps", 0.05, "age of a fix on arrival (rounded to the inner step)"),
    Param("sensors.lps", "bias", (0.0, 0.0), "m", "constant offset of every fix, world frame", kind="vector",
          length=2),
    _rate("sensors.gyro", 200.0, "sample rate (the inner loop's default rate)"),
    Param("sensors.gyro", "noise_std", 0.005, "rad/s", "white noise per sample", lo=0),
    Param("sensors.gyro", "bias", 0.0, "rad/s", "deterministic initial bias"),
    Param("sensors.gyro", "bias_std", 0.005, "rad/s", "random initial bias, N(0, std^2) per seed", lo=0),
    Param("sensors.gyro", "bias_walk", 1e-4, "rad/s/sqrt(s)", "bias random walk", lo=0),
    _latency("sensors.gyro", 0.0, "sample age"),
    _rate("sensors.accel", 200.0, "sample rate"),
    Param("sensors.accel", "noise_std", 0.05, "m/s^2", "white noise per channel (body-frame longitudinal: rate of "
          "the ground speed; lateral: `v omega`); used by `position = \"imu\"`", lo=0),
    Param("sensors.accel", "bias_std", 0.02, "m/s^2", "constant random bias per channel, N(0, std^2) per seed",
          lo=0),
    _latency("sensors.accel", 0.0, "sample age"),
    Param("sensors.mag", "enabled", True, "-", "magnetometer present", kind="boolean"),
    _rate("sensors.mag", 50.0, "sample rate"),
    Param("sensors.mag", "noise_std", 0.02, "field units", "per channel; the field has unit norm along world +x, "
          "so this is about the heading noise in rad", lo=0),
    Param("sensors.mag", "hard_iron", (0.0, 0.0), "field units", "body-frame offset (unknown to the estimator)",
          kind="vector", length=2),
    Param("sensors.mag", "soft_iron", ((1.0, 0.0), (0.0, 1.0)), "-", "body-frame 2x2 distortion, invertible "
          "(unknown to the estimator)", kind="matrix"),
    _latency("sensors.mag", 0.0, "sample age"),
    _rate("sensors.encoders", 200.0, "sample rate"),
    Param("sensors.encoders", "ticks_per_rev", 1024, "-", "the count is the wheel angle quantised to ticks "
          "(random phase per seed); speed = tick increment x 2 pi / ticks / interval", kind="integer", lo=1,
          hi=1e9),
    # ---- faults, in every sensor table
    Param("sensors.*", "dropout_prob", 0.0, "-", "probability that a sample is missing (independent per sample)",
          lo=0, hi=1.0),
    Param("sensors.*", "outages", (), "s", "list of `[start, end]` intervals without any sample",
          kind="intervals"),
    Param("sensors.*", "outlier_prob", 0.0, "-", "probability that a sample carries an outlier", lo=0, hi=1.0),
    Param("sensors.*", "outlier_std", 0.0, "sensor's unit", "outlier size per channel", lo=0),
    Param("sensors.*", "stuck_from_s", None, "s", "from this time on the sensor repeats its last output (looks "
          "valid)", lo=0, default_text="none"),
    # ---- [estimator]
    Param("estimator", "heading", "ekf", "-", "`\"ekf\"`: two-state EKF (heading, gyro bias) with gyro prediction, "
          "magnetometer and course updates; `\"complementary\"`: gyro integration pulled towards the same "
          "absolute headings with time constant `complementary_tau_s`, bias by an integral term (`bias_tau_s`); "
          "`\"truth\"`", kind="choice", choices=("ekf", "complementary", "truth")),
    Param("estimator", "position", "odometry", "-", "prediction between fixes: `\"odometry\"` (encoder speed along "
          "the estimated heading), `\"imu\"` (accelerometer-integrated speed, corrected by fixes with "
          "`speed_gain`), `\"hold\"` (the estimate is the last fix: gain 1, no gate), `\"truth\"`", kind="choice",
          choices=("odometry", "imu", "hold", "truth")),
    Param("estimator", "position_gain", 0.5, "-", "fraction of a fix innovation applied", lo=0, lo_open=True,
          hi=1.0),
    Param("estimator", "speed_gain", 0.1, "-", "`imu` only: speed correction from the along-track innovation",
          lo=0, hi=1.0),
    Param("estimator", "gate_m", 1.0, "m", "fixes farther than this from the prediction are rejected", lo=0,
          lo_open=True, hi=_INF),
    Param("estimator", "heading_gate_sigma", 5.0, "-", "EKF: reject heading measurements beyond this many "
          "standard deviations", lo=0, lo_open=True, hi=_INF),
    Param("estimator", "complementary_tau_s", 1.0, "s", "complementary filter: time constant of the "
          "magnetometer/course correction", lo=0, lo_open=True),
    Param("estimator", "bias_tau_s", 20.0, "s", "complementary filter: time constant of the gyro-bias estimate",
          lo=0, lo_open=True),
    Param("estimator", "use_magnetometer", True, "-", "fuse the magnetometer heading", kind="boolean"),
    Param("estimator", "use_course", True, "-", "fuse the course over ground from consecutive fixes",
          kind="boolean"),
    Param("estimator", "course_min_speed", 0.2, "m/s", "course from fixes only above this speed (and over more "
          "than 6 noise std)", lo=0),
    Param("estimator", "initial_heading_std", 0.05, "rad", "EKF prior; estimates start at the scenario's initial "
          "state", lo=0, lo_open=True),
    # ---- [calibration]
    Param("calibration", "window_s", 1.0, "s", "shortest time between the two fixes of one regression sample",
          lo=0, lo_open=True, hi=1e4),
    Param("calibration", "forgetting", 0.98, "-", "weight lambda of the past per sample", lo=0, lo_open=True,
          hi=1.0),
    Param("calibration", "prior_m2", 0.01, "m^2", "weight of the nominal value at the start, as squared odometry "
          "distance (the turn ratio's prior: the same number in rad^2)", lo=0, lo_open=True),
    Param("calibration", "min_distance_m", 0.05, "m", "windows with less dead-reckoning travel are skipped", lo=0),
    Param("calibration", "min_turn_rad", 0.05, "rad", "windows with less odometry heading change leave the turn "
          "ratio", lo=0),
    Param("calibration", "scale_range", (0.5, 2.0), "-", "bounds [lo, hi] of the estimated scales, "
          "0 < lo < 1 < hi", kind="vector", length=2),
    # ---- [loops]
    Param("loops", "inner_rate_hz", None, "Hz", "inner loop and estimator rate", lo=0, lo_open=True, hi=1e5,
          default_text="gyro rate (ideal sensors: `simulation.rate_hz`)"),
    Param("loops", "outer_rate_hz", None, "Hz", "outer loop rate", lo=0, lo_open=True, hi=1e5,
          default_text="LPS rate"),
    Param("loops", "between", "hold", "-", "`\"hold\"`: the outer acceleration is held between outer updates; "
          "`\"predict\"`: re-evaluated at every inner step from the predicted position", kind="choice",
          choices=("hold", "predict")),
    Param("loops", "substeps", 2, "-", "RK4 plant steps per inner step", kind="integer", lo=1, hi=MAX_SUBSTEPS),
    # ---- [disturbances]
    Param("disturbances", "wheel_radius_scale", 1.0, "-", "true wheel radius / nominal (controller) radius",
          lo=0.5, hi=2.0),
    Param("disturbances", "track_width_scale", 1.0, "-", "true track width / nominal", lo=0.5, hi=2.0),
    Param("disturbances", "longitudinal_slip", 0.0, "-", "fraction of the rim speed lost at the ground", lo=0,
          hi=0.9),
    Param("disturbances", "lateral_slip_s", 0.0, "s", "sideways speed = `lateral_slip_s * v * omega`, outward of "
          "the turn", lo=-10.0, hi=10.0),
    Param("disturbances", "accel", (0.0, 0.0), "m/s^2", "constant disturbance acceleration, world frame",
          kind="vector", length=2),
    Param("disturbances", "accel_std", 0.0, "m/s^2", "white disturbance acceleration per axis", lo=0),
    Param("disturbances", "accel_time_constant_s", 1.0, "s", "the disturbance drives a drift velocity that decays "
          "with this time constant (wheel grip)", lo=0, lo_open=True),
    _limit("disturbances", "wheel_speed_max", "rad/s", "actuator wheel-speed limit"),
    _limit("disturbances", "wheel_accel_max", "rad/s^2", "actuator wheel-acceleration limit"),
    Param("disturbances", "actuator_delay_s", 0.0, "s", "command-to-wheel delay (rounded to the inner step)", lo=0,
          hi=10.0),
    # ---- [tune.initial_error] (flatrack tune; flatrack.core.initial_error)
    Param("tune.initial_error", "distribution", "box", "-", "`\"box\"`: each of x, y, theta, u within +- its "
          "half-width of the scenario's initial state; `\"normal\"`: each independent N(0, std^2)",
          kind="choice", choices=("box", "normal")),
    Param("tune.initial_error", "x", 0.0, "m", "half-width (box) or std (normal) of the initial x", lo=0, hi=1e3),
    Param("tune.initial_error", "y", 0.0, "m", "half-width (box) or std (normal) of the initial y", lo=0, hi=1e3),
    Param("tune.initial_error", "theta", 0.0, "rad", "half-width (box) or std (normal) of the initial heading",
          lo=0, hi=math.pi),
    Param("tune.initial_error", "u", 0.0, "m/s", "half-width (box) or std (normal) of the initial speed state",
          lo=0, hi=1e3),
    Param("tune.initial_error", "confidence", None, "-", "normal: cover the box of +-k std holding every component "
          "with this probability", lo=0, lo_open=True, hi=1.0, hi_open=True, default_text="none: the draws only"),
    Param("tune.initial_error", "samples", 16, "-", "seeded draws checked besides the box's extreme states (the "
          "turn rate, a_t and wheel speeds are not convex in the initial state)", kind="integer", lo=0,
          hi=MAX_TUNE_DRAWS),
    Param("tune.initial_error", "seed", 0, "-", "seed of the draws", kind="integer", lo=0, hi=2 ** 63 - 1),
    # ---- [node]: the ROS 2 node (flatrack.ros2.config)
    Param("node", "name", "flatrack", "-", "ROS 2 node name (letters, digits, underscores)", kind="text"),
    Param("node", "namespace", "/", "-", "ROS 2 namespace; relative topic names are resolved in it", kind="text"),
    Param("node", "distro", "jazzy", "-", "ROS 2 distribution of the peers: jazzy sends type hashes in the "
          "endpoint USER_DATA, humble none", kind="choice", choices=("humble", "jazzy")),
    Param("node", "domain_id", None, "-", "DDS domain (ROS_DOMAIN_ID)", kind="integer", lo=0, hi=232,
          default_text="ROS_DOMAIN_ID, else 0"),
    Param("node", "rate_hz", 50.0, "Hz", "command rate, on the monotonic clock", lo=0, lo_open=True, hi=1000.0),
    Param("node", "odom_timeout_s", 0.5, "s", "odometry older than this (by arrival) stops the robot", lo=0,
          lo_open=True, hi=60.0),
    Param("node", "cmd_type", "TwistStamped", "-", "type of the command topic (geometry_msgs)", kind="choice",
          choices=("TwistStamped", "Twist")),
    Param("node", "velocity", "state", "-", "velocity in the derivative term: the speed state u along the heading, "
          "or the odometry's twist", kind="choice", choices=("state", "odometry")),
    Param("node", "wheel_speed_feedback", 0.0, "-", "weight of the /joint_states wheel speeds in the speed the "
          "outer loop uses (needs `topics.joint_states`)", lo=0, hi=1.0),
    Param("node", "imu_heading", False, "-", "heading from the IMU's orientation (yaw, world frame) instead of "
          "the odometry's (needs `topics.imu`)", kind="boolean"),
    Param("node", "monitor", True, "-", "run the closed-form monitor; its flag is on the status topic",
          kind="boolean"),
    Param("node.topics", "odom", "odom", "-", "nav_msgs/Odometry in", kind="text"),
    Param("node.topics", "cmd_vel", "cmd_vel", "-", "geometry_msgs/TwistStamped or Twist out", kind="text"),
    Param("node.topics", "plan", "plan", "-", "nav_msgs/Path in (`reference.source = \"path\"`)", kind="text"),
    Param("node.topics", "joint_states", "", "-", "sensor_msgs/JointState in (`\"\"`: none)", kind="text"),
    Param("node.topics", "imu", "", "-", "sensor_msgs/Imu in (`\"\"`: none)", kind="text"),
    Param("node.topics", "status", "flatrack/status", "-", "diagnostic_msgs/DiagnosticStatus out, one per command "
          "(`\"\"`: none)", kind="text"),
    Param("node.frames", "world", "odom", "-", "frame of the odometry pose and the plan; others are refused",
          kind="text"),
    Param("node.frames", "base", "base_link", "-", "frame of the command (TwistStamped header)", kind="text"),
    Param("node.joints", "left", "wheel_left_joint", "-", "left wheel's name in /joint_states", kind="text"),
    Param("node.joints", "right", "wheel_right_joint", "-", "right wheel's name in /joint_states", kind="text"),
    Param("reference", "source", "scenario", "-", "`\"scenario\"`: the trajectory of `scenario`; `\"path\"`: each "
          "nav_msgs/Path on `topics.plan`, timed under the robot's limits", kind="choice",
          choices=("scenario", "path")),
    Param("reference", "scenario", None, "-", "scenario file (relative to this file) whose [trajectory] is "
          "tracked", kind="text", default_text="none"),
    Param("reference", "start_stamp", None, "s", "ROS time of the reference's time zero", lo=0,
          default_text="the first command"),
    Param("reference", "duration_s", None, "s", "the reference ends this long after its time zero (one with a "
          "span of its own at the earlier end)", lo=0, lo_open=True, hi=1e6,
          default_text="its span (none: never)"),
)

#: Every declaration by dotted name (``"estimator.position_gain"``), in declaration order.
PARAMETERS: dict[str, Param] = {p.name: p for p in _DECLARATIONS}
if len(PARAMETERS) != len(_DECLARATIONS):  # pragma: no cover (a declaration error)
    raise RuntimeError("a parameter is declared twice")


def param(name: str) -> Param:
    """The declaration of ``table.key``; a KeyError names an undeclared one."""
    try:
        return PARAMETERS[name]
    except KeyError:
        raise KeyError(f"no parameter {name!r} is declared in flatrack.core.parameters") from None


def default(name: str) -> Any:
    """The default of ``table.key`` (what the dataclasses use for their fields)."""
    return param(name).default


def table(name: str) -> dict[str, Param]:
    """The declarations of one TOML table, by key (``table("sensors.*")``: the fault keys)."""
    return {p.key: p for p in _DECLARATIONS if p.table == name}


def read_table(section, name: str, **given) -> dict:
    """Keyword arguments of every key declared for TOML table ``name``, read from ``section``.

    Each with :meth:`Param.read` (the declaration's default and range), in declaration
    order; ``given`` holds values the caller read itself (kinds without a generic reader).
    """
    return {key: given[key] if key in given else p.read(section) for key, p in table(name).items()}


def _value_text(p: Param) -> str:
    value = p.default
    if value is REQUIRED:
        return "**required**"
    if value is None:
        return p.default_text
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple):
        return "[" + ", ".join(_number_text(v) if not isinstance(v, tuple) else
                               "[" + ", ".join(_number_text(c) for c in v) + "]" for v in value) + "]"
    return _number_text(value)


def _number_text(value: float) -> str:
    if value == math.inf:
        return "inf"
    if value == 2 ** 63 - 1:
        return "2^63 - 1"
    # 1e5 rather than 100000 or 1e+05: the way the scenario files write such numbers.
    text = f"{value:g}" if value == 0 or 1e-3 < abs(value) < 1e4 else f"{value:.6e}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        mantissa = mantissa.rstrip("0").rstrip(".")
        text = f"{mantissa}e{int(exponent)}"
    return text


def _kind_text(p: Param) -> str:
    if p.kind == "choice":
        return " \\| ".join(f'`"{c}"`' for c in p.choices)
    if p.kind == "boolean":
        return "true \\| false"
    if p.kind == "vector":
        return f"{p.length} numbers"
    if p.kind == "matrix":
        return "2x2 numbers"
    if p.kind == "intervals":
        return "list of [start, end]"
    if p.kind == "text":
        return "text"
    if p.lo is None and p.hi is None:
        return "any number"
    text = p.range_text(_number_text)
    return f"integer in {text}" if p.kind == "integer" else text


#: The documentation tables: name -> (tables whose parameters it lists, prefix dropped from the key).
TABLES: dict[str, tuple[tuple[str, ...], str]] = {
    "sensors": (("sensors", "sensors.lps", "sensors.gyro", "sensors.accel", "sensors.mag", "sensors.encoders"),
                "sensors"),
    "faults": (("sensors.*",), "sensors.*"),
    "estimator": (("estimator",), "estimator"),
    "loops": (("loops",), "loops"),
    "disturbances": (("disturbances",), "disturbances"),
    "robot": (("robot", "robot.initial"), "robot"),
    "controller": (("controller",), "controller"),
    "observer": (("controller.observer",), "controller.observer"),
    "mpc": (("controller.mpc",), "controller.mpc"),
    "calibration": (("calibration",), "calibration"),
    "simulation": (("simulation",), "simulation"),
    "metrics": (("metrics",), "metrics"),
    "plant": (("plant",), "plant"),
    "model": (("plant.model",), "plant.model"),
    "tune": (("tune.initial_error",), "tune"),
    "node": (("node", "node.topics", "node.frames", "node.joints"), "node"),
    "reference": (("reference",), "reference"),
}


def markdown_table(name: str) -> str:
    """The Markdown table of the documentation table ``name`` (see :data:`TABLES`), ending in a newline."""
    tables, prefix = TABLES[name]
    lines = ["| key | default | unit | range | meaning |", "|---|---|---|---|---|"]
    for p in _DECLARATIONS:
        if p.table in tables:
            key = p.name[len(prefix) + 1:]
            lines.append(f"| `{key}` | {_value_text(p)} | {p.unit} | {_kind_text(p)} | {p.doc} |")
    return "\n".join(lines) + "\n"


def check_value(name: str, value, *, source: str = "<python>", key: str | None = None):
    """``value`` of parameter ``name`` checked as a scenario file's would be (:meth:`Param.read`).

    For API entry points given numbers directly (``FlatnessController.reset``, the batch
    functions, the sensing specs): the declaration's range with the policy caps of
    :func:`flatrack.core.numbers.number_problem`. Returns the value (float, or int for an
    integer parameter); raises :class:`~flatrack.errors.ScenarioError` naming ``source`` and
    ``key`` (default ``name``). Arrays: every entry is checked, the array is returned.
    """
    p = param(name)
    if getattr(value, "ndim", None) == 0:   # a NumPy scalar or 0-d array: its number
        value = value.item()
    if getattr(value, "shape", ()) != ():
        # The range is an interval: its extremes (or a NaN) are the entries that can fail.
        flat = value.reshape(-1)
        bad = flat[~(flat == flat)]
        extremes = flat if p.kind == "integer" else flat[[flat.argmin(), flat.argmax()]] if flat.size else flat
        for item in (bad[:1] if bad.size else extremes):
            check_value(name, item, source=source, key=key)
        return value
    positive = p.lo == 0 and p.lo_open
    problem, number = number_problem(value, lo=None if positive else p.lo,
                                     hi=p.hi if p.hi is not None and math.isfinite(p.hi) else None,
                                     positive=positive, allow_inf=p.allows_inf, integer=p.kind == "integer")
    if problem is None and p.lo_open and not positive and not number > p.lo:
        problem = f"must be > {p.lo:g}, got {number:g}"
    if problem is None and p.hi_open and p.hi is not None and not number < p.hi:
        problem = f"must be < {p.hi:g}, got {number:g}"
    if problem is not None:
        raise ScenarioError(source, key or name, problem)
    return number
