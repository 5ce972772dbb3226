"""Synthesis engine: the shipped examples, malformed models and the ``flatrack synth`` command.

Results are compared symbolically: ``sympy.simplify(a - b) == 0`` for every
component, never by string comparison.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import sympy as sp

from flatrack.errors import ScenarioError
from flatrack.synthesis import load_model, model_from_dict, synthesize, to_dict

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "examples" / "models"


def sym(model, name):
    """The symbol of a state or input of the model by name."""
    for s in model.states + model.inputs + model.linear_states + model.linear_inputs:
        if s.name == name:
            return s
    raise KeyError(name)


def assert_same(actual, expected):
    assert len(actual) == len(expected)
    for a, b in zip(actual, expected):
        assert sp.simplify(sp.sympify(a) - sp.sympify(b)) == 0, (a, b)


@pytest.fixture(scope="module")
def forward():
    return synthesize(load_model(MODELS / "ddwmr_forward.toml"))


def paper_feedback(model):
    """Paper eq. (52)-(53) with the sign that makes p'' = a hold (docs/method.md, section 2.3)."""
    th, u, ax, ay = (sym(model, n) for n in ("theta", "u", "ax", "ay"))
    return [ax * sp.cos(th) + ay * sp.sin(th), (ay * sp.cos(th) - ax * sp.sin(th)) / u]


def test_forward_chart_gives_paper_eq_51_to_53(forward):
    m = forward.model
    assert forward.exists and forward.reason is None
    vx, vy, ax, ay = (sym(m, n) for n in ("vx", "vy", "ax", "ay"))
    # eq. (51): rho in the coordinates of T(2, 2)
    assert_same(forward.rho, [(vx * ax + vy * ay) / sp.sqrt(vx**2 + vy**2),
                              (vx * ay - vy * ax) / (vx**2 + vy**2)])
    assert_same(forward.feedback, paper_feedback(m))
    assert_same(forward.flat_output, [sym(m, "px"), sym(m, "py")])
    assert len(forward.rho_solutions) == 1
    # Condition 1 fails on u = 0 only.
    assert_same([forward.condition1_det], [1 / sym(m, "u")])
    assert "u = 0" in forward.singular_set


def test_forward_jacobian(forward):
    m = forward.model
    vx, vy = sym(m, "vx"), sym(m, "vy")
    r = sp.sqrt(vx**2 + vy**2)
    expected = sp.Matrix([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, vx / r, vy / r],
                          [0, 0, -vy / r**2, vx / r**2]])
    assert sp.simplify(forward.jacobian - expected) == sp.zeros(4, 4)


def test_feedback_linearizes_system_q(forward):
    """Closing w = d(y, a) around system Q gives p'' = a (checked by differentiating p twice)."""
    m = forward.model
    g = sp.Matrix(m.dynamics).xreplace(dict(zip(m.inputs, forward.feedback)))
    y = sp.Matrix(m.states)
    p = sp.Matrix(forward.flat_output)
    dp = p.jacobian(y) * g
    ddp = dp.jacobian(y) * g
    assert sp.simplify(ddp - sp.Matrix(m.linear_inputs)) == sp.zeros(2, 1)


def test_backward_chart_gives_the_same_feedback(forward):
    back = synthesize(load_model(MODELS / "ddwmr_backward.toml"))
    assert back.exists
    m = back.model
    assert_same(back.feedback, paper_feedback(m))
    assert_same(back.flat_output, [sym(m, "px"), sym(m, "py")])
    vx, vy, ax, ay = (sym(m, n) for n in ("vx", "vy", "ax", "ay"))
    assert_same(back.rho, [-(vx * ax + vy * ay) / sp.sqrt(vx**2 + vy**2),
                           (vx * ay - vy * ax) / (vx**2 + vy**2)])


def test_backward_chart_with_positive_speed_fails_on_position_rows():
    """With u = +|v| and theta = atan2 + pi the heading opposes the velocity: rows 1-2 fail."""
    text = (MODELS / "ddwmr_backward.toml").read_text()
    import tomllib

    data = tomllib.loads(text)
    data["linear"]["chart"][2] = "sqrt(vx**2 + vy**2)"
    data["system"]["assume"] = {"u": "positive"}
    res = synthesize(model_from_dict(data, "backward_plus.toml"))
    assert not res.exists
    assert "equation 1 (d(px)/dt)" in res.reason and "equation 2 (d(py)/dt)" in res.reason
    failed = [r for r in res.rows if not r.holds]
    assert [r.index for r in failed] == [1, 2]
    vx = sym(res.model, "vx")
    assert sp.simplify(failed[0].residual - 2 * vx) == 0


def test_flat_output_mode_gives_the_same_feedback():
    res = synthesize(load_model(MODELS / "ddwmr_flat_output.toml"))
    assert res.exists
    m = res.model
    assert_same(res.feedback, paper_feedback(m))
    u, th = sym(m, "u"), sym(m, "theta")
    assert_same(res.inverse, [sym(m, "px"), sym(m, "py"), u * sp.cos(th), u * sp.sin(th)])
    assert "u = 0" in res.singular_set


def test_flat_output_with_wrong_relative_degree_is_rejected():
    data = {"system": {"states": ["px", "py", "u", "theta"], "inputs": ["at", "omega"],
                       "dynamics": ["u*cos(theta)", "u*sin(theta)", "at", "omega"]},
            "linear": {"flat_output": ["u", "theta"]}}
    res = synthesize(model_from_dict(data))
    assert not res.exists
    assert "depends on the input" in res.reason and "order 1" in res.reason


def test_no_transformation_names_the_failing_equation():
    res = synthesize(load_model(MODELS / "no_transformation.toml"))
    assert not res.exists
    assert res.reason.startswith("equation 1 (d(y1)/dt)")
    row = res.rows[0]
    assert not row.holds and sp.simplify(row.residual + sym(res.model, "z1") ** 2) == 0
    d = to_dict(res)
    assert d["exists"] is False and d["rho"] is None and d["feedback_measured"] is None


def test_dimension_mismatch_is_an_answer():
    data = {"system": {"states": ["a", "b"], "inputs": ["w1", "w2"], "dynamics": ["b", "w1"]},
            "linear": {"states": ["z1", "z2"], "inputs": ["v"], "chart": ["z1", "z2"]}}
    res = synthesize(model_from_dict(data))
    assert not res.exists and "2 inputs" in res.reason


def test_symbolic_parameters_are_kept():
    data = {"system": {"states": ["q", "dq"], "inputs": ["tau"],
                       "dynamics": ["dq", "(tau - c*dq - m*g0*sin(q))/m"], "params": {"g0": 9.81}},
            "linear": {"states": ["z", "dz"], "inputs": ["v"], "chart": ["z", "dz"]}}
    res = synthesize(model_from_dict(data))
    assert res.exists
    m = res.model
    names = [s.name for s in m.symbolic_params]
    assert names == ["c", "m"]
    c, mass = m.symbolic_params
    q, dq, v = sym(m, "q"), sym(m, "dq"), sym(m, "v")
    assert_same(res.feedback, [mass * v + c * dq + mass * sp.Rational(981, 100) * sp.sin(q)])


@pytest.mark.parametrize("patch, key", [
    (lambda d: d["system"].pop("states"), "system.states"),
    (lambda d: d["system"].__setitem__("dynamics", ["u*cos(theta)"]), "system.dynamics"),
    (lambda d: d["system"].__setitem__("dynamics", ["u*cos(theta)", "u*sin(theta)", "at",
                                                    "__import__('os')"]), "system.dynamics[3]"),
    (lambda d: d["system"].__setitem__("dynamics", ["u.real", "0", "at", "omega"]), "system.dynamics[0]"),
    (lambda d: d["system"].__setitem__("params", {"m": "heavy"}), "system.params.m"),
    (lambda d: d["system"].__setitem__("colour", 1), "system.colour"),
    (lambda d: d["linear"].__setitem__("chart", ["zx", "zy", "px", "vy"]), "linear.chart[2]"),
    (lambda d: d["linear"].__setitem__("flat_output", ["px", "py"]), "linear.chart"),
    (lambda d: d["linear"].__setitem__("states", ["zx", "zy", "vx", "px"]), "linear.states[3]"),
    (lambda d: d["system"].__setitem__("assume", {"u": "huge"}), "system.assume.u"),
])
def test_malformed_models_name_file_and_key(patch, key):
    import tomllib

    data = tomllib.loads((MODELS / "ddwmr_forward.toml").read_text())
    patch(data)
    with pytest.raises(ScenarioError) as info:
        model_from_dict(data, "bad.toml")
    assert info.value.source == "bad.toml"
    assert info.value.key == key, str(info.value)


# ----------------------------------------------------------------------------- command line


def run_synth(*args):
    exe = Path(sys.executable).with_name("flatrack")
    cmd = [str(exe), "synth", *args] if exe.exists() else [sys.executable, "-m", "flatrack.apps.synth_cli",
                                                           "synth", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_cli_writes_outputs(tmp_path):
    proc = run_synth("examples/models/ddwmr_forward.toml", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "a class C linearizing transformation exists" in proc.stdout
    for name in ("synthesis.json", "derivation.md", "controller.py", "controller.c", "controller.h"):
        assert (tmp_path / name).is_file(), name
    data = json.loads((tmp_path / "synthesis.json").read_text())
    assert data["exists"] is True and data["reason"] is None
    assert data["flat_output"] == ["px", "py"]
    assert "u = 0" in data["singular_set"]
    for key in ("rho", "feedback_measured", "jacobian"):
        assert data[key]
    assert "$$" in (tmp_path / "derivation.md").read_text()


def test_cli_no_transformation_is_exit_0(tmp_path):
    proc = run_synth("examples/models/no_transformation.toml", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "synthesis.json").read_text())
    assert data["exists"] is False and "equation 1" in data["reason"]
    assert not (tmp_path / "controller.c").exists()


def test_cli_malformed_is_exit_2_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[system]\nstates = ["a"]\ninputs = ["w"]\ndynamics = ["w + open(1)"]\n'
                   '[linear]\nstates = ["z"]\ninputs = ["v"]\nchart = ["z"]\n')
    proc = run_synth(str(bad))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flatrack: error: ")
    assert "bad.toml" in lines[0] and "system.dynamics[0]" in lines[0]
    assert "Traceback" not in proc.stderr
    missing = run_synth(str(tmp_path / "missing.toml"))
    assert missing.returncode == 2 and "file not found" in missing.stderr


def test_several_solutions_are_listed():
    data = {"system": {"states": ["y1", "y2"], "inputs": ["w"], "dynamics": ["y2", "w**2"]},
            "linear": {"states": ["z1", "z2"], "inputs": ["v"], "chart": ["z1", "z2"]}}
    res = synthesize(model_from_dict(data))
    assert res.exists
    v = sym(res.model, "v")
    sols = sorted((s[0] for s in res.rho_solutions), key=sp.default_sort_key)
    assert len(sols) == 2
    assert {sp.simplify(s**2 - v) for s in sols} == {0}
    assert any("2 solutions" in note for note in res.notes)


def test_no_row_with_the_input_is_an_answer():
    data = {"system": {"states": ["y1", "y2"], "inputs": ["w"], "dynamics": ["y2", "y1"]},
            "linear": {"states": ["z1", "z2"], "inputs": ["v"], "chart": ["z1", "z2"]}}
    res = synthesize(model_from_dict(data))
    assert not res.exists and "equation 2" in res.reason


def test_flatrack_main_synth(tmp_path, capsys):
    from flatrack.apps.cli import main

    assert main(["synth", str(MODELS / "ddwmr_backward.toml"), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "feedback" in out and "u = 0" in out
    data = json.loads((tmp_path / "synthesis.json").read_text())
    assert data["exists"] is True and data["mode"] == "chart"
    bad = tmp_path / "bad.toml"
    bad.write_text("[system]\nstates = 3\n[linear]\nstates = [\"z\"]\n")
    assert main(["synth", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "system.states" in err


def test_flatrack_main_run_model_scenario(tmp_path, capsys):
    from flatrack.apps.cli import main

    code = main(["run", str(MODELS / "dynamic_ddwmr_circle.toml"), "--out", str(tmp_path), "--no-plots",
                 "--quiet"])
    assert code == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["closed_form_max_abs_diff_m"] <= 1e-7
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0]
    assert header.startswith("t,x,y,theta,u,")


def test_given_inverse_is_checked():
    import tomllib

    data = tomllib.loads((MODELS / "ddwmr_forward.toml").read_text())
    data["linear"]["inverse"] = ["px", "py", "u*cos(theta)", "u*sin(theta)"]
    res = synthesize(model_from_dict(data, "with_inverse.toml"))
    assert res.exists and res.inverse_source == "given"
    assert_same(res.feedback, paper_feedback(res.model))
    data["linear"]["inverse"] = ["px", "py", "u*sin(theta)", "u*cos(theta)"]
    with pytest.raises(ScenarioError) as info:
        synthesize(model_from_dict(data, "with_inverse.toml"))
    assert info.value.key == "linear.inverse"


def test_keywords_are_not_names():
    import tomllib

    data = tomllib.loads((MODELS / "ddwmr_forward.toml").read_text())
    data["system"]["inputs"] = ["at", "lambda"]
    with pytest.raises(ScenarioError) as info:
        model_from_dict(data, "kw.toml")
    assert info.value.key == "system.inputs[1]"


def test_cli_symbolic_parameters(tmp_path):
    from flatrack.apps.cli import main

    assert main(["synth", str(MODELS / "dynamic_ddwmr.toml"), "--symbolic", "--quiet", "--out",
                 str(tmp_path)]) == 0
    data = json.loads((tmp_path / "synthesis.json").read_text())
    assert data["symbolic_params"] == ["J", "d", "m", "r"]
    names = {n: sp.Symbol(n, real=True) for n in ("jx", "jy", "theta", "v", "omega")}
    names.update({n: sp.Symbol(n, positive=True) for n in ("J", "d", "m", "r")})
    from flatrack.io.expressions import parse_expression

    rate = parse_expression(data["feedback_measured"][0], names)
    th, v, om = names["theta"], names["v"], names["omega"]
    expected = names["m"] * names["r"] * (names["jx"] * sp.cos(th) + names["jy"] * sp.sin(th) + v * om**2)
    assert sp.simplify(rate - expected) == 0
    assert "const double p[4]" in (tmp_path / "controller.h").read_text()
