"""The tuner under a stated distribution of the initial error ([tune.initial_error], flatrack.core.initial_error).

Checked against independent oracles: the worst case over a box's extreme states against a brute-force
grid over the box and dense seeded draws (the convex figures must be bounded, the bound tight); the
vectorised worst case against one :func:`flatrack.core.tuning.predict` per state; the covered box of a
normal distribution against Monte Carlo; the tuned gains against simulated runs from seeded draws
(every constraint holds wherever no limit binds) and against a brute-force grid of simulated double
roots judged on the same states (the oracle of tests/test_tuning.py); bad distributions are one line.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import flatrack
from flatrack.apps.tune import simulated_figures
from flatrack.core import tuning
from flatrack.core.gains import Gains
from flatrack.core.initial_error import ARC_SLACK, InitialErrorSpread, confidence_multiplier
from flatrack.core.law import Limits
from flatrack.errors import FlatrackError, ScenarioError

PAPER = Path(flatrack.__file__).parent / "scenarios" / "paper"
BOX = InitialErrorSpread(x=0.1, y=0.1, theta=0.3, u=0.1, samples=8)


def case4(**limits):
    """Paper case 4 (continuous, 20 s) with limits: its predictions hold to the integrator's tolerance."""
    sc = flatrack.load_scenario(PAPER / "case4_cubic_polynomial_A.toml")
    return sc.replace(controller=replace(sc.controller, limits=Limits(**limits)))


def nominal(sc) -> tuple:
    ini = sc.initial
    return (ini.x, ini.y, ini.theta, ini.u)


def from_state(sc, state):
    return sc.replace(initial=replace(sc.initial, **dict(zip(("x", "y", "theta", "u"), map(float, state)))))


def with_gains(sc, gains):
    return sc.replace(controller=replace(sc.controller, gains=gains))


# ------------------------------------------------------------------------------ the worst case


@pytest.mark.parametrize("gains", [Gains.double_root(0.6), tuning.family_gains("pair", 1.0, 3.0),
                                   tuning.family_gains("pid", 0.5, 2.0)], ids=["double", "pair", "pid"])
def test_extreme_states_bound_the_convex_figures_over_the_box(gains):
    sc = case4()
    extreme, _ = tuning.spread_states(BOX, nominal(sc), sc.controller)
    bound = tuning.worst_case(gains, sc.trajectory, sc.controller, extreme, np.zeros((0, 4)), 20.0, step=0.01)
    # Oracles: a 5^4 grid over the box (its vertices among them) and 400 uniform draws inside it.
    x0, y0, th0, u0 = nominal(sc)
    h = BOX.half_widths()
    axes = [np.linspace(c - w, c + w, 5) for c, w in zip((x0, y0, th0, u0), h)]
    grid = np.array(list(itertools.product(*axes)))
    draws = BOX.draws(nominal(sc), 400, seed=7)
    for states in (grid, draws):
        dense = tuning.worst_case(gains, sc.trajectory, sc.controller, np.zeros((0, 4)), states, 20.0, step=0.01)
        for name in tuning.CONVEX_FIGURES:
            # Bounded (1e-9: the same arithmetic's rounding), and tight: the polygon's corners lie at most
            # ARC_SLACK of the speed outside the heading arc, so the bound exceeds the box's worst by at most
            # about that fraction of the figure (the grid's vertices reach the box's worst up to the arc).
            assert bound.figures[name] >= dense.figures[name] * (1 - 1e-9), (name, states.shape)
            assert bound.figures[name] <= dense.figures[name] * (1 + 2 * ARC_SLACK) or states is draws, name


def test_vectorised_worst_case_is_the_worst_of_single_predictions():
    sc = case4()
    gains = Gains.double_root(0.8)
    states = np.concatenate([tuning.spread_states(BOX, nominal(sc), sc.controller)[0][:6],
                             BOX.draws(nominal(sc), 5, seed=3)])
    states[:, 3] = np.clip(states[:, 3], *sc.controller.u_bounds)
    w = tuning.worst_case(gains, sc.trajectory, sc.controller, states[:6], states[6:], 20.0, step=0.01)
    preds = [tuning.predict(gains, sc.trajectory, sc.controller, tuple(s), 20.0, step=0.01) for s in states]
    for name in tuning.WORST_FIGURES:
        values = [getattr(p, name) for p in preds]
        want = min(values) if name == "min_speed_m_s" else max(values)
        # The peak of e'' is refined at the grid's worst state only: equal unless two states' peaks lie
        # within a grid step's change of each other (not here); 1e-9 for the summation order.
        assert w.figures[name] == pytest.approx(want, rel=1e-9, abs=1e-12), name
        assert getattr(preds[list(map(tuple, states)).index(w.states[name])], name) == pytest.approx(want, rel=1e-9)


def test_a_single_state_worst_case_is_the_prediction():
    sc = case4()
    gains = tuning.family_gains("triple", 0.7)
    p = tuning.predict(gains, sc.trajectory, sc.controller, nominal(sc), 20.0, step=0.01)
    w = tuning.worst_case(gains, sc.trajectory, sc.controller, np.zeros((0, 4)), np.array([nominal(sc)]), 20.0,
                          step=0.01)
    for name in tuning.WORST_FIGURES:
        assert w.figures[name] == pytest.approx(getattr(p, name), rel=1e-12, abs=1e-15), name


def test_normal_confidence_box_holds_its_probability():
    spread = InitialErrorSpread("normal", x=0.05, y=0.02, theta=0.1, confidence=0.9)
    k = confidence_multiplier(0.9, 3)
    np.testing.assert_allclose(spread.half_widths(), [0.05 * k, 0.02 * k, 0.1 * k, 0.0], rtol=1e-12)
    z = np.random.default_rng(11).standard_normal((40_000, 3))
    inside = np.mean(np.all(np.abs(z) <= k, axis=1))
    # Binomial std at n = 40000, p = 0.9 is 0.0015: 4 std.
    assert inside == pytest.approx(0.9, abs=0.006)
    assert InitialErrorSpread("normal", x=0.05, samples=4).half_widths() is None      # draws only
    assert InitialErrorSpread("normal", x=0.05, samples=4).extreme_states((0, 0, 0, 1)).shape == (0, 4)


def test_extreme_states_enclose_the_heading_arc():
    spread = InitialErrorSpread(theta=1.0, u=0.2)
    states = spread.extreme_states((0.0, 0.0, 0.0, 1.0))
    # Velocities u (cos th, sin th): every velocity of the sector lies in their convex hull.
    from scipy.spatial import Delaunay

    hull = Delaunay(states[:, 3:4] * np.column_stack([np.cos(states[:, 2]), np.sin(states[:, 2])]))
    th, u = np.random.default_rng(2).uniform(-1, 1, (2, 2000)) * [[1.0], [0.2]] + [[0.0], [1.0]]
    assert np.all(hull.find_simplex(np.column_stack([u * np.cos(th), u * np.sin(th)])) >= 0)
    assert np.max(np.abs(states[:, 3])) <= 1.2 * (1 + ARC_SLACK) + 1e-12


# ------------------------------------------------------------------------------ the tuner


def test_constraints_hold_in_simulation_over_seeded_draws():
    sc = case4(a_max=1.0, wheel_speed_max=20.0)
    result = flatrack.tune(sc, initial_error=BOX, simulate=True)
    plain = flatrack.tune(sc)
    assert result.a < plain.a and result.worst is not None
    bounds = result.bounds
    checked = 0
    # Draws of the same distribution the tuner never saw (another seed).
    for state in BOX.draws(nominal(sc), 12, seed=12345):
        sim = simulated_figures(from_state(result.scenario, state))
        if sim["any_limit_active"]:
            continue
        checked += 1
        # Continuous runs follow the closed form to the integrator's tolerance (1e-6 relative is far above it).
        assert sim["peak_wheel_speed_rad_s"] <= bounds["wheel_speed_max"] * (1 + 1e-6), state
        assert sim["peak_tangential_accel_m_s2"] <= bounds["a_max"] * (1 + 1e-6), state
        assert sim["min_speed_m_s"] >= -1e-9, state
    assert checked >= 9, "most draws must run without a limit for the check to mean anything"
    # The nominal choice does not survive the distribution: some draw exceeds a bound (the test can fail).
    over = [simulated_figures(from_state(plain.scenario, s)) for s in BOX.draws(nominal(sc), 12, seed=12345)]
    assert any(o["any_limit_active"] or o["peak_wheel_speed_rad_s"] > bounds["wheel_speed_max"] for o in over)
    # The printed worst case: predicted next to simulated from the same state, where no limit binds.
    sw = result.simulated_worst["figures"]
    assert sw["peak_error_accel_m_s2"]["at_worst"] == pytest.approx(result.worst["figures"]["peak_error_accel_m_s2"],
                                                                   rel=1e-6)


def _runs_within(sc, states, bounds) -> tuple[bool, float]:
    sims = [simulated_figures(from_state(sc, s)) for s in states]
    ok = all(not r["any_limit_active"] and r["peak_wheel_speed_rad_s"] <= bounds["wheel_speed_max"]
             and r["peak_tangential_accel_m_s2"] <= bounds["a_max"] and r["min_speed_m_s"] >= 0 for r in sims)
    return ok, sims[0]["rms_error_m"]


def test_tuner_under_a_distribution_against_a_brute_force_grid():
    """The oracle: double roots on a grid, each simulated from the box's 16 vertices and seeded draws."""
    spread = InitialErrorSpread(x=0.1, y=0.1, theta=0.15, u=0.05, samples=8)
    sc = case4(a_max=1.0, wheel_speed_max=20.0)
    result = flatrack.tune(sc, initial_error=spread, simulate=True)
    x0, y0, th0, u0 = nominal(sc)
    h = spread.half_widths()
    vertices = np.array(list(itertools.product(*[(c - w, c + w) for c, w in zip((x0, y0, th0, u0), h)])))
    states = np.concatenate([[nominal(sc)], vertices, spread.draws(nominal(sc), seed=99)])
    states[:, 3] = np.clip(states[:, 3], *sc.controller.u_bounds)
    feasible, infeasible = [], 0
    for a in np.geomspace(0.2, 2.0, 16):
        ok, rms = _runs_within(with_gains(sc, Gains.double_root(float(a))), states, result.bounds)
        if ok:
            feasible.append(rms)
        else:
            infeasible += 1
    assert feasible and infeasible, "the grid must straddle the limits for the comparison to mean anything"
    # The tuner's gains are within 5 % of the grid's best RMS and pass the same simulated check.
    assert result.simulated["rms_error_m"] <= 1.05 * min(feasible)
    assert _runs_within(result.scenario, states, result.bounds)[0]


def test_the_scenario_table_and_the_python_argument_agree(tmp_path):
    path = tmp_path / "s.toml"
    text = (PAPER / "case4_cubic_polynomial_A.toml").read_text()
    path.write_text(text.replace("track_width = 0.26", "track_width = 0.26\na_max = 1.0\nwheel_speed_max = 20.0")
                    + '\n[tune.initial_error]\ndistribution = "box"\nx = 0.1\ny = 0.1\ntheta = 0.3\nu = 0.1\n'
                      'samples = 8\n')
    sc = flatrack.load_scenario(path)
    assert sc.tune.initial_error == BOX
    from_file = flatrack.tune(sc, points=25)
    given = flatrack.tune(case4(a_max=1.0, wheel_speed_max=20.0), points=25,
                          initial_error={"x": 0.1, "y": 0.1, "theta": 0.3, "u": 0.1, "samples": 8})
    assert from_file.a == given.a and from_file.worst == given.worst
    assert flatrack.tune(sc, points=25, initial_error=False).worst is None
    assert flatrack.simulate(sc).metrics["rms_error_m"] > 0            # other runs ignore the table


# ------------------------------------------------------------------------------ refusals

BAD = [
    ({"distribution": "uniform", "x": 0.1}, "tune.initial_error.distribution: must be one of box, normal"),
    ({"x": -0.1}, r"tune.initial_error.x: must be >= 0"),
    ({"theta": 4.0}, r"tune.initial_error.theta: must be <= 3.14159"),
    ({"x": 0.1, "confidence": 0.9}, "tune.initial_error.confidence: applies to a normal distribution"),
    ({"distribution": "normal", "x": 0.1, "confidence": 1.0}, r"tune.initial_error.confidence: must be < 1"),
    ({"distribution": "normal", "x": 0.1, "samples": 0}, "needs draws"),
    ({}, r"every spread \(x, y, theta, u\) is 0"),
    ({"x": 0.1, "samples": 100000}, r"tune.initial_error.samples: must be <= 1000"),
    ({"x": 0.1, "samples": 2.5}, r"tune.initial_error.samples: must be a whole number"),
    ({"x": 0.1, "spread": 2}, r"tune.initial_error.spread: unknown key"),
    ({"x": float("nan")}, r"tune.initial_error.x: must be finite"),
]


@pytest.mark.parametrize(("table", "match"), BAD)
def test_bad_distributions_are_refused_in_one_line(table, match):
    with pytest.raises(ScenarioError, match=match) as info:
        flatrack.tune(case4(), initial_error=table)
    assert "\n" not in str(info.value)


def test_bad_distributions_in_the_scenario_and_on_the_command_line(tmp_path, capsys):
    from flatrack.apps.cli import main

    base = (PAPER / "case4_cubic_polynomial_A.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(base + "\n[tune]\ninitial_error = 3\n")
    with pytest.raises(ScenarioError, match="tune.initial_error: must be a table"):
        flatrack.load_scenario(path)
    path.write_text(base + "\n[tune.initial_error]\nx = -1\n")
    assert main(["tune", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "tune.initial_error.x: must be >= 0" in err
    ok = tmp_path / "ok.toml"
    ok.write_text(base)
    for args, match in ((["--initial-error", "x = "], "--initial-error: not the keys of a TOML table"),
                        (["--initial-error", "x = 0.1", "--no-initial-error"], "exclude each other"),
                        (["--initial-error", 'distribution = "cube", x = 0.1'],
                         "--initial-error: tune.initial_error.distribution"),
                        (["--initial-error", "x = 0.1, " * 1000], "longer than")):
        assert main(["tune", str(ok), "--no-sim", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and match in err, (args, err)
    with pytest.raises(FlatrackError, match="initial_error: give an InitialErrorSpread"):
        flatrack.tune(case4(), initial_error=[0.1])


def test_cli_prints_the_worst_case_beside_simulated_runs(tmp_path, capsys):
    import json

    from flatrack.apps.cli import main

    path = tmp_path / "s.toml"
    text = (PAPER / "case4_cubic_polynomial_A.toml").read_text()
    path.write_text(text.replace("track_width = 0.26", "track_width = 0.26\na_max = 1.0\nwheel_speed_max = 20.0"))
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--no-plots", "--points", "25",
                 "--initial-error", 'x = 0.1, y = 0.1, theta = 0.3, u = 0.1, samples = 8']) == 0
    printed = capsys.readouterr().out
    assert "worst case over the box initial error" in printed and "draws: sim" in printed
    data = json.loads((out / "tune.json").read_text())
    assert data["initial_error"]["theta"] == 0.3 and data["worst_case"]["extreme_count"] == 40
    assert data["simulated_worst_case"]["draws"] == 4


def test_the_example_scenario_tunes_for_its_box():
    """examples/scenarios/tune_initial_error.toml (docs/tuning.md): the box costs speed against the nominal start."""
    path = Path(__file__).resolve().parents[1] / "examples" / "scenarios" / "tune_initial_error.toml"
    sc = flatrack.load_scenario(path)
    spread_choice = flatrack.tune(sc, points=25)
    nominal_choice = flatrack.tune(sc, points=25, initial_error=False)
    assert spread_choice.binding == nominal_choice.binding == "wheel_speed_max"
    assert spread_choice.a < nominal_choice.a
    assert spread_choice.worst["figures"]["peak_wheel_speed_rad_s"] <= spread_choice.bounds["wheel_speed_max"]
