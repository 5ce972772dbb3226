"""The C sensor loop against the Python sensor loop: same seeds, same runs to 1e-9 m.

The Python loop (flatrack.simulation.sensing.loop, backend "python") is the
reference the C loop (c/src/ftk_sensing.c) mirrors; both consume the same
random numbers (drawn once in Python from each robot's seed). Every feature
of the loop is switched on in some case: the heading filters, the position
estimators, faults of every kind, latencies, the outer-loop modes, PID and
limits, the disturbances of the plant and the actuators; besides the
scenario's own controller, given ones: PID, the disturbance observer (orders 1
and 2) and a SideBySide of them (one C batch per block). Tolerance: 1e-9 in
SI units (m, rad, m/s, ...) relative to 1 + |value|; flags and counts exactly.

The two loops agree to rounding, not bit for bit: numpy's vectorised arctan2,
hypot and exp differ from the C library's in the last bit for a few percent
of arguments (sin and cos agree). The measured differences are ~1e-13; a run
that drives the speed state into the singular set (u < eps) would amplify
them (the turn rate divides by eps), so no case here does. The observer's
gains amplify them a little more than the PD law (about 1e-11 m over the 20 s
paper cases with omega_o = 6 rad/s); the same 1e-9 holds.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import flatrack
from flatrack.core.law import LIMIT_FLAGS
from flatrack.simulation.backend_c import available
from flatrack.simulation.sensing import simulate_batch

pytestmark = pytest.mark.skipif(not available(), reason="C extension not built")

TOL = 1e-9

BASE = {
    "name": "sensing C vs Python",
    "trajectory": {"kind": "circle", "center": [1.0, 4.0], "radius": 5.0, "speed": 2.0, "phase": -math.pi / 2},
    "robot": {"initial": {"x": 4.2, "y": 0.8, "theta": 0.1, "u": 1.5}, "wheel_radius": 0.05, "track_width": 0.26},
    "controller": {"a": 1.2},
    "simulation": {"duration": 2.0},
    "sensors": {"seed": 3, "lps": {"rate_hz": 10.0, "noise_std": 0.02, "latency_s": 0.05},
                "gyro": {"rate_hz": 200.0}, "mag": {"rate_hz": 50.0}, "encoders": {"rate_hz": 200.0}},
    "estimator": {"heading": "ekf", "position": "odometry"},
    "loops": {"inner_rate_hz": 200.0, "outer_rate_hz": 10.0, "between": "predict", "substeps": 2},
}


def _merge(base: dict, changes: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "trajectory":
            out[key] = _merge(out[key], value)
        elif value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


CASES = {
    "ekf_odometry_predict": {},
    "complementary_imu_hold": {"estimator": {"heading": "complementary", "position": "imu", "speed_gain": 0.2},
                               "loops": {"between": "hold"}},
    "position_hold": {"estimator": {"position": "hold"}},
    "estimated_velocity": {"controller": {"velocity": "estimated"}},
    "truth_estimators": {"estimator": {"heading": "truth", "position": "truth"}},
    "ideal_sensors": {"sensors": None, "estimator": None, "disturbances": {}},
    "faults_everywhere": {"sensors": {
        "lps": {"dropout_prob": 0.2, "outlier_prob": 0.2, "outlier_std": 0.5, "outages": [[0.6, 0.9]]},
        "gyro": {"dropout_prob": 0.1, "outlier_prob": 0.05, "outlier_std": 0.2},
        "mag": {"dropout_prob": 0.2, "outlier_prob": 0.1, "outlier_std": 0.5, "hard_iron": [0.05, -0.02],
                "soft_iron": [[1.05, 0.02], [-0.01, 0.97]]},
        "encoders": {"dropout_prob": 0.1, "outlier_prob": 0.05, "outlier_std": 3.0}}},
    "stuck_sensors": {"sensors": {"lps": {"stuck_from_s": 1.0}, "gyro": {"stuck_from_s": 1.5},
                                  "mag": {"stuck_from_s": 0.7}, "encoders": {"stuck_from_s": 1.2}}},
    "imu_faults_latency": {"estimator": {"position": "imu"},
                           "sensors": {"accel": {"dropout_prob": 0.1, "outlier_prob": 0.1, "outlier_std": 1.0,
                                                 "latency_s": 0.01, "stuck_from_s": 1.8},
                                       "gyro": {"latency_s": 0.005, "bias": 0.01},
                                       "mag": {"latency_s": 0.02}}},
    "slow_sensors_no_course": {"sensors": {"lps": {"rate_hz": 4.0, "latency_s": 0.2}, "gyro": {"rate_hz": 80.0},
                                           "mag": {"rate_hz": 15.0}, "encoders": {"rate_hz": 60.0,
                                                                                  "ticks_per_rev": 64}},
                               "estimator": {"use_course": False}},
    "no_lps_no_mag": {"sensors": {"lps": {"enabled": False}, "mag": {"enabled": False}}},
    "pid_limits_bidirectional": {"controller": {"a": 1.5, "type": "pid", "integral_max": 0.05,
                                                "direction": "bidirectional"},
                                 "robot": {"v_max": 1.6, "omega_max": 0.8, "a_max": 1.0, "wheel_speed_max": 30.0},
                                 "loops": {"between": "hold"}},
    "disturbed_plant": {"disturbances": {"wheel_radius_scale": 1.03, "track_width_scale": 0.97,
                                         "longitudinal_slip": 0.05, "lateral_slip_s": 0.02, "accel": [0.1, -0.05],
                                         "accel_std": 0.3, "accel_time_constant_s": 0.5, "wheel_speed_max": 45.0,
                                         "wheel_accel_max": 60.0, "actuator_delay_s": 0.02}},
    "polynomial_from_rest": {"trajectory": {"kind": "polynomial", "x": [0.0, 0.15, -1.125e-2, 3.75e-4],
                                            "y": [0.0, 0.0, 9e-3, -3e-4]},
                             "robot": {"initial": {"x": 0.1, "y": 0.1, "theta": 0.5, "u": 0.0}},
                             "estimator": {"heading": "complementary"}},
    "expression_reference": {"trajectory": {"kind": "expression", "x": "0.8*t", "y": "0.3*sin(t)"},
                             "robot": {"initial": {"x": 0.0, "y": 0.1, "theta": 0.2, "u": 0.5}}},
}


def _scenario(name: str):
    return flatrack.scenario_from_dict(_merge(BASE, CASES[name]))


def assert_same_batch(py, c) -> None:
    """Every recorded series within TOL, every flag, count and measurement equal."""
    assert py.info["backend"] == "python" and c.info["backend"] == "c", c.info.get("notes")
    np.testing.assert_array_equal(py.t, c.t)
    for group in ("truth", "estimate", "commands"):
        a, b = getattr(py, group), getattr(c, group)
        assert set(a) == set(b), group
        for key, value in a.items():
            if value.dtype == bool:
                np.testing.assert_array_equal(b[key], value, err_msg=f"{group}.{key}")
                continue
            diff = np.abs(b[key] - value)
            worst = np.unravel_index(np.argmax(diff), diff.shape)
            assert diff[worst] <= TOL * (1 + abs(value[worst])), \
                f"{group}.{key}: largest difference {diff[worst]:.3g} at (step, robot) {worst}"
    assert set(py.measurements) == set(c.measurements)
    for key, value in py.measurements.items():
        other = c.measurements[key]
        assert other.shape == value.shape, key
        if value.size:
            np.testing.assert_allclose(other.astype(float), value.astype(float), rtol=0, atol=TOL, err_msg=key)
    assert py.info["fixes_rejected"] == c.info["fixes_rejected"]
    for a, b in zip(py.metrics, c.metrics):
        assert set(a) == set(b)
        for key, value in a.items():
            if isinstance(value, float):
                assert b[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
            else:
                assert b[key] == value, key


@pytest.mark.parametrize("name", sorted(CASES))
def test_c_loop_reproduces_python_loop(name):
    scenario = _scenario(name)
    seeds = [0, 11]
    assert_same_batch(simulate_batch(scenario, seeds, backend="python"),
                      simulate_batch(scenario, seeds, backend="c", threads=2))


def test_faults_are_exercised():
    # The fault cases must actually drop, reject and freeze samples (or they would test nothing).
    c = simulate_batch(_scenario("faults_everywhere"), [0, 11], backend="c")
    assert min(c.info["fixes_rejected"]) >= 3
    stuck = simulate_batch(_scenario("stuck_sensors"), [0], backend="c")
    steps = stuck.measurements["lps_step"]
    late = stuck.measurements["lps"][steps * (1 / 200.0) >= 1.0, 0]
    assert np.all(late == late[0])                         # frozen fixes...
    assert not np.any(stuck.measurements["lps_valid"][steps * (1 / 200.0) > 1.0])  # ...carry no information


def test_limit_flags_match_and_are_set():
    scenario = _scenario("pid_limits_bidirectional")
    py = simulate_batch(scenario, [0], backend="python")
    c = simulate_batch(scenario, [0], backend="c")
    assert any(c.commands[name].any() for name in LIMIT_FLAGS)
    for name in LIMIT_FLAGS:
        np.testing.assert_array_equal(c.commands[name], py.commands[name], err_msg=name)


def test_per_robot_disturbances_and_threads():
    # A mismatch study in one batch: every robot is its own run, whatever the batch or the threads.
    scenario = _scenario("ekf_odometry_predict")
    seeds = [4, 4, 9, 2, 7]
    overrides = {"wheel_radius_scale": np.array([0.95, 1.0, 1.05, 1.0, 1.02]),
                 "wheel_accel_max": np.array([np.inf, 50.0, np.inf, 80.0, np.inf])}
    py = simulate_batch(scenario, seeds, backend="python", disturbance_overrides=overrides)
    one = simulate_batch(scenario, seeds, backend="c", threads=1, disturbance_overrides=overrides)
    two = simulate_batch(scenario, seeds, backend="c", threads=2, disturbance_overrides=overrides)
    assert_same_batch(py, one)
    for key in one.truth:
        np.testing.assert_array_equal(one.truth[key], two.truth[key])
    alone = simulate_batch(scenario, [9], backend="c", disturbance_overrides={"wheel_radius_scale": 1.05,
                                                                             "wheel_accel_max": np.inf})
    np.testing.assert_array_equal(alone.truth["x"][:, 0], one.truth["x"][:, 2])


def test_single_run_through_simulate():
    scenario = _scenario("disturbed_plant")
    py = flatrack.simulate(scenario)
    c = flatrack.simulate(scenario, backend="c")
    assert c.info["backend"] == "c" and py.info["backend"] == "python"
    assert set(c.commands) == set(py.commands)
    np.testing.assert_allclose(c.state, py.state, rtol=0, atol=TOL)
    for key in py.estimates:
        np.testing.assert_allclose(c.estimates[key], py.estimates[key], rtol=0, atol=TOL)


class _KinematicSpec:
    """A scenario plant (the kinematic unicycle) the C loop does not take: another plant object."""

    kind = "kinematic (given)"

    def make(self, scenario, *, robots=None, seeds=None):
        from flatrack.simulation.plants import KinematicUnicycle

        return KinematicUnicycle.from_robot(scenario.controller.robot, substeps=2)


def _outer_loops(scenario):
    """The outer loops the C loop runs besides the scenario's: PID and the observer of both orders."""
    from dataclasses import replace

    from flatrack.control.flatness import FlatnessController
    from flatrack.control.observer import ObserverConfig, ObserverController
    from flatrack.core.gains import Gains

    cfg = scenario.controller
    pid = replace(cfg, gains=Gains.triple_root(cfg.gains.kd / 2.0))
    return {"pid": FlatnessController(pid, scenario.trajectory),
            "observer_1": ObserverController(cfg, scenario.trajectory, ObserverConfig(4.0, 1)),
            "observer_2_pid": ObserverController(pid, scenario.trajectory, ObserverConfig(6.0, 2))}


MISMATCH = {"wheel_radius_scale": np.array([1.05, 0.95]), "track_width_scale": np.array([1.0, 1.03])}


@pytest.mark.parametrize("case", ["ekf_odometry_predict", "complementary_imu_hold", "estimated_velocity",
                                  "faults_everywhere", "pid_limits_bidirectional"])
@pytest.mark.parametrize("loop", ["pid", "observer_1", "observer_2_pid"])
def test_given_controllers_run_on_the_c_loop(case, loop):
    # PID and the disturbance observer (both orders, predicted every step and corrected at the outer
    # updates, "hold" and "predict" between them) on robots whose wheels and track differ from the model.
    scenario = _scenario(case)
    ctl = _outer_loops(scenario)[loop]
    py = simulate_batch(scenario, [0, 11], backend="python", controller=ctl, disturbance_overrides=MISMATCH)
    c = simulate_batch(scenario, [0, 11], backend="c", controller=ctl, disturbance_overrides=MISMATCH, threads=2)
    assert c.info["controller"] == py.info["controller"] == ctl.name
    assert_same_batch(py, c)


def test_scenario_observer_runs_on_the_c_loop():
    # [controller] observer = {...}: the scenario's own outer loop, no controller given.
    scenario = flatrack.scenario_from_dict(_merge(BASE, {"controller": {"a": 1.2, "observer": {"bandwidth": 5.0,
                                                                                                "order": 2}}}))
    py = simulate_batch(scenario, [3], backend="python", disturbance_overrides={"wheel_radius_scale": 1.05})
    c = simulate_batch(scenario, [3], backend="c", disturbance_overrides={"wheel_radius_scale": 1.05})
    assert c.info["controller"] == "flatness+observer"
    assert_same_batch(py, c)
    # the observer acts: without it the same robot tracks differently
    pd = simulate_batch(scenario.replace(outer_loop=None), [3], backend="c",
                        disturbance_overrides={"wheel_radius_scale": 1.05})
    assert np.max(np.abs(pd.truth["x"] - c.truth["x"])) > 1e-3


def test_side_by_side_splits_into_c_batches_in_robot_order():
    from flatrack.control.composite import SideBySide
    from flatrack.control.flatness import FlatnessController

    scenario = _scenario("faults_everywhere")
    loops = _outer_loops(scenario)
    blocks = [(FlatnessController(scenario.controller, scenario.trajectory), 2), (loops["observer_2_pid"], 3),
              (loops["pid"], 1)]
    seeds = [0, 11, 5, 0, 11, 7]
    overrides = {"wheel_radius_scale": np.array([1.0, 1.05, 0.95, 1.05, 1.0, 1.02])}
    py = simulate_batch(scenario, seeds, backend="python", controller=SideBySide(blocks),
                        disturbance_overrides=overrides)
    c = simulate_batch(scenario, seeds, backend="c", controller=SideBySide(blocks), disturbance_overrides=overrides)
    assert c.info["c_batches"] == 3
    assert_same_batch(py, c)
    # robot 3 (the observer's second) is the same run alone
    alone = simulate_batch(scenario, [0], backend="c", controller=loops["observer_2_pid"],
                           disturbance_overrides={"wheel_radius_scale": 1.05})
    np.testing.assert_array_equal(alone.truth["x"][:, 0], c.truth["x"][:, 3])
    assert alone.metrics[0] == c.metrics[3]


def test_unsupported_runs_fall_back_to_python_with_a_note():
    from flatrack.control.composite import SideBySide
    from flatrack.control.flatness import FlatnessController
    from flatrack.core.trajectories import circle

    scenario = _scenario("ekf_odometry_predict")
    other = FlatnessController(scenario.controller, circle((1.0, 4.0), 5.5, 2.0))
    res = simulate_batch(scenario, [0], backend="c", controller=other)
    assert res.info["backend"] == "python"
    assert any("another reference" in note for note in res.info["notes"])
    # one block the C loop cannot run sends the whole side-by-side batch to Python
    own = FlatnessController(scenario.controller, scenario.trajectory)
    mixed = simulate_batch(scenario, [0, 1], backend="c", controller=SideBySide([(own, 1), (other, 1)]))
    assert mixed.info["backend"] == "python" and any("another reference" in n for n in mixed.info["notes"])
    single = flatrack.simulate(scenario.replace(plant=_KinematicSpec()), backend="c")
    assert single.info["backend"] == "python" and any("plant" in note for note in single.info["notes"])
    auto = simulate_batch(scenario, [0], backend="auto")
    assert auto.info["backend"] == "c" and "notes" not in auto.info
    with pytest.raises(flatrack.FlatrackError, match="backend"):
        simulate_batch(scenario, [0], backend="fortran")
