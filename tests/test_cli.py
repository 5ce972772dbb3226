"""The command line: interface files of `flatrack run`, help texts, exit codes."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from flatrack.apps.cli import main
from flatrack.core.metrics import METRIC_KEYS
from flatrack.apps.report import paper_scenario_path

#: Keys and columns other tools rely on (issue contract); must never disappear.
REQUIRED_METRICS = ("max_deviation_m", "settling_time_s", "settling_band_m", "steady_state_mean_error_m",
                    "rms_error_m", "iae_m_s", "final_error_m", "closed_form_max_abs_diff_m",
                    "peak_radial_accel_m_s2", "mean_radial_accel_m_s2", "time_saturated_s",
                    "time_near_singular_s")
REQUIRED_COLUMNS = ("t", "x", "y", "theta", "u", "x_ref", "y_ref", "e_x", "e_y", "v", "omega",
                    "wheel_left", "wheel_right")
FLATRACK = [sys.executable, "-m", "flatrack.apps.cli"]


def test_run_writes_the_interface_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(paper_scenario_path("case4_cubic_polynomial_A.toml")), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "max deviation" in printed and "metrics.json" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(REQUIRED_METRICS) <= set(metrics)
    assert set(METRIC_KEYS) <= set(metrics)
    assert metrics["closed_form_max_abs_diff_m"] < 1e-8
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert set(REQUIRED_COLUMNS) <= set(rows[0])
    assert len(rows) == 2001  # 20 s at the 100 Hz output grid, both ends included
    for row in rows[::200]:
        # e = p - p_ref, written to full precision
        assert float(row["e_x"]) == pytest.approx(float(row["x"]) - float(row["x_ref"]), abs=1e-12)
        assert float(row["e_y"]) == pytest.approx(float(row["y"]) - float(row["y_ref"]), abs=1e-12)
    final = math.hypot(float(rows[-1]["e_x"]), float(rows[-1]["e_y"]))
    assert final == pytest.approx(metrics["final_error_m"], rel=1e-9)
    for name in ("path.png", "error.png", "speed_heading.png"):
        assert (out / name).stat().st_size > 1000


def test_run_wheel_speeds_are_consistent_with_v_and_omega(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(paper_scenario_path("case6_circle_A.toml")), "--out", str(out), "-q",
                 "--no-plots"]) == 0
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    r, d = 0.05, 0.26  # the scenario's wheel radius and track width, m
    for row in rows[::97]:
        v, w = float(row["v"]), float(row["omega"])
        assert float(row["wheel_left"]) == pytest.approx((v - w * d / 2) / r, rel=1e-12, abs=1e-12)
        assert float(row["wheel_right"]) == pytest.approx((v + w * d / 2) / r, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("command", [[], ["run"], ["paper"]])
def test_help_is_complete(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main(command + ["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "usage:" in text
    if command == ["run"]:
        assert "--out" in text and "--backend" in text
    if command == ["paper"]:
        assert "--out" in text and "--case" in text


def test_no_command_prints_help_and_exits_2(capsys):
    assert main([]) == 2
    assert "usage:" in capsys.readouterr().out


def test_missing_file_is_one_line_exit_2(tmp_path):
    proc = subprocess.run(FLATRACK + ["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope.toml" in lines[0] and "not found" in lines[0]
    assert "Traceback" not in proc.stderr


def test_usage_error_is_one_line_exit_2(tmp_path):
    proc = subprocess.run(FLATRACK + ["run", "x.toml"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "--out" in proc.stderr and "Traceback" not in proc.stderr


def test_bad_input_keeps_earlier_outputs(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("earlier result")
    bad = tmp_path / "bad.toml"
    bad.write_text('[trajectory]\nkind = "circle"\nradius = -1.0\nspeed = 1.0\n[controller]\na = 1.0\n[robot]\nwheel_radius = 0.05\ntrack_width = 0.26\n')
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert (out / "keep.txt").read_text() == "earlier result"


def test_paper_single_case(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path), "--case", "4", "--no-sensors"]) == 0
    progress = capsys.readouterr().out
    assert "case 4" in progress and "report written" in progress
    report = (tmp_path / "report.md").read_text()
    assert "## Case 4: Cubic polynomial" in report
    assert "**FAIL**" not in report and report.count("**pass**") == 2
    assert "paper's claim" in report
    for line in report.splitlines():
        if line.startswith("![") and "](" in line:
            assert (tmp_path / line.split("](")[1].rstrip(")")).exists()


def test_paper_workers_reach_the_report(tmp_path, monkeypatch):
    # --workers N is the report's worker processes (1: every section in this process).
    from flatrack.apps import report

    seen = []
    real = report.run_tasks
    monkeypatch.setattr(report, "run_tasks", lambda tasks, say, workers=None: seen.append(workers)
                        or real(tasks, say, workers))
    assert main(["paper", "--out", str(tmp_path), "--case", "1", "--case", "4", "--no-sensors", "-q",
                 "--workers", "1"]) == 0
    assert seen == [1] and (tmp_path / "report.md").is_file()
