"""Linear analysis of the outer loops: stability, the disturbance filter, noise, and model mismatch.

With the inner loop exact each axis of the flat output is the double
integrator ``p'' = a + d``, measured as ``y = p + n``; an outer loop is then a
linear system from the disturbance ``d`` (m/s^2) and the position noise ``n``
(m) to the tracking error ``e = p - p_d`` (m). :func:`outer_loop_system`
builds it with python-control for

- **PD / PID** (the law's own loop): ``a = p_d'' - kd (v - p_d') - kp (y - p_d) - ki int(y - p_d)``,
  the velocity ``v`` being the speed state along the heading (no noise in the
  nominal model);
- **with the disturbance observer** (:mod:`flatrack.control.observer`,
  continuous form: all ``order + 2`` poles at ``-omega_o``, gains
  ``binom(n, k) omega_o^k``): ``v_hat`` in the derivative term and ``- d_hat``.

For each loop :func:`analyse_loop` gives Criterion 1 (every closed-loop pole
in the open left half plane; with the observer the poles are the PD/PID ones
and the observer's, by separation), Criterion 2 (the disturbance filter
``W_f = E/D`` has gain below 1 at every frequency; for PD/PID
``W_f = 1 / (s^2 + G(s))`` and the criterion is
:meth:`flatrack.core.gains.Gains.disturbance_margin` > 1), the peak and H2
norm of ``E/N``, and the steady-state error of a wheel-radius error. Its figures
come from the loop's exact transfer functions (rational arithmetic on the
matrices, see "exact transfer functions" below and docs/robust.md section 4):
floating point loses the leading terms of these loops, whose coefficients span
many decades.

**Wheel-radius error.** If the true radius is ``(1 + delta)`` times the
nominal one, a robot at the true speed ``V`` on a path turning at ``Omega``
has the speed state ``u = V / (1 + delta)`` and the commanded turn rate
``Omega / (1 + delta)``. The law without observer sees the velocity error
``w = V delta / (1 + delta)`` along the track in its derivative term and the
normal acceleration disturbance ``d_n = V Omega (1 - 1 / (1 + delta)^2)``;
both rotate with the path, so the error is the phasor
``|W_f(i Omega)| |kd w + i d_n|``. On a straight line (``Omega = 0``) this is
the familiar ``kd V delta / ((1 + delta) kp)``. With the observer the
velocity is estimated, only ``d_n`` acts: ``|E/D(i Omega)| |d_n|``, zero on a
line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache

import numpy as np

from flatrack.control.observer import ObserverConfig
from flatrack.core.gains import Gains
from flatrack.errors import FlatrackError

__all__ = ["frequency_response", "OuterLoop", "LoopAnalysis", "outer_loop_system", "analyse_loop", "observer_poles_gains",
           "wheel_radius_error", "todays_formula", "standard_loops", "loop_transfer_functions", "loop_frequencies",
           "AnalysisAccuracyError",
           "FREQUENCIES", "RESPONSE_RTOL"]

#: Frequency grid of the peak gains and the Bode plots, rad/s.
FREQUENCIES = np.geomspace(1e-3, 1e3, 2001)
#: Relative accuracy guaranteed for every point of a frequency response: where the rounding bound of
#: the floating-point evaluation exceeds it, the point is evaluated again with mpmath at the precision
#: the bound asks for.
RESPONSE_RTOL = 1e-10


#: Entries of ``LoopAnalysis.extra`` that :meth:`LoopAnalysis.as_dict` leaves out (objects and arrays).
_NOT_WRITTEN = ("transfer_functions", "frequency_response", "frequencies")


class AnalysisAccuracyError(FlatrackError):
    """A figure of the loop analysis that floating point cannot represent (a coefficient beyond the
    float range): the analysis says so instead of printing a wrong number."""


@dataclass(frozen=True)
class OuterLoop:
    """An outer loop to analyse: PD/PID gains, optionally with the disturbance observer.

    Attributes
    ----------
    name : str
        A label for reports.
    gains : Gains
        PD or PID gains (:meth:`Gains.unchecked` for a loop that fails Criterion 1).
    observer : ObserverConfig or None
        The disturbance observer added to the loop, if any.
    """

    name: str
    gains: Gains
    observer: ObserverConfig | None = None


@dataclass
class LoopAnalysis:
    """The figures of one outer loop (SI units; frequencies rad/s).

    Attributes
    ----------
    loop : OuterLoop
        The loop analysed.
    poles : ndarray
        Closed-loop poles, 1/s.
    hurwitz : bool
        Criterion 1: every pole in the open left half plane (a flag).
    disturbance_peak : float
        Largest ``|E/D(i w)|`` over :data:`FREQUENCIES`, s^2 (m per m/s^2).
    disturbance_peak_frequency : float
        Where it is, rad/s.
    noise_peak : float
        Largest ``|E/N(i w)|``, dimensionless (m per m).
    noise_h2 : float
        H2 norm of ``E/N``, 1/sqrt(s) (inf if not Hurwitz).
    dc_disturbance : float
        ``E/D`` at ``s = 0``, s^2.
    mismatch_error_m : float or None
        Predicted steady error of a wheel-radius mismatch, m (None: not asked for).
    extra : dict
        Further figures by name (the mismatch case); ``transfer_functions`` (python-control),
        ``frequencies`` (the loop's grid, rad/s, (F,)) and ``frequency_response`` ((2, F): E/D, E/N on it).
    """

    loop: OuterLoop
    poles: np.ndarray
    hurwitz: bool
    disturbance_peak: float
    disturbance_peak_frequency: float
    noise_peak: float
    noise_h2: float
    dc_disturbance: float
    mismatch_error_m: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def criterion2(self) -> bool:
        """Criterion 2: the disturbance filter's gain is below 1 at every frequency."""
        return self.disturbance_peak < 1.0

    @property
    def disturbance_margin(self) -> float:
        """``1 / max |W_f|``: the project's Criterion-2 margin (> 1 when it holds)."""
        return 1.0 / self.disturbance_peak

    def as_dict(self) -> dict:
        """The figures as plain JSON values (what ``flatrack analyze`` writes)."""
        return {"name": self.loop.name, "kp": self.loop.gains.kp, "kd": self.loop.gains.kd, "ki": self.loop.gains.ki,
                "observer": None if self.loop.observer is None else
                {"bandwidth": self.loop.observer.bandwidth, "order": self.loop.observer.order},
                "poles": [[float(p.real), float(p.imag)] for p in self.poles], "criterion1_hurwitz": self.hurwitz,
                "criterion2_holds": self.criterion2, "disturbance_peak": self.disturbance_peak,
                "disturbance_peak_frequency_rad_s": self.disturbance_peak_frequency,
                "disturbance_margin": self.disturbance_margin, "dc_disturbance_s2": self.dc_disturbance,
                "noise_peak": self.noise_peak, "noise_h2_per_sqrt_s": self.noise_h2,
                "wheel_radius_error_m": self.mismatch_error_m,
                **{k: v for k, v in self.extra.items() if k not in _NOT_WRITTEN}}


def observer_poles_gains(observer: ObserverConfig) -> np.ndarray:
    """The continuous observer gains ``l_k = binom(n, k) omega_o^k``, k = 1..n (all poles at -omega_o)."""
    n = observer.states
    return np.array([math.comb(n, k) * observer.bandwidth ** k for k in range(1, n + 1)])


def _matrices(loop: OuterLoop):
    """State-space matrices (A, B, C) with inputs (d, n) and output e, per axis."""
    g = loop.gains
    pid = g.is_pid
    n_obs = 0 if loop.observer is None else loop.observer.states
    size = 2 + (1 if pid else 0) + n_obs
    a_mat, b_mat = np.zeros((size, size)), np.zeros((size, 2))
    p, v, z, o = 0, 1, 2, 2 + (1 if pid else 0)
    # Acceleration command a = coefficients . state + gain_n * n.
    command = np.zeros(size)
    command_n = -g.kp
    command[p] = -g.kp
    if pid:
        command[z] = -g.ki
        a_mat[z, p], b_mat[z, 1] = 1.0, 1.0               # z' = y = p + n
    if n_obs:
        command[o + 1] = -g.kd                            # v_hat
        command[o + 2] = -1.0                             # - d_hat
    else:
        command[v] = -g.kd                                # the (noise-free) velocity of the nominal model
    a_mat[p, v] = 1.0
    a_mat[v] = command
    b_mat[v] = (1.0, command_n)                           # v' = a + d
    if n_obs:
        gains = observer_poles_gains(loop.observer)
        for i in range(n_obs):
            # xi_hat' = chain xi_hat + e_v a + L (y - p_hat)
            if i + 1 < n_obs:
                a_mat[o + i, o + i + 1] += 1.0
            a_mat[o + i, p] += gains[i]
            a_mat[o + i, o] -= gains[i]
            b_mat[o + i, 1] += gains[i]
        a_mat[o + 1] += command
        b_mat[o + 1, 1] += command_n
    c_mat = np.zeros((1, size))
    c_mat[0, p] = 1.0
    return a_mat, b_mat, c_mat


def outer_loop_system(loop: OuterLoop):
    """The closed loop of one axis as a python-control ``StateSpace``: inputs (d, n), output e."""
    from flatrack.extras import require  # noqa: PLC0415

    ct = require("control", feature="the loop analysis")  # python-control only where the analysis runs

    a_mat, b_mat, c_mat = _matrices(loop)
    return ct.ss(a_mat, b_mat, c_mat, np.zeros((1, 2)), inputs=["d", "n"], outputs=["e"])


def wheel_radius_error(loop: OuterLoop, frequency_response, delta: float, speed: float, path_rate: float) -> float:
    """Predicted steady-state error (m) of a relative wheel-radius error ``delta`` at ``speed`` (m/s)
    on a path turning at ``path_rate`` (rad/s); ``frequency_response(s)`` is ``E/D`` at ``s``."""
    w = speed * delta / (1.0 + delta)
    d_n = speed * path_rate * (1.0 - 1.0 / (1.0 + delta) ** 2)
    gain = frequency_response(1j * abs(path_rate))
    forcing = complex(0.0, d_n) if loop.observer is not None else complex(loop.gains.kd * w, d_n)
    return float(abs(gain) * abs(forcing))


def todays_formula(gains, speed: float, delta: float) -> float:
    """``kd V delta / kp`` (m): the along-track error the PD law settles at under a relative wheel-radius
    error ``delta`` at the reference speed ``V`` (m/s), to first order in ``delta`` on a straight path."""
    return gains.kd * speed * delta / gains.kp


def frequency_response(loop: OuterLoop, s) -> np.ndarray:
    """``C (s I - A)^-1 B`` of the loop at the complex frequencies ``s`` (shape (F,)): shape (F, 2), the
    columns E/D (s^2) and E/N, each point to :data:`RESPONSE_RTOL` relative (from the exact transfer
    functions, :func:`loop_transfer_functions`). ``tests/test_analysis.py`` compares them with python-control's
    ``StateSpace`` evaluation (:func:`outer_loop_system`) and with mpmath."""
    tfs = _exact_loop(loop)[1]
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    return np.stack([_evaluate(*tfs[name], s) for name in ("disturbance", "noise")], axis=1)


@lru_cache(maxsize=64)
def _exact_loop(loop: OuterLoop) -> tuple[list, dict]:
    """The exact characteristic polynomial of the loop and its transfer functions E/D and E/N as
    ``(numerator, monic denominator)`` with their common factors cancelled (Fractions)."""
    a_mat, b_mat, c_mat = _exact_matrices(loop)
    char, numerators = _char_and_numerators(a_mat, b_mat, c_mat[0])
    tfs = {}
    for name, num in zip(("disturbance", "noise"), numerators):
        common = _gcd(num, char) if num else list(char)
        num, den = _divmod(num, common)[0], _divmod(char, common)[0]
        tfs[name] = ([c / den[0] for c in num], [c / den[0] for c in den])
    return char, tfs


def loop_transfer_functions(loop: OuterLoop) -> dict:
    """E/D and E/N of the loop, exactly cancelled (a minimal realisation), as float coefficient arrays
    (highest power first): ``{"disturbance": (num, den), "noise": (num, den)}``, ``den`` monic.

    Every coefficient is the nearest float to the exact one; each denominator's degree is the number of
    closed-loop poles less the cancelled ones, checked. :class:`AnalysisAccuracyError` if a coefficient
    is beyond the float range.
    """
    char, tfs = _exact_loop(loop)
    out = {}
    for name, (num, den) in tfs.items():
        what = f"{loop.name}: E/{'D' if name == 'disturbance' else 'N'}"
        num_f, den_f = _float_poly(num, what), _float_poly(den, what)
        if len(den_f) > len(char) or den_f[0] != 1.0:
            raise AnalysisAccuracyError(f"{what}: the denominator lost its leading term")
        out[name] = (num_f, den_f)
    return out


def _float_poly(p, what: str) -> np.ndarray:
    """Exact coefficients rounded to floats, each checked finite (a zero polynomial is ``[0.0]``)."""
    values = np.array([float(c) if abs(c) < 1e308 else math.inf for c in p] or [0.0])
    if not np.all(np.isfinite(values)):
        raise AnalysisAccuracyError(f"{what}: a coefficient is beyond the floating-point range; the analysis "
                                    "cannot print it")
    return values


def _evaluate(num, den, s: np.ndarray) -> np.ndarray:
    """``N(s) / D(s)`` at ``s`` to :data:`RESPONSE_RTOL`: Horner in floats where its rounding bound
    (``2 deg eps sum |c_k| |s|^k`` against ``|p(s)|``) allows, else mpmath at the digits the bound needs."""
    num_f, den_f = np.array([float(c) for c in num] or [0.0]), np.array([float(c) for c in den])
    values, bounds = [], []
    for p in (num_f, den_f):
        values.append(np.polyval(p, s))
        bounds.append(4.0 * len(p) * np.finfo(float).eps * np.polyval(np.abs(p), np.abs(s)))
    bad = ~((bounds[0] <= RESPONSE_RTOL * np.abs(values[0])) & (bounds[1] <= RESPONSE_RTOL * np.abs(values[1])))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = values[0] / values[1]
    for k in np.flatnonzero(bad):
        out[k] = _evaluate_mp(num, den, complex(s[k]), max(bounds[0][k], bounds[1][k]))
    return out


def _evaluate_mp(num, den, s: complex, bound: float) -> complex:
    """``N(s) / D(s)`` with mpmath: 30 digits more than the float rounding bound ``bound`` would lose."""
    import mpmath  # noqa: PLC0415 (a SymPy dependency; only where floats cannot guarantee the figure)

    lost = max(0.0, math.log10(max(bound, 1e-300)) + 16.0) if bound > 0 else 0.0
    with mpmath.workdps(int(30 + lost)):
        z = mpmath.mpc(s.real, s.imag)
        value = lambda p: mpmath.polyval([mpmath.mpf(c.numerator) / c.denominator for c in p], z)  # noqa: E731
        top, bottom = (value(num) if num else mpmath.mpc(0)), value(den)
        return complex(top / bottom) if bottom != 0 else complex(math.inf)


def _poles(char) -> np.ndarray:
    """The roots of the exact characteristic polynomial: each square-free factor's roots (simple, hence
    well conditioned) by mpmath at 30 digits, repeated by their multiplicity; shape (n,)."""
    import mpmath  # noqa: PLC0415

    roots = []
    with mpmath.workdps(30):
        for factor, multiplicity in _square_free(char):
            coeffs = [mpmath.mpf(c.numerator) / c.denominator for c in factor]
            if len(factor) == 2:
                found = [complex(-coeffs[1] / coeffs[0])]
            else:
                try:
                    found = [complex(r) for r in mpmath.polyroots(coeffs, maxsteps=200, extraprec=60)]
                except mpmath.libmp.NoConvergence:
                    raise AnalysisAccuracyError(f"the roots of a factor of degree {len(factor) - 1} of the "
                                                "characteristic polynomial did not converge") from None
            roots += found * multiplicity
    if len(roots) != len(char) - 1:
        raise AnalysisAccuracyError(f"{len(roots)} poles found for a characteristic polynomial of degree "
                                    f"{len(char) - 1}")
    return np.array(roots, dtype=complex)


def analyse_loop(loop: OuterLoop, *, delta: float | None = None, speed: float = 0.0,
                 path_rate: float = 0.0, transfer_functions: bool = True) -> LoopAnalysis:
    """Criterion 1 and 2, the noise figures and (with ``delta``) the wheel-radius error of one loop.

    Every figure comes from the loop's exact transfer functions (:func:`_exact_loop`): Criterion 1 by
    the Routh test on the exact characteristic polynomial, the poles from its square-free factors, the
    frequency response on :data:`FREQUENCIES` to :data:`RESPONSE_RTOL`, the DC gain and the H2 norm
    exactly (a result that is not finite or, for the squared norm, not positive raises
    :class:`AnalysisAccuracyError`: never a clamped number). ``transfer_functions`` adds E/D and E/N as
    python-control transfer functions in ``extra["transfer_functions"]``.
    """
    char, tfs = _exact_loop(loop)
    coefficients = loop_transfer_functions(loop)                  # the checked float forms
    poles = _poles(char)
    hurwitz = _routh_hurwitz(char)
    if hurwitz != bool(np.all(poles.real < 0)):
        raise AnalysisAccuracyError(f"{loop.name}: the poles found ({poles}) disagree with the exact Routh test")
    grid = loop_frequencies(poles)
    resp = frequency_response(loop, 1j * grid).T                              # (inputs, frequencies)
    if not np.all(np.isfinite(resp)) and hurwitz:
        raise AnalysisAccuracyError(f"{loop.name}: the frequency response is not finite on a stable loop")
    dist_peak, dist_at = _peak(tfs["disturbance"], grid, np.abs(resp[0]))
    result = LoopAnalysis(loop=loop, poles=poles, hurwitz=hurwitz, disturbance_peak=dist_peak,
                          disturbance_peak_frequency=dist_at, noise_peak=_peak(tfs["noise"], grid, np.abs(resp[1]))[0],
                          noise_h2=_noise_h2(loop, *tfs["noise"]) if hurwitz else math.inf,
                          dc_disturbance=_dc_gain(*tfs["disturbance"]))
    result.extra["frequency_response"] = resp
    result.extra["frequencies"] = grid
    if transfer_functions:
        from flatrack.extras import require  # noqa: PLC0415

        ct = require("control", feature="the loop analysis")  # only where transfer functions are shown
        result.extra["transfer_functions"] = {name: ct.tf(*coefficients[name]) for name in ("disturbance", "noise")}
    if delta is not None:
        result.mismatch_error_m = wheel_radius_error(
            loop, lambda s: complex(frequency_response(loop, s)[0, 0]), delta, speed, path_rate)
        result.extra.update({"wheel_radius_delta": delta, "speed_m_s": speed, "path_rate_rad_s": path_rate})
    return result


def loop_frequencies(poles) -> np.ndarray:
    """The frequency grid of a loop, rad/s: :data:`FREQUENCIES` widened to three decades beyond its
    slowest and its fastest pole (a 1e4 rad/s observer peaks beyond 1e3 rad/s), at the same density."""
    size = np.abs(np.asarray(poles))
    size = size[size > 0]
    lo = min(FREQUENCIES[0], 1e-3 * float(np.min(size))) if len(size) else FREQUENCIES[0]
    hi = max(FREQUENCIES[-1], 1e3 * float(np.max(size))) if len(size) else FREQUENCIES[-1]
    per_decade = (len(FREQUENCIES) - 1) / math.log10(FREQUENCIES[-1] / FREQUENCIES[0])
    return np.geomspace(lo, hi, int(round(per_decade * math.log10(hi / lo))) + 1)


def _peak(tf, grid: np.ndarray, gains: np.ndarray) -> tuple[float, float]:
    """``(max |G(i w)|, w)``: the grid's largest gain refined between its neighbours (bounded search in
    log w), so that a sharp resonance between grid points is not underestimated."""
    from scipy.optimize import minimize_scalar  # noqa: PLC0415

    k = int(np.argmax(gains))
    if not np.isfinite(gains[k]) or k in (0, len(grid) - 1):
        return float(gains[k]), float(grid[k])
    gain = lambda x: -abs(complex(_evaluate(*tf, np.array([1j * 10.0 ** x]))[0]))  # noqa: E731
    found = minimize_scalar(gain, bounds=(math.log10(grid[k - 1]), math.log10(grid[k + 1])), method="bounded",
                            options={"xatol": 1e-10})
    if -found.fun > gains[k]:
        return float(-found.fun), float(10.0 ** found.x)
    return float(gains[k]), float(grid[k])


def _noise_h2(loop: OuterLoop, num, den) -> float:
    """The H2 norm of E/N (1/sqrt(s)) from its exact square; checked positive, never clamped."""
    if not num:
        return 0.0
    squared = _h2_squared(num, den)
    if not squared > 0:
        raise AnalysisAccuracyError(f"{loop.name}: the squared H2 norm of E/N came out {float(squared):.3g} "
                                    "(not positive) on a stable loop")
    return math.sqrt(float(squared))


def _dc_gain(num, den) -> float:
    """``N(0) / D(0)`` exactly (inf for a pole at 0: the cancelled form has no zero there then)."""
    top = num[-1] if num else Fraction(0)
    return float(top / den[-1]) if den[-1] != 0 else (math.inf if top else math.nan)


def standard_loops(gains: Gains, observer: ObserverConfig | None = None) -> list[OuterLoop]:
    """PD, PID and the observer loops for a scenario's gains.

    PD uses ``kp, kd`` (``ki`` dropped); PID the scenario's gains if they are
    PID, else the triple root at ``a = kd / 2`` (the PD double root); the
    observer (default: order 1 at ``omega_o = 5 a``) is added to both.
    """
    pd = Gains(kp=gains.kp, kd=gains.kd)
    pid = gains if gains.is_pid else Gains.triple_root(gains.kd / 2.0)
    obs = observer or ObserverConfig(5.0 * gains.kd / 2.0, 1)
    label = f"observer w_o={obs.bandwidth:g}, order {obs.order}"
    return [OuterLoop("PD", pd), OuterLoop("PID", pid), OuterLoop(f"PD + {label}", pd, obs),
            OuterLoop(f"PID + {label}", pid, obs)]


# --------------------------------------------------------------------------- exact transfer functions
#
# The loop's matrices hold floats whose entries span many decades (observer gains binom(n, k) omega_o^k
# up to 1e16 next to a pole at 1e-3): a floating-point ss2tf, Lyapunov solve or minimal realisation then
# loses leading coefficients, gives an H2 norm of 0 or cancels poles that are there. The transfer
# functions are computed exactly instead: every float of the matrices is a rational number, and the
# characteristic polynomial, the numerators, their common factors, Criterion 1 (Routh) and the H2 norm
# are rational arithmetic; each figure is rounded once, to the nearest float, at the end. Polynomials
# are lists of Fractions, highest degree first (NumPy's order); ``[]`` is the zero polynomial.

def _trim(p) -> list:
    """``p`` without leading zero coefficients."""
    k = 0
    while k < len(p) and p[k] == 0:
        k += 1
    return list(p[k:])


def _sub(a, b) -> list:
    """``a - b``."""
    size = max(len(a), len(b))
    a, b = [Fraction(0)] * (size - len(a)) + list(a), [Fraction(0)] * (size - len(b)) + list(b)
    return _trim([x - y for x, y in zip(a, b)])


def _derivative(p) -> list:
    n = len(p) - 1
    return _trim([c * (n - i) for i, c in enumerate(p[:-1])])


def _divmod(num, den) -> tuple[list, list]:
    """Quotient and remainder of ``num / den`` (``den`` not zero)."""
    num, den = _trim(num), _trim(den)
    if len(num) < len(den):
        return [], num
    rem, quotient = list(num), []
    for i in range(len(num) - len(den) + 1):
        factor = rem[i] / den[0]
        quotient.append(factor)
        for j, d in enumerate(den):
            rem[i + j] -= factor * d
    return _trim(quotient), _trim(rem[len(num) - len(den) + 1:])


def _gcd(a, b) -> list:
    """Monic greatest common divisor (Euclid: exact arithmetic needs no tolerance); gcd(a, 0) = a."""
    a, b = _trim(a), _trim(b)
    while b:
        a, b = b, _divmod(a, b)[1]
    return [c / a[0] for c in a] if a else [Fraction(1)]


def _exact_matrices(loop: OuterLoop):
    """The loop's (A, B, C) with every float as the rational number it is."""
    return tuple([[Fraction(float(v)) for v in row] for row in np.atleast_2d(m)] for m in _matrices(loop))


def _char_and_numerators(a_mat, b_mat, c_row) -> tuple[list, list]:
    """``det(sI - A)`` and ``C adj(sI - A) B_j`` for each column j of B (Faddeev-LeVerrier).

    ``(sI - A)^-1 = sum_k s^(n-1-k) M_k / det(sI - A)`` with ``M_0 = I``, ``M_k = A M_(k-1) + c_k I``,
    ``c_k = -tr(A M_(k-1)) / k`` the coefficients of the characteristic polynomial.
    """
    n = len(a_mat)
    m_k = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    coeffs, numerators = [Fraction(1)], [[] for _ in range(len(b_mat[0]))]
    for k in range(1, n + 1):
        for j, num in enumerate(numerators):
            num.append(sum(c_row[r] * sum(m_k[r][q] * b_mat[q][j] for q in range(n) if b_mat[q][j])
                           for r in range(n) if c_row[r]))
        am = [[sum(a_mat[i][q] * m_k[q][j] for q in range(n) if a_mat[i][q]) for j in range(n)] for i in range(n)]
        c = -sum(am[i][i] for i in range(n)) / k
        coeffs.append(c)
        m_k = [[am[i][j] + (c if i == j else 0) for j in range(n)] for i in range(n)]
    return coeffs, [_trim(num) for num in numerators]


def _routh_hurwitz(p) -> bool:
    """Criterion 1 exactly: every root of ``p`` (positive leading coefficient) in the open left half plane,
    i.e. the first column of the Routh array positive (a zero there: a root on or beyond the axis)."""
    p = _trim(p)
    rows = [p[0::2], p[1::2]]
    while len(rows) < len(p):
        top, low = rows[-2], rows[-1]
        if not low or low[0] <= 0:
            return False
        low = low + [Fraction(0)] * (len(top) - len(low))
        rows.append([(low[0] * top[i + 1] - top[0] * low[i + 1]) / low[0] for i in range(len(top) - 1)])
    return all(row and row[0] > 0 for row in rows)


def _h2_squared(num, den) -> Fraction:
    """``||N / D||_2^2`` for ``D`` Hurwitz and ``deg N < deg D = n``.

    With ``N(s) N(-s) = X(s) D(-s) + X(-s) D(s)`` (``deg X < n``: n linear equations, the even
    powers), ``G(s) G(-s) = X(s) / D(s) + X(-s) / D(-s)``, and its integral along the imaginary axis
    over ``2 pi`` is ``x_(n-1) / d_n``.
    """
    n = len(den) - 1
    d, nn = den[::-1], num[::-1]                          # lowest degree first
    target = [Fraction(0)] * (2 * n)
    for i, x in enumerate(nn):
        for j, y in enumerate(nn):
            target[i + j] += x * y * (-1) ** j
    # Coefficient of s^(2m) in X(s) D(-s) + X(-s) D(s): sum_i 2 (-1)^i d_(2m-i) x_i.
    rows = [[2 * (-1) ** i * d[2 * m - i] if 0 <= 2 * m - i <= n else Fraction(0) for i in range(n)]
            + [target[2 * m]] for m in range(n)]
    return _solve(rows)[n - 1] / d[n]


def _solve(rows) -> list:
    """The solution of a square augmented system (Gauss-Jordan in rationals)."""
    n = len(rows)
    rows = [list(r) for r in rows]
    for col in range(n):
        pivot = next(r for r in range(col, n) if rows[r][col] != 0)
        rows[col], rows[pivot] = rows[pivot], rows[col]
        for r in range(n):
            if r != col and rows[r][col] != 0:
                f = rows[r][col] / rows[col][col]
                rows[r] = [a - f * b for a, b in zip(rows[r], rows[col])]
    return [rows[i][n] / rows[i][i] for i in range(n)]


def _square_free(p) -> list[tuple[list, int]]:
    """Monic ``p`` as a product of square-free factors ``f^k``: ``[(f, k), ...]`` (Yun's algorithm)."""
    g = _gcd(p, _derivative(p))
    b, c = _divmod(p, g)[0], _divmod(_derivative(p), g)[0]
    d = _sub(c, _derivative(b))
    out, k = [], 1
    while len(b) > 1:
        a = _gcd(b, d)
        if len(a) > 1:
            out.append((a, k))
        b = _divmod(b, a)[0]
        d = _sub(_divmod(d, a)[0], _derivative(b))
        k += 1
    return out
