"""Hostile input to the command line: one line, exit 2, no traceback, nothing computed lost.

A generated corpus, member by member:

- ``--out`` that is a file, lies beneath a file, or is a read-only directory (run, sweep, paper);
- runtime failures of the simulation (a reference that is not finite, an integration that
  fails): one line ``FILE: simulation: ...`` and no RuntimeWarning lines;
- scenario names with unbalanced or unknown mathtext: every figure is written;
- strict JSON: ``metrics.json`` has ``null`` where a number is not finite;
- a sampled controller slower than the gains allow: one warning line, in ``info.warnings``;
- sample counts just above the per-run cap, under a time and a memory limit.

Child processes run with a timeout and ``RLIMIT_AS``; most members go through
``flatrack.apps.cli.main`` in-process (a child pays ~2 s of imports).
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from flatrack.apps import cli
from flatrack.core.gains import Gains
from flatrack.core import limits
from flatrack.strict_json import dumps, strict

SRC = Path(__file__).resolve().parents[1] / "src"


def scenario_text(name="hostile", trajectory=None, simulation=None) -> str:
    traj = trajectory or 'kind = "circle"\nradius = 1.0\nspeed = 1.0'
    sim = simulation or 'mode = "sampled"\nrate_hz = 50.0\nduration = 1.0'
    return (f"name = {json.dumps(name)}\n[trajectory]\n{traj}\n[robot]\n"
            "initial = { x = 0.0, y = 0.0, theta = 0.0, u = 0.5 }\npreset = \"paper_cases\"\n[controller]\na = 1.2\n"
            f"[simulation]\n{sim}\n")


def write(tmp_path: Path, text: str, name="s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def _limit_memory(gib: float):
    def apply():
        size = int(gib * 2 ** 30)
        resource.setrlimit(resource.RLIMIT_AS, (size, size))
    return apply


def run_children(commands: dict, timeout=90.0, gib=3.0) -> dict:
    """Start every ``flatrack ARGS`` child at once (imports in parallel); return the finished processes."""
    procs = {key: subprocess.Popen([sys.executable, "-m", "flatrack.apps.cli", *map(str, args)],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                                   preexec_fn=_limit_memory(gib))
             for key, args in commands.items()}
    done = {}
    for key, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            pytest.fail(f"{key}: no answer within {timeout} s")
        done[key] = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    return done


def one_error_line(status: int, out: str, err: str, *words: str) -> str:
    assert status == 2, (status, err[-2000:])
    assert "Traceback" not in err and "Traceback" not in out, err[-2000:]
    assert "Warning" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flatrack: error: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def main(capsys, *args) -> tuple[int, str, str]:
    status = cli.main([str(a) for a in args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def strict_load(path: Path):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")
    return json.loads(path.read_text(), parse_constant=refuse)


# ----------------------------------------------------------------------------- --out

def _read_only_dir(tmp_path: Path) -> Path | None:
    """A directory this process cannot write into (None if there is none to be had)."""
    candidates = []
    ro = tmp_path / "read_only"
    ro.mkdir()
    ro.chmod(0o555)
    candidates.append(ro)
    candidates.append(Path("/sys"))                 # read-only for root too, in most containers
    for c in candidates:
        try:
            with tempfile.NamedTemporaryFile(dir=c):
                pass
        except OSError:
            return c
    return None


@pytest.mark.parametrize("command", ["run", "sweep", "paper", "synth", "analyze"])
@pytest.mark.parametrize("kind", ["file", "beneath a file", "read-only dir", "beneath a read-only dir"])
def test_out_that_cannot_be_written_is_one_line_before_work_starts(tmp_path, capsys, command, kind):
    scenario = write(tmp_path, scenario_text())
    sweep = write(tmp_path, '[sweep]\nscenario = "s.toml"\n[parameters]\n"controller.a" = [1.0, 2.0]\n', "sw.toml")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    if kind == "file":
        out, words = blocker, "is a file"
    elif kind == "beneath a file":
        out, words = blocker / "sub", "cannot create"
    else:
        ro = _read_only_dir(tmp_path)
        if ro is None:
            pytest.skip("no read-only directory available")
        out, words = (ro, "not writable") if kind == "read-only dir" else (ro / "sub", "cannot create")
    model = Path(__file__).resolve().parents[1] / "examples" / "models" / "ddwmr_forward.toml"
    args = {"run": ["run", scenario], "sweep": ["sweep", sweep, "--workers", "1"], "paper": ["paper", "--case", "1"],
            "synth": ["synth", model, "--quiet"], "analyze": ["analyze", scenario, "--no-plots", "--quiet"]}
    status, stdout, stderr = main(capsys, *args[command], "--out", out)
    one_error_line(status, stdout, stderr, f"--out {out}: ", words)
    assert blocker.read_text() == "not a directory\n"


@pytest.mark.parametrize("workers", [0, -3, 10 ** 9])
@pytest.mark.parametrize("command", ["sweep", "compare", "paper"])
def test_local_worker_counts_are_bounded_before_any_work(capsys, tmp_path, command, workers):
    # A billion local worker processes would exhaust the machine: refused before the out directory
    # is made or a file is read.
    from flatrack.apps.tasks import cpu_count

    out = tmp_path / "out"
    args = {"sweep": ["sweep", tmp_path / "missing.toml"], "compare": ["compare", "paper"], "paper": ["paper"]}
    status, stdout, stderr = main(capsys, *args[command], "--workers", workers, "--out", out)
    one_error_line(status, stdout, stderr, f"--workers must be 1 to {8 * cpu_count()} on this machine", str(workers))
    assert not out.exists()


def test_out_checks_in_a_child_process(tmp_path):
    scenario = write(tmp_path, scenario_text())
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    ro = _read_only_dir(tmp_path) or blocker
    done = run_children({"file": ["run", scenario, "--out", blocker],
                         "read-only": ["run", scenario, "--out", ro],
                         "sweep beneath a file": ["sweep", write(tmp_path, '[sweep]\nscenario = "s.toml"\n'
                                                  '[parameters]\n"controller.a" = [1.0]\n', "sw.toml"),
                                                  "--out", blocker / "x"]}, timeout=60)
    for key, proc in done.items():
        one_error_line(proc.returncode, proc.stdout, proc.stderr, "--out ")


# ----------------------------------------------------------------------------- runtime failures

RUNTIME = {
    "pole in the reference": ('kind = "expression"\nx = "1/(t-1)"\ny = "0*t"', 'duration = 3.0',
                              "is not finite at some requested time"),
    "sqrt of a negative": ('kind = "expression"\nx = "sqrt(1-t)"\ny = "0*t"', 'mode = "sampled"\nduration = 3.0',
                           "is not finite at some requested time"),
    "log of a negative": ('kind = "expression"\nx = "log(t-2)"\ny = "t"', 'duration = 3.0',
                          "is not finite at some requested time"),
}
# A reference that grows beyond the simulation's reach (1e300 exp(t^2)) no longer reaches the
# integrator: it is refused when the scenario loads (tests/test_hostile_inputs.py); the
# integrator's own failure message is tested in tests/test_simulate.py.


@pytest.mark.parametrize("label", sorted(RUNTIME))
def test_runtime_failures_name_the_file_and_print_no_warnings(tmp_path, capsys, label):
    traj, sim, words = RUNTIME[label]
    path = write(tmp_path, scenario_text(trajectory=traj, simulation=sim))
    status, out, err = main(capsys, "run", path, "--out", tmp_path / "out", "--no-plots")
    line = one_error_line(status, out, err, f"{path}: ")
    # Refused when the reference is checked at load (naming trajectory.x), or when the simulator
    # meets it (naming the simulation): one line either way.
    assert f"{path}: trajectory.x: reference " in line or (f"{path}: simulation: " in line and words in line), line
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_runtime_failures_in_a_child_process_print_no_runtime_warning(tmp_path):
    commands = {}
    for i, label in enumerate(("pole in the reference", "log of a negative")):
        traj, sim, _ = RUNTIME[label]
        path = write(tmp_path, scenario_text(trajectory=traj, simulation=sim), f"r{i}.toml")
        commands[label] = ["run", path, "--out", tmp_path / f"out{i}", "--no-plots"]
    for label, proc in run_children(commands, timeout=120).items():
        line = one_error_line(proc.returncode, proc.stdout, proc.stderr)
        assert ": simulation: " in line or ": trajectory.x: reference " in line, line
        assert "RuntimeWarning" not in proc.stderr, label
        assert f"r{list(commands).index(label)}.toml: " in line


# ----------------------------------------------------------------------------- mathtext names

NAMES = ["$\\frac{a$", "$x^$", "$$", "$", "a $ b", "$\\undefinedmacro$", "\\$", "$\\$", "$_{$", "costs $5 and $6",
         "$\\sqrt{$", "50 % $^", "é ☃ $\\alpha", "\\", "$a$ and $b"]


@pytest.mark.parametrize("name", NAMES)
def test_mathtext_in_a_scenario_name_does_not_stop_the_figures(tmp_path, capsys, name):
    path = write(tmp_path, scenario_text(name=name))
    status, out, err = main(capsys, "run", path, "--out", tmp_path / "out", "-q")
    assert (status, err) == (0, ""), err
    for f in ("metrics.json", "trajectory.csv", "path.png", "error.png", "speed_heading.png"):
        assert (tmp_path / "out" / f).stat().st_size > 0, f
    assert strict_load(tmp_path / "out" / "metrics.json")["scenario"] == name


def test_plain_text_escapes_every_dollar():
    from flatrack.apps.plotting import plain_text

    for name in NAMES:
        text = plain_text(name)
        assert text.replace("\\$", "").count("$") == 0
        assert plain_text(text) == text
        assert text.replace("\\$", "$") == name.replace("\\$", "$")


# ----------------------------------------------------------------------------- strict JSON

def test_metrics_json_is_strict_json_with_null_for_non_finite(tmp_path):
    from flatrack.api import scenario_from_dict, simulate

    result = simulate(scenario_from_dict({"trajectory": {"kind": "circle", "radius": 1.0, "speed": 1.0},
                                          "robot": {"preset": "paper_cases"}, "controller": {"a": 1.2},
                                          "simulation": {"duration": 1.0, "mode": "sampled", "rate_hz": 50.0}}))
    result.metrics.update(nan=math.nan, inf=math.inf, ninf=-math.inf, np_nan=np.float64("nan"),
                          np_inf=np.float32("inf"), array=np.array([1.0, np.nan, np.inf]), ok=1.5)
    result.info["nested"] = {"list": [math.nan, {"deep": -math.inf}], "tuple": (np.nan, 2), "int": np.int64(3)}
    path = tmp_path / "metrics.json"
    result.write_metrics(path)
    data = strict_load(path)
    assert [data[k] for k in ("nan", "inf", "ninf", "np_nan", "np_inf", "ok")] == [None] * 5 + [1.5]
    assert data["array"] == [1.0, None, None]
    assert data["info"]["nested"] == {"list": [None, {"deep": None}], "tuple": [None, 2], "int": 3}
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text


@pytest.mark.parametrize("value,expected", [
    (math.nan, None), (math.inf, None), (-math.inf, None), (np.float16("nan"), None), (1e308, 1e308),
    ([math.nan, [math.inf]], [None, [None]]), ({"a": {"b": math.nan}}, {"a": {"b": None}}),
    (np.array([[np.nan, 1.0]]), [[None, 1.0]]), (np.bool_(True), True), (Path("/x"), "/x"), ({1, 2}, [1, 2]),
    (True, True), (None, None), ("NaN", "NaN"),
])
def test_strict_json_members(value, expected):
    assert strict(value) == expected
    json.loads(dumps({"v": value}), parse_constant=lambda c: pytest.fail(c))


def test_cli_metrics_json_is_strict(tmp_path, capsys):
    path = write(tmp_path, scenario_text(simulation='mode = "sampled"\nrate_hz = 0.5\nduration = 4.0'))
    status, _, _ = main(capsys, "run", path, "--out", tmp_path / "out", "--no-plots", "-q")
    assert status == 0
    data = strict_load(tmp_path / "out" / "metrics.json")
    assert data["settling_time_s"] is None


# ----------------------------------------------------------------------------- sampling-rate warning

@pytest.mark.parametrize("rate,warns", [(0.01, True), (0.1, True), (1.0, True), (2.39, True), (2.41, False),
                                        (50.0, False), (1000.0, False)])
def test_a_controller_slower_than_the_gains_allow_is_one_warning_line(tmp_path, capsys, rate, warns):
    path = write(tmp_path, scenario_text(simulation=f'mode = "sampled"\nrate_hz = {rate}\nduration = 2.0'))
    status, out, err = main(capsys, "run", path, "--out", tmp_path / "out", "--no-plots", "-q")
    assert status == 0
    info = strict_load(tmp_path / "out" / "metrics.json")["info"]
    if warns:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"flatrack: warning: {path}: simulation.rate_hz: "), err
        assert "2.4 Hz" in lines[0]
        assert info["warnings"] == [lines[0].removeprefix("flatrack: warning: ")]
    else:
        assert err == "" and "warnings" not in info


def test_the_warning_applies_to_the_c_backend(tmp_path, capsys):
    pytest.importorskip("flatrack._ftk")
    path = write(tmp_path, scenario_text(simulation='mode = "sampled"\nrate_hz = 0.5\nduration = 4.0'))
    status, out, err = main(capsys, "run", path, "--out", tmp_path / "out", "--no-plots", "-q", "--backend", "c")
    assert status == 0 and err.startswith("flatrack: warning: ") and len(err.splitlines()) == 1


GAINS = [Gains.double_root(0.5), Gains.double_root(1.2), Gains.double_root(5.0), Gains.from_poles([-1.0, -10.0]),
         Gains.from_poles([-2 + 3j, -2 - 3j]), Gains.from_poles([-0.1, -50.0]), Gains.triple_root(1.2),
         Gains.from_poles([-1.0, -2.0, -30.0])]


def _spectral_radius(g: Gains, rate: float) -> float:
    """The double integrator with zero-order hold and the (discretised) PD/PID law at ``rate``."""
    T = 1.0 / rate
    if g.is_pid:
        A = np.array([[1, T, 0], [0, 1, 0], [T, 0, 1]])
        B = np.array([[T * T / 2], [T], [0]])
        K = np.array([[g.kp, g.kd, g.ki]])
    else:
        A = np.array([[1, T], [0, 1]])
        B = np.array([[T * T / 2], [T]])
        K = np.array([[g.kp, g.kd]])
    return float(max(abs(np.linalg.eigvals(A - B @ K))))


@pytest.mark.parametrize("gains", GAINS, ids=lambda g: g.describe())
def test_the_rate_bound_is_stable_and_its_quarter_is_not_for_a_double_root(gains):
    bound = gains.min_sample_rate()
    assert bound == pytest.approx(2 * max(abs(gains.poles)))
    assert _spectral_radius(gains, bound) < 1.0
    assert _spectral_radius(gains, 4 * bound) < 1.0
    if not gains.is_pid and gains.kd ** 2 == pytest.approx(4 * gains.kp):
        assert _spectral_radius(gains, bound / 4) > 1.0


# ----------------------------------------------------------------------------- sample caps via the CLI

def test_sample_counts_just_above_the_cap_exit_2_within_time_and_memory(tmp_path):
    cap = limits.MAX_SAMPLES_PER_RUN
    members = {
        "sampled": ('mode = "sampled"\n' f"rate_hz = 1000.0\nduration = {(cap + 1) / 1000.0!r}", "simulation.rate_hz"),
        "output": (f"output_rate_hz = 100000.0\nduration = {(cap + 1) / 1e5!r}", "simulation.output_rate_hz"),
        "sampled 1e11": ('mode = "sampled"\nrate_hz = 1e5\nduration = 1e6', "simulation.rate_hz"),
    }
    commands = {}
    for i, (label, (sim, _)) in enumerate(members.items()):
        path = write(tmp_path, scenario_text(simulation=sim), f"cap{i}.toml")
        commands[label] = ["run", path, "--out", tmp_path / f"out{i}"]
    for label, proc in run_children(commands, timeout=60, gib=2.0).items():
        one_error_line(proc.returncode, proc.stdout, proc.stderr, f": {members[label][1]}: ", "2e6 samples")
