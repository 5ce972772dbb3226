"""A stated distribution of the initial error, and the initial states the tuner checks it on.

A robot rarely starts exactly where a scenario says. ``[tune.initial_error]``
states how far off it may start, about the scenario's initial state
``(x, y, theta, u)`` (m, m, rad, m/s; world frame, heading CCW from +x):

- ``distribution = "box"``: each of x, y, theta, u within ``+-`` its half-width;
- ``distribution = "normal"``: each independent ``N(0, std^2)``; with a
  ``confidence`` level c the tuner covers the box of ``+-k std`` that holds all
  components together with probability c (``(2 Phi(k) - 1)^m = c`` over the m
  components with a nonzero std); without one, only the seeded draws.

:meth:`InitialErrorSpread.extreme_states` gives the states on which the worst
case of a convex figure over the box is found; :meth:`InitialErrorSpread.draws`
the seeded draws added for the figures that are not convex. Why the split
(see :func:`flatrack.core.tuning.worst_case`): where no limit binds the error
is linear in ``(e(0), e'(0))``, ``e(t) = phi(t) e(0) + psi(t) e'(0)``, so at
each time the outer-loop acceleration ``p_d'' + e''``, its part ``e''`` beyond the
reference's and the velocity ``p_d' + e'`` are affine in ``(e(0), e'(0))`` and
their norms convex; the peak of a convex function over a convex set is attained
at an extreme point of the set. ``e(0)`` is linear in (x, y), whose extreme
points are the box's vertices; ``e'(0) = u (cos theta, sin theta) - p_d'(0)``
ranges over an annular sector, whose convex hull is spanned by the arcs at the
two speed ends. Each arc is enclosed in its circumscribed polygon (the tangents
at evenly spaced headings), whose corners lie at most :data:`ARC_SLACK` of the
speed outside the arc: the worst case over these finitely many states bounds
the worst case over the box from above, and exceeds it by at most the effect of
that much extra speed. The turn rate, the tangential acceleration and the wheel
speeds are not convex in the initial state: they are evaluated on the same
states plus the draws, a check rather than a bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatrack.core.parameters import default

__all__ = ["DISTRIBUTIONS", "ARC_SLACK", "InitialErrorSpread", "TuneSettings", "confidence_multiplier"]

#: Kinds of :class:`InitialErrorSpread`.
DISTRIBUTIONS = ("box", "normal")
#: Largest relative amount by which a corner of a heading arc's circumscribed polygon lies outside the
#: arc (``1 / cos(delta / 2) - 1`` for the angular step delta): 1 % of the speed.
ARC_SLACK = 0.01
#: The components, in the order of a state row: x (m), y (m), theta (rad), u (m/s).
COMPONENTS = ("x", "y", "theta", "u")


def confidence_multiplier(confidence: float, components: int) -> float:
    """``k`` such that ``m`` independent standard normals all lie within ``+-k`` with probability ``confidence``.

    ``(2 Phi(k) - 1)^m = c``, so ``k = Phi^-1((1 + c^(1/m)) / 2)``.
    """
    from scipy.stats import norm  # noqa: PLC0415

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return float(norm.ppf(0.5 * (1.0 + confidence ** (1.0 / max(components, 1)))))


@dataclass(frozen=True)
class InitialErrorSpread:
    """How far off the scenario's initial state the robot may start (the ``[tune.initial_error]`` table).

    Attributes
    ----------
    distribution : {"box", "normal"}
    x, y : float
        Half-width (box) or standard deviation (normal) of the initial position, m (world frame).
    theta : float
        Of the initial heading, rad (at most pi).
    u : float
        Of the initial speed state, m/s.
    confidence : float or None
        ``normal``: the probability the covered box holds (None: the draws only). ``box``: None.
    samples : int
        Seeded draws added to the extreme states (:meth:`draws`).
    seed : int
        Seed of the draws.
    """

    distribution: str = default("tune.initial_error.distribution")
    x: float = default("tune.initial_error.x")
    y: float = default("tune.initial_error.y")
    theta: float = default("tune.initial_error.theta")
    u: float = default("tune.initial_error.u")
    confidence: float | None = default("tune.initial_error.confidence")
    samples: int = default("tune.initial_error.samples")
    seed: int = default("tune.initial_error.seed")

    def __post_init__(self):
        from flatrack.core.parameters import param  # noqa: PLC0415

        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"tune.initial_error.distribution: must be one of {', '.join(DISTRIBUTIONS)}, "
                             f"got {self.distribution!r}")
        for key in COMPONENTS + ("samples", "seed"):
            value, p = getattr(self, key), param(f"tune.initial_error.{key}")
            integer = p.kind == "integer"
            ok = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
                  and p.contains(value) and (not integer or value == int(value)))
            if not ok:
                what = "a whole number" if integer else "a number"
                raise ValueError(f"tune.initial_error.{key}: must be {what} in {p.range_text()}, got {value!r}")
        if self.confidence is not None:
            if self.distribution == "box":
                raise ValueError("tune.initial_error.confidence: applies to a normal distribution (a box is covered "
                                 "whole)")
            p = param("tune.initial_error.confidence")
            if not (isinstance(self.confidence, (int, float)) and math.isfinite(self.confidence)
                    and p.contains(self.confidence)):
                raise ValueError(f"tune.initial_error.confidence: must be in {p.range_text()}, got {self.confidence!r}")
        if self.distribution == "normal" and self.confidence is None and self.samples == 0:
            raise ValueError("tune.initial_error.samples: a normal distribution without a confidence level needs "
                             "draws (samples >= 1)")
        if not any(getattr(self, k) for k in COMPONENTS):
            raise ValueError("tune.initial_error: every spread (x, y, theta, u) is 0; give at least one")

    @property
    def spreads(self) -> np.ndarray:
        """``(x, y, theta, u)`` half-widths or standard deviations, shape (4,)."""
        return np.array([self.x, self.y, self.theta, self.u], float)

    def half_widths(self) -> np.ndarray | None:
        """Half-widths of the covered box, shape (4,) (m, m, rad, m/s); None: nothing covered but the draws."""
        if self.distribution == "box":
            return self.spreads
        if self.confidence is None:
            return None
        k = confidence_multiplier(self.confidence, int(np.count_nonzero(self.spreads)))
        return np.minimum(k * self.spreads, [math.inf, math.inf, math.pi, math.inf])

    def extreme_states(self, nominal, u_bounds=(-math.inf, math.inf)) -> np.ndarray:
        """The states whose worst case bounds that of every convex figure over the covered box (module docstring).

        Parameters
        ----------
        nominal : (x, y, theta, u)
            The scenario's initial state, m, m, rad, m/s.
        u_bounds : (lo, hi)
            The controller's speed bounds, m/s (the speed state starts clipped to them).

        Returns
        -------
        ndarray, shape (S, 4)
            Rows ``(x, y, theta, u)``; empty (0, 4) without a covered box. The (x, y) vertices times
            the two speed ends times each speed end's heading arc: its two ends and the corners of its
            circumscribed polygon (at speed ``u / cos(delta / 2)``, so not clipped).
        """
        half = self.half_widths()
        if half is None:
            return np.zeros((0, 4))
        x0, y0, th0, u0 = (float(v) for v in nominal)
        xs = sorted({x0 - half[0], x0 + half[0]})
        ys = sorted({y0 - half[1], y0 + half[1]})
        lo, hi = u_bounds
        us = sorted({min(max(u0 - half[3], lo), hi), min(max(u0 + half[3], lo), hi)})
        arc = self._arc(th0, float(half[2]))
        rows = [(x, y, th, u * scale) for x in xs for y in ys for u in us for th, scale in arc]
        return np.unique(np.array(rows, float), axis=0)

    @staticmethod
    def _arc(theta0: float, half: float) -> list[tuple[float, float]]:
        """(heading rad, speed factor) of the circumscribed polygon of the arc ``theta0 +- half``."""
        if half == 0.0:
            return [(theta0, 1.0)]
        step_max = 2.0 * math.acos(1.0 / (1.0 + ARC_SLACK))
        n = max(1, math.ceil(2.0 * half / step_max))
        step = 2.0 * half / n
        ends = [(theta0 - half, 1.0), (theta0 + half, 1.0)]
        corners = [(theta0 - half + (j + 0.5) * step, 1.0 / math.cos(0.5 * step)) for j in range(n)]
        return ends + corners

    def draws(self, nominal, count: int | None = None, seed: int | None = None) -> np.ndarray:
        """``count`` (default :attr:`samples`) seeded draws of the initial state, shape (count, 4).

        Box: uniform in the box; normal: independent normal components. ``seed`` (default :attr:`seed`)
        seeds NumPy's PCG64.
        """
        n = self.samples if count is None else int(count)
        rng = np.random.default_rng(self.seed if seed is None else seed)
        spread = self.spreads
        noise = rng.uniform(-1.0, 1.0, (n, 4)) if self.distribution == "box" else rng.standard_normal((n, 4))
        return np.asarray(nominal, float)[None, :] + noise * spread[None, :]

    def describe(self) -> str:
        """One line: the distribution and its spreads."""
        what = "half-widths" if self.distribution == "box" else "std"
        text = (f"{self.distribution} initial error, {what} x {self.x:g} m, y {self.y:g} m, theta {self.theta:g} rad, "
                f"u {self.u:g} m/s")
        if self.confidence is not None:
            k = confidence_multiplier(self.confidence, int(np.count_nonzero(self.spreads)))
            text += f", covered to {self.confidence:g} confidence (+-{k:.3g} std)"
        return text + f"; {self.samples} seeded draws (seed {self.seed})"


@dataclass(frozen=True)
class TuneSettings:
    """A scenario's ``[tune]`` table: what ``flatrack tune`` assumes beyond the scenario itself.

    Attributes
    ----------
    initial_error : InitialErrorSpread or None
        ``[tune.initial_error]``: the stated distribution of the initial error (None: the scenario's
        single initial state).
    """

    initial_error: InitialErrorSpread | None = None
