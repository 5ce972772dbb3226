"""Bad scenario files: one clear ScenarioError naming the file and the dotted key; CLI exit 2.

The corpus lives in ``tests/data/bad_scenarios/``; :data:`EXPECTED_KEYS` says,
for every file there, which dotted key the error must name ("" = the whole
file, for unreadable or invalid TOML) and a word the message must contain.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import flatrack
from flatrack import FlatrackError, ScenarioError

CORPUS = Path(__file__).parent / "data" / "bad_scenarios"

#: file name -> (dotted key, text the message must contain)
EXPECTED_KEYS = {
    "unknown_top_key.toml": ("colour", "unknown key"),
    "unknown_controller_key.toml": ("controller.gain_typo", "unknown key"),
    "unknown_initial_key.toml": ("robot.initial.z", "unknown key"),
    "wrong_type_duration.toml": ("simulation.duration", "must be a number"),
    "wrong_type_coefficient.toml": ("trajectory.x[1]", "finite number"),
    "nan_radius.toml": ("trajectory.radius", "finite"),
    "inf_initial_state.toml": ("robot.initial.x", "finite"),
    "negative_radius.toml": ("trajectory.radius", "> 0"),
    "zero_wheel_radius.toml": ("robot.wheel_radius", "> 0"),
    "missing_robot_geometry.toml": ("robot.wheel_radius", "is required"),
    "estimated_velocity_without_estimator.toml": ("controller.velocity", "needs an estimator"),
    "negative_speed_limit.toml": ("robot.v_max", "> 0"),
    "bad_expression.toml": ("trajectory.x", "syntax"),
    "unsafe_expression.toml": ("trajectory.y", "not allowed"),
    "unknown_name_expression.toml": ("trajectory.x", "unknown name 'speed'"),
    "missing_trajectory.toml": ("trajectory", "required"),
    "trajectory_not_a_table.toml": ("trajectory", "must be a table"),
    "unknown_kind.toml": ("trajectory.kind", "spiral"),
    "missing_csv.toml": ("trajectory.file", "cannot read"),
    "bad_csv_header.toml": ("trajectory.file", "header"),
    "invalid_toml.toml": ("", "not valid TOML"),
    "not_utf8.toml": ("", "cannot read"),
    "non_hurwitz_gains.toml": ("controller.kp", "Criterion 1"),
    "non_conjugate_poles.toml": ("controller.poles", "conjugate"),
    "both_a_and_kp.toml": ("controller.a", "exactly one"),
    "missing_gains.toml": ("controller.a", "exactly one"),
    "bad_direction.toml": ("controller.direction", "sideways"),
    "negative_eps.toml": ("controller.eps", "> 0"),
    "duration_beyond_waypoints.toml": ("simulation.duration", "defined on [0, 10] s"),
    "bad_waypoint.toml": ("trajectory.points[1]", "[x, y]"),
    "bad_mode.toml": ("simulation.mode", "fast"),
    "zero_rate.toml": ("simulation.rate_hz", "> 0"),
    "fractional_substeps.toml": ("simulation.substeps", "whole number"),
    "negative_settling_band.toml": ("metrics.settling_band", "> 0"),
    "negative_double_root.toml": ("controller.a", "must be > 0, got -1.2"),
    "wrong_type_kp.toml": ("controller.kp", "must be a number"),
    "pd_with_integral_gain.toml": ("controller.type", "is pd"),
    "pid_without_integral_gain.toml": ("controller.type", "is pid"),
    "four_poles.toml": ("controller.poles", "2 (PD) or 3 (PID)"),
    "too_many_samples.toml": ("simulation.rate_hz", "2e6 samples"),
    "duration_beyond_csv.toml": ("simulation.duration", "defined on [0, 2] s"),
    "unknown_section.toml": ("plot", "unknown key"),
    "superellipse_with_corners.toml": ("trajectory.exponent", "must be >= 2"),
}

#: Files also run through the installed console script in a child process (each child
#: pays ~2 s of imports, so the full corpus goes through ``cli.main`` in-process instead).
SUBPROCESS_SAMPLE = ("invalid_toml.toml", "unsafe_expression.toml", "missing_csv.toml", "non_hurwitz_gains.toml")


def test_corpus_is_complete_and_large_enough():
    files = {p.name for p in CORPUS.glob("*.toml")}
    assert files == set(EXPECTED_KEYS)
    assert len(files) >= 15


@pytest.mark.parametrize("name", sorted(EXPECTED_KEYS))
def test_load_scenario_names_file_and_key(name):
    key, words = EXPECTED_KEYS[name]
    path = CORPUS / name
    with pytest.raises(ScenarioError) as info:
        flatrack.load_scenario(path)
    err = info.value
    assert isinstance(err, FlatrackError)
    assert err.source == str(path)
    assert err.key == key
    text = str(err)
    assert text.startswith(f"{path}: {key}: " if key else f"{path}: ")
    assert words in text
    assert "\n" not in text


def test_missing_scenario_file(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ScenarioError, match="absent.toml: file not found"):
        flatrack.load_scenario(path)


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        flatrack.load_scenario(tmp_path)


def test_in_memory_scenarios_report_dict_source():
    with pytest.raises(ScenarioError) as info:
        flatrack.scenario_from_dict({"trajectory": {"kind": "circle", "radius": 1.0, "speed": 1.0},
                                     "robot": {"preset": "paper_cases"}, "controller": {"a": -1.0}})
    assert str(info.value) == "<dict>: controller.a: must be > 0, got -1"


def test_unsafe_expression_is_not_executed(tmp_path, capfd):
    with pytest.raises(ScenarioError):
        flatrack.load_scenario(CORPUS / "unsafe_expression.toml")
    assert "owned" not in capfd.readouterr().out


def check_cli_error(name: str, status: int, out: str, err: str, out_dir: Path) -> None:
    key, words = EXPECTED_KEYS[name]
    lines = err.splitlines()
    assert status == 2, (name, status, err)
    assert len(lines) == 1, (name, err)
    assert "Traceback" not in err and "Traceback" not in out, name
    assert lines[0].startswith("flatrack: error: "), (name, lines[0])
    assert str(CORPUS / name) in lines[0], (name, lines[0])
    if key:
        assert f": {key}: " in lines[0], (name, lines[0])
    assert words in lines[0], (name, lines[0])
    assert "owned" not in out
    assert not (out_dir / "metrics.json").exists()


@pytest.mark.parametrize("name", sorted(EXPECTED_KEYS))
def test_cli_main_returns_2_with_one_line(name, tmp_path, capsys):
    cli = pytest.importorskip("flatrack.apps.cli")
    status = cli.main(["run", str(CORPUS / name), "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    check_cli_error(name, status, captured.out, captured.err, tmp_path / "out")


def test_console_script_exits_2_with_one_line_and_no_traceback(tmp_path):
    pytest.importorskip("flatrack.apps.cli")
    exe = Path(sys.executable).parent / "flatrack"
    if not exe.exists():
        pytest.skip("the flatrack console script is not installed next to this interpreter")
    # Start the runs at once: the import cost is paid in parallel.
    procs = {name: subprocess.Popen([str(exe), "run", str(CORPUS / name), "--out", str(tmp_path / name)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in SUBPROCESS_SAMPLE}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        check_cli_error(name, proc.returncode, out, err, tmp_path / name)
