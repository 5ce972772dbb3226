"""Two processes over loopback in a private network namespace: the robot stand-in and ``flatrack ros2``.

The stand-in (flatrack.ros2.standin: a kinematic base speaking the ROS 2 wire types) subscribes
/cmd_vel and publishes /odom at 50 Hz; the node tracks a circle for 8 s (reference.duration_s)
and exits at its end. The stand-in pauses its odometry for 1 s in the middle. Checked from the
stand-in's side (what arrived on the wire):

- the error against the reference equals the sampled simulation of the same loop (flatrack's
  simulator at 50 Hz from the same start) within 1.5 cm, while the error itself reaches ~4 cm: the
  wire loop adds only the odometry's age (<= one 20 ms period) and the scheduling jitter;
- the command rate: median interval within 5 % of 20 ms, and the count of commands;
- the stale-odometry stop: zero commands from timeout + two periods after the last odometry
  until it returns, motion again after;
- the end-of-plan stop: the commands after the end are zero, the last one too, and the node
  exited by itself (status 0) before its --duration;
- discovery: the stand-in saw the node on ros_discovery_info with its 1 reader and 2 writers,
  and its Cyclone DDS trace shows the node's endpoints with the RIHS01 type hash in USER_DATA
  and without XTypes type information.

Both processes use flatrack.ros2.dds.LOOPBACK_CONFIG inside ``unshare -n`` (nothing leaves the
namespace). About 25 s for the two runs: the loop runs in real time.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

import flatrack  # noqa: E402
from conftest import netns_unavailable, run_in_netns  # noqa: E402
from flatrack.ros2.dds import LOOPBACK_CONFIG  # noqa: E402
from flatrack.ros2.typehash import type_hash  # noqa: E402
from flatrack.simulation.scenario import SimulationSettings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = ROOT / "examples" / "ros2" / "circle.toml"
PERIOD = 0.02          # s, both the node and the stand-in
DURATION = 8.0         # s, reference.duration_s
TIMEOUT = 0.3          # s, node.odom_timeout_s
PAUSE = (4.0, 1.0)     # s after the stand-in's start, s long


NETNS = netns_unavailable()
pytestmark = pytest.mark.skipif(NETNS is not None, reason=str(NETNS))


def _run_pair(tmp_path: Path, distro: str, node_seconds: float, standin_seconds: float, node_lines: str,
              pause: tuple[float, float] | None, cmd_type: str = "TwistStamped", sigterm_after: float | None = None
              ) -> tuple[subprocess.CompletedProcess, dict, str]:
    node_file = tmp_path / "node.toml"
    node_file.write_text(f'[node]\ndistro = "{distro}"\nrate_hz = {1 / PERIOD:g}\nodom_timeout_s = {TIMEOUT}\n'
                         f'cmd_type = "{cmd_type}"\n{node_lines}\n[robot]\npreset = "turtlebot3_burger"\n'
                         '[controller]\na = 1.0\n')
    trace = tmp_path / "standin_trace.log"
    record = tmp_path / "standin.json"
    traced = LOOPBACK_CONFIG.replace("</Domain>", f"<Tracing><Verbosity>fine</Verbosity><Category>discovery"
                                                  f"</Category><OutputFile>{trace}</OutputFile></Tracing></Domain>")
    pause_args = f"--pause {pause[0]} {pause[1]}" if pause else ""
    script = (f"CYCLONEDDS_URI='{traced}' {sys.executable} -m flatrack.ros2.standin --distro {distro} "
              f"--cmd-type {cmd_type} --duration {standin_seconds} {pause_args} --out {record} & standin=$!; "
              f"sleep 0.5; {sys.executable} -m flatrack.apps.cli ros2 {node_file} --duration {node_seconds} "
              f"--exit-at-end 2> {tmp_path / 'node.err'} & node=$!; "
              # SIGTERM once the node is running (it says so on stderr), sigterm_after s later.
              + (f"until grep -q 'SIGTERM stops' {tmp_path / 'node.err'}; do sleep 0.1; done; "
                 f"sleep {sigterm_after}; kill -TERM $node; " if sigterm_after is not None else "")
              # The stand-in records until the node has gone, then stops (SIGTERM) and writes its record.
              + f"wait $node; status=$?; sleep 0.3; kill -TERM $standin; wait; cat {tmp_path / 'node.err'} >&2; "
                "exit $status")
    env = {**os.environ, "CYCLONEDDS_URI": LOOPBACK_CONFIG, "ROS_DOMAIN_ID": "0"}
    done = run_in_netns(script, env)
    assert record.exists(), done.stderr
    return done, json.loads(record.read_text()), trace.read_text()


def _sedp(trace: str, topic: str) -> list[str]:
    """The stand-in's discovery lines of the node's endpoints on ``topic`` (remote: "SEDP ST0 ... NEW")."""
    return [line for line in trace.splitlines() if "SEDP ST0" in line and " NEW " in line
            and f'topic_name="{topic}"' in line]


@pytest.fixture(scope="module")
def jazzy_run(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("ros2_loop")
    lines = f'[reference]\nsource = "scenario"\nscenario = "{CIRCLE}"\nduration_s = {DURATION}'
    return _run_pair(tmp_path, "jazzy", 11.0, 20.0, lines, PAUSE)


def test_the_node_tracks_the_circle_as_the_sampled_simulation_does(jazzy_run):
    done, record, _ = jazzy_run
    assert done.returncode == 0, done.stderr
    commands, odometry = np.array(record["commands"]), np.array(record["odometry"])
    t0 = commands[0, 0]                               # time zero: the first command (arrival)
    scenario = flatrack.load_scenario(CIRCLE)
    scenario = scenario.replace(simulation=SimulationSettings(duration=PAUSE[0], mode="sampled",
                                                              rate_hz=1 / PERIOD, substeps=4))
    simulated = flatrack.simulate(scenario)
    t = odometry[:, 0] - t0
    before_pause = (t > 0) & (odometry[:, 0] < record["start"] + PAUSE[0] - PERIOD)
    p_d = scenario.trajectory.position(t[before_pause])
    e_wire = odometry[before_pause, 1:3] - p_d.T
    e_sim = np.column_stack([np.interp(t[before_pause], simulated.t, simulated.error[:, i]) for i in (0, 1)])
    assert np.max(np.hypot(*e_wire.T)) > 0.02                  # the loop has an error to match
    assert np.max(np.hypot(*(e_wire - e_sim).T)) < 0.015


def test_commands_come_at_the_fixed_rate(jazzy_run):
    _, record, _ = jazzy_run
    commands = np.array(record["commands"])
    moving = commands[commands[:, 0] < commands[0, 0] + DURATION]
    intervals = np.diff(moving[:, 0])
    assert abs(np.median(intervals) - PERIOD) < 0.05 * PERIOD
    assert 0.9 * DURATION / PERIOD <= len(moving) <= DURATION / PERIOD + 2
    stamps = commands[:, 3]                            # TwistStamped header stamps, s: increasing
    assert np.all(np.diff(stamps) > 0)


def test_stale_odometry_stops_the_robot_until_it_returns(jazzy_run):
    _, record, _ = jazzy_run
    commands, odometry = np.array(record["commands"]), np.array(record["odometry"])
    pause_start, pause_end = record["start"] + PAUSE[0], record["start"] + PAUSE[0] + PAUSE[1]
    last_odom = odometry[odometry[:, 0] < pause_start, 0].max()
    before = commands[(commands[:, 0] > pause_start - 0.5) & (commands[:, 0] < last_odom)]
    assert np.all(before[:, 1] > 0.05)                 # it was moving
    stopped = commands[(commands[:, 0] > last_odom + TIMEOUT + 2 * PERIOD) & (commands[:, 0] < pause_end)]
    assert len(stopped) > 0.8 * (PAUSE[1] - TIMEOUT) / PERIOD
    assert np.all(stopped[:, 1:3] == 0.0)
    after = commands[(commands[:, 0] > pause_end + 0.2) & (commands[:, 0] < pause_end + 1.0)]
    assert np.all(after[:, 1] > 0.0) and after[:, 1].max() > 0.1   # and moves again, from rest


def test_the_plan_ends_with_zero_and_the_node_exits(jazzy_run):
    done, record, _ = jazzy_run
    commands = np.array(record["commands"])
    t = commands[:, 0] - commands[0, 0]
    assert np.all(commands[t > DURATION + 2 * PERIOD, 1:3] == 0.0)
    assert np.all(commands[-1, 1:3] == 0.0)
    assert np.all(commands[(t > DURATION - 1.0) & (t < DURATION - 0.1), 1] > 0.05)   # moving until then
    assert t[-1] < DURATION + 0.5                      # exited at the end, not at --duration 11 s
    assert "sent zero on exit" in done.stderr


def test_the_standin_sees_the_node_and_no_type_information(jazzy_run):
    _, record, trace = jazzy_run
    assert ["/", "flatrack", 1, 2] in record["nodes"]
    endpoints = _sedp(trace, "rt/cmd_vel") + _sedp(trace, "rt/odom") + _sedp(trace, "ros_discovery_info")
    node_guids = {re.search(r"SEDP ST0 (\S+):[0-9a-f]+ ", line).group(1) for line in _sedp(trace, "rt/cmd_vel")}
    assert len(node_guids) == 1                        # the node's writer of /cmd_vel
    assert f'typehash={type_hash("geometry_msgs/msg/TwistStamped")};' in _sedp(trace, "rt/cmd_vel")[0]
    assert len(endpoints) >= 3
    assert not [line for line in endpoints if "type_information" in line]
    prefix = node_guids.pop()                           # the node's participant: SPDP with the enclave
    assert [line for line in trace.splitlines() if f"SPDP ST0 {prefix}:1c1" in line and " NEW " in line
            and 'user_data=10<"enclave=/;">' in line]


def test_a_humble_node_is_discovered_and_stops_the_robot_on_sigterm(tmp_path):
    # Humble's TurtleBot3 reads geometry_msgs/Twist: the untimestamped command type over the wire too.
    lines = f'[reference]\nsource = "scenario"\nscenario = "{CIRCLE}"'
    # Stopped by SIGTERM while moving (--duration 10 s is not reached): exit 0, a zero command last.
    done, record, trace = _run_pair(tmp_path, "humble", 10.0, 20.0, lines, None, cmd_type="Twist",
                                    sigterm_after=2.0)
    assert done.returncode == 0, done.stderr
    commands = record["commands"]
    assert commands[-1][1:3] == [0.0, 0.0] and commands[-2][1] > 0.05
    assert "sent zero on exit" in done.stderr
    assert ["/", "flatrack", 1, 2] in record["nodes"]   # a 24-byte Gid list read by the humble stand-in
    assert len(record["commands"]) > 50 and max(c[1] for c in record["commands"]) > 0.05
    assert all(c[3] is None for c in record["commands"])      # Twist: no header, no stamp (null in strict JSON)
    cmd = _sedp(trace, "rt/cmd_vel")
    assert cmd and "typehash=" not in cmd[0] and "type_information" not in cmd[0]
