"""Reference trajectories ``p_d(t)`` of the robot centre, with exact derivatives.

Every trajectory maps time ``t`` (s) to a planar position in the world frame
(m, x east, y north, angles counter-clockwise positive) and returns its time
derivatives exactly (no finite differences): velocity (m/s), acceleration
(m/s^2) and, where defined, jerk (m/s^3).

The common interface is :meth:`Trajectory.derivatives`, vectorised over time::

    D = traj.derivatives(t, order=2)    # shape (order + 1, 2) + shape(t)
    p, dp, ddp = D                       # each (2,) + shape(t)

Factories: :func:`sinusoid`, :func:`figure_eight`, :func:`superellipse`,
:func:`polynomial`, :func:`circle`, :func:`waypoints`, :func:`expression`,
:func:`from_samples` (and :func:`from_csv`).
"""

from __future__ import annotations

import csv
import io
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sympy as sp
from scipy.interpolate import CubicSpline, PPoly

from flatrack.errors import ExpressionError, FlatrackError
from flatrack.io.expressions import derivatives as bounded_derivatives
from flatrack.io.expressions import parse_expression
from flatrack.io.files import CSV_MAX_BYTES, read_text

__all__ = [
    "Trajectory", "SymbolicTrajectory", "PolynomialTrajectory", "PiecewisePolynomialTrajectory",
    "sinusoid", "figure_eight", "superellipse", "polynomial", "circle", "waypoints",
    "expression", "from_samples", "from_csv", "first_nonfinite", "CSV_MAX_ROWS", "REFERENCE_MAX",
]

#: Most data rows of a CSV reference.
CSV_MAX_ROWS = 1_000_000

T = sp.Symbol("t", real=True)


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
    :func:`flatrack.io.expressions.derivatives` (an expression whose derivatives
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
        dx = bounded_derivatives(self.x_expr, T, max_order)
        dy = bounded_derivatives(self.y_expr, T, max_order)
        self.exprs: list[tuple[sp.Expr, sp.Expr]] = list(zip(dx, dy))
        self._funcs = [sp.lambdify(T, [ex, ey], modules="numpy") for ex, ey in self.exprs]

    def _raw_derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.empty((order + 1, 2) + t.shape)
        with np.errstate(all="ignore"):
            for k in range(order + 1):
                fx, fy = self._funcs[k](t)
                out[k, 0] = fx
                out[k, 1] = fy
        return out

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        out = self._raw_derivatives(t, order)
        if not np.all(np.isfinite(out)):
            raise FlatrackError(f"trajectory {self.name!r} is not finite at some requested time")
        return out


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

    def __init__(self, splines: tuple[PPoly, PPoly], name: str = "spline"):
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


def sinusoid(speed: float = 1.0, amplitude: float = 1.0, omega: float = 0.5,
             phase: float = 0.0, offset: Sequence[float] = (0.0, 0.0)) -> SymbolicTrajectory:
    """Paper trajectory 1: ``x = x0 + speed t``, ``y = y0 + A sin(omega t + phase)``.

    Parameters: speed (m/s), amplitude A (m), omega (rad/s), phase (rad),
    offset ``(x0, y0)`` (m).
    """
    x0, y0 = map(float, offset)
    return SymbolicTrajectory(x0 + speed * T, y0 + amplitude * sp.sin(omega * T + phase),
                              name=f"sinusoid (A={amplitude:g} m, omega={omega:g} rad/s)")


def figure_eight(x_amplitude: float = 2.0, y_amplitude: float = 1.0, period: float = 20.0,
                 center: Sequence[float] = (0.0, 0.0)) -> SymbolicTrajectory:
    """Paper trajectory 2: ``x = ax cos(w t)``, ``y = ay sin(2 w t)``, ``w = 2 pi / period``.

    The doubled frequency in y makes the lemniscate-like figure eight (the
    paper's text prints ``sin(w t)``, an ellipse; see docs/method.md, section 5).
    """
    w = 2 * sp.pi / period
    cx, cy = map(float, center)
    return SymbolicTrajectory(cx + x_amplitude * sp.cos(w * T), cy + y_amplitude * sp.sin(2 * w * T),
                              name=f"figure eight ({x_amplitude:g} x {y_amplitude:g} m, T={period:g} s)")


def superellipse(radius: float = 2.0, period: float = 10.0, exponent: float = 16.0,
                 center: Sequence[float] = (0.0, 0.0)) -> SymbolicTrajectory:
    """Paper trajectory 3, a rounded rectangle in polar form.

    ``r(t) = R (|cos w t|^n + |sin w t|^n)^(-1/n)``, ``phi = w t``, ``w = 2 pi / period``;
    the exponent n (paper: 16) sets how sharp the corners are.
    """
    w = 2 * sp.pi / period
    n = sp.nsimplify(exponent)
    c, s = sp.cos(w * T), sp.sin(w * T)
    if n.is_integer and int(n) % 2 == 0:
        r = radius * (c ** n + s ** n) ** (-1 / n)
    else:
        r = radius * (sp.Abs(c) ** n + sp.Abs(s) ** n) ** (-1 / n)
    cx, cy = map(float, center)
    return SymbolicTrajectory(cx + r * c, cy + r * s,
                              name=f"rounded rectangle (R={radius:g} m, n={exponent:g}, T={period:g} s)")


def polynomial(x: Sequence[float], y: Sequence[float]) -> PolynomialTrajectory:
    """Polynomial reference with coefficients in ascending powers of t (SI units)."""
    return PolynomialTrajectory(x, y, name=f"polynomial (degree {max(len(x), len(y)) - 1})")


def circle(center: Sequence[float] = (0.0, 0.0), radius: float = 1.0, speed: float = 1.0,
           phase: float = 0.0) -> SymbolicTrajectory:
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
    return SymbolicTrajectory(cx + radius * sp.cos(w * T + phase), cy + radius * sp.sin(w * T + phase),
                              name=f"circle (R={radius:g} m, {speed:g} m/s)")


def _spline_trajectory(t: np.ndarray, pts: np.ndarray, bc_type, name: str) -> PiecewisePolynomialTrajectory:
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
    return _spline_trajectory(tt, pts, bc, name=f"waypoint spline ({len(pts)} points)")


def parse_component(text: str, max_order: int = 3) -> sp.Expr:
    """Parse one coordinate of an expression reference: math text in ``t`` only.

    The derivatives up to ``max_order`` are taken here (bounded and cached, see
    :func:`flatrack.io.expressions.derivatives`), so that an expression too complex to
    differentiate is reported for its own coordinate.
    """
    expr = parse_expression(text, {"t": T})
    if not expr.free_symbols <= {T}:
        raise ExpressionError(f"expression {text!r} may only use t")
    bounded_derivatives(expr, T, max_order)
    return expr


def expression(x: str, y: str) -> SymbolicTrajectory:
    """Reference from math text in ``t`` (parsed safely, see :mod:`flatrack.io.expressions`).

    Example: ``expression("2*cos(2*pi*t/20)", "sin(4*pi*t/20)")``.
    """
    return SymbolicTrajectory(parse_component(x), parse_component(y), name=f"x = {x}, y = {y}")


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


def from_csv(path: str | Path) -> PiecewisePolynomialTrajectory:
    """Read a sampled reference from a CSV file with a header ``t,x,y`` (s, m, m).

    The file is read by :func:`flatrack.io.files.read_text` (a regular file of at most
    :data:`~flatrack.io.files.CSV_MAX_BYTES`); at most :data:`CSV_MAX_ROWS` data rows; each
    column name once (a repeated ``x`` is refused, not silently overridden); other columns
    are ignored.
    """
    path = Path(path)
    # utf-8-sig: spreadsheet exports often start with a byte-order mark.
    text = read_text(path, CSV_MAX_BYTES, encoding="utf-8-sig",
                     not_found="cannot read (No such file or directory)")
    try:
        reader = csv.reader(io.StringIO(text, newline=""), skipinitialspace=True)
        header = [name.strip() for name in next(reader, [])]
        seen = set()
        for name in header:
            if name in seen and name:
                raise FlatrackError(f"{path}: column {name!r} appears more than once in the header")
            seen.add(name)
        if not {"t", "x", "y"} <= seen:
            raise FlatrackError(f"{path}: needs a header with columns t, x, y")
        cols = [header.index(c) for c in ("t", "x", "y")]
        width = max(cols) + 1
        values = array("d")
        rows = 0
        for row in reader:
            if not row:
                continue
            rows += 1
            if rows > CSV_MAX_ROWS:
                raise FlatrackError(f"{path}: more than {CSV_MAX_ROWS} rows")
            if len(row) < width:
                raise FlatrackError(f"{path}: row {rows + 1} has fewer columns than the header")
            try:
                values.extend(float(row[c]) for c in cols)
            except ValueError:
                raise FlatrackError(f"{path}: every t, x, y value must be a number "
                                    f"(row {rows + 1})") from None
    except csv.Error as exc:
        raise FlatrackError(f"{path}: cannot read ({exc})") from None
    if not rows:
        raise FlatrackError(f"{path}: needs a header with columns t, x, y and at least two rows")
    data = np.frombuffer(values, dtype=float).reshape(-1, 3)
    return from_samples(data[:, 0], data[:, 1], data[:, 2])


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
