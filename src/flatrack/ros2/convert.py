"""ROS 2 messages to and from flatrack values, on any object with the messages' field names.

The functions read and write attributes only (``msg.header.stamp.sec``, ``msg.pose.pose.position.x``),
so they take the Cyclone DDS types of :mod:`flatrack.ros2.messages` and ``rosbags``'s
messages alike, and need no extra.

Conventions (REP 103, REP 105): SI units, the world frame is the odometry's parent frame
(``odom``), headings counter-clockwise from +x; a twist is in the robot's body frame
(``base_link``: x forward, z up). The odometry's child frame must be the axle midpoint, the
point flatrack tracks (``base_footprint``/``base_link`` of a TurtleBot3 are).
"""

from __future__ import annotations

import math

import numpy as np

from flatrack.control.interface import Measurement

__all__ = ["stamp_seconds", "split_stamp", "yaw_of", "quaternion_of", "odometry_pose", "odometry_measurement",
           "wheel_speeds_of", "path_poses", "twist_of"]

_NS = 1_000_000_000


def stamp_seconds(stamp) -> float:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


def split_stamp(t: float) -> tuple[int, int]:
    """Seconds ``t`` (>= 0, finite) as ``(sec, nanosec)`` of a ``builtin_interfaces/Time``, nanosec in [0, 1e9)."""
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"a ROS time must be finite and >= 0, got {t}")
    total = round(t * _NS)
    return total // _NS, total % _NS


def yaw_of(q) -> float:
    """The heading (rad, CCW about +z, in [-pi, pi]) of quaternion ``q`` (``x, y, z, w``)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def quaternion_of(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` (rad) about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def odometry_pose(odom) -> tuple[float, float, float]:
    """``(x, y, theta)`` (m, m, rad; world frame) of a ``nav_msgs/Odometry``."""
    pose = odom.pose.pose
    return pose.position.x, pose.position.y, yaw_of(pose.orientation)


def odometry_measurement(odom, *, velocity: bool = False, wheels: tuple[float, float] | None = None,
                         heading: float | None = None) -> Measurement:
    """A :class:`Measurement` from a ``nav_msgs/Odometry``, stamped with its header stamp (s).

    Parameters
    ----------
    odom : nav_msgs/Odometry
    velocity : bool
        Also carry the world-frame velocity (m/s): the body-frame ``twist.linear`` rotated by the heading.
    wheels : (float, float), optional
        Wheel speeds (rad/s, left and right) to carry, e.g. from :func:`wheel_speeds_of`.
    heading : float, optional
        A heading (rad, world frame) to use instead of the odometry's (an IMU's).

    Raises
    ------
    ValueError
        A non-finite value in the message.
    """
    x, y, theta = odometry_pose(odom)
    if heading is not None:
        theta = heading
    fields = {"x": x, "y": y, "theta": theta, "stamp": stamp_seconds(odom.header.stamp)}
    if velocity:
        body = odom.twist.twist.linear
        cos, sin = math.cos(theta), math.sin(theta)
        fields["vx"], fields["vy"] = cos * body.x - sin * body.y, sin * body.x + cos * body.y
    if wheels is not None:
        fields["wheel_left"], fields["wheel_right"] = wheels
    return Measurement(**fields)


def wheel_speeds_of(joint_state, left: str, right: str) -> tuple[float, float] | None:
    """``(left, right)`` wheel speeds (rad/s) from a ``sensor_msgs/JointState``; None when the message
    lacks either joint or its velocity."""
    names = list(joint_state.name)
    velocities = list(joint_state.velocity)
    if left not in names or right not in names:
        return None
    i, j = names.index(left), names.index(right)
    if max(i, j) >= len(velocities):
        return None
    return float(velocities[i]), float(velocities[j])


def path_poses(path) -> np.ndarray:
    """The poses of a ``nav_msgs/Path``: array (N, 3) of ``x, y, theta`` (m, m, rad; the path's frame)."""
    return np.array([(p.pose.position.x, p.pose.position.y, yaw_of(p.pose.orientation)) for p in path.poses],
                    dtype=float).reshape(-1, 3)


def twist_of(msg) -> tuple[float, float]:
    """``(v, omega)`` (m/s, rad/s) of a ``geometry_msgs/Twist`` or ``TwistStamped``."""
    twist = getattr(msg, "twist", msg)
    return twist.linear.x, twist.angular.z
