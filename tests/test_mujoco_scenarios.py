"""``[plant]`` in scenario files: every simulation path, the user's own MJCF, one-line errors."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# Through the plant module, which picks the offscreen OpenGL platform before MuJoCo loads.
pytest.importorskip("flatrack.simulation.mujoco_plant")

from flatrack.api import load_scenario, simulate  # noqa: E402
from flatrack.errors import FlatrackError, ScenarioError  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "scenarios"
SRC = ROOT / "src"

BASE = """
name = "circle"
[trajectory]
kind = "circle"
center = [0.0, 0.5]
radius = 0.5
speed = 0.15
phase = -1.5707963267948966
[robot]
initial = {{ x = 0.0, y = -0.1, theta = 0.0, u = 0.15 }}
{robot}
[controller]
a = 1.0
[simulation]
duration = {duration}
rate_hz = 100.0
{simulation}
{extra}
[plant]
{plant}
"""

SHIPPED = 'kind = "mujoco"\nrobot = "turtlebot3_burger"'

ROBOT_XML = """<mujoco>
  <option {option}/>
  <worldbody>
    <body name="base" pos="0 0 0.04">
      <{base_joint}/>
      <geom type="box" size="0.1 0.08 0.03" pos="-0.05 0 0.03" mass="2"/>
      <geom type="sphere" pos="-0.12 0 -0.03" size="0.01" mass="0" priority="1" friction="0.01 0 0"/>
      <body name="lw" pos="0 0.1 0"><joint name="lj" type="{joint_type}" axis="0 1 0"/>
        <geom type="sphere" size="0.04" mass="0.1"/></body>
      <body name="rw" pos="0 -0.1 0"><joint name="rj" type="hinge" axis="0 1 0"/>
        <geom type="sphere" size="0.04" mass="0.1"/></body>
    </body>
  </worldbody>
  <actuator>
    <{left_kind} name="la" joint="lj" {left_gain}/>
    <velocity name="ra" joint="rj" kv="0.5"/>
  </actuator>
</mujoco>
"""

OWN = """kind = "mujoco"
model = "robot.xml"
base = "base"
left_joint = "lj"
right_joint = "rj"
left_actuator = "la"
right_actuator = "ra"
"""


def _write(tmp_path, plant=SHIPPED, duration=3.0, simulation="", extra="", robot='preset = "turtlebot3_burger"',
           **xml):
    parts = {"base_joint": "freejoint", "joint_type": "hinge", "left_kind": "velocity", "left_gain": 'kv="0.5"',
             "option": 'timestep="0.001" integrator="implicitfast"'}
    parts.update(xml)
    (tmp_path / "robot.xml").write_text(ROBOT_XML.format(**parts))
    path = tmp_path / "scenario.toml"
    path.write_text(BASE.format(duration=duration, simulation=simulation, extra=extra, plant=plant, robot=robot))
    return path


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.run([sys.executable, "-m", "flatrack.apps.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=120)


@pytest.mark.parametrize("plant,xml,key,words", [
    (OWN.replace("robot.xml", "missing.xml"), {}, "plant.model", "file not found"),
    (OWN, {"base_joint": "nojoint"}, "plant.model", "not a valid MJCF"),
    (OWN.replace('base = "base"', 'base = "chassis"'), {}, "plant.base", "no body 'chassis'"),
    (OWN.replace('left_joint = "lj"', 'left_joint = "lj2"'), {}, "plant.left_joint", "no joint 'lj2'"),
    (OWN, {"joint_type": "slide"}, "plant.left_joint", "not a hinge"),
    (OWN, {"left_kind": "motor", "left_gain": 'gear="1"'}, "plant.left_actuator", "not a wheel-speed servo"),
    (OWN.replace('right_actuator = "ra"', 'right_actuator = "la"'), {}, "plant.right_actuator", "does not drive"),
    (OWN, {"base_joint": "joint type='hinge' axis='0 0 1'"}, "plant.base", "no free joint"),
    (SHIPPED + '\nbase = "x"', {}, "plant.base", "names its own elements"),
    ('kind = "mujoco"', {}, "plant.robot", "give exactly one"),
    (SHIPPED + "\ntimestep = 0.003", {}, "plant.timestep", "whole number"),
])
def test_bad_model_or_name_is_one_error_naming_the_key(tmp_path, plant, xml, key, words):
    path = _write(tmp_path, plant, **xml)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    text = str(info.value)
    assert "\n" not in text
    assert key in text and words in text and "scenario.toml" in text


@pytest.mark.parametrize("plant,xml", [(OWN, {"joint_type": "slide"}),
                                       (OWN.replace("robot.xml", "missing.xml"), {})])
def test_bad_model_is_one_line_exit_2_from_the_cli(tmp_path, plant, xml):
    path = _write(tmp_path, plant, **xml)
    proc = _cli("run", path, "--out", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flatrack: error:") and "plant." in lines[0], proc.stderr


def test_continuous_mode_and_c_backend_are_refused(tmp_path):
    path = _write(tmp_path, simulation='mode = "continuous"')
    with pytest.raises(ScenarioError, match="simulation.mode"):
        load_scenario(path)
    path = _write(tmp_path)
    scenario = load_scenario(path)
    assert scenario.simulation.mode == "sampled"       # the default with a mujoco plant
    with pytest.raises(FlatrackError, match="C backend"):
        simulate(scenario, backend="c")


def test_own_robot_runs_through_the_cli(tmp_path):
    path = _write(tmp_path, OWN + "wheel_speed_feedback = 0.5\n", duration=8.0,
                  robot="wheel_radius = 0.04\ntrack_width = 0.2")
    proc = _cli("run", path, "--out", tmp_path / "out", "--no-plots", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["info"]["physics"]["mass_kg"] == pytest.approx(2.2)
    assert metrics["info"]["physics"]["track_width_m"] == pytest.approx(0.2)
    assert metrics["final_error_m"] < 0.005
    assert metrics["physics_time_at_torque_limit_s"] == 0.0     # no force range: never at a limit


def test_geometry_mismatch_with_the_mjcf_shows_in_the_results(tmp_path):
    errors = []
    for robot in ("wheel_radius = 0.04\ntrack_width = 0.2", "wheel_radius = 0.042\ntrack_width = 0.2"):
        errors.append(simulate(load_scenario(_write(tmp_path, OWN, duration=8.0, robot=robot))).metrics["final_error_m"])
    assert errors[1] > 3 * errors[0]


def test_unstable_physics_is_an_error(tmp_path):
    path = _write(tmp_path, OWN, duration=1.0, option='timestep="0.002" integrator="Euler"')
    with pytest.raises(FlatrackError, match=r"went non-finite \(unstable\).*likely cause: the integrator"):
        simulate(load_scenario(path))


def test_kinematic_plant_section_sets_the_feedback(tmp_path):
    path = _write(tmp_path, 'kind = "kinematic"\nwheel_speed_feedback = 0.25')
    scenario = load_scenario(path)
    assert scenario.plant is None and scenario.controller.wheel_speed_feedback == 0.25


SENSORS = """
[sensors]
seed = 3
lps = { rate_hz = 10.0, noise_std = 0.005, latency_s = 0.0 }
gyro = { rate_hz = 200.0, noise_std = 0.002 }
encoders = { rate_hz = 200.0, ticks_per_rev = 4096 }
[estimator]
heading = "ekf"
position = "odometry"
[loops]
inner_rate_hz = 200.0
outer_rate_hz = 10.0
between = "predict"
"""


def test_sensor_loop_runs_on_physics(tmp_path):
    path = _write(tmp_path, SHIPPED + "\nwheel_speed_feedback = 1.0", duration=4.0, extra=SENSORS)
    result = simulate(load_scenario(path))
    assert result.info["mode"] == "sensors" and result.info["plant"] == "MujocoPlant"
    cols = result.columns()
    assert np.all(np.isfinite(cols["wheel_torque_left"][1:])) and math.isnan(cols["wheel_torque_left"][0])
    assert "x_hat" in cols and "physics_rms_lateral_slip_m_s" in result.metrics
    assert result.metrics["final_error_m"] < 0.05


def test_sensor_disturbances_are_refused_on_physics(tmp_path):
    path = _write(tmp_path, duration=1.0, extra=SENSORS + "[disturbances]\nwheel_radius_scale = 1.05\n")
    with pytest.raises(FlatrackError, match="disturbances"):
        simulate(load_scenario(path))


@pytest.mark.parametrize("name", ["mujoco_turtlebot_circle.toml", "mujoco_own_robot.toml"])
def test_shipped_examples_load(name):
    scenario = load_scenario(EXAMPLES / name)
    assert scenario.plant.kind == "mujoco"


def test_picture_strip_or_a_one_line_note(tmp_path):
    from flatrack.apps.render import render_strip

    result = simulate(load_scenario(_write(tmp_path, duration=1.0)))
    path, note = render_strip(result, tmp_path / "strip.png", frames=2, size=(96, 72))
    if path is None:
        assert note.startswith("render: skipped") and "\n" not in note
    else:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scaled_case_meets_the_robot_limits():
    from flatrack.apps.physics_report import LIMIT_FRACTION, ROBOT_FIGURES, scaled_case
    from flatrack.apps.report import paper_scenario_path

    base = load_scenario(paper_scenario_path("case6_circle_A.toml"))
    lim = ROBOT_FIGURES["stretch2_base"]
    sc = scaled_case(base, "stretch2_base")
    t = np.linspace(0.0, sc.simulation.duration, 20001)
    p = sc.trajectory.derivatives(t, 0)[0]
    # Finite differences of the scaled positions, not the class's own derivatives.
    v = np.gradient(p, t, axis=1)
    speed = np.hypot(v[0], v[1])
    heading = np.unwrap(np.arctan2(v[1], v[0]))
    turn = np.gradient(heading, t)
    assert np.max(np.abs(turn[5:-5])) == pytest.approx(LIMIT_FRACTION * lim.omega_max, rel=1e-3)
    assert np.max(speed) <= LIMIT_FRACTION * lim.v_max * (1 + 1e-6)
    assert sc.controller.gains.kd == pytest.approx(base.controller.gains.kd / sc.trajectory.time)


def test_sweep_runs_go_through_the_physics_plant(tmp_path):
    from flatrack.apps.sweep.runner import run_chunk
    from flatrack.io.tables import read_toml

    path = _write(tmp_path, SHIPPED, duration=1.0)
    rows = run_chunk(read_toml(path), str(path), str(tmp_path), {"plant.wheel_speed_feedback": 1.0},
                     [(0, "r0", 0, 1)])
    assert rows[0]["status"] == "ok", rows[0]
    assert "physics_max_wheel_torque_n_m" in rows[0]
