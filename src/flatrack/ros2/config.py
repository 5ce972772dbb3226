"""NODE.toml: the settings of the ROS 2 node, validated into a :class:`NodeConfig`.

A node file has the tables ``[node]`` (with ``[node.topics]``, ``[node.frames]``,
``[node.joints]``), ``[reference]``, and a scenario's ``[robot]`` and ``[controller]``
tables (read by :func:`flatrack.io.scenario.robot_controller`, so geometry, presets,
limits and gains mean exactly what they mean in a scenario file)::

    [node]
    distro = "jazzy"            # humble | jazzy
    rate_hz = 50.0              # Hz
    odom_timeout_s = 0.5        # s

    [reference]
    source = "scenario"         # or "path": nav_msgs/Path on topics.plan
    scenario = "circle.toml"    # its [trajectory] is tracked

    [robot]
    preset = "turtlebot3_burger"

    [controller]
    a = 1.2

Every key's default, unit and range is its declaration in :mod:`flatrack.core.parameters`
(tables ``node``, ``node.topics``, ``node.frames``, ``node.joints``, ``reference``); every
problem is one :class:`~flatrack.errors.ScenarioError` naming the file and the dotted key.
"""

from __future__ import annotations

import copy
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

from flatrack.control.flatness import FlatnessController
from flatrack.control.monitor import MonitorConfig
from flatrack.core.law import ControllerConfig
from flatrack.core.parameters import read_table
from flatrack.core.trajectories import Trajectory
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.io.scenario import robot_controller
from flatrack.io.tables import Section, read_toml

__all__ = ["NodeConfig", "Topics", "Frames", "Joints", "ReferenceSpec", "load_node_config", "node_config_from_dict",
           "resolve_topic", "ended_at", "DOMAIN_ENV"]

#: The environment variable ROS 2 reads its DDS domain from (used when ``node.domain_id`` is not given).
DOMAIN_ENV = "ROS_DOMAIN_ID"

# ROS 2 names (design article "Topic and Service name mapping to DDS"): tokens of letters, digits
# and underscores, not starting with a digit, separated by single slashes.
_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_NAME = re.compile(rf"^/?{_TOKEN}(/{_TOKEN})*$")
_NAMESPACE = re.compile(rf"^/({_TOKEN}(/{_TOKEN})*)?$")
_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_FRAME = re.compile(r"^[A-Za-z0-9_/.\-]{1,255}$")


@dataclass(frozen=True)
class Topics:
    """Fully qualified ROS 2 topic names (``/odom``); ``None``: not used."""

    odom: str
    cmd_vel: str
    plan: str | None
    joint_states: str | None
    imu: str | None
    status: str | None


@dataclass(frozen=True)
class Frames:
    """Frame ids: ``world`` of the odometry pose and the plan, ``base`` of the command."""

    world: str
    base: str


@dataclass(frozen=True)
class Joints:
    """The wheels' names in ``sensor_msgs/JointState``."""

    left: str
    right: str


@dataclass(frozen=True)
class ReferenceSpec:
    """Where the reference comes from.

    Attributes
    ----------
    source : {"scenario", "path"}
        A scenario file's trajectory, or each ``nav_msgs/Path`` received on ``topics.plan``.
    scenario : Path or None
        The scenario file (``source = "scenario"``).
    trajectory : Trajectory or None
        That file's reference, world frame, m, time in s from the reference's time zero.
    start_stamp : float or None
        ROS time (s) of the reference's time zero; None: the instant of the first command.
    duration_s : float or None
        The reference ends this long (s) after its time zero (a plan received too); None: at the
        end of its span, or never.
    """

    source: str
    scenario: Path | None
    trajectory: Trajectory | None
    start_stamp: float | None
    duration_s: float | None


@dataclass(frozen=True)
class NodeConfig:
    """The validated settings of :class:`flatrack.ros2.Node` (see the module docstring for the file).

    Attributes
    ----------
    source : str
        The file read (or ``"<dict>"``).
    name, namespace : str
        ROS 2 node name and namespace (``"/"`` or ``"/a/b"``).
    distro : {"humble", "jazzy"}
        The peers' ROS 2 distribution (type hashes in USER_DATA on jazzy).
    domain_id : int
        DDS domain, 0 to 232 (``node.domain_id``, else ``ROS_DOMAIN_ID``, else 0).
    rate_hz : float
        Command rate, Hz.
    odom_timeout_s : float
        Odometry older than this (s, by its arrival on the monotonic clock) stops the robot.
    cmd_type : {"TwistStamped", "Twist"}
        Command message type.
    velocity : {"state", "odometry"}
        What the derivative term uses: the speed state along the heading, or the odometry twist.
    imu_heading : bool
        Heading from the IMU orientation's yaw (rad, world frame) instead of the odometry's.
    monitor : bool
        Run the closed-form monitor (its flag is reported on the status topic).
    topics, frames, joints : Topics, Frames, Joints
    reference : ReferenceSpec
    controller : ControllerConfig
        Gains, robot geometry, limits (from ``[robot]`` and ``[controller]``) and the wheel-speed
        feedback weight (``node.wheel_speed_feedback``).
    """

    source: str
    name: str
    namespace: str
    distro: str
    domain_id: int
    rate_hz: float
    odom_timeout_s: float
    cmd_type: str
    velocity: str
    imu_heading: bool
    monitor: bool
    topics: Topics
    frames: Frames
    joints: Joints
    reference: ReferenceSpec
    controller: ControllerConfig

    @property
    def period_s(self) -> float:
        """The command period, s."""
        return 1.0 / self.rate_hz

    def initial_speed(self, odometry_speed: float) -> float:
        """The speed state a controller starts from, m/s: the odometry's forward speed
        (``twist.linear.x``, m/s) clipped to the controller's speed bounds."""
        lo, hi = self.controller.u_bounds
        return min(max(float(odometry_speed), lo), hi)

    def build_controller(self, reference: Trajectory | None = None) -> FlatnessController:
        """A fresh flatness controller for ``reference`` (default: the scenario's trajectory).

        Raises
        ------
        FlatrackError
            No reference: ``source = "path"`` and none given.
        """
        trajectory = reference if reference is not None else self.reference.trajectory
        if trajectory is None:
            raise FlatrackError(f"{self.source}: reference.source = \"path\": give the reference (a timed plan)")
        monitor = MonitorConfig() if self.monitor else None
        return FlatnessController(self.controller, trajectory, monitor=monitor)


def resolve_topic(name: str, namespace: str) -> str:
    """The fully qualified ROS 2 name of ``name`` (relative names are put in ``namespace``)."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def _text(sec: Section, key: str, pattern: re.Pattern, what: str, value: str) -> str:
    if not pattern.match(value):
        raise sec.error(key, f"must be {what}, got {value!r}")
    return value


def _names(sec: Section, table_name: str, what: str) -> dict[str, str]:
    """The frame or joint names of table ``table_name`` (letters, digits, ``_ / . -``)."""
    names = {key: _text(sec, key, _FRAME, f"{what} (letters, digits, _ / . -)", value)
             for key, value in read_table(sec, table_name).items()}
    sec.finish()
    return names


def _topics(sec: Section, namespace: str) -> Topics:
    given = read_table(sec, "node.topics")
    sec.finish()
    names = {}
    for key, value in given.items():
        if value == "" and key in ("joint_states", "imu", "status", "plan"):
            names[key] = None
            continue
        _text(sec, key, _NAME, "a ROS 2 topic name (letters, digits, _ and single /, not ending in /)", value)
        names[key] = resolve_topic(value, namespace)
    return Topics(**names)


def _reference(sec: Section) -> ReferenceSpec:
    values = read_table(sec, "reference")
    sec.finish()
    source, scenario = values["source"], values["scenario"]
    if source == "scenario" and scenario is None:
        raise sec.error("scenario", 'is required with source = "scenario"')
    if source == "path" and scenario is not None:
        raise sec.error("scenario", 'is for source = "scenario" (the path source times each plan received)')
    trajectory = path = None
    if scenario is not None:
        from flatrack.api import load_scenario  # noqa: PLC0415 (the scenario layer, only when one is named)

        path = sec.path("scenario")
        try:
            trajectory = load_scenario(path).trajectory
        except ScenarioError as exc:
            raise sec.error("scenario", str(exc)) from None
        try:
            trajectory = ended_at(trajectory, values["duration_s"])
        except ValueError as exc:
            raise sec.error("duration_s", str(exc)) from None
    return ReferenceSpec(source=source, scenario=path, trajectory=trajectory, start_stamp=values["start_stamp"],
                         duration_s=values["duration_s"])


def ended_at(trajectory: Trajectory, duration_s: float | None) -> Trajectory:
    """``trajectory`` ending ``duration_s`` (s) after its time zero, or at its own span's end if earlier.

    A copy with a narrower ``t_span`` (the controllers stop the robot after it); the trajectory
    itself when ``duration_s`` is None.
    """
    if duration_s is None:
        return trajectory
    start, end = trajectory.t_span if trajectory.t_span is not None else (0.0, math.inf)
    if start >= duration_s:
        raise ValueError(f"the reference starts at {start:g} s, not before its end duration_s = {duration_s:g} s")
    ended = copy.copy(trajectory)
    ended.t_span = (start, min(end, duration_s))
    return ended


def _domain(value: int | None, source: str) -> int:
    if value is not None:
        return value
    text = os.environ.get(DOMAIN_ENV, "").strip()
    if not text:
        return 0
    if not text.isdigit() or int(text) > 232:
        raise ScenarioError(source, "node.domain_id", f"not given, and {DOMAIN_ENV}={text[:20]!r} is not 0 to 232")
    return int(text)


def node_config_from_dict(data: Mapping, source: str = "<dict>", base_dir: Path | None = None) -> NodeConfig:
    """Validate a node table (as loaded from TOML) into a :class:`NodeConfig`.

    Raises
    ------
    ScenarioError
        One line naming the source and the dotted key.
    """
    top = Section(source, "", data, base_dir)
    node = top.table("node", {})
    values = read_table(node, "node")
    name = _text(node, "name", _NODE_NAME, "letters, digits and _ (not starting with a digit)", values["name"])
    namespace = _text(node, "namespace", _NAMESPACE, "/ or /a/b (letters, digits and _)", values["namespace"])
    topics = _topics(node.table("topics", {}), namespace)
    frames = Frames(**_names(node.table("frames", {}), "node.frames", "a frame id"))
    joints = Joints(**_names(node.table("joints", {}), "node.joints", "a joint name"))
    node.finish()
    if values["wheel_speed_feedback"] > 0 and topics.joint_states is None:
        raise node.error("wheel_speed_feedback", "needs node.topics.joint_states (the wheel speeds)")
    if values["imu_heading"] and topics.imu is None:
        raise node.error("imu_heading", "needs node.topics.imu")
    reference = _reference(top.table("reference", {}))
    if reference.source == "path" and topics.plan is None:
        raise ScenarioError(source, "node.topics.plan", 'is required with reference.source = "path"')
    rob, ctl = top.table("robot"), top.table("controller")
    try:
        controller = robot_controller(rob, ctl)
        controller = replace(controller, wheel_speed_feedback=values["wheel_speed_feedback"])
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(source, "controller", str(exc)) from None
    if reference.source == "path" and not math.isfinite(controller.limits.a_max):
        # Checked here, before any plan arrives: timing a plan under the limits needs this one.
        raise rob.error("a_max", 'must be given (finite, m/s^2) with reference.source = "path": each plan is '
                                 "timed under it")
    rob.finish()
    ctl.finish()
    top.finish()
    return NodeConfig(source=source, name=name, namespace=namespace, distro=values["distro"],
                      domain_id=_domain(values["domain_id"], source), rate_hz=values["rate_hz"],
                      odom_timeout_s=values["odom_timeout_s"], cmd_type=values["cmd_type"],
                      velocity=values["velocity"], imu_heading=values["imu_heading"], monitor=values["monitor"],
                      topics=topics, frames=frames, joints=joints, reference=reference, controller=controller)


def load_node_config(path: str | Path) -> NodeConfig:
    """Load and validate a node file (NODE.toml; see the module docstring).

    Parameters
    ----------
    path : str or Path
        The file; a ``reference.scenario`` in it is relative to its folder.

    Raises
    ------
    ScenarioError
        One line naming the file and the dotted key for any problem.
    """
    path = Path(path)
    return node_config_from_dict(read_toml(path), source=str(path), base_dir=path.parent)
