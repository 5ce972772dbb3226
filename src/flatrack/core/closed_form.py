"""Closed-form tracking error of the linearised loop (paper eq. 56-63).

With the inner loop exact and no limit active, each axis error ``e = p - p_d``
obeys ``e'' + kd e' + kp e = 0`` (PD) or ``e''' + kd e'' + kp e' + ki e = 0``
(PID, integral starting at 0), for any initial state. For the double root
``kd = 2a, kp = a^2``: ``e(t) = (C1 t + C2) exp(-a t)``, ``C2 = e(0)``,
``C1 = a e(0) + e'(0)``.
"""

from __future__ import annotations

import math

import numpy as np

from flatrack.core.gains import Gains

__all__ = ["initial_error", "closed_form_error", "closed_form_error_expm"]


def initial_error(p0, theta0: float, u0: float, ref0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Initial error ``e(0)`` (m) and its rate ``e'(0) = u0 (cos th0, sin th0) - p_d'(0)`` (m/s).

    ``ref0`` has shape (>=2, 2): reference position and velocity at t = 0.
    """
    e0 = np.asarray(p0, float) - ref0[0]
    de0 = u0 * np.array([math.cos(theta0), math.sin(theta0)]) - ref0[1]
    return e0, de0


def closed_form_error(gains: Gains, e0, de0, t) -> np.ndarray:
    """Error ``e(t)`` of each axis from the explicit solution.

    Parameters
    ----------
    gains : Gains
        PD gains use the explicit forms (double, distinct real, or complex
        roots); PID gains use :func:`closed_form_error_expm`.
    e0, de0 : array_like, shape (2,)
        Initial error (m) and error rate (m/s) per axis.
    t : array_like, shape (N,)
        Times in s (from 0).

    Returns
    -------
    ndarray, shape (N, 2), in m.
    """
    if gains.is_pid:
        return closed_form_error_expm(gains, e0, de0, t)
    # Axis by axis on the contiguous time grid, in place: the exponentials are shared by both axes and
    # no temporary of the grid's size is made per operation (the same operations, so the same bits).
    t = np.ascontiguousarray(t, dtype=float)
    e0 = [float(v) for v in np.asarray(e0, float)]
    de0 = [float(v) for v in np.asarray(de0, float)]
    out = np.empty((2, len(t)))
    kd, kp = gains.kd, gains.kp
    disc = kd * kd - 4.0 * kp
    scale = max(kd * kd, abs(kp), 1e-300)
    if abs(disc) <= 1e-12 * scale:
        a = 0.5 * kd
        decay = np.multiply(t, -a)
        np.exp(decay, out=decay)
        for i in range(2):  # ((a e0 + de0) t + e0) exp(-a t)
            row = np.multiply(t, a * e0[i] + de0[i], out=out[i])
            row += e0[i]
            row *= decay
        return out.T
    if disc > 0:
        root = math.sqrt(disc)
        l1, l2 = 0.5 * (-kd + root), 0.5 * (-kd - root)
        x1, x2 = np.exp(np.multiply(t, l1)), np.exp(np.multiply(t, l2))
        for i in range(2):  # c1 exp(l1 t) + c2 exp(l2 t)
            row = np.multiply(x1, (de0[i] - l2 * e0[i]) / (l1 - l2), out=out[i])
            row += np.multiply(x2, (l1 * e0[i] - de0[i]) / (l1 - l2), out=x1 if i == 1 else None)
        return out.T
    sigma, wd = -0.5 * kd, 0.5 * math.sqrt(-disc)
    envelope, cos, sin = np.exp(np.multiply(t, sigma)), np.cos(np.multiply(t, wd)), np.sin(np.multiply(t, wd))
    for i in range(2):  # exp(sigma t) (e0 cos(wd t) + (de0 - sigma e0) / wd sin(wd t))
        row = np.multiply(cos, e0[i], out=out[i])
        row += np.multiply(sin, (de0[i] - sigma * e0[i]) / wd, out=sin if i == 1 else None)
        row *= envelope
    return out.T


def closed_form_error_expm(gains: Gains, e0, de0, t) -> np.ndarray:
    """Error ``e(t)`` from the matrix exponential of the companion form (PD or PID).

    Independent of :func:`closed_form_error`; the PID integral starts at 0.
    The state is propagated from one time to the next with ``expm(A dt)``,
    computed once per distinct step (a uniform grid needs one matrix
    exponential), so the cost is linear in ``len(t)``.
    """
    from scipy.linalg import expm  # noqa: PLC0415 (keeps `import flatrack` light)

    t = np.asarray(t, float)
    if gains.is_pid:
        a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-gains.ki, -gains.kp, -gains.kd]])
        state = np.array([[0.0, 0.0], np.asarray(e0, float), np.asarray(de0, float)])
        row = 1
    else:
        a = np.array([[0.0, 1.0], [-gains.kp, -gains.kd]])
        state = np.array([np.asarray(e0, float), np.asarray(de0, float)])
        row = 0
    out = np.empty((len(t), 2))
    cache: dict[float, np.ndarray] = {}
    t_prev = 0.0
    for k, tk in enumerate(t):
        step = float(tk - t_prev)
        key = round(step, 12)
        if key not in cache:
            cache[key] = expm(a * step)
        state = cache[key] @ state
        out[k] = state[row]
        t_prev = float(tk)
    return out
