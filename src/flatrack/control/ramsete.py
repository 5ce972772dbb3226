"""Ramsete: the nonlinear pose feedback of Samson's family, in the form WPILib shipped.

A. De Luca, G. Oriolo, M. Vendittelli, "Control of wheeled mobile robots: an
experimental overview", in *RAMSETE: Articulated and Mobile Robotics for
Services and Technologies*, LNCIS 270, Springer 2001 (the nonlinear feedback
with the gain schedule after C. Samson, 1993); the law and its defaults as in
WPILib's ``RamseteController`` (wpimath, 2020-2025, deprecated there in 2025 in
favour of the LTV unicycle controller)::

    k     = 2 zeta sqrt(omega_r^2 + b v_r^2)
    v     = v_r cos(e_th) + k e_x
    omega = omega_r + k e_th + b v_r sinc(e_th) e_y

with the robot-frame errors of :func:`flatrack.control.common.frame_errors`
and ``sinc(x) = sin(x) / x``. Defaults (WPILib's, "well-tested to produce
desirable results"): ``b = 2 rad^2/m^2``, ``zeta = 0.7 1/rad``.
"""

from __future__ import annotations

import numpy as np

from flatrack.control.common import PoseTracker, frame_errors

__all__ = ["RamseteController", "sinc"]


def sinc(x):
    """``sin(x) / x`` (1 at 0), floats or arrays."""
    x = np.asarray(x, float)
    small = np.abs(x) < 1e-9
    return np.where(small, 1.0 - x * x / 6.0, np.sin(x) / np.where(small, 1.0, x))


class RamseteController(PoseTracker):
    """The Ramsete law (see the module docstring); options ``b`` (rad^2/m^2) and ``zeta`` (1/rad)."""

    name = "ramsete"
    DEFAULTS = {"b": 2.0, "zeta": 0.7}

    def _setup(self) -> None:
        self._positive("b", "zeta")
        self.b, self.zeta = self.options["b"], self.options["zeta"]

    def _law(self, t, pose, x, y, theta):
        e_x, e_y, e_th = frame_errors(x, y, theta, pose.x[0], pose.y[0], pose.theta[0])
        v_r, w_r = pose.v[0], pose.omega[0]
        k = 2.0 * self.zeta * np.sqrt(w_r * w_r + self.b * v_r * v_r)
        v = v_r * np.cos(e_th) + k * e_x
        omega = w_r + k * e_th + self.b * v_r * sinc(e_th) * e_y
        return v, omega
