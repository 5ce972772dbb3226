"""A robot stand-in on ROS 2: a kinematic differential-drive base that speaks a robot's topics.

It subscribes ``/cmd_vel`` (``geometry_msgs/TwistStamped`` or ``Twist``), holds the last command
(as a TurtleBot3 does) and publishes at a fixed rate ``/odom`` (``nav_msgs/Odometry``, frame
``odom``, child ``base_footprint``), ``/joint_states`` (``wheel_left_joint``, ``wheel_right_joint``:
angle, rad, and speed, rad/s, for a TurtleBot3 Burger's wheels) and ``/imu`` (orientation = the
heading, angular velocity = the turn rate), its pose advanced by the unicycle's RK4 step
(:func:`flatrack.core.robot.rk4_unicycle`) between publications. It can pause them all to play
a lost link. For trying the node without a robot and for the two-process tests::

    python -m flatrack.ros2.standin --duration 20 --out standin.json

The record (``--out``) holds the monotonic start time (s), every command received (monotonic
arrival time, s; v, m/s; omega, rad/s; header stamp, s), every odometry published (time, x, y,
theta) and the ROS 2 nodes seen on ``ros_discovery_info`` (namespace, name, readers, writers).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

from flatrack.core.robot import DifferentialDrive, rk4_unicycle
from flatrack.ros2 import convert
from flatrack.ros2.dds import Participant, take_valid
from flatrack.ros2.messages import message_type
from flatrack.strict_json import write_json

__all__ = ["RobotStandIn", "main"]


class RobotStandIn:
    """The stand-in (see the module docstring).

    Parameters
    ----------
    distro : {"humble", "jazzy"}
    cmd_type : {"TwistStamped", "Twist"}
    rate_hz : float
        Odometry rate, Hz.
    pose : (float, float, float)
        Initial ``x, y, theta`` (m, m, rad; frame ``odom``).
    pauses : list of (float, float)
        ``(start, length)`` (s from the start) windows without odometry.
    domain_id : int
    """

    def __init__(self, distro: str = "jazzy", cmd_type: str = "TwistStamped", rate_hz: float = 50.0,
                 pose=(0.0, 0.0, 0.0), pauses=(), domain_id: int = 0):
        from cyclonedds.core import Listener  # noqa: PLC0415 (Participant checks the extra)

        self.robot = DifferentialDrive.preset("turtlebot3_burger")
        self.wheel_angles = [0.0, 0.0]

        self.distro, self.rate_hz = distro, rate_hz
        self.x, self.y, self.theta = (float(c) for c in pose)
        self.pauses = [(float(a), float(b)) for a, b in pauses]
        self.v = self.omega = 0.0
        self.commands: list[tuple[float, float, float, float]] = []
        self.odometry: list[tuple[float, float, float, float]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.participant = Participant(domain_id, distro, "robot_standin")
        self._odom_writer = self.participant.publisher("/odom", "nav_msgs/msg/Odometry")
        self._joints_writer = self.participant.publisher("/joint_states", "sensor_msgs/msg/JointState")
        self._imu_writer = self.participant.publisher("/imu", "sensor_msgs/msg/Imu")
        self._cmd_reader = self.participant.subscription(
            "/cmd_vel", f"geometry_msgs/msg/{cmd_type}", listener=Listener(on_data_available=self._command))
        self.nodes: set[tuple[str, str, int, int]] = set()
        self._discovery_reader = self.participant.discovery_reader(
            Listener(on_data_available=self._discovered))
        self.participant.announce()
        self.start = math.nan
        self._types = {name: message_type(f"{pkg}/msg/{name}", distro) for pkg, name in (
            ("nav_msgs", "Odometry"), ("std_msgs", "Header"), ("builtin_interfaces", "Time"),
            ("geometry_msgs", "PoseWithCovariance"), ("geometry_msgs", "Pose"), ("geometry_msgs", "Point"),
            ("geometry_msgs", "Quaternion"), ("geometry_msgs", "TwistWithCovariance"), ("geometry_msgs", "Twist"),
            ("geometry_msgs", "Vector3"), ("sensor_msgs", "JointState"), ("sensor_msgs", "Imu"))}

    def _command(self, reader) -> None:
        arrival = time.monotonic()
        for message in take_valid(reader):
            v, omega = convert.twist_of(message)
            header = getattr(message, "header", None)
            stamp = convert.stamp_seconds(header.stamp) if header is not None else math.nan
            with self._lock:
                self.v, self.omega = v, omega
                self.commands.append((arrival, v, omega, stamp))

    def _discovered(self, reader) -> None:
        for info in take_valid(reader):
            with self._lock:
                self.nodes |= {(n.node_namespace, n.node_name, len(n.reader_gid_seq), len(n.writer_gid_seq))
                               for n in info.node_entities_info_seq}

    def stop(self) -> None:
        """Ask :meth:`run` to return."""
        self._stop.set()

    def run(self, duration: float) -> None:
        """Publish odometry at ``rate_hz`` for ``duration`` s (or until :meth:`stop`), then leave the graph."""
        period = 1.0 / self.rate_hz
        start = self.start = time.monotonic()
        k = 0
        try:
            while not self._stop.is_set() and k * period < duration:
                due = start + k * period
                delay = due - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    break
                elapsed = k * period
                if not any(a <= elapsed < a + b for a, b in self.pauses):
                    self._publish(time.monotonic())
                with self._lock:
                    v, omega = self.v, self.omega
                self.x, self.y, self.theta = (float(c) for c in rk4_unicycle(self.x, self.y, self.theta, v, omega,
                                                                             period))
                wheels = self.robot.wheel_speeds(v, omega)
                self.wheel_angles = [angle + speed * period for angle, speed in zip(self.wheel_angles, wheels)]
                k += 1
        finally:
            self.participant.close()

    def _publish(self, now: float) -> None:
        t = self._types
        sec, nanosec = convert.split_stamp(time.time())
        qx, qy, qz, qw = convert.quaternion_of(self.theta)
        with self._lock:
            v, omega = self.v, self.omega
        odom = t["Odometry"](
            header=t["Header"](stamp=t["Time"](sec=sec, nanosec=nanosec), frame_id="odom"),
            child_frame_id="base_footprint",
            pose=t["PoseWithCovariance"](pose=t["Pose"](position=t["Point"](x=self.x, y=self.y),
                                                        orientation=t["Quaternion"](x=qx, y=qy, z=qz, w=qw))),
            twist=t["TwistWithCovariance"](twist=t["Twist"](linear=t["Vector3"](x=v), angular=t["Vector3"](z=omega))))
        self._odom_writer.write(odom)
        self.odometry.append((now, self.x, self.y, self.theta))
        left, right = (float(w) for w in self.robot.wheel_speeds(v, omega))
        self._joints_writer.write(t["JointState"](header=odom.header, name=["wheel_left_joint", "wheel_right_joint"],
                                                  position=list(self.wheel_angles), velocity=[left, right]))
        self._imu_writer.write(t["Imu"](header=t["Header"](stamp=odom.header.stamp, frame_id="imu_link"),
                                        orientation=odom.pose.pose.orientation,
                                        angular_velocity=t["Vector3"](z=omega)))

    def record(self) -> dict:
        """The commands received and the odometry published (see the module docstring)."""
        with self._lock:
            return {"start": self.start, "commands": list(self.commands), "odometry": list(self.odometry),
                    "nodes": sorted(self.nodes)}


def main(argv: list[str] | None = None) -> int:
    """``python -m flatrack.ros2.standin``: run the stand-in; ``--out`` writes its record as JSON."""
    parser = argparse.ArgumentParser(prog="python -m flatrack.ros2.standin", description=__doc__.splitlines()[0])
    parser.add_argument("--distro", choices=("humble", "jazzy"), default="jazzy")
    parser.add_argument("--cmd-type", choices=("TwistStamped", "Twist"), default="TwistStamped")
    parser.add_argument("--rate", type=float, default=50.0, help="odometry rate, Hz (default: %(default)s)")
    parser.add_argument("--duration", type=float, required=True, help="s")
    parser.add_argument("--pose", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "THETA"))
    parser.add_argument("--pause", type=float, nargs=2, action="append", default=[], metavar=("START", "LENGTH"),
                        help="no odometry from START for LENGTH s (repeatable)")
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--out", help="write the record here (JSON)")
    args = parser.parse_args(argv)
    if not (0 < args.rate <= 1000 and 0 < args.duration <= 3600):
        parser.error("--rate must be in (0, 1000] Hz and --duration in (0, 3600] s")
    robot = RobotStandIn(args.distro, args.cmd_type, args.rate, args.pose, args.pause, args.domain)
    signal.signal(signal.SIGTERM, lambda *_: robot.stop())
    robot.run(args.duration)
    if args.out:
        write_json(args.out, robot.record(), indent=None)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
