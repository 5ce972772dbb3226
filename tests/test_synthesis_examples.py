"""Examples 4 and 5 of the synthesis engine and synthesized models run as scenarios.

Symbolic results are compared with ``sympy.simplify(a - b) == 0``. Simulated
errors are compared with the closed form from the matrix exponential of the
companion matrix; with DOP853 at rtol 1e-11 / atol 1e-12 the integration
error stays below 1e-9 m over these runs, so 1e-7 m is a safe bound that
still fails for any modelling or sign error (those give errors of cm to m).
"""

import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import flatrack
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.synthesis import load_model, model_from_dict, synthesize

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "examples" / "models"


def by_name(symbols):
    return {s.name: s for s in symbols}


def textbook_computed_torque(q1, q2, dq1, dq2, v1, v2, m1, m2, l1, lc1, lc2, i1, i2, g):
    """tau = D(q) v + C(q, dq) dq + G(q), Spong et al. (2006) eq. 7.85-7.87, written out independently."""
    d = sp.Matrix([[m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * sp.cos(q2)) + i1 + i2,
                    m2 * (lc2**2 + l1 * lc2 * sp.cos(q2)) + i2],
                   [m2 * (lc2**2 + l1 * lc2 * sp.cos(q2)) + i2, m2 * lc2**2 + i2]])
    h = -m2 * l1 * lc2 * sp.sin(q2)
    c = sp.Matrix([[h * dq2, h * dq2 + h * dq1], [-h * dq1, 0]])
    grav = sp.Matrix([(m1 * lc1 + m2 * l1) * g * sp.cos(q1) + m2 * lc2 * g * sp.cos(q1 + q2),
                      m2 * lc2 * g * sp.cos(q1 + q2)])
    return d * sp.Matrix([v1, v2]) + c * sp.Matrix([dq1, dq2]) + grav


def test_manipulator_gives_computed_torque_control_symbolically():
    res = synthesize(load_model(MODELS / "two_link_manipulator.toml", keep_symbolic=True))
    assert res.exists
    s = by_name(res.model.states + res.model.linear_inputs + res.model.symbolic_params)
    expected = textbook_computed_torque(*(s[n] for n in ("q1", "q2", "dq1", "dq2", "v1", "v2", "m1", "m2",
                                                          "l1", "lc1", "lc2", "I1", "I2", "g")))
    for got, want in zip(res.feedback, expected):
        assert sp.simplify(got - want) == 0
    assert [sp.simplify(h - s[n]) for h, n in zip(res.flat_output, ("q1", "q2"))] == [0, 0]
    # Condition 1: det d tau / d v = det D(q) > 0, so the singular set has no real point.
    d_det = sp.Matrix(expected).jacobian(sp.Matrix([s["v1"], s["v2"]])).det()
    assert sp.simplify(res.condition1_det - d_det) == 0


def test_manipulator_with_numeric_parameters():
    res = synthesize(load_model(MODELS / "two_link_manipulator.toml"))
    s = by_name(res.model.states + res.model.linear_inputs)
    values = dict(m1=1, m2=1, l1=1, lc1=sp.Rational(1, 2), lc2=sp.Rational(1, 2), i1=sp.Rational(1, 12),
                  i2=sp.Rational(1, 12), g=sp.Rational(981, 100))
    expected = textbook_computed_torque(*(s[n] for n in ("q1", "q2", "dq1", "dq2", "v1", "v2")), **values)
    for got, want in zip(res.feedback, expected):
        assert sp.simplify(got - want) == 0


@pytest.fixture(scope="module")
def dynamic():
    return synthesize(load_model(MODELS / "dynamic_ddwmr.toml"))


def test_dynamic_ddwmr_feedback_gives_third_order_integrators(dynamic):
    """With w = d(y, j) closed around system B, the flat output obeys p''' = j exactly."""
    assert dynamic.exists and (dynamic.n, dynamic.k) == (2, 3)
    m = dynamic.model
    y = sp.Matrix(m.states)
    g = sp.Matrix(m.dynamics).xreplace(dict(zip(m.inputs, dynamic.feedback)))
    p = sp.Matrix(dynamic.flat_output)
    for _ in range(3):
        p = p.jacobian(y) * g
    assert sp.simplify(p - sp.Matrix(m.linear_inputs)) == sp.zeros(2, 1)
    assert "v = 0" in dynamic.singular_set


def test_dynamic_ddwmr_from_flat_output_agrees(dynamic):
    data = tomllib.loads((MODELS / "dynamic_ddwmr.toml").read_text())
    del data["linear"]["chart"]
    data["linear"]["flat_output"] = ["px", "py"]
    flat = synthesize(model_from_dict(data, "dynamic_flat.toml"))
    assert flat.exists
    names = {s.name: s for s in dynamic.model.states + dynamic.model.linear_inputs}
    rename = {s: names[s.name] for s in flat.model.states + flat.model.linear_inputs}
    for a, b in zip(flat.feedback, dynamic.feedback):
        assert sp.simplify(a.xreplace(rename) - b) == 0


def test_dynamic_ddwmr_torques_match_newton_euler(dynamic):
    """Wheel torques from the feedback reproduce the commanded jerk through m v' and J omega'."""
    m = dynamic.model
    s = by_name(m.states + m.linear_inputs)
    mass, inertia, r, d = 10, sp.Rational(2, 5), sp.Rational(1, 20), sp.Rational(13, 50)
    th, v, om, ts = s["theta"], s["v"], s["omega"], s["tau_sum"]
    jx, jy = s["jx"], s["jy"]
    # jerk along / across the heading: v'' - v omega^2 and 2 v' omega + v omega'
    j_t = jx * sp.cos(th) + jy * sp.sin(th)
    j_n = -jx * sp.sin(th) + jy * sp.cos(th)
    dv = ts / (mass * r)
    tau_sum_rate = mass * r * (j_t + v * om**2)
    omega_dot = (j_n - 2 * dv * om) / v
    tau_diff = 2 * inertia * r * omega_dot / d
    assert sp.simplify(dynamic.feedback[0] - tau_sum_rate) == 0
    assert sp.simplify(dynamic.feedback[1] - tau_diff) == 0


# ----------------------------------------------------------------------------- scenarios


def test_dynamic_ddwmr_circle_scenario_matches_closed_form():
    scenario = flatrack.load_scenario(MODELS / "dynamic_ddwmr_circle.toml")
    result = flatrack.simulate(scenario)
    assert result.info["linear_system"] == "T(2, 3)"
    np.testing.assert_allclose(result.info["error_polynomial"], [1.0, 3.6, 4.32, 1.728])
    assert result.metrics["closed_form_max_abs_diff_m"] <= 1e-7
    assert result.metrics["max_deviation_m"] > 0.3   # the start is far off: the match is not trivial
    assert result.metrics["final_error_m"] < 1e-6
    # The flat output is the model's (px, py); theta is the model's heading state.
    np.testing.assert_allclose(result.x, result.model_state["px"])
    np.testing.assert_allclose(result.theta, result.model_state["theta"])


def kinematic_scenario(**changes):
    data = {
        "name": "kinematic_model",
        "trajectory": {"kind": "polynomial", "x": [0.0, 0.15, -1.125e-2, 3.75e-4], "y": [0.0, 0.0, 9e-3, -3e-4]},
        "robot": {"model": str(MODELS / "ddwmr_forward.toml"),
                  "model_initial": {"px": 0.1, "py": 0.1, "u": 0.5, "theta": 0.5}},
        "controller": {"a": 1.2},
        "simulation": {"duration": 8.0},
    }
    for section, values in changes.items():
        if values is None:
            data.pop(section)
        else:
            data.setdefault(section, {}).update(values)
    return data


def test_kinematic_model_scenario_matches_the_built_in_controller():
    """Example 1 run from its model file tracks exactly like the built-in controller (paper case 4)."""
    model_run = flatrack.simulate(flatrack.scenario_from_dict(kinematic_scenario()))
    builtin = flatrack.simulate(flatrack.scenario_from_dict({
        "name": "builtin", "trajectory": kinematic_scenario()["trajectory"],
        "robot": {"initial": {"x": 0.1, "y": 0.1, "theta": 0.5, "u": 0.5}, "wheel_radius": 0.05,
                  "track_width": 0.26},
        "controller": {"a": 1.2}, "simulation": {"duration": 8.0}}))
    assert model_run.metrics["closed_form_max_abs_diff_m"] <= 1e-7
    np.testing.assert_allclose(model_run.error, builtin.error, atol=1e-7)
    np.testing.assert_allclose(model_run.closed_form, builtin.closed_form, atol=1e-12)


def test_kinematic_model_with_integral_action():
    scenario = flatrack.scenario_from_dict(kinematic_scenario(controller={"a": 1.5, "type": "pid"}))
    result = flatrack.simulate(scenario)
    assert result.info["integral_action"] is True
    assert len(result.info["error_polynomial"]) == 4
    assert result.metrics["closed_form_max_abs_diff_m"] <= 1e-7


@pytest.mark.parametrize("changes, key", [
    ({"robot": {"model_initial": {"px": 0.1, "py": 0.1, "u": 0.5}}}, "robot.model_initial.theta"),
    ({"robot": {"model_initial": {"px": 0.1, "py": 0.1, "u": 0.5, "theta": 0, "w": 1}}},
     "robot.model_initial.w"),
    ({"robot": {"initial": {"x": 1.0}}}, "robot.initial"),
    ({"robot": {"model": "no_such_model.toml"}}, ""),
    ({"robot": {"model": str(MODELS / "no_transformation.toml")}}, "robot.model"),
    ({"robot": {"model_params": {"m": "x"}}}, "robot.model_params.m"),
])
def test_model_scenario_errors(changes, key):
    with pytest.raises(ScenarioError) as info:
        flatrack.scenario_from_dict(kinematic_scenario(**changes))
    assert info.value.key == key, str(info.value)


def test_model_scenario_gain_and_mode_errors():
    data = kinematic_scenario(controller={"a": None})
    data["controller"] = {"kp": 1.0, "kd": 2.0}
    data["robot"]["model"] = str(MODELS / "dynamic_ddwmr.toml")
    data["robot"]["model_initial"] = {"px": 0, "py": 0, "theta": 0, "v": 1, "omega": 0, "tau_sum": 0}
    with pytest.raises(ScenarioError, match="degree 3"):
        flatrack.simulate(flatrack.scenario_from_dict(data))
    sampled = flatrack.scenario_from_dict(kinematic_scenario(simulation={"mode": "sampled"}))
    with pytest.raises(ScenarioError) as info:
        flatrack.simulate(sampled)
    assert info.value.key == "simulation.mode"
    with pytest.raises(FlatrackError):
        flatrack.simulate(flatrack.scenario_from_dict(kinematic_scenario()), backend="c")


def test_dynamic_ddwmr_without_extension_is_not_linearizable():
    """Five states cannot be T(2, k): the class I extension of example 5 is needed."""
    data = {"system": {"states": ["px", "py", "theta", "v", "omega"], "inputs": ["tau_sum", "tau_diff"],
                       "dynamics": ["v*cos(theta)", "v*sin(theta)", "omega", "tau_sum/(m*r)",
                                    "d*tau_diff/(2*J*r)"],
                       "params": {"m": 10.0, "J": 0.4, "r": 0.05, "d": 0.26}},
            "linear": {"flat_output": ["px", "py"]}}
    res = synthesize(model_from_dict(data, "dynamic_plain.toml"))
    assert not res.exists and "5 states" in res.reason


def test_shipped_kinematic_model_scenario():
    result = flatrack.simulate(flatrack.load_scenario(MODELS / "ddwmr_forward_polynomial.toml"))
    assert result.info["linear_system"] == "T(2, 2)"
    assert result.metrics["closed_form_max_abs_diff_m"] <= 1e-7
    assert result.metrics["final_error_m"] < 1e-6


def test_model_params_override_must_name_a_parameter():
    data = kinematic_scenario()
    data["robot"]["model"] = str(MODELS / "dynamic_ddwmr.toml")
    data["robot"]["model_initial"] = {"px": 0, "py": 0, "theta": 0, "v": 1, "omega": 0, "tau_sum": 0}
    data["robot"]["model_params"] = {"mass": 12.0}
    with pytest.raises(ScenarioError) as info:
        flatrack.scenario_from_dict(data)
    assert info.value.key == "robot.model_params.mass"
    data["robot"]["model_params"] = {"m": 12.0}
    spec = flatrack.scenario_from_dict(data).model
    assert spec.synthesis.model.params[sp.Symbol("m", positive=True, real=True)] == 12
