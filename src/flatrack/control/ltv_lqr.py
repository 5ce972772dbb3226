"""The linear time-varying unicycle LQR (WPILib's ``LTVUnicycleController``).

The error of the reference pose in the robot frame ``e = (e_x, e_y, e_th)``
(:func:`flatrack.control.common.frame_errors`) obeys, linearised about the
reference speed ``v`` and a zero heading error (WPILib's derivation, "Controls
Engineering in FRC", theorem 8.9.1)::

    e' = A e + B u,   A = [[0, 0, 0], [0, 0, v], [0, 0, 0]],   B = [[1, 0], [0, 0], [0, 1]]

discretised exactly at the loop period ``dt`` (``A`` is nilpotent:
``A_d = I + A dt``, ``B_d = B dt + A B dt^2 / 2``, the zero-order hold of
``expm([[A, B], [0, 0]] dt)``). ``S`` solves the discrete algebraic Riccati
equation of ``(A_d, B_d, Q, R)`` (by the structure-preserving doubling
algorithm, :func:`solve_dare`, quadratically convergent; a few hundred
microseconds for this 3-state model where a general solver takes milliseconds)
and ``K = (B_d' S B_d + R)^-1 B_d' S A_d``;
the command is ``v = v_r + K[0] e``, ``omega = omega_r + K[1] e``.

Defaults (WPILib): Bryson's rule ``Q = diag(1 / q_i^2)``, ``R = diag(1 / r_i^2)``
from the tolerances ``q = (0.0625 m, 0.125 m, 2 rad)`` and
``r = (1 m/s, 2 rad/s)``. The gains are scheduled on ``v_r`` through a table at
multiples of ``table_step = 0.01 m/s``, linearly interpolated (WPILib's lookup
table of 2022-2024; the table is filled on demand here), with ``|v| < 1e-4 m/s``
replaced by ``1e-4 m/s`` where the Riccati equation is ill-conditioned.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from flatrack.control.common import OptionError, PoseTracker, frame_errors

__all__ = ["LTVUnicycleController", "discrete_model", "lqr_gain", "solve_dare"]

#: Below this reference speed (m/s) the model uses it instead (the Riccati equation is ill-conditioned at 0).
MIN_SPEED = 1e-4
#: Range of the option ``table_step``, m/s: finer than 1 mm/s schedules nothing the interpolation misses,
#: and the C twin's table would outgrow :data:`~flatrack.core.limits.MAX_GAIN_TABLE` at a few m/s; coarser
#: than 10 m/s interpolates across the whole speed range (and ``1e300`` overflows the model).
TABLE_STEP_RANGE = (1e-3, 10.0)


def discrete_model(v: float, dt: float):
    """``(A_d, B_d)`` of the robot-frame error model at speed ``v`` (m/s), zero-order hold over ``dt`` (s)."""
    a = np.zeros((3, 3))
    a[1, 2] = v
    b = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    return np.eye(3) + a * dt, b * dt + a @ b * (0.5 * dt * dt)


def solve_dare(a, b, q, r, *, tol: float = 1e-13, max_iter: int = 100) -> np.ndarray:
    """The stabilising solution ``S`` of ``S = A'SA - A'SB (R + B'SB)^-1 B'SA + Q``.

    Structure-preserving doubling (E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, C.-S. Wang,
    "Structure-preserving algorithms for periodic discrete-time algebraic Riccati
    equations", Int. J. Control 77(8), 2004): ``A_0 = A``, ``G_0 = B R^-1 B'``,
    ``H_0 = Q``; ``W = (I + G H)^-1``, ``A <- A W A``, ``G <- G + A W G A'``,
    ``H <- H + A' H W A``; ``H`` converges to ``S``.

    Raises
    ------
    ValueError
        No convergence within ``max_iter`` doublings (not stabilisable or detectable).
    """
    g = b @ np.linalg.solve(r, b.T)
    h = np.array(q, float)
    a = np.array(a, float)
    eye = np.eye(len(a))
    for _ in range(max_iter):
        w = np.linalg.inv(eye + g @ h)
        aw = a @ w
        h_next = h + a.T @ h @ w @ a
        g = g + aw @ g @ a.T
        a = aw @ a
        if np.max(np.abs(h_next - h)) <= tol * np.max(np.abs(h_next)):
            return 0.5 * (h_next + h_next.T)
        h = h_next
    raise ValueError("the Riccati equation did not converge")


@functools.lru_cache(maxsize=4096)
def lqr_gain(v: float, q: tuple, r: tuple, dt: float) -> np.ndarray:
    """The (2, 3) LQR gain at reference speed ``v`` (m/s) for tolerances ``q``, ``r`` and period ``dt`` (s)."""
    if abs(v) < MIN_SPEED:
        v = MIN_SPEED
    ad, bd = discrete_model(v, dt)
    qm, rm = np.diag([1.0 / x ** 2 for x in q]), np.diag([1.0 / x ** 2 for x in r])
    s = solve_dare(ad, bd, qm, rm)
    gain = np.linalg.solve(bd.T @ s @ bd + rm, bd.T @ s @ ad)
    gain.setflags(write=False)
    return gain


class LTVUnicycleController(PoseTracker):
    """The LTV unicycle LQR (see the module docstring).

    Options: ``q_tolerances`` (m, m, rad), ``r_tolerances`` (m/s, rad/s), ``table_step`` (m/s).
    """

    name = "ltv_lqr"
    DEFAULTS = {"q_tolerances": (0.0625, 0.125, 2.0), "r_tolerances": (1.0, 2.0), "table_step": 0.01}

    def _setup(self) -> None:
        self._positive("q_tolerances", "r_tolerances", "table_step")
        lo, hi = TABLE_STEP_RANGE
        if not lo <= self.options["table_step"] <= hi:
            raise OptionError("table_step", f"must be in [{lo:g}, {hi:g}] m/s, got {self.options['table_step']:g}")
        self.q, self.r = self.options["q_tolerances"], self.options["r_tolerances"]
        self.table_step = self.options["table_step"]

    def gain(self, v: float) -> np.ndarray:
        """The scheduled (2, 3) gain at reference speed ``v`` (m/s), interpolated in the table."""
        h = self.table_step
        pos = v / h
        lo = math.floor(pos)
        frac = pos - lo
        k_lo = lqr_gain(round(lo * h, 12), self.q, self.r, self.dt)
        if frac == 0.0:
            return k_lo
        k_hi = lqr_gain(round((lo + 1) * h, 12), self.q, self.r, self.dt)
        return (1.0 - frac) * k_lo + frac * k_hi

    def _law(self, t, pose, x, y, theta):
        e = np.stack(frame_errors(x, y, theta, pose.x[0], pose.y[0], pose.theta[0]))   # (3, R)
        u = self.gain(float(pose.v[0])) @ e
        return pose.v[0] + u[0], pose.omega[0] + u[1]
