"""Robot models: wheel level (eq. 37, 39), unicycle (eq. 38), system Q (eq. 40)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatrack import DifferentialDrive
from flatrack.core.robot import system_q_derivative, unicycle_derivative


def test_wheel_speed_round_trip():
    robot = DifferentialDrive(wheel_radius=0.05, track_width=0.26)
    rng = np.random.default_rng(1)
    v = rng.uniform(-3, 3, 50)
    omega = rng.uniform(-10, 10, 50)
    wl, wr = robot.wheel_speeds(v, omega)
    v2, omega2 = robot.body_speeds(wl, wr)
    # Pure arithmetic: only rounding (values ~1e2 rad/s) separates the round trip.
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(omega2, omega, rtol=0, atol=1e-12)


def test_wheel_speed_values():
    robot = DifferentialDrive(wheel_radius=0.1, track_width=0.5)
    # Straight at 1 m/s: both wheels at v / r = 10 rad/s.
    assert robot.wheel_speeds(1.0, 0.0) == pytest.approx((10.0, 10.0))
    # Turning on the spot at 2 rad/s: the wheels move at +-omega d / 2 = 0.5 m/s, i.e. 5 rad/s.
    assert robot.wheel_speeds(0.0, 2.0) == pytest.approx((-5.0, 5.0))
    # Eq. 37: v = (v_L + v_R) / 2, omega = (v_R - v_L) / d with v_i = r phi_i'.
    assert robot.body_speeds(4.0, 6.0) == pytest.approx((0.1 * 5.0, 0.1 * 2.0 / 0.5))


def test_sign_convention_left_turn_means_right_wheel_faster():
    robot = DifferentialDrive(0.05, 0.26)
    wl, wr = robot.wheel_speeds(0.5, 1.0)   # omega > 0: counter-clockwise, a left turn
    assert wr > wl
    wl, wr = robot.wheel_speeds(0.5, -1.0)
    assert wl > wr
    # And the unicycle with omega > 0 turns its heading counter-clockwise.
    assert unicycle_derivative([0.0, 0.0, 0.0], 0.5, 1.0)[2] > 0


@pytest.mark.parametrize("field, value", [("wheel_radius", 0.0), ("wheel_radius", -0.1),
                                          ("track_width", math.nan), ("track_width", math.inf)])
def test_robot_geometry_is_validated(field, value):
    with pytest.raises(ValueError, match=field):
        DifferentialDrive(**{"wheel_radius": 0.05, "track_width": 0.26, field: value})


def test_unicycle_and_system_q_right_hand_sides():
    th = 0.7
    np.testing.assert_allclose(unicycle_derivative([1.0, 2.0, th], 2.0, -0.3),
                               [2 * math.cos(th), 2 * math.sin(th), -0.3], atol=1e-15)
    np.testing.assert_allclose(system_q_derivative([1.0, 2.0, th, -1.5], 0.4, 0.9),
                               [-1.5 * math.cos(th), -1.5 * math.sin(th), 0.9, 0.4], atol=1e-15)
    # Vectorised over a batch of states, shape (3, N) -> (3, N).
    states = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, math.pi / 2]])
    out = unicycle_derivative(states, np.array([1.0, 2.0]), 0.5)
    assert out.shape == (3, 2)
    np.testing.assert_allclose(out[:, 1], [0.0, 2.0, 0.5], atol=1e-15)
