"""The continuous mode's right-hand side in C (``ftk_continuous_rhs``) against the Python one.

Oracles: the Python right-hand side (the law of :mod:`flatrack.core.law` on floats with the
SymPy-derived reference), state by state to 1e-12 relative; whole runs to 1e-10 m; and the closed
form of the linearised error (``closed_form_max_abs_diff_m``) within the 1e-8 m of
tests/test_closed_form.py.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flatrack
from flatrack.simulation import backend_c
from flatrack.simulation import continuous

from conftest import TRAJECTORY_TABLES

pytestmark = pytest.mark.skipif(not backend_c.available(), reason="C extension not built")

ROOT = Path(__file__).resolve().parents[1]
PAPER = sorted((ROOT / "src" / "flatrack" / "scenarios" / "paper").glob("*.toml"))

#: Every reference kind with a native C evaluator (csv is written by the fixture below).
NATIVE = {
    "sinusoid": {"kind": "sinusoid", "speed": 0.8, "amplitude": 0.5, "omega": 0.7, "phase": 0.2, "offset": [0.1, 0.0]},
    "figure_eight": {"kind": "figure_eight", "x_amplitude": 1.5, "period": 15.0, "center": [-1.5, 0.0]},
    "superellipse": {"kind": "superellipse", "radius": 1.0, "period": 8.0, "exponent": 6.0, "center": [-1.0, 0.0]},
    "polynomial": {"kind": "polynomial", "x": [0.0, 0.3, 0.01], "y": [0.0, 0.0, 0.02, -1e-3]},
    "circle": {"kind": "circle", "center": [0.0, 1.0], "radius": 1.0, "speed": -0.6, "phase": -math.pi / 2},
    "waypoints": {"kind": "waypoints", "points": [[0, 0], [0.5, 0.2], [1.2, -0.1], [2, 0.4]], "speed": 0.6,
                  "boundary": "not-a-knot"},
    "csv": {"kind": "csv", "file": "ref.csv"},
}
CONTROLLERS = {
    "pd": {"a": 1.5},
    "pid": {"a": 1.0, "type": "pid", "integral_max": 0.05},
    "bidirectional": {"a": 2.0, "direction": "bidirectional", "eps": 1e-2},
}
LIMITS = {
    "no limits": {},
    "limits": {"v_max": 1.0, "omega_max": 2.0, "a_max": 1.5, "wheel_speed_max": 18.0},
    "loose limits": {"v_max": 3.0, "omega_max": 50.0, "a_max": 30.0, "wheel_speed_max": 1000.0},
}
DURATION = 3.5


@pytest.fixture(scope="module")
def csv_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("csv")
    t = np.linspace(0.0, DURATION, 31)
    rows = ["t,x,y"] + [f"{float(a)!r},{float(0.4 * a)!r},{0.3 * math.sin(a)!r}" for a in t]
    (directory / "ref.csv").write_text("\n".join(rows) + "\n")
    return directory


def _scenario(trajectory, controller=None, robot=None, base_dir=None, **simulation):
    data = {"name": "continuous-c", "trajectory": trajectory,
            "robot": {"wheel_radius": 0.05, "track_width": 0.26,
                      "initial": {"x": 0.1, "y": -0.1, "theta": 0.4, "u": 0.3}, **(robot or {})},
            "controller": controller or {"a": 1.5},
            "simulation": {"mode": "continuous", "duration": DURATION, **simulation}}
    return flatrack.scenario_from_dict(data, base_dir=base_dir)


def _assert_rhs_close(got, expected, tol=1e-12):
    got, expected = np.asarray(got, float), np.asarray(expected, float)
    assert np.all(np.abs(got - expected) <= tol * (1.0 + np.abs(expected))), (got, expected)


finite = {"allow_nan": False, "allow_infinity": False}


def _c_reference(scenario):
    """The scenario's reference evaluated by its native C evaluator, as an array (3, 2)."""
    ref = backend_c.prepare_reference(scenario, "native", DURATION)
    point = backend_c.ffi.new("ftk_reference_point *")

    def evaluate(t):
        assert backend_c.lib.ftk_reference_eval(ref.traj, t, point) == 0
        return np.array(list(point.ref)).reshape(3, 2)

    evaluate.keep = ref
    return evaluate


@pytest.mark.parametrize("limits", sorted(LIMITS))
@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
@pytest.mark.parametrize("kind", sorted(NATIVE))
def test_c_rhs_equals_python_rhs(kind, controller, limits, csv_dir):
    scenario = _scenario(NATIVE[kind], CONTROLLERS[controller], LIMITS[limits], base_dir=csv_dir)
    c_rhs = continuous._c_rhs(scenario, 10**9)
    assert c_rhs is not None, f"{kind}: no native C reference"
    py_rhs = continuous._python_rhs(scenario, 10**9)
    # The Python law on the C reference: the two laws (and integral rules) alone.
    py_law_rhs = continuous._python_rhs(scenario, 10**9, reference=_c_reference(scenario))
    forward = scenario.controller.direction == "forward"
    flags = []

    @settings(max_examples=60, derandomize=True, deadline=None, database=None)
    @given(t=st.floats(0.0, DURATION, **finite), x=st.floats(-3, 3, **finite), y=st.floats(-3, 3, **finite),
           theta=st.floats(-7, 7, **finite), u=st.floats(-1.5, 1.5, **finite), ix=st.floats(-0.2, 0.2, **finite),
           iy=st.floats(-0.2, 0.2, **finite))
    def check(t, x, y, theta, u, ix, iy):
        s = np.array([x, y, theta, u, ix, iy])
        got = c_rhs(t, s)
        _assert_rhs_close(got, py_law_rhs(t, s))
        # The two references (C formulas, SymPy) differ by rounding (~1e-15 m); the turn rate
        # divides that by max(u, eps) (forward) or u, so the whole Python right-hand side is
        # compared where that divisor is not small.
        if (max(u, scenario.controller.eps) if forward else abs(u)) >= 0.05:
            _assert_rhs_close(got, py_rhs(t, s))
        out = flatrack.core.law.control_law(scenario.controller, x, y, theta, u, ix, iy,
                                            scenario.trajectory.derivatives(t, 2))
        flags.append(bool(out.saturated))

    check()
    # The draws reach what each case is about: limits that bind, finite limits that mostly do not.
    if limits == "limits":
        assert any(flags)
    elif limits == "loose limits":
        assert any(flags) and not all(flags)


def test_the_anti_windup_branches_are_compared():
    # ix beyond integral_max: pushing outward stops integrating, pulling back integrates.
    scenario = _scenario(NATIVE["polynomial"], CONTROLLERS["pid"])
    c_rhs, py_rhs = continuous._c_rhs(scenario, 10**9), continuous._python_rhs(scenario, 10**9)
    for s in ([0.5, 0.5, 0.0, 0.3, 0.1, -0.1], [-0.5, -0.5, 0.0, 0.3, 0.1, -0.1], [0.5, -0.5, 0.0, 0.3, 0.01, 0.0]):
        got, expected = c_rhs(0.0, np.array(s)), py_rhs(0.0, np.array(s))
        _assert_rhs_close(got, expected)
        e_x, e_y = s[0], s[1]  # the reference starts at the origin
        assert expected[4] == (e_x if abs(s[4]) < 0.05 or s[4] * e_x < 0 else 0.0)
        assert expected[5] == (e_y if abs(s[5]) < 0.05 or s[5] * e_y < 0 else 0.0)


def _max_position_difference(a, b):
    return float(np.max(np.abs(a.state[:, :2] - b.state[:, :2])))


@pytest.mark.parametrize("path", PAPER, ids=[p.stem for p in PAPER])
def test_paper_case_runs_agree_and_match_the_closed_form(path):
    scenario = flatrack.load_scenario(path)
    c = flatrack.simulate(scenario)
    scipy_c = continuous.simulate_continuous(scenario, solver="scipy")
    py = continuous.simulate_continuous(scenario, rhs="python")
    assert (c.info["rhs"], c.info["solver"]) == ("c", "c")
    assert (scipy_c.info["rhs"], scipy_c.info["solver"]) == ("c", "scipy")
    assert (py.info["rhs"], py.info["solver"]) == ("python", "scipy")
    # The C DOP853 is SciPy's step for step: the same evaluations, the same states to rounding.
    assert c.info["rhs_evaluations"] == scipy_c.info["rhs_evaluations"]
    assert _max_position_difference(c, scipy_c) < 1e-12
    assert _max_position_difference(c, py) < 1e-10
    assert _max_position_difference(scipy_c, py) < 1e-10
    np.testing.assert_allclose(c.commands["v"], py.commands["v"], rtol=0, atol=1e-9)
    for result in (c, scipy_c, py):
        diff = result.metrics["closed_form_max_abs_diff_m"]
        assert diff is None or diff < 1e-8, (result.info["rhs"], diff)


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_runs_with_active_limits_agree(controller):
    scenario = _scenario(NATIVE["figure_eight"], CONTROLLERS[controller],
                         {"initial": {"x": 0.1, "y": -0.1, "theta": 0.4, "u": 0.3}, "a_max": 0.8, "omega_max": 1.5})
    c = continuous.simulate_continuous(scenario)
    scipy_c = continuous.simulate_continuous(scenario, rhs="c", solver="scipy")
    py = continuous.simulate_continuous(scenario, rhs="python")
    assert c.commands["saturated"].any(), "the limits must be active for the comparison to mean anything"
    # A limit puts a kink in the right-hand side: whether a step across it is accepted can flip
    # on a rounding, and the runs then differ by the integration error (~1e-10 m here) rather
    # than by rounding; 1e-9 m still separates them from any difference in the law (>= 1e-6 m).
    for a, b in ((c, scipy_c), (c, py), (scipy_c, py)):
        assert _max_position_difference(a, b) < 1e-9


def test_the_c_solver_matches_the_closed_form_from_far_away():
    # Metres off the reference, heading backwards: the closed form of the linearised error holds
    # while the speed stays away from 0 (checked by the run's own metrics).
    scenario = _scenario(NATIVE["circle"], {"a": 1.2},
                         {"initial": {"x": 2.0, "y": -1.0, "theta": 2.5, "u": 1.0}}, duration=3.5)
    c = continuous.simulate_continuous(scenario)
    assert c.info["solver"] == "c"
    assert c.metrics["time_near_singular_s"] == 0 and c.metrics["time_saturated_s"] == 0
    assert c.metrics["closed_form_max_abs_diff_m"] < 1e-8
    assert c.metrics["max_deviation_m"] > 1.0


def test_a_reference_without_native_evaluator_uses_the_python_rhs():
    scenario = _scenario({"kind": "expression", "x": "0.5*t", "y": "0.2*sin(t) + 0.01*t**2"})
    assert flatrack.simulate(scenario).info["rhs"] == "python"
    with pytest.raises(flatrack.FlatrackError, match="native C evaluator"):
        continuous.simulate_continuous(scenario, rhs="c")
    with pytest.raises(flatrack.FlatrackError, match="rhs must be"):
        continuous.simulate_continuous(scenario, rhs="fortran")


def test_forcing_the_python_rhs_through_simulate():
    scenario = _scenario(NATIVE["circle"])
    assert flatrack.simulate(scenario, rhs="python").info["rhs"] == "python"
    assert flatrack.simulate(scenario, rhs="c").info["rhs"] == "c"
    assert flatrack.simulate(scenario, solver="scipy").info["solver"] == "scipy"
    with pytest.raises(flatrack.FlatrackError, match="solver"):
        flatrack.simulate(scenario, rhs="python", solver="c")
    with pytest.raises(flatrack.FlatrackError, match="solver must be"):
        flatrack.simulate(scenario, solver="lsoda")
    # backend="c" is the sampled C run, as before
    sampled = flatrack.simulate(scenario, backend="c")
    assert sampled.info["mode"] == "sampled" and "rhs" not in sampled.info


@pytest.mark.parametrize("rhs, solver", [("c", "c"), ("c", "scipy"), ("python", "scipy")])
def test_the_budget_stops_a_stalled_run(rhs, solver, monkeypatch):
    module = importlib.import_module("flatrack.simulation.continuous")
    monkeypatch.setattr(module, "RHS_BUDGET_MIN", 5_000)
    monkeypatch.setattr(module, "RHS_BUDGET_PER_SECOND", 500)
    stalled = _scenario(TRAJECTORY_TABLES["circle"], robot={"initial": {"x": 4.0, "y": 1.0, "theta": 0.0, "u": 5.0},
                                                            "wheel_speed_max": 90.0}, duration=4.0)
    with pytest.raises(flatrack.FlatrackError, match="stalled at t = .* after 5000 evaluations"):
        continuous.simulate_continuous(stalled, rhs=rhs, solver=solver)


def test_the_c_solver_rejects_bad_settings():
    scenario = _scenario(NATIVE["circle"])
    loop = continuous._c_rhs(scenario, 10**6)
    sim = scenario.simulation
    with pytest.raises(flatrack.FlatrackError, match="C core"):
        loop.solve(np.zeros(6), np.array([0.0, 2.0, 1.0]), sim)  # output times not increasing
    with pytest.raises(flatrack.FlatrackError, match="C core"):
        loop.solve(np.array([0, 0, 0, np.nan, 0, 0]), np.array([0.0, 1.0]), sim)


def test_the_dop853_tableau_is_scipys():
    gen = importlib.import_module("runpy").run_path(str(ROOT / "c" / "gen" / "gen_dop853.py"))
    assert (ROOT / "c" / "gen" / "ftk_dop853_coefficients.h").read_text() == gen["render"]()
