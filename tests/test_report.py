"""`flatrack paper`: every shipped case passes its closed-form check; assumptions reach the report."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flatrack import load_scenario
from flatrack import simulate
from flatrack.apps.report import CLOSED_FORM_TOLERANCE_M, PAPER_CASES, _assumptions, paper_scenario_path

ROOT = Path(__file__).resolve().parents[1]
PAPER_CASE4 = ROOT / "src" / "flatrack" / "scenarios" / "paper" / "case4_cubic_polynomial_A.toml"
CASE_FILES = [(case.number, label, name) for case in PAPER_CASES for label, name in case.files.items()]


@pytest.mark.parametrize("number,label,filename", CASE_FILES, ids=[f for _, _, f in CASE_FILES])
def test_paper_case_matches_closed_form(number, label, filename):
    result = simulate(load_scenario(paper_scenario_path(filename)))
    m = result.metrics
    assert m["time_saturated_s"] == 0 and m["time_near_singular_s"] == 0
    # Integrator precision (DOP853, rtol 1e-11, atol 1e-12) over <= 20 s on positions of metres.
    assert m["closed_form_max_abs_diff_m"] < CLOSED_FORM_TOLERANCE_M


def test_case_parameters_match_the_paper():
    sc = load_scenario(paper_scenario_path("case1_sinusoid_A.toml"))
    assert (sc.controller.gains.kd, sc.controller.gains.kp) == (1.2, 0.36)
    sc = load_scenario(paper_scenario_path("case4_cubic_polynomial_B.toml"))
    assert (sc.controller.gains.kd, sc.controller.gains.kp) == (12.0, 36.0)
    assert (sc.initial.x, sc.initial.y, sc.initial.u, sc.initial.theta) == (0.1, 0.1, 0.5, 0.5)
    sc = load_scenario(paper_scenario_path("case6_circle_A.toml"))
    p, dp = sc.trajectory.derivatives(0.0, 1)[:2]
    assert p.tolist() == pytest.approx([1.0, -1.0]) and dp.tolist() == pytest.approx([5.0, 0.0])


def test_assumptions_are_read_from_the_scenario_files():
    texts = _assumptions(paper_scenario_path("case2_figure_eight_A.toml"))
    assert len(texts) == 2 and "sin(2 w t)" in texts[0]
    assert _assumptions(paper_scenario_path("case4_cubic_polynomial_A.toml")) == []


def test_claim_verdicts_are_computed_from_the_numbers():
    from types import SimpleNamespace

    from flatrack.apps.report import _closed_form_claim, double_root
    from flatrack.core.gains import Gains

    def run(diff):
        return SimpleNamespace(metrics={"closed_form_max_abs_diff_m": diff})

    assert _closed_form_claim({"A": run(1e-11)})[2].startswith("agree")
    assert _closed_form_claim({"A": run(1e-11), "B": run(3e-6)})[2].startswith("differ")
    assert _closed_form_claim({"A": run(None)})[2].startswith("differ")  # no closed form: no agreement claimed
    assert double_root(Gains.double_root(6.0)) == 6.0
    assert double_root(Gains(kp=2.0, kd=3.0)) is None


def test_plotting_leaves_the_users_backend_alone(tmp_path):
    # Figures are drawn without pyplot: importing and using the plotting module selects no backend.
    code = f"""
import sys, matplotlib
matplotlib.use("svg")
import flatrack
import flatrack.apps.plotting as plotting, flatrack.apps.report
scenario = flatrack.load_scenario({str(PAPER_CASE4)!r})
from dataclasses import replace
result = flatrack.simulate(scenario.replace(simulation=replace(scenario.simulation, duration=2.0)))
paths = plotting.plot_run(result, {str(tmp_path)!r})
assert all(p.stat().st_size > 1000 for p in paths), paths
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------- the report's tasks in worker processes

def _twice(say, x):
    say(f"twice {x}")
    return 2 * x


def _add(say, a, b):
    say(f"add {a} {b}")
    return a + b


def _fails(say, *args):
    raise RuntimeError("no luck\nat all")


def _bad_input(say, *args):
    from flatrack.errors import FlatrackError

    raise FlatrackError("scenario.x: must be a number")


def _dies(say, *args):
    os._exit(7)


@pytest.mark.parametrize("workers", [1, 2])
def test_tasks_get_the_values_they_wait_for_and_report_progress(workers):
    from flatrack.apps.tasks import Task, run_tasks

    tasks = [Task("a", "task a", _twice, (3,)), Task("b", "task b", _twice, (5,)),
             Task("c", "task c", _add, (), ("a", "b")), Task("d", "task d", _add, (1,), ("c",))]
    lines = []
    values, seconds = run_tasks(tasks, lines.append, workers)
    assert values == {"a": 6, "b": 10, "c": 16, "d": 17}
    assert set(seconds) == set(values) and all(s >= 0 for s in seconds.values())
    assert sorted(lines) == ["add 1 16", "add 6 10", "twice 3", "twice 5"]
    assert lines.index("add 6 10") < lines.index("add 1 16")
    with pytest.raises(ValueError, match="not listed before"):
        run_tasks([Task("c", "task c", _add, (), ("a", "b"))] + tasks[:2], lines.append, workers)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_is_one_line_naming_it(workers):
    from flatrack.apps.tasks import Task, TaskError, run_tasks
    from flatrack.errors import FlatrackError

    ok = Task("a", "task a", _twice, (1,))
    with pytest.raises(TaskError) as info:
        run_tasks([ok, Task("b", "the second section", _fails)], lambda m: None, workers)
    assert str(info.value) == "the second section failed: RuntimeError: no luck at all"
    with pytest.raises(FlatrackError, match="^scenario.x: must be a number$") as info:
        run_tasks([ok, Task("b", "the second section", _bad_input)], lambda m: None, workers)
    assert not isinstance(info.value, TaskError)


def test_a_worker_that_dies_fails_its_task_without_hanging():
    import signal

    from flatrack.apps.tasks import Task, TaskError, run_tasks

    signal.signal(signal.SIGALRM, signal.default_int_handler)
    signal.alarm(120)  # a hang would be a KeyboardInterrupt here, not a stuck test run
    try:
        with pytest.raises(TaskError, match="the dying section failed: its worker process stopped"):
            run_tasks([Task("a", "the dying section", _dies), Task("b", "task b", _twice, (1,))],
                      lambda m: None, 2)
    finally:
        signal.alarm(0)


def _sleeps(say, seconds):
    time.sleep(seconds)
    return seconds


def test_a_dying_worker_is_named_even_when_another_task_fails_with_it():
    # The pool fails every running task when one worker dies: the one-line error must name the task
    # of the process that died, not the first of the tasks that were running.
    import signal

    from flatrack.apps.tasks import Task, TaskError, run_tasks

    signal.signal(signal.SIGALRM, signal.default_int_handler)
    signal.alarm(120)
    try:
        with pytest.raises(TaskError, match="^the dying section failed: its worker process stopped"):
            run_tasks([Task("a", "the sleeping section", _sleeps, (30.0,)), Task("b", "the dying section", _dies)],
                      lambda m: None, 2)
    finally:
        signal.alarm(0)


@pytest.mark.parametrize("cases", [["--case", "4"], ["--case", "1", "--case", "4"]])
def test_paper_section_failure_is_one_line_exit_1(tmp_path, capsys, monkeypatch, cases):
    from flatrack.apps import report
    from flatrack.apps.cli import main

    monkeypatch.setattr(report, "_case_task", _fails)
    assert main(["paper", "--out", str(tmp_path), "--no-sensors", "-q"] + cases) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    # With two failing cases, whichever fails first is reported.
    assert len(lines) == 1
    assert re.fullmatch(r"flatrack: error: case [14] failed: RuntimeError: no luck at all", lines[0])


def test_report_is_the_same_run_here_or_in_workers(tmp_path):
    from flatrack.apps.report import reproduce_paper

    texts = []
    for workers in (1, 2):
        report = reproduce_paper(tmp_path / str(workers), cases=[1, 4], sensors=False, workers=workers)
        texts.append([line for line in report.read_text().splitlines() if not line.startswith("flatrack 0")])
        assert sorted(p.name for p in (tmp_path / str(workers) / "figures").iterdir()) == sorted(
            f"case{n}_{kind}.png" for n in (1, 4) for kind in ("path", "error", "speed_heading"))
    assert texts[0] == texts[1] and "## Case 4: Cubic polynomial" in "\n".join(texts[0])


def test_comparison_figures_drawn_into_kept_figures_are_the_same_pixels(tmp_path):
    from dataclasses import replace

    from matplotlib.image import imread

    from flatrack.apps import plotting

    def short(name):
        sc = load_scenario(paper_scenario_path(name))
        return simulate(sc.replace(simulation=replace(sc.simulation, duration=2.0)))

    first = {"A": short("case6_circle_A.toml")}
    second = {"A": short("case1_sinusoid_A.toml"), "B": short("case1_sinusoid_B.toml")}
    plotting._KEPT.clear()
    plotting.plot_comparison(first, tmp_path, "first", "first")
    kept = plotting.plot_comparison(second, tmp_path, "kept", "second")
    plotting._KEPT.clear()
    fresh = plotting.plot_comparison(second, tmp_path, "fresh", "second")
    for a, b in zip(kept, fresh):
        assert (imread(a) == imread(b)).all(), a.name
