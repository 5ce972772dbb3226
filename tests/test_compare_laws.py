"""The compared controllers' laws at given inputs, against their published formulas computed here.

The reference is a circle whose pose is written out analytically in this file
(centre c, radius R, speed s, phase phi0: position c + R (cos phi, sin phi) with
phi = phi0 + s t / R, heading phi + pi / 2, v_r = s, omega_r = s / R).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatrack.control.common import OptionError, ReferenceSampler, limit_command
from flatrack.control.feedforward import FeedforwardController
from flatrack.control.interface import Measurement
from flatrack.control.kanayama import KanayamaController
from flatrack.control.mppi import MPPIController
from flatrack.control.nmpc import NMPCController
from flatrack.control.pure_pursuit import PurePursuitController
from flatrack.control.ramsete import RamseteController
from flatrack.control.registry import CONTROLLERS, build
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig, Limits
from flatrack.core.robot import DifferentialDrive

CENTER, RADIUS, SPEED, PHASE = (1.0, 4.0), 5.0, 2.0, -math.pi / 2
ROBOT = DifferentialDrive(0.05, 0.26)
CFG = ControllerConfig(Gains.double_root(1.2), ROBOT)
DT = 0.02


def circle_pose(t):
    """(x_r, y_r, theta_r, v_r, omega_r, p_r', p_r'') of the test circle at t (written out here)."""
    w = SPEED / RADIUS
    phi = PHASE + w * t
    p = (CENTER[0] + RADIUS * math.cos(phi), CENTER[1] + RADIUS * math.sin(phi))
    dp = (-RADIUS * w * math.sin(phi), RADIUS * w * math.cos(phi))
    ddp = (-RADIUS * w * w * math.cos(phi), -RADIUS * w * w * math.sin(phi))
    return p[0], p[1], phi + math.pi / 2, SPEED, w, dp, ddp


def robot_frame(x, y, th, xr, yr, thr):
    """Kanayama 1990, eq. (1): the reference posture relative to the robot."""
    ex = math.cos(th) * (xr - x) + math.sin(th) * (yr - y)
    ey = -math.sin(th) * (xr - x) + math.cos(th) * (yr - y)
    return ex, ey, math.atan2(math.sin(thr - th), math.cos(thr - th))


@pytest.fixture(scope="module")
def circle():
    return tr.circle(CENTER, RADIUS, SPEED, PHASE)


MEASURE = (1.7, -0.6, 0.3)     # a pose near the reference at t = 0.4 s
T = 0.4


def first_command(ctl, m=MEASURE, t=T, u0=SPEED):
    ctl.reset(t0=0.0, u0=u0)
    return ctl.step(t, Measurement(*m))


def test_kanayama_is_the_published_law(circle):
    xr, yr, thr, vr, wr, _, _ = circle_pose(T)
    ex, ey, eth = robot_frame(*MEASURE, xr, yr, thr)
    kx, ky, kth = 10.0, 64.0, 16.0                      # Kanayama et al. 1990
    cmd = first_command(KanayamaController(CFG, circle, dt=DT))
    assert cmd.v == pytest.approx(vr * math.cos(eth) + kx * ex, abs=1e-12)
    assert cmd.omega == pytest.approx(wr + vr * (ky * ey + kth * math.sin(eth)), abs=1e-12)
    wl, wr_ = ROBOT.wheel_speeds(cmd.v, cmd.omega)
    assert (cmd.wheel_left, cmd.wheel_right) == pytest.approx((wl, wr_))


def test_ramsete_is_wpilibs_law(circle):
    xr, yr, thr, vr, wr, _, _ = circle_pose(T)
    ex, ey, eth = robot_frame(*MEASURE, xr, yr, thr)
    b, zeta = 3.0, 0.5
    k = 2 * zeta * math.sqrt(wr ** 2 + b * vr ** 2)
    cmd = first_command(RamseteController(CFG, circle, dt=DT, b=b, zeta=zeta))
    assert cmd.v == pytest.approx(vr * math.cos(eth) + k * ex, abs=1e-12)
    assert cmd.omega == pytest.approx(wr + k * eth + b * vr * math.sin(eth) / eth * ey, abs=1e-12)


def test_ramsete_defaults_are_wpilibs(circle):
    assert RamseteController(CFG, circle, dt=DT).options == {"b": 2.0, "zeta": 0.7}


def test_pure_pursuit_time_lookahead_steers_on_the_arc_to_the_goal(circle):
    lookahead = 0.5
    gx, gy, *_ = circle_pose(T + lookahead)
    xr, yr, thr, vr, _, _, _ = circle_pose(T)
    x, y, th = MEASURE
    lx = math.cos(th) * (gx - x) + math.sin(th) * (gy - y)
    ly = -math.sin(th) * (gx - x) + math.cos(th) * (gy - y)
    kappa = 2 * ly / (lx * lx + ly * ly)                  # Coulter 1992
    ex, _, _ = robot_frame(x, y, th, xr, yr, thr)
    cmd = first_command(PurePursuitController(CFG, circle, dt=DT, lookahead="time", lookahead_time=lookahead,
                                              k_along=0.8))
    assert abs(math.atan2(ly, lx)) < 0.785
    assert cmd.v == pytest.approx(vr + 0.8 * ex, abs=1e-12)
    assert cmd.omega == pytest.approx(cmd.v * kappa, abs=1e-12)


def test_pure_pursuit_turns_on_the_spot_towards_a_goal_behind(circle):
    xr, yr, thr, *_ = circle_pose(T)
    cmd = first_command(PurePursuitController(CFG, circle, dt=DT, lookahead="time"), m=(xr, yr, thr + 2.5))
    assert cmd.v == 0.0
    assert abs(cmd.omega) == pytest.approx(1.8)          # Nav2 rotate_to_heading_angular_vel


def test_feedforward_evaluates_the_inverse_model_on_the_reference(circle):
    xr, yr, thr, vr, _, dp, ddp = circle_pose(T)
    x, y, th = MEASURE
    kp, kd, u0 = 2.0, 3.0, 1.5
    ax = ddp[0] - kd * (u0 * math.cos(th) - dp[0]) - kp * (x - xr)
    ay = ddp[1] - kd * (u0 * math.sin(th) - dp[1]) - kp * (y - yr)
    a_t = ax * math.cos(thr) + ay * math.sin(thr)         # Hagenmeyer & Delaleau: on the reference pose
    omega = (ay * math.cos(thr) - ax * math.sin(thr)) / vr
    ctl = FeedforwardController(CFG, circle, dt=DT, kp=kp, kd=kd)
    cmd = first_command(ctl, u0=u0)
    assert (cmd.v, cmd.a_t, cmd.omega) == pytest.approx((u0, a_t, omega), abs=1e-12)
    cmd2 = ctl.step(T + 0.01, Measurement(*MEASURE))
    assert cmd2.v == pytest.approx(u0 + 0.01 * a_t, abs=1e-12)


def test_feedforward_defaults_to_the_scenarios_gains(circle):
    assert FeedforwardController(CFG, circle, dt=DT).gains == CFG.gains


def test_nmpc_on_the_reference_sends_the_reference_controls(circle):
    xr, yr, thr, vr, wr, _, _ = circle_pose(T)
    cmd = first_command(NMPCController(CFG, circle, dt=DT), m=(xr, yr, thr))
    assert (cmd.v, cmd.omega) == pytest.approx((vr, wr), abs=1e-6)


@pytest.mark.parametrize("solver", ["sqp", "ipopt"])
def test_nmpc_keeps_the_limits_as_hard_constraints(circle, solver):
    lim = Limits(v_max=2.2, omega_max=0.5, a_max=2.0, wheel_speed_max=47.0)
    cfg = ControllerConfig(CFG.gains, ROBOT, limits=lim)
    ctl = NMPCController(cfg, circle, dt=DT, solver=solver)
    ctl.reset(0.0, 2.0)
    cmd = ctl.step(0.0, Measurement(1.0, -2.0, 0.5))        # 1 m inside the circle, heading off
    assert abs(cmd.omega) <= 0.5 + 1e-9 and cmd.v <= 2.2 + 1e-9
    assert abs(cmd.v - 2.0) <= 2.0 * DT + 1e-9
    assert max(abs(cmd.wheel_left), abs(cmd.wheel_right)) <= 47.0 + 1e-6
    assert cmd.saturated
    assert len(ctl.solve_times_us) == 1 and ctl.solve_times_us[0] > 0


def test_nmpc_measured_delay_holds_the_previous_command(circle):
    xr, yr, thr, vr, wr, _, _ = circle_pose(0.0)
    ctl = NMPCController(CFG, circle, dt=DT, delay="measured")
    ctl.reset(0.0, 1.0)
    first = ctl.step(0.0, Measurement(xr, yr, thr))
    assert (first.v, first.omega) == (1.0, 0.0)             # the solve takes time: nothing released yet
    second = ctl.step(DT, Measurement(xr, yr, thr))
    assert second.omega != 0.0


def test_mppi_on_the_reference_stays_near_the_reference_controls(circle):
    xr, yr, thr, vr, wr, _, _ = circle_pose(T)
    cmd = first_command(MPPIController(CFG, circle, dt=DT, seed=3), m=(xr, yr, thr))
    assert abs(cmd.v - vr) < 0.1 and abs(cmd.omega - wr) < 0.2


def test_limits_in_the_order_of_the_flatness_law():
    lim = Limits(v_max=1.0, omega_max=2.0, a_max=5.0, wheel_speed_max=20.0)
    cfg = ControllerConfig(CFG.gains, ROBOT, limits=lim)
    out = limit_command(cfg, np.array([3.0]), np.array([-9.0]), np.array([0.9]), 0.02)
    # a_max: 0.9 + 5 * 0.02 = 1.0; omega clamp -2; speed 1.0 in bounds; wheels (1 -+ 2 * 0.13) / 0.05 = 25.2, 14.8
    scale = 20.0 / ((1.0 + 2.0 * 0.13) / 0.05)
    assert out.v[0] == pytest.approx(1.0 * scale) and out.omega[0] == pytest.approx(-2.0 * scale)
    assert out.accel_limited[0] and out.turn_rate_limited[0] and out.wheel_limited[0] and not out.held[0]
    held = limit_command(cfg, np.array([np.nan]), np.array([1.0]), np.array([0.5]), 0.02)
    assert held.held[0] and held.v[0] == 0.5 and held.omega[0] == 0.0


def test_reference_pose_of_a_circle(circle):
    sampler = ReferenceSampler(circle, "forward")
    times = np.linspace(0.0, 20.0, 41)          # several laps: the heading must stay continuous
    pose = sampler.poses(times)
    expected = [circle_pose(t) for t in times]
    assert pose.x == pytest.approx([e[0] for e in expected], abs=1e-12)
    assert pose.theta == pytest.approx([e[2] for e in expected], abs=1e-9)
    assert pose.v == pytest.approx(SPEED) and pose.omega == pytest.approx(SPEED / RADIUS)


def test_reference_reverses_at_a_cusp_when_bidirectional():
    traj = tr.polynomial([0.0, 1.0, -0.1], [0.0, 0.0, 0.15, -0.02])     # p' = (5 - t)(0.2, 0.06 t)
    times = np.array([4.0, 4.5, 5.5, 6.0])
    both = ReferenceSampler(traj, "bidirectional").poses(times)
    ahead = ReferenceSampler(traj, "forward").poses(times)
    speed = [math.hypot(0.2 * (5 - t), 0.06 * t * (5 - t)) for t in times]
    assert both.v == pytest.approx([speed[0], speed[1], -speed[2], -speed[3]])
    assert abs(both.theta[2] - both.theta[1]) < 0.2                      # heading continuous through the cusp
    assert ahead.v == pytest.approx(speed) and abs(ahead.theta[2] - ahead.theta[1]) > 2.5


def test_every_builtin_builds_and_refuses_unknown_options(circle):
    for name in CONTROLLERS:
        ctl = build(name, CFG, circle, dt=DT)
        assert hasattr(ctl, "step") and hasattr(ctl, "reset")
        with pytest.raises(OptionError) as err:
            build(name, CFG, circle, dt=DT, options={"no_such_gain": 1.0})
        assert err.value.key == "no_such_gain"


def test_batch_form_matches_one_robot_at_a_time(circle):
    poses = [(1.7, -0.6, 0.3), (1.2, -1.1, 0.1), (0.9, -0.8, -0.2)]
    for name in ("kanayama", "ramsete", "ltv_lqr", "pure_pursuit", "feedforward"):
        batch = build(name, CFG, circle, dt=DT)
        batch.reset(0.0, SPEED, robots=3)
        arr = batch.step(T, Measurement(*(np.array(c) for c in zip(*poses))))
        for i, pose in enumerate(poses):
            one = build(name, CFG, circle, dt=DT)
            one.reset(0.0, SPEED)
            cmd = one.step(T, Measurement(*pose))
            assert (arr.v[i], arr.omega[i]) == pytest.approx((cmd.v, cmd.omega), abs=1e-12), name
