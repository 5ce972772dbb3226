"""The LTV unicycle LQR: gains against scipy's Riccati solver on the same discretised model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_are

from flatrack.control.interface import Measurement
from flatrack.control.ltv_lqr import LTVUnicycleController, lqr_gain, solve_dare
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig
from flatrack.core.robot import DifferentialDrive

Q_TOL, R_TOL = (0.0625, 0.125, 2.0), (1.0, 2.0)      # WPILib LTVUnicycleController defaults


def oracle_gain(v, dt, q_tol=Q_TOL, r_tol=R_TOL):
    """K = (B'SB + R)^-1 B'SA for the zero-order-hold model expm([[A, B], [0, 0]] dt), S from scipy."""
    a = np.zeros((3, 3))
    a[1, 2] = 1e-4 if abs(v) < 1e-4 else v          # WPILib: the DARE is ill-conditioned at v = 0
    b = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    m = np.zeros((5, 5))
    m[:3, :3], m[:3, 3:] = a, b
    phi = expm(m * dt)
    ad, bd = phi[:3, :3], phi[:3, 3:]
    q = np.diag([1 / x ** 2 for x in q_tol])        # Bryson's rule
    r = np.diag([1 / x ** 2 for x in r_tol])
    s = solve_discrete_are(ad, bd, q, r)
    return np.linalg.solve(bd.T @ s @ bd + r, bd.T @ s @ ad)


@pytest.mark.parametrize("v", [0.0, 0.01, 0.5, 1.0, 2.5, 9.0, -1.5])
@pytest.mark.parametrize("dt", [0.005, 0.02])
def test_gain_matches_scipy(v, dt):
    assert lqr_gain(v, Q_TOL, R_TOL, dt) == pytest.approx(oracle_gain(v, dt), rel=1e-8, abs=1e-10)


def test_doubling_solver_matches_scipy_on_a_random_stabilisable_system():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(4, 4))
    b = rng.normal(size=(4, 2))
    q, r = np.diag([1.0, 2.0, 0.5, 1.0]), np.diag([1.0, 0.3])
    assert solve_dare(a, b, q, r) == pytest.approx(solve_discrete_are(a, b, q, r), rel=1e-8)


def test_scheduled_gain_interpolates_the_table_linearly():
    traj = tr.circle((0.0, 0.0), 2.0, 1.234, 0.0)
    ctl = LTVUnicycleController(ControllerConfig(Gains.double_root(1.0), DifferentialDrive(0.05, 0.26)), traj,
                                dt=0.02)
    k_lo, k_hi = oracle_gain(1.23, 0.02), oracle_gain(1.24, 0.02)
    assert ctl.gain(1.234) == pytest.approx(0.6 * k_lo + 0.4 * k_hi, rel=1e-8)


def test_command_is_reference_plus_gain_times_robot_frame_error():
    traj = tr.circle((0.0, 0.0), 2.0, 1.5, -math.pi / 2)       # at t = 0: (0, -2) heading 0, v = 1.5
    ctl = LTVUnicycleController(ControllerConfig(Gains.double_root(1.0), DifferentialDrive(0.05, 0.26)), traj,
                                dt=0.02)
    ctl.reset(0.0, 1.5)
    x, y, th = 0.1, -2.2, 0.2
    cmd = ctl.step(0.0, Measurement(x, y, th))
    e = np.array([math.cos(th) * (0 - x) + math.sin(th) * (-2 - y), -math.sin(th) * (0 - x) + math.cos(th) * (-2 - y),
                  -th])
    u = oracle_gain(1.5, 0.02) @ e
    assert (cmd.v, cmd.omega) == pytest.approx((1.5 + u[0], 0.75 + u[1]), abs=1e-9)
