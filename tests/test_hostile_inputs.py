"""Hostile inputs: bounded time and memory, one line naming file and key, no traceback.

A generated regression corpus for the policies of docs/limits.md, one group per class:

- ``expressions`` (class 2): values or derivatives that explode — towers of constant powers,
  towers ``t**t**...``, nested functions of depth 9..40, wide products;
- ``numbers`` (class 3): values that are not real and finite — every refused constant, big
  literals of 301..1990 digits, references that overflow on the time span, extreme but finite
  numbers in scenario and model files;
- ``files`` (class 6): inputs that are not regular files (``/dev/zero``, ``/dev/null``, a FIFO, a
  directory), oversized files, deeply nested TOML, CSV with a repeated column, huge expressions;
- ``synthesis`` (class 7): models polynomial in the input of degree 3..5 and transcendental ones.

Every member runs through the command line (``flatrack.apps.cli.main``) in a child process with
a memory limit (RLIMIT_AS, 2 GiB) and a per-case time limit (20 s, SIGALRM), all members of a
class in one child so that imports are paid once; a sample also runs as separate
``python -m flatrack.apps.cli`` processes. The Python API is checked directly, and Hypothesis
drives extreme finite floats through the number validator and the expression parser.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flatrack
from flatrack.core import trajectories as tr
from flatrack.io import references as refs
from flatrack.errors import ExpressionError, FlatrackError, ScenarioError
from flatrack.core import symbolic
from flatrack.io import expressions, files, tables
from flatrack.io.expressions import parse_expression
from flatrack.io.scenario import load_scenario
from flatrack.io.tables import Section, read_toml

SRC = Path(flatrack.__file__).resolve().parents[1]
TIME_LIMIT_S = 20
MEMORY_LIMIT = 2 << 30  # bytes
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")

ROBOT = '[robot]\ninitial = { x = 0.1, y = 0.1, theta = 0.5, u = 0.5 }\npreset = "paper_cases"\n'
CONTROLLER = '[controller]\na = 1.2\n'


def scenario(trajectory: str, robot: str = ROBOT, controller: str = CONTROLLER,
             simulation: str = "duration = 10.0") -> str:
    return f"[trajectory]\n{trajectory}\n{robot}{controller}[simulation]\n{simulation}\n"


def expression_scenario(x: str, y: str = "t", simulation: str = "duration = 10.0") -> str:
    return scenario(f'kind = "expression"\nx = {json.dumps(x)}\ny = {json.dumps(y)}', simulation=simulation)


def model(dynamics: str, **extra) -> str:
    params = f"params = {{ {extra['params']} }}\n" if "params" in extra else ""
    return ('[system]\nstates = ["y1", "y2"]\ninputs = ["w"]\n'
            f'dynamics = ["y2", {json.dumps(dynamics)}]\n{params}'
            '[linear]\nstates = ["z1", "z2"]\ninputs = ["v"]\nchart = ["z1", "z2"]\n')


@dataclass
class Case:
    """One hostile input: files to write, the command line, and what must come back."""

    id: str
    cls: str
    argv: list
    files: dict = field(default_factory=dict)   # name -> text, or ("fifo",), ("sparse", size), ("dir",)
    rc: int = 2
    stderr_has: tuple = ()                        # substrings of the single stderr line
    stdout_has: tuple = ()


def _run(name: str) -> list:
    return ["run", "{d}/" + name, "--out", "{d}/out_" + name.replace("/", "_"), "--no-plots", "-q"]


def _synth(name: str) -> list:
    return ["synth", "{d}/" + name, "--quiet"]


def _expression_case(cls: str, cid: str, x: str, *words, simulation="duration = 10.0") -> Case:
    name = f"{cls}_{cid}.toml"
    return Case(cid, cls, _run(name), {name: expression_scenario(x, simulation=simulation)},
                stderr_has=(name, "trajectory.x") + words)


def build_corpus() -> list[Case]:
    cases: list[Case] = []

    # ---- class 2: expressions whose value or derivative explodes
    for base in ("9", "99", "2.5"):
        for height in range(2, 6):
            text = base
            for _ in range(height):
                text = f"({text})**64"
            cases.append(_expression_case("expressions", f"power_tower_{base}_{height}", f"{text} + t",
                                          "exceeds 1e+300"))
    for height in (10, 15, 22, 29):
        cases.append(_expression_case("expressions", f"t_tower_{height}", "**".join(["t"] * height), "nests"))
    funcs = ("sin", "cos", "exp", "tanh", "atan")
    for depth in (9, 10, 20, 29, 40):
        text = "t"
        for i in range(depth):
            text = f"{funcs[i % len(funcs)]}({text})"
        cases.append(_expression_case("expressions", f"nested_{depth}", text, "nests"))
    for width in (20, 30):
        text = "*".join(f"sin({i}*t + 1)" for i in range(1, width + 1))
        cases.append(_expression_case("expressions", f"product_{width}", text, "too complex"))

    # ---- class 3: values that are not real and finite
    refused_constants = ["sqrt(-1)", "log(-1)", "asin(2)", "acos(-3)", "(-8)**(1/3)", "log(0)", "1/0",
                         "0**-1", "atan2(0, 0)", "exp(800)", "1e-320", "tan(pi/2)", "1e309", "(-1)**0.5",
                         "sqrt(-2)*0 + 1"]
    for i, const in enumerate(refused_constants):
        cases.append(_expression_case("numbers", f"constant_{i}", f"t + {const}"))
    for i, text in enumerate(["t**sqrt(-1)", "t/0", "1/0 + t", "t/(t - t)", "log(t - t)", "t*(1/(2 - 2))"]):
        cases.append(_expression_case("numbers", f"issue_{i}", text))
    for digits in (301, 401, 1000, 1990):
        cases.append(_expression_case("numbers", f"literal_{digits}", "t + " + "7" * digits, "digits"))
    not_finite, too_large = "reference is not finite", "reference exceeds 1e+09"
    for i, (text, sim, words) in enumerate([("exp(t)", "duration = 1000.0", too_large),
                                            ("sqrt(t - 5)", "duration = 10.0", not_finite),
                                            ("log(t - 3)", "duration = 10.0", not_finite),
                                            ("1/(t - 5)", "duration = 10.0", not_finite),
                                            ("1e300*t", "duration = 10.0", too_large),
                                            ("1e8*t**2", "duration = 10.0", too_large),
                                            ("exp(t)", "duration = 30.0", too_large)]):
        cases.append(_expression_case("numbers", f"reference_{i}", text, words, simulation=sim))
    coeffs = ", ".join(["0.0", "1.0"] + ["0"] * 298 + ["1e9"])
    cases.append(Case("polynomial_overflow", "numbers", _run("numbers_poly.toml"),
                      {"numbers_poly.toml": scenario(f'kind = "polynomial"\nx = [{coeffs}]\ny = [0.0, 1.0]')},
                      stderr_has=("numbers_poly.toml", "trajectory.x", "reference exceeds 1e+09")))
    circle = 'kind = "circle"\nradius = 1.0\nspeed = 1.0'
    extreme = [
        ("initial_x", scenario(circle, robot="[robot]\ninitial = { x = 1e308, y = 0.0, theta = 0.5, u = 0.5 }\npreset = \"paper_cases\"\n"),
         "robot.initial.x"),
        ("gains", scenario(circle, controller="[controller]\nkp = 1e308\nkd = 1e308\n"), "controller.kp"),
        ("period", scenario('kind = "figure_eight"\nperiod = 1e-300'), "trajectory.period"),
        ("wheel_radius", scenario(circle, robot=ROBOT + "wheel_radius = 5e-324\n"), "robot.wheel_radius"),
        ("radius", scenario('kind = "circle"\nradius = 1e10\nspeed = 1.0'), "trajectory.radius"),
        ("duration", scenario(circle, simulation="duration = 1e-12"), "simulation.duration"),
        ("eps", scenario(circle, controller="[controller]\na = 1.2\neps = 1e-15\n"), "controller.eps"),
        ("v_max", scenario(circle, robot=ROBOT + "v_max = 1e300\n"), "robot.v_max"),
        ("a", scenario(circle, controller="[controller]\na = 1e200\n"), "controller.a"),
        ("poles", scenario(circle, controller="[controller]\npoles = [-1e308, -2.0]\n"), "controller.poles[0]"),
        ("waypoint", scenario('kind = "waypoints"\npoints = [[0.0, 0.0], [1e300, 1.0]]\nspeed = 1.0'),
         "trajectory.points[1]"),
        ("big_integer", scenario('kind = "circle"\nradius = 1.0\nspeed = ' + "9" * 400), "trajectory.speed"),
        ("speed", scenario('kind = "sinusoid"\nspeed = -1e12'), "trajectory.speed"),
    ]
    for cid, text, key in extreme:
        name = f"numbers_{cid}.toml"
        cases.append(Case(cid, "numbers", _run(name), {name: text}, stderr_has=(name, key)))
    cases.append(Case("model_imaginary", "numbers", _synth("numbers_model_i.toml"),
                      {"numbers_model_i.toml": model("w + sqrt(-1)")},
                      stderr_has=("numbers_model_i.toml", "system.dynamics[1]", "real")))
    cases.append(Case("model_param", "numbers", _synth("numbers_model_p.toml"),
                      {"numbers_model_p.toml": model("m*w", params="m = 1e300")},
                      stderr_has=("numbers_model_p.toml", "system.params.m")))

    # ---- class 6: inputs that are not regular files, or too large, or too deep
    for special in ("/dev/zero", "/dev/null"):
        tag = "dev_" + special.rsplit("/", 1)[-1]
        cases.append(Case(f"scenario_{tag}", "files", ["run", special, "--out", "{d}/out_" + tag, "-q"],
                          stderr_has=(special, "not a regular file")))
        cases.append(Case(f"csv_{tag}", "files", _run(f"files_csv_{tag}.toml"),
                          {f"files_csv_{tag}.toml": scenario(f'kind = "csv"\nfile = "{special}"')},
                          stderr_has=(f"files_csv_{tag}.toml", "trajectory.file", special, "not a regular file")))
        cases.append(Case(f"synth_{tag}", "files", ["synth", special], stderr_has=(special, "not a regular file")))
    cases.append(Case("sweep_dev_zero", "files", ["sweep", "/dev/zero", "--out", "{d}/out_sweep", "-q"],
                      stderr_has=("/dev/zero", "not a regular file")))
    cases.append(Case("scenario_fifo", "files", _run("files_fifo.toml"), {"files_fifo.toml": ("fifo",)},
                      stderr_has=("files_fifo.toml", "FIFO")))
    cases.append(Case("csv_fifo", "files", _run("files_csv_fifo.toml"),
                      {"files_csv_fifo.toml": scenario('kind = "csv"\nfile = "ref_fifo.csv"'),
                       "ref_fifo.csv": ("fifo",)},
                      stderr_has=("files_csv_fifo.toml", "trajectory.file", "FIFO")))
    cases.append(Case("synth_fifo", "files", _synth("files_model_fifo.toml"), {"files_model_fifo.toml": ("fifo",)},
                      stderr_has=("files_model_fifo.toml", "FIFO")))
    cases.append(Case("scenario_directory", "files", _run("files_dir.toml"), {"files_dir.toml": ("dir",)},
                      stderr_has=("files_dir.toml", "directory")))
    cases.append(Case("csv_directory", "files", _run("files_csv_dir.toml"),
                      {"files_csv_dir.toml": scenario('kind = "csv"\nfile = "ref_dir.csv"'), "ref_dir.csv": ("dir",)},
                      stderr_has=("files_csv_dir.toml", "trajectory.file", "directory")))
    cases.append(Case("scenario_too_large", "files", _run("files_big.toml"),
                      {"files_big.toml": ("sparse", files.TOML_MAX_BYTES + 1)},
                      stderr_has=("files_big.toml", "larger than 4 MiB")))
    cases.append(Case("csv_too_large", "files", _run("files_csv_big.toml"),
                      {"files_csv_big.toml": scenario('kind = "csv"\nfile = "ref_big.csv"'),
                       "ref_big.csv": ("sparse", files.CSV_MAX_BYTES + 1)},
                      stderr_has=("files_csv_big.toml", "trajectory.file", "larger than 64 MiB")))
    for depth in (33, 1000, 100_000):
        name = f"files_deep_list_{depth}.toml"
        cases.append(Case(f"deep_list_{depth}", "files", _run(name),
                          {name: "name = " + "[" * depth + "]" * depth + "\n"}, stderr_has=(name, "nested")))
    for depth in (40, 10_000):
        name = f"files_deep_table_{depth}.toml"
        cases.append(Case(f"deep_table_{depth}", "files", _run(name),
                          {name: "a = " + "{b = " * depth + "1" + "}" * depth + "\n"}, stderr_has=(name, "nested")))
    for i, header in enumerate(["t,x,x,y", "t,x,y,y", "t,t,x,y", "t,x,y,t", "x,t,y,x"]):
        name = f"files_dup_{i}.toml"
        rows = "\n".join(",".join(str(k + j) for j in range(header.count(",") + 1)) for k in range(4))
        cases.append(Case(f"csv_duplicate_{i}", "files", _run(name),
                          {name: scenario(f'kind = "csv"\nfile = "dup_{i}.csv"'), f"dup_{i}.csv": header + "\n" + rows + "\n"},
                          stderr_has=(name, "trajectory.file", f"dup_{i}.csv", "more than once")))
    for size in (2001, 100_000, 1_000_000):
        name = f"files_model_long_{size}.toml"
        cases.append(Case(f"model_expression_{size}", "files", _synth(name),
                          {name: model("w + " + "+".join(["y1"] * ((size - 4) // 3 + 1)))},
                          stderr_has=(name, "system.dynamics[1]", "longer than 2000")))
    cases.append(Case("scenario_expression_long", "files", _run("files_long.toml"),
                      {"files_long.toml": expression_scenario("+".join(["t"] * 100_000))},
                      stderr_has=("files_long.toml", "trajectory.x", "longer than 2000")))

    # ---- class 7: synthesis of systems nonlinear in the input
    solved = {"binomial_3": "w**3 + y1", "binomial_4": "w**4 + y1", "binomial_5": "w**5 + y1",
              "cubic_3roots": "w**3 - 3*w + y1", "cubic_1root": "w**3 + w + y1",
              "cubic_square": "2*w**3 + w**2 + y1"}
    unsolved = {"quartic": "w**4 + w + y1", "quartic_2": "w**4 - 2*w**3 + w + y1",
                "quintic": "w**5 + w + y1", "quintic_2": "w**5 - w**3 + y1",
                "cubic_sin": "w**3 + sin(w) + y1", "exp_cubic": "exp(w) + w**3 + y1",
                "w_exp_w_sin": "w*exp(w) + sin(w) + y1"}
    for cid, dyn in solved.items():
        name = f"synth_{cid}.toml"
        cases.append(Case(cid, "synthesis", _synth(name) + ["--out", "{d}/out_" + cid], {name: model(dyn)}, rc=0,
                          stdout_has=()))
    for cid, dyn in unsolved.items():
        name = f"synth_{cid}.toml"
        cases.append(Case(cid, "synthesis", ["synth", "{d}/" + name], {name: model(dyn)}, rc=0,
                          stdout_has=("no closed-form feedback found",)))
    cases.append(Case("scenario_with_unsolved_model", "synthesis", _run("synth_scenario.toml"),
                      {"synth_scenario.toml": scenario('kind = "circle"\nradius = 1.0\nspeed = 0.5',
                                                       robot='[robot]\nmodel = "synth_quartic.toml"\n'
                                                             'model_initial = { y1 = 0.0, y2 = 0.0 }\n')},
                      stderr_has=("synth_scenario.toml", "robot.model", "no closed-form feedback found")))
    return cases


CORPUS = build_corpus()
CLASSES = ("expressions", "numbers", "files", "synthesis")
#: One or two members per class also run as separate console processes.
SUBPROCESS_SAMPLE = ("nested_29", "issue_0", "scenario_dev_zero", "csv_fifo", "deep_list_100000", "quartic")


def materialize(directory: Path, cases) -> None:
    for case in cases:
        for name, content in case.files.items():
            path = directory / name
            if path.exists() or path.is_symlink():
                continue
            if isinstance(content, str):
                path.write_text(content, encoding="utf-8")
            elif content[0] == "fifo":
                os.mkfifo(path)
            elif content[0] == "dir":
                path.mkdir()
            elif content[0] == "sparse":
                with open(path, "wb") as fh:
                    fh.truncate(content[1])


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("hostile")
    materialize(directory, CORPUS)
    return directory


def _limits() -> None:  # preexec_fn of every child
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MPLBACKEND"] = "Agg"
    return env


def _argv(case: Case, directory: Path) -> list:
    return [a.replace("{d}", str(directory)) for a in case.argv]


#: Runs cases (JSON on stdin) through flatrack.apps.cli.main in this one process, each under a
#: SIGALRM time limit, then a valid scenario (state must not be poisoned); prints JSON results.
DRIVER = r"""
import contextlib, io, json, signal, sys, time, traceback
from flatrack.apps import cli

class CaseTimeout(BaseException):
    pass

def alarm(signum, frame):
    raise CaseTimeout()

signal.signal(signal.SIGALRM, alarm)
cases, limit = json.load(sys.stdin)
results = []
for argv in cases:
    out, err = io.StringIO(), io.StringIO()
    started = time.perf_counter()
    signal.alarm(limit)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(argv)
            except SystemExit as exc:
                rc = exc.code
        problem = None
    except CaseTimeout:
        rc, problem = None, "time limit"
    except BaseException:
        rc, problem = None, traceback.format_exc()
    finally:
        signal.alarm(0)
    results.append({"rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue(), "problem": problem,
                    "seconds": time.perf_counter() - started})
print(json.dumps(results))
"""


def _check(case: Case, rc, stdout: str, stderr: str, directory: Path) -> None:
    label = f"{case.id}: rc={rc} stderr={stderr!r} stdout={stdout[-300:]!r}"
    assert "Traceback" not in stderr and "Traceback" not in stdout, label
    assert rc == case.rc, label
    if case.rc == 2:
        lines = stderr.splitlines()
        assert len(lines) == 1, label
        line = lines[0].replace(str(directory) + "/", "")
        assert line.startswith("flatrack: error: "), label
        for word in case.stderr_has:
            assert word in line, f"{label}: missing {word!r}"
    else:
        assert stderr == "", label
        for word in case.stdout_has:
            assert word in stdout, f"{label}: missing {word!r}"


def test_corpus_has_several_generated_members_per_class():
    counts = {cls: sum(c.cls == cls for c in CORPUS) for cls in CLASSES}
    assert all(n >= 10 for n in counts.values()), counts
    assert len({c.id for c in CORPUS}) == len(CORPUS)
    assert set(SUBPROCESS_SAMPLE) <= {c.id for c in CORPUS}


@pytest.mark.parametrize("cls", CLASSES)
def test_class_through_the_command_line(cls, corpus_dir, tmp_path):
    cases = [c for c in CORPUS if c.cls == cls]
    control = tmp_path / "control.toml"
    control.write_text(expression_scenario("0.5*t", "0.2*sin(t)", "duration = 2.0"), encoding="utf-8")
    argvs = [_argv(c, corpus_dir) for c in cases]
    argvs.append(["run", str(control), "--out", str(tmp_path / "control_out"), "--no-plots", "-q"])
    proc = subprocess.run([sys.executable, "-c", DRIVER], input=json.dumps([argvs, TIME_LIMIT_S]),
                          capture_output=True, text=True, env=_env(), preexec_fn=_limits, cwd=tmp_path,
                          timeout=TIME_LIMIT_S * len(argvs) + 60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(proc.stdout)
    for case, res in zip(cases, results):
        assert res["problem"] is None, f"{case.id}: {res['problem']}"
        assert res["seconds"] < TIME_LIMIT_S, case.id
        _check(case, res["rc"], res["stdout"], res["stderr"], corpus_dir)
    last = results[-1]
    assert last["problem"] is None and last["rc"] == 0, last  # no poisoned state after the corpus


def test_sample_through_separate_console_processes(corpus_dir):
    cases = [c for c in CORPUS if c.id in SUBPROCESS_SAMPLE]
    for i in range(0, len(cases), 2):  # two at a time: the machine has few cores
        procs = [(case, subprocess.Popen([sys.executable, "-m", "flatrack.apps.cli", *_argv(case, corpus_dir)],
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                         env=_env(), preexec_fn=_limits, cwd=corpus_dir))
                 for case in cases[i:i + 2]]
        for case, proc in procs:
            try:
                out, err = proc.communicate(timeout=TIME_LIMIT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                pytest.fail(f"{case.id}: more than {TIME_LIMIT_S} s")
            _check(case, proc.returncode, out, err, corpus_dir)


# ----------------------------------------------------------------------------- API: expressions


def _timed(fn, *args, limit=TIME_LIMIT_S):
    started = time.perf_counter()
    try:
        return fn(*args)
    finally:
        assert time.perf_counter() - started < limit


@pytest.mark.parametrize("case", [c for c in CORPUS if c.cls in ("expressions", "numbers")
                                  and c.id.startswith(("power", "t_tower", "nested", "product", "constant",
                                                       "issue", "literal"))], ids=lambda c: c.id)
def test_expression_members_through_the_api(case):
    text = json.loads(next(iter(case.files.values())).split("x = ", 1)[1].split("\n", 1)[0])
    with pytest.raises(ExpressionError):
        _timed(refs.parse_component, text)


@pytest.mark.parametrize("depth", [1, 4, 8])
def test_bounded_nesting_is_accepted(depth):
    text = "t"
    for i in range(depth):
        text = f"{('sin', 'cos', 'tanh')[i % 3]}({text})"
    traj = _timed(tr.SymbolicTrajectory, refs.parse_component(text), refs.parse_component("t"), limit=10)
    assert np.all(np.isfinite(traj.derivatives(np.linspace(0, 5, 11), 3)))


def test_constant_towers_are_checked_before_they_are_computed():
    ok = parse_expression("9**64", [])
    assert ok == sp.Integer(9) ** 64
    for height in range(2, 30):
        text = "9"
        for _ in range(height):
            text = f"({text})**64"
        with pytest.raises(ExpressionError, match="exceeds 1e\\+300"):
            _timed(parse_expression, text, ["t"], limit=1)


def test_every_refused_constant_kind_is_refused_alone():
    for const in ["sqrt(-1)", "log(-1)", "asin(2)", "log(0)", "1/0", "0**-1", "atan2(0, 0)", "exp(710)",
                  "tan(pi/2)", "(-8)**(1/3)", "1" * 301]:
        with pytest.raises(ExpressionError):
            parse_expression(const, [])
    for const in ["1e300", "1e-300", "1" * 300, "exp(690)", "-(2**64)**4", "atan2(0, 1)", "log(1)"]:
        value = parse_expression(const, [])
        assert value.is_real and math.isfinite(float(value))


def test_derivative_bound_is_checked_before_differentiating():
    wide = parse_expression("*".join(f"sin({i}*t + 1)" for i in range(1, 31)), ["t"])
    t = next(iter(wide.free_symbols))
    assert symbolic.derivative_size_bound(wide, t) > 0
    with pytest.raises(ExpressionError, match="too complex"):
        _timed(symbolic.derivatives, wide, t, 3, limit=5)
    # a failure leaves nothing behind: a small expression still works
    small = parse_expression("sin(t)", {"t": t})
    assert symbolic.derivatives(small, t, 3)[3] == -sp.cos(t)


# ----------------------------------------------------------------------------- API: numbers


def _section(**data) -> Section:
    return Section("f.toml", "tbl", data)


@pytest.mark.parametrize("value, kwargs, words", [
    (1e308, {}, "at most 1e\\+09"),
    (-1e308, {}, "at most 1e\\+09"),
    (5e-324, {"positive": True}, "at least 1e-09"),
    (1e-300, {"positive": True}, "at least 1e-09"),
    (1e300, {"positive": True, "allow_inf": True}, "inf means no limit"),
    (10 ** 400, {}, "401 digits"),
    (float("nan"), {}, "finite"),
])
def test_number_policy_refuses_extreme_values(value, kwargs, words):
    with pytest.raises(ScenarioError, match=words) as info:
        _section(v=value).number("v", **kwargs)
    assert "f.toml: tbl.v:" in str(info.value)


def test_number_policy_keeps_explicit_ranges_and_exact_integers():
    assert _section(v=2 ** 63 - 1).number("v", lo=0, hi=2 ** 63 - 1, integer=True) == 2 ** 63 - 1
    assert _section(v=1e-12).number("v", lo=1e-14, hi=1e-2) == 1e-12
    assert _section(v=math.inf).number("v", positive=True, allow_inf=True) == math.inf
    assert _section(v=1e12).number("v", max_abs=None) == 1e12
    with pytest.raises(ScenarioError, match="trajectory.x\\[1\\]"):
        Section("f", "trajectory", {"x": [0.0, 1e10]}).numbers("x")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(value=st.floats(allow_nan=False, allow_infinity=False) | st.integers(-10 ** 400, 10 ** 400),
       positive=st.booleans())
def test_number_validator_on_extreme_finite_values(value, positive):
    try:
        got = _section(v=value).number("v", positive=positive)
    except ScenarioError as exc:
        assert str(exc).startswith("f.toml: tbl.v: ") and "\n" not in str(exc)
        return
    assert abs(got) <= tables.MAX_MAGNITUDE
    if positive:
        assert got >= tables.MIN_POSITIVE


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a=st.floats(allow_nan=False, allow_infinity=False), b=st.floats(allow_nan=False, allow_infinity=False),
       op=st.sampled_from(["+", "-", "*", "/", "**"]), big=st.integers(-10 ** 350, 10 ** 350))
def test_expression_parser_on_extreme_finite_values(a, b, op, big):
    for text in (f"{a!r}*t {op} {b!r}", f"({a!r}) {op} ({b!r})", f"t + {big}", f"sin({a!r}*t) {op} {big}"):
        started = time.perf_counter()
        try:
            expr = parse_expression(text, ["t"])
        except ExpressionError as exc:
            assert "\n" not in str(exc)
        else:
            assert not expr.has(sp.I, sp.zoo, sp.nan, sp.oo, -sp.oo)
            for number in expr.atoms(sp.Float):
                assert abs(float(number)) <= expressions.MAX_CONSTANT
        assert time.perf_counter() - started < 2


@settings(max_examples=60, deadline=None)
@given(base=st.integers(2, 10 ** 6), exps=st.lists(st.integers(-64, 64), min_size=1, max_size=12))
def test_powers_of_constants_finish_quickly(base, exps):
    text = str(base)
    for e in exps:
        text = f"({text})**({e})"
    started = time.perf_counter()
    try:
        value = parse_expression(text, [])
    except ExpressionError:
        pass
    else:
        assert abs(float(value)) <= expressions.MAX_CONSTANT
    assert time.perf_counter() - started < 1


def test_reference_is_checked_on_the_time_span():
    from flatrack.io.scenario import scenario_from_dict

    base = {"robot": {"initial": {"x": 0.0, "y": 0.0, "theta": 0.0, "u": 0.5}, "preset": "paper_cases"},
            "controller": {"a": 1.2}}
    for x, duration, what in [("exp(t)", 1000.0, "exceeds 1e\\+09 in magnitude at t = 21 s"),
                              ("sqrt(t - 5)", 10.0, "is not finite at t = 0 s"),
                              ("1/(t - 5)", 10.0, "is not finite at t = 5 s")]:
        data = dict(base, trajectory={"kind": "expression", "x": x, "y": "t"}, simulation={"duration": duration})
        with pytest.raises(ScenarioError, match=f"trajectory.x: reference {what}"):
            scenario_from_dict(data)
    good = dict(base, trajectory={"kind": "expression", "x": "exp(t)", "y": "t"}, simulation={"duration": 20.0})
    assert scenario_from_dict(good).simulation.duration == 20.0


# ----------------------------------------------------------------------------- API: files


def test_reader_refuses_what_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for path, words in [("/dev/zero", "character device"), ("/dev/null", "character device"),
                        (fifo, "FIFO"), (tmp_path, "directory"), (tmp_path / "missing", "file not found")]:
        with pytest.raises(ScenarioError, match=words):
            _timed(files.read_text, path, 1000, limit=2)


def test_reader_caps_the_size_before_reading(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text("a = 1\n" + "# " + "x" * 100 + "\n")
    assert files.read_text(path, 1000).startswith("a = 1")
    with pytest.raises(ScenarioError, match="larger than"):
        files.read_text(path, 50)


@pytest.mark.parametrize("depth", [33, 500, 100_000])
def test_deep_toml_is_refused_before_parsing(tmp_path, depth):
    for text in ("a = " + "[" * depth + "]" * depth, "a = " + "{b = " * depth + "1" + "}" * depth):
        path = tmp_path / "deep.toml"
        path.write_text(text + "\n")
        with pytest.raises(ScenarioError, match="nested"):
            _timed(read_toml, path, limit=5)


def test_toml_depth_ignores_strings_and_comments(tmp_path):
    text = ('name = "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["\n# ' + "[" * 100 + "\n"
            "d = '''\n" + "{" * 100 + "\n'''\n[t]\nx = [[1, 2], [3, 4]]\n")
    assert tables.toml_depth(text) == 2
    path = tmp_path / "ok.toml"
    path.write_text(text)
    assert read_toml(path)["t"]["x"] == [[1, 2], [3, 4]]


@pytest.mark.parametrize("header", ["t,x,x,y", "t,x,y,y", "t,t,x,y", "y,t,x,y"])
def test_csv_with_a_repeated_column_is_refused(tmp_path, header):
    path = tmp_path / "dup.csv"
    width = header.count(",") + 1
    path.write_text(header + "\n" + "\n".join(",".join([str(k)] * width) for k in range(3)) + "\n")
    with pytest.raises(FlatrackError, match="appears more than once"):
        refs.from_csv(path)


def test_csv_row_cap(tmp_path, monkeypatch):
    path = tmp_path / "rows.csv"
    path.write_text("t,x,y\n" + "".join(f"{k},{k},{k}\n" for k in range(20)))
    assert refs.from_csv(path).t_span == (0.0, 19.0)
    monkeypatch.setattr(refs, "CSV_MAX_ROWS", 10)
    with pytest.raises(FlatrackError, match="more than 10 rows"):
        refs.from_csv(path)


def test_model_expression_length_is_checked_before_parsing(tmp_path):
    from flatrack.synthesis import model_from_dict

    data = {"system": {"states": ["y1", "y2"], "inputs": ["w"], "dynamics": ["y2", "w+" + "(" * 500_000]},
            "linear": {"states": ["z1", "z2"], "inputs": ["v"], "chart": ["z1", "z2"]}}
    with pytest.raises(ScenarioError, match="system.dynamics\\[1\\]: expression longer than 2000"):
        _timed(model_from_dict, data, limit=2)


# ----------------------------------------------------------------------------- API: synthesis


def _synth(dyn: str):
    from flatrack.synthesis import model_from_dict, synthesize

    data = {"name": "m", "system": {"states": ["y1", "y2"], "inputs": ["w"], "dynamics": ["y2", dyn]},
            "linear": {"states": ["z1", "z2"], "inputs": ["v"], "chart": ["z1", "z2"]}}
    return _timed(synthesize, model_from_dict(data))


@pytest.mark.parametrize("degree", [3, 4, 5])
def test_polynomials_in_w_never_claim_that_no_transformation_exists(degree):
    for dyn in (f"w**{degree} - 2*w**2 + y1",):  # the corpus above has the other forms
        res = _synth(dyn)
        assert res.exists or (res.unsolved and res.reason.startswith("no closed-form feedback found")), (dyn, res.reason)
        if degree % 2 and not res.exists:
            assert "real root" in res.reason


@pytest.mark.parametrize("dyn", ["w*exp(w) + cos(w) + y1"])
def test_transcendental_inputs_are_unsolved_not_a_traceback(dyn):
    res = _synth(dyn)
    assert not res.exists and res.unsolved and "no closed-form feedback found" in res.reason
    assert "v - " in res.reason  # names the equation


def test_solver_time_budget(monkeypatch):
    from flatrack.synthesis import engine

    w, a = sp.symbols("w a", real=True)
    started = time.perf_counter()
    status, value = engine.call_with_budget(engine._solve_dict, [w ** 4 + w + a], [w], budget=1.0)
    assert status == "timeout" and time.perf_counter() - started < 5
    assert engine.call_with_budget(engine._solve_dict, [w - a], [w], budget=10.0) == ("ok", [{w: a}])
    monkeypatch.setattr(engine, "SOLVE_TIME_BUDGET_S", 1.0)
    from flatrack.synthesis import model_from_dict, synthesize

    data = {"system": {"states": ["y1", "y2", "y3", "y4"], "inputs": ["w1", "w2"],
                       "dynamics": ["y3", "y4", "w1**4 + w1 + y1", "w2"]},
            "linear": {"states": ["z1", "z2", "z3", "z4"], "inputs": ["v1", "v2"], "chart": ["z1", "z2", "z3", "z4"]}}
    res = _timed(synthesize, model_from_dict(data), limit=10)
    assert res.unsolved and "time budget of 1 s" in res.reason


CUBICS = {"w**3 + y1": lambda w, y1: w ** 3 + y1, "w**3 - 3*w + y1": lambda w, y1: w ** 3 - 3 * w + y1,
          "w**3 + w + y1": lambda w, y1: w ** 3 + w + y1, "2*w**3 + w**2 + y1": lambda w, y1: 2 * w ** 3 + w ** 2 + y1,
          "w**5 + y1": lambda w, y1: w ** 5 + y1}


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_generated_code_for_odd_polynomials_is_real_where_a_real_root_exists(tmp_path):
    cffi = pytest.importorskip("cffi")
    from flatrack.synthesis import generate
    from flatrack.synthesis.codegen import c_declarations

    rng = np.random.default_rng(7)
    y1 = rng.uniform(-4, 4, 400)
    v = rng.uniform(-4, 4, 400)
    v[:4], y1[:4] = [0.0, 2.0, -2.0, 1e-9], [0.0, 0.0, 0.0, 0.0]  # at and near the branch switch
    for i, (dyn, g) in enumerate(CUBICS.items()):
        res = _synth(dyn)
        assert res.exists, (dyn, res.reason)
        code = generate(res, "m.toml")
        out = tmp_path / f"m{i}"
        code.write(out)
        lib = out / "libm.so"
        subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared", "-fPIC",
                        "-o", str(lib), str(out / "controller.c"), "-lm"], check=True, capture_output=True)
        ffi = cffi.FFI()
        ffi.cdef(c_declarations(code))
        so = ffi.dlopen(str(lib))
        yb, vb, wb = ffi.new("double[2]"), ffi.new("double[1]"), ffi.new("double[1]")
        values = []
        for a, b in zip(y1, v):
            yb[0], yb[1], vb[0] = a, 0.0, b
            getattr(so, code.feedback_symbol)(yb, vb, wb)
            values.append(wb[0])
        values = np.array(values)
        # odd degree: a real root exists for every (y1, v), so the feedback must be real and solve it
        assert np.all(np.isfinite(values)), dyn
        assert np.max(np.abs(g(values, y1) - v)) < 1e-9 * max(1.0, np.max(np.abs(v))), dyn
