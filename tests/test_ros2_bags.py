"""ROS 2 bags (flatrack.ros2.bags, flatrack replay, flatrack run --bag): written and read back, opened by
rosbags' own reader and by a plain MCAP record walker, a simulated run replayed to its own commands, and
hostile bags refused with one line."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.interfaces import QosDurability  # noqa: E402
from rosbags.rosbag2 import Reader, StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from ruamel.yaml import YAML  # noqa: E402

import flatrack  # noqa: E402
from flatrack.core.gains import Gains  # noqa: E402
from flatrack.apps.cli import main  # noqa: E402
from flatrack.core.limits import MAX_BAG_BYTES  # noqa: E402
from flatrack.errors import FlatrackError, ScenarioError  # noqa: E402
from flatrack.ros2 import bags  # noqa: E402
from flatrack.ros2.config import load_node_config  # noqa: E402
from flatrack.simulation.controllers import make_controller  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The shipped pair: a sampled TurtleBot3 circle at 50 Hz and the node with its robot, gains and reference.
SCENARIO = ROOT / "examples" / "ros2" / "sampled_circle.toml"
NODE = ROOT / "examples" / "ros2" / "sampled_circle_node.toml"

PER_STEP = {"/odom": "nav_msgs/msg/Odometry", "/tf": "tf2_msgs/msg/TFMessage",
            "/joint_states": "sensor_msgs/msg/JointState", "/cmd_vel": "geometry_msgs/msg/TwistStamped",
            "/flatrack/reference": "geometry_msgs/msg/PoseStamped"}


def _scenario(duration: float = 4.0, a: float | None = None):
    """The shipped scenario, ``duration`` s long (4 s: 201 samples), with double-root gains ``a`` if given."""
    scenario = flatrack.load_scenario(SCENARIO)
    scenario = scenario.replace(simulation=replace(scenario.simulation, duration=duration))
    if a is not None:
        scenario = scenario.replace(controller=replace(scenario.controller, gains=Gains.double_root(a)))
    return scenario


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A sampled 4 s run at 50 Hz (201 samples) of the shipped scenario, and its bag."""
    tmp = tmp_path_factory.mktemp("bag")
    scenario = _scenario()
    result = flatrack.simulate(scenario)
    bag = bags.write_run_bag(result, tmp / "run.mcap")
    return tmp, scenario, result, bag


# --------------------------------------------------------------------------- written and read back


def test_a_written_bag_reads_back_with_the_runs_values(run):
    _, scenario, result, bag = run
    series = bags.read_bag(bag)
    n = len(result.t)
    assert series.topics == {**{t: (k, n) for t, k in PER_STEP.items()}, "/plan": ("nav_msgs/msg/Path", 1)}
    odom = series.odometry
    # Stamps: t rounded to whole ns, integers (exact). Positions: float64 in CDR keep every bit (exact).
    np.testing.assert_array_equal(odom.stamp, np.round(result.t * 1e9).astype(np.int64))
    np.testing.assert_array_equal(odom.position[:, :2], result.state[:, :2])
    # Heading through a quaternion and atan2: a few ulps of pi (measured 4e-16 rad).
    np.testing.assert_allclose(np.unwrap(odom.yaw), result.theta, rtol=0, atol=1e-14)
    assert (odom.frame_id, odom.child_frame_id) == ("odom", "base_link")
    # The twist is the command held since the previous step (zero-order hold), the initial speed first.
    np.testing.assert_array_equal(odom.linear[1:, 0], result.commands["v"][:-1])
    np.testing.assert_array_equal(odom.angular[1:, 2], result.commands["omega"][:-1])
    assert odom.linear[0, 0] == result.u[0] and odom.angular[0, 2] == 0.0
    assert not odom.pose_variance.any() and not odom.twist_variance.any()
    cmd = series.commands
    np.testing.assert_array_equal(cmd.v, result.commands["v"])
    np.testing.assert_array_equal(cmd.omega, result.commands["omega"])
    # Wheel speeds: the robot's kinematics of the twist (rad/s); angles their integral over each held step.
    left, right = scenario.controller.robot.wheel_speeds(odom.linear[:, 0], odom.angular[:, 2])
    js = series.joint_states
    assert js.names == ("wheel_left_joint", "wheel_right_joint")
    np.testing.assert_allclose(js.velocity, np.stack([left, right], 1), rtol=1e-15, atol=0)
    np.testing.assert_allclose(np.diff(js.position, axis=0), js.velocity[1:] * 0.02, rtol=1e-9, atol=1e-15)
    assert series.imu is None


def test_the_plan_and_reference_pose_are_the_reference(run):
    _, scenario, result, bag = run
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        plan = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == "/plan"]
        poses = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == "/flatrack/reference"]
    assert len(plan) == 1 and len(plan[0].poses) == len(result.t)
    from flatrack.core.limits import MAX_PLAN_POSES

    assert bags.BAG_PLAN_POSES <= MAX_PLAN_POSES                   # a written plan is one the node takes
    xy = np.array([(p.pose.position.x, p.pose.position.y) for p in plan[0].poses])
    np.testing.assert_array_equal(xy, result.reference[:, 0, :])
    stamps = np.array([p.header.stamp.sec * 10 ** 9 + p.header.stamp.nanosec for p in plan[0].poses])
    np.testing.assert_array_equal(stamps, np.round(result.t * 1e9))
    # Heading along the reference velocity: the circle's tangent (closed form), to a few ulps.
    q = np.array([(p.pose.orientation.z, p.pose.orientation.w) for p in poses])
    yaw = 2 * np.arctan2(q[:, 0], q[:, 1])
    ref_v = result.reference[:, 1, :]
    np.testing.assert_allclose(np.cos(yaw), ref_v[:, 0] / np.hypot(*ref_v.T), atol=1e-12)
    np.testing.assert_allclose(np.sin(yaw), ref_v[:, 1] / np.hypot(*ref_v.T), atol=1e-12)


def test_a_continuous_run_records_its_speed_state_as_the_twist(tmp_path):
    # No limits: a bound would make the continuous closed loop discontinuous (and slow to integrate).
    text = SCENARIO.read_text().replace('preset = "turtlebot3_burger"', "wheel_radius = 0.033\ntrack_width = 0.16")
    text = text.replace('mode = "sampled"\nrate_hz = 50.0', 'mode = "continuous"\noutput_rate_hz = 50.0')
    (tmp_path / "scenario.toml").write_text(text.replace("duration = 20.0", "duration = 4.0"))
    result = flatrack.simulate(flatrack.load_scenario(tmp_path / "scenario.toml"))
    assert result.info["mode"] == "continuous"
    series = bags.read_bag(bags.write_run_bag(result, tmp_path / "c.mcap"))
    np.testing.assert_array_equal(series.odometry.linear[:, 0], result.u)
    np.testing.assert_array_equal(series.odometry.angular[:, 2], result.commands["omega"])


# --------------------------------------------------------------------------- opened independently


def _records(data: bytes):
    """(opcode, body) of every MCAP record, descending into uncompressed chunks (MCAP spec, not rosbags)."""
    assert data[:8] == b"\x89MCAP0\r\n" and data[-8:] == b"\x89MCAP0\r\n"
    pos = 8
    while pos < len(data) - 8:
        op, size = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        body = data[pos + 9:pos + 9 + size]
        pos += 9 + size
        yield op, body
        if op == 0x06:                                      # chunk: times, sizes, crc, compression, records
            comp_len = struct.unpack_from("<I", body, 28)[0]
            assert body[32:32 + comp_len] == b""             # rosbags writes uncompressed chunks by default
            inner = body[32 + comp_len + 8:]
            ipos = 0
            while ipos < len(inner):
                iop, isize = inner[ipos], struct.unpack_from("<Q", inner, ipos + 1)[0]
                yield iop, inner[ipos + 9:ipos + 9 + isize]
                ipos += 9 + isize


def _string(body: bytes, pos: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", body, pos)[0]
    return body[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def _string_map(body: bytes, pos: int) -> dict:
    end = pos + 4 + struct.unpack_from("<I", body, pos)[0]
    pos += 4
    out = {}
    while pos < end:
        key, pos = _string(body, pos)
        out[key], pos = _string(body, pos)
    return out


@pytest.mark.parametrize("distro", ["jazzy", "humble"])
def test_the_mcap_file_is_a_rosbag2_bag_to_rosbags_and_to_the_mcap_spec(tmp_path, run, distro):
    _, _, result, _ = run
    bag = bags.write_run_bag(result, tmp_path / f"{distro}.mcap", distro=distro)
    store = get_typestore(getattr(Stores, f"ROS2_{distro.upper()}"))
    n = len(result.t)
    # rosbags' own reader (no flatrack code): topics, types, counts, RIHS01 hashes, a decoded message.
    with Reader(bag) as reader:
        found = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert found == {**{t: (k, n) for t, k in PER_STEP.items()}, "/plan": ("nav_msgs/msg/Path", 1)}
        odom = next(c for c in reader.connections if c.topic == "/odom")
        qos = {c.topic: c.ext.offered_qos_profiles[0].durability for c in reader.connections}
        first = next(store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages([odom]))
    assert qos["/plan"] == QosDurability.TRANSIENT_LOCAL and qos["/odom"] == QosDurability.VOLATILE
    assert (first.pose.pose.position.x, first.pose.pose.position.y) == (result.x[0], result.y[0])
    # The file itself, record by record: profile ros2, schemas ros2msg with the distro's definitions,
    # channels cdr, and the rosbag2 metadata that ros2 bag reads from an MCAP file.
    data = bag.read_bytes()
    records = list(_records(data))
    header = next(body for op, body in records if op == 0x01)
    assert _string(header, 0)[0] == "ros2"
    schemas = {}
    for op, body in records:
        if op == 0x03:
            name, pos = _string(body, 2)
            encoding, pos = _string(body, pos)
            schemas[name] = (encoding, _string(body, pos)[0])
    assert set(schemas) == set(PER_STEP.values()) | {"nav_msgs/msg/Path"}
    for name, (encoding, text) in schemas.items():
        assert encoding == "ros2msg" and text == store.generate_msgdef(name, ros_version=2)[0]
    channels = {}
    for op, body in records:
        if op == 0x04:
            topic, pos = _string(body, 4)
            encoding, pos = _string(body, pos)
            channels[struct.unpack_from("<H", body, 0)[0]] = (topic, encoding, _string_map(body, pos))
    assert all(enc == "cdr" and "offered_qos_profiles" in meta for _, enc, meta in channels.values())
    counts = {}
    for op, body in records:
        if op == 0x05:
            topic = channels[struct.unpack_from("<H", body, 0)[0]][0]
            counts[topic] = counts.get(topic, 0) + 1
    assert counts == {**{t: n for t in PER_STEP}, "/plan": 1}
    meta = next(body for op, body in records if op == 0x0C)
    name, pos = _string(meta, 0)
    assert name == "rosbag2"
    info = YAML(typ="safe").load(_string_map(meta, pos)["serialized_metadata"])
    assert info["version"] == 8 and info["storage_identifier"] == "mcap" and info["message_count"] == 5 * n + 1
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes["/odom"] == store.hash_rihs01("nav_msgs/msg/Odometry")


@pytest.mark.parametrize("distro", ["jazzy", "humble"])
def test_foxgloves_own_mcap_reader_decodes_every_message_from_the_files_schemas(tmp_path, run, distro):
    """Foxglove's MCAP libraries (``mcap``, ``mcap-ros2-support``: no rosbags, no flatrack) decode every
    message from the ros2msg schema text in the file alone, as Foxglove does, to the run's values."""
    reader_module = pytest.importorskip("mcap.reader")
    decoder = pytest.importorskip("mcap_ros2.decoder")
    _, _, result, _ = run
    bag = bags.write_run_bag(result, tmp_path / f"{distro}.mcap", distro=distro)
    n = len(result.t)
    with bag.open("rb") as fh:
        reader = reader_module.make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            **{k: "ros2msg" for k in PER_STEP.values()}, "nav_msgs/msg/Path": "ros2msg"}
        assert summary.statistics.message_count == 5 * n + 1
        assert [m.name for m in reader.iter_metadata()] == ["rosbag2"]
        decoded = {}
        for _, channel, message, msg in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append((message.log_time, msg))
    assert {t: len(v) for t, v in decoded.items()} == {**{t: n for t in PER_STEP}, "/plan": 1}
    odom = [m for _, m in decoded["/odom"]]
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in odom])
    np.testing.assert_array_equal(xy, result.state[:, :2])                # float64 bits, as written
    q = np.array([(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in odom])
    np.testing.assert_allclose(np.unwrap(2 * np.arctan2(q[:, 0], q[:, 1])), result.theta, rtol=0, atol=1e-14)
    np.testing.assert_array_equal([m.twist.linear.x for _, m in decoded["/cmd_vel"]], result.commands["v"])
    np.testing.assert_array_equal([t for t, _ in decoded["/odom"]], np.round(result.t * 1e9))
    assert [m.transforms[0].child_frame_id for _, m in decoded["/tf"]][:1] == ["base_link"]
    assert len(decoded["/plan"][0][1].poses) == n


def test_a_bag_folder_is_what_ros2_bag_record_writes(tmp_path, run):
    _, _, result, _ = run
    folder = bags.write_run_bag(result, tmp_path / "rec")
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "rec.mcap"]
    with Reader(folder) as reader:                   # the folder reader: metadata.yaml, then the MCAP file
        assert reader.message_count == 5 * len(result.t) + 1
    assert len(bags.read_bag(folder).odometry.stamp) == len(result.t)
    with pytest.raises(FlatrackError, match="exists already"):
        bags.write_run_bag(result, folder)


def test_bags_written_by_rosbags_itself_read_with_imu_twist_commands_and_zstd_chunks(tmp_path):
    """A bag from another writer (rosbags, zstd-compressed chunks): IMU, plain Twist commands, joint states
    that name the joints in another order and leave one out."""
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    path = tmp_path / "foreign"
    stamp = T["builtin_interfaces/msg/Time"]
    header = lambda k: T["std_msgs/msg/Header"](stamp=stamp(sec=k, nanosec=5), frame_id="odom")  # noqa: E731
    vec = T["geometry_msgs/msg/Vector3"]
    quat = lambda yaw: T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2))  # noqa: E731
    writer = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    from rosbags.rosbag2 import CompressionFormat, CompressionMode

    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        imu = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store)
        cmd = writer.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=store)
        joints = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        for k in range(3):
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=k, y=2.0 * k, z=0.0),
                                               orientation=quat(0.5 * k))
            twist = T["geometry_msgs/msg/Twist"](linear=vec(x=0.1 * k, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=k))
            msg = T["nav_msgs/msg/Odometry"](
                header=header(k), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.arange(36.0)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
            writer.write(odom, k * 10 ** 9 + 7, store.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
            imu_msg = T["sensor_msgs/msg/Imu"](header=header(k), orientation=quat(-0.25 * k),
                                              orientation_covariance=np.zeros(9), angular_velocity=vec(x=0.0, y=0.0, z=3.0),
                                              angular_velocity_covariance=np.zeros(9),
                                              linear_acceleration=vec(x=0.0, y=0.0, z=9.81),
                                              linear_acceleration_covariance=np.zeros(9))
            writer.write(imu, k * 10 ** 9 + 8, store.serialize_cdr(imu_msg, "sensor_msgs/msg/Imu"))
            writer.write(cmd, k * 10 ** 9 + 9, store.serialize_cdr(twist, "geometry_msgs/msg/Twist"))
            names = ["right", "left"] if k < 2 else ["left"]
            js = T["sensor_msgs/msg/JointState"](header=header(k), name=names, position=np.zeros(len(names)),
                                                 velocity=np.arange(1.0, len(names) + 1), effort=np.zeros(0))
            writer.write(joints, k * 10 ** 9 + 9, store.serialize_cdr(js, "sensor_msgs/msg/JointState"))
    mcap = path / "foreign.mcap"
    with Reader(mcap) as reader:
        assert {c.msgcount for c in reader.connections} == {3}
    series = bags.read_bag(mcap)
    np.testing.assert_array_equal(series.odometry.stamp, [5, 10 ** 9 + 5, 2 * 10 ** 9 + 5])
    np.testing.assert_array_equal(series.odometry.log_time, [7, 10 ** 9 + 7, 2 * 10 ** 9 + 7])
    np.testing.assert_allclose(series.odometry.yaw, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_array_equal(series.odometry.pose_variance[0], np.arange(36.0)[::7])   # the diagonal
    np.testing.assert_allclose(series.imu.yaw, [0.0, -0.25, -0.5], atol=1e-15)
    np.testing.assert_array_equal(series.imu.angular_velocity[:, 2], 3.0)
    # Plain Twist: stamped with its bag time.
    np.testing.assert_array_equal(series.commands.stamp, [9, 10 ** 9 + 9, 2 * 10 ** 9 + 9])
    np.testing.assert_array_equal(series.commands.omega, [0.0, 1.0, 2.0])
    js = series.joint_states
    assert js.names == ("right", "left")
    np.testing.assert_array_equal(js.velocity_of("left"), [2.0, 2.0, 1.0])
    np.testing.assert_array_equal(js.velocity_of("right")[:2], [1.0, 1.0])
    assert np.isnan(js.velocity_of("right")[2])


# --------------------------------------------------------------------------- replay


def test_the_replay_of_a_simulated_run_gives_its_commands(run):
    """Same controller, same measurements: the commands equal the run's. The one difference between the
    loops is time: the replay's is the bag stamp, k dt rounded to 1 ns, so the speed-state advance and
    the reference see times within 0.5 ns of the simulation's; with accelerations below 10 m/s^2 and
    turn-rate rates below 1e3 rad/s^2 that moves a command by under 1e-6, and 1e-9 (m/s, rad/s) leaves
    the claim sharp (measured: 1e-14)."""
    tmp, scenario, result, bag = run
    series = bags.read_bag(bag)
    replayed = bags.replay_node(series, load_node_config(NODE))
    np.testing.assert_allclose(replayed.commands["v"], result.commands["v"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(replayed.commands["omega"], result.commands["omega"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(replayed.commands["e_x"], result.error[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(replayed.commands["saturated"], result.commands["saturated"])
    np.testing.assert_array_equal(replayed.recorded_v, result.commands["v"])       # the recorded, as written
    # The controller of the scenario itself (not through the node file) agrees too; other gains do not.
    again = bags.replay(series, make_controller(scenario))
    np.testing.assert_allclose(again.commands["omega"], result.commands["omega"], rtol=0, atol=1e-9)
    other = _scenario(a=2.0)
    assert np.max(np.abs(bags.replay(series, make_controller(other)).commands["omega"]
                         - result.commands["omega"])) > 1e-2


def test_the_replay_feeds_the_odometry_twist_the_imu_heading_and_the_wheels_when_asked(run):
    """Against the controller stepped by hand on the same measurements (the oracle)."""
    _, scenario, _, bag = run
    series = bags.read_bag(bag)
    odom = series.odometry
    yaw = np.unwrap(odom.yaw)
    oracle = make_controller(scenario)
    oracle.reset(0.0, float(odom.linear[0, 0]))
    wheels = series.joint_states.velocity * 1.1
    js = bags.JointStates(series.joint_states.stamp, series.joint_states.log_time, series.joint_states.names,
                          series.joint_states.position, wheels)
    fed = bags.BagSeries(series.source, odom, None, js, series.commands, series.topics)
    expected = []
    for k in range(len(odom.stamp)):
        v = odom.linear[k, 0]
        m = flatrack.Measurement(odom.position[k, 0], odom.position[k, 1], yaw[k], vx=v * np.cos(yaw[k]),
                                 vy=v * np.sin(yaw[k]), wheel_left=wheels[k, 0], wheel_right=wheels[k, 1])
        expected.append(oracle.step(odom.stamp[k] * 1e-9, m).omega)
    got = bags.replay(fed, make_controller(scenario), velocity="odometry",
                      joints=("wheel_left_joint", "wheel_right_joint"))
    np.testing.assert_array_equal(got.commands["omega"], expected)   # the same calls in the same process
    with pytest.raises(FlatrackError, match="no joint 'nope'"):
        bags.replay(fed, make_controller(scenario), joints=("nope", "wheel_right_joint"))
    with pytest.raises(FlatrackError, match="imu_heading needs IMU"):
        bags.replay(series, make_controller(scenario), imu_heading=True)


def test_flatrack_run_bag_and_flatrack_replay_on_the_command_line(tmp_path, capsys):
    bag = tmp_path / "cli $\\frac{a$.mcap"                # shown as typed in the figure titles (no mathtext)
    assert main(["run", str(SCENARIO), "--out", str(tmp_path / "out"), "--no-plots", "-q", "--bag", str(bag)]) == 0
    assert main(["replay", str(bag), str(NODE), "--out", str(tmp_path / "rep")]) == 0
    out = capsys.readouterr().out
    assert "1001 odometry messages over 20 s, 1001 recorded commands" in out
    import json

    metrics = json.loads((tmp_path / "rep" / "replay.json").read_text())
    assert metrics["steps"] == 1001 and metrics["recorded_commands"] == 1001
    assert metrics["omega_max_abs_diff_rad_s"] < 1e-9 and metrics["units"]["omega_max_abs_diff_rad_s"] == "rad/s"
    header = (tmp_path / "rep" / "replay.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == flatrack.apps.replay.CSV_COLUMNS
    assert {p.name for p in (tmp_path / "rep").iterdir()} == {"replay.csv", "replay.json", "replay_commands.png",
                                                              "replay_path.png"}


# --------------------------------------------------------------------------- hostile bags


def _truncated(run, tmp: Path) -> Path:
    data = run[3].read_bytes()
    path = tmp / "truncated.mcap"
    path.write_bytes(data[:len(data) // 2])
    return path


def _hostile(kind: str, run, tmp: Path) -> tuple[Path, str]:
    if kind == "fifo":
        os.mkfifo(tmp / "fifo.mcap")
        return tmp / "fifo.mcap", "FIFO"
    if kind == "symlink":
        os.symlink(run[3], tmp / "link.mcap")
        return tmp / "link.mcap", "symbolic link"
    if kind == "truncated":
        return _truncated(run, tmp), "not a readable MCAP bag"
    if kind == "huge":
        path = tmp / "huge.mcap"
        with path.open("wb") as fh:
            fh.truncate(MAX_BAG_BYTES + 1)             # sparse: no disk is used
        return path, "is larger than 4096 MiB"
    if kind == "garbage":
        (tmp / "garbage.mcap").write_bytes(os.urandom(4096))
        return tmp / "garbage.mcap", "not a readable MCAP bag"
    if kind == "empty":
        (tmp / "empty.mcap").write_bytes(b"")
        return tmp / "empty.mcap", "not a readable MCAP bag"
    if kind == "device":
        return Path("/dev/zero"), "character device"
    if kind == "missing":
        return tmp / "none.mcap", "file not found"
    raise AssertionError(kind)


HOSTILE = ("fifo", "symlink", "truncated", "huge", "garbage", "empty", "device", "missing")


@pytest.mark.parametrize("kind", HOSTILE)
def test_hostile_bags_are_refused_with_one_line(run, tmp_path, kind):
    path, words = _hostile(kind, run, tmp_path)
    with pytest.raises(ScenarioError) as info:
        bags.read_bag(path)
    text = str(info.value)
    assert words in text and "\n" not in text and text.startswith(str(path))


def test_hostile_bags_on_the_command_line_exit_2_with_one_line_and_no_traceback(run, tmp_path):
    node = NODE
    cases = [_hostile(kind, run, tmp_path) for kind in ("fifo", "symlink", "truncated", "huge")]
    procs = [subprocess.run([sys.executable, "-m", "flatrack.apps.cli", "replay", str(path), str(node), "--out",
                             str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
             for path, _ in cases]
    for (path, words), proc in zip(cases, procs):
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert proc.stderr.startswith("flatrack: error: ") and words in proc.stderr


def test_run_bag_is_checked_before_the_simulation(tmp_path, capsys):
    scenario = SCENARIO
    (tmp_path / "taken").write_text("")
    for bag, words in ((tmp_path / "no" / "such" / "x.mcap", "does not exist"), (tmp_path, "exists already"),
                       (tmp_path / "taken", "exists already")):
        assert main(["run", str(scenario), "--out", str(tmp_path / "o"), "-q", "--bag", str(bag)]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1
        assert not (tmp_path / "o" / "metrics.json").exists()
    assert main(["run", str(scenario), "--out", str(tmp_path / "o"), "-q", "--bag", str(tmp_path / "x.mcap"),
                 "--bag-distro", "kinetic"]) == 2
    assert "distro must be one of humble, jazzy" in capsys.readouterr().err


def test_a_symlink_named_as_the_output_is_replaced_not_followed(run, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    os.symlink(victim, tmp_path / "out.mcap")
    bags.write_run_bag(run[2], tmp_path / "out.mcap")
    assert victim.read_text() == "keep" and not (tmp_path / "out.mcap").is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap", "victim.txt"]   # no temporary left


def test_message_count_and_chunk_caps_refuse_before_decoding(run, monkeypatch):
    bag = run[3]
    monkeypatch.setattr(bags, "MAX_BAG_MESSAGES", 100)        # odometry, joint states, commands: 3 x 201
    with pytest.raises(ScenarioError, match=r"holds 603 messages on the topics read, more than 100"):
        bags.read_bag(bag)
    monkeypatch.undo()
    monkeypatch.setattr(bags, "MAX_BAG_CHUNK_BYTES", 1000)
    with pytest.raises(ScenarioError, match="a chunk holds .* more than 1000 bytes per chunk"):
        bags.read_bag(bag)
    monkeypatch.undo()
    monkeypatch.setattr(bags, "MAX_BAG_SUMMARY_BYTES", 1000)   # the bag's index takes 7.7 kB
    with pytest.raises(ScenarioError, match=r"its summary \(index\) is larger than 1000 bytes"):
        bags.read_bag(bag)


def test_a_compressed_chunk_is_measured_within_its_bound_not_inflated():
    from backports import zstd
    import lz4.frame

    bomb = zstd.compress(bytes(64 * 1024 ** 2))        # 64 MiB of zeros in a few kB
    assert len(bomb) < 10 ** 5
    assert bags._decompressed_size(bomb, "zstd", 1000) == 1001
    assert bags._decompressed_size(bomb, "zstd", 64 * 1024 ** 2) == 64 * 1024 ** 2
    assert bags._decompressed_size(lz4.frame.compress(bytes(10 ** 6)), "lz4", 1000) > 1000
    with pytest.raises(ValueError, match="truncated"):
        bags._decompressed_size(bomb[:len(bomb) // 2], "zstd", 64 * 1024 ** 2)


def _bag_with(tmp: Path, topic: str, msgtype: str, raw: bytes) -> Path:
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp / "b", version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.write(writer.add_connection(topic, msgtype, typestore=store), 1, raw)
    return tmp / "b" / "b.mcap"


def test_wrong_types_missing_odometry_and_undecodable_messages_are_one_line(tmp_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    pose = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    raw = store.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped")
    cases = [("/odom", "geometry_msgs/msg/PoseStamped", raw,
              "/odom: has type geometry_msgs/msg/PoseStamped, expected nav_msgs/msg/Odometry"),
             ("/pose", "geometry_msgs/msg/PoseStamped", raw, "has no /odom topic (nav_msgs/msg/Odometry); topics: /pose"),
             ("/odom", "nav_msgs/msg/Odometry", b"\x00\x01\x00\x00\x07", "/odom: message 0 does not decode")]
    for k, (topic, msgtype, data, words) in enumerate(cases):
        folder = tmp_path / str(k)
        folder.mkdir()
        with pytest.raises(ScenarioError) as info:
            bags.read_bag(_bag_with(folder, topic, msgtype, data))
        assert words in str(info.value) and "\n" not in str(info.value)


def _with_odometry(series, **changes):
    from dataclasses import replace

    return bags.BagSeries(series.source, replace(series.odometry, **changes), series.imu, series.joint_states,
                          series.commands, series.topics)


def test_the_node_rules_a_gap_restarts_from_rest_older_stamps_are_dropped_other_frames_refused(run):
    tmp, scenario, _, bag = run
    config = load_node_config(NODE)
    series = bags.read_bag(bag)
    # A 1 s gap (longer than the 0.5 s timeout) in the receive times before message 100: the node goes
    # stale and restarts the controller from rest at that time; the oracle does the same by hand.
    log = series.odometry.log_time.copy()
    log[100:] += 10 ** 9
    gapped = bags.replay_node(_with_odometry(series, log_time=log), config)
    assert np.flatnonzero(gapped.commands["restarted"]).tolist() == [100]
    fresh = config.build_controller()
    fresh.reset(gapped.t[100], 0.0)
    m = flatrack.Measurement(gapped.x[100], gapped.y[100], gapped.theta[100])
    assert gapped.commands["omega"][100] == fresh.step(gapped.t[100], m).omega    # same calls: exact
    plain = bags.replay_node(series, config)
    assert not plain.commands["restarted"].any() and plain.commands["v"][100] != gapped.commands["v"][100]
    # A repeated stamp is dropped, as the node drops it.
    stamp = series.odometry.stamp.copy()
    stamp[50] = stamp[49]
    dropped = bags.replay_node(_with_odometry(series, stamp=stamp), config)
    assert dropped.dropped == 1 and len(dropped.t) == len(stamp) - 1 and 49 * 0.02 in list(np.round(dropped.t, 12))
    with pytest.raises(FlatrackError, match="in frame 'map', not node.frames.world = 'odom'"):
        bags.replay_node(_with_odometry(series, frame_id="map"), config)


def test_damaged_bags_read_or_fail_with_one_line_never_otherwise(run, tmp_path):
    """Truncations at every 1/120 of the file and 150 random byte changes (seeded) of a valid bag: each
    reads (a changed value) or is one ScenarioError line; nothing else escapes."""
    short = flatrack.simulate(_scenario(duration=0.2))                 # 11 samples: fast reads
    data = bags.write_run_bag(short, tmp_path / "short.mcap").read_bytes()
    rng = np.random.default_rng(7)
    damaged = [data[:n] for n in np.linspace(0, len(data) - 1, 120).astype(int)]
    for _ in range(150):
        at = int(rng.integers(0, len(data) - 8))
        size = int(rng.choice([1, 4, 8]))
        damaged.append(data[:at] + rng.integers(0, 256, size, dtype=np.uint8).tobytes() + data[at + size:])
    path = tmp_path / "damaged.mcap"
    refused = 0
    for blob in damaged:
        path.write_bytes(blob)
        try:
            bags.read_bag(path)
        except ScenarioError as exc:
            assert "\n" not in str(exc)
            refused += 1
    assert refused >= 120                                   # every truncation at least


def test_channel_records_are_bounded_before_rosbags_parses_their_qos(run, monkeypatch):
    monkeypatch.setattr(bags, "MAX_BAG_CHANNEL_BYTES", 500)     # the bag's 6 channels take about 1.7 kB
    with pytest.raises(ScenarioError, match=r"its channel records \(topics and their QoS\) exceed 500 bytes"):
        bags.read_bag(run[3])
