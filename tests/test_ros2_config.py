"""NODE.toml (flatrack.ros2.config): defaults from the registry, one-line errors, the controller it builds."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest

from flatrack.control.flatness import FlatnessController
from flatrack.core.parameters import param, table
from flatrack.core.robot import robot_preset
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.ros2.config import load_node_config, node_config_from_dict, resolve_topic

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ros2" / "turtlebot3_node.toml"

BASE = {
    "reference": {"source": "path"},
    "robot": {"preset": "turtlebot3_burger", "a_max": 0.5},
    "controller": {"a": 1.0},
}


def _with(dotted: str, value) -> dict:
    data = copy.deepcopy(BASE)
    *tables, key = dotted.split(".")
    node = data
    for part in tables:
        node = node.setdefault(part, {})
    node[key] = value
    return data


def test_the_example_file_loads_with_its_scenario_and_preset():
    config = load_node_config(EXAMPLE)
    assert config.reference.source == "scenario"
    assert config.reference.trajectory.t_span == (0.0, 31.4)
    assert config.topics.odom == "/odom" and config.topics.status == "/flatrack/status"
    assert config.topics.imu is None and config.topics.joint_states is None
    preset = robot_preset("turtlebot3_burger")
    assert config.controller.limits.v_max == preset.v_max
    assert config.controller.robot.wheel_radius == pytest.approx(0.033)
    assert config.period_s == pytest.approx(0.02)
    controller = config.build_controller()
    assert isinstance(controller, FlatnessController) and controller.monitor is not None


def test_absent_keys_take_the_declared_defaults(monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    config = node_config_from_dict(BASE)
    for key in ("name", "namespace", "distro", "rate_hz", "odom_timeout_s", "cmd_type", "velocity", "imu_heading",
                "monitor"):
        assert getattr(config, key) == param(f"node.{key}").default, key
    assert config.domain_id == 0
    assert config.controller.wheel_speed_feedback == param("node.wheel_speed_feedback").default
    for key in table("node.frames"):
        assert getattr(config.frames, key) == param(f"node.frames.{key}").default
    assert config.topics.cmd_vel == "/" + param("node.topics.cmd_vel").default
    assert config.reference.start_stamp is None and config.reference.trajectory is None


def test_the_domain_comes_from_the_file_else_ros_domain_id(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    assert node_config_from_dict(BASE).domain_id == 17
    assert node_config_from_dict(_with("node.domain_id", 3)).domain_id == 3
    monkeypatch.setenv("ROS_DOMAIN_ID", "x1")
    with pytest.raises(ScenarioError, match=r"node\.domain_id: not given, and ROS_DOMAIN_ID='x1' is not 0 to 232"):
        node_config_from_dict(BASE)


def test_topics_are_resolved_in_the_namespace():
    config = node_config_from_dict(_with("node.namespace", "/robot1"))
    assert config.topics.odom == "/robot1/odom"
    assert resolve_topic("/odom", "/robot1") == "/odom"
    assert resolve_topic("odom", "/") == "/odom"


@pytest.mark.parametrize("dotted, value, message", [
    ("node.rate_hz", 0.0, "node.rate_hz: must be > 0, got 0"),
    ("node.rate_hz", 5000.0, "node.rate_hz: must be <= 1000, got 5000"),
    ("node.odom_timeout_s", math.inf, "node.odom_timeout_s: must be finite, got inf"),
    ("node.distro", "rolling", "node.distro: must be one of humble, jazzy; got 'rolling'"),
    ("node.cmd_type", "Twist2", "node.cmd_type: must be one of TwistStamped, Twist; got 'Twist2'"),
    ("node.domain_id", 233, "node.domain_id: must be <= 232, got 233"),
    ("node.name", "9lives", "node.name: must be letters, digits and _"),
    ("node.namespace", "robot", "node.namespace: must be / or /a/b"),
    ("node.topics.odom", "odom//x", "node.topics.odom: must be a ROS 2 topic name"),
    ("node.topics.cmd_vel", "", "node.topics.cmd_vel: must be a ROS 2 topic name"),
    ("node.topics.odom", 3, "node.topics.odom: must be text, got 3"),
    ("node.frames.world", "", "node.frames.world: must be a frame id"),
    ("node.wheel_speed_feedback", 0.5, "node.wheel_speed_feedback: needs node.topics.joint_states"),
    ("node.imu_heading", True, "node.imu_heading: needs node.topics.imu"),
    ("node.speed", 1.0, "node.speed: unknown key"),
    ("node.topics.tf", "tf", "node.topics.tf: unknown key"),
    ("reference.scenario", "x.toml", 'reference.scenario: is for source = "scenario"'),
    ("reference.start_stamp", -1.0, "reference.start_stamp: must be >= 0, got -1"),
    ("reference.duration_s", 0.0, "reference.duration_s: must be > 0, got 0"),
    ("controller.a", -1.0, "controller.a: must be > 0, got -1"),
    ("robot.preset", "roomba", "robot.preset: must be one of"),
    ("robot.initial", {"x": 1.0}, "robot.initial: unknown key"),
    ("robot.a_max", float("inf"), 'robot.a_max: must be given (finite, m/s^2) with reference.source = "path"'),
])
def test_a_bad_value_is_one_line_naming_its_key(dotted, value, message):
    with pytest.raises(ScenarioError) as info:
        node_config_from_dict(_with(dotted, value))
    text = str(info.value)
    assert message in text and "\n" not in text, text


def test_required_tables_and_the_scenario_source():
    for missing in ("robot", "controller"):
        data = copy.deepcopy(BASE)
        del data[missing]
        with pytest.raises(ScenarioError, match=rf"<dict>: {missing}: is required"):
            node_config_from_dict(data)
    data = copy.deepcopy(BASE)
    del data["reference"]
    with pytest.raises(ScenarioError, match=r'<dict>: reference\.scenario: is required with source = "scenario"'):
        node_config_from_dict(data)
    with pytest.raises(ScenarioError, match=r'reference\.scenario: is required with source = "scenario"'):
        node_config_from_dict(_with("reference.source", "scenario"))
    with pytest.raises(ScenarioError, match=r'node\.topics\.plan: is required with reference\.source = "path"'):
        node_config_from_dict(_with("node.topics", {"plan": ""}))


def test_a_bad_scenario_file_is_named_through_the_node_file(tmp_path):
    node = tmp_path / "node.toml"
    node.write_text('[reference]\nsource = "scenario"\nscenario = "missing.toml"\n'
                    '[robot]\npreset = "turtlebot3_burger"\n[controller]\na = 1.0\n')
    with pytest.raises(ScenarioError, match=r"node\.toml: reference\.scenario: .*missing\.toml: file not found"):
        load_node_config(node)
    with pytest.raises(ScenarioError, match=r"not valid TOML"):
        (tmp_path / "bad.toml").write_text("[node\n")
        load_node_config(tmp_path / "bad.toml")


def test_duration_ends_a_reference_without_a_span(tmp_path):
    scenario = ROOT / "examples" / "ros2" / "circle.toml"
    data = {**copy.deepcopy(BASE), "reference": {"source": "scenario", "scenario": str(scenario),
                                                  "duration_s": 5.0}}
    config = node_config_from_dict(data)
    assert config.reference.trajectory.t_span == (0.0, 5.0)
    ctl = config.build_controller()
    ctl.reset(0.0, 0.0)
    from flatrack.control.interface import Measurement

    assert not ctl.step(4.9, Measurement(0.0, 0.0, 0.0)).reference_ended
    assert ctl.step(5.1, Measurement(0.0, 0.0, 0.0)).reference_ended


def test_build_controller_needs_a_reference_for_the_path_source():
    config = node_config_from_dict(BASE)
    with pytest.raises(FlatrackError, match="give the reference"):
        config.build_controller()
    from flatrack.core import trajectories

    assert isinstance(config.build_controller(trajectories.circle(radius=1.0, speed=0.1)), FlatnessController)


def test_a_plan_with_repeated_poses_is_timed_as_the_plan_without_them():
    # Nav2 repeats its goal pose; from_path refuses repeated points, so the node drops them first.
    import numpy as np

    from flatrack.ros2.node import plan_from_path

    config = node_config_from_dict(BASE)
    clean = np.column_stack([np.linspace(0.0, 1.0, 21), 0.2 * np.linspace(0.0, 1.0, 21) ** 2])
    repeated = np.vstack([clean[:1], clean[:11], clean[10:11], clean[11:], clean[-1:], clean[-1:]])
    a, b = plan_from_path(clean, config), plan_from_path(repeated, config)
    assert a.t_span == pytest.approx(b.t_span, rel=1e-12)
    t = np.linspace(*a.t_span, 50)
    assert np.allclose(a.position(t), b.position(t), rtol=0, atol=1e-12)
