"""The Pareto mode of `flatrack compare`: the front, who wins where, dominance, gain families, the sweep cap."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flatrack
from flatrack.apps.compare import ParetoSpec, compare_from_dict, load_compare, scaled_options
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig
from flatrack.core.metrics import pareto_front
from flatrack.core.robot import DifferentialDrive
from flatrack.errors import ScenarioError
from flatrack.simulation.scenario import InitialState, Scenario, SimulationSettings

pytest.importorskip("pandas")
from flatrack.apps.compare_report import dominates, lowest_error_segments  # noqa: E402


def test_pareto_front_of_synthetic_points_is_the_known_front():
    rng = np.random.default_rng(7)
    # A known front on the curve error = 1 / cost, and points strictly above it (dominated).
    cost_f = np.geomspace(0.1, 10.0, 12)
    err_f = 1.0 / cost_f
    # Dominated points: each one costs more and errs more than front point k.
    k = rng.integers(0, 12, 200)
    cost_d, err_d = cost_f[k] * rng.uniform(1.0, 1.5, 200), err_f[k] * rng.uniform(1.0001, 2.0, 200)
    cost = np.concatenate([cost_d, cost_f, [np.nan, 0.05], cost_f[:3]])
    err = np.concatenate([err_d, err_f, [0.01, np.inf], err_f[:3]])   # non-finite and duplicate points
    perm = rng.permutation(len(cost))
    got = pareto_front(cost[perm], err[perm])
    front = sorted(zip(cost[perm][got], err[perm][got]))
    assert len(got) == 12
    np.testing.assert_array_equal(np.array(front), np.column_stack([cost_f, err_f]))
    assert np.all(np.diff(cost[perm][got]) > 0) and np.all(np.diff(err[perm][got]) < 0)
    # Equal points: the first is kept, once.
    assert pareto_front([1.0, 1.0, 2.0], [1.0, 1.0, 0.5]).tolist() == [0, 2]
    # Equal cost, higher error is dominated; equal error, higher cost too.
    assert pareto_front([1.0, 1.0, 2.0], [2.0, 1.0, 1.0]).tolist() == [1]
    with pytest.raises(ValueError, match="1-D"):
        pareto_front([1.0, 2.0], [1.0])


def test_lowest_error_segments_on_known_fronts():
    fronts = {"A": [(1.0, 4.0), (4.0, 1.0)], "B": [(2.0, 2.0), (8.0, 0.5)], "C": [(3.0, 5.0)]}
    segs = lowest_error_segments(fronts)
    assert [(lo, hi, f) for lo, hi, f, _, _ in segs] == [(1.0, 2.0, "A"), (2.0, 4.0, "B"), (4.0, 8.0, "A"),
                                                          (8.0, math.inf, "B")]
    assert [(e0, e1) for *_, e0, e1 in segs] == [(4.0, 4.0), (2.0, 2.0), (1.0, 1.0), (0.5, 0.5)]
    # One front better everywhere: one open segment, its error falling along it.
    segs = lowest_error_segments({"A": [(1.0, 3.0), (2.0, 1.0)], "B": [(1.5, 3.5)]})
    assert segs == [(1.0, math.inf, "A", 3.0, 1.0)]
    assert lowest_error_segments({}) == []
    # Fronts within 2 % of each other are a tie: the leader keeps it (rtol); strictly, B leads in between.
    close = {"A": [(1.0, 1.0), (3.0, 0.5)], "B": [(2.0, 0.99)]}
    assert [f for _, _, f, _, _ in lowest_error_segments(close)] == ["A"]
    assert [f for _, _, f, _, _ in lowest_error_segments(close, rtol=0.0)] == ["A", "B", "A"]


def test_dominance_of_fronts():
    a = [(1.0, 2.0), (2.0, 1.0)]
    assert dominates(a, [(1.5, 2.5), (3.0, 1.0)])
    assert not dominates([(1.5, 2.5), (3.0, 1.0)], a)
    assert not dominates(a, [(0.5, 3.0), (3.0, 1.0)])       # b is cheaper somewhere: no domination
    assert not dominates(a, list(reversed(a)))               # the same front
    assert dominates(a, [(2.0, 1.0)])                        # a point matched by one of a's and beaten by none


def _config(gains=Gains(kp=0.36, kd=1.2)):
    return ControllerConfig(gains, DifferentialDrive(0.05, 0.26))


def test_scaled_options_scale_every_law_s_bandwidth():
    cfg = _config()
    assert scaled_options("kanayama", {"k_x": 5.0}, cfg, 1.0) == {"k_x": 5.0}
    k = scaled_options("kanayama", {"k_x": 5.0}, cfg, 2.0)
    assert k == {"k_x": 10.0, "k_y": 256.0, "k_th": 32.0}
    assert scaled_options("ramsete", {}, cfg, 3.0) == {"b": 18.0}          # zeta kept at its default
    assert scaled_options("ltv_lqr", {}, cfg, 2.0)["q_tolerances"] == (0.03125, 0.0625, 1.0)
    pp = scaled_options("pure_pursuit", {}, cfg, 2.0)
    assert pp["min_lookahead"] == 0.15 and pp["max_lookahead"] == 0.45 and pp["k_along"] == 2.0
    assert scaled_options("mppi", {}, cfg, 2.0)["q"] == (4.0, 4.0, 2.0)
    assert scaled_options("flatness", {"a": 1.6}, cfg, 0.5) == {"a": 0.8}
    # From the scenario's gains: the poles of s^2 + kd s + kp times the scale (relative 1e-12:
    # np.roots of a quadratic is accurate to a few ulp).
    f = scaled_options("flatness", {}, cfg, 2.5)
    poles = np.sort(np.roots([1.0, f["kd"], f["kp"]]).real)
    np.testing.assert_allclose(poles, 2.5 * np.sort(np.roots([1.0, 1.2, 0.36]).real), rtol=1e-12)
    pid = scaled_options("flatness", {}, _config(Gains.triple_root(1.0)), 2.0)
    assert (pid["kp"], pid["kd"], pid["ki"]) == (12.0, 6.0, 8.0)
    with pytest.raises(ValueError, match="scale"):
        scaled_options("kanayama", {}, cfg, 0.0)


def test_pareto_spec_scales_include_the_defaults():
    spec = ParetoSpec()
    s = spec.scales()
    assert len(s) == 17 and math.isclose(s[0], 0.25) and math.isclose(s[-1], 4.0)
    assert sum(math.isclose(x, 1.0, rel_tol=1e-12) for x in s) == 1


def test_costly_controllers_get_coarser_fronts():
    spec = ParetoSpec()
    np.testing.assert_allclose(spec.scales_of("mppi"), [0.25, 0.5, 1.0, 2.0, 4.0], rtol=1e-12)
    np.testing.assert_array_equal(spec.scales_of("nmpc"), spec.scales_of("mppi"))
    np.testing.assert_array_equal(spec.scales_of("kanayama"), spec.scales())
    # fewer points than the coarse count: every point; an even count keeps both ends
    np.testing.assert_array_equal(ParetoSpec(points=3).scales_of("mppi"), ParetoSpec(points=3).scales())
    even = ParetoSpec(points=8).scales_of("nmpc")
    assert len(even) == 5 and even[0] == 0.25 and math.isclose(even[-1], 4.0)
    # the paper suite with every controller: 7 closed-form families of 17 points, NMPC and MPPI of 5
    plan = load_compare("paper")
    plan.pareto = spec
    by_family = {}
    for e in plan.family_entries:
        by_family[e.family] = by_family.get(e.family, 0) + 1
    assert by_family["mppi"] == by_family["nmpc"] == 4 and by_family["ltv_lqr"] == 16
    assert spec.runs(plan) == 6 * (7 * 17 + 2 * 5)


def _scenario(name="pareto circle", duration=2.0):
    traj = tr.circle((0.0, 0.0), 2.0, 1.0, -math.pi / 2)
    cfg = ControllerConfig(Gains.double_root(1.0), DifferentialDrive(0.05, 0.26))
    return Scenario(name, traj, InitialState(0.05, -2.1, 0.0, 1.0), cfg, SimulationSettings(duration=duration))


def _file(tmp_path, pareto: str) -> dict:
    from flatrack.io.tables import read_toml

    path = tmp_path / "s.toml"
    path.write_text('name = "s"\n[trajectory]\nkind = "circle"\ncenter = [0.0, 0.0]\nradius = 2.0\nspeed = 1.0\n'
                    'phase = -1.5707963267948966\n[robot]\ninitial = { x = 0.0, y = -2.1, theta = 0.0, u = 1.0 }\n'
                    'wheel_radius = 0.05\ntrack_width = 0.26\n[controller]\na = 1.0\n[simulation]\nduration = 1.0\n')
    cmp = tmp_path / "c.toml"
    cmp.write_text('scenarios = ["s.toml"]\ncontrollers = ["flatness", "kanayama"]\n' + pareto)
    return read_toml(cmp)


def test_pareto_table_is_checked(tmp_path):
    data = _file(tmp_path, "[pareto]\npoints = 5\ncontrollers = [\"kanayama\"]\n")
    plan = compare_from_dict(data, "c.toml", tmp_path)
    assert plan.pareto.points == 5 and [e.family for e in plan.family_entries] == ["kanayama"] * 4
    for bad, key in (("points = 0", "pareto.points"), ("controllers = [\"nmpc\"]", "pareto.controllers"),
                     ("min_scale = 2.0\nmax_scale = 1.0", "pareto.max_scale"), ("colour = 1", "pareto.colour")):
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            compare_from_dict(_file(tmp_path, "[pareto]\n" + bad + "\n"), "c.toml", tmp_path)


def test_pareto_runs_are_checked_against_the_sweep_cap_before_work(tmp_path, monkeypatch):
    import flatrack.core.limits as limits

    data = _file(tmp_path, "[pareto]\npoints = 9\n")
    monkeypatch.setattr(limits, "MAX_SWEEP_RUNS", 17)          # 1 scenario x (2 + 2 x 8) controllers = 18 runs
    with pytest.raises(ScenarioError, match=r"pareto\.points.*18 runs, over the cap of 17"):
        compare_from_dict(data, "c.toml", tmp_path)
    monkeypatch.setattr(limits, "MAX_SWEEP_RUNS", 18)
    assert compare_from_dict(data, "c.toml", tmp_path).pareto.runs(compare_from_dict(data, "c.toml", tmp_path)) == 18


def test_pareto_mode_end_to_end(tmp_path):
    pytest.importorskip("matplotlib")
    out = flatrack.compare(_scenario(), ["flatness", "kanayama", "ltv_lqr"], out=tmp_path / "out",
                           processes=False, workers=1, pareto={"points": 3, "min_scale": 0.5, "max_scale": 2.0})
    table = out.table
    assert out.done == 9 and (table["status"] == "ok").all()
    assert sorted(table.loc[table["family"] == "kanayama", "scale"]) == [0.5, 1.0, 2.0]
    assert {"correction_effort_m2_s3", "peak_accel_m_s2", "share_wheel_limited"} <= set(table.columns)
    # A faster Kanayama law spends more correction effort on the same initial error.
    k = table[table["family"] == "kanayama"].set_index("scale")
    assert k.loc[2.0, "correction_effort_m2_s3"] > k.loc[1.0, "correction_effort_m2_s3"] \
        > k.loc[0.5, "correction_effort_m2_s3"]
    md = out.report.read_text()
    assert "## Pareto fronts" in md and "Lowest error at each correction effort" in md
    assert (tmp_path / "out" / "pareto_pareto_circle.png").is_file()
    # The default-gain table is one view: its rows are the scale-1 points only.
    head = md[md.index("## pareto circle"):md.index("## All scenarios")]
    assert "@x" not in head and "| kanayama |" in head


def test_cli_pareto_errors_are_one_line(tmp_path, capsys):
    from flatrack.apps.cli import main

    _file(tmp_path, '[pareto]\ncontrollers = ["nope"]\n')
    assert main(["compare", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pareto.controllers" in err and "'nope'" in err


def test_cli_pareto_flag_runs_the_default_family(tmp_path, capsys):
    from flatrack.apps.cli import main

    _file(tmp_path, "")
    (tmp_path / "c.toml").write_text('scenarios = ["s.toml"]\ncontrollers = ["flatness"]\nplots = false\n')
    assert main(["compare", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out"), "--pareto", "--workers", "1",
                 "--no-progress"]) == 0
    assert "17 controllers (Pareto mode: 17 gain scalings from 0.25 to 4)" in capsys.readouterr().err
    md = (tmp_path / "out" / "comparison.md").read_text()
    assert "## Pareto fronts" in md and "Each controller over 17 scalings" in md
