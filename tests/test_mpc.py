"""The flat MPC outer loop: the LQR it reduces to, its constraints, its fallback to PD."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from flatrack.api import load_scenario
from flatrack.control.flatness import FlatnessController
from flatrack.control.interface import Controller, Measurement
from flatrack.control.mpc import MPCConfig, MPCController, _Problem
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig, Limits
from flatrack.core.robot import DifferentialDrive
from flatrack.errors import ScenarioError
from flatrack.io.scenario import scenario_from_dict
from flatrack.simulation.sampled import simulate_sampled

ROBOT = DifferentialDrive(0.05, 0.26)
TIGHT = MPCConfig(tolerance=1e-7, max_iter=20000, deadline_s=10.0)


def _line():
    return tr.polynomial([0.0, 0.5], [0.2, 0.1])


def test_without_limits_the_mpc_is_the_discrete_lqr_of_the_pd_weights():
    """Terminal cost = the Riccati solution, so the first move is the infinite-horizon LQR's."""
    gains = Gains.double_root(1.2)
    cfg = ControllerConfig(gains, ROBOT)
    mpc = MPCConfig(horizon=10, dt=0.02, tolerance=1e-9, max_iter=100000, deadline_s=10.0)
    ctl = MPCController(cfg, _line(), mpc)
    ctl.reset(0.0, 0.4)
    meas = Measurement(0.3, 0.05, 0.4)
    cmd = ctl.step(0.0, meas)
    h = mpc.dt
    f = np.array([[1.0, h], [0.0, 1.0]])
    b = np.array([[0.5 * h * h], [h]])
    q = np.diag([gains.kp ** 2, gains.kd ** 2 - 2 * gains.kp]) * h
    p = solve_discrete_are(f, b, q, np.array([[h]]))
    k = np.linalg.solve(h + b.T @ p @ b, b.T @ p @ f)[0]
    ref = _line().derivatives(0.0, 2)
    vel = 0.4 * np.array([math.cos(0.4), math.sin(0.4)])
    e = np.array([0.3, 0.05]) - ref[0]
    de = vel - ref[1]
    expected = ref[2] - (k[0] * e + k[1] * de)
    np.testing.assert_allclose([cmd.a_x, cmd.a_y], expected, atol=1e-6)
    # The continuous LQR of these weights is the PD law: (kp, kd) up to the discretisation.
    np.testing.assert_allclose(k, [gains.kp, gains.kd], rtol=0.03)


def _problem(limits, mpc=TIGHT):
    return _Problem(ControllerConfig(Gains.double_root(2.0), ROBOT, limits=limits), mpc)


def test_plan_respects_the_linearised_limits():
    limits = Limits(v_max=0.6, a_max=0.5, omega_max=2.0)
    prob = _problem(limits)
    traj = tr.circle((0.0, 0.0), 1.0, 1.5)          # asks for 1.5 m/s and 2.25 m/s^2
    times = np.arange(TIGHT.horizon + 1) * TIGHT.dt
    ref = traj.derivatives(times, 2)
    a0, status, _, plan = prob.solve(0.0, (1.1, 0.0), (0.0, 0.5), math.pi / 2, 0.5, ref)
    assert status == "solved"
    _, vel, acc, _ = plan
    speed = np.hypot(vel[:, 0], vel[:, 1])
    assert np.max(speed[1:]) <= limits.v_max * (1 + 1e-5)
    # At k = 0 the tangent is the measured heading: the tangential acceleration is within a_max.
    assert abs(a0 @ np.array([0.0, 1.0])) <= limits.a_max * (1 + 1e-5)
    # Further on, the first solve linearises along the reference's tangent and speed.
    for k in range(1, TIGHT.horizon):
        t_k = ref[1][:, k] / np.linalg.norm(ref[1][:, k])
        n_k = np.array([-t_k[1], t_k[0]])
        assert abs(acc[k] @ t_k) <= limits.a_max * (1 + 1e-5)
        assert abs(acc[k] @ n_k) <= 1.5 * limits.omega_max * (1 + 1e-5)


def test_rounded_rectangle_mpc_stays_within_the_limits_where_pd_saturates():
    scenario = load_scenario("src/flatrack/scenarios/robust/rounded_rectangle_mpc.toml")
    mpc = simulate_sampled(scenario)
    pd = simulate_sampled(scenario.replace(outer_loop=None))
    assert pd.metrics["time_saturated_s"] > 0.3
    assert mpc.metrics["time_saturated_s"] < 0.25 * pd.metrics["time_saturated_s"]
    diag = mpc.info["controller_diagnostics"]
    assert diag["solves"] == len(mpc.t) and diag["fallbacks_failed"] <= 0.02 * diag["solves"]


def test_late_solves_fall_back_to_the_pd_law_and_are_counted():
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT, limits=Limits(a_max=1.0))
    mpc = MPCController(cfg, _line(), MPCConfig(deadline_s=1e-12))
    pd = FlatnessController(cfg, _line())
    for ctl in (mpc, pd):
        ctl.reset(0.0, 0.3)
    for k in range(20):
        m = Measurement(0.01 * k, 0.2 + 0.002 * k, 0.1)
        a, b = mpc.step(0.05 * k, m), pd.step(0.05 * k, m)
        assert (a.v, a.omega, a.a_x, a.a_y) == (b.v, b.omega, b.a_x, b.a_y)
        assert mpc.last_fallback
    diag = mpc.diagnostics()
    assert diag["solves"] == 20 and diag["fallbacks_late"] == 20


def test_infeasible_problem_falls_back_to_the_pd_law():
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT, limits=Limits(v_max=0.5, a_max=0.05))
    mpc = MPCController(cfg, _line(), TIGHT)
    pd = FlatnessController(cfg, _line())
    # Measured 2 m/s, far above v_max, with almost no braking: no plan meets the speed limit.
    m = Measurement(0.0, 0.2, 0.0, vx=2.0, vy=0.0)
    for ctl in (mpc, pd):
        ctl.reset(0.0, 0.5)
    a, b = mpc.step(0.0, m), pd.step(0.0, m)
    assert (a.a_x, a.a_y) == (b.a_x, b.a_y)
    assert mpc.diagnostics()["fallbacks_failed"] == 1


def test_batch_equals_single_robots():
    cfg = ControllerConfig(Gains.double_root(1.5), ROBOT, limits=Limits(wheel_speed_max=20.0))
    traj = tr.circle((0.0, 0.0), 1.0, 0.8)
    spec = MPCConfig(deadline_s=10.0)
    batch = MPCController(cfg, traj, spec)
    batch.reset(0.0, [0.5, 0.7], robots=2)
    singles = [MPCController(cfg, traj, spec) for _ in range(2)]
    for ctl, u0 in zip(singles, (0.5, 0.7)):
        ctl.reset(0.0, u0)
    assert isinstance(batch, Controller)
    rng = np.random.default_rng(0)
    for k in range(10):
        pose = np.array([[1.0, 0.0, math.pi / 2]] * 2) + rng.normal(0.0, 0.05, (2, 3))
        cmd = batch.step(0.05 * k, Measurement(pose[:, 0], pose[:, 1], pose[:, 2]))
        for i, ctl in enumerate(singles):
            one = ctl.step(0.05 * k, Measurement(*map(float, pose[i])))
            assert cmd.a_x[i] == one.a_x and cmd.a_y[i] == one.a_y


BASE = {"trajectory": {"kind": "polynomial", "x": [0.0, 0.5], "y": [0.0]},
        "robot": {"wheel_radius": 0.05, "track_width": 0.26}, "simulation": {"mode": "sampled", "duration": 1.0}}


def test_scenario_keys():
    scenario = scenario_from_dict({**BASE, "controller": {"a": 1.0, "mpc": {"horizon": 15, "dt": 0.1}}})
    assert scenario.outer_loop == MPCConfig(horizon=15, dt=0.1)
    for ctl, key in (({"a": 1.0, "mpc": {"horizon": 0}}, "controller.mpc.horizon"),
                     ({"a": 1.0, "mpc": {"step": 1}}, "controller.mpc.step"),
                     ({"a": 1.0, "mpc": {}, "observer": {"bandwidth": 1.0}}, "controller.mpc")):
        with pytest.raises(ScenarioError) as info:
            scenario_from_dict({**BASE, "controller": ctl})
        assert info.value.key == key


def test_c_backend_refuses_an_outer_loop():
    from flatrack.api import simulate
    from flatrack.errors import FlatrackError

    scenario = scenario_from_dict({**BASE, "controller": {"a": 1.0, "mpc": {}}})
    with pytest.raises(FlatrackError, match="python backend only"):
        simulate(scenario, backend="c")
