"""Simulation results, output files and scenario loading end to end (every trajectory kind)."""

from __future__ import annotations

import csv
import importlib
import json
import math
import textwrap

import numpy as np
import pytest

import flatrack
import flatrack.io.scenario
from flatrack import FlatrackError
from flatrack.core.metrics import METRIC_KEYS
from dataclasses import replace

from flatrack.simulation.scenario import SimulationSettings

from conftest import make_scenario


ISSUE_EXAMPLE = textwrap.dedent("""\
    name = "cubic polynomial, controller A"
    [trajectory]
    kind = "polynomial"
    x = [0.0, 0.15, -1.125e-2, 3.75e-4]
    y = [0.0, 0.0, 9e-3, -3e-4]
    [robot]
    initial = { x = 0.1, y = 0.1, theta = 0.5, u = 0.5 }
    wheel_radius = 0.05
    track_width = 0.26
    [controller]
    a = 1.2
    direction = "forward"
    eps = 1e-3
    [simulation]
    duration = 20.0
    mode = "continuous"
    """)

REQUIRED_CSV_COLUMNS = ("t", "x", "y", "theta", "u", "x_ref", "y_ref", "e_x", "e_y", "v", "omega",
                        "wheel_left", "wheel_right")


def check_result_consistency(result: flatrack.SimulationResult) -> None:
    n = len(result.t)
    assert result.state.shape == (n, 4)
    assert result.reference.shape == (n, 3, 2)
    assert result.error.shape == (n, 2)
    np.testing.assert_array_equal(result.error, result.state[:, :2] - result.reference[:, 0])
    np.testing.assert_allclose(result.reference,
                               np.moveaxis(result.scenario.trajectory.derivatives(result.t, 2), -1, 0))
    robot = result.scenario.robot
    wl, wr = robot.wheel_speeds(result.commands["v"], result.commands["omega"])
    np.testing.assert_allclose(result.commands["wheel_left"], wl, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(result.commands["wheel_right"], wr, rtol=1e-14, atol=1e-14)
    assert set(METRIC_KEYS) <= set(result.metrics)
    for name in ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y"):
        assert result.commands[name].shape == (n,)
        assert np.all(np.isfinite(result.commands[name]))


def test_issue_example_scenario_file(tmp_path):
    path = tmp_path / "cubic.toml"
    path.write_text(ISSUE_EXAMPLE)
    scenario = flatrack.load_scenario(path)
    assert scenario.name == "cubic polynomial, controller A"
    assert scenario.source == str(path)
    assert scenario.controller.gains.kp == pytest.approx(1.44) and scenario.controller.gains.kd == pytest.approx(2.4)
    result = flatrack.simulate(scenario)
    check_result_consistency(result)
    assert result.t[0] == 0.0 and result.t[-1] == 20.0
    assert len(result.t) == 2001      # default output at 100 Hz
    assert result.info["mode"] == "continuous"
    assert result.metrics["closed_form_max_abs_diff_m"] < 1e-8
    np.testing.assert_allclose(result.closed_form, result.error, atol=1e-8)
    # e(0) = p(0) - p_d(0) = (0.1, 0.1).
    np.testing.assert_allclose(result.error[0], [0.1, 0.1], atol=1e-15)


def test_sampled_mode_result(tmp_path):
    path = tmp_path / "sampled.toml"
    path.write_text(ISSUE_EXAMPLE.replace('mode = "continuous"', 'mode = "sampled"\nrate_hz = 1000')
                    .replace("duration = 20.0", "duration = 2.0"))
    result = flatrack.simulate(flatrack.load_scenario(path))
    check_result_consistency(result)
    assert len(result.t) == 2001
    np.testing.assert_allclose(np.diff(result.t), 1e-3, rtol=1e-9)
    assert result.info["mode"] == "sampled" and result.info["rate_hz"] == 1000.0
    assert result.metrics["closed_form_max_abs_diff_m"] is None
    # At 1 kHz the first-order hold error stays far below the initial 0.14 m error but is not 0.
    gap = np.max(np.abs(result.error - result.closed_form))
    assert 1e-7 < gap < 1e-3


def test_output_files(tmp_path):
    result = flatrack.simulate(make_scenario("sinusoid", simulation={"duration": 3.0}))
    result.write_csv(tmp_path / "trajectory.csv")
    result.write_metrics(tmp_path / "metrics.json")
    with (tmp_path / "trajectory.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert set(REQUIRED_CSV_COLUMNS) <= set(rows[0])
    assert len(rows) == len(result.t)
    for k in (0, 150, len(rows) - 1):
        row = {key: float(value) for key, value in rows[k].items()}
        assert row["t"] == result.t[k]
        assert row["e_x"] == pytest.approx(row["x"] - row["x_ref"], abs=1e-12)
        assert row["e_y"] == pytest.approx(row["y"] - row["y_ref"], abs=1e-12)
        assert row["wheel_right"] == result.commands["wheel_right"][k]   # repr round trip is exact
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert set(METRIC_KEYS) <= set(payload)
    assert payload["max_deviation_m"] == result.metrics["max_deviation_m"]
    assert payload["scenario"] == "test"


def test_metrics_json_null_where_closed_form_does_not_apply(tmp_path):
    scenario = make_scenario("circle", initial={"x": 4.0, "y": 1.0, "theta": 0.0, "u": 4.0},
                             robot={"v_max": 4.5}, simulation={"duration": 2.0})
    result = flatrack.simulate(scenario)
    result.write_metrics(tmp_path / "metrics.json")
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert payload["closed_form_max_abs_diff_m"] is None
    assert payload["time_saturated_s"] > 0


def write_kind(tmp_path, kind: str) -> str:
    """A [trajectory] table of each kind, as TOML text (csv kind writes its data file too)."""
    tables = {
        "sinusoid": 'kind = "sinusoid"\nspeed = 1.0\namplitude = 1.0\nomega = 0.5',
        "figure_eight": 'kind = "figure_eight"\nx_amplitude = 2.0\ny_amplitude = 1.0\nperiod = 20.0',
        "superellipse": 'kind = "superellipse"\nradius = 2.0\nperiod = 10.0\nexponent = 16',
        "polynomial": 'kind = "polynomial"\nx = [0.0, 0.15, -1.125e-2, 3.75e-4]\ny = [0.0, 0.0, 9e-3, -3e-4]',
        "circle": 'kind = "circle"\ncenter = [1.0, 4.0]\nradius = 5.0\nspeed = -5.0\nphase = -1.5707963267948966',
        "waypoints": 'kind = "waypoints"\npoints = [[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 1.0]]\nspeed = 0.5',
        "expression": 'kind = "expression"\nx = "2*cos(2*pi*t/20)"\ny = "sin(4*pi*t/20)"',
        "csv": 'kind = "csv"\nfile = "ref.csv"',
        "path": 'kind = "path"\npoints = [[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 1.0]]',
    }
    if kind == "csv":
        ts = np.linspace(0.0, 5.0, 51)
        (tmp_path / "ref.csv").write_text(
            "t,x,y\n" + "".join(f"{float(a)!r},{0.3 * float(a)!r},{math.sin(float(a))!r}\n" for a in ts))
    return tables[kind]


@pytest.mark.parametrize("kind", flatrack.io.scenario.TRAJECTORY_KINDS)
def test_every_trajectory_kind_loads_from_toml_and_simulates(tmp_path, monkeypatch, kind):
    start = {"circle": "{ x = 1.0, y = -1.0, theta = 3.0, u = 5.0 }",
             "figure_eight": "{ x = 1.8, y = -0.1, theta = 1.5707963, u = 0.5 }",
             "superellipse": "{ x = 1.8, y = -0.3, theta = 0.95, u = 1.0 }"}.get(
        kind, "{ x = 0.1, y = 0.1, theta = 0.5, u = 0.5 }")
    # A path is timed under the robot's limits: it needs a speed and an acceleration limit.
    limits = "v_max = 1.0\na_max = 1.0\n" if kind == "path" else ""
    text = (f'name = "{kind}"\n[trajectory]\n{write_kind(tmp_path, kind)}\n[robot]\nwheel_radius = 0.05\ntrack_width = 0.26\ninitial = {start}\n'
            f'{limits}[controller]\na = 1.2\n[simulation]\nduration = 4.0\n')
    # Run from another directory: relative data paths resolve against the scenario file.
    sub = tmp_path / "elsewhere"
    sub.mkdir()
    monkeypatch.chdir(sub)
    path = tmp_path / f"{kind}.toml"
    path.write_text(text)
    scenario = flatrack.load_scenario(path)
    assert scenario.trajectory.spec["kind"] == kind
    result = flatrack.simulate(scenario)
    check_result_consistency(result)
    m = result.metrics
    if m["time_near_singular_s"] == 0 and m["time_saturated_s"] == 0:
        assert m["closed_form_max_abs_diff_m"] <= 1e-8
    # Converging: with a = 1.2 the error envelope (1 + 1.2 t + |e'(0)/e(0)| t) exp(-1.2 t) is
    # below 0.25 of its start by t = 4 s for these initial states.
    assert m["final_error_m"] < max(0.25 * m["max_deviation_m"], 1e-6)


def test_scenario_replace_and_settings():
    scenario = make_scenario("polynomial")
    other = scenario.replace(simulation=SimulationSettings(duration=1.0, output_rate_hz=50.0))
    assert scenario.simulation.duration == 10.0
    result = flatrack.simulate(other)
    assert len(result.t) == 51
    assert result.metrics["duration_s"] == 1.0


def test_unknown_backend_is_a_user_error():
    with pytest.raises(FlatrackError, match="unknown backend"):
        flatrack.simulate(make_scenario("polynomial"), backend="fortran")


def test_a_scenario_built_in_python_runs_like_the_same_scenario_from_toml():
    """Typed sections: giving ``sensing`` in Python routes to the sensor loop exactly as [sensors] in TOML does."""
    from flatrack.simulation.sensing.config import SensingConfig

    plain = make_scenario("polynomial", simulation={"duration": 0.5})
    assert plain.sensing is None and plain.model is None
    assert flatrack.simulate(plain).info["mode"] == "continuous"
    in_python = plain.replace(sensing=SensingConfig())
    from_toml = make_scenario("polynomial", simulation={"duration": 0.5}, loops={"substeps": 2})
    a, b = flatrack.simulate(in_python), flatrack.simulate(from_toml)
    assert a.info["mode"] == b.info["mode"] == "sensors"
    np.testing.assert_array_equal(a.state, b.state)  # exact: one scenario, two spellings, the same code


def test_replace_validates_again():
    plain = make_scenario("polynomial", simulation={"duration": 0.5})
    with pytest.raises(ValueError, match="simulation.substeps"):
        plain.replace(simulation=replace(plain.simulation, substeps=0))
    with pytest.raises(ValueError, match="robot.initial.x"):
        plain.replace(initial=replace(plain.initial, x=math.inf))


@pytest.mark.parametrize("rhs", ["c", "python"])
def test_integration_failure_is_reported(monkeypatch, rhs):
    class Failed:
        status, message, nfev = -1, "step size too small", 0

    monkeypatch.setattr("scipy.integrate.solve_ivp", lambda *a, **k: Failed())
    with pytest.raises(FlatrackError, match="integration failed"):
        flatrack.simulate(make_scenario("polynomial", simulation={"duration": 0.5}), rhs=rhs, solver="scipy")


@pytest.mark.parametrize("theta", [1e15, -3e8, 7.0, 4.0])
def test_a_large_initial_heading_is_wrapped(theta):
    from flatrack.simulation.scenario import InitialState

    wrapped = InitialState(theta=theta).theta
    assert -math.pi <= wrapped <= math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(theta), abs=1e-9)
    assert InitialState(theta=0.5).theta == 0.5 and InitialState(theta=math.pi).theta == math.pi
