"""What every tracking controller takes and returns, and the interface it implements.

A controller is driven the same way by a real robot loop, the sampled
simulator and the sensor-in-the-loop simulator::

    controller.reset(t0=0.0, u0=0.0)              # one robot
    command = controller.step(t, Measurement(x, y, theta))

    controller.reset(t0=0.0, u0=0.0, robots=R)    # a batch of R robots
    command = controller.step(t, Measurement(x, y, theta))   # fields: arrays (R,)

All quantities are SI and in the world frame: x, y in m, heading ``theta`` in
rad counter-clockwise from the x axis, ``omega`` positive counter-clockwise.
The position and velocity a measurement carries are those of the **axle
midpoint** (the point halfway between the wheel contact points), the point
whose trajectory the controllers track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Measurement", "Command", "Controller", "check_time"]


def _finite(name: str, value) -> None:
    if isinstance(value, np.ndarray):
        if not np.all(np.isfinite(value)):
            raise ValueError(f"measurement {name} must be finite, got {value[~np.isfinite(value)][0]}")
    elif not math.isfinite(value):
        raise ValueError(f"measurement {name} must be finite, got {value}")


@dataclass(frozen=True)
class Measurement:
    """What the robot measures at one control instant (floats, or arrays (R,) for a batch).

    Attributes
    ----------
    x, y : float
        Position of the axle midpoint, m, world frame.
    theta : float
        Heading, rad, CCW from the x axis.
    vx, vy : float or None
        Measured velocity of the axle midpoint, m/s, world frame; both or
        neither. When given, the flatness controller uses it in its
        derivative term instead of ``u (cos theta, sin theta)``.
    wheel_left, wheel_right : float or None
        Measured wheel angular speeds (encoders), rad/s; both or neither.
    stamp : float or None
        When the pose was measured, s, on the clock of the measurement's source (a ROS 2
        header stamp); a float even for a batch. The controllers take their step time from
        the caller; a loop uses this to notice a stale measurement.

    Raises
    ------
    ValueError
        A non-finite value (a robot must not keep driving on one), or only one
        of a pair.
    """

    x: float
    y: float
    theta: float
    vx: float | None = None
    vy: float | None = None
    wheel_left: float | None = None
    wheel_right: float | None = None
    stamp: float | None = None

    def __post_init__(self):
        for first, second in (("vx", "vy"), ("wheel_left", "wheel_right")):
            if (getattr(self, first) is None) != (getattr(self, second) is None):
                raise ValueError(f"measurement: give both {first} and {second} or neither")
        for name in _MEASUREMENT_FIELDS:
            value = getattr(self, name)
            if value is not None:
                _finite(name, value)

    @property
    def velocity(self):
        """``(vx, vy)`` in m/s, or None."""
        return None if self.vx is None else (self.vx, self.vy)

    @classmethod
    def from_state(cls, state, *, velocity: bool = False, wheel_speeds: bool = False) -> "Measurement":
        """A perfect measurement of a plant's true state.

        Parameters
        ----------
        state : PlantState or object
            Anything with ``x``, ``y`` (m, world frame) and ``theta`` (rad, CCW), such as the
            :class:`flatrack.simulation.plants.PlantState` a plant returns; floats or arrays (R,).
        velocity : bool
            Also carry the axle midpoint's world-frame velocity, m/s: ``state.vx, state.vy``
            if the object has them, else ``v (cos theta, sin theta)`` from its ``v`` (m/s).
        wheel_speeds : bool
            Also carry ``state.wheel_left, state.wheel_right`` (rad/s), as encoders would.

        Raises
        ------
        AttributeError
            ``state`` lacks a field asked for.
        ValueError
            A value that is not finite (see the class).

        Examples
        --------
        >>> from flatrack.simulation.plants import KinematicUnicycle
        >>> plant = KinematicUnicycle.from_robot(DifferentialDrive.preset("turtlebot3_burger"))
        >>> state = plant.reset(1.0, 2.0, 0.5, 3.0, 3.0, dt=0.02, steps=1)
        >>> m = Measurement.from_state(state, wheel_speeds=True)
        >>> (m.x, m.y, m.theta, m.wheel_left, m.vx)
        (1.0, 2.0, 0.5, 3.0, None)
        """
        fields = {"x": state.x, "y": state.y, "theta": state.theta}
        if velocity:
            if hasattr(state, "vx"):
                fields["vx"], fields["vy"] = state.vx, state.vy
            else:
                cos, sin = (np.cos, np.sin) if isinstance(state.theta, np.ndarray) else (math.cos, math.sin)
                fields["vx"], fields["vy"] = state.v * cos(state.theta), state.v * sin(state.theta)
        if wheel_speeds:
            fields["wheel_left"], fields["wheel_right"] = state.wheel_left, state.wheel_right
        return cls(**fields)


_MEASUREMENT_FIELDS = tuple(f.name for f in fields(Measurement))


@dataclass(frozen=True)
class Command:
    """A controller's output at one control instant (floats, or arrays (R,) for a batch).

    Attributes
    ----------
    v : float
        Speed along the heading, m/s.
    omega : float
        Turn rate, rad/s (CCW positive).
    wheel_left, wheel_right : float
        Wheel angular speeds for the controller's robot geometry, rad/s.
    a_t : float
        Tangential acceleration, m/s^2 (controllers without one report the
        change of ``v`` they command, or 0).
    a_x, a_y : float
        Outer-loop acceleration command, m/s^2 (0 where a controller has none).
    e_x, e_y : float
        Position error ``p - p_d`` at this instant, m.
    near_singular : bool
        The controller is near a singular configuration (flatness: ``u``
        within ``eps`` of 0).
    accel_limited, turn_rate_limited, speed_limited, wheel_limited : bool
        Which limit bound: ``a_max``, ``omega_max``, the speed bounds
        (``v_max``, or 0 in forward mode), ``wheel_speed_max``.
    held : bool
        The controller could not compute a command from its inputs and holds
        its speed without turning.
    reference_ended : bool
        The step is after the end of the reference's time span: the command
        stops the robot or holds the final point, as the controller's
        configuration says (:attr:`flatrack.core.law.ControllerConfig.at_end`).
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
    near_singular: bool = False
    accel_limited: bool = False
    turn_rate_limited: bool = False
    speed_limited: bool = False
    wheel_limited: bool = False
    held: bool = False
    reference_ended: bool = False

    @property
    def saturated(self):
        """Whether any limit bound (or the command is held)."""
        return (self.accel_limited | self.turn_rate_limited | self.speed_limited | self.wheel_limited
                | self.held)


def check_time(t, t_last) -> float:
    """``t`` as a float, refusing a non-finite time or one before the previous step (s)."""
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"step time must be finite, got {t}")
    if t_last is not None and t < t_last:
        raise ValueError(f"step time {t} s is before the previous step {t_last} s")
    return t


@runtime_checkable
class Controller(Protocol):
    """A trajectory tracking controller (the flatness tracker is the first implementation).

    Implementations validate their inputs before changing any state: a
    refused call (``ValueError``) leaves the controller exactly as it was.
    """

    #: Short name used in reports and tables.
    name: str

    def reset(self, t0: float = 0.0, u0: float = 0.0, *, robots: int | None = None) -> None:
        """Start over at time ``t0`` (s) moving at ``u0`` (m/s); ``robots`` for a batch."""

    def step(self, t: float, measurement: Measurement, *, outer_update=True) -> Command:
        """The command at time ``t`` (s) from ``measurement``.

        ``outer_update`` is for multi-rate loops: when false a controller with
        an outer loop keeps its last outer output and recomputes only its inner
        loop from the new measurement; controllers without that split ignore it.
        """

    @property
    def speed_state(self):
        """The controller's internal speed (m/s) after the last step (its command if it has none)."""
