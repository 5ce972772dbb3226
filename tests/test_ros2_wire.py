"""The node's wire format against independent oracles: rosbags's CDR and RIHS01 hashes, ROS 2's printed hash.

- bytes: every message, filled with distinct values, serialised by Cyclone DDS (flatrack.ros2.messages)
  equals rosbags's ``serialize_cdr`` of the same values, on the Humble and Jazzy typestores (exact:
  both are little-endian CDR of the same doubles and integers, so equal bytes are the claim);
- hashes: ``flatrack.ros2.typehash.type_hash`` equals rosbags's ``hash_rihs01`` for every message
  on both typestores, and Twist's equals the hash ``ros2 topic info --verbose /cmd_vel`` prints on
  a ROS 2 Jazzy system;
- the conversions (flatrack.ros2.convert) against closed forms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
typesys = pytest.importorskip("rosbags.typesys")

from flatrack.ros2 import convert  # noqa: E402
from flatrack.ros2.messages import DEFINITIONS, PRIMITIVES, dds_type_name, fields_of, message_type  # noqa: E402
from flatrack.ros2.typehash import type_hash, user_data_entry  # noqa: E402

STORES = {"humble": typesys.Stores.ROS2_HUMBLE, "jazzy": typesys.Stores.ROS2_JAZZY}
CASES = [(distro, name) for distro in DEFINITIONS for name in DEFINITIONS[distro]]

#: Printed by ``ros2 topic info --verbose /cmd_vel`` for geometry_msgs/msg/Twist on ROS 2 Jazzy.
TWIST_HASH_ROS2 = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"


class _Values:
    """Distinct values per field, so that a field out of place changes the bytes."""

    def __init__(self):
        self.n = 0

    def scalar(self, base: str):
        self.n += 1
        if base == "string":
            return f"s{self.n}" * (self.n % 3 + 1)
        if base == "bool":
            return self.n % 2 == 1
        if base.startswith("float"):
            return self.n * 0.1 + 1e-3 if base == "float64" else float(np.float32(self.n * 0.5))
        if base.startswith("int"):
            return -self.n
        return self.n % 200


def _fill(type_name: str, distro: str, values: _Values) -> dict:
    out = {}
    for spec in fields_of(type_name, distro):
        def one():
            if spec.base in PRIMITIVES:
                return values.scalar(spec.base)
            return _fill(spec.base, distro, values)
        if spec.array == "array":
            out[spec.name] = [one() for _ in range(spec.size)]
        elif spec.array == "sequence":
            out[spec.name] = [one() for _ in range(3)]
        else:
            out[spec.name] = one()
    return out


def _ours(type_name: str, distro: str, data: dict):
    kwargs = {}
    for spec in fields_of(type_name, distro):
        value = data[spec.name]
        if spec.base not in PRIMITIVES:
            value = ([_ours(spec.base, distro, v) for v in value] if spec.array
                     else _ours(spec.base, distro, value))
        kwargs[spec.name] = value
    return message_type(type_name, distro)(**kwargs)


def _theirs(store, type_name: str, distro: str, data: dict):
    kwargs = {}
    for spec in fields_of(type_name, distro):
        value = data[spec.name]
        if spec.base not in PRIMITIVES:
            value = ([_theirs(store, spec.base, distro, v) for v in value] if spec.array
                     else _theirs(store, spec.base, distro, value))
        elif spec.array == "array" or (spec.array == "sequence" and spec.base != "string"):
            dtype = {"float64": np.float64, "float32": np.float32, "char": np.uint8, "byte": np.uint8,
                     "uint8": np.uint8, "int32": np.int32}[spec.base]
            value = np.array(value, dtype=dtype)
        kwargs[spec.name] = value
    return store.types[type_name](**kwargs)


@pytest.mark.parametrize("distro, type_name", CASES)
def test_the_bytes_of_each_message_equal_rosbags_cdr(distro, type_name):
    store = typesys.get_typestore(STORES[distro])
    data = _fill(type_name, distro, _Values())
    ours = _ours(type_name, distro, data).serialize()
    theirs = bytes(store.serialize_cdr(_theirs(store, type_name, distro, data), type_name))
    assert ours[:4] == b"\x00\x01\x00\x00"          # CDR little endian, plain (XCDR1)
    assert ours == theirs
    # And rosbags's bytes read back as the same message (uint8 arrays come back as bytes: compare re-serialised).
    assert message_type(type_name, distro).deserialize(theirs).serialize() == theirs


@pytest.mark.parametrize("distro, type_name", CASES)
def test_the_type_hashes_equal_rosbags(distro, type_name):
    store = typesys.get_typestore(STORES[distro])
    assert type_hash(type_name, distro) == store.hash_rihs01(type_name)


def test_the_twist_hash_is_the_one_ros2_prints():
    assert type_hash("geometry_msgs/msg/Twist", "jazzy") == TWIST_HASH_ROS2
    # A changed definition changes the hash: the check can fail.
    assert type_hash("geometry_msgs/msg/TwistStamped", "jazzy") != TWIST_HASH_ROS2


def test_the_definitions_cover_the_typestores_fields():
    for distro, store_id in STORES.items():
        store = typesys.get_typestore(store_id)
        for name in DEFINITIONS[distro]:
            assert [s.name for s in fields_of(name, distro)] == [f[0] for f in store.fielddefs[name][1]], name


def test_names_and_user_data_entries():
    assert dds_type_name("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"
    assert message_type("nav_msgs/msg/Odometry").__idl_typename__ == "nav_msgs::msg::dds_::Odometry_"
    assert user_data_entry("geometry_msgs/msg/Twist", "jazzy") == f"typehash={TWIST_HASH_ROS2};".encode()
    assert user_data_entry("geometry_msgs/msg/Twist", "humble") == b""
    assert len(message_type("rmw_dds_common/msg/Gid", "humble")().data) == 24
    assert len(message_type("rmw_dds_common/msg/Gid", "jazzy")().data) == 16
    with pytest.raises(KeyError, match="no message"):
        message_type("std_msgs/msg/String")


# ---------------------------------------------------------------- conversions

def test_stamps_and_quaternions_round_trip():
    for t in (0.0, 1.5, 1797949365.535686, 12.999999999):
        sec, nanosec = convert.split_stamp(t)
        assert 0 <= nanosec < 1_000_000_000
        stamp = message_type("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)
        assert convert.stamp_seconds(stamp) == pytest.approx(t, abs=1e-9 * max(1.0, t) + 1e-9)
    with pytest.raises(ValueError, match="finite and >= 0"):
        convert.split_stamp(-1.0)
    quaternion = message_type("geometry_msgs/msg/Quaternion")
    for yaw in np.linspace(-3.1, 3.1, 13):
        x, y, z, w = convert.quaternion_of(yaw)
        assert convert.yaw_of(quaternion(x=x, y=y, z=z, w=w)) == pytest.approx(yaw, abs=1e-12)
        assert x * x + y * y + z * z + w * w == pytest.approx(1.0, abs=1e-15)


def test_odometry_becomes_a_stamped_measurement_in_the_world_frame():
    odom_type = message_type("nav_msgs/msg/Odometry")
    odom = odom_type()
    odom.header.stamp.sec, odom.header.stamp.nanosec = 10, 250_000_000
    odom.pose.pose.position.x, odom.pose.pose.position.y = 1.0, -2.0
    _, _, odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = convert.quaternion_of(math.pi / 2)
    odom.twist.twist.linear.x = 0.2            # body frame: forward
    m = convert.odometry_measurement(odom, velocity=True, wheels=(1.0, 2.0))
    assert (m.x, m.y, m.stamp) == (1.0, -2.0, 10.25)
    assert m.theta == pytest.approx(math.pi / 2, abs=1e-15)
    # Heading +y: a forward body speed is a world velocity along +y (cos, sin of the heading).
    assert (m.vx, m.vy) == (pytest.approx(0.0, abs=1e-15), pytest.approx(0.2, abs=1e-15))
    assert (m.wheel_left, m.wheel_right) == (1.0, 2.0)
    odom.pose.pose.position.x = math.nan
    with pytest.raises(ValueError, match="finite"):
        convert.odometry_measurement(odom)


def test_joint_states_give_the_named_wheels_or_none():
    js = message_type("sensor_msgs/msg/JointState")(name=["wheel_right_joint", "wheel_left_joint"],
                                                     velocity=[2.0, 1.0])
    assert convert.wheel_speeds_of(js, "wheel_left_joint", "wheel_right_joint") == (1.0, 2.0)
    assert convert.wheel_speeds_of(js, "left", "wheel_right_joint") is None
    js.velocity = [2.0]
    assert convert.wheel_speeds_of(js, "wheel_left_joint", "wheel_right_joint") is None
