"""Time-optimal timing of an untimed planar path under a differential-drive robot's limits.

:func:`flatrack.core.trajectories.from_path` is the public entry; this module does the work in
four steps, each with its own function:

1. **Geometry** (:func:`path_curve`): a C2 cubic spline ``g(u)`` through the points in the
   chord-length parameter ``u`` (m), or with a ``tolerance`` a smoothing cubic spline within it of
   every point (for noisy or grid-aligned plans) and through the end points; its arc length
   ``s(u)`` by Gauss-Legendre quadrature and its inverse by Newton's method, so that
   ``p(s) = g(u(s))`` is the curve by arc length (world frame, m) with curvature ``kappa(s)``
   (1/m, CCW positive).
2. **Speed caps** (:func:`speed_caps`): every limit but the tangential acceleration bounds the
   speed ``v`` along the curve at each ``s``: ``v <= v_max``, ``v |kappa| <= omega_max`` (turn
   rate), ``v^2 |kappa| <= a_lat_max`` (lateral acceleration) and
   ``v (1 + |kappa| d / 2) / r <= wheel_speed_max`` (the outer wheel). The caps are taken at the
   largest ``|kappa|`` within a grid cell on either side of each grid point, so they hold
   between grid points too.
3. **Time-optimal profile** (:func:`optimal_profile`): TOPP-RA (``toppra``) on the
   one-dimensional path ``q(s) = s``, whose velocity is the speed and whose acceleration is the
   tangential acceleration ``a_t``, with the speed caps as a varying velocity constraint and
   ``|a_t| <= a_max`` as an acceleration constraint, from rest to rest. Its ``s''`` is
   piecewise constant, so ``s(t)`` is only C1 in speed.
4. **C2 in time** (:func:`smoothed_profile`, :func:`timed_splines`): ``s(t)`` is replaced by its
   moving average over a window ``tau`` (s), ``s_tau(t) = (1/tau) int_{t - tau}^t s``. Its
   acceleration is the mean of ``s''`` over the window, so ``|a_t| <= a_max`` still holds
   exactly; its speed is the mean of the speed over the window, C1, with jerk at most
   ``2 a_max / tau``; the total distance is unchanged and the duration grows by ``tau``. The
   positions ``p(s_tau(t))`` at the breaks of ``s_tau`` and on a uniform grid
   (:func:`sample_times`) are then interpolated by a C2 cubic spline in time with zero velocity
   and acceleration at both ends (the layout of the C core's piecewise reference).

The interpolated reference is checked on a dense grid (:func:`limit_ratios`); where a cap is
exceeded (the moving average and the interpolation can move the speed a little above a cap that
varies along the path), the caps given to TOPP-RA are tightened by the excess and the steps
3-4 repeated, at most :data:`MAX_TIGHTENINGS` times.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from flatrack.core.law import Limits
from flatrack.core.limits import MAX_PATH_SEGMENTS, MAX_PLAN_POSES, count_text
from flatrack.core.robot import DifferentialDrive, wheel_speeds
from flatrack.errors import FlatrackError
from flatrack.extras import require

__all__ = ["PathCurve", "path_curve", "speed_caps", "optimal_profile", "SpeedProfile", "smoothed_profile",
           "sample_times", "timed_splines", "limit_ratios", "reference_ratios", "time_path", "HEADINGS", "MAX_TIGHTENINGS"]

#: How the headings of the poses are used: ``"ignore"`` (the curve's direction follows from the
#: points alone) or ``"ends"`` (the first and last headings are the curve's end tangents).
HEADINGS = ("ignore", "ends")

#: Most re-timings with tightened caps when the interpolated reference exceeds a cap.
MAX_TIGHTENINGS = 8

#: Shortest distance between consecutive points, m (closer points are duplicates).
MIN_SPACING = 1e-6

#: Largest curvature times the median point spacing of the curve: a turn on a radius under 1 % of
#: the spacing is a reversal of the path, not a turn (a square corner through points gives about 10;
#: the timing of a sharper one degenerates to turning in place at a vanishing speed).
SHARPEST_TURN = 100.0

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)
#: Parameters per chunk of the arc-length quadrature (:meth:`PathCurve.s_of_u`).
_ARC_CHUNK = 65_536


def _points(points, max_abs: float) -> tuple[np.ndarray, np.ndarray | None]:
    """``(xy (N, 2), headings (N,) or None)`` of the poses, refused with one line when unusable
    (coordinates and headings beyond ``max_abs`` too: m, rad)."""
    count = len(points) if hasattr(points, "__len__") else None
    if count is None:
        raise FlatrackError("from_path: points must be a sequence of [x, y] or [x, y, heading]")
    if count > MAX_PLAN_POSES:
        raise FlatrackError(f"from_path: {count_text(count)} points, more than the cap of "
                            f"{count_text(MAX_PLAN_POSES)} (flatrack.core.limits.MAX_PLAN_POSES)")
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise FlatrackError("from_path: points must be [x, y] or [x, y, heading] numbers, all of one length") from None
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) < 2:
        raise FlatrackError("from_path: need at least two points, each [x, y] (m) or [x, y, heading] (m, m, rad)")
    bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
    if bad.size:
        raise FlatrackError(f"from_path: point {int(bad[0])} is not finite")
    bad = np.flatnonzero(~(np.abs(pts) <= max_abs).all(axis=1))
    if bad.size:
        raise FlatrackError(f"from_path: point {int(bad[0])} exceeds {max_abs:g} in magnitude")
    chord = np.hypot(*np.diff(pts[:, :2], axis=0).T)
    close = np.flatnonzero(chord < MIN_SPACING)
    if close.size:
        i = int(close[0])
        raise FlatrackError(f"from_path: points {i} and {i + 1} coincide (consecutive points must be at least "
                            f"{MIN_SPACING:g} m apart)")
    return pts[:, :2], (pts[:, 2] if pts.shape[1] == 3 else None)


class PathCurve:
    """A C2 curve ``g(u)`` (m, world frame) in the chord-length parameter ``u`` (m), by arc length.

    Parameters
    ----------
    g : callable
        ``g(u, nu)``: the ``nu``-th derivative, shape ``shape(u) + (2,)``; a cubic polynomial
        between consecutive ``knots_u``.
    knots_u : ndarray (K,)
        Increasing breakpoints of ``g`` from 0 to the chord length, m.
    spacing : float
        Median distance between consecutive points of the path, m.
    boundary : str
        The end conditions, for reports.

    Attributes
    ----------
    length : float
        Arc length ``S``, m.
    knots_s : ndarray (K,)
        Arc length at ``knots_u``, m.
    """

    def __init__(self, g, knots_u: np.ndarray, spacing: float, boundary: str):
        self._g, self.knots_u, self.spacing, self.boundary = g, knots_u, spacing, boundary
        seg = np.diff(self.knots_u)
        nodes = self.knots_u[:-1, None] + 0.5 * seg[:, None] * (_GAUSS_NODES[None, :] + 1.0)
        pieces = 0.5 * seg * (self._speed(nodes) @ _GAUSS_WEIGHTS)
        self.knots_s = np.concatenate([[0.0], np.cumsum(pieces)])
        self.length = float(self.knots_s[-1])

    def _speed(self, u):
        """``|g'(u)|`` (dimensionless: m of curve per m of parameter)."""
        d = self._g(u, 1)
        return np.hypot(d[..., 0], d[..., 1])

    def _s_of_u(self, u: np.ndarray, seg: np.ndarray) -> np.ndarray:
        """Arc length at ``u`` within segment ``seg`` (8-point Gauss-Legendre from the segment start),
        in chunks of :data:`_ARC_CHUNK` values (the nodes take 8 times the memory of ``u``)."""
        out = np.empty(len(u))
        for i in range(0, len(u), _ARC_CHUNK):
            part, where = u[i:i + _ARC_CHUNK], seg[i:i + _ARC_CHUNK]
            u0 = self.knots_u[where]
            half = 0.5 * (part - u0)
            nodes = u0[:, None] + half[:, None] * (_GAUSS_NODES[None, :] + 1.0)
            out[i:i + _ARC_CHUNK] = self.knots_s[where] + half * (self._speed(nodes) @ _GAUSS_WEIGHTS)
        return out

    def s_of_u(self, u: np.ndarray) -> np.ndarray:
        """Arc length (m) at the parameters ``u`` (m), shape (M,)."""
        seg = np.clip(np.searchsorted(self.knots_u, u, side="right") - 1, 0, len(self.knots_u) - 2)
        return self._s_of_u(u, seg)

    def u_of_s(self, s) -> np.ndarray:
        """The parameter ``u`` (m) where the arc length is ``s`` (m), by Newton's method per segment."""
        shape = np.shape(s)
        s = np.clip(np.asarray(s, float).ravel(), 0.0, self.length)
        seg = np.clip(np.searchsorted(self.knots_s, s, side="right") - 1, 0, len(self.knots_s) - 2)
        lo, hi = self.knots_u[seg], self.knots_u[seg + 1]
        u = lo + (hi - lo) * (s - self.knots_s[seg]) / (self.knots_s[seg + 1] - self.knots_s[seg])
        for _ in range(8):
            u = np.clip(u - (self._s_of_u(u, seg) - s) / self._speed(u), lo, hi)
        return u.reshape(shape)

    def position(self, s) -> np.ndarray:
        """``p(s)``, shape ``shape(s) + (2,)``, m (world frame)."""
        return self._g(self.u_of_s(s))

    def curvature_at_u(self, u) -> np.ndarray:
        """Signed curvature (1/m, CCW positive) at the parameter ``u``."""
        d1, d2 = self._g(u, 1), self._g(u, 2)
        speed = np.hypot(d1[..., 0], d1[..., 1])
        return (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / speed ** 3

    def sharpest(self) -> tuple[float, float, float]:
        """``(smallest |g'|, largest |kappa| (1/m), u (m) where kappa peaks)`` over 16 samples per
        segment: a cusp (``|g'|`` near 0) or a near reversal (a radius far below the point spacing)."""
        seg = np.diff(self.knots_u)
        u = (self.knots_u[:-1, None] + seg[:, None] * np.linspace(0.0, 1.0, 16)[None, :]).ravel()
        d1, d2 = self._g(u, 1), self._g(u, 2)
        speed = np.hypot(d1[..., 0], d1[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = np.abs(d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / speed ** 3
        kappa = np.where(speed > 0, kappa, np.inf)
        i = int(np.argmax(kappa))
        return float(np.min(speed)), float(kappa[i]), float(u[i])


def _interpolating(u: np.ndarray, xy: np.ndarray, tangents: tuple | None):
    """``(g, knots_u, boundary)`` of the cubic spline through every point (not-a-knot ends, or the
    unit ``tangents`` at both ends)."""
    from scipy.interpolate import CubicSpline  # noqa: PLC0415 (keeps `import flatrack` light)

    if tangents is None:
        return CubicSpline(u, xy, bc_type="not-a-knot"), u, "not-a-knot"
    start, end = (np.array(t) for t in tangents)
    return CubicSpline(u, xy, bc_type=((1, start), (1, end))), u, "end tangents"


def _smoothing(u: np.ndarray, xy: np.ndarray, tolerance: float):
    """``(g, knots_u, boundary)`` of a smoothing cubic spline (FITPACK's ``splprep``) within
    ``tolerance`` (m) of every point at the point's own parameter, through the end points.

    The smoothing factor starts at ``N tolerance^2`` (an RMS residual of ``tolerance``) and is
    halved until the largest residual is within ``tolerance``.
    """
    from scipy.interpolate import BSpline, splprep  # noqa: PLC0415

    weights = np.ones(len(u))
    weights[0] = weights[-1] = 1e6                       # the path's start and goal, to 1e-6 tolerance
    factor = len(u) * tolerance ** 2
    for _ in range(40):
        (knots, coeffs, k), _ = splprep([xy[:, 0], xy[:, 1]], u=u, w=weights, k=3, s=factor, quiet=1)
        bx, by = BSpline(knots, coeffs[0], k), BSpline(knots, coeffs[1], k)
        if np.max(np.hypot(bx(u) - xy[:, 0], by(u) - xy[:, 1])) <= tolerance:
            break
        factor *= 0.5
    else:  # pragma: no cover - FITPACK interpolates once the factor is small enough
        raise FlatrackError(f"from_path: no smoothing spline within tolerance = {tolerance:g} m of the points")

    def g(t, nu=0):
        return np.stack([bx(t, nu), by(t, nu)], axis=-1)

    return g, np.unique(knots[(knots >= u[0]) & (knots <= u[-1])]), f"smoothing within {tolerance:g} m"


def path_curve(xy: np.ndarray, headings: np.ndarray | None, use: str, tolerance: float) -> PathCurve:
    """The C2 curve through ``xy`` (N, 2) (m), or within ``tolerance`` (m) of it if > 0; with
    ``use = "ends"`` its end tangents are the first and last ``headings`` (rad, CCW from +x)."""
    if use not in HEADINGS:
        raise FlatrackError(f"from_path: headings must be one of {', '.join(HEADINGS)}, got {use!r}")
    if not (isinstance(tolerance, (int, float)) and 0.0 <= tolerance <= 1e3):
        raise FlatrackError(f"from_path: tolerance must be in [0, 1000] m, got {tolerance!r}")
    tangents = None
    if use == "ends":
        if headings is None:
            raise FlatrackError('from_path: headings = "ends" needs points of [x, y, heading]')
        if tolerance > 0:
            raise FlatrackError('from_path: headings = "ends" needs tolerance = 0 (a smoothing spline takes no '
                                "end tangents)")
        tangents = tuple((math.cos(h), math.sin(h)) for h in (headings[0], headings[-1]))
    chord = np.hypot(*np.diff(xy, axis=0).T)
    u = np.concatenate([[0.0], np.cumsum(chord)])
    # Up to 3 points the cubic through them is already the smoothest curve (FITPACK needs 4).
    smooth = tolerance > 0 and len(u) > 3
    g, knots, boundary = _smoothing(u, xy, tolerance) if smooth else _interpolating(u, xy, tangents)
    curve = PathCurve(g, knots, float(np.median(chord)), boundary)
    smallest, kappa, where = curve.sharpest()
    if smallest < 1e-3 or kappa * curve.spacing > SHARPEST_TURN:
        i = int(np.clip(np.searchsorted(u, where) - 1, 0, len(u) - 2))
        raise FlatrackError(f"from_path: the curve through the points turns back on itself between points {i} "
                            f"and {i + 1} (radius {1 / kappa:.2g} m, under 1 % of the point spacing: the path "
                            "reverses there; split it into forward paths, or give a tolerance)")
    return curve


def speed_caps(kappa, v_max: float, omega_max: float, lateral_max: float, wheel_max: float,
               robot: DifferentialDrive) -> np.ndarray:
    """Largest speed (m/s) at curvature ``kappa`` (1/m) under each velocity-type limit (see the module)."""
    k = np.abs(np.asarray(kappa, float))
    with np.errstate(divide="ignore"):
        caps = np.minimum(v_max, omega_max / k)
        caps = np.minimum(caps, np.sqrt(lateral_max / k))
    return np.minimum(caps, wheel_max * robot.wheel_radius / (1.0 + 0.5 * k * robot.track_width))


def _grid_curvature(curve: PathCurve, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``(grid s (count,), largest |kappa| within a cell of each grid point)`` on a uniform arc-length grid."""
    grid = np.linspace(0.0, curve.length, count)
    fine_s = np.linspace(0.0, curve.length, 4 * (count - 1) + 1)
    # The curvature of a cubic spline peaks at its knots or between them: 16 samples per segment.
    u_fine = np.concatenate([curve.u_of_s(fine_s),
                             (curve.knots_u[:-1, None] + np.diff(curve.knots_u)[:, None]
                              * np.linspace(0.0, 1.0, 16, endpoint=False)[None, :]).ravel(), curve.knots_u[-1:]])
    s_fine = np.concatenate([fine_s, curve.s_of_u(u_fine[len(fine_s):])])
    kappa = np.abs(curve.curvature_at_u(u_fine))
    cell = np.clip(np.searchsorted(grid, s_fine, side="right") - 1, 0, count - 2)
    cell_max = np.zeros(count - 1)
    np.maximum.at(cell_max, cell, kappa)
    around = np.maximum(np.concatenate([[0.0], cell_max]), np.concatenate([cell_max, [0.0]]))
    return grid, around


class SpeedProfile:
    """TOPP-RA's profile: speed ``sd`` (m/s) at the grid ``s`` (m) with constant ``sdd`` (m/s^2) per cell.

    Attributes
    ----------
    times : ndarray (K + 1,)
        Time (s) at each grid point, from 0.
    """

    def __init__(self, s: np.ndarray, sd: np.ndarray):
        self.s, self.sd = s, sd
        ds = np.diff(s)
        dt = 2.0 * ds / (sd[:-1] + sd[1:])
        self.times = np.concatenate([[0.0], np.cumsum(dt)])
        self.sdd = (sd[1:] - sd[:-1]) / dt
        # Integral of s(t) from 0 to each grid time (s(t) is quadratic on each cell).
        self._area = np.concatenate([[0.0], np.cumsum(s[:-1] * dt + 0.5 * sd[:-1] * dt ** 2
                                                      + self.sdd * dt ** 3 / 6.0)])

    @property
    def duration(self) -> float:
        """Time from rest to rest, s."""
        return float(self.times[-1])

    def values(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(int_0^t s, s, s', s'')`` at ``t`` (s), extended at rest before 0 and after the end."""
        t = np.asarray(t, float)
        end = self.duration
        tc = np.clip(t, 0.0, end)
        i = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, len(self.sdd) - 1)
        h = tc - self.times[i]
        s0, v0, a = self.s[i], self.sd[i], self.sdd[i]
        pos = s0 + v0 * h + 0.5 * a * h ** 2
        area = self._area[i] + s0 * h + 0.5 * v0 * h ** 2 + a * h ** 3 / 6.0
        area = np.where(t > end, area + self.s[-1] * (t - end), np.where(t < 0.0, 0.0, area))
        inside = (t >= 0.0) & (t <= end)
        return area, np.where(t < 0.0, 0.0, pos), np.where(inside, v0 + a * h, 0.0), np.where(inside, a, 0.0)


def _windowed_min(values: np.ndarray, half_widths: np.ndarray) -> np.ndarray:
    """``min(values[i - w_i : i + w_i + 1])`` for each ``i`` (a sparse table: O(n log n))."""
    n = len(values)
    table = [values]
    while 2 ** len(table) <= n:
        prev, shift = table[-1], 2 ** (len(table) - 1)
        table.append(np.minimum(prev[:-shift], prev[shift:]))
    index = np.arange(n)
    lo, hi = np.maximum(index - half_widths, 0), np.minimum(index + half_widths, n - 1)
    level = np.floor(np.log2(hi - lo + 1)).astype(int)
    out = np.empty(n)
    for j in np.unique(level):
        at = level == j
        out[at] = np.minimum(table[j][lo[at]], table[j][hi[at] - 2 ** j + 1])
    return out


def optimal_profile(grid: np.ndarray, kappa: np.ndarray, robot: DifferentialDrive, caps: dict,
                    tau: float = 0.0) -> SpeedProfile:
    """The time-optimal rest-to-rest :class:`SpeedProfile` of TOPP-RA under ``caps`` on the uniform
    arc-length ``grid`` (m) with the largest ``|kappa|`` (1/m) around each grid point.

    ``caps`` holds ``v_max`` (m/s), ``omega_max`` (rad/s), ``lateral_max``, ``a_max`` (m/s^2) and
    ``wheel_max`` (rad/s). With ``tau`` (s) > 0 the speed cap at each point ``x`` is the least
    within ``tau (cap(x) + a_max tau)`` of it, the most a window of ``tau`` seconds through ``x``
    can cover (the speed changes by at most ``a_max tau`` within it): a moving average of the
    profile over such windows then stays within the caps, since each speed it averages is below
    the cap everywhere the window covers.
    """
    ta = require("toppra", feature="trajectories.from_path")
    logging.getLogger("toppra").setLevel(logging.ERROR)   # its per-step warnings: the result is checked
    vcap = speed_caps(kappa, caps["v_max"], caps["omega_max"], caps["lateral_max"], caps["wheel_max"], robot)
    if tau > 0.0:
        reach = tau * (vcap + caps["a_max"] * tau)
        cells = np.minimum(np.ceil(reach / (grid[1] - grid[0])), len(grid)).astype(int)
        vcap = _windowed_min(vcap, cells)
    by_point = dict(zip(grid.tolist(), vcap.tolist()))

    def velocity_limits(s):
        cap = by_point.get(float(s))
        cap = float(np.interp(s, grid, vcap)) if cap is None else cap
        return np.array([[-cap, cap]])

    path = ta.SplineInterpolator(grid, grid[:, None])        # q(s) = s: q' = 1, q'' = 0
    constraints = [ta.constraint.JointVelocityConstraintVarying(velocity_limits),
                   ta.constraint.JointAccelerationConstraint(np.array([[-caps["a_max"], caps["a_max"]]]))]
    algorithm = ta.algorithm.TOPPRA(constraints, path, gridpoints=grid, solver_wrapper="seidel")
    _, sd, _ = algorithm.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise FlatrackError("from_path: TOPP-RA found no rest-to-rest timing of the path under these limits")
    sd = np.clip(np.asarray(sd, float), 0.0, vcap)
    sd[0] = sd[-1] = 0.0
    if np.any(sd[1:-1] <= 0.0):
        raise FlatrackError("from_path: TOPP-RA's timing stops inside the path (a speed cap of 0)")
    return SpeedProfile(grid, sd)


def smoothed_profile(profile: SpeedProfile, tau: float):
    """``s_tau(t)`` and its derivatives: the function ``t -> (s, s', s'', s''')`` (m, m/s^k) on
    ``[0, duration + tau]`` (see the module, step 4)."""
    def evaluate(t):
        now, before = profile.values(t), profile.values(np.asarray(t, float) - tau)
        return tuple((a - b) / tau for a, b in zip(now, before))
    return evaluate


def sample_times(profile: SpeedProfile, tau: float, step: float) -> np.ndarray:
    """Times (s) at which :func:`timed_splines` samples ``s_tau``: every break of ``s_tau`` (where
    ``s''`` of TOPP-RA changes, and ``tau`` later) and a uniform grid of ``step``, on
    ``[0, duration + tau]``.

    ``s_tau`` is a cubic between its breaks (the moving average of a piecewise quadratic), so on a
    straight path a spline with knots there reproduces it exactly, and on a curve closely.
    """
    sdd = np.concatenate([[0.0], profile.sdd, [0.0]])
    jumps = profile.times[np.abs(np.diff(sdd)) > 1e-9 * np.max(np.abs(sdd))]
    breaks = np.unique(np.concatenate([jumps, jumps + tau]))
    end = profile.duration + tau
    uniform = np.linspace(0.0, end, math.ceil(end / step) + 1)
    # Uniform samples closer than step / 4 to a break would only make short, ill-shaped pieces.
    near = np.searchsorted(breaks, uniform)
    gap = np.minimum(np.abs(uniform - breaks[np.clip(near - 1, 0, len(breaks) - 1)]),
                     np.abs(breaks[np.clip(near, 0, len(breaks) - 1)] - uniform))
    times = np.unique(np.concatenate([breaks, uniform[gap > 0.25 * step], [0.0, end]]))
    return times[(times >= 0.0) & (times <= end)]


def timed_splines(curve: PathCurve, evaluate, t: np.ndarray) -> tuple:
    """C2 cubic splines ``x(t), y(t)`` (m) through ``p(s_tau(t))`` at the increasing times ``t`` (s),
    with zero velocity and acceleration at both ends.

    Two conditions per end need two more knots than samples: one in the middle of the first and
    of the last interval. The end pieces are then ``p0 + c t^3`` (the true motion from rest of
    ``s_tau``, whose acceleration starts at 0): the direction of motion is fixed on them, so the
    turn rate stays 0 down to rest instead of swinging where the speed vanishes.

    Returns
    -------
    (PPoly, PPoly)
        SciPy ``PPoly`` of ``x(t)`` and ``y(t)``, strictly increasing breakpoints (the C core's layout).
    """
    from scipy.interpolate import PPoly, make_interp_spline  # noqa: PLC0415

    end = float(t[-1])
    xy = curve.position(evaluate(t)[0])
    xy[0], xy[-1] = curve.position(0.0), curve.position(curve.length)
    knots = np.concatenate([[0.0] * 4, [0.5 * t[1]], t[1:-1], [0.5 * (t[-2] + end)], [end] * 4])
    at_rest = [(1, 0.0), (2, 0.0)]
    splines = []
    for axis in range(2):
        pp = PPoly.from_spline(make_interp_spline(t, xy[:, axis], k=3, t=knots, bc_type=(at_rest, at_rest)))
        keep = np.flatnonzero(np.diff(pp.x) > 0.0)
        coeffs = pp.c[:, keep]
        # The first piece is p0 + c t^3: its t and t^2 terms are conversion rounding (about 1e-12),
        # which would turn the direction of motion where the speed is below 1e-8 m/s.
        coeffs[1:3, 0] = 0.0
        splines.append(PPoly(coeffs, np.concatenate([pp.x[keep], pp.x[keep[-1] + 1:keep[-1] + 2]])))
    return tuple(splines)


def limit_ratios(splines: tuple, robot: DifferentialDrive, caps: dict, per_segment: int = 8,
                 refined: int = 64) -> dict:
    """Largest value / cap of each limited quantity of the timed reference.

    On ``per_segment`` evenly spaced times per spline segment and the knots, then again on
    ``refined`` times per segment in the segments where some quantity is above 98 % of its cap
    (and their neighbours): a sharp turn taken slowly can peak between the first samples.

    Returns
    -------
    dict
        ``speed``, ``turn_rate``, ``tangential_accel``, ``lateral_accel``, ``wheel_speed``:
        each the largest ratio (dimensionless; <= 1 within the cap).
    """
    breaks = splines[0].x
    count = len(breaks) - 1
    largest = dict.fromkeys(_CAP_OF, 0.0)
    near = np.zeros(count, bool)
    # In chunks of segments: the samples and their quantities take about 0.2 kB each.
    for first in range(0, count, _CHECK_CHUNK // per_segment):
        segments = np.arange(first, min(first + _CHECK_CHUNK // per_segment, count))
        ratios = _ratio_arrays(_segment_times(breaks, segments, per_segment), splines, robot, caps)
        _fold(largest, ratios)
        peak = np.max(np.stack(list(ratios.values())), axis=0)[:-1].reshape(-1, per_segment).max(axis=1)
        near[segments] = peak > 0.98
    near = np.flatnonzero(near | np.roll(near, 1) | np.roll(near, -1))
    for first in range(0, len(near), _CHECK_CHUNK // refined):
        _fold(largest, _ratio_arrays(_segment_times(breaks, near[first:first + _CHECK_CHUNK // refined], refined),
                                     splines, robot, caps))
    return largest


#: Samples per chunk of :func:`limit_ratios` (about 50 MB of temporaries).
_CHECK_CHUNK = 262_144


def _fold(largest: dict, ratios: dict) -> None:
    """Raise each entry of ``largest`` to the largest of the arrays in ``ratios``."""
    for key, value in ratios.items():
        largest[key] = max(largest[key], float(np.max(value)))


def _segment_times(breaks: np.ndarray, segments: np.ndarray, per_segment: int) -> np.ndarray:
    """``per_segment`` evenly spaced times (s) in each of ``segments`` (indices), and the last break."""
    frac = np.linspace(0.0, 1.0, per_segment + 1)[:-1]
    starts, widths = breaks[segments], breaks[segments + 1] - breaks[segments]
    return np.concatenate([(starts[:, None] + widths[:, None] * frac[None, :]).ravel(), breaks[-1:]])


def _ratio_arrays(t: np.ndarray, splines: tuple, robot: DifferentialDrive, caps: dict) -> dict:
    """Value / cap of each limited quantity at the times ``t`` (s) (see :func:`reference_ratios`)."""
    return reference_ratios(np.stack([sp(t, 1) for sp in splines]), np.stack([sp(t, 2) for sp in splines]),
                            robot, caps, reduce=False)


def reference_ratios(vel: np.ndarray, acc: np.ndarray, robot: DifferentialDrive, caps: dict,
                     reduce: bool = True) -> dict:
    """Value / cap of each limited quantity, from the reference velocity and acceleration
    ``(2, T)`` (m/s, m/s^2): the largest (``reduce``) or per time (arrays (T,)); the turn rate as
    ``|p' x p''| / |p'|^2`` where the speed exceeds 1e-9 m/s."""
    speed = np.hypot(vel[0], vel[1])
    moving = speed > 1e-9
    cross = vel[0] * acc[1] - vel[1] * acc[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        tangential = np.where(moving, (vel[0] * acc[0] + vel[1] * acc[1]) / speed, np.hypot(acc[0], acc[1]))
        lateral = np.where(moving, np.abs(cross) / speed, 0.0)
        omega = np.where(moving, cross / speed ** 2, 0.0)
    left, right = wheel_speeds(speed, omega, robot.wheel_radius, robot.track_width)
    ratios = {"speed": speed / caps["v_max"], "turn_rate": np.abs(omega) / caps["omega_max"],
              "tangential_accel": np.abs(tangential) / caps["a_max"], "lateral_accel": lateral / caps["lateral_max"],
              "wheel_speed": np.maximum(np.abs(left), np.abs(right)) / caps["wheel_max"]}
    return {key: float(np.max(value)) for key, value in ratios.items()} if reduce else ratios


def path_caps(limits: Limits, lateral_accel_max: float | None, fraction: float) -> dict:
    """The caps the reference must keep (``fraction`` of each limit), refused when a timing cannot exist."""
    if not isinstance(limits, Limits):
        raise FlatrackError("from_path: limits are required (a flatrack.core.law.Limits, e.g. "
                            "Limits.preset(name) with a finite a_max)")
    if not (isinstance(fraction, (int, float)) and 0.0 < fraction <= 1.0):
        raise FlatrackError(f"from_path: limit_fraction must be in (0, 1], got {fraction!r}")
    lateral = limits.a_max if lateral_accel_max is None else float(lateral_accel_max)
    if not lateral > 0.0:
        raise FlatrackError(f"from_path: lateral_accel_max must be > 0 (m/s^2; inf for none), got {lateral!r}")
    if not math.isfinite(limits.a_max):
        raise FlatrackError("from_path: limits.a_max is inf; a rest-to-rest timing needs a finite tangential "
                            "acceleration limit (m/s^2; in a scenario, [robot] a_max)")
    if not (math.isfinite(limits.v_max) or math.isfinite(limits.wheel_speed_max)):
        raise FlatrackError("from_path: limits.v_max and limits.wheel_speed_max are both inf; the speed needs "
                            "a finite limit")
    return {"v_max": fraction * limits.v_max, "omega_max": fraction * limits.omega_max,
            "lateral_max": fraction * lateral, "a_max": fraction * limits.a_max,
            "wheel_max": fraction * limits.wheel_speed_max}


#: The cap of :func:`path_caps` that bounds each quantity of :func:`limit_ratios`.
_CAP_OF = {"speed": "v_max", "turn_rate": "omega_max", "tangential_accel": "a_max", "lateral_accel": "lateral_max",
           "wheel_speed": "wheel_max"}


def _tightened(caps: dict, ratios: dict) -> dict:
    """``caps`` with each cap whose quantity exceeds it (ratio > 1) lowered by that ratio and 0.1 % more."""
    return {**caps, **{_CAP_OF[name]: caps[_CAP_OF[name]] * 0.999 / ratio
                       for name, ratio in ratios.items() if ratio > 1.0}}


def grid_count(curve: PathCurve) -> int:
    """Grid points of TOPP-RA: spacing at most half the median point spacing and 0.2 % of the length
    (TOPP-RA switches between its bounds at grid points: the time lost is about a cell per switch)."""
    spacing = min(0.5 * curve.spacing, 0.002 * curve.length)
    return int(min(math.ceil(curve.length / spacing) + 1, 20_001))


def time_path(points, robot: DifferentialDrive, limits: Limits, headings: str, tolerance: float,
              lateral_accel_max: float | None, limit_fraction: float, smoothing_window: float,
              max_abs: float) -> tuple[tuple, dict]:
    """The timed splines of :func:`flatrack.core.trajectories.from_path` and a report; ``max_abs``
    bounds the points' coordinates (m) and headings (rad).

    Returns
    -------
    splines : (CubicSpline, CubicSpline)
        ``x(t)``, ``y(t)`` (m) on ``[0, duration]`` (s).
    info : dict
        ``duration_s``, ``optimal_duration_s`` (TOPP-RA's under the caps), ``tau_s`` (moving-average
        window), ``tightening`` (cap name -> the factor it was lowered by to absorb the smoothing and
        the interpolation; empty if none was), ``length_m``, ``segments``, ``ratios``
        (:func:`limit_ratios` of the result), ``boundary`` (the curve's end conditions).
    """
    if not isinstance(robot, DifferentialDrive):
        raise FlatrackError("from_path: robot must be a flatrack.core.robot.DifferentialDrive")
    if not (isinstance(smoothing_window, (int, float)) and 0.0 < smoothing_window <= 1.0):
        raise FlatrackError(f"from_path: smoothing_window must be in (0, 1], got {smoothing_window!r}")
    xy, heading_values = _points(points, max_abs)
    caps = path_caps(limits, lateral_accel_max, limit_fraction)
    curve = path_curve(xy, heading_values, headings, tolerance)
    grid, kappa = _grid_curvature(curve, grid_count(curve))
    optimum = optimal_profile(grid, kappa, robot, caps)          # the optimum, for the report
    used, peak = caps, float(np.max(optimum.sd))
    profile = optimum
    for attempt in range(MAX_TIGHTENINGS + 1):
        if attempt:
            # From the second re-timing on, the caps are their least within the distance a window of
            # the moving average covers (its length is at most smoothing_window peak / a_max: a
            # profile's peak never grows when its caps fall), which keeps the average within them;
            # this costs time where the caps dip (sharp or noisy turns), hence not at first.
            window = smoothing_window * peak / used["a_max"] if attempt >= 2 else 0.0
            profile = optimal_profile(grid, kappa, robot, used, window)
        peak = float(np.max(profile.sd))
        tau = smoothing_window * peak / used["a_max"]
        end = profile.duration + tau
        # Count the segments before making them: the breaks of s_tau (two per switch of s''), and
        # uniform samples at most a window and half a point spacing (at the peak speed) apart;
        # from the third re-timing on, twice as many each time (the excess may be the
        # interpolation's, which lower caps alone reduce only slowly).
        step = min(tau, 0.5 * curve.spacing / peak, end / 16) / 2 ** max(0, attempt - 2)
        segments = math.ceil(end / step) + 2 * len(profile.sdd)
        if segments > MAX_PATH_SEGMENTS:
            raise FlatrackError(f"from_path: the timed path needs {count_text(segments)} spline segments, more "
                                f"than the cap of {count_text(MAX_PATH_SEGMENTS)} (a long or finely spaced path "
                                "for the speed: give a shorter one or fewer points, or raise tolerance or "
                                "smoothing_window)")
        times = sample_times(profile, tau, step)
        segments = len(times) - 1
        splines = timed_splines(curve, smoothed_profile(profile, tau), times)
        ratios = limit_ratios(splines, robot, caps)
        if max(ratios.values()) <= 1.0 + 1e-12:        # rounding: the caps are met exactly on straight runs
            return splines, {"duration_s": end, "optimal_duration_s": optimum.duration, "tau_s": tau,
                             "tightening": {key: used[key] / caps[key] for key in caps if used[key] != caps[key]},
                             "length_m": curve.length, "segments": segments, "ratios": ratios,
                             "boundary": curve.boundary}
        used = _tightened(used, ratios)
    worst = max(ratios, key=ratios.get)
    raise FlatrackError(f"from_path: the timed path exceeds {worst} by {100 * (ratios[worst] - 1):.2g} % after "
                        f"{MAX_TIGHTENINGS} tightenings of its caps")
