"""`[trajectory] kind = "path"`: scenario files (inline points or a CSV file), the tracker on the timed
path (Python and C), and bad input through the command line (one line, exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import flatrack
from flatrack.apps import cli
from flatrack.core.limits import MAX_PLAN_POSES
from flatrack.errors import ScenarioError

pytest.importorskip("toppra")

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "scenarios" / "path_turtlebot3.toml"

POINTS = "[[0.0, 0.0], [0.5, 0.0], [1.0, 0.3], [1.3, 0.8], [1.3, 1.4]]"


def scenario_text(trajectory: str, robot: str | None = None,
                  simulation: str = 'mode = "sampled"\nrate_hz = 50.0') -> str:
    robot = robot or 'preset = "turtlebot3_burger"\na_max = 0.5\ninitial = { x = 0.0, y = 0.0, theta = 0.0, u = 0.0 }'
    return (f'name = "path"\n[trajectory]\nkind = "path"\n{trajectory}\n[robot]\n{robot}\n[controller]\na = 1.5\n'
            f"[simulation]\n{simulation}\n")


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_inline_points_give_a_timed_reference_under_the_preset_limits(tmp_path):
    scenario = flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {POINTS}\nlimit_fraction = 0.8")))
    traj = scenario.trajectory
    assert traj.spec["kind"] == "path" and traj.spec["limit_fraction"] == 0.8
    # The preset's limits (with [robot] a_max) are the ones the path is timed under.
    preset = flatrack.Limits.preset("turtlebot3_burger")
    assert scenario.controller.limits.v_max == preset.v_max and scenario.controller.limits.a_max == 0.5
    assert max(traj.info["ratios"].values()) <= 1.0 + 1e-12
    # Without [simulation] duration the run is the whole path, rest to rest, to its last sample time.
    assert traj.t_span[1] - 0.02 < scenario.simulation.duration <= traj.t_span[1]
    assert round(scenario.simulation.duration * 50.0) / 50.0 <= traj.t_span[1]


def test_csv_file_gives_the_same_reference_as_inline_points(tmp_path):
    pts = json.loads(POINTS)
    (tmp_path / "plan.csv").write_text("heading,x,y\n" + "".join(f"0.1,{x!r},{y!r}\n" for x, y in pts))
    from_file = flatrack.load_scenario(write(tmp_path, scenario_text('file = "plan.csv"'))).trajectory
    inline = flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {POINTS}"), "b.toml")).trajectory
    assert from_file.spec["file"].endswith("plan.csv")
    # The same points: the same computation, bit for bit.
    np.testing.assert_array_equal(from_file.coeffs, inline.coeffs)
    np.testing.assert_array_equal(from_file.breaks, inline.breaks)


def test_tracker_reaches_the_reference_in_closed_loop(tmp_path):
    # Start 5 cm beside the path's start, at rest: the PD loop (a = 1.5, settling about 3 s) brings
    # the error down while the robot follows the timed path within its limits.
    robot = ('preset = "turtlebot3_burger"\na_max = 0.5\n'
             "initial = { x = 0.0, y = 0.05, theta = 0.0, u = 0.0 }")
    scenario = flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {POINTS}\nlimit_fraction = 0.8",
                                                                    robot=robot)))
    result = flatrack.simulate(scenario, backend="python")
    error = np.hypot(result.error[:, 0], result.error[:, 1])
    assert error[0] == pytest.approx(0.05, abs=1e-9)
    late = result.t > 0.6 * result.t[-1]
    assert np.max(error[late]) < 0.01                      # reached: within 1 cm for the last 40 %
    limits = scenario.controller.limits
    assert np.max(np.abs(result.commands["v"])) <= limits.v_max + 1e-12
    wheels = np.maximum(np.abs(result.commands["wheel_left"]), np.abs(result.commands["wheel_right"]))
    assert np.max(wheels) <= limits.wheel_speed_max * (1 + 1e-12)


def test_python_and_c_runs_agree_on_a_path(tmp_path):
    from flatrack.simulation.backend_c import available, simulate_c
    from flatrack.simulation.sampled import simulate_sampled

    if not available():
        pytest.skip("C extension not built")
    scenario = flatrack.load_scenario(EXAMPLE)
    c, py = simulate_c(scenario), simulate_sampled(scenario)
    assert c.info["reference"] == "native"                  # the piecewise cubic of the C core
    # The same law on the same reference, step for step: rounding only (test_c_backend's 1e-9).
    assert c.state.shape == py.state.shape
    for a, b in ((c.state, py.state), (c.reference, py.reference)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * (1 + np.max(np.abs(b))))
    for name in ("v", "omega", "wheel_left", "wheel_right"):
        np.testing.assert_allclose(c.commands[name], py.commands[name], rtol=0, atol=1e-9, err_msg=name)


def test_example_scenario_runs_through_the_cli_with_the_c_backend(tmp_path, capsys):
    status = cli.main(["run", str(EXAMPLE), "--out", str(tmp_path / "out"), "--no-plots", "--backend", "c"])
    assert status == 0, capsys.readouterr().err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["info"]["backend"] == "c" and metrics["max_deviation_m"] < 0.01


@pytest.mark.parametrize("trajectory, robot, words", [
    ("points = [[0.0, 0.0]]", None, "trajectory.points: must be a list of at least two"),
    ("points = [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]", None, "points 0 and 1 coincide"),
    ("points = [[0.0, 0.0], [nan, 1.0]]", None, "trajectory.points[1]: must be [x, y] or [x, y, heading]"),
    ("points = [[0.0, 0.0], [1.0, 0.0, 0.3]]", None, "trajectory.points[1]"),
    ("points = [[0.0, 0.0], [1.0, 0.0]]\nfile = \"p.csv\"", None, "give exactly one of points"),
    ("file = \"missing.csv\"", None, "trajectory.file"),
    ("points = [[0.0, 0.0], [1.0, 0.0]]\nlimit_fraction = 1.5", None, "trajectory.limit_fraction"),
    ("points = [[0.0, 0.0], [1.0, 0.0]]\nheadings = \"tangent\"", None, "trajectory.headings"),
    ("points = [[0.0, 0.0], [1.0, 0.0]]\nspeed = 1.0", None, "trajectory.speed"),
    # The TurtleBot3 preset publishes no tangential acceleration limit: a timing needs one.
    ("points = [[0.0, 0.0], [1.0, 0.0]]", 'preset = "turtlebot3_burger"', "a_max is inf"),
    ("points = [[0.0, 0.0], [1.0, 0.0]]", "wheel_radius = 0.05\ntrack_width = 0.3\na_max = 1.0", "both inf"),
])
def test_bad_path_scenarios_are_one_line_exit_2(tmp_path, capsys, trajectory, robot, words):
    path = write(tmp_path, scenario_text(trajectory, robot=robot))
    status = cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert words in lines[0], lines[0]
    assert lines[0].startswith(f"flatrack: error: {path}: trajectory")


def test_huge_point_counts_are_refused_before_any_work(tmp_path):
    many = "[" + ", ".join(f"[{k}.0, 0.0]" for k in range(MAX_PLAN_POSES + 1)) + "]"
    with pytest.raises(ScenarioError, match="trajectory.points: has 100001 points, more than the cap of 1e5"):
        flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {many}")))
    rows = "x,y\n" + "".join(f"{k},0\n" for k in range(MAX_PLAN_POSES + 1))
    (tmp_path / "big.csv").write_text(rows)
    with pytest.raises(ScenarioError, match="trajectory.file: .*more than 100000 rows"):
        flatrack.load_scenario(write(tmp_path, scenario_text('file = "big.csv"')))


def test_nan_in_a_csv_path_is_one_line(tmp_path):
    (tmp_path / "nan.csv").write_text("x,y\n0,0\nnan,1\n")
    with pytest.raises(ScenarioError, match="s.toml: trajectory: from_path: point 1 is not finite"):
        flatrack.load_scenario(write(tmp_path, scenario_text('file = "nan.csv"')))


def test_duration_beyond_the_path_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="simulation.duration: the reference is defined on"):
        flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {POINTS}",
                                                             simulation="duration = 1000.0")))


def test_compare_runs_a_path_scenario_in_c(tmp_path):
    # About 20 s: `flatrack compare` in a child process starts a one-worker Dask cluster.
    from test_compare_cli import run_cli

    (tmp_path / "path.toml").write_text(scenario_text(f"points = {POINTS}"))
    suite = tmp_path / "suite.toml"
    suite.write_text('name = "paths"\nscenarios = ["path.toml"]\nseeds = 1\ncontrollers = ["flatness", "ramsete"]\n')
    done = run_cli("compare", str(suite), "--out", str(tmp_path / "out"), "--workers", "1", "--no-progress",
                   "--backend", "c", "--no-plots")
    assert done.returncode == 0, done.stderr
    assert "2 of 2 runs ran in C" in done.stderr


def test_tolerance_key_reaches_the_timing(tmp_path):
    scenario = flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {POINTS}\ntolerance = 0.02")))
    assert scenario.trajectory.spec["tolerance"] == 0.02
    assert scenario.trajectory.info["boundary"] == "smoothing within 0.02 m"
    with pytest.raises(ScenarioError, match="trajectory.tolerance"):
        flatrack.load_scenario(write(tmp_path, scenario_text(f"points = {POINTS}\ntolerance = -1.0"), "b.toml"))


def test_without_toppra_a_path_scenario_is_one_line_naming_the_extra(tmp_path):
    from test_extras import one_error_line, run_cli

    path = write(tmp_path, scenario_text(f"points = {POINTS}"))
    out = tmp_path / "out"
    proc = run_cli(["run", path, "--out", out, "--no-plots"], blocked=("toppra",))
    assert one_error_line(proc, "run", "path") == ("flatrack run: error: [trajectory] kind = \"path\" needs "
                                                  "TOPP-RA: pip install 'flatrack[path]'")
    assert not out.exists() or not any(out.iterdir())


def test_without_toppra_from_path_raises_missing_extra():
    from test_extras import run_python

    proc = run_python("""
        from flatrack import DifferentialDrive, Limits, MissingExtraError, trajectories
        try:
            trajectories.from_path([[0, 0], [1, 0]], DifferentialDrive.preset("turtlebot3_burger"),
                                   Limits(v_max=0.2, a_max=0.5))
        except MissingExtraError as exc:
            print(exc)
    """, blocked=("toppra",))
    assert proc.stdout.strip() == "trajectories.from_path needs TOPP-RA: pip install 'flatrack[path]'", proc.stderr
