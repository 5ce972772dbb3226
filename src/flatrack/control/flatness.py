"""The flatness-based tracking controller (the paper's method) as a stateful controller.

:class:`FlatnessController` wraps the law of :mod:`flatrack.core.law`
(outer PD/PID loop, linearising inner loop, limits, anti-windup) with the
state a discrete-time loop needs: the speed state ``u`` of the class I
dynamic extension and the PID integral. It implements
:class:`flatrack.control.interface.Controller`, so the same object drives a
real robot, the sampled simulator and the sensor-in-the-loop simulator.

Between two steps ``u`` and the integral advance by explicit Euler over the
elapsed time with the values of the previous step (irregular sampling is
handled): :func:`flatrack.core.law.advance_state`, the one copy of that rule.
With ``outer_update=False`` (multi-rate loops) the outer loop's acceleration
command is held and only the inner loop is recomputed from the new heading;
the integral then accumulates the last outer error over the outer period,
unless a limit was active since the last outer update (conditional
integration, :func:`flatrack.core.law.integral_advance`).

After the end of a reference defined on a time span the controller does what
``config.at_end`` says: ``"stop"`` (the default) brings the robot to rest
(:func:`flatrack.core.law.stop_loop`: the speed decelerates at ``a_max``,
no turning), ``"hold"`` tracks the final point at rest; the command reports
``reference_ended``. A step before the span's start is refused.

Wheel-speed feedback (``config.wheel_speed_feedback = beta > 0``, with a
measurement that carries wheel speeds and no velocity): the encoders report
the mean wheel speeds over the last period, ``r (w_l + w_r) / 2`` m/s, and the
difference between that and the speed then commanded is what the drive fell
short (servo lag and steady servo error, torque and speed limits); the outer
loop's velocity uses ``u + beta (measured - commanded)`` instead of ``u``.
The speed state itself keeps integrating ``a_t`` and stays the command: a
persistent shortfall subtracted from the command would only grow. A wrong
wheel radius is invisible to the encoders, so this cannot correct it.

With ``monitor=MonitorConfig(...)`` the controller also runs the closed-form
monitor (:mod:`flatrack.control.monitor`): at each outer update it compares the
error it measures with the closed-form prediction from a window's start and
flags a model mismatch; the commands are the same with and without it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from flatrack.control.common import reference_end, reference_ended
from flatrack.control.interface import Command, Measurement, check_time
from flatrack.core.law import (DIRECTIONS, ControllerConfig, LawOutput, Limits, OuterOutput, advance_state, compose,
                               inner_loop, outer_loop, record_step, start_state, stop_loop)
from flatrack.core.numbers import number_problem
from flatrack.core.parameters import check_value
from flatrack.core.trajectories import Trajectory
from flatrack.errors import ScenarioError

if TYPE_CHECKING:
    from flatrack.control.monitor import MonitorConfig, MonitorOutput

__all__ = ["FlatnessController", "ControllerConfig", "Limits", "DIRECTIONS"]


def _check_start(u0, ix, iy) -> None:
    """The speed state and integral a reset starts from, under the rule of a scenario file's numbers."""
    check_value("robot.initial.u", u0, source="FlatnessController.reset", key="u0")
    for value in (ix, iy):
        for item in np.ravel(value):
            problem, _ = number_problem(float(item))
            if problem is not None:
                raise ScenarioError("FlatnessController.reset", "integral", problem)


class FlatnessController:
    """Stateful flatness tracker for one robot or a batch of robots.

    Call :meth:`reset` once, then :meth:`step` at each control instant with
    the current measurement; send ``command.wheel_left`` / ``wheel_right``
    (or ``v``, ``omega``) to the drive and hold them until the next step.

    Parameters
    ----------
    config : ControllerConfig
        Gains, direction, eps, limits and the robot geometry.
    trajectory : Trajectory
        The reference ``p_d(t)`` of the axle midpoint.
    monitor : MonitorConfig, optional
        Run the closed-form monitor (:mod:`flatrack.control.monitor`) beside the law:
        after each step :attr:`monitor_output` holds the residual of the error against its
        closed-form prediction and the mismatch flag. It does not change the commands.

    Examples
    --------
    >>> from flatrack import DifferentialDrive, Gains, Measurement, trajectories
    >>> ctl = FlatnessController(ControllerConfig(Gains.double_root(1.2), DifferentialDrive.preset("paper_cases")),
    ...                          trajectories.circle((1, 4), 5.0, 5.0))
    >>> ctl.reset(t0=0.0, u0=0.5)
    >>> cmd = ctl.step(0.0, Measurement(x=0.1, y=0.1, theta=0.5))
    >>> type(cmd.wheel_left).__name__
    'float'
    """

    name = "flatness"

    def __init__(self, config: ControllerConfig, trajectory: Trajectory, *, monitor: "MonitorConfig | None" = None):
        if not isinstance(config, ControllerConfig):
            raise TypeError(f"config must be a ControllerConfig, got {type(config).__name__}")
        self.config = config
        self.trajectory = trajectory
        self._monitor = None
        if monitor is not None:
            from flatrack.control.monitor import ClosedFormMonitor  # noqa: PLC0415

            self._monitor = ClosedFormMonitor(monitor, config.gains)
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self, t0: float = 0.0, u0=0.0, integral=(0.0, 0.0), *, robots: int | None = None) -> None:
        """Start over at time ``t0`` (s) with speed state ``u0`` (m/s) and PID integral (m s).

        ``robots=R`` makes this a batch controller: ``u0`` and the integral may
        then be arrays (R,), and :meth:`step` takes and returns arrays (R,).

        Raises
        ------
        ValueError
            (a :class:`~flatrack.errors.ScenarioError`) ``u0`` outside the range of
            ``robot.initial.u`` in :mod:`flatrack.core.parameters` (the policy cap, 1e9 m/s),
            an integral that is not finite or beyond 1e9 m s, a non-finite ``t0``.
        """
        t0 = check_time(t0, None)
        lo, hi = self.config.u_bounds
        if robots is None:
            u0, ix, iy = float(u0), float(integral[0]), float(integral[1])
            _check_start(u0, ix, iy)
            u = min(max(u0, lo), hi)
        else:
            if int(robots) != robots or robots < 1:
                raise ValueError(f"reset: robots must be a whole number >= 1, got {robots}")
            shape = (int(robots),)
            u0 = np.broadcast_to(np.asarray(u0, float), shape).copy()
            ix = np.broadcast_to(np.asarray(integral[0], float), shape).copy()
            iy = np.broadcast_to(np.asarray(integral[1], float), shape).copy()
            _check_start(u0, ix, iy)
            u = np.clip(u0, lo, hi)
        self.robots = None if robots is None else int(robots)
        self._t0 = t0
        self._state = start_state(u, ix, iy)
        self._v_last = u
        if self._monitor is not None:
            self._monitor.reset(self.robots)

    @property
    def monitor(self):
        """The :class:`~flatrack.control.monitor.ClosedFormMonitor`, or None without one."""
        return self._monitor

    @property
    def monitor_output(self) -> "MonitorOutput | None":
        """The monitor after the last step (floats, or arrays (R,) for a batch); None without a monitor."""
        return None if self._monitor is None else self._monitor.output

    @property
    def u(self):
        """The speed state ``u`` (m/s) after the last step (the initial one before the first)."""
        return self._state.u

    @property
    def ix(self):
        """The PID integral of ``e_x`` (m s) at the last outer update."""
        return self._state.ix

    @property
    def iy(self):
        """The PID integral of ``e_y`` (m s) at the last outer update."""
        return self._state.iy

    @property
    def _t_last(self) -> float | None:
        return self._state.t

    @property
    def _u_dot(self):
        return self._state.u_dot

    @property
    def _outer(self) -> OuterOutput | None:
        return self._state.outer

    @property
    def speed_state(self):
        """The speed state ``u`` (m/s) used by the last step."""
        return self._state.u

    # ------------------------------------------------------------------ step

    def reference(self, t: float) -> np.ndarray:
        """Reference position, velocity, acceleration at ``t`` (shape (3, 2)).

        After the end of its time span: the final point at rest (what ``at_end =
        "hold"`` tracks). Refuses ``t`` before the span's start (ValueError).
        """
        if reference_ended(self.trajectory, t):
            return reference_end(self.trajectory)
        return self.trajectory.derivatives(t, 2)

    def _check_batch(self, m: Measurement) -> None:
        batch = isinstance(m.x, np.ndarray)
        if batch != (self.robots is not None):
            raise ValueError("step: give arrays for a batch controller (reset(robots=R)) and floats otherwise")
        if batch and any(np.shape(getattr(m, n)) != (self.robots,) for n in ("x", "y", "theta")):
            raise ValueError(f"step: measurement arrays must have shape ({self.robots},)")

    def step(self, t: float, measurement: Measurement, *, outer_update: bool = True) -> Command:
        """Compute the command at time ``t`` (s) from ``measurement``.

        Raises
        ------
        ValueError
            A non-finite time, a time before the previous step or before the
            reference's span, or a measurement of the wrong kind. The
            controller's state is then unchanged.
        """
        t = check_time(t, self._t_last)
        if not isinstance(measurement, Measurement):
            raise TypeError(f"measurement must be a Measurement, got {type(measurement).__name__}")
        self._check_batch(measurement)
        ended = reference_ended(self.trajectory, t)
        ref = self.reference(t)
        stop = ended and self.config.at_end == "stop"
        fresh = (outer_update or self._state.outer is None) and not stop
        law, self._state = self._evaluate(t, measurement, ref, outer_update, stop)
        if self._monitor is not None:
            self._watch(t, measurement, ref, law, fresh, ended)
        self._v_last = law.v
        return self._command(law, ended)

    def _watch(self, t, m: Measurement, ref, law: LawOutput, fresh: bool, ended: bool) -> None:
        """Feed the monitor this step: the error and its rate at an outer update, and whether the model held."""
        state = self._state
        limited = law.saturated | law.near_singular | ended
        if not fresh:
            self._monitor.update(t, False, limited)
            return
        vx, vy = self._velocity(m, state.u)
        self._monitor.update(t, True, limited, law.e_x, law.e_y, vx - ref[1][0], vy - ref[1][1], state.u,
                             state.ix, state.iy)

    def _evaluate(self, t, m: Measurement, ref, outer_update: bool, stop: bool = False):
        """The law at ``t`` and the state it leaves, without changing ``self``."""
        cfg = self.config
        state = advance_state(cfg, self._state, t, outer_update, stop)
        if stop:
            e_x, e_y = m.x - ref[0][0], m.y - ref[0][1]
            outer = OuterOutput(0.0 * e_x, 0.0 * e_y, e_x, e_y)
            law = compose(outer, stop_loop(cfg, state.u))
        else:
            outer = state.outer
            if outer is None:
                outer = self._outer_loop(t, m, state.u, state.ix, state.iy, ref)
            law = compose(outer, inner_loop(cfg, m.theta, state.u, outer.a_x, outer.a_y))
        return law, record_step(state, outer, law)

    def _outer_loop(self, t, m: Measurement, u, ix, iy, ref) -> OuterOutput:
        """The outer loop at an outer update (the PD/PID law); other outer loops override this.

        ``u`` is the speed state (m/s) and ``ix, iy`` the integral (m s) at ``t``; must not change ``self``.
        """
        vx, vy = self._velocity(m, u)
        return outer_loop(self.config.gains, m.x, m.y, vx, vy, ix, iy, ref)

    def _velocity(self, m: Measurement, u):
        """The velocity (m/s, world frame) the outer loop's derivative term uses at speed state ``u`` (m/s)."""
        if m.vx is not None:
            return m.vx, m.vy
        cfg = self.config
        c, s = (np.cos(m.theta), np.sin(m.theta)) if self.robots else (math.cos(m.theta), math.sin(m.theta))
        speed = u
        if cfg.wheel_speed_feedback and m.wheel_left is not None:
            measured = cfg.robot.axle_speed(m.wheel_left, m.wheel_right)
            speed = u + cfg.wheel_speed_feedback * (measured - self._v_last)
        return speed * c, speed * s

    def _command(self, law: LawOutput, ended: bool) -> Command:
        wl, wr = self.config.robot.wheel_speeds(law.v, law.omega)
        values = (law.v, law.omega, wl, wr, law.a_t, law.a_x, law.a_y, law.e_x, law.e_y)
        flags = (law.near_singular, law.accel_limited, law.turn_rate_limited, law.speed_limited,
                 law.wheel_limited, law.held)
        if self.robots is None:
            # Plain Python numbers for one robot (a numpy scalar may reach here from the measurement).
            return Command(*map(float, values), *map(bool, flags), reference_ended=ended)
        return Command(*values, *flags, reference_ended=np.full(self.robots, ended))
