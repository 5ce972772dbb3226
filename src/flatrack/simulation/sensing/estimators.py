"""Heading fusion and position estimation, vectorised over a batch of R robots.

Headings are in rad, world frame, counter-clockwise from x, kept unwrapped;
innovations are wrapped to [-pi, pi). Rates in rad/s, positions in m.

- :class:`HeadingEKF`: two states (heading, gyro bias). Prediction with the
  gyro rate, updates with any absolute heading measurement (magnetometer,
  course over ground from two fixes), each with its own variance; updates
  outside ``gate_sigma`` standard deviations are rejected.
- :class:`ComplementaryHeading`: gyro integration corrected towards absolute
  headings with time constant ``tau`` (s); the gyro bias is estimated by an
  integral term with time constant ``bias_tau`` (s).
- :class:`PositionEstimator`: prediction between fixes by dead reckoning
  (speed from odometry or an integrated accelerometer, along the estimated
  heading), correction by a fraction of the fix innovation on each fix.
"""

from __future__ import annotations

import numpy as np

from flatrack.simulation.sensing.sensors import wrap_angle

__all__ = ["HeadingEKF", "ComplementaryHeading", "PositionEstimator"]


class HeadingEKF:
    """Extended Kalman filter on (heading, gyro bias).

    Parameters
    ----------
    theta0 : ndarray (R,)
        Initial heading estimate, rad.
    theta_std, bias_std : float
        Prior standard deviations, rad and rad/s.
    gyro_noise_std : float
        Gyro white noise per sample, rad/s.
    bias_walk : float
        Bias random-walk intensity, rad/s/sqrt(s).
    gate_sigma : float
        Reject a measurement whose innovation exceeds this many standard deviations.
    """

    def __init__(self, theta0, theta_std: float, bias_std: float, gyro_noise_std: float,
                 bias_walk: float, gate_sigma: float = 5.0):
        self.theta = np.array(theta0, float)
        self.bias = np.zeros_like(self.theta)
        self.p00 = np.full_like(self.theta, theta_std ** 2)
        self.p01 = np.zeros_like(self.theta)
        self.p11 = np.full_like(self.theta, max(bias_std, 1e-6) ** 2)
        self.q_gyro = gyro_noise_std ** 2
        self.q_walk = bias_walk ** 2
        self.gate_sigma = gate_sigma

    def predict(self, gyro_rate, dt: float) -> None:
        """Propagate over ``dt`` (s) with the measured rate (rad/s)."""
        self.theta = self.theta + (gyro_rate - self.bias) * dt
        # F = [[1, -dt], [0, 1]]; P <- F P F' + Q
        p00 = self.p00 - 2.0 * dt * self.p01 + dt * dt * self.p11 + self.q_gyro * dt * dt
        p01 = self.p01 - dt * self.p11
        self.p00, self.p01 = p00, p01
        self.p11 = self.p11 + self.q_walk * dt

    def update(self, measured, variance, mask=None, reference=None) -> np.ndarray:
        """Fuse an absolute heading measurement.

        Parameters
        ----------
        measured : ndarray (R,)
            Measured heading, rad.
        variance : float or ndarray (R,)
            Its variance, rad^2.
        mask : ndarray of bool (R,), optional
            Robots that have this measurement.
        reference : ndarray (R,), optional
            The estimate at the time the measurement refers to (delayed
            measurements); the innovation is applied to the current estimate.

        Returns
        -------
        ndarray of bool (R,)
            Robots whose measurement was accepted.
        """
        ref = self.theta if reference is None else reference
        innov = wrap_angle(measured - ref)
        s = self.p00 + variance
        accept = innov * innov <= (self.gate_sigma ** 2) * s
        if mask is not None:
            accept &= mask
        k0 = np.where(accept, self.p00 / s, 0.0)
        k1 = np.where(accept, self.p01 / s, 0.0)
        self.theta = self.theta + k0 * innov
        self.bias = self.bias + k1 * innov
        p00, p01, p11 = self.p00, self.p01, self.p11
        self.p00 = (1.0 - k0) * p00
        self.p01 = (1.0 - k0) * p01
        self.p11 = p11 - k1 * p01
        return accept


class ComplementaryHeading:
    """Complementary filter: gyro at high frequency, absolute heading at low frequency.

    Parameters
    ----------
    theta0 : ndarray (R,)
        Initial heading, rad.
    tau : float
        Crossover time constant, s: an absolute heading measurement arriving
        every ``dt_meas`` s pulls the estimate by ``dt_meas / tau`` of the innovation.
    bias_tau : float
        Time constant of the gyro-bias integral term, s.
    """

    def __init__(self, theta0, tau: float, bias_tau: float):
        self.theta = np.array(theta0, float)
        self.bias = np.zeros_like(self.theta)
        self.tau = tau
        self.bias_tau = bias_tau

    def predict(self, gyro_rate, dt: float) -> None:
        self.theta = self.theta + (gyro_rate - self.bias) * dt

    def update(self, measured, interval: float, mask=None, reference=None, weight: float = 1.0) -> np.ndarray:
        """Pull towards ``measured`` (rad); ``interval`` is the measurement period, s."""
        ref = self.theta if reference is None else reference
        innov = wrap_angle(measured - ref)
        gain = min(1.0, weight * interval / self.tau)
        use = np.ones(self.theta.shape, bool) if mask is None else mask
        self.theta = self.theta + np.where(use, gain * innov, 0.0)
        # Persistent innovation means the gyro reads high: a positive innovation lowers the bias.
        self.bias = self.bias - np.where(use, gain * innov / self.bias_tau, 0.0)
        return use


class PositionEstimator:
    """Position (m) and speed (m/s) along the heading, between and at fixes.

    Parameters
    ----------
    x0, y0 : ndarray (R,)
        Initial position estimate, m.
    speed0 : ndarray (R,)
        Initial speed, m/s.
    gain : float
        Fraction of the innovation applied on each fix, (0, 1].
    speed_gain : float
        Correction of the speed from the along-track innovation (``imu`` mode).
    gate : float
        Reject fixes farther than this from the prediction, m.
    """

    def __init__(self, x0, y0, speed0, gain: float, speed_gain: float = 0.0, gate: float = np.inf):
        self.x = np.array(x0, float)
        self.y = np.array(y0, float)
        self.speed = np.array(speed0, float)
        self.gain = gain
        self.speed_gain = speed_gain
        self.gate = gate

    def predict(self, speed, theta_mid, dt: float) -> None:
        """Dead reckoning over ``dt`` (s) at ``speed`` (m/s) along ``theta_mid`` (rad)."""
        self.speed = np.asarray(speed, float) * np.ones_like(self.x)
        self.x = self.x + self.speed * dt * np.cos(theta_mid)
        self.y = self.y + self.speed * dt * np.sin(theta_mid)

    def correct(self, zx, zy, mask, ref_x=None, ref_y=None, theta=None, interval: float = 0.0) -> np.ndarray:
        """Correct with a fix ``(zx, zy)`` (m) where ``mask``; innovations against ``ref_x/ref_y``.

        Returns the robots whose fix passed the gate.
        """
        rx = self.x if ref_x is None else ref_x
        ry = self.y if ref_y is None else ref_y
        ix, iy = zx - rx, zy - ry
        accept = mask & (np.hypot(ix, iy) <= self.gate)
        k = np.where(accept, self.gain, 0.0)
        self.x = self.x + k * ix
        self.y = self.y + k * iy
        if self.speed_gain > 0 and theta is not None and interval > 0:
            along = ix * np.cos(theta) + iy * np.sin(theta)
            self.speed = self.speed + np.where(accept, self.speed_gain * along / interval, 0.0)
        return accept
