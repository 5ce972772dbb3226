"""Pure pursuit on the time-indexed reference.

R. C. Coulter, "Implementation of the pure pursuit path tracking algorithm",
CMU-RI-TR-92-01, 1992: steer on the circular arc through the robot, tangent to
its heading, that reaches a goal point on the reference::

    kappa = 2 g_y / (g_x^2 + g_y^2),   omega = v kappa

with ``(g_x, g_y)`` the goal point in the robot frame. The goal is chosen

- ``lookahead = "distance"`` (default): the first reference point ahead of the
  current one, ``p_r(t + tau)`` with ``tau`` on a grid of ``samples`` times
  covering twice the look-ahead arc, that is at least ``L`` from the robot; ``L``
  scales with the reference speed as in Nav2's Regulated Pure Pursuit,
  ``L = clip(lookahead_time |v_r|, min_lookahead, max_lookahead)``;
- ``lookahead = "time"``: ``p_r(t + lookahead_time)``.

The speed follows the reference with a correction of the along-track error
(the reference is time-indexed, a pure path follower would fall behind):
``v = v_r + k_along e_x``, with ``e_x`` the robot-frame error of the current
reference point. As in Nav2's Regulated Pure Pursuit, a goal more than
``rotate_min_angle`` off the driving direction makes the robot turn on the spot
at ``rotate_omega`` towards it (``v = 0``) instead of driving the arc.
Defaults: Nav2 Regulated Pure Pursuit's (nav2_regulated_pure_pursuit_controller
parameters) ``lookahead_time = 1.5 s``, ``min_lookahead = 0.3 m``,
``max_lookahead = 0.9 m``, ``rotate_min_angle = 0.785 rad``,
``rotate_omega = 1.8 rad/s``; ``k_along = 1 1/s`` and ``samples = 40`` are
flatrack's (no published figure for a time-indexed reference).
"""

from __future__ import annotations

import numpy as np

from flatrack.control.common import OptionError, PoseTracker, frame_errors, wrap_angle
from flatrack.core.limits import MAX_PURSUIT_SAMPLES

__all__ = ["PurePursuitController"]

#: Look-ahead horizon (s) at most, whatever the reference speed.
MAX_HORIZON_S = 10.0


class PurePursuitController(PoseTracker):
    """Pure pursuit of a look-ahead point on the reference (see the module docstring)."""

    name = "pure_pursuit"
    DEFAULTS = {"lookahead": "distance", "lookahead_time": 1.5, "min_lookahead": 0.3, "max_lookahead": 0.9,
                "k_along": 1.0, "samples": 40, "rotate_min_angle": 0.785, "rotate_omega": 1.8}
    CHOICES = {"lookahead": ("distance", "time")}

    def _setup(self) -> None:
        self._positive("lookahead_time", "min_lookahead", "max_lookahead", "k_along", "samples",
                       "rotate_min_angle", "rotate_omega")
        o = self.options
        if o["max_lookahead"] < o["min_lookahead"]:
            raise ValueError("max_lookahead: must be >= min_lookahead")
        if o["samples"] > MAX_PURSUIT_SAMPLES:   # (R, samples) distances a step; the C twin's bound too
            raise OptionError("samples", f"must be <= {MAX_PURSUIT_SAMPLES}, got {o['samples']}")
        self.k_along = o["k_along"]

    def _goal(self, t: float, pose, x, y):
        """Goal point(s) on the reference, world frame, arrays (R,)."""
        o = self.options
        if o["lookahead"] == "time":
            ahead = self.reference.poses([t, t + o["lookahead_time"]])
            return np.full_like(x, ahead.x[1]), np.full_like(y, ahead.y[1])
        speed = abs(float(pose.v[0]))
        dist = min(max(o["lookahead_time"] * speed, o["min_lookahead"]), o["max_lookahead"])
        horizon = min(2.0 * dist / max(speed, 1e-3), MAX_HORIZON_S)
        ahead = self.reference.poses(t + horizon * np.arange(1, o["samples"] + 1) / o["samples"])
        far = np.hypot(ahead.x[None, :] - x[:, None], ahead.y[None, :] - y[:, None]) >= dist   # (R, samples)
        pick = np.where(far.any(axis=1), np.argmax(far, axis=1), o["samples"] - 1)
        return ahead.x[pick], ahead.y[pick]

    def _law(self, t, pose, x, y, theta):
        gx_w, gy_w = self._goal(t, pose, x, y)
        c, s = np.cos(theta), np.sin(theta)
        dx, dy = gx_w - x, gy_w - y
        gx, gy = c * dx + s * dy, -s * dx + c * dy
        d2 = gx * gx + gy * gy
        kappa = np.where(d2 > 1e-12, 2.0 * gy / np.where(d2 > 1e-12, d2, 1.0), 0.0)
        e_x, _, _ = frame_errors(x, y, theta, pose.x[0], pose.y[0], pose.theta[0])
        v_r = pose.v[0]
        v = v_r + self.k_along * e_x
        # Off the driving direction by more than the threshold: turn on the spot towards the goal.
        off = wrap_angle(np.arctan2(gy, gx) + (np.pi if v_r < 0 else 0.0))
        turn = (np.abs(off) > self.options["rotate_min_angle"]) & (d2 > 1e-12)
        omega = np.where(turn, np.copysign(self.options["rotate_omega"], off), v * kappa)
        return np.where(turn, 0.0, v), omega
