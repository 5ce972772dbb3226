"""`flatrack paper`: every shipped case passes its closed-form check; assumptions reach the report."""

from __future__ import annotations

import os
import subprocess
import sys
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
