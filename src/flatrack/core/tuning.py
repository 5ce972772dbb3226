"""Closed-form predictions of the flatness tracker's transient, and the pole choice built on them.

Where no limit binds, each axis error ``e = p - p_d`` (m) of the flatness
tracker obeys ``e'' + kd e' + kp e = 0`` (PD) or ``e''' + kd e'' + kp e' +
ki e = 0`` (PID, the integral starting at 0, so ``e''(0) = -kd e'(0) - kp
e(0)``), whatever the reference. Everything the robot does is then known
before a run: its velocity is ``p_d' + e'``, its outer-loop acceleration
``p_d'' + e''``, and from these the speed ``u``, the turn rate ``omega``, the
tangential acceleration ``a_t`` and the wheel speeds (the linearising inner
loop is exact). This module evaluates those figures in closed form:

- :func:`error_derivatives`: ``e, e', e''`` on any time grid, from the poles
  (the solution ``sum c t^j exp(lambda t)``, its coefficients from the
  confluent Vandermonde system of the initial conditions);
- :func:`peak_error_acceleration`: ``max_{t >= 0} |e''(t)|`` (m/s^2), the
  outer loop's own share of the acceleration, at its true maximum (grid, then
  Brent's method on the bracketing interval);
- :func:`noise_std`: the steady-state error std per axis from white position
  noise (the H2 norm of ``E/N``, the ``W_f`` noise figure of ``flatrack
  analyze``, in closed form);
- :func:`delay_margin`: the largest loop delay (s) the loop tolerates, from
  the crossover frequencies and phase margins of ``L(s) = G(s) / s^2``;
- :func:`predict`: all of them for one robot, reference and initial state;
- :func:`tune_poles`: the fastest poles of a family whose predictions stay
  within the limits, the noise target and the delay margin, best for an
  objective.

Units are SI: m, s, rad, m/s, rad/s, m/s^2; positions and velocities in the
world frame; the turn rate CCW positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flatrack.core.gains import Gains

__all__ = ["FAMILIES", "OBJECTIVES", "family_gains", "error_derivatives", "peak_error_acceleration",
           "noise_std", "noise_h2", "delay_margin", "crossovers", "Prediction", "predict", "Candidate",
           "PoleChoice", "tune_poles", "constraints", "run_grid", "POLE_MERGE_RTOL", "A_MAX", "WorstCase", "worst_case",
           "spread_states", "CONVEX_FIGURES", "WORST_FIGURES"]

#: Gain families of :func:`family_gains`: ``double`` PD ``(s + a)^2``; ``pair`` PD ``(s + a)(s + ratio a)``;
#: ``triple`` PID ``(s + a)^3``; ``pid`` PID ``(s + a)(s + ratio a)(s + ratio^2 a)``.
FAMILIES = ("double", "pair", "triple", "pid")
#: What the tuner minimises: RMS of ``|e|`` (m), its integral (IAE, m s), the settling time (s), or the
#: control effort ``integral |a|^2 dt`` (m^2/s^3, the metric ``control_effort_m2_s3``).
OBJECTIVES = ("rms", "iae", "settling", "energy")
#: Fastest pole the tuner scans, 1/s: far beyond any robot's loop, and small enough that the gains' powers
#: (``a^3`` for PID) and the poles' roots stay finite.
A_MAX = 1e6
#: Poles closer than this (relative to the largest |pole|) are one repeated pole: the solution of
#: nearly repeated roots cancels catastrophically (np.roots splits a triple root by about 1e-5
#: relative), and merging them changes e(t) by about this fraction of |pole| t.
POLE_MERGE_RTOL = 1e-4


def family_gains(family: str, a: float, ratio: float = 2.0) -> Gains:
    """Gains of ``family`` (:data:`FAMILIES`) with slowest pole ``-a`` (1/s); ``ratio`` > 1 spaces distinct poles."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    if not (math.isfinite(a) and a > 0):
        raise ValueError(f"the pole a must be finite and > 0 (1/s), got {a!r}")
    if family in ("pair", "pid") and not (math.isfinite(ratio) and ratio > 1.0):
        raise ValueError(f"ratio must be finite and > 1, got {ratio!r}")
    powers = {"pair": 1, "pid": 2}.get(family, 0)
    # In logarithms (ratio^2 itself may overflow); beyond A_MAX the gains' powers overflow.
    fastest = math.exp(min(math.log(a) + powers * math.log(ratio), 700.0)) if powers else a
    if not fastest <= A_MAX:
        raise ValueError(f"the fastest pole of family {family}, a x ratio^{powers} = {fastest:.3g} 1/s, must be "
                         f"at most {A_MAX:g} 1/s (a = {a:g} 1/s, ratio {ratio:g})")
    if family == "double":
        return Gains.double_root(a)
    if family == "triple":
        return Gains.triple_root(a)
    if family == "pair":
        return Gains(kp=ratio * a * a, kd=(1.0 + ratio) * a)
    r = ratio
    # (s + a)(s + r a)(s + r^2 a), expanded.
    return Gains(kd=a * (1 + r + r * r), kp=a * a * (r + r * r + r ** 3), ki=a ** 3 * r ** 3)


def _modes(gains: Gains) -> list[tuple[complex, int]]:
    """The distinct poles of the error dynamics with their multiplicities (merged by :data:`POLE_MERGE_RTOL`)."""
    roots = list(np.roots(gains.characteristic).astype(complex))
    scale = max(abs(r) for r in roots)
    groups: list[list[complex]] = []
    for r in roots:
        for g in groups:
            if abs(r - g[0]) <= POLE_MERGE_RTOL * scale:
                g.append(r)
                break
        else:
            groups.append([r])
    return [(complex(np.mean(g)), len(g)) for g in groups]


def _basis_derivative(lam: complex, j: int, n: int, t: np.ndarray) -> np.ndarray:
    """The n-th derivative of ``t^j exp(lam t)`` at ``t`` (complex)."""
    out = np.zeros(t.shape, complex)
    ex = np.exp(lam * t)
    for i in range(min(n, j) + 1):
        coef = math.comb(n, i) * math.factorial(j) / math.factorial(j - i) * lam ** (n - i)
        out += coef * (t ** (j - i) if j - i else 1.0)
    return out * ex


def _initial_vector(gains: Gains, e0, de0) -> np.ndarray:
    e0, de0 = np.asarray(e0, float), np.asarray(de0, float)
    if gains.is_pid:
        return np.array([e0, de0, -gains.kd * de0 - gains.kp * e0])
    return np.array([e0, de0])


def _coefficients(gains: Gains, e0, de0):
    modes = _modes(gains)
    basis = [(lam, j) for lam, m in modes for j in range(m)]
    order = len(basis)
    vander = np.array([[complex(_basis_derivative(lam, j, n, np.zeros(1))[0]) for lam, j in basis]
                       for n in range(order)])
    coeffs = np.linalg.solve(vander, _initial_vector(gains, e0, de0).astype(complex))   # (order, 2)
    return basis, coeffs


def error_derivatives(gains: Gains, e0, de0, t, order: int = 2) -> np.ndarray:
    """The closed-form error and its derivatives, ``e^(k)(t)`` for k = 0..order, per axis.

    Parameters
    ----------
    gains : Gains
        PD or PID gains (any Hurwitz poles: repeated, distinct real, complex).
    e0, de0 : array_like, shape (2,)
        Initial error (m) and error rate (m/s) per axis (the PID integral starts at 0).
    t : array_like, shape (N,)
        Times from the start, s.
    order : int
        Highest derivative (0..3).

    Returns
    -------
    ndarray, shape (order + 1, N, 2)
        ``[k]`` in m/s^k.
    """
    return _evaluate(_coefficients(gains, e0, de0), t, order)


def _evaluate(solution, t, order: int) -> np.ndarray:
    """``e^(k)(t)``, k = 0..order, shape (order + 1, N, 2), from :func:`_coefficients`."""
    basis, coeffs = solution
    t = np.asarray(t, float)
    out = np.zeros((order + 1, len(t), 2))
    for n in range(order + 1):
        acc = np.zeros((len(t), 2), complex)
        for (lam, j), c in zip(basis, coeffs):
            acc += _basis_derivative(lam, j, n, t)[:, None] * c[None, :]
        out[n] = acc.real
    return out


#: Rounds of local refinement of a maximum or a crossing on a grid (each 1000 sub-intervals).
_ZOOMS = 3


def _horizon(gains: Gains) -> tuple[float, float]:
    """A time after which the transient is negligible (40 slowest time constants) and a grid step
    resolving the fastest mode (1/20 of its time scale), s."""
    poles = np.roots(gains.characteristic)
    return 40.0 / float(np.min(-poles.real)), 0.05 / float(np.max(np.abs(poles)))


def peak_error_acceleration(gains: Gains, e0, de0) -> tuple[float, float]:
    """``max_{t >= 0} |e''(t)|`` (m/s^2, the norm over both axes) and where it is (s).

    ``e''`` is the outer loop's acceleration beyond the reference's own (``a - p_d''``). The
    maximum is found on a grid of step 1/20 of the fastest mode's time scale over 40 slowest
    time constants (beyond them the transient is below ``exp(-40)`` of its start, times a
    polynomial), then refined on the two grid intervals around the best grid point by three zooms
    of 1000 sub-intervals each (the time to ``1e-8`` of a grid step, so the value to rounding):
    exact unless two separate maxima lie within one grid step's change of ``|e''|`` of each other.
    """
    solution = _coefficients(gains, e0, de0)
    t_end, step = _horizon(gains)
    t = np.linspace(0.0, t_end, int(math.ceil(t_end / step)) + 1)
    norm = np.hypot(*_evaluate(solution, t, 2)[2].T)
    k = int(np.argmax(norm))
    best_t, best = float(t[k]), float(norm[k])
    lo, hi = float(t[max(k - 1, 0)]), float(t[min(k + 1, len(t) - 1)])
    for _ in range(_ZOOMS):
        # Zoom on the bracketing intervals: each round narrows them by 1/500.
        fine = np.linspace(lo, hi, 1001)
        vals = np.hypot(*_evaluate(solution, fine, 2)[2].T)
        j = int(np.argmax(vals))
        if vals[j] > best:
            best_t, best = float(fine[j]), float(vals[j])
        lo, hi = float(fine[max(j - 1, 0)]), float(fine[min(j + 1, len(fine) - 1)])
    return best, best_t


def noise_h2(gains: Gains) -> float:
    """H2 norm (1/sqrt(s)) of ``E/N``, position noise to tracking error, per axis.

    With the velocity in the derivative term noise-free (the speed state), ``E/N = -(kp s + ki) /
    (s^3 + kd s^2 + kp s + ki)``; for PD ``-kp / (s^2 + kd s + kp)``. Their squared H2 norms are
    ``kp / (2 kd)`` and ``(kp^2 ki + ki^2 kd) / (2 ki (kp kd - ki))`` (the Astrom table for
    strictly proper second- and third-order systems). ``flatrack analyze`` computes the same figure
    from the state-space Lyapunov equation (``tests/test_tuning.py`` compares them).
    """
    kp, kd, ki = gains.kp, gains.kd, gains.ki
    if not gains.is_pid:
        return math.sqrt(kp / (2.0 * kd))
    return math.sqrt((kp * kp * ki + ki * ki * kd) / (2.0 * ki * (kp * kd - ki)))


def noise_std(gains: Gains, position_noise_std: float, rate_hz: float) -> float:
    """Steady-state error std per axis (m) from white position fixes of std ``position_noise_std`` (m) at
    ``rate_hz`` (Hz): ``H2 sigma / sqrt(rate)``.

    Sampled white noise of variance ``sigma^2`` at ``rate`` is continuous white noise of two-sided
    density ``sigma^2 / rate`` as seen by a loop much slower than ``rate`` (the figure ``flatrack
    analyze`` prints).
    """
    return noise_h2(gains) * position_noise_std / math.sqrt(rate_hz)


def crossovers(gains: Gains) -> list[tuple[float, float]]:
    """The gain crossovers of the open loop ``L(s) = (kd s + kp) / s^2`` (PID: ``(kd s^2 + kp s + ki) / s^3``):
    ``(omega_c in rad/s, phase margin in rad, in [0, 2 pi))`` for each ``|L(i omega_c)| = 1``.

    ``|N(i w)|^2 = w^(2k)`` is a polynomial in ``x = w^2`` (k = 2 PD, 3 PID); its positive real roots are
    the crossovers.
    """
    kp, kd, ki = gains.kp, gains.kd, gains.ki
    if gains.is_pid:
        # |ki - kd w^2 + i kp w|^2 = w^6
        poly, k = [1.0, -kd * kd, -(kp * kp - 2.0 * kd * ki), -ki * ki], 3
    else:
        poly, k = [1.0, -kd * kd, -kp * kp], 2
    out = []
    for x in np.roots(poly):
        if abs(x.imag) > 1e-9 * max(1.0, abs(x)) or x.real <= 0:
            continue
        w = math.sqrt(x.real)
        s = 1j * w
        loop = (kd * s * s + kp * s + ki) / s ** 3 if gains.is_pid else (kd * s + kp) / s ** 2
        out.append((w, float((math.pi + np.angle(loop)) % (2.0 * math.pi))))
    return sorted(out)


def delay_margin(gains: Gains) -> float:
    """The largest pure delay (s) in the loop (on the measurement) that keeps it stable:
    ``min PM / omega_c`` over the crossovers (:func:`crossovers`).

    For the double root ``a``: ``omega_c = a sqrt(2 + sqrt 5)``, ``PM = atan(2 omega_c / a)``,
    so the margin is ``0.647 / a``.
    """
    return min((pm / w for w, pm in crossovers(gains)), default=math.inf)


@dataclass(frozen=True)
class Prediction:
    """The closed-form figures of one gain choice for one run (where no limit binds, they are the run's).

    Attributes
    ----------
    gains : Gains
    peak_error_accel_m_s2 : float
        ``max_{t >= 0} |e''|``, m/s^2 (:func:`peak_error_acceleration`).
    peak_accel_m_s2 : float
        Peak of the commanded outer-loop acceleration ``|p_d'' + e''|`` over the run, m/s^2.
    peak_tangential_accel_m_s2 : float
        Peak ``|a_t|``, m/s^2.
    peak_speed_m_s : float
        Peak ``|u|``, m/s.
    speed_bound_m_s : float
        ``max |p_d'| + max |e'|``, m/s: a bound on the speed that needs no grid of the sum.
    min_speed_m_s : float
        Lowest signed speed ``u``, m/s (below 0 the robot would reverse).
    peak_turn_rate_rad_s : float
        Peak ``|omega|``, rad/s.
    peak_wheel_speed_rad_s : float
        Peak wheel angular speed, rad/s.
    rms_error_m, iae_m_s : float
        RMS of ``|e|`` over the run (m) and its integral (m s), trapezoid rule on the grid.
    settling_time_s : float or None
        Last time ``|e|`` leaves the band (s, the crossing located on the closed form); None: not within the run.
    control_effort_m2_s3 : float
        ``integral |p_d'' + e''|^2 dt`` over the run.
    noise_std_m : float or None
        Steady-state error std per axis from position noise, m (None: no noise given).
    delay_margin_s : float
        :func:`delay_margin`, s.
    grid_step_s : float
        Step of the grid the run figures were evaluated on, s.
    """

    gains: Gains
    peak_error_accel_m_s2: float
    peak_accel_m_s2: float
    peak_tangential_accel_m_s2: float
    peak_speed_m_s: float
    speed_bound_m_s: float
    min_speed_m_s: float
    peak_turn_rate_rad_s: float
    peak_wheel_speed_rad_s: float
    rms_error_m: float
    iae_m_s: float
    settling_time_s: float | None
    control_effort_m2_s3: float
    noise_std_m: float | None
    delay_margin_s: float
    grid_step_s: float

    def objective(self, name: str) -> float:
        """The value the tuner minimises for objective ``name`` (:data:`OBJECTIVES`)."""
        if name == "rms":
            return self.rms_error_m
        if name == "iae":
            return self.iae_m_s
        if name == "settling":
            return math.inf if self.settling_time_s is None else self.settling_time_s
        if name == "energy":
            return self.control_effort_m2_s3
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {name!r}")

    def as_dict(self) -> dict:
        """Plain JSON values (gains as kp, kd, ki)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "gains"}
        out.update(kp=self.gains.kp, kd=self.gains.kd, ki=self.gains.ki)
        return out


def run_grid(duration: float, gains: Gains, step: float | None = None) -> np.ndarray:
    """The grid (s) the run figures are evaluated on: step the smaller of ``step`` and 1/20 of the fastest
    mode's time scale, at most 200001 points."""
    fine = _horizon(gains)[1]
    h = fine if step is None else min(step, fine)
    n = int(min(math.ceil(duration / h), 200000)) + 1
    return np.linspace(0.0, duration, n)


def _initial_errors(ref, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``e(0)`` (m) and ``e'(0)`` (m/s) of initial states ``(x, y, theta, u)`` (S, 4) on the reference ``ref``."""
    e0 = states[:, :2] - ref[0][:, 0][None, :]
    de0 = states[:, 3:4] * np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], axis=1) - ref[1][:, 0][None, :]
    return e0, de0


def _superpose(unit: np.ndarray, e0: np.ndarray, de0: np.ndarray) -> np.ndarray:
    """``e^(k)`` of S initial errors, shape (order + 1, S, N, 2), from the unit responses ``unit`` (order + 1, N, 2).

    ``unit[..., 0]`` is the response to ``e(0) = 1, e'(0) = 0`` and ``unit[..., 1]`` to ``e(0) = 0, e'(0) = 1``
    (:func:`error_derivatives` of ``(1, 0), (0, 1)``): the error is linear in ``(e(0), e'(0))``, per axis.
    """
    phi, psi = (np.ascontiguousarray(unit[..., j])[:, None, :, None] for j in (0, 1))
    return phi * e0[None, :, None, :] + psi * de0[None, :, None, :]


def _motion(t, ref, err, theta0, config) -> dict[str, np.ndarray]:
    """The run figures of S initial states at once (each of shape (S,), units of :class:`Prediction`).

    ``ref``: the reference's derivatives, (3, 2, N); ``err``: the errors', (3, S, N, 2); ``theta0``: the
    initial headings, (S,) rad. Also ``enorm``, ``|e|`` on the grid, (S, N).
    """
    vel = ref[1].T[None] + err[1]
    acc = ref[2].T[None] + err[2]
    speed = np.hypot(vel[..., 0], vel[..., 1])
    # Signed speed: u keeps its sign while the velocity turns smoothly, and changes it where the
    # velocity reverses between two samples (through u = 0).
    dots = np.einsum("snj,snj->sn", vel[:, 1:], vel[:, :-1])
    heading0 = np.stack([np.cos(theta0), np.sin(theta0)], axis=-1)
    first = np.where((speed[:, 0] > 0)[:, None], vel[:, 0], vel[:, min(1, vel.shape[1] - 1)])
    sign0 = np.where(np.einsum("sj,sj->s", first, heading0) < 0, -1.0, 1.0)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=1)
    sign = sign0[:, None] * np.concatenate([np.ones((len(sign0), 1)), flips], axis=1)
    u = sign * speed
    eps = config.eps
    safe = np.where(np.abs(u) > eps, u, np.where(u < 0, -eps, eps))
    a_t = np.einsum("snj,snj->sn", acc, vel) / np.where(speed > 0, speed, 1.0) * sign
    omega = (vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]) / (safe * safe)
    wl, wr = config.robot.wheel_speeds(u, omega)
    enorm = np.hypot(err[0][..., 0], err[0][..., 1])
    duration = float(t[-1] - t[0]) if len(t) > 1 else 1.0
    return {"peak_accel_m_s2": np.max(np.hypot(acc[..., 0], acc[..., 1]), axis=1),
            "peak_tangential_accel_m_s2": np.max(np.abs(a_t), axis=1),
            "peak_speed_m_s": np.max(speed, axis=1),
            "speed_bound_m_s": np.max(np.hypot(*ref[1])) + np.max(np.hypot(err[1][..., 0], err[1][..., 1]), axis=1),
            "min_speed_m_s": np.min(u, axis=1),
            "peak_turn_rate_rad_s": np.max(np.abs(omega), axis=1),
            "peak_wheel_speed_rad_s": np.maximum(np.max(np.abs(wl), axis=1), np.max(np.abs(wr), axis=1)),
            "rms_error_m": np.sqrt(_trapz_rows(enorm ** 2, t) / duration),
            "iae_m_s": _trapz_rows(enorm, t),
            "control_effort_m2_s3": _trapz_rows(acc[..., 0] ** 2 + acc[..., 1] ** 2, t),
            "enorm": enorm}


def _trapz_rows(y, t) -> np.ndarray:
    """The trapezoid rule along the last axis of ``y`` (S, N) on the grid ``t`` (N,)."""
    return np.sum(0.5 * (y[:, 1:] + y[:, :-1]) * np.diff(t)[None, :], axis=1)


def predict(gains: Gains, trajectory, config, initial, duration: float, *, settling_band: float = 0.01,
            noise: tuple[float, float] | None = None, step: float | None = None) -> Prediction:
    """The closed-form figures of a run of ``duration`` s.

    Parameters
    ----------
    gains : Gains
    trajectory : flatrack.core.trajectories.Trajectory
        The reference, from t = 0.
    config : flatrack.core.law.ControllerConfig
        Robot geometry (wheel speeds) and the direction rule (the speed bounds).
    initial : tuple (x, y, theta, u)
        Initial position (m), heading (rad) and speed state (m/s, clipped to the speed bounds as the
        controller does).
    duration : float
        Length of the run, s.
    settling_band : float
        Band of the settling time, m.
    noise : (std, rate_hz) or None
        White position noise: std (m) of the fixes and their rate (Hz).
    step : float, optional
        Largest grid step, s (the run's output step, say); finer where the poles need it.
    """
    x0, y0, th0, u0 = (float(v) for v in initial)
    lo, hi = config.u_bounds
    state = np.array([[x0, y0, th0, min(max(u0, lo), hi)]])
    t = run_grid(duration, gains, step)
    ref = trajectory.derivatives(t, 2)                       # (3, 2, N)
    e0, de0 = _initial_errors(ref, state)
    err = error_derivatives(gains, e0[0], de0[0], t, 2)      # (3, N, 2)
    run = {k: v[0] for k, v in _motion(t, ref, err[:, None], state[:, 2], config).items()}
    peak_e2, _ = peak_error_acceleration(gains, e0[0], de0[0])
    return Prediction(
        gains=gains, peak_error_accel_m_s2=peak_e2,
        **{k: float(run[k]) for k in _RUN_FIGURES},
        settling_time_s=_settling(gains, e0[0], de0[0], t, run["enorm"], settling_band),
        noise_std_m=None if noise is None else noise_std(gains, *noise),
        delay_margin_s=delay_margin(gains), grid_step_s=float(t[1] - t[0]) if len(t) > 1 else 0.0)


#: The figures of :func:`_motion` that are fields of :class:`Prediction`.
_RUN_FIGURES = ("peak_accel_m_s2", "peak_tangential_accel_m_s2", "peak_speed_m_s", "speed_bound_m_s",
                "min_speed_m_s", "peak_turn_rate_rad_s", "peak_wheel_speed_rad_s", "rms_error_m", "iae_m_s",
                "control_effort_m2_s3")


def _settling(gains, e0, de0, t, enorm, band) -> float | None:
    """The last time |e| crosses ``band`` downwards (s, to 1e-12 of a grid step); None if it ends outside."""
    outside = np.nonzero(enorm > band)[0]
    if len(outside) == 0:
        return 0.0
    k = int(outside[-1])
    if k == len(t) - 1:
        return None
    lo, hi = float(t[k]), float(t[k + 1])
    solution = _coefficients(gains, e0, de0)
    for _ in range(_ZOOMS + 1):
        # The last sub-interval where |e| > band, narrowed by 1/1000 per round.
        fine = np.linspace(lo, hi, 1001)
        above = np.nonzero(np.hypot(*_evaluate(solution, fine, 0)[0].T) > band)[0]
        j = int(above[-1]) if len(above) else 0
        lo, hi = float(fine[j]), float(fine[min(j + 1, len(fine) - 1)])
    return hi


# ----------------------------------------------------------------------- the worst case over a distribution

#: Figures whose worst case over a covered box of initial states its extreme states bound
#: (:meth:`flatrack.core.initial_error.InitialErrorSpread.extreme_states`): norms of affine maps of
#: ``(e(0), e'(0))`` at each time, so convex; their peak over time is a maximum of convex functions.
CONVEX_FIGURES = ("peak_error_accel_m_s2", "peak_accel_m_s2", "peak_speed_m_s", "speed_bound_m_s")
#: Every figure :func:`worst_case` takes the worst of: the largest, the least for ``min_speed_m_s``, the
#: latest for ``settling_time_s``. Those beyond :data:`CONVEX_FIGURES` are not convex in the initial state.
WORST_FIGURES = CONVEX_FIGURES + ("peak_tangential_accel_m_s2", "min_speed_m_s", "peak_turn_rate_rad_s",
                                  "peak_wheel_speed_rad_s", "settling_time_s")
#: Grid values (states x samples) evaluated at once by :func:`worst_case` (bounds its memory to ~100 MB).
_CHUNK_VALUES = 500_000


@dataclass(frozen=True)
class WorstCase:
    """The worst of each figure over a set of initial states, and where it is.

    Attributes
    ----------
    figures : dict
        :data:`WORST_FIGURES` -> value (units of :class:`Prediction`); ``settling_time_s`` None if a state
        does not settle within the run.
    states : dict
        The same names -> the initial state ``(x, y, theta, u)`` (m, m, rad, m/s) of the worst value.
    extreme_count, draw_count : int
        States from the covered box's extreme points and from the draws (the nominal state among them).
    """

    figures: dict
    states: dict
    extreme_count: int
    draw_count: int


def _grid_settling(enorm: np.ndarray, t: np.ndarray, band: float) -> np.ndarray:
    """Per row of ``enorm`` (S, N): the grid time after its last sample outside ``band``, s (inf: still outside)."""
    outside = enorm > band
    last = np.where(outside.any(axis=1), outside.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
    return np.where(last < 0, 0.0, np.where(last >= len(t) - 1, np.inf, t[np.minimum(last + 1, len(t) - 1)]))


def _peak_error_accel_rows(gains: Gains, e0: np.ndarray, de0: np.ndarray) -> np.ndarray:
    """``max |e''|`` per initial error on :func:`peak_error_acceleration`'s grid (no refinement), m/s^2, (S,)."""
    t_end, step = _horizon(gains)
    th = np.linspace(0.0, t_end, int(math.ceil(t_end / step)) + 1)
    unit = error_derivatives(gains, (1.0, 0.0), (0.0, 1.0), th, 2)[2:3]
    chunk = max(1, _CHUNK_VALUES // len(th))
    out = [np.max(np.hypot(*np.moveaxis(_superpose(unit, e0[i:i + chunk], de0[i:i + chunk])[0], -1, 0)), axis=1)
           for i in range(0, len(e0), chunk)]
    return np.concatenate(out)


def worst_case(gains: Gains, trajectory, config, extreme: np.ndarray, draws: np.ndarray, duration: float, *,
               settling_band: float = 0.01, step: float | None = None) -> WorstCase:
    """The worst of each :data:`WORST_FIGURES` over the initial states ``extreme`` and ``draws`` (closed form).

    The error is linear in ``(e(0), e'(0))`` (``e = phi e(0) + psi e'(0)`` per axis, from the two unit
    responses), so every state costs a few vector operations on the run's grid rather than a
    prediction of its own. For the :data:`CONVEX_FIGURES` the worst over ``extreme`` (a covered box's
    extreme states) bounds the worst over the whole box: the peak of the norm of a linear map over a
    convex polytope is attained at a vertex, and the heading's arc is enclosed in a polygon (see
    :mod:`flatrack.core.initial_error`). The turn rate, the tangential acceleration, the wheel speeds,
    the lowest speed and the settling time are not convex in the initial state; their worst is over
    the same states plus ``draws``, a check and not a bound. The peak of ``|e''|`` and the settling time
    are refined (as :func:`predict` does) at the state where the grid puts the worst.

    Parameters
    ----------
    gains, trajectory, config, duration, settling_band, step
        As :func:`predict`.
    extreme, draws : ndarray, shape (S, 4)
        Initial states ``(x, y, theta, u)``, m, m, rad, m/s, taken as they are (the caller clips the
        draws' speed to the controller's bounds; the arc's polygon corners lie beyond the speed ends).
    """
    states = np.concatenate([np.reshape(extreme, (-1, 4)), np.reshape(draws, (-1, 4))]).astype(float)
    if not len(states):
        raise ValueError("worst_case needs at least one initial state")
    t = run_grid(duration, gains, step)
    ref = trajectory.derivatives(t, 2)
    e0, de0 = _initial_errors(ref, states)
    unit = error_derivatives(gains, (1.0, 0.0), (0.0, 1.0), t, 2)
    chunk = max(1, _CHUNK_VALUES // len(t))
    rows: dict[str, list] = {k: [] for k in _RUN_FIGURES + ("settling_time_s",)}
    for i in range(0, len(states), chunk):
        run = _motion(t, ref, _superpose(unit, e0[i:i + chunk], de0[i:i + chunk]), states[i:i + chunk, 2], config)
        for k in _RUN_FIGURES:
            rows[k].append(run[k])
        rows["settling_time_s"].append(_grid_settling(run["enorm"], t, settling_band))
    per = {k: np.concatenate(v) for k, v in rows.items()}
    per["peak_error_accel_m_s2"] = _peak_error_accel_rows(gains, e0, de0)
    figures, where = {}, {}
    for name in WORST_FIGURES:
        j = int(np.argmin(per[name]) if name == "min_speed_m_s" else np.argmax(per[name]))
        figures[name], where[name] = float(per[name][j]), tuple(float(v) for v in states[j])
        if name == "peak_error_accel_m_s2":
            figures[name] = max(figures[name], peak_error_acceleration(gains, e0[j], de0[j])[0])
        elif name == "settling_time_s" and math.isfinite(figures[name]):
            enorm = np.hypot(*error_derivatives(gains, e0[j], de0[j], t, 0)[0].T)
            figures[name] = _settling(gains, e0[j], de0[j], t, enorm, settling_band)
        elif name == "settling_time_s":
            figures[name] = None
    return WorstCase(figures=figures, states=where, extreme_count=len(np.reshape(extreme, (-1, 4))),
                     draw_count=len(np.reshape(draws, (-1, 4))))


def spread_states(spread, initial, config) -> tuple[np.ndarray, np.ndarray]:
    """The states a distribution of the initial error is checked on: its extreme states and its draws.

    ``spread``: a :class:`flatrack.core.initial_error.InitialErrorSpread` about ``initial`` ``(x, y,
    theta, u)``. The draws start with the nominal state; their speed is clipped to the controller's
    bounds as the controller clips it.
    """
    lo, hi = config.u_bounds
    nominal = np.array(initial, float)
    draws = np.concatenate([nominal[None, :], spread.draws(nominal)])
    draws[:, 3] = np.clip(draws[:, 3], lo, hi)
    return spread.extreme_states(nominal, (lo, hi)), draws


# ------------------------------------------------------------------------------------------ the tuner


@dataclass(frozen=True)
class Candidate:
    """One pole of the scan.

    Attributes
    ----------
    a : float
        The slowest pole's magnitude, 1/s.
    prediction : Prediction
        Its closed-form figures.
    failed : tuple of str
        The constraints it fails (names of :func:`constraints`; empty if none).
    worst : WorstCase or None
        With a distribution of the initial error: the worst of each figure over it, on which the
        constraints are checked (the objective stays the nominal state's).
    """

    a: float
    prediction: Prediction
    failed: tuple[str, ...]
    worst: WorstCase | None = None

    @property
    def feasible(self) -> bool:
        """Whether every constraint holds."""
        return not self.failed


@dataclass(frozen=True)
class PoleChoice:
    """What :func:`tune_poles` chose.

    Attributes
    ----------
    a : float
        The slowest pole's magnitude, 1/s.
    gains : Gains
    prediction : Prediction
    binding : str
        The constraint that stops faster (or, for ``energy``, slower) poles: a name of
        :func:`constraints`, ``"objective"`` (the optimum is inside the feasible range) or
        ``"search range"`` (the end of the scanned range).
    objective : str
    family : str
    ratio : float
    scan : list of Candidate
        The scanned poles in increasing order (for plots and reports).
    bounds : dict
        Each constraint's limit, by name.
    worst : WorstCase or None
        The chosen pole's worst case over the distribution of the initial error (None without one).
    """

    a: float
    gains: Gains
    prediction: Prediction
    binding: str
    objective: str
    family: str
    ratio: float
    scan: list = field(repr=False, default_factory=list)
    bounds: dict = field(default_factory=dict)
    worst: WorstCase | None = None


def constraints(pred: Prediction, limits, *, direction: str, delay_s: float, noise_target: float | None,
                settle_by: float | None, headroom: float) -> dict[str, tuple[float, float]]:
    """Each constraint's ``(predicted value, bound)``; it holds when value <= bound.

    The limits are shrunk by ``headroom`` (a fraction) so that a choice on a limit's edge is not
    clipped by the rounding of the run; the delay margin must exceed twice the loop delay (a delay
    of half the margin leaves the loop well damped), expressed as ``2 delay / margin <= 1``.
    """
    k = 1.0 - headroom
    out = {"a_max": (pred.peak_tangential_accel_m_s2, k * limits.a_max),
           "v_max": (pred.peak_speed_m_s, k * limits.v_max),
           "omega_max": (pred.peak_turn_rate_rad_s, k * limits.omega_max),
           "wheel_speed_max": (pred.peak_wheel_speed_rad_s, k * limits.wheel_speed_max),
           "delay": (2.0 * delay_s / pred.delay_margin_s, 1.0)}
    if direction == "forward":
        out["forward"] = (-pred.min_speed_m_s, 0.0)
    if noise_target is not None and pred.noise_std_m is not None:
        out["noise"] = (pred.noise_std_m, noise_target)
    if settle_by is not None:
        out["settling"] = (math.inf if pred.settling_time_s is None else pred.settling_time_s, settle_by)
    return out


def _failed(cons: dict) -> tuple[str, ...]:
    """The names of the :func:`constraints` whose value is not within its bound (a NaN value fails)."""
    return tuple(k for k, (v, b) in cons.items() if not v <= b)


def _score(c: Candidate, objective: str) -> float:
    """The candidate's predicted ``objective`` (m, m s, s or m^2/s^3; see :meth:`Prediction.objective`)."""
    return c.prediction.objective(objective)


def _checked_range(objective: str, a_range, points, headroom: float) -> tuple[float, float]:
    """The scanned range ``(lo, hi)`` of the pole ``a``, 1/s, once the search's arguments are checked."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    lo_a, hi_a = (float(v) for v in a_range)
    if not (0 < lo_a < hi_a <= A_MAX):
        raise ValueError(f"a_range must be 0 < lo < hi <= {A_MAX:g} (1/s), got {a_range!r}")
    if isinstance(points, bool) or not isinstance(points, int) or points < 3:
        raise ValueError(f"points must be a whole number >= 3, got {points!r}")
    if not 0.0 <= headroom < 0.5:
        raise ValueError(f"headroom must be in [0, 0.5), got {headroom!r}")
    return lo_a, hi_a


def _pole_evaluator(family: str, ratio: float, predict_args: tuple, predict_kw: dict, constraint_kw: dict,
                    bounds: dict, states=None):
    """The map from a pole ``a`` (1/s) to its :class:`Candidate`, recording each constraint's bound in ``bounds``.

    With ``states`` (extreme states, draws: :func:`spread_states`) the constraints are checked on the
    worst case over them. The nominal state is among the draws, so the worst case fails whatever the
    nominal prediction fails: a pole failing there is not checked further (its worst case is None).
    """
    from dataclasses import replace  # noqa: PLC0415

    trajectory, config, _, duration = predict_args
    limits = config.limits
    worst_kw = {k: predict_kw[k] for k in ("settling_band", "step")}

    def evaluate(a: float) -> Candidate:
        gains = family_gains(family, a, ratio)
        pred = predict(gains, *predict_args, **predict_kw)
        cons = constraints(pred, limits, **constraint_kw)
        bounds.update({k: b for k, (_, b) in cons.items()})
        failed = _failed(cons)
        if states is None or failed:
            return Candidate(a, pred, failed)
        worst = worst_case(gains, trajectory, config, *states, duration, **worst_kw)
        cons = constraints(replace(pred, **worst.figures), limits, **constraint_kw)
        return Candidate(a, pred, _failed(cons), worst)

    return evaluate


def _best_scanned(scan: list, objective: str, where: str) -> int:
    """Index in ``scan`` of the best feasible pole for ``objective``; ``where`` names the scan in the error."""
    feasible = [i for i, c in enumerate(scan) if c.feasible]
    if not feasible:
        fails = min(scan, key=lambda c: len(c.failed)).failed
        raise ValueError(f"no pole {where} meets the constraints ({', '.join(fails)} fail(s) at every pole)")
    # Ties (a settling time of 0, say) go to the slower pole for energy and the faster one otherwise.
    return min(feasible, key=lambda i: (_score(scan[i], objective), i if objective == "energy" else -i))


def _refine_to_edge(evaluate, scan: list, k: int, neighbours: list, infeasible: list,
                    objective: str) -> tuple[Candidate, str]:
    """The pole (1/s) bisected from scan point ``k`` to 1e-6 of a failing neighbour's edge, and what binds there."""
    # Of two infeasible neighbours, towards the side the objective improves on: faster poles, slower
    # ones for energy.
    j = infeasible[0] if len(infeasible) == 1 else (k + 1 if objective != "energy" else k - 1)
    good, bad = scan[k], scan[j]
    while abs(bad.a - good.a) > 1e-6 * good.a:
        mid = evaluate(math.sqrt(good.a * bad.a))
        good, bad = (mid, bad) if mid.feasible else (good, mid)
    if _score(good, objective) <= _score(scan[k], objective):
        return good, bad.failed[0]
    # The edge scores worse than the scan point, which is then an interior optimum unless no neighbour is feasible.
    return scan[k], ("objective" if len(infeasible) < len(neighbours) else bad.failed[0])


def _refine_between(evaluate, best: Candidate, lo_a: float, hi_a: float, objective: str) -> Candidate:
    """Brent's minimiser of ``objective`` for ``a`` in ``(lo_a, hi_a)`` (1/s) if feasible and better, else ``best``."""
    from scipy.optimize import minimize_scalar  # noqa: PLC0415

    seen: dict[float, Candidate] = {}

    def cost(x: float) -> float:
        seen[float(x)] = c = evaluate(math.exp(x))
        return _score(c, objective)

    res = minimize_scalar(cost, bounds=(math.log(lo_a), math.log(hi_a)), method="bounded", options={"xatol": 1e-6})
    cand = seen.get(float(res.x)) or evaluate(math.exp(res.x))
    return cand if cand.feasible and _score(cand, objective) < _score(best, objective) else best


def _refine(evaluate, scan: list, k: int, objective: str) -> tuple[Candidate, str]:
    """The best pole near scan point ``k`` and what binds it: a constraint, ``objective`` or ``search range``."""
    neighbours = [j for j in (k - 1, k + 1) if 0 <= j < len(scan)]
    infeasible = [j for j in neighbours if not scan[j].feasible]
    if infeasible:
        return _refine_to_edge(evaluate, scan, k, neighbours, infeasible, objective)
    if len(neighbours) == 1:
        # The best feasible pole is an end of the range, its neighbour feasible: nothing beyond was scanned.
        return scan[k], "search range"
    return _refine_between(evaluate, scan[k], scan[k - 1].a, scan[k + 1].a, objective), "objective"


def tune_poles(trajectory, config, initial, duration: float, *, objective: str = "rms", family: str = "double",
               ratio: float = 2.0, a_range: tuple[float, float] = (0.05, 50.0), points: int = 97,
               settling_band: float = 0.01, noise: tuple[float, float] | None = None,
               noise_target: float | None = None, delay_s: float = 0.0, settle_by: float | None = None,
               headroom: float = 0.01, step: float | None = None, spread=None) -> PoleChoice:
    """The best pole ``a`` of a gain family for ``objective`` among those whose predictions keep every constraint.

    The poles are scanned on ``points`` log-spaced values of ``a_range`` (1/s); the best feasible
    scan point is then refined: towards the neighbour that is better but infeasible, by bisection on
    feasibility (to 1e-6 relative: the choice sits on the binding constraint's edge); between two
    feasible neighbours, by Brent's method on the objective.

    ``energy`` alone would choose the slowest pole; it is minimised subject to settling into
    ``settling_band`` by ``settle_by`` s (default: half the run), the paper's rule "the slowest rate that
    meets the accuracy needed".

    Parameters
    ----------
    trajectory, config, initial, duration, settling_band, noise, step
        As :func:`predict`.
    objective : {"rms", "iae", "settling", "energy"}
    family : {"double", "pair", "triple", "pid"}
        :func:`family_gains`; ``ratio`` spaces the distinct poles.
    noise_target : float, optional
        Largest steady-state error std per axis from the position noise ``noise``, m.
    delay_s : float
        The loop's delay (sensor latency plus one control period), s.
    settle_by : float, optional
        Latest settling time, s (a constraint for every objective when given).
    headroom : float
        Fraction of each limit kept in reserve, in [0, 0.5).
    spread : InitialErrorSpread, optional
        A stated distribution of the initial error about ``initial``
        (:class:`flatrack.core.initial_error.InitialErrorSpread`): every constraint is then checked on the
        worst case over it (:func:`worst_case` on :func:`spread_states`), the objective on ``initial``.

    Raises
    ------
    ValueError
        An unknown objective or family, a bad range, or no scanned pole meets the constraints (the
        message names the constraint that fails at the most permissive pole).
    """
    lo_a, hi_a = _checked_range(objective, a_range, points, headroom)
    if objective == "energy" and settle_by is None:
        settle_by = duration / 2.0
    family_gains(family, hi_a, ratio)            # checks family, ratio and the fastest pole first
    bounds: dict = {}
    evaluate = _pole_evaluator(family, ratio, (trajectory, config, initial, duration),
                               {"settling_band": settling_band, "noise": noise, "step": step},
                               {"direction": config.direction, "delay_s": delay_s, "noise_target": noise_target,
                                "settle_by": settle_by, "headroom": headroom}, bounds,
                               None if spread is None else spread_states(spread, initial, config))
    scan = [evaluate(float(a)) for a in np.geomspace(lo_a, hi_a, points)]
    k = _best_scanned(scan, objective, f"a in [{lo_a:g}, {hi_a:g}] 1/s of family {family}")
    best, binding = _refine(evaluate, scan, k, objective)
    return PoleChoice(a=best.a, gains=best.prediction.gains, prediction=best.prediction, binding=binding,
                      objective=objective, family=family, ratio=ratio, scan=scan, bounds=bounds, worst=best.worst)
