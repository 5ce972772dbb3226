"""Reference trajectories ``p_d(t)`` of the robot centre, with exact derivatives.

Every trajectory maps time ``t`` (s) to a planar position in the world frame
(m, x east, y north, angles counter-clockwise positive) and returns its time
derivatives exactly (no finite differences): velocity (m/s), acceleration
(m/s^2) and, where defined, jerk (m/s^3).

The common interface is :meth:`Trajectory.derivatives`, vectorised over time::

    D = traj.derivatives(t, order=2)    # shape (order + 1, 2) + shape(t)
    p, dp, ddp = D                       # each (2,) + shape(t)

Factories: :func:`sinusoid`, :func:`figure_eight`, :func:`superellipse`,
:func:`polynomial`, :func:`circle`, :func:`waypoints`, :func:`from_samples`,
:func:`from_path` (an untimed path timed under a robot's limits);
references from math text or CSV files are read by :mod:`flatrack.io.references`.
Each factory records its parameters, defaults filled in, in ``Trajectory.spec``:
the defaults live in the factory signatures only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flatrack._lazy import LazyModule
from flatrack.core.symbolic import derivatives as bounded_derivatives
from flatrack.errors import FlatrackError

sp = LazyModule("sympy", feature="a symbolic reference")

__all__ = [
    "Trajectory", "SymbolicTrajectory", "HarmonicTrajectory", "Harmonic", "SuperellipseTrajectory",
    "PolynomialTrajectory", "PiecewisePolynomialTrajectory",
    "sinusoid", "figure_eight", "superellipse", "polynomial", "circle", "waypoints", "from_samples",
    "from_path", "time_symbol", "with_spec", "first_nonfinite", "REFERENCE_MAX",
]



def time_symbol():
    """The SymPy symbol ``t`` (real) of symbolic references."""
    return sp.Symbol("t", real=True)


class Trajectory:
    """Base class: a planar reference ``p_d(t)`` with exact derivatives.

    Attributes
    ----------
    name : str
        Human-readable description.
    max_order : int
        Highest derivative order available (at least 2; 3 where defined).
    t_span : tuple of float or None
        ``(t_min, t_max)`` in s where the reference is defined from data
        (waypoints, samples); ``None`` when defined for all t.
    """

    name: str = "trajectory"
    max_order: int = 3
    t_span: tuple[float, float] | None = None
    #: ``{"kind": ..., parameter: value, ...}`` as built by a factory (every default filled in),
    #: or None for a trajectory built directly; reports and the C backend read it.
    spec: dict | None = None

    def derivatives(self, t, order: int = 2) -> np.ndarray:
        """Position and its time derivatives up to ``order``.

        Parameters
        ----------
        t : float or array_like
            Time in s.
        order : int
            Highest derivative wanted (0..max_order).

        Returns
        -------
        ndarray, shape ``(order + 1, 2) + np.shape(t)``
            ``[k, i]`` is the k-th derivative of coordinate i (0 = x, 1 = y)
            in m/s^k.
        """
        if not 0 <= order <= self.max_order:
            raise ValueError(f"derivative order {order} not available (max {self.max_order})")
        t_arr = np.asarray(t, dtype=float)
        return self._derivatives(t_arr, order)

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def __call__(self, t, order: int = 2) -> np.ndarray:
        return self.derivatives(t, order)

    def position(self, t) -> np.ndarray:
        """Position ``(2,) + shape(t)`` in m."""
        return self.derivatives(t, 0)[0]

    def velocity(self, t) -> np.ndarray:
        """Velocity ``(2,) + shape(t)`` in m/s."""
        return self.derivatives(t, 1)[1]

    def acceleration(self, t) -> np.ndarray:
        """Acceleration ``(2,) + shape(t)`` in m/s^2."""
        return self.derivatives(t, 2)[2]

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


class SymbolicTrajectory(Trajectory):
    """A trajectory given by SymPy expressions ``x(t), y(t)``.

    Derivatives are taken symbolically once, within the bounds of
    :func:`flatrack.core.symbolic.derivatives` (an expression whose derivatives
    would be too large is an :class:`~flatrack.errors.ExpressionError`), and
    compiled with :func:`sympy.lambdify` to NumPy functions.
    """

    def __init__(self, x: sp.Expr, y: sp.Expr, name: str = "expression", max_order: int = 3):
        self.name = name
        self.max_order = max_order
        self.x_expr = sp.sympify(x)
        self.y_expr = sp.sympify(y)
        # abs/sign/min/max differentiate to DiracDelta terms, which NumPy cannot evaluate;
        # bounded_derivatives drops them (they vanish everywhere except on the kinks).
        t = time_symbol()
        dx = bounded_derivatives(self.x_expr, t, max_order)
        dy = bounded_derivatives(self.y_expr, t, max_order)
        self.exprs: list[tuple[sp.Expr, sp.Expr]] = list(zip(dx, dy))
        self._funcs = [sp.lambdify(t, [ex, ey], modules="numpy") for ex, ey in self.exprs]

    def _raw_derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.empty((order + 1, 2) + t.shape)
        with np.errstate(all="ignore"):
            for k in range(order + 1):
                fx, fy = self._funcs[k](t)
                out[k, 0] = fx
                out[k, 1] = fy
        return out

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        return _finite(self, self._raw_derivatives(t, order))


def _finite(traj: Trajectory, out: np.ndarray) -> np.ndarray:
    """``out`` (the derivatives of ``traj``), refused where a value is not finite."""
    if not np.all(np.isfinite(out)):
        raise FlatrackError(f"trajectory {traj.name!r} is not finite at some requested time")
    return out


class Harmonic:
    """One coordinate ``c(t) = offset + rate t + amplitude trig(frequency t + phase)``, trig cos or sin.

    Parameters
    ----------
    offset : float
        m.
    rate : float
        m/s.
    amplitude : float
        m.
    frequency : float
        rad/s.
    phase : float
        rad.
    trig : {"cos", "sin"}
    """

    __slots__ = ("offset", "rate", "amplitude", "frequency", "phase", "trig", "_coef")

    def __init__(self, offset: float = 0.0, rate: float = 0.0, amplitude: float = 0.0, frequency: float = 0.0,
                 phase: float = 0.0, trig: str = "cos"):
        if trig not in ("cos", "sin"):
            raise ValueError(f"trig must be cos or sin, got {trig!r}")
        self.offset, self.rate, self.amplitude = float(offset), float(rate), float(amplitude)
        self.frequency, self.phase, self.trig = float(frequency), float(phase), trig
        # k-th derivative = _coef[k][0] * cos(arg) + _coef[k][1] * sin(arg); the products are taken in
        # the order of the C core's closed forms (amplitude * w * w ...), so both round alike.
        a, w = self.amplitude, self.frequency
        aw = a * w
        aww = aw * w
        awww = aww * w
        if trig == "cos":
            self._coef = ((a, 0.0), (0.0, -aw), (-aww, 0.0), (0.0, awww))
        else:
            self._coef = ((0.0, a), (aw, 0.0), (0.0, -aww), (-awww, 0.0))

    def values(self, t, order: int, cos, sin) -> list:
        """``[c, c', ..., c^(order)]`` at ``t`` (s) with the given cos/sin (math or numpy)."""
        arg = self.frequency * t + self.phase if self.amplitude else None
        cs = cos(arg) if arg is not None else 0.0
        sn = sin(arg) if arg is not None else 0.0
        out = []
        for k in range(order + 1):
            value = self.offset if k == 0 else (self.rate if k == 1 else 0.0)
            if k == 0 and self.rate:
                value = value + self.rate * t
            if arg is not None:
                ca, sa = self._coef[k]
                value = value + (ca * cs if ca else sa * sn)
            out.append(value)
        return out

    def expression(self, t):
        """The SymPy expression of this coordinate in the symbol ``t``."""
        trig = sp.cos if self.trig == "cos" else sp.sin
        return self.offset + self.rate * t + self.amplitude * trig(self.frequency * t + self.phase)


class _LazyExpressions:
    """A reference evaluated numerically from ``_values`` (in floats for one time, with NumPy for
    arrays), with the ``x_expr``, ``y_expr`` and ``exprs`` of :class:`SymbolicTrajectory` built with
    SymPy from ``expressions(t)`` on first access (oracles, reports)."""

    _exprs = None

    def expressions(self, t) -> tuple:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _values(self, t, order: int, cos, sin) -> tuple[list, list]:  # pragma: no cover - every subclass
        """The derivatives 0..order of x and of y at ``t`` (a float, or an array with NumPy's cos, sin)."""
        raise NotImplementedError

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        if t.ndim == 0 and math.isfinite(float(t)):   # math.sin raises at inf; numpy gives nan
            out = np.array(self._values(float(t), order, math.cos, math.sin)).T
        else:
            out = np.empty((order + 1, 2) + t.shape)
            with np.errstate(all="ignore"):
                for i, values in enumerate(self._values(t, order, np.cos, np.sin)):
                    for k, value in enumerate(values):
                        out[k, i] = value
        return _finite(self, out)

    @property
    def x_expr(self):
        """SymPy expression of x(t) (m)."""
        return self.exprs[0][0]

    @property
    def y_expr(self):
        """SymPy expression of y(t) (m)."""
        return self.exprs[0][1]

    @property
    def exprs(self) -> list:
        """``[(x, y), (x', y'), ...]`` as SymPy expressions up to ``max_order`` (built on first access)."""
        if self._exprs is None:
            t = time_symbol()
            x, y = self.expressions(t)
            self._exprs = list(zip(bounded_derivatives(x, t, self.max_order),
                                   bounded_derivatives(y, t, self.max_order)))
        return self._exprs


class HarmonicTrajectory(_LazyExpressions, Trajectory):
    """A reference whose coordinates are :class:`Harmonic` (circle, sinusoid, figure eight).

    The derivatives are evaluated from their closed forms, in floats for one time and with NumPy
    for arrays, without SymPy. ``x_expr``, ``y_expr`` and ``exprs`` (the SymPy expressions of
    :class:`SymbolicTrajectory`) are built on first access.
    """

    def __init__(self, x: Harmonic, y: Harmonic, name: str = "harmonic"):
        self.name = name
        self.harmonics = (x, y)

    def _values(self, t, order: int, cos, sin) -> tuple[list, list]:
        return tuple(h.values(t, order, cos, sin) for h in self.harmonics)

    def expressions(self, t) -> tuple:
        """``(x(t), y(t))`` as SymPy expressions of the symbol ``t`` (m)."""
        return tuple(h.expression(t) for h in self.harmonics)


def _jet_mul(a: list, b: list) -> list:
    """Product of two truncated Taylor series (coefficients ``f^(k)(t) / k!``, k = 0..len - 1)."""
    return [sum(a[j] * b[k - j] for j in range(k + 1)) for k in range(len(a))]


def _jet_cos_sin(u: list, cos, sin) -> tuple[list, list]:
    """Taylor series of ``cos(u)`` and ``sin(u)`` from that of ``u`` (from c' = -s u', s' = c u')."""
    c, s = [cos(u[0])], [sin(u[0])]
    for k in range(1, len(u)):
        c.append(-sum(j * u[j] * s[k - j] for j in range(1, k + 1)) / k)
        s.append(sum(j * u[j] * c[k - j] for j in range(1, k + 1)) / k)
    return c, s


def _jet_int_power(a: list, n: int) -> list:
    """``a ** n`` for an integer n >= 1, by squaring (exact for any sign of ``a``)."""
    result, base = None, a
    while n:
        if n & 1:
            result = base if result is None else _jet_mul(result, base)
        n >>= 1
        if n:
            base = _jet_mul(base, base)
    return result


def _jet_power(g: list, p: float) -> list:
    """``g ** p`` for ``g[0] > 0`` (from h' g = p h g')."""
    h = [g[0] ** p]
    for k in range(1, len(g)):
        h.append(sum((p * j - (k - j)) * g[j] * h[k - j] for j in range(1, k + 1)) / (k * g[0]))
    return h


class SuperellipseTrajectory(_LazyExpressions, Trajectory):
    """Paper trajectory 3 with an even integer exponent, evaluated without SymPy.

    ``r = R (cos^n phi + sin^n phi)^(-1/n)``, ``phi = w t``: the derivatives come from truncated Taylor
    series of the composition (products, the integer power by squaring, the real power of the positive
    sum by its recurrence), in floats for one time and with NumPy for arrays; they equal the symbolic
    derivatives to rounding (``tests/test_trajectories.py``). ``x_expr``, ``y_expr`` and ``exprs`` are
    built with SymPy on first access.
    """

    def __init__(self, radius: float, period: float, exponent: int, center: tuple[float, float], name: str):
        self.name = name
        self.radius, self.period, self.exponent = float(radius), float(period), int(exponent)
        self.center = (float(center[0]), float(center[1]))
        self.w = 2.0 * math.pi / self.period

    def _series(self, t, order: int, cos, sin) -> tuple[list, list]:
        phi = [self.w * t, self.w] + [0.0] * (order - 1) if order >= 1 else [self.w * t]
        c, s = _jet_cos_sin(phi, cos, sin)
        n = self.exponent
        f = [a + b for a, b in zip(_jet_int_power(c, n), _jet_int_power(s, n))]
        r = [self.radius * v for v in _jet_power(f, -1.0 / n)]
        x, y = _jet_mul(r, c), _jet_mul(r, s)
        x[0] = x[0] + self.center[0]
        y[0] = y[0] + self.center[1]
        return x, y

    def _values(self, t, order: int, cos, sin) -> tuple[list, list]:
        factorial = [1.0, 1.0, 2.0, 6.0]
        x, y = self._series(t, order, cos, sin)
        return [factorial[k] * x[k] for k in range(order + 1)], [factorial[k] * y[k] for k in range(order + 1)]

    def expressions(self, t) -> tuple:
        """``(x(t), y(t))`` as SymPy expressions of the symbol ``t`` (m)."""
        return _superellipse_xy(t, self.radius, self.period, self.exponent, self.center)


def _superellipse_xy(t, radius: float, period: float, exponent: float, center) -> tuple:
    """``(x(t), y(t))`` of the rounded rectangle as SymPy expressions of ``t`` (m); ``abs`` only where
    the exponent is not an even integer (``cos^n + sin^n`` needs none then)."""
    w = 2 * sp.pi / period
    n = sp.nsimplify(exponent)
    c, s = sp.cos(w * t), sp.sin(w * t)
    if n.is_integer and int(n) % 2 == 0:
        r = radius * (c ** n + s ** n) ** (-1 / n)
    else:
        r = radius * (sp.Abs(c) ** n + sp.Abs(s) ** n) ** (-1 / n)
    return center[0] + r * c, center[1] + r * s


class PolynomialTrajectory(Trajectory):
    """``x(t) = sum_i cx[i] t^i``, ``y(t) = sum_i cy[i] t^i`` (ascending powers, SI units)."""

    def __init__(self, x_coeffs: Sequence[float], y_coeffs: Sequence[float], name: str = "polynomial"):
        self.name = name
        self.max_order = 3
        self.coeffs = (np.asarray(x_coeffs, float), np.asarray(y_coeffs, float))
        # Descending-power coefficients of each derivative, for Horner evaluation.
        self._horner = [[np.polynomial.polynomial.polyder(c, k)[::-1].tolist() if len(c) > k else [0.0]
                         for k in range(4)] for c in self.coeffs]

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        if t.ndim == 0:
            # One time (a controller step): Horner on Python floats, the same operations as on arrays.
            tf = float(t)
            rows = []
            for k in range(order + 1):
                row = []
                for i in range(2):
                    acc = 0.0
                    for c in self._horner[i][k]:
                        acc = acc * tf + c
                    row.append(acc)
                rows.append(row)
            return np.array(rows)
        out = np.empty((order + 1, 2) + t.shape)
        for i in range(2):
            for k in range(order + 1):
                acc = np.zeros(t.shape)
                for c in self._horner[i][k]:
                    acc = acc * t + c
                out[k, i] = acc
        return out


class PiecewisePolynomialTrajectory(Trajectory):
    """A C2 piecewise cubic reference (waypoint splines, sampled references).

    Attributes
    ----------
    breaks : ndarray, shape (K + 1,)
        Segment boundaries in s, increasing.
    coeffs : ndarray, shape (4, K, 2)
        ``coeffs[j, k, i]`` multiplies ``(t - breaks[k])**(3 - j)`` on segment
        k for coordinate i (SciPy ``PPoly`` layout, highest power first).
    """

    def __init__(self, splines: tuple, name: str = "spline"):
        self.name = name
        self.max_order = 3
        self._pp = splines
        self.breaks = np.asarray(splines[0].x, float)
        self.coeffs = np.stack([splines[0].c, splines[1].c], axis=-1)
        self.t_span = (float(self.breaks[0]), float(self.breaks[-1]))

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.empty((order + 1, 2) + t.shape)
        for i, pp in enumerate(self._pp):
            for k in range(order + 1):
                out[k, i] = pp(t, nu=k)
        return out


# ----------------------------------------------------------------------------- factories


def with_spec(traj: Trajectory, kind: str, **params) -> Trajectory:
    """Record the factory parameters of ``traj`` in ``traj.spec`` and return it."""
    traj.spec = {"kind": kind, **params}
    return traj


def sinusoid(speed: float = 1.0, amplitude: float = 1.0, omega: float = 0.5,
             phase: float = 0.0, offset: Sequence[float] = (0.0, 0.0)) -> HarmonicTrajectory:
    """Paper trajectory 1: ``x = x0 + speed t``, ``y = y0 + A sin(omega t + phase)``.

    Parameters: speed (m/s), amplitude A (m), omega (rad/s), phase (rad),
    offset ``(x0, y0)`` (m).
    """
    x0, y0 = map(float, offset)
    traj = HarmonicTrajectory(Harmonic(offset=x0, rate=speed),
                              Harmonic(offset=y0, amplitude=amplitude, frequency=omega, phase=phase, trig="sin"),
                              name=f"sinusoid (A={amplitude:g} m, omega={omega:g} rad/s)")
    return with_spec(traj, "sinusoid", speed=speed, amplitude=amplitude, omega=omega, phase=phase,
                     offset=[x0, y0])


def figure_eight(x_amplitude: float = 2.0, y_amplitude: float = 1.0, period: float = 20.0,
                 center: Sequence[float] = (0.0, 0.0)) -> HarmonicTrajectory:
    """Paper trajectory 2: ``x = ax cos(w t)``, ``y = ay sin(2 w t)``, ``w = 2 pi / period``.

    The doubled frequency in y makes the lemniscate-like figure eight (the
    paper's text prints ``sin(w t)``, an ellipse; see docs/method.md, section 5).
    """
    if period == 0:
        raise FlatrackError("figure_eight: period must be non-zero")
    w = 2 * math.pi / period
    cx, cy = map(float, center)
    traj = HarmonicTrajectory(Harmonic(offset=cx, amplitude=x_amplitude, frequency=w),
                              Harmonic(offset=cy, amplitude=y_amplitude, frequency=2 * w, trig="sin"),
                              name=f"figure eight ({x_amplitude:g} x {y_amplitude:g} m, T={period:g} s)")
    return with_spec(traj, "figure_eight", x_amplitude=x_amplitude, y_amplitude=y_amplitude, period=period,
                     center=[cx, cy])


def superellipse(radius: float = 2.0, period: float = 10.0, exponent: float = 16.0,
                 center: Sequence[float] = (0.0, 0.0)) -> Trajectory:
    """Paper trajectory 3, a rounded rectangle in polar form.

    ``r(t) = R (|cos w t|^n + |sin w t|^n)^(-1/n)``, ``phi = w t``, ``w = 2 pi / period``;
    the exponent n (paper: 16) sets how sharp the corners are. An even integer exponent up to 64
    is evaluated without SymPy (:class:`SuperellipseTrajectory`); any other one symbolically.
    """
    cx, cy = map(float, center)
    name = f"rounded rectangle (R={radius:g} m, n={exponent:g}, T={period:g} s)"
    if float(exponent).is_integer() and int(exponent) % 2 == 0 and 2 <= int(exponent) <= 64:
        traj = SuperellipseTrajectory(radius, period, int(exponent), (cx, cy), name)   # without SymPy
    else:
        traj = SymbolicTrajectory(*_superellipse_xy(time_symbol(), radius, period, exponent, (cx, cy)), name=name)
    return with_spec(traj, "superellipse", radius=radius, period=period, exponent=exponent, center=[cx, cy])


def polynomial(x: Sequence[float], y: Sequence[float]) -> PolynomialTrajectory:
    """Polynomial reference with coefficients in ascending powers of t (SI units)."""
    traj = PolynomialTrajectory(x, y, name=f"polynomial (degree {max(len(x), len(y)) - 1})")
    return with_spec(traj, "polynomial", x=[float(c) for c in x], y=[float(c) for c in y])


def circle(center: Sequence[float] = (0.0, 0.0), radius: float = 1.0, speed: float = 1.0,
           phase: float = 0.0) -> HarmonicTrajectory:
    """Circle at constant speed.

    Parameters
    ----------
    center : (float, float)
        Centre in m.
    radius : float
        Radius in m (> 0).
    speed : float
        Tangential speed in m/s; positive is counter-clockwise, negative clockwise.
    phase : float
        Polar angle of the start point seen from the centre, rad.
    """
    cx, cy = map(float, center)
    w = speed / radius
    traj = HarmonicTrajectory(Harmonic(offset=cx, amplitude=radius, frequency=w, phase=phase),
                              Harmonic(offset=cy, amplitude=radius, frequency=w, phase=phase, trig="sin"),
                              name=f"circle (R={radius:g} m, {speed:g} m/s)")
    return with_spec(traj, "circle", center=[cx, cy], radius=radius, speed=speed, phase=phase)


def _spline_trajectory(t: np.ndarray, pts: np.ndarray, bc_type, name: str) -> PiecewisePolynomialTrajectory:
    from scipy.interpolate import CubicSpline  # noqa: PLC0415 (keeps `import flatrack` light)

    splines = tuple(CubicSpline(t, pts[:, i], bc_type=bc_type) for i in range(2))
    return PiecewisePolynomialTrajectory(splines, name=name)


def waypoints(points: Sequence[Sequence[float]], times: Sequence[float] | None = None,
              speed: float | None = None, boundary: str = "natural") -> PiecewisePolynomialTrajectory:
    """C2 cubic spline through waypoints.

    Parameters
    ----------
    points : sequence of (x, y)
        At least two waypoints, m.
    times : sequence of float, optional
        Strictly increasing passage times (s), one per point.
    speed : float, optional
        Instead of ``times``: mean speed (m/s); times follow from the chord
        lengths, starting at 0.
    boundary : {"natural", "clamped", "not-a-knot"}
        End conditions: zero curvature, zero velocity (rest to rest), or
        SciPy's not-a-knot.
    """
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise FlatrackError("waypoints: need at least two [x, y] points")
    if (times is None) == (speed is None):
        raise FlatrackError("waypoints: give exactly one of times or speed")
    if times is None:
        if not speed > 0:
            raise FlatrackError("waypoints: speed must be > 0")
        chord = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chord <= 0):
            raise FlatrackError("waypoints: consecutive points must differ")
        tt = np.concatenate([[0.0], np.cumsum(chord) / speed])
    else:
        tt = np.asarray(times, float)
        if tt.shape != (len(pts),):
            raise FlatrackError("waypoints: need one time per point")
        if np.any(np.diff(tt) <= 0):
            raise FlatrackError("waypoints: times must be strictly increasing")
    bc = {"natural": "natural", "clamped": "clamped", "not-a-knot": "not-a-knot"}.get(boundary)
    if bc is None:
        raise FlatrackError(f"waypoints: boundary must be natural, clamped or not-a-knot, got {boundary!r}")
    if bc == "not-a-knot" and len(pts) < 4:
        bc = "natural"
    traj = _spline_trajectory(tt, pts, bc, name=f"waypoint spline ({len(pts)} points)")
    return with_spec(traj, "waypoints", points=pts.tolist(), times=None if times is None else tt.tolist(),
                     speed=speed, boundary=boundary)


def from_samples(t: Sequence[float], x: Sequence[float], y: Sequence[float]) -> PiecewisePolynomialTrajectory:
    """Sampled reference made C2 by a natural cubic spline through the samples."""
    tt = np.asarray(t, float)
    pts = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    if len(tt) < 2 or pts.shape[0] != len(tt):
        raise FlatrackError("samples: need at least two rows of t, x, y")
    if not np.all(np.isfinite(tt)) or not np.all(np.isfinite(pts)):
        raise FlatrackError("samples: values must be finite")
    if np.any(np.diff(tt) <= 0):
        raise FlatrackError("samples: t must be strictly increasing")
    return _spline_trajectory(tt, pts, "natural", name=f"sampled ({len(tt)} samples)")


def from_path(points, robot, limits, *, headings: str = "ignore", tolerance: float = 0.0,
              lateral_accel_max: float | None = None, limit_fraction: float = 0.9,
              smoothing_window: float = 0.1) -> PiecewisePolynomialTrajectory:
    """A rest-to-rest reference along an untimed path, time-optimal under the robot's limits.

    A C2 cubic spline through the points (chord-length parameter; or within ``tolerance`` of
    them) is timed by TOPP-RA (the ``[path]`` extra, ``toppra``) so that speed, turn rate,
    tangential and lateral acceleration and both wheel speeds stay within ``limit_fraction`` of
    the limits; the timing is made C2 by a moving average of the arc length over
    ``tau = smoothing_window v_peak / a_max`` seconds and the result interpolated as a C2 cubic
    spline in time (knots at the breaks of the averaged arc length, and at least one per ``tau``
    and two per point spacing), checked on 8 times per segment and re-timed with tighter caps
    where it exceeds one (:mod:`flatrack.core.path_timing` gives each step).

    Parameters
    ----------
    points : sequence of (x, y) or (x, y, heading), shape (N, 2) or (N, 3)
        Poses in the world frame (m, m, rad CCW from +x), 2 <= N <= ``MAX_PLAN_POSES``,
        consecutive points at least 1e-6 m apart, every value finite; e.g. the poses of a Nav2
        ``nav_msgs/Path`` (about 5 cm apart).
    robot : flatrack.core.robot.DifferentialDrive
        Wheel radius and track width (m): the wheel speeds follow from them.
    limits : flatrack.core.law.Limits
        ``v_max`` (m/s), ``omega_max`` (rad/s), ``a_max`` (m/s^2, tangential; must be finite) and
        ``wheel_speed_max`` (rad/s); ``v_max`` or ``wheel_speed_max`` must be finite.
    headings : {"ignore", "ends"}
        ``"ignore"``: the headings, if given, are not used (a planner's headings at 5 cm spacing
        are noisy and the points already fix the direction); ``"ends"``: the first and last
        headings are the curve's end tangents (the curve then starts along the robot's heading).
    tolerance : float
        0: the curve passes through every point. > 0 (m, at most 1000): a smoothing cubic spline
        within ``tolerance`` of every point and through the first and last, for noisy or
        grid-aligned plans, whose interpolating curve would carry curvature spikes (and so slow
        turns) from the noise; needs ``headings = "ignore"``.
    lateral_accel_max : float, optional
        Largest lateral acceleration ``v^2 |kappa|``, m/s^2 (``inf``: none); default ``limits.a_max``.
    limit_fraction : float
        Fraction in (0, 1] of each limit the reference may use; the rest is left to the
        feedback of the tracker.
    smoothing_window : float
        Moving-average window in units of ``v_peak / a_max`` (the time to reach the peak speed),
        in (0, 1]: larger is smoother (jerk at most ``2 a_max / tau``) and slower (the duration
        grows by ``tau``).

    Returns
    -------
    PiecewisePolynomialTrajectory
        Defined on ``[0, duration]`` s, at rest at both ends; ``info`` holds the duration, TOPP-RA's
        optimum under the same caps (``optimal_duration_s``), the window and the largest ratio of
        each limited quantity to its cap (see :func:`flatrack.core.path_timing.time_path`).

    Raises
    ------
    FlatrackError
        One line for unusable input: fewer than two points, coinciding consecutive points,
        non-finite values or values beyond ``REFERENCE_MAX``, more than ``MAX_PLAN_POSES``
        points, missing limits (``None``, an infinite ``a_max``, no finite speed limit), a path
        that reverses (a cusp or a near reversal), or a timing that would need more than ``MAX_PATH_SEGMENTS``
        segments; ``MissingExtraError`` without toppra.
    """
    from flatrack.core.path_timing import time_path  # noqa: PLC0415 (SciPy, and toppra of the [path] extra)

    splines, info = time_path(points, robot, limits, headings, tolerance, lateral_accel_max, limit_fraction,
                              smoothing_window, max_abs=REFERENCE_MAX)
    traj = PiecewisePolynomialTrajectory(splines, name=f"timed path ({info['length_m']:.3g} m, "
                                                       f"{info['duration_s']:.3g} s)")
    traj.info = info
    return with_spec(traj, "path", points=len(points), headings=headings, tolerance=tolerance,
                     lateral_accel_max=lateral_accel_max, limit_fraction=limit_fraction,
                     smoothing_window=smoothing_window)


#: Largest magnitude of the reference and its derivatives on the simulated span (m/s^k): the same
#: cap as for numbers in scenario files, so that products and squares in the controller stay finite.
REFERENCE_MAX = 1e9


def first_nonfinite(traj: Trajectory, t_end: float, t_start: float = 0.0, samples: int = 1001,
                    order: int | None = None, max_abs: float = REFERENCE_MAX) -> tuple | None:
    """The first of ``samples`` evenly spaced times in ``[t_start, t_end]`` where the reference or
    one of its derivatives (up to ``order``, default ``min(2, max_order)``) is not finite or
    exceeds ``max_abs`` in magnitude.

    Returns
    -------
    (t, axis, k, finite) or None
        Time in s, coordinate (0 = x, 1 = y), derivative order and whether the value there is
        finite (False: inf or nan; True: finite but beyond ``max_abs``); None when every value is
        finite and within ``max_abs``.
    """
    order = min(2, traj.max_order) if order is None else order
    t = np.linspace(float(t_start), float(t_end), int(samples))
    raw = getattr(traj, "_raw_derivatives", None)
    with np.errstate(all="ignore"):
        values = raw(t, order) if raw is not None else traj.derivatives(t, order)
        bad = ~(np.abs(values) <= max_abs)
    if not bad.any():
        return None
    first = int(np.argmax(bad.any(axis=(0, 1))))
    k, axis = np.argwhere(bad[:, :, first])[0]
    return float(t[first]), int(axis), int(k), bool(np.isfinite(values[k, axis, first]))
