"""Sensor noise streams and faults, vectorised over a batch of R robots.

Every robot has its own random streams derived from its seed with
``numpy.random.SeedSequence(seed).spawn``: one child per sensor (and one for
the disturbance), so a robot's noise depends only on its seed, never on the
other robots in the batch or on which sensors are enabled. All draws of a
run are made up front (arrays of shape ``(n_samples, R, ...)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flatrack.simulation.sensing.config import Faults

__all__ = ["STREAMS", "robot_generators", "sample_steps", "Channel", "draw_faults", "wrap_angle",
           "magnetometer_heading"]

#: Stream index of each noise source in ``SeedSequence(seed).spawn(len(STREAMS))``.
STREAMS = ("lps", "gyro", "accel", "mag", "encoders", "disturbance")


def robot_generators(seeds: Sequence[int]) -> dict[str, list[np.random.Generator]]:
    """One generator per noise source and robot: ``{source: [Generator] * R}``."""
    out: dict[str, list[np.random.Generator]] = {name: [] for name in STREAMS}
    for seed in seeds:
        children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
        for name, child in zip(STREAMS, children):
            out[name].append(np.random.Generator(np.random.PCG64(child)))
    return out


def draw_normal(gens: list[np.random.Generator], n: int, channels: int) -> np.ndarray:
    """Standard normal draws, shape ``(n, R, channels)``, each robot from its own generator.

    The array is a view of robot-major storage ``(R, n, channels)``: each robot's draws are written
    in place, and the C loop reads them in that order without a copy.
    """
    out = np.empty((len(gens), n, channels))
    for g, row in zip(gens, out):
        g.standard_normal((n, channels), out=row)
    return out.swapaxes(0, 1)


def draw_uniform(gens: list[np.random.Generator], n: int) -> np.ndarray:
    """Uniform [0, 1) draws, shape ``(n, R)`` (a view of robot-major storage, as :func:`draw_normal`)."""
    out = np.empty((len(gens), n))
    for g, row in zip(gens, out):
        g.random(n, out=row)
    return out.swapaxes(0, 1)


def sample_steps(rate_hz: float, inner_rate_hz: float, n_steps: int) -> np.ndarray:
    """Boolean mask (n_steps + 1,) of the inner-loop steps at which a sensor of ``rate_hz`` samples.

    Sensors are sampled on the inner-loop grid: step ``k`` samples when
    ``floor(k rate / inner_rate)`` increases (and at ``k = 0``); a sensor faster
    than the inner loop samples at every step.
    """
    k = np.arange(n_steps + 1)
    if rate_hz >= inner_rate_hz:
        return np.ones(n_steps + 1, bool)
    count = np.floor(k * (rate_hz / inner_rate_hz) + 1e-9)
    mask = np.empty(n_steps + 1, bool)
    mask[0] = True
    mask[1:] = count[1:] > count[:-1]
    return mask


def wrap_angle(a):
    """Angle wrapped to [-pi, pi), rad."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def magnetometer_heading(theta, noise: np.ndarray, noise_std: float, hard_iron, soft_iron) -> np.ndarray:
    """Heading (rad) computed from a magnetometer reading.

    Parameters
    ----------
    theta : ndarray (R,)
        True heading, rad.
    noise : ndarray (R, 2)
        Standard normal draws.
    noise_std : float
        Noise per channel in units of the field norm.
    hard_iron : (float, float)
    soft_iron : 2x2 nested sequence
    """
    bx, by = np.cos(theta), -np.sin(theta)     # the world +x field seen in the body frame
    (a, b), (c, d) = soft_iron
    mx = a * bx + b * by + hard_iron[0] + noise_std * noise[:, 0]
    my = c * bx + d * by + hard_iron[1] + noise_std * noise[:, 1]
    return np.arctan2(-my, mx)


def draw_faults(faults: Faults, gens: list[np.random.Generator], sample_times: np.ndarray,
                channels: int) -> tuple[np.ndarray, np.ndarray | None]:
    """One sensor's faults over its samples, drawn after the sensor's own noise.

    Parameters
    ----------
    faults : Faults
    gens : list of Generator
        The sensor's per-robot generators (enabling a fault does not change the noise drawn before).
    sample_times : ndarray (n,)
        Times of the sensor's samples, s.
    channels : int
        Values per sample.

    Returns
    -------
    valid : ndarray of bool (n, R)
        False for a dropout or a sample inside an outage.
    outlier : ndarray (n, R, channels) or None
        The outlier added to each sample (0 where none), in the sensor's unit; None without outliers.
    """
    n, r = len(sample_times), len(gens)
    valid = draw_uniform(gens, n) >= faults.dropout_prob if faults.dropout_prob > 0 else np.ones((n, r), bool)
    for start, end in faults.outages:
        inside = (sample_times >= start) & (sample_times < end)
        valid[inside, :] = False
    outlier = None
    if faults.outlier_prob > 0 and faults.outlier_std > 0:
        hit = draw_uniform(gens, n) < faults.outlier_prob
        outlier = np.where(hit[:, :, None], faults.outlier_std * draw_normal(gens, n, channels), 0.0)
    return valid, outlier


class Channel:
    """Applies one sensor's faults to its successive samples.

    Parameters
    ----------
    faults : Faults
    valid, outlier : ndarray
        The fault draws of :func:`draw_faults`.
    """

    def __init__(self, faults: Faults, valid: np.ndarray, outlier: np.ndarray | None):
        self.faults = faults
        self.valid = valid
        self.outlier = outlier
        self._last: np.ndarray | None = None
        self._frozen: np.ndarray | None = None
        #: No fault configured: samples pass unchanged (callers may skip :meth:`apply`).
        self.trivial = (faults.dropout_prob == 0 and not faults.outages and self.outlier is None
                        and faults.stuck_from_s is None)

    def apply(self, j: int, t: float, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Faulty version of sample ``j`` taken at time ``t``: ``(value (R, ch), valid (R,))``."""
        if self.outlier is not None:
            value = value + self.outlier[j]
        stuck = self.faults.stuck_from_s
        if stuck is not None and t >= stuck:
            if self._frozen is None:
                self._frozen = (self._last if self._last is not None else value).copy()
            return self._frozen, np.ones(value.shape[0], bool)
        valid = self.valid[j]
        if self._last is None:
            self._last = value.copy()
        else:
            self._last = np.where(valid[:, None], value, self._last)
        return value, valid
