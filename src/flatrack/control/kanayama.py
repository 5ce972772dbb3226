"""Kanayama et al. (1990): the Lyapunov-based pose tracker in the robot frame.

Y. Kanayama, Y. Kimura, F. Miyazaki, T. Noguchi, "A stable tracking control
method for an autonomous mobile robot", Proc. IEEE ICRA 1990, pp. 384-389.
With the reference pose in the robot frame (:func:`flatrack.control.common.frame_errors`)::

    v     = v_r cos(e_th) + K_x e_x
    omega = omega_r + v_r (K_y e_y + K_th sin(e_th))

Defaults: the paper's ``K_x = 10 1/s``, ``K_y = 64 1/m^2``, ``K_th = 16 1/m``
(``K_th = 2 sqrt(K_y)``, critical damping of the linearised error).
While the reference is driven backwards (``v_r < 0``, bidirectional scenarios)
the heading term uses ``|v_r|``: the paper's Lyapunov function
``K_y (e_x^2 + e_y^2) / 2 + (1 - cos e_th)`` then still decreases, and for
``v_r >= 0`` the law is the published one.
"""

from __future__ import annotations

import numpy as np

from flatrack.control.common import PoseTracker, frame_errors

__all__ = ["KanayamaController"]


class KanayamaController(PoseTracker):
    """Kanayama's tracking law (see the module docstring); options ``k_x`` (1/s), ``k_y`` (1/m^2), ``k_th`` (1/m)."""

    name = "kanayama"
    DEFAULTS = {"k_x": 10.0, "k_y": 64.0, "k_th": 16.0}

    def _setup(self) -> None:
        self._positive("k_x", "k_y", "k_th")
        self.k_x, self.k_y, self.k_th = (self.options[k] for k in ("k_x", "k_y", "k_th"))

    def _law(self, t, pose, x, y, theta):
        e_x, e_y, e_th = frame_errors(x, y, theta, pose.x[0], pose.y[0], pose.theta[0])
        v_r, w_r = pose.v[0], pose.omega[0]
        v = v_r * np.cos(e_th) + self.k_x * e_x
        omega = w_r + v_r * self.k_y * e_y + abs(v_r) * self.k_th * np.sin(e_th)
        return v, omega
