"""Robot models: wheel level, unicycle kinematics and its dynamic extension.

World frame: x, y in m; heading ``theta`` in rad, counter-clockwise positive
from the x axis; ``omega > 0`` turns left (counter-clockwise).

- Wheel level (paper eq. 37, 39): ``v = r (phi_R' + phi_L') / 2``,
  ``omega = r (phi_R' - phi_L') / d`` with wheel radius ``r`` and track width
  ``d`` (distance between the wheels).
- Unicycle (eq. 38): ``x' = v cos theta, y' = v sin theta, theta' = omega``.
- System Q, the class I dynamic extension (eq. 40): state ``(x, y, theta, u)``
  (the order used everywhere in flatrack; the paper writes ``(x, y, u, theta)``)
  with ``u' = a_t``; the commanded speed is ``v = u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DifferentialDrive", "ROBOT_PRESETS", "unicycle_derivative", "system_q_derivative"]

#: Documented robot geometries for :meth:`DifferentialDrive.preset` (and ``[robot] preset``):
#: name -> (wheel radius m, track width m, source).
ROBOT_PRESETS = {
    "turtlebot3_burger": (0.033, 0.160, "ROBOTIS TurtleBot3 Burger description (turtlebot3_description, "
                                        "Apache-2.0): wheel radius 0.033 m, wheels at y = +-0.080 m; "
                                        "limits 0.22 m/s, 2.84 rad/s"),
    "paper_cases": (0.05, 0.26, "the geometry flatrack assumes for the paper's cases (the paper gives none; "
                                "it affects only the wheel speeds reported and the wheel-speed limit)"),
}


@dataclass(frozen=True)
class DifferentialDrive:
    """Geometry of a differential-drive robot (both figures required: none is assumed).

    Attributes
    ----------
    wheel_radius : float
        Wheel radius ``r``, m (> 0).
    track_width : float
        Distance ``d`` between the two wheel contact points, m (> 0).
    """

    wheel_radius: float
    track_width: float

    @classmethod
    def preset(cls, name: str) -> "DifferentialDrive":
        """A documented robot of :data:`ROBOT_PRESETS` (``"turtlebot3_burger"``, ``"paper_cases"``)."""
        if name not in ROBOT_PRESETS:
            raise ValueError(f"unknown robot preset {name!r}; known: {', '.join(ROBOT_PRESETS)}")
        radius, track, _ = ROBOT_PRESETS[name]
        return cls(radius, track)

    def __post_init__(self):
        if not (math.isfinite(self.wheel_radius) and self.wheel_radius > 0):
            raise ValueError(f"wheel_radius must be finite and > 0, got {self.wheel_radius}")
        if not (math.isfinite(self.track_width) and self.track_width > 0):
            raise ValueError(f"track_width must be finite and > 0, got {self.track_width}")

    def wheel_speeds(self, v, omega):
        """Wheel angular speeds ``(phi_L', phi_R')`` in rad/s from ``v`` (m/s), ``omega`` (rad/s)."""
        half = 0.5 * self.track_width
        return (np.subtract(v, omega * half) / self.wheel_radius,
                np.add(v, omega * half) / self.wheel_radius)

    def body_speeds(self, wheel_left, wheel_right):
        """``(v, omega)`` in m/s, rad/s from wheel angular speeds in rad/s."""
        r = self.wheel_radius
        return (0.5 * r * np.add(wheel_right, wheel_left),
                r * np.subtract(wheel_right, wheel_left) / self.track_width)


def unicycle_derivative(state, v, omega) -> np.ndarray:
    """Unicycle right-hand side.

    Parameters
    ----------
    state : array_like, shape (3,) or (3, N)
        ``(x, y, theta)`` in m, m, rad.
    v, omega : float or array
        Speed along the heading (m/s) and turn rate (rad/s, CCW positive).

    Returns
    -------
    ndarray, shape like ``state``: ``(x', y', theta')``.
    """
    theta = np.asarray(state)[2]
    return np.array([v * np.cos(theta), v * np.sin(theta), omega + 0.0 * theta])


def system_q_derivative(state, a_t, omega) -> np.ndarray:
    """Right-hand side of system Q, state ``(x, y, theta, u)``, input ``(a_t, omega)``."""
    x, y, theta, u = state
    return np.array([u * np.cos(theta), u * np.sin(theta), omega + 0.0 * theta, a_t + 0.0 * u])
