"""The flatness-based tracking controller of a differential-drive robot.

Two loops (paper sections 4-5):

- **Outer linear loop**, per axis of the linearised plant ``p'' = a``:
  ``a = p_d'' - kd (v - p_d') - kp (p - p_d) - ki * integral(p - p_d)``, with the
  centre velocity ``v = u (cos theta, sin theta)`` built from the controller's
  speed state ``u`` and the measured heading (or a measured velocity).
- **Inner nonlinear loop**, the class C linearising feedback (eq. 52-53, 55)::

      a_t   = a_x cos theta + a_y sin theta
      omega = (a_y cos theta - a_x sin theta) / u

  with the speed state ``u' = a_t`` (class I dynamic extension, eq. 40); the
  command is ``v = u``.

Direction and the singular speed ``u = 0``:

- ``"forward"``: ``u`` is kept in ``[0, v_max]`` (the robot never reverses) and
  the division uses ``max(u, eps)``.
- ``"bidirectional"`` (eq. 55): ``u`` in ``[-v_max, v_max]``; ``omega = 0``
  whenever ``|u| <= eps``.

Limits (``a_max``, ``omega_max``, ``v_max``, ``wheel_speed_max``) are applied
in that order; when a wheel speed would exceed its limit, ``(v, omega)`` are
scaled together (the path curvature is kept). Anti-windup: ``u`` stops
integrating while it is at a bound and ``a_t`` pushes outward, or while the
wheels are saturated and ``a_t`` would speed up; the PID integral stops
integrating while any limit is active (conditional integration).

The same law is used by the continuous-time simulation (:func:`control_law`,
called from the ODE right-hand side) and by the stateful discrete-time
:class:`TrackingController` meant for a real robot loop; the C core
(``c/``) implements exactly these semantics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from flatrack.core.gains import Gains
from flatrack.core.robot import DifferentialDrive
from flatrack.core.trajectories import Trajectory

__all__ = ["Limits", "ControllerConfig", "LawOutput", "control_law", "Measurement", "Command",
           "TrackingController", "DIRECTIONS"]

DIRECTIONS = ("forward", "bidirectional")
INF = math.inf


@dataclass(frozen=True)
class Limits:
    """Actuator limits; ``inf`` means none.

    Attributes
    ----------
    v_max : float
        Largest ``|v|``, m/s.
    omega_max : float
        Largest ``|omega|``, rad/s.
    a_max : float
        Largest ``|a_t|`` (tangential acceleration), m/s^2.
    wheel_speed_max : float
        Largest wheel angular speed, rad/s.
    integral_max : float
        Largest ``|integral of e|`` per axis for PID, m s.
    """

    v_max: float = INF
    omega_max: float = INF
    a_max: float = INF
    wheel_speed_max: float = INF
    integral_max: float = INF

    def __post_init__(self):
        for name in ("v_max", "omega_max", "a_max", "wheel_speed_max", "integral_max"):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0:
                raise ValueError(f"limit {name} must be > 0 (inf for none), got {value}")

    @property
    def any(self) -> bool:
        return any(math.isfinite(getattr(self, n)) for n in
                   ("v_max", "omega_max", "a_max", "wheel_speed_max", "integral_max"))


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs; immutable (the *model* of the loop).

    Attributes
    ----------
    gains : Gains
        Outer-loop gains (same on both axes).
    direction : {"forward", "bidirectional"}
        Motion direction rule, see the module docstring.
    eps : float
        Speed threshold for the singular set ``u = 0``, m/s (> 0).
    limits : Limits
        Actuator limits.
    robot : DifferentialDrive
        Wheel radius and track width used to compute wheel speeds.
    """

    gains: Gains
    direction: str = "forward"
    eps: float = 1e-3
    limits: Limits = field(default_factory=Limits)
    robot: DifferentialDrive = field(default_factory=DifferentialDrive)

    def __post_init__(self):
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {self.direction!r}")
        if not (math.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f"eps must be finite and > 0, got {self.eps}")

    @property
    def u_bounds(self) -> tuple[float, float]:
        """Range of the speed state ``u`` in m/s."""
        hi = self.limits.v_max
        return (0.0 if self.direction == "forward" else -hi, hi)


class LawOutput(NamedTuple):
    """One evaluation of the control law (all SI units)."""

    v: float            #: commanded speed along the heading, m/s
    omega: float        #: commanded turn rate, rad/s (CCW positive)
    u_dot: float        #: rate of the speed state u after anti-windup, m/s^2
    a_t: float          #: tangential acceleration after its limit, m/s^2
    a_x: float          #: outer-loop acceleration command, x, m/s^2
    a_y: float          #: outer-loop acceleration command, y, m/s^2
    e_x: float          #: position error p - p_d, x, m
    e_y: float          #: position error, y, m
    saturated: bool     #: some limit was active
    near_singular: bool #: |u| < eps


def control_law(cfg: ControllerConfig, x: float, y: float, theta: float, u: float,
                ix: float, iy: float, ref: np.ndarray,
                velocity: tuple[float, float] | None = None) -> LawOutput:
    """Evaluate the two-loop control law once.

    Parameters
    ----------
    cfg : ControllerConfig
    x, y : float
        Measured position of the robot centre, m (world frame).
    theta : float
        Measured heading, rad (CCW from x).
    u : float
        Controller speed state, m/s.
    ix, iy : float
        Integral of the position error per axis, m s (PID; 0 for PD).
    ref : ndarray, shape (3, 2)
        Reference position, velocity and acceleration at this time.
    velocity : (float, float), optional
        Measured centre velocity (m/s) to use in the derivative term instead of
        ``u (cos theta, sin theta)``.

    Returns
    -------
    LawOutput
    """
    g = cfg.gains
    lim = cfg.limits
    c, s = math.cos(theta), math.sin(theta)
    vx, vy = (u * c, u * s) if velocity is None else velocity
    e_x = x - ref[0][0]
    e_y = y - ref[0][1]
    a_x = ref[2][0] - g.kd * (vx - ref[1][0]) - g.kp * e_x - g.ki * ix
    a_y = ref[2][1] - g.kd * (vy - ref[1][1]) - g.kp * e_y - g.ki * iy
    saturated = False

    a_t = a_x * c + a_y * s
    if abs(a_t) > lim.a_max:
        a_t = math.copysign(lim.a_max, a_t)
        saturated = True

    num = a_y * c - a_x * s
    if cfg.direction == "forward":
        near_singular = u < cfg.eps
        omega = num / max(u, cfg.eps)
    else:
        near_singular = abs(u) <= cfg.eps
        omega = 0.0 if near_singular else num / u
    if abs(omega) > lim.omega_max:
        omega = math.copysign(lim.omega_max, omega)
        saturated = True

    u_lo, u_hi = cfg.u_bounds
    v = min(max(u, u_lo), u_hi)
    u_dot = a_t
    if (u >= u_hi and a_t > 0) or (u <= u_lo and a_t < 0):
        u_dot = 0.0
        saturated = True

    if math.isfinite(lim.wheel_speed_max):
        r, half = cfg.robot.wheel_radius, 0.5 * cfg.robot.track_width
        peak = max(abs(v - omega * half), abs(v + omega * half)) / r
        if peak > lim.wheel_speed_max:
            scale = lim.wheel_speed_max / peak
            v *= scale
            omega *= scale
            saturated = True
            if u_dot * u > 0:
                u_dot = 0.0
    if not all(map(math.isfinite, (v, omega, u_dot, a_x, a_y))):
        # Overflow from absurd inputs: hold the speed and stop turning rather than emit inf/NaN.
        v_hold = min(max(u, u_lo), u_hi) if math.isfinite(u) else 0.0
        v_wheels = lim.wheel_speed_max * cfg.robot.wheel_radius  # keep the held speed within the wheel limit
        if abs(v_hold) > v_wheels:
            v_hold = math.copysign(v_wheels, v_hold)
        return LawOutput(v_hold, 0.0, 0.0, 0.0, 0.0, 0.0,
                         e_x if math.isfinite(e_x) else 0.0, e_y if math.isfinite(e_y) else 0.0,
                         True, near_singular)
    return LawOutput(v, omega, u_dot, a_t, a_x, a_y, e_x, e_y, saturated, near_singular)


@dataclass(frozen=True)
class Measurement:
    """What the robot measures at one control instant.

    Attributes
    ----------
    x, y : float
        Position of the robot centre, m, world frame.
    theta : float
        Heading, rad, CCW from the x axis.
    vx, vy : float or None
        Measured centre velocity, m/s; when given, used in the derivative
        term instead of ``u (cos theta, sin theta)``.
    """

    x: float
    y: float
    theta: float
    vx: float | None = None
    vy: float | None = None


@dataclass(frozen=True)
class Command:
    """The controller's output at one control instant.

    Attributes
    ----------
    v : float
        Speed along the heading, m/s.
    omega : float
        Turn rate, rad/s (CCW positive).
    wheel_left, wheel_right : float
        Wheel angular speeds, rad/s.
    a_t : float
        Tangential acceleration of the speed state, m/s^2.
    a_x, a_y : float
        Outer-loop acceleration command, m/s^2.
    e_x, e_y : float
        Position error at this instant, m.
    saturated, near_singular : bool
        Whether a limit was active; whether ``|u| < eps``.
    """

    v: float
    omega: float
    wheel_left: float
    wheel_right: float
    a_t: float
    a_x: float
    a_y: float
    e_x: float
    e_y: float
    saturated: bool
    near_singular: bool


class TrackingController:
    """Stateful discrete-time controller for a real robot loop.

    Call :meth:`reset` once, then :meth:`step` at each control instant with the
    current measurement; send ``command.wheel_left`` / ``wheel_right`` (or
    ``v``, ``omega``) to the drive and hold them until the next step.

    Between two steps the speed state ``u`` and the PID integral are advanced
    by explicit Euler over the elapsed time (``t - t_previous``) with the
    values of the previous step, so irregular sampling is handled.

    Parameters
    ----------
    config : ControllerConfig
    trajectory : Trajectory
        The reference ``p_d(t)``.

    Examples
    --------
    >>> ctl = TrackingController(config, traj)
    >>> ctl.reset(t0=0.0, u0=0.5)
    >>> cmd = ctl.step(0.0, Measurement(x=0.1, y=0.1, theta=0.5))
    """

    def __init__(self, config: ControllerConfig, trajectory: Trajectory):
        self.config = config
        self.trajectory = trajectory
        self.reset()

    def reset(self, t0: float = 0.0, u0: float = 0.0, integral: tuple[float, float] = (0.0, 0.0)) -> None:
        """Start over at time ``t0`` (s) with speed state ``u0`` (m/s) and the given integral (m s)."""
        lo, hi = self.config.u_bounds
        self.u = min(max(float(u0), lo), hi)
        self.ix, self.iy = map(float, integral)
        self._t_last: float | None = None
        self._last: LawOutput | None = None
        self._t0 = float(t0)

    def _advance(self, t: float) -> None:
        if self._t_last is None or self._last is None:
            return
        dt = t - self._t_last
        if dt < 0:
            raise ValueError(f"step time {t} is before the previous step {self._t_last}")
        lo, hi = self.config.u_bounds
        self.u = min(max(self.u + self._last.u_dot * dt, lo), hi)
        if self.config.gains.is_pid and not self._last.saturated:
            imax = self.config.limits.integral_max
            self.ix = min(max(self.ix + self._last.e_x * dt, -imax), imax)
            self.iy = min(max(self.iy + self._last.e_y * dt, -imax), imax)

    def step(self, t: float, measurement: Measurement) -> Command:
        """Compute the command at time ``t`` (s) from ``measurement``."""
        self._advance(t)
        ref = self.trajectory.derivatives(float(t), 2)
        vel = None
        if measurement.vx is not None and measurement.vy is not None:
            vel = (float(measurement.vx), float(measurement.vy))
        out = control_law(self.config, float(measurement.x), float(measurement.y),
                          float(measurement.theta), self.u, self.ix, self.iy, ref, vel)
        self._t_last = float(t)
        self._last = out
        wl, wr = self.config.robot.wheel_speeds(out.v, out.omega)
        return Command(out.v, out.omega, float(wl), float(wr), out.a_t, out.a_x, out.a_y,
                       out.e_x, out.e_y, out.saturated, out.near_singular)
