"""The node's endpoints advertise no XTypes type information (flatrack.ros2.dds.withhold_type_information).

A subprocess inside ``unshare -n`` creates, on Cyclone DDS with a discovery trace: a writer made the
plain way (the control: the Python binding gives it type information), writers and a reader made
through flatrack.ros2.dds (none), a second topic and a second participant of the same type
afterwards (the type keeps what it needs to make topics). The trace's endpoint lines are what
Cyclone DDS puts in its discovery messages.
"""

from __future__ import annotations

import os
import sys

import pytest

pytest.importorskip("cyclonedds")

from conftest import netns_unavailable, run_in_netns  # noqa: E402
from flatrack.ros2.dds import LOOPBACK_CONFIG  # noqa: E402

NETNS = netns_unavailable()

SCRIPT = """
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from flatrack.ros2.dds import Participant
from flatrack.ros2.messages import message_type

plain = DomainParticipant(0)
DataWriter(plain, Topic(plain, "rt/plain", message_type("geometry_msgs/msg/Twist")))
node = Participant(0, "jazzy", "xtypes_check")
node.publisher("/withheld", "geometry_msgs/msg/Twist")
node.subscription("/withheld_reader", "geometry_msgs/msg/Twist")
DataWriter(plain, Topic(plain, "rt/plain_after", message_type("geometry_msgs/msg/Twist")))
second = Participant(0, "jazzy", "xtypes_check_2")
second.publisher("/withheld_again", "geometry_msgs/msg/Twist")
node.close()
second.close()
print("done")
"""


@pytest.mark.skipif(NETNS is not None, reason=str(NETNS))
def test_only_the_plain_endpoints_carry_type_information(tmp_path):
    trace = tmp_path / "trace.log"
    config = LOOPBACK_CONFIG.replace("</Domain>", f"<Tracing><Verbosity>fine</Verbosity><Category>discovery"
                                                  f"</Category><OutputFile>{trace}</OutputFile></Tracing></Domain>")
    script = tmp_path / "endpoints.py"
    script.write_text(SCRIPT)
    done = run_in_netns(f"exec {sys.executable} {script}", {**os.environ, "CYCLONEDDS_URI": config})
    assert done.returncode == 0 and "done" in done.stdout, done.stderr
    endpoints = {}
    for line in trace.read_text().splitlines():
        if (" WRITER " in line or " READER " in line) and 'topic_name="rt/' in line:
            topic = line.split('topic_name="', 1)[1].split('"', 1)[0]
            endpoints[topic] = "type_information=" in line
    assert endpoints == {"rt/plain": True, "rt/plain_after": True, "rt/withheld": False,
                         "rt/withheld_reader": False, "rt/withheld_again": False}
