"""The disturbance observer: error dynamics against the closed form, cancellation, batch, scenario keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from flatrack.control.flatness import FlatnessController
from flatrack.control.interface import Controller, Measurement
from flatrack.control.observer import ObserverConfig, ObserverController, observer_gains, observer_predict
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig
from flatrack.core.robot import DifferentialDrive
from flatrack.errors import ScenarioError
from flatrack.io.scenario import scenario_from_dict
from flatrack.simulation.plants import KinematicUnicycle
from flatrack.simulation.sampled import simulate_sampled

ROBOT = DifferentialDrive(0.05, 0.26)


def chain(n: int) -> np.ndarray:
    """The chain of integrators of the augmented state (p, v, d[, d'])."""
    return np.eye(n, k=1)


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("span", [1e-3, 0.05, 0.3, 2.0])
def test_gains_put_every_eigenvalue_at_the_sampled_pole(order, span):
    bandwidth = 3.0
    n = order + 2
    k = np.array(observer_gains(bandwidth, order, span))
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    transition = (np.eye(n) - np.outer(k, c)) @ expm(chain(n) * span)
    beta = math.exp(-bandwidth * span)
    # Characteristic polynomial (z - beta)^n: a repeated root is ill-conditioned, its coefficients are not.
    np.testing.assert_allclose(np.poly(transition), np.poly([beta] * n), atol=1e-12)


def test_gains_are_zero_for_a_repeated_instant():
    assert observer_gains(5.0, 1, 0.0) == (0.0, 0.0, 0.0)
    assert observer_gains(5.0, 2, 0.0) == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("order", [1, 2])
def test_estimation_error_follows_the_augmented_linear_system(order):
    """With the modelled disturbance the error obeys e_k = (I - K C) expm(A T_k) e_(k-1) exactly."""
    n = order + 2
    rng = np.random.default_rng(3)
    bandwidth = 2.5
    a = chain(n)
    c = np.zeros(n)
    c[0] = 1.0
    # Truth: p'' = a_k + d on each step, a_k known and held, d a polynomial of the modelled order;
    # the exact step is the exponential of the chain augmented with the held input.
    big = np.zeros((n + 1, n + 1))
    big[:n, :n] = a
    big[1, n] = 1.0
    truth = np.array([0.5, 0.3, -0.2, 0.05][:n])
    estimate = [truth[0] + 0.2] + [0.0] * (n - 1)         # a wrong start: the error to watch
    error = truth - np.array(estimate)
    for span in rng.uniform(0.01, 0.4, 40):
        acc = float(rng.normal(0.0, 1.0))
        truth = (expm(big * span) @ np.append(truth, acc))[:n]
        estimate = observer_predict(estimate, acc, span)
        k = observer_gains(bandwidth, order, span)
        residual = truth[0] - estimate[0]
        estimate = [s + g * residual for s, g in zip(estimate, k)]
        error = (np.eye(n) - np.outer(k, c)) @ expm(a * span) @ error
        np.testing.assert_allclose(truth - np.array(estimate), error, atol=1e-11, rtol=1e-9)
    # And it decays at the observer's rate.
    assert np.max(np.abs(error)) < 1e-3 * 0.2


def _line(speed=0.5, duration=30.0):
    return tr.polynomial([0.0, speed], [0.0])


def _run(controller, plant, duration=30.0, rate=100.0):
    scenario = scenario_from_dict({
        "trajectory": {"kind": "polynomial", "x": [0.0, 0.5], "y": [0.0]},
        "robot": {"initial": {"u": 0.5}, "wheel_radius": 0.05, "track_width": 0.26},
        "controller": {"a": 1.2}, "simulation": {"mode": "sampled", "duration": duration, "rate_hz": rate}})
    return simulate_sampled(scenario, controller=controller, plant=plant)


def test_wheel_radius_error_on_a_line_pd_formula_and_cancellation():
    """PD settles at kd w / kp along the track (w the velocity error); the observer removes it."""
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT)
    traj = _line()
    delta = 0.05
    plant = KinematicUnicycle(ROBOT.wheel_radius * (1 + delta), ROBOT.track_width)
    pd = _run(FlatnessController(cfg, traj), plant)
    w = 0.5 * delta / (1 + delta)            # true speed 0.5 = (1 + delta) u
    expected = cfg.gains.kd * w / cfg.gains.kp
    assert pd.error[-1, 0] == pytest.approx(expected, rel=1e-3)
    obs = _run(ObserverController(cfg, traj, ObserverConfig(4.0, 1)),
               KinematicUnicycle(ROBOT.wheel_radius * (1 + delta), ROBOT.track_width))
    assert abs(obs.error[-1, 0]) < 1e-6 and abs(obs.error[-1, 1]) < 1e-6


@pytest.mark.parametrize("order", [1, 2])
def test_constant_push_is_cancelled(order):
    """A constant disturbance acceleration (a drift velocity growing as d t): zero steady-state error."""
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT)
    push = dict(accel=(0.02, -0.03), accel_time_constant_s=1e9)
    pd = _run(FlatnessController(cfg, _line()), KinematicUnicycle.from_robot(ROBOT, **push))
    res = _run(ObserverController(cfg, _line(), ObserverConfig(3.0, order)), KinematicUnicycle.from_robot(ROBOT, **push))
    assert np.max(np.abs(pd.error[-1])) > 0.1            # PD alone falls further behind (a ramp)
    # The plant holds the drift velocity over each 10 ms step: a bias of the order of d dt^2 remains.
    assert np.max(np.abs(res.error[-1])) < 2e-5
    ctl = ObserverController(cfg, _line(), ObserverConfig(3.0, order))
    _run(ctl, KinematicUnicycle.from_robot(ROBOT, **push))
    np.testing.assert_allclose(ctl.estimate["disturbance"], push["accel"], atol=1e-5)


def test_batch_equals_single_robots():
    cfg = ControllerConfig(Gains.triple_root(1.0), ROBOT)
    traj = tr.circle((0.0, 0.0), 1.0, 0.4)
    spec = ObserverConfig(5.0, 2)
    rng = np.random.default_rng(1)
    poses = rng.normal(0.0, 0.1, (25, 3, 3)) + np.array([1.0, 0.0, math.pi / 2])
    batch = ObserverController(cfg, traj, spec)
    batch.reset(0.0, [0.3, 0.4, 0.5], robots=3)
    singles = [ObserverController(cfg, traj, spec) for _ in range(3)]
    for i, ctl in enumerate(singles):
        ctl.reset(0.0, [0.3, 0.4, 0.5][i])
    for k, pose in enumerate(poses):
        t = 0.02 * k
        update = k % 3 == 0
        cmd = batch.step(t, Measurement(pose[:, 0], pose[:, 1], pose[:, 2]), outer_update=update)
        for i, ctl in enumerate(singles):
            one = ctl.step(t, Measurement(*map(float, pose[i])), outer_update=update)
            assert cmd.v[i] == one.v and cmd.omega[i] == one.omega and cmd.a_x[i] == one.a_x


def test_protocol_and_refused_calls_change_nothing():
    ctl = ObserverController(ControllerConfig(Gains.double_root(1.0), ROBOT), _line(), ObserverConfig(2.0))
    assert isinstance(ctl, Controller)
    ctl.reset(0.0, 0.5)
    ctl.step(0.0, Measurement(0.0, 0.0, 0.0))
    ctl.step(0.1, Measurement(0.05, 0.0, 0.0))
    before = (ctl.estimate, ctl.u, ctl._t_last)
    with pytest.raises(ValueError):
        ctl.step(0.05, Measurement(0.0, 0.0, 0.0))
    with pytest.raises(TypeError):
        ctl.step(0.2, (0.0, 0.0, 0.0))
    assert (ctl.estimate, ctl.u, ctl._t_last) == before
    with pytest.raises(ValueError, match="bandwidth"):
        ObserverConfig(0.0)
    with pytest.raises(ValueError, match="order"):
        ObserverConfig(1.0, 3)


BASE = {"trajectory": {"kind": "polynomial", "x": [0.0, 0.5], "y": [0.0]},
        "robot": {"wheel_radius": 0.05, "track_width": 0.26}, "simulation": {"mode": "sampled", "duration": 2.0}}


def test_scenario_key_builds_the_observer_controller():
    scenario = scenario_from_dict({**BASE, "controller": {"a": 1.0, "observer": {"bandwidth": 4.0, "order": 2}}})
    assert scenario.outer_loop == ObserverConfig(4.0, 2)
    res = simulate_sampled(scenario)
    assert res.info["controller"] == "flatness+observer"


@pytest.mark.parametrize("observer, key, message", [
    ({"bandwidth": -1.0}, "controller.observer.bandwidth", "> 0"),
    ({"bandwidth": 2.0, "order": 3}, "controller.observer.order", "must be 1"),
    ({"bandwidth": 2.0, "gain": 1}, "controller.observer.gain", "unknown key"),
    ({}, "controller.observer.bandwidth", "required"),
])
def test_scenario_key_errors(observer, key, message):
    with pytest.raises(ScenarioError, match=message) as info:
        scenario_from_dict({**BASE, "controller": {"a": 1.0, "observer": observer}})
    assert info.value.key == key


def test_continuous_mode_is_refused():
    data = {**BASE, "simulation": {"duration": 2.0}, "controller": {"a": 1.0, "observer": {"bandwidth": 4.0}}}
    with pytest.raises(ScenarioError, match='mode = "sampled"'):
        scenario_from_dict(data)


def test_shared_vectors_replay_in_python():
    """tests/vectors/observer.json (which the C test reads as its .txt twin) replayed through ObserverController."""
    import json
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "scripts"))
    import gen_vectors  # noqa: PLC0415

    data = json.loads((root / "tests" / "vectors" / "observer.json").read_text())
    assert data["outputs"] == list(gen_vectors.OBSERVER_OUTPUTS)
    for case in data["cases"]:
        cfg = gen_vectors.config_from_dict(case["config"])
        obs = ObserverConfig(case["observer"]["bandwidth"], int(case["observer"]["order"]))
        got = np.array(gen_vectors.observer_step_rows(cfg, obs, case["reset"], case["inputs"]))
        expected = np.array(case["expected"])
        tol = case["tolerance"]
        assert np.all(np.abs(got - expected) <= tol["abs"] + tol["rel"] * np.abs(expected)), case["name"]


def test_turtlebot_on_mujoco_with_a_wrong_wheel_radius():
    """The acceptance case on the physics plant: about 18 mm with PD, at most 3 mm with the observer."""
    pytest.importorskip("mujoco")
    from pathlib import Path

    from flatrack.api import load_scenario, simulate

    path = Path(__file__).resolve().parents[1] / "src/flatrack/scenarios/robust/turtlebot_mujoco_observer.toml"
    scenario = load_scenario(path)
    pd = simulate(scenario.replace(outer_loop=None)).metrics["steady_state_mean_error_m"]
    obs = simulate(scenario).metrics["steady_state_mean_error_m"]
    assert pd > 0.01 and obs <= 0.003
