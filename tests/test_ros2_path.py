"""The node with a nav_msgs/Path plan and its status topic, in one process inside ``unshare -n``.

A planner participant publishes a plan in the wrong frame (``map``: refused, the node has no
transforms) and then one in ``odom``; the node (flatrack.ros2.Node, ``reference.source = "path"``,
with the stand-in's /joint_states and /imu for wheel-speed feedback and heading) must send nothing
before a plan it can use, track it, stop at its end and exit; its diagnostic_msgs/DiagnosticStatus
messages carry the state, the limit flags and which inputs each command used. The plan is timed
here by a cubic spline at 0.1 m/s (``plan_timing``): the limits-aware timing of a received plan
is ``trajectories.from_path``'s, tested with it.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from conftest import netns_unavailable, run_in_netns  # noqa: E402
from flatrack.ros2.dds import LOOPBACK_CONFIG  # noqa: E402

NETNS = netns_unavailable()

SCRIPT = r"""
import json, sys, threading, time
import numpy as np
from cyclonedds.core import Listener
from flatrack.core import trajectories
from flatrack.ros2 import Node, convert, node_config_from_dict
from flatrack.ros2.dds import Participant, take_valid
from flatrack.ros2.messages import message_type
from flatrack.ros2.standin import RobotStandIn

config = node_config_from_dict({"node": {"odom_timeout_s": 0.3, "wheel_speed_feedback": 0.5, "imu_heading": True,
                                         "topics": {"joint_states": "joint_states", "imu": "imu"}},
                                "reference": {"source": "path"},
                                "robot": {"preset": "turtlebot3_burger", "a_max": 0.5}, "controller": {"a": 1.0}})

def spline(points, cfg):
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    return trajectories.waypoints(points, times=arc / 0.1)

robot = RobotStandIn(pose=(0.0, 0.0, 0.0))
robot_thread = threading.Thread(target=robot.run, args=(60.0,), daemon=True)
robot_thread.start()
node = Node(config, plan_timing=spline, record=True)
planner = Participant(0, "jazzy", "planner")
plans = planner.publisher("/plan", "nav_msgs/msg/Path")
statuses = []
status_reader = planner.subscription("/flatrack/status", "diagnostic_msgs/msg/DiagnosticStatus",
                                     listener=Listener(on_data_available=lambda r: statuses.extend(take_valid(r))))
planner.announce()

def path(frame):
    t = {n: message_type(f"{p}/msg/{n}") for p, n in (("nav_msgs", "Path"), ("geometry_msgs", "PoseStamped"),
         ("std_msgs", "Header"), ("geometry_msgs", "Pose"), ("geometry_msgs", "Point"))}
    header = t["Header"](frame_id=frame)
    poses = [t["PoseStamped"](header=header, pose=t["Pose"](position=t["Point"](x=x, y=0.0)))
             for x in (0.0, 0.1, 0.2, 0.3)]
    return t["Path"](header=header, poses=poses)

sent = {}
def publish_plans():
    time.sleep(1.0)
    plans.write(path("map"))
    sent["map"] = time.monotonic()
    time.sleep(0.5)
    plans.write(path("odom"))
    sent["odom"] = time.monotonic()

threading.Thread(target=publish_plans, daemon=True).start()
stats = node.run(duration=30.0, exit_at_end=True, handle_signals=False)
time.sleep(0.3)
robot.stop()
robot_thread.join()
planner.close()
first_command = robot.record()["commands"][0][0] if robot.record()["commands"] else None
print(json.dumps({
    "sent": sent, "first_command": first_command, "plans": stats.plans, "refused": stats.plans_refused,
    "states": [tick.state for tick in stats.ticks], "errors": [[tick.e_x, tick.e_y] for tick in stats.ticks],
    "last": robot.record()["commands"][-1],
    "statuses": [{"level": s.level, "message": s.message, "values": {kv.key: kv.value for kv in s.values}}
                 for s in statuses]}))
"""


@pytest.mark.skipif(NETNS is not None, reason=str(NETNS))
def test_a_plan_is_tracked_from_its_first_command_and_reported(tmp_path):
    # About 6 s: the plan is tracked in real time.
    script = tmp_path / "plan.py"
    script.write_text(SCRIPT)
    done = run_in_netns(f"exec {sys.executable} {script}",
                        {**os.environ, "CYCLONEDDS_URI": LOOPBACK_CONFIG, "ROS_DOMAIN_ID": "0"})
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["plans"] == 2 and out["refused"] == 1            # the map-frame plan is refused
    assert out["first_command"] > out["sent"]["odom"]           # nothing before a usable plan
    states = out["states"]
    assert states[0] == "tracking" and states[-1] == "ended"
    assert "stale" not in states
    assert max(abs(e) for pair in out["errors"] for e in pair if e == e) < 0.05
    assert out["last"][1:3] == [0.0, 0.0]
    messages = {s["message"] for s in out["statuses"]}
    assert {"tracking", "ended"} <= messages
    tracking = [s for s in out["statuses"] if s["message"] == "tracking"]
    for key in ("t_ref_s", "e_x_m", "e_y_m", "accel_limited", "wheel_limited", "monitor_flagged", "odom_age_s"):
        assert key in tracking[0]["values"], key
    assert {s["level"] for s in tracking} <= {0, 1}
    # The stand-in's /joint_states and /imu reach the controller (wheel-speed feedback, IMU heading).
    for key in ("wheel_speeds_used", "imu_heading_used"):
        assert sum(s["values"][key] == "true" for s in tracking) > 0.9 * len(tracking), key


FRAME_SCRIPT = r"""
import json, sys, threading
from flatrack.ros2 import Node, node_config_from_dict
from flatrack.ros2.standin import RobotStandIn

robot = RobotStandIn()
thread = threading.Thread(target=robot.run, args=(60.0,), daemon=True)
thread.start()
config = node_config_from_dict({"node": {"frames": {"world": "map"}},
                                "reference": {"source": "scenario", "scenario": sys.argv[1]},
                                "robot": {"preset": "turtlebot3_burger"}, "controller": {"a": 1.0}})
stats = Node(config).run(duration=2.0, handle_signals=False)
robot.stop()
thread.join()
print(json.dumps({"commands": stats.commands, "dropped": stats.odometry_dropped, "received": stats.odometry,
                  "robot_got": len(robot.record()["commands"])}))
"""


@pytest.mark.skipif(NETNS is not None, reason=str(NETNS))
def test_odometry_in_another_frame_is_dropped_and_nothing_is_commanded(tmp_path):
    script = tmp_path / "frame.py"
    script.write_text(FRAME_SCRIPT)
    circle = Path(__file__).resolve().parents[1] / "examples" / "ros2" / "circle.toml"
    done = run_in_netns(f"exec {sys.executable} {script} {circle}",
                        {**os.environ, "CYCLONEDDS_URI": LOOPBACK_CONFIG, "ROS_DOMAIN_ID": "0"})
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["received"] == 0 and out["dropped"] > 50       # the stand-in's odometry is in "odom"
    assert out["commands"] == 0
    assert out["robot_got"] == 1                                # only the zero on exit
