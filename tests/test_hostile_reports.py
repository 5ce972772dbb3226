"""Hostile input on the report and analysis paths: no traceback, no wrong number reported as success,
errors that name the cause.

A generated corpus per class, each command-line member in a child process (``flatrack ...``) under a
timeout and a memory limit (``test_hostile_cli.run_children``, started together so that their imports
overlap):

- a comparison (or a sweep) of which every run raised: one line, exit 1, the report written (also
  ``--pareto``);
- a user's controller whose command is NaN or infinite: that controller's ``non-finite`` failure;
- ``$`` in a controller label, a scenario or comparison name: every figure is written, and an audit
  of the source that every non-literal text given to matplotlib goes through ``plain_text``;
- malformed ``--scheduler`` addresses: one line, exit 2, before any work;
- an MJCF actuator ``gear`` out of its declared range; a model that diverges or falls through the
  floor while settling: one line naming the likely setting, MuJoCo's warnings not printed;
- ``analyze --bandwidth/--order/--delta`` through the checks of the scenario file's keys; ``tune``
  families whose fastest pole is beyond the tuner's range;
- ``flatrack analyze`` against an independent computation at 60 digits (mpmath) over the documented
  parameter ranges: frequency responses, transfer-function degrees, Criterion 1, H2 norms.
"""

from __future__ import annotations

import ast
import json
import math
import random
from pathlib import Path

import numpy as np
import pytest

from flatrack.apps.cli_common import check_scheduler
from flatrack.core.parameters import param
from flatrack.errors import FlatrackError
from test_hostile_cli import run_children, scenario_text, write

ROOT = Path(__file__).resolve().parents[1]
CASE6 = ROOT / "src" / "flatrack" / "scenarios" / "paper" / "case6_circle_A.toml"


def one_line(proc, status: int, *words: str) -> str:
    """The single stderr line of a finished child, checked: exit ``status``, no traceback, ``words`` in it."""
    assert proc.returncode == status, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr[-3000:]
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr[-3000:]
    assert lines[0].startswith("flatrack"), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def compare_file(tmp_path: Path, name: str, controllers: str, seeds: int = 1, scenarios=(CASE6,)) -> Path:
    listed = ", ".join(json.dumps(str(s)) for s in scenarios)
    text = f"name = {json.dumps(name)}\nscenarios = [{listed}]\nseeds = {seeds}\ncontrollers = [{controllers}]\n"
    slug = "".join(c if c.isalnum() else "_" for c in name + controllers)[:80]
    return write(tmp_path, text, f"compare_{slug}.toml")


# ----------------------------------------------------------------------------- every run raised

#: Controllers whose every run raises (the LQR's Riccati iteration does not converge with input tolerances of 1e-150: the
#: gains' scale overflows; a table step of 1e300 m/s is now refused when the file is read).
#: The Pareto member (17 runs of two figures' axes without a point) starts a local cluster.
RAISING = [('{ name = "ltv_lqr", r_tolerances = [1e-150, 1e-150] }', 1, ()),
           ('{ name = "ltv_lqr", r_tolerances = [1e-150, 1e-149], label = "$x^$" }', 1, ()),
           ('{ name = "ltv_lqr", r_tolerances = [1e-150, 1e-150] }', 1, ("--pareto", "--workers", "1")),
           ('{ name = "ltv_lqr", r_tolerances = [1e-150, 1e-150] }', 1, ("--no-plots",))]


def test_a_comparison_of_which_every_run_raised_is_one_line_and_its_report(tmp_path):
    # About 20 s on two loaded cores: four children at once, one of them with a Dask cluster.
    commands = {}
    for i, (controllers, seeds, options) in enumerate(RAISING):
        path = compare_file(tmp_path, f"all raise {i}", controllers, seeds)
        commands[i] = ["compare", path, "--out", tmp_path / f"out{i}", "-q", *options]
    for i, proc in run_children(commands, timeout=240).items():
        one_line(proc, 1, "every run of the comparison raised", "the Riccati equation did not converge")
        report = (tmp_path / f"out{i}" / "comparison.md").read_text()
        assert "Every controller failed or raised here." in report and "error: ValueError" in report, i


def test_the_report_of_runs_that_all_raised_names_them_in_python(tmp_path):
    import flatrack

    out = flatrack.compare(str(CASE6), [{"name": "ltv_lqr", "r_tolerances": [1e-150, 1e-150]}], out=tmp_path / "o",
                           processes=False)
    assert (out.table["status"] == "error").all()
    assert "| ltv_lqr |" in out.report.read_text()


# ----------------------------------------------------------------------------- a controller's NaN

def _bad_controller(field: str, value: float, after: float):
    from flatrack.control.interface import Command

    class Bad:
        name = f"bad_{field}"

        def reset(self, t0=0.0, u0=0.0, *, robots=None):
            pass

        def step(self, t, measurement, *, outer_update=True):
            cmd = {"v": 0.5, "omega": 0.0, "wheel_left": 10.0, "wheel_right": 10.0}
            if t >= after:
                cmd[field] = value
            return Command(**cmd, a_t=0.0, a_x=0.0, a_y=0.0, e_x=0.0, e_y=0.0)

        @property
        def speed_state(self):
            return 0.5

    return Bad()


@pytest.mark.parametrize("field, value, after", [("v", math.nan, 0.3), ("omega", math.inf, 0.3),
                                                 ("wheel_left", -math.inf, 0.0), ("wheel_right", math.nan, 0.9),
                                                 ("v", math.inf, 0.0)])
def test_a_controllers_non_finite_command_is_its_non_finite_failure(tmp_path, field, value, after):
    import flatrack

    scenario = flatrack.scenario_from_dict({
        "name": "short", "trajectory": {"kind": "circle", "radius": 1.0, "speed": 0.5},
        "robot": {"preset": "paper_cases", "initial": {"x": 0.0, "y": 0.0, "theta": 0.0, "u": 0.5}},
        "controller": {"a": 1.2}, "simulation": {"mode": "sampled", "rate_hz": 50.0, "duration": 1.0}})
    out = flatrack.compare(scenario, [_bad_controller(field, value, after)], out=tmp_path / "o", processes=False)
    row = out.table.iloc[0]
    assert row["status"] == "ok" and row["failure"] == "non-finite", row.to_dict()
    assert f"non-finite command at t = {after:g} s ({field} = " in row["failure_detail"]
    assert "measurement" not in row["failure_detail"]
    assert f"failed (non-finite: bad_{field}: non-finite command" in out.report.read_text()


# ----------------------------------------------------------------------------- mathtext

NAMES = ["$\\frac{a$", "$x^$", "$$", "a $ b", "$\\undefinedmacro$", "$_{$", "costs $5 and $6", "50 % $^"]

#: matplotlib methods whose ``label=`` is drawn (legends), and those whose first argument is drawn text.
_LABELLED = {"plot", "loglog", "semilogx", "semilogy", "bar", "barh", "scatter", "step", "fill_between", "errorbar",
             "axhline", "axvline", "axvspan", "hist", "stairs"}
_TEXT = {"set_title", "suptitle", "set_xlabel", "set_ylabel", "set_xticklabels", "set_yticklabels", "text",
         "annotate", "figtext"}


def _literal(node) -> bool:
    """Text that cannot hold a user's string: a constant, an f-string of formatted numbers only, or
    ``plain_text(...)``."""
    if isinstance(node, ast.Constant):
        return True
    if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "plain_text":
        return True
    if isinstance(node, ast.JoinedStr):
        return all(isinstance(v, ast.Constant) or v.format_spec is not None for v in node.values)
    if isinstance(node, ast.IfExp):
        return _literal(node.body) and _literal(node.orelse)
    if isinstance(node, (ast.List, ast.Tuple)):
        return all(_literal(e) for e in node.elts)
    if isinstance(node, ast.ListComp):
        return _literal(node.elt)
    return False


def test_every_text_given_to_matplotlib_goes_through_plain_text():
    """One helper escapes every string that reaches a figure: an audit of every drawing call in apps/."""
    found = []
    for path in sorted((ROOT / "src" / "flatrack" / "apps").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                continue
            texts = node.args[:1] if node.func.attr in _TEXT else []
            if node.func.attr in _LABELLED:
                texts += [kw.value for kw in node.keywords if kw.arg == "label"]
            found += [f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(t)}" for t in texts if not _literal(t)]
    assert not found, "text drawn without plain_text:\n" + "\n".join(found)


def test_mathtext_in_compare_and_tune_names_does_not_stop_the_figures(tmp_path):
    # One controller per comparison: one run, in the child itself (no cluster to start; the labels of
    # several controllers reach the same legend calls, which the audit above covers).
    commands = {}
    for i, name in enumerate(NAMES[:3]):
        scenario = write(tmp_path, scenario_text(name=name + " scenario"), f"s{i}.toml")
        controllers = f'{{ name = "kanayama", label = {json.dumps(name)} }}'
        commands[("compare", i)] = ["compare", compare_file(tmp_path, name, controllers, scenarios=(scenario,)),
                                    "--out", tmp_path / f"c{i}", "-q"]
        if i < 1:
            commands[("tune", i)] = ["tune", scenario, "--out", tmp_path / f"t{i}", "-q", "--no-sim"]
    for (kind, i), proc in run_children(commands, timeout=300).items():
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, (kind, i, proc.stderr[-3000:])
        out = tmp_path / f"{kind[0]}{i}"
        pngs = [p for p in out.glob("*.png") if p.stat().st_size > 0]
        assert pngs and not [p for p in out.glob("*.png") if p.stat().st_size == 0], (kind, i, list(out.iterdir()))
        if kind == "compare":
            assert {"summary.png"} <= {p.name for p in pngs}, (kind, i)
        if kind == "tune":
            assert (out / "tune.png").is_file()


# ----------------------------------------------------------------------------- scheduler addresses

BAD_SCHEDULERS = ["garbage", "tcp://127.0.0.1:", "tcp://127.0.0.1:0", "tcp://127.0.0.1:65536",
                  "tcp://127.0.0.1:99999999999", "tcp://:8786", "http://127.0.0.1:8786", "tcp://127.0.0.1:8786/x",
                  "tcp://user@127.0.0.1:8786", "tcp://a b:8786", "tcp://[::1:8786", "tcp://h:-1", "tcp://h:8786?x",
                  "", "tcp://" + "h" * 300 + ":1"]


@pytest.mark.parametrize("address", BAD_SCHEDULERS)
def test_a_malformed_scheduler_address_is_refused(address):
    with pytest.raises(FlatrackError, match=r"--scheduler must be tcp\|tls://HOST:PORT \(a port 1 to 65535\)"):
        check_scheduler(address)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "127.0.0.1:8786", "tls://sched.example.org:1",
                                     "tcp://[::1]:65535", "tcp://my-host.local:8786"])
def test_well_formed_scheduler_addresses_pass(address):
    assert check_scheduler(address) == address


def test_malformed_scheduler_addresses_are_one_line_before_work(tmp_path):
    sweep = write(tmp_path, f'[sweep]\nname = "s"\nscenario = {json.dumps(str(CASE6))}\nmode = "grid"\nseeds = 1\n'
                            '[parameters]\n"controller.a" = [1.0, 2.0]\n', "sweep.toml")
    comparison = compare_file(tmp_path, "sched", '"kanayama", "flatness"')
    commands = {}
    for i, address in enumerate(BAD_SCHEDULERS[:6]):
        commands[("sweep", i)] = ["sweep", sweep, "--out", tmp_path / f"s{i}", "--scheduler", address, "-q"]
        commands[("compare", i)] = ["compare", comparison, "--out", tmp_path / f"c{i}", "--scheduler", address, "-q"]
    for (kind, i), proc in run_children(commands, timeout=120).items():
        one_line(proc, 2, "--scheduler must be")
        assert not (tmp_path / f"{kind[0]}{i}").exists(), (kind, i)     # refused before --out is created


# ----------------------------------------------------------------------------- MuJoCo models

OWN_MODEL = (ROOT / "examples" / "scenarios" / "my_robot.xml").read_text()
OWN_SCENARIO = (ROOT / "examples" / "scenarios" / "mujoco_own_robot.toml").read_text().replace(
    "duration = 15.0", "duration = 1.0")


def _mujoco_case(tmp_path: Path, name: str, model: str) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    (folder / "my_robot.xml").write_text(model)
    return write(folder, OWN_SCENARIO, "own.toml")


def test_an_actuator_gear_out_of_its_declared_range_is_one_line(tmp_path):
    pytest.importorskip("mujoco")
    p = param("plant.model.actuator_gear")
    gears = [1e300, -1e300, 1e-300, -1e-300, 1e30, 1e-30, 0.0, 2 * p.hi, p.lo / 2]
    commands = {g: ["run", _mujoco_case(tmp_path, f"g{i}", OWN_MODEL.replace('kv="0.5"', f'kv="0.5" gear="{g!r}"', 1)),
                    "--out", tmp_path / f"o{i}", "--no-plots", "-q"] for i, g in enumerate(gears)}
    for gear, proc in run_children(commands, timeout=120).items():
        one_line(proc, 2, "plant.left_actuator: actuator 'left_motor' in my_robot.xml: gear",
                 f"must be in {p.range_text()} in magnitude")


def test_an_accepted_gear_runs(tmp_path):
    pytest.importorskip("mujoco")
    from flatrack.api import load_scenario, simulate

    for i, gear in enumerate((param("plant.model.actuator_gear").lo, 3.0)):
        model = OWN_MODEL.replace('kv="0.5"', f'kv="0.5" gear="{gear!r}"')
        result = simulate(load_scenario(_mujoco_case(tmp_path, f"ok{i}", model)))
        assert np.all(np.isfinite(result.x)), gear


#: Models that diverge or fall through the floor while settling, and the words naming the likely setting.
EXPLODING = [('gravity="0 0 -1e30"', "non-finite (unstable) while settling", "the gravity of 1e+30 m/s^2"),
             ('gravity="0 0 1e30"', "non-finite (unstable) while settling", "the gravity of 1e+30 m/s^2"),
             ('timestep="10"', "not above the floor (z = 0) after settling", "the timestep 10 s"),
             ('timestep="1"', "not above the floor (z = 0) after settling", "the timestep 1 s"),
             ('timestep="10" gravity="0 0 -1e30"', "non-finite (unstable) while settling", "the timestep 10 s"),
             ('timestep="0.5" gravity="0 0 -1e6"', "settling", "the timestep 0.5 s")]


def test_a_model_that_explodes_while_settling_names_the_likely_setting(tmp_path):
    pytest.importorskip("mujoco")
    commands = {}
    for i, (option, _, _) in enumerate(EXPLODING):
        model = OWN_MODEL.replace('<option timestep="0.001"', f"<option {option}", 1)
        commands[i] = ["run", _mujoco_case(tmp_path, f"m{i}", model), "--out", tmp_path / f"o{i}", "--no-plots", "-q"]
    for i, proc in run_children(commands, timeout=120).items():
        _, what, cause = EXPLODING[i]
        line = one_line(proc, 2, what, f"likely cause: ", cause)
        assert "WARNING" not in proc.stdout and proc.stdout == "", proc.stdout[:500]
        assert "plant.timestep" in line if "timestep" in cause else "plant.model" in line, line
    assert not list(tmp_path.rglob("MUJOCO_LOG.TXT"))


def test_a_run_that_diverges_names_the_integrator_and_prints_no_warnings(tmp_path):
    pytest.importorskip("mujoco")
    from test_mujoco_scenarios import OWN, _write

    path = _write(tmp_path, OWN, duration=1.0, option='timestep="0.002" integrator="Euler"')
    # The same model in a sweep: every run raises, the summary lists them, one line and exit 1.
    sweep = write(tmp_path, f'[sweep]\nname = "$x^$"\nscenario = {json.dumps(str(path))}\nmode = "grid"\n'
                            'seeds = 1\n[parameters]\n"controller.a" = [1.0, 1.5]\n', "sweep.toml")
    procs = run_children({"run": ["run", path, "--out", tmp_path / "o", "--no-plots", "-q"],
                          "sweep": ["sweep", sweep, "--out", tmp_path / "s", "-q", "--workers", "1"]}, timeout=180)
    one_line(procs["run"], 2, "simulation: plant.model: the simulation of robot.xml went non-finite (unstable) "
                              "during the run",
             'likely cause: the integrator: wheel-speed servos need <option integrator="implicitfast"/>')
    one_line(procs["sweep"], 1, "every run of the sweep raised (the first: FlatrackError: plant.model: the simulation")
    assert procs["run"].stdout == "" and procs["sweep"].stdout == ""
    assert (tmp_path / "s" / "summary.md").read_text().count("went non-finite (unstable)") == 2


# ----------------------------------------------------------------------------- options as file keys

@pytest.mark.parametrize("value", ["1e300", "2e4", "1e-300", "nan", "inf", "-1", "0"])
def test_analyze_bandwidth_goes_through_the_files_checks(tmp_path, capsys, value):
    from flatrack.api import scenario_from_dict
    from flatrack.apps import cli
    from flatrack.errors import ScenarioError

    status = cli.main(["analyze", str(CASE6), "--out", str(tmp_path / "o"), "--no-plots", "-q",
                       "--bandwidth", value])
    err = capsys.readouterr().err
    assert status == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("flatrack: error: --bandwidth: controller.observer.bandwidth: must be"), err
    data = {"trajectory": {"kind": "circle", "radius": 1.0, "speed": 1.0},
            "robot": {"preset": "paper_cases", "initial": {"x": 0.0, "y": 0.0, "theta": 0.0, "u": 0.5}},
            "controller": {"a": 1.2, "observer": {"bandwidth": float(value)}},
            "simulation": {"mode": "sampled", "duration": 1.0}}
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data)
    # The same words as the file's own check of the same number.
    assert str(info.value).split("controller.observer.bandwidth: ")[1] == err.split("bandwidth: ")[-1].strip()


def test_analyze_and_tune_options_in_child_processes(tmp_path):
    scale = param("disturbances.wheel_radius_scale")
    commands = {("analyze", "--bandwidth", "1e300"): ("--bandwidth: controller.observer.bandwidth: must be <= 10000",),
                ("analyze", "--delta", "nan"): ("--delta: the relative wheel-radius error",),
                ("analyze", "--delta", repr(scale.hi)): (f"must be in [{scale.lo - 1:g}, {scale.hi - 1:g}]",),
                ("analyze", "--delta", "-0.6"): ("--delta",),
                ("tune", "--family", "pid", "--ratio", "1e300"): ("the fastest pole of family pid",),
                ("tune", "--family", "pair", "--ratio", "1e300"): ("the fastest pole of family pair",),
                ("tune", "--family", "pid", "--ratio", "1e5"): ("must be at most 1e+06 1/s",)}
    procs = run_children({k: [k[0], CASE6, *k[1:], "--no-plots", "-q", "--out", tmp_path / f"o{i}"]
                          + (["--no-sim"] if k[0] == "tune" else []) for i, k in enumerate(commands)}, timeout=120)
    for key, proc in procs.items():
        one_line(proc, 2, *commands[key])


# ----------------------------------------------------------------------------- analyze against 60 digits

def _mp_figures(loop, freqs):
    """An independent computation at 60 digits: ``C (sI - A)^-1 B`` by LU in mpmath on the loop's
    matrices, the eigenvalues of A, and the H2 norm of E/N from the Lyapunov equation (Kronecker form)."""
    import mpmath

    from flatrack.control.analysis import _matrices

    a_mat, b_mat, c_mat = _matrices(loop)
    n = a_mat.shape[0]
    with mpmath.workdps(60):
        a = mpmath.matrix(a_mat.tolist())
        b = mpmath.matrix(b_mat.tolist())
        c = mpmath.matrix(c_mat.tolist())
        resp = []
        for w in freqs:
            pencil = mpmath.mpc(0, w) * mpmath.eye(n) - a
            resp.append([complex((c * mpmath.lu_solve(pencil, b[:, j]))[0]) for j in range(2)])
        poles = [complex(z) for z in mpmath.eig(a, left=False, right=False)]
        kron = mpmath.matrix(n * n, n * n)
        for i in range(n):
            for j in range(n):
                for k in range(n):
                    kron[i * n + j, k * n + j] += a[i, k]
                    kron[i * n + j, i * n + k] += a[j, k]
        rhs = mpmath.matrix([-b[i, 1] * b[j, 1] for i in range(n) for j in range(n)])
        gram = mpmath.lu_solve(kron, rhs)
        h2_squared = sum(c[0, i] * gram[i * n + j] * c[0, j] for i in range(n) for j in range(n))
    return np.array(resp), np.array(poles), float(h2_squared)


def _documented_loops(draws: int, seed: int):
    """Seeded loops over the documented ranges: pole a log-uniform in [1e-3, controller.a's cap 1e3] 1/s,
    PD or PID, observer bandwidth log-uniform in [1e-2, controller.observer.bandwidth's cap], order 1 or 2."""
    from flatrack.control.analysis import OuterLoop
    from flatrack.control.observer import ObserverConfig
    from flatrack.core.gains import Gains
    from flatrack.io.tables import POLE_MAX

    rng = random.Random(seed)
    hi = param("controller.observer.bandwidth").hi
    for i in range(draws):
        a = 10 ** rng.uniform(-3, math.log10(POLE_MAX))
        gains = Gains.triple_root(a) if rng.random() < 0.5 else Gains.double_root(a)
        observer = ObserverConfig(10 ** rng.uniform(-2, math.log10(hi)), rng.choice((1, 2))) if i % 4 else None
        yield OuterLoop(f"draw {i}", gains, observer)


#: The issue's examples: an order-2 observer at 300 rad/s on the paper's gains (a six-pole loop), and
#: a = 1e3 with a 1e4 rad/s observer (whose noise H2 norm came out 0).
def _issue_loops():
    from flatrack.control.analysis import OuterLoop
    from flatrack.control.observer import ObserverConfig
    from flatrack.core.gains import Gains

    return [OuterLoop("order 2 at 300", Gains.double_root(1.2), ObserverConfig(300.0, 2)),
            OuterLoop("a 1e3, 1e4", Gains.double_root(1e3), ObserverConfig(1e4, 1)),
            OuterLoop("a 1e3, 1e4, order 2", Gains.triple_root(1e3), ObserverConfig(1e4, 2)),
            OuterLoop("slow pole, fast observer", Gains.double_root(1e-3), ObserverConfig(1e4, 2))]


@pytest.mark.parametrize("loop", list(_documented_loops(12, seed=19)) + _issue_loops(), ids=lambda lp: lp.name)
def test_analysis_equals_a_60_digit_computation(loop):
    """Tolerances: the response to 1e-9 relative (the analysis guarantees RESPONSE_RTOL = 1e-10, the 60-digit
    reference is exact to far beyond); the H2 norm to 1e-9 relative (the analysis's is exact, rounded once);
    the characteristic polynomial from the poles to 1e-8 (a pole repeated m times is conditioned as
    eps^(1/m), its coefficients are not)."""
    from flatrack.control.analysis import analyse_loop, frequency_response, loop_transfer_functions

    result = analyse_loop(loop, transfer_functions=False)
    poles_size = np.abs(result.poles)
    freqs = np.geomspace(poles_size.min() / 30, poles_size.max() * 30, 9)
    resp, poles, h2_squared = _mp_figures(loop, freqs)
    np.testing.assert_allclose(frequency_response(loop, 1j * freqs), resp, rtol=1e-9, atol=0)
    states = len(poles)
    assert len(result.poles) == states
    np.testing.assert_allclose(np.real(np.poly(result.poles)), np.real(np.poly(poles)), rtol=1e-8, atol=0)
    assert result.hurwitz == bool(np.all(poles.real < 0))
    assert result.hurwitz                                  # every documented loop is stable (separation)
    assert h2_squared > 0 and result.noise_h2 == pytest.approx(math.sqrt(h2_squared), rel=1e-9)
    for name in ("disturbance", "noise"):
        num, den = loop_transfer_functions(loop)[name]
        # No pole of these loops cancels: the denominator keeps them all (the issue printed degree 5 of 6).
        assert den[0] == 1.0 and len(den) - 1 == states, (name, den)
        assert np.all(np.isfinite(num)) and np.all(np.isfinite(den)) and num[0] != 0


def test_the_issue_loops_keep_every_pole_in_the_printed_denominator(tmp_path, capsys):
    from flatrack.apps import cli

    status = cli.main(["analyze", str(CASE6), "--out", str(tmp_path / "o"), "--no-plots", "--bandwidth", "300",
                       "--order", "2"])
    out = capsys.readouterr().out
    assert status == 0
    pd_obs = [line for line in out.splitlines() if line.strip().startswith("E/D = (1 s^4")]
    assert pd_obs and "/ (1 s^6 + " in pd_obs[0], out          # six poles: the s^6 term is printed
    payload = json.loads((tmp_path / "o" / "analysis.json").read_text())
    assert all(loop["noise_h2_per_sqrt_s"] > 0 for loop in payload["loops"])
