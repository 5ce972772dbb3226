"""ROS 2 bags (MCAP) in and out: a run written as a bag, a bag read into time series, a controller replayed on one.

- :func:`write_run_bag`: a :class:`~flatrack.simulation.result.SimulationResult` as a ROS 2 bag:
  one MCAP file with the ``ros2`` profile and the rosbag2 metadata inside, or a bag folder
  (``metadata.yaml`` and the MCAP file) as ``ros2 bag record -s mcap`` writes it, for ``ros2 bag
  play`` and Foxglove: odometry, the reference as a path and per-step pose, commands, wheel joint
  states and TF.
- :func:`read_bag`: odometry (and IMU, joint states, commands where present) of a bag as NumPy
  arrays with their stamps, bounded against hostile files (see below).
- :func:`replay`: a controller stepped offline on a bag's odometry, with the commands it would
  have sent next to the recorded ones.

Frames and units: poses in the world frame (``frames.world``, ``odom``), m and rad (heading CCW
from the x axis), twists in the robot's frame (``base_link``: ``linear.x`` forward speed, m/s;
``angular.z`` turn rate, rad/s), stamps in integer nanoseconds of ROS time.

Hostile input: a bag is read only if it is a regular file (not a symbolic link, FIFO, device or
directory) of at most :data:`~flatrack.core.limits.MAX_BAG_BYTES`, checked before it is opened and
again on the open descriptor (:func:`flatrack.safe_files.open_checked`); its channel records are
bounded (:data:`~flatrack.core.limits.MAX_BAG_CHANNEL_BYTES`) before rosbags parses their QoS
text; it must be an indexed MCAP file (a summary section and a chunk
index, as rosbag2 and rosbags write); every chunk's decompressed size is checked against
:data:`~flatrack.core.limits.MAX_BAG_CHUNK_BYTES` (and their sum against ``MAX_BAG_BYTES``) and
compressed chunks are decompressed once with that bound before rosbags reads them; the messages
of the topics read are counted against :data:`~flatrack.core.limits.MAX_BAG_MESSAGES` from the
index and again while reading. Every problem is one :class:`~flatrack.errors.ScenarioError` line
naming the file (and the topic).
"""

from __future__ import annotations

import functools
import os
import shutil
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from flatrack.core.limits import (MAX_BAG_BYTES, MAX_BAG_CHANNEL_BYTES, MAX_BAG_CHUNK_BYTES, MAX_BAG_JOINTS,
                                  MAX_BAG_MESSAGES, MAX_BAG_SUMMARY_BYTES, count_text)
from flatrack.core.parameters import default
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.extras import require
from flatrack.ros2 import convert
from flatrack.ros2.config import NodeConfig, resolve_topic
from flatrack.ros2.messages import DISTROS
from flatrack.safe_files import atomic_output, open_checked, temp_path

__all__ = ["BagNames", "Odometry", "Imu", "JointStates", "Commands", "BagSeries", "ReplayResult",
           "write_run_bag", "check_bag_output", "typestore", "read_bag", "replay", "replay_node",
           "BAG_PLAN_POSES"]

#: The rosbag2 metadata version written: Jazzy's.
_BAG_VERSION = 8
#: Poses of the written ``nav_msgs/Path`` at most (the reference is sampled evenly in time): a display's
#: worth, and a plan the node accepts (:data:`~flatrack.core.limits.MAX_PLAN_POSES`).
BAG_PLAN_POSES = 10_000

_ODOMETRY = "nav_msgs/msg/Odometry"
_IMU = "sensor_msgs/msg/Imu"
_JOINT_STATE = "sensor_msgs/msg/JointState"
_TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
_TWIST = "geometry_msgs/msg/Twist"
_PATH = "nav_msgs/msg/Path"
_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
_TF = "tf2_msgs/msg/TFMessage"


def _node_topic(key: str) -> str:
    """A node file's default topic, fully qualified in the default namespace."""
    return resolve_topic(default(f"node.topics.{key}"), default("node.namespace"))


@dataclass(frozen=True)
class BagNames:
    """Topic names, frame ids and wheel joint names of a bag: a node file's defaults (``/odom``,
    ``/cmd_vel``, ``/plan``, frames ``odom`` and ``base_link``, TurtleBot3's wheel joints), and ROS 2's
    usual ``/joint_states``, ``/imu`` and ``/tf``.

    Attributes
    ----------
    odom, cmd_vel, plan, reference, joint_states, imu, tf : str
        Topics: ``nav_msgs/Odometry``, ``geometry_msgs/TwistStamped`` (or ``Twist`` when read),
        ``nav_msgs/Path`` (the whole reference), ``geometry_msgs/PoseStamped`` (the reference at each
        step), ``sensor_msgs/JointState``, ``sensor_msgs/Imu``, ``tf2_msgs/TFMessage``.
    world, base : str
        Frame ids of the odometry pose and the plan (``world``) and of the robot (``base``).
    left, right : str
        The wheels' joint names.
    """

    odom: str = _node_topic("odom")
    cmd_vel: str = _node_topic("cmd_vel")
    plan: str = _node_topic("plan")
    reference: str = "/flatrack/reference"
    joint_states: str = "/joint_states"
    imu: str = "/imu"
    tf: str = "/tf"
    world: str = default("node.frames.world")
    base: str = default("node.frames.base")
    left: str = default("node.joints.left")
    right: str = default("node.joints.right")

    @classmethod
    def of(cls, config: NodeConfig) -> "BagNames":
        """The names a node with ``config`` uses (its topics where it has them, else these defaults)."""
        t, d = config.topics, cls()
        return cls(odom=t.odom, cmd_vel=t.cmd_vel, plan=t.plan or d.plan, joint_states=t.joint_states or d.joint_states,
                   imu=t.imu or d.imu, world=config.frames.world, base=config.frames.base, left=config.joints.left,
                   right=config.joints.right)


# --------------------------------------------------------------------------- small helpers


def _rosbags(feature: str):
    """rosbags' ``rosbag2`` module (one :class:`MissingExtraError` line without ``[ros2]``)."""
    require("rosbags", feature=feature)
    from rosbags import rosbag2  # noqa: PLC0415 (the extra, on first use)

    return rosbag2


def typestore(distro: str | None = None, feature: str = "a ROS 2 bag"):
    """The rosbags typestore of ``distro``'s message definitions (default: a node file's ``node.distro``);
    one FlatrackError line for another distro."""
    distro = default("node.distro") if distro is None else distro
    if distro not in DISTROS:
        raise FlatrackError(f"{feature}: distro must be one of {', '.join(DISTROS)}, got {distro!r}")
    _rosbags(feature)
    return _store_of(distro)


_MAX_STAMP_NS = (2 ** 31 - 1) * 1_000_000_000      # builtin_interfaces/Time.sec is an int32


@functools.lru_cache(maxsize=None)
def _store_of(distro: str):
    """Built once per process (about 20 ms): flatrack only reads from it, never registers types."""
    from rosbags import typesys  # noqa: PLC0415

    return typesys.get_typestore(getattr(typesys.Stores, f"ROS2_{distro.upper()}"))


def _stamp(types, ns: int):
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


# --------------------------------------------------------------------------- writing


def check_bag_output(path: str | Path, option: str = "--bag") -> Path:
    """``path`` as a bag output, checked before any work starts: its folder exists and is writable; a name
    ending in ``.mcap`` is a file (an existing file or symbolic link there is replaced, never followed),
    another name a bag folder as ``ros2 bag record -o`` makes, which must not exist yet.

    Raises
    ------
    FlatrackError
        One line naming the option and the path.
    """
    target = Path(path)
    if target.name in ("", ".", ".."):
        raise FlatrackError(f"{option} {path}: give a file name (OUT.mcap) or a new folder name")
    folder = target.parent
    if not folder.is_dir():
        raise FlatrackError(f"{option} {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FlatrackError(f"{option} {path}: the folder {folder} is not writable")
    if target.suffix == ".mcap":
        if target.is_dir() and not target.is_symlink():
            raise FlatrackError(f"{option} {path}: is a directory, not a file")
    elif os.path.lexists(target):
        raise FlatrackError(f"{option} {path}: exists already (a bag folder is never overwritten; "
                            f"give a new name, or OUT.mcap for one file)")
    return target


@dataclass(frozen=True)
class _RunSeries:
    """What a bag of a run holds, per sample: stamps (ns), pose, body twist, wheels, reference."""

    stamps: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    wheel_speed: np.ndarray
    wheel_angle: np.ndarray
    cmd_v: np.ndarray
    cmd_omega: np.ndarray
    ref_xy: np.ndarray
    ref_yaw: np.ndarray


def _reference_heading(velocity: np.ndarray, start: float) -> np.ndarray:
    """Heading of the reference velocity (N, 2), rad; where the reference is at rest, the last heading."""
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    yaw = np.arctan2(velocity[:, 1], velocity[:, 0])
    moving = speed > 1e-9
    last = np.maximum.accumulate(np.where(moving, np.arange(len(yaw)), -1))
    return np.where(last >= 0, yaw[np.maximum(last, 0)], start)


def _run_series(result, start_ns: int) -> _RunSeries:
    """The run's samples for a bag. The odometry twist at a sample is the robot's body velocity there:
    for a sampled run (zero-order hold) the previous step's command (at the first sample the initial
    speed), which is the kinematic plant's own; for a continuous run the speed state and turn rate."""
    t = np.asarray(result.t, float)
    cmd_v = np.asarray(result.commands["v"], float)
    cmd_omega = np.asarray(result.commands["omega"], float)
    held = result.info.get("mode") != "continuous"
    if held:
        v = np.concatenate([[float(result.u[0])], cmd_v[:-1]])
        omega = np.concatenate([[0.0], cmd_omega[:-1]])
    else:
        v, omega = np.asarray(result.u, float), cmd_omega
    robot = result.scenario.controller.robot
    left, right = robot.wheel_speeds(v, omega)
    wheel_speed = np.stack([np.asarray(left, float), np.asarray(right, float)], axis=1)
    dt = np.diff(t)[:, None]
    steps = wheel_speed[1:] * dt if held else 0.5 * (wheel_speed[1:] + wheel_speed[:-1]) * dt
    wheel_angle = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    stamps = start_ns + np.round(t * 1e9).astype(np.int64)
    ref = np.asarray(result.reference, float)
    return _RunSeries(stamps, np.asarray(result.x, float), np.asarray(result.y, float),
                      np.asarray(result.theta, float), v, omega, wheel_speed, wheel_angle, cmd_v, cmd_omega,
                      ref[:, 0, :], _reference_heading(ref[:, 1, :], float(result.theta[0])))


class _Messages:
    """The message classes of one typestore, and the messages of a run built from them."""

    def __init__(self, store, names: BagNames):
        self.types = store.types
        self.names = names

    def header(self, ns: int, frame: str):
        return self.types["std_msgs/msg/Header"](stamp=_stamp(self.types, ns), frame_id=frame)

    def pose(self, x: float, y: float, yaw: float):
        T = self.types
        qx, qy, qz, qw = convert.quaternion_of(float(yaw))
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                           orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))

    def twist(self, v: float, omega: float):
        T = self.types
        vec = T["geometry_msgs/msg/Vector3"]
        return T["geometry_msgs/msg/Twist"](linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0,
                                                                                             z=float(omega)))

    def odometry(self, s: _RunSeries, k: int):
        T, n = self.types, self.names
        # Covariances zero: the simulated truth carries no estimate of its uncertainty.
        return T[_ODOMETRY](
            header=self.header(s.stamps[k], n.world), child_frame_id=n.base,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(s.x[k], s.y[k], s.theta[k]),
                                                           covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=self.twist(s.v[k], s.omega[k]),
                                                             covariance=np.zeros(36)))

    def transform(self, s: _RunSeries, k: int):
        T, n = self.types, self.names
        qx, qy, qz, qw = convert.quaternion_of(float(s.theta[k]))
        moved = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=float(s.x[k]), y=float(s.y[k]), z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
        stamped = T["geometry_msgs/msg/TransformStamped"](header=self.header(s.stamps[k], n.world),
                                                          child_frame_id=n.base, transform=moved)
        return T[_TF](transforms=[stamped])

    def joint_state(self, s: _RunSeries, k: int):
        return self.types[_JOINT_STATE](header=self.header(s.stamps[k], ""), name=[self.names.left, self.names.right],
                                        position=s.wheel_angle[k].copy(), velocity=s.wheel_speed[k].copy(),
                                        effort=np.zeros(0))

    def command(self, s: _RunSeries, k: int):
        return self.types[_TWIST_STAMPED](header=self.header(s.stamps[k], self.names.base),
                                          twist=self.twist(s.cmd_v[k], s.cmd_omega[k]))

    def reference_pose(self, s: _RunSeries, k: int):
        return self.types[_POSE_STAMPED](header=self.header(s.stamps[k], self.names.world),
                                         pose=self.pose(s.ref_xy[k, 0], s.ref_xy[k, 1], s.ref_yaw[k]))

    def plan(self, s: _RunSeries):
        """The reference as one path, each pose stamped with its time on the reference."""
        index = np.unique(np.linspace(0, len(s.stamps) - 1, min(len(s.stamps), BAG_PLAN_POSES)).round().astype(int))
        poses = [self.reference_pose(s, int(k)) for k in index]
        return self.types[_PATH](header=self.header(s.stamps[0], self.names.world), poses=poses)


def _qos(rosbags_interfaces, *, latched: bool):
    """The QoS a ROS 2 publisher of the topic offers: reliable, keep-last 10; volatile, or transient local
    for the topics published once (the plan), so that ``ros2 bag play`` latches them."""
    i = rosbags_interfaces
    zero = i.QosTime(0, 0)
    durability = i.QosDurability.TRANSIENT_LOCAL if latched else i.QosDurability.VOLATILE
    return [i.Qos(i.QosHistory.KEEP_LAST, 1 if latched else 10, i.QosReliability.RELIABLE, durability, zero, zero,
                  i.QosLiveliness.AUTOMATIC, zero, False)]


def write_run_bag(result, path: str | Path, *, distro: str | None = None, names: BagNames | None = None,
                  start_ns: int = 0) -> Path:
    """Write a run as a ROS 2 bag: one MCAP file (profile ``ros2``, rosbag2 metadata inside).

    Topics (``names``): odometry (``nav_msgs/Odometry``: pose in ``world``, twist in ``base``,
    covariances zero), the commands (``geometry_msgs/TwistStamped`` in ``base``), the wheels
    (``sensor_msgs/JointState``: angle rad, speed rad/s), TF (``world`` -> ``base``), one per sample;
    the reference as one ``nav_msgs/Path`` (at most :data:`BAG_PLAN_POSES` poses, each stamped with
    its time; transient-local QoS) and per sample as a ``geometry_msgs/PoseStamped`` (heading along
    the reference velocity). The odometry twist is the robot's velocity at the stamp: in a sampled run
    the command held since the previous step.

    Parameters
    ----------
    result : SimulationResult
        The run (any mode).
    path : str or Path
        ``OUT.mcap``: one MCAP file; another name: a new bag folder (``metadata.yaml`` and
        ``NAME.mcap``, as ``ros2 bag record -o NAME`` writes). The bag is written in a private temporary
        folder next to it, then the file goes through :func:`flatrack.safe_files.atomic_output` (an
        existing file or symbolic link named ``OUT.mcap`` is replaced, never followed) or the folder is
        renamed into place (an existing one is never overwritten); a failure leaves nothing.
    distro : {"humble", "jazzy"}, optional
        Whose message definitions and type hashes the bag records (default: a node file's, jazzy).
    names : BagNames, optional
        Topics, frames and joint names (default: :class:`BagNames`).
    start_ns : int
        ROS time of the run's ``t = 0``, ns (default 0: stamps are the simulation time, as with
        ``use_sim_time``).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    FlatrackError
        A bad distro or output path; MissingExtraError without ``[ros2]``.
    OSError
        The file system failed while writing.
    """
    feature = "a ROS 2 bag (--bag)"
    store = typestore(distro, feature)
    rosbag2 = _rosbags(feature)
    from rosbags import interfaces  # noqa: PLC0415

    target = check_bag_output(path, option="bag")
    names = names or BagNames()
    if not 0 <= int(start_ns) <= _MAX_STAMP_NS - int(np.ceil(float(result.t[-1]) * 1e9)):
        raise FlatrackError(f"bag: start_ns must be 0 to {_MAX_STAMP_NS} ns less the run's duration, got {start_ns}")
    series = _run_series(result, int(start_ns))
    msgs = _Messages(store, names)
    folder = temp_path(target)
    os.mkdir(folder, 0o700)                  # private; an existing name (planted) makes this fail
    try:
        bagdir = folder / (target.stem if target.suffix == ".mcap" else target.name)
        with rosbag2.Writer(bagdir, version=_BAG_VERSION, storage_plugin=rosbag2.StoragePlugin.MCAP) as writer:
            _write_messages(writer, store, msgs, series, interfaces)
        if target.suffix == ".mcap":
            # Through the one writer (a temporary file renamed over the name, no link followed).
            with (bagdir / f"{bagdir.name}.mcap").open("rb") as written, atomic_output(target, "wb") as out:
                shutil.copyfileobj(written, out, 1 << 20)
        else:
            os.rename(bagdir, target)       # fails on a file or non-empty folder created meanwhile
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return target


def _write_messages(writer, store, msgs: _Messages, series: _RunSeries, interfaces) -> None:
    names = msgs.names
    per_step = ((names.odom, _ODOMETRY, msgs.odometry), (names.tf, _TF, msgs.transform),
                (names.joint_states, _JOINT_STATE, msgs.joint_state), (names.cmd_vel, _TWIST_STAMPED, msgs.command),
                (names.reference, _POSE_STAMPED, msgs.reference_pose))
    plan = writer.add_connection(names.plan, _PATH, typestore=store,
                                 offered_qos_profiles=_qos(interfaces, latched=True))
    conns = [writer.add_connection(topic, msgtype, typestore=store, offered_qos_profiles=_qos(interfaces, latched=False))
             for topic, msgtype, _ in per_step]
    writer.write(plan, int(series.stamps[0]), store.serialize_cdr(msgs.plan(series), _PATH))
    for k in range(len(series.stamps)):
        for conn, (_, msgtype, build) in zip(conns, per_step):
            writer.write(conn, int(series.stamps[k]), store.serialize_cdr(build(series, k), msgtype))


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class Odometry:
    """``nav_msgs/Odometry`` messages of one topic, in the order of their bag times.

    Attributes
    ----------
    stamp, log_time : ndarray (N,) of int64
        Header stamp and the bag's receive time, ns.
    position : ndarray (N, 3)
        m, in ``frame_id``.
    orientation : ndarray (N, 4)
        Quaternions ``(x, y, z, w)``.
    yaw : ndarray (N,)
        Heading from ``orientation``, rad, CCW, in ``(-pi, pi]``.
    linear, angular : ndarray (N, 3)
        Twist in ``child_frame_id``: m/s, rad/s.
    pose_variance, twist_variance : ndarray (N, 6)
        The diagonals of the covariances (x, y, z, rotations about x, y, z): m^2, rad^2; m^2/s^2, rad^2/s^2.
    frame_id, child_frame_id : str
        Of the first message.
    """

    stamp: np.ndarray
    log_time: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    yaw: np.ndarray
    linear: np.ndarray
    angular: np.ndarray
    pose_variance: np.ndarray
    twist_variance: np.ndarray
    frame_id: str
    child_frame_id: str


@dataclass(frozen=True)
class Imu:
    """``sensor_msgs/Imu`` messages: ``stamp``, ``log_time`` (N,) ns; ``orientation`` (N, 4) ``(x, y, z, w)``;
    ``yaw`` (N,) rad; ``angular_velocity`` (N, 3) rad/s; ``linear_acceleration`` (N, 3) m/s^2; ``frame_id``."""

    stamp: np.ndarray
    log_time: np.ndarray
    orientation: np.ndarray
    yaw: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    frame_id: str


@dataclass(frozen=True)
class JointStates:
    """``sensor_msgs/JointState`` messages over the union of their joint names.

    ``stamp``, ``log_time`` (N,) ns; ``names`` (J,) in order of appearance; ``position`` (N, J) rad
    (or m); ``velocity`` (N, J) rad/s (or m/s); NaN where a message lacks a joint or a value.
    """

    stamp: np.ndarray
    log_time: np.ndarray
    names: tuple
    position: np.ndarray
    velocity: np.ndarray

    def velocity_of(self, name: str) -> np.ndarray:
        """The speeds of joint ``name`` (N,); KeyError naming the joints present if it has none."""
        if name not in self.names:
            raise KeyError(f"no joint {name!r} (joints: {', '.join(self.names) or 'none'})")
        return self.velocity[:, self.names.index(name)]


@dataclass(frozen=True)
class Commands:
    """Velocity commands (``geometry_msgs/TwistStamped``, or ``Twist`` stamped with its bag time):
    ``stamp``, ``log_time`` (N,) ns; ``v`` (N,) m/s (``linear.x``); ``omega`` (N,) rad/s (``angular.z``)."""

    stamp: np.ndarray
    log_time: np.ndarray
    v: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class BagSeries:
    """What :func:`read_bag` read: the series of each topic found, and every topic of the bag.

    Attributes
    ----------
    source : str
        The file.
    odometry : Odometry
    imu : Imu or None
    joint_states : JointStates or None
    commands : Commands or None
    topics : dict
        Every topic of the bag -> ``(message type, message count)``.
    """

    source: str
    odometry: Odometry
    imu: Imu | None
    joint_states: JointStates | None
    commands: Commands | None
    topics: dict = field(default_factory=dict)


def _size_text(size: int) -> str:
    return f"{size / 1024 ** 2:g} MiB" if size >= 1024 ** 2 else f"{size} bytes"


def _storage_file(path: Path) -> Path:
    """``path``, or the one MCAP file of a bag folder (not a symbolic link) at ``path``."""
    try:
        info = os.lstat(path)
    except OSError:
        return path                          # open_checked says what is wrong
    if not stat.S_ISDIR(info.st_mode):
        return path
    found = []
    with os.scandir(path) as entries:
        for entry in entries:
            if entry.name.endswith(".mcap"):
                found.append(Path(entry.path))
                if len(found) > 1:
                    raise ScenarioError(str(path), "", "a bag folder of several MCAP files (a split bag): give one "
                                                       "of its files")
    if not found:
        raise ScenarioError(str(path), "", "cannot read (a directory without an MCAP file, not a bag)")
    return found[0]


def _reader_class(rosbag2):
    """An MCAP reader of rosbags on an already opened, checked file that refuses unindexed files
    (which rosbags would scan, decompressing chunks before any bound is checked)."""
    from rosbags.rosbag2.storage_mcap import McapReader  # noqa: PLC0415

    class CheckedMcapReader(McapReader):
        def __init__(self, fh, name: str):
            super().__init__(Path(name))
            self._fh = fh

        def open(self) -> None:
            self.bio = self._fh
            try:
                self._open()
            except BaseException:
                self.close()
                raise

        def meta_scan(self) -> None:
            raise rosbag2.ReaderError("not an indexed MCAP bag (no summary section or statistics); "
                                      "`mcap recover` rebuilds the index")

    return CheckedMcapReader


_MAGIC = b"\x89MCAP0\r\n"


def _check_summary(fh, name: str) -> None:
    """The summary within :data:`MAX_BAG_SUMMARY_BYTES` and its channel records within
    :data:`MAX_BAG_CHANNEL_BYTES`, walked record by record before rosbags reads the one and parses the
    QoS text of the other (a file without a valid footer or summary is left to rosbags, which refuses it)."""
    size = os.fstat(fh.fileno()).st_size
    if size < len(_MAGIC) * 2 + 37:
        return
    fh.seek(size - 37)
    footer = fh.read(37)
    summary_start = struct.unpack_from("<Q", footer, 9)[0]
    if footer[-8:] != _MAGIC or footer[0] != 0x02 or not len(_MAGIC) <= summary_start <= size - 37:
        return
    if size - 37 - summary_start > MAX_BAG_SUMMARY_BYTES:
        raise ScenarioError(name, "", f"its summary (index) is larger than {_size_text(MAX_BAG_SUMMARY_BYTES)} "
                                      f"({size - 37 - summary_start} bytes)")
    pos, channel_bytes = summary_start, 0
    while pos + 9 <= size - 37:
        fh.seek(pos)
        head = fh.read(9)
        length = struct.unpack_from("<Q", head, 1)[0]
        if head[0] == 0x04:
            channel_bytes += length
            if channel_bytes > MAX_BAG_CHANNEL_BYTES:
                raise ScenarioError(name, "", f"its channel records (topics and their QoS) exceed "
                                              f"{_size_text(MAX_BAG_CHANNEL_BYTES)}")
        pos += 9 + length


def _decompressed_size(data: bytes, compression: str, limit: int) -> int:
    """Bytes ``data`` decompresses to, counting at most ``limit + 1`` (never more in memory)."""
    if compression == "":
        return len(data)
    if compression == "zstd":
        from backports import zstd  # noqa: PLC0415 (rosbags' own zstd on Python < 3.14)

        total = 0
        while data and total <= limit:
            frame = zstd.ZstdDecompressor()
            total += len(frame.decompress(data, max_length=limit + 1 - total))
            if not frame.eof:
                if frame.needs_input:
                    raise ValueError("a zstd frame is truncated")
                return limit + 1
            data = frame.unused_data
        return total
    if compression == "lz4":
        import lz4.frame  # noqa: PLC0415

        declared = lz4.frame.get_frame_info(data).get("content_size") or 0
        if declared > limit:
            return declared
        frame = lz4.frame.LZ4FrameDecompressor()
        return len(frame.decompress(data, max_length=limit + 1))
    raise ValueError(f"chunk compression {compression!r} is not supported")


def _check_chunks(reader, fh, name: str) -> None:
    """Every chunk's decompressed size within the caps, before rosbags decompresses one."""
    if not reader.chunks and reader.metadata.message_count:
        raise ScenarioError(name, "", "not an indexed MCAP bag (no chunk index); `mcap recover` rebuilds it")
    total = 0
    for chunk in reader.chunks:
        total += chunk.uncompressed_size
        held = max(chunk.uncompressed_size, chunk.compressed_size)
        if held > MAX_BAG_CHUNK_BYTES or total > MAX_BAG_BYTES:
            raise ScenarioError(name, "", f"a chunk holds {held} bytes, more than "
                                          f"{_size_text(MAX_BAG_CHUNK_BYTES)} per chunk or {_size_text(MAX_BAG_BYTES)} "
                                          f"in all")
        if not chunk.compression:
            continue
        fh.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
        data = fh.read(chunk.compressed_size)
        try:
            size = _decompressed_size(data, chunk.compression, chunk.uncompressed_size)
        except (ValueError, RuntimeError, OSError, MemoryError) as exc:
            raise ScenarioError(name, "", f"a chunk cannot be decompressed ({exc})") from None
        if size != chunk.uncompressed_size:
            raise ScenarioError(name, "", f"a chunk decompresses to more or fewer bytes than its index says "
                                          f"({chunk.uncompressed_size})")


#: Topic role -> the message types accepted there.
_ACCEPTED = {"odom": (_ODOMETRY,), "imu": (_IMU,), "joint_states": (_JOINT_STATE,), "cmd_vel": (_TWIST_STAMPED, _TWIST)}


def _connections(reader, names: BagNames, name: str) -> dict:
    """Role -> the bag's connections on its topic (all of one accepted type); refuses a bag without odometry."""
    found = {}
    for role, types in _ACCEPTED.items():
        topic = getattr(names, role)
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            continue
        kinds = {c.msgtype for c in conns}
        if len(kinds) > 1 or not kinds <= set(types):
            raise ScenarioError(name, topic, f"has type {', '.join(sorted(kinds))}, expected {' or '.join(types)}")
        found[role] = conns
    if "odom" not in found:
        present = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
        raise ScenarioError(name, "", f"has no {names.odom} topic ({_ODOMETRY}); topics: {present}")
    return found


def read_bag(path: str | Path, *, names: BagNames | None = None, distro: str | None = None) -> BagSeries:
    """Odometry, IMU, joint states and commands of a ROS 2 bag (one MCAP file) as time series.

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file, or a bag folder holding one (``ros2 bag record -s mcap``, :func:`write_run_bag`).
    names : BagNames, optional
        Which topics to read (default: ``/odom``, ``/imu``, ``/joint_states``, ``/cmd_vel``); only the
        odometry topic is required.
    distro : {"humble", "jazzy"}, optional
        Whose message definitions decode the messages (default: a node file's, jazzy; the types read
        are the same in both).

    Returns
    -------
    BagSeries

    Raises
    ------
    ScenarioError
        One line naming the file (and topic): not a regular file, a symbolic link, too large, not an
        indexed MCAP bag, corrupt (truncated, a bad chunk or record), too many messages, a wrong
        message type, a message that does not decode. MissingExtraError without ``[ros2]``.
    """
    feature = "reading a ROS 2 bag"
    store = typestore(distro, feature)
    rosbag2 = _rosbags(feature)
    names = names or BagNames()
    path = _storage_file(Path(path))
    name = str(path)
    fh = open_checked(path, MAX_BAG_BYTES, follow_symlinks=False)
    reader = _reader_class(rosbag2)(fh, name)
    try:
        _check_summary(fh, name)
        fh.seek(0)                           # rosbags reads from where the file stands
        reader.open()
    except ScenarioError:
        fh.close()
        raise
    except rosbag2.ReaderError as exc:
        fh.close()
        raise ScenarioError(name, "", f"not a readable MCAP bag ({_one_line(exc)})") from None
    except _CORRUPT as exc:
        fh.close()
        raise ScenarioError(name, "", f"not a readable MCAP bag ({type(exc).__name__}: {_one_line(exc)})") from None
    try:
        return _read_series(reader, fh, store, rosbag2, names, name)
    finally:
        reader.close()


#: What rosbags' MCAP parser raises besides ReaderError on bytes that are not what their records say
#: (short reads, bad offsets, bad text, absurd sizes).
_CORRUPT = (ValueError, KeyError, IndexError, TypeError, OverflowError, MemoryError, AssertionError, OSError,
            struct.error)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300]


def _read_series(reader, fh, store, rosbag2, names: BagNames, name: str) -> BagSeries:
    _check_chunks(reader, fh, name)
    found = _connections(reader, names, name)
    counts = {role: sum(c.msgcount for c in conns) for role, conns in found.items()}
    counted = sum(counts.values())
    if counted > MAX_BAG_MESSAGES:
        raise ScenarioError(name, "", f"holds {count_text(counted)} messages on the topics read, more than "
                                      f"{count_text(MAX_BAG_MESSAGES)}")
    # Arrays sized from the index (bounded above), filled as the messages are decoded: no message
    # object is kept, so memory is the arrays' (about 0.25 kB per odometry message).
    columns = {role: _COLUMNS[role](counts[role], name, getattr(names, role)) for role in found}
    role_of = {c.id: role for role, conns in found.items() for c in conns}
    try:
        for conn, log_time, data in reader.messages([c for conns in found.values() for c in conns]):
            role = role_of[conn.id]
            table = columns[role]
            if table.rows == counts[role]:
                raise ScenarioError(name, table.topic, f"holds more messages than its index says ({counts[role]})")
            table.add(log_time, _decoded(store, data, conn.msgtype, table.rows, table.topic, name))
    except ScenarioError:
        raise
    except rosbag2.ReaderError as exc:
        raise ScenarioError(name, "", f"corrupt ({_one_line(exc)})") from None
    except _CORRUPT as exc:
        raise ScenarioError(name, "", f"corrupt ({type(exc).__name__}: {_one_line(exc)})") from None
    if not columns["odom"].rows:
        raise ScenarioError(name, names.odom, "has no messages")
    done = {role: table.series() for role, table in columns.items() if table.rows}
    return BagSeries(source=name, odometry=done["odom"], imu=done.get("imu"), joint_states=done.get("joint_states"),
                     commands=done.get("cmd_vel"), topics={c.topic: (c.msgtype, c.msgcount) for c in reader.connections})


def _decoded(store, data, msgtype: str, index: int, topic: str, name: str):
    """The message; one line naming the topic and the message for bytes that do not decode."""
    try:
        return store.deserialize_cdr(data, msgtype)
    except Exception as exc:  # noqa: BLE001 - any failure of the decoder on foreign bytes is bad input
        raise ScenarioError(name, topic, f"message {index} does not decode as {msgtype} "
                                         f"({type(exc).__name__}: {_one_line(exc)})") from None


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _Table:
    """Rows of one topic's numbers, preallocated for ``n`` messages: stamps (ns) and ``width`` floats each."""

    width = 0

    def __init__(self, n: int, source: str, topic: str):
        self.source, self.topic = source, topic
        self.stamp = np.empty(n, np.int64)
        self.log_time = np.empty(n, np.int64)
        self.values = np.empty((n, self.width))
        self.rows = 0
        self.frame_id = ""

    def add(self, log_time: int, msg) -> None:
        k = self.rows
        header = getattr(msg, "header", None)
        self.stamp[k] = log_time if header is None else _stamp_ns(header)
        self.log_time[k] = log_time
        if k == 0 and header is not None:
            self.frame_id = header.frame_id
        self.values[k] = self.row(msg)
        self.rows += 1

    def done(self):
        return self.stamp[:self.rows], self.log_time[:self.rows], self.values[:self.rows]


def _xyz(v) -> tuple:
    return v.x, v.y, v.z


def _xyzw(q) -> tuple:
    return q.x, q.y, q.z, q.w


class _OdometryTable(_Table):
    width = 26                       # position 3, quaternion 4, yaw, linear 3, angular 3, variances 6 + 6

    def add(self, log_time: int, msg) -> None:
        if self.rows == 0:
            self.child_frame_id = msg.child_frame_id
        super().add(log_time, msg)

    @staticmethod
    def row(m) -> tuple:
        pose, twist = m.pose.pose, m.twist.twist
        return (*_xyz(pose.position), *_xyzw(pose.orientation), convert.yaw_of(pose.orientation), *_xyz(twist.linear),
                *_xyz(twist.angular), *m.pose.covariance[::7], *m.twist.covariance[::7])

    def series(self) -> Odometry:
        stamp, log, v = self.done()
        return Odometry(stamp=stamp, log_time=log, position=v[:, 0:3], orientation=v[:, 3:7], yaw=v[:, 7],
                        linear=v[:, 8:11], angular=v[:, 11:14], pose_variance=v[:, 14:20], twist_variance=v[:, 20:26],
                        frame_id=self.frame_id, child_frame_id=self.child_frame_id)


class _ImuTable(_Table):
    width = 11                       # quaternion 4, yaw, angular velocity 3, linear acceleration 3

    @staticmethod
    def row(m) -> tuple:
        return (*_xyzw(m.orientation), convert.yaw_of(m.orientation), *_xyz(m.angular_velocity),
                *_xyz(m.linear_acceleration))

    def series(self) -> Imu:
        stamp, log, v = self.done()
        return Imu(stamp=stamp, log_time=log, orientation=v[:, 0:4], yaw=v[:, 4], angular_velocity=v[:, 5:8],
                   linear_acceleration=v[:, 8:11], frame_id=self.frame_id)


class _CommandTable(_Table):
    width = 2                        # linear.x, angular.z

    @staticmethod
    def row(m) -> tuple:
        return convert.twist_of(m)

    def series(self) -> Commands:
        stamp, log, v = self.done()
        return Commands(stamp=stamp, log_time=log, v=v[:, 0], omega=v[:, 1])


class _JointTable(_Table):
    """Joint states over the union of their names: a column per name, added when it first appears."""

    def __init__(self, n: int, source: str, topic: str):
        super().__init__(n, source, topic)
        self.names: dict[str, int] = {}
        self.position = np.full((n, 0), np.nan)
        self.velocity = np.full((n, 0), np.nan)

    def add(self, log_time: int, msg) -> None:
        for joint in msg.name:
            if joint not in self.names:
                if len(self.names) == MAX_BAG_JOINTS:
                    raise ScenarioError(self.source, self.topic, f"names more than {MAX_BAG_JOINTS} joints")
                self.names[joint] = len(self.names)
                column = np.full((len(self.stamp), 1), np.nan)
                self.position, self.velocity = np.hstack([self.position, column]), np.hstack([self.velocity, column])
        columns = [self.names[j] for j in msg.name]
        # A JointState may leave position or velocity empty; a value per name otherwise.
        for values, table in ((msg.position, self.position), (msg.velocity, self.velocity)):
            if len(values) == len(columns):
                table[self.rows, columns] = values
        super().add(log_time, msg)

    @staticmethod
    def row(m) -> tuple:
        return ()

    def series(self) -> JointStates:
        stamp, log, _ = self.done()
        return JointStates(stamp=stamp, log_time=log, names=tuple(self.names), position=self.position[:self.rows],
                           velocity=self.velocity[:self.rows])


_COLUMNS = {"odom": _OdometryTable, "imu": _ImuTable, "joint_states": _JointTable, "cmd_vel": _CommandTable}


# --------------------------------------------------------------------------- replay


@dataclass(frozen=True)
class ReplayResult:
    """A controller's commands on a bag's odometry, with the recorded commands next to them.

    Attributes
    ----------
    t : ndarray (N,)
        Controller time, s: the odometry stamp less the first's (the reference's time zero is the
        first command, as for the node), or less ``start_stamp``.
    stamp : ndarray (N,) of int64
        The stamps of the odometry messages stepped on, ns.
    x, y, theta : ndarray (N,)
        The measurement each step used: m, m, rad (world frame; heading in ``[-pi, pi]``).
    commands : dict of ndarray (N,)
        ``v`` (m/s), ``omega`` (rad/s), ``wheel_left``, ``wheel_right`` (rad/s), ``e_x``, ``e_y`` (m),
        ``x_ref``, ``y_ref`` (m), and the flags ``saturated``, ``near_singular``, ``reference_ended``,
        ``restarted`` (the controller restarted from rest after an odometry gap).
    recorded_v, recorded_omega : ndarray (N,)
        The recorded command answering each odometry message (the first one stamped at or after it and
        before the next), m/s and rad/s; NaN where the bag has none.
    dropped : int
        Odometry messages skipped because their stamp was not later than an earlier one's (as the node
        drops them).
    """

    t: np.ndarray
    stamp: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    commands: dict
    recorded_v: np.ndarray
    recorded_omega: np.ndarray
    dropped: int = 0


def _odometry_message(odom: Odometry, k: int) -> SimpleNamespace:
    """Odometry message ``k`` with the fields :func:`flatrack.ros2.convert.odometry_measurement` reads."""
    ns = SimpleNamespace
    sec, nanosec = divmod(int(odom.stamp[k]), 1_000_000_000)
    (px, py, pz), (qx, qy, qz, qw) = odom.position[k].tolist(), odom.orientation[k].tolist()
    lx, ly, lz = odom.linear[k].tolist()
    return ns(header=ns(stamp=ns(sec=sec, nanosec=nanosec)),
              pose=ns(pose=ns(position=ns(x=px, y=py, z=pz), orientation=ns(x=qx, y=qy, z=qz, w=qw))),
              twist=ns(twist=ns(linear=ns(x=lx, y=ly, z=lz))))


def _latest(stamps: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the latest of ``stamps`` (sorted) at or before each of ``at``; -1 before the first."""
    return np.searchsorted(stamps, at, side="right") - 1


def _headings(series: BagSeries, stamps: np.ndarray, imu_heading: bool):
    """The IMU's heading (rad) at each odometry stamp with ``imu_heading``, else None."""
    if not imu_heading:
        return None
    if series.imu is None:
        raise FlatrackError(f"{series.source}: imu_heading needs IMU messages; the bag has none")
    index = _latest(series.imu.stamp, stamps)
    if index[0] < 0:
        raise FlatrackError(f"{series.source}: imu_heading: no IMU message at or before the first odometry")
    return series.imu.yaw[index]


def _wheels(series: BagSeries, stamps: np.ndarray, joints: tuple[str, str] | None) -> np.ndarray | None:
    """The wheel speeds (rad/s, (N, 2)) of the latest joint state at each odometry stamp (NaN before the
    first or where it lacks one), or None without ``joints`` or joint states."""
    if joints is None or series.joint_states is None:
        return None
    js = series.joint_states
    try:
        speeds = np.stack([js.velocity_of(joints[0]), js.velocity_of(joints[1])], axis=1)
    except KeyError as exc:
        raise FlatrackError(f"{series.source}: joint states: {exc.args[0]}") from None
    index = _latest(js.stamp, stamps)
    return np.where((index >= 0)[:, None], speeds[np.maximum(index, 0)], np.nan)


def _recorded(series: BagSeries, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The recorded command answering each odometry stamp: the first stamped at or after it and before the next."""
    nan = np.full(len(stamps), np.nan)
    if series.commands is None:
        return nan, nan.copy()
    cmd = series.commands
    order = np.argsort(cmd.stamp, kind="stable")
    cstamp, cv, cw = cmd.stamp[order], cmd.v[order], cmd.omega[order]
    index = np.searchsorted(cstamp, stamps, side="left")
    following = np.append(stamps[1:], np.iinfo(np.int64).max)
    valid = index < len(cstamp)
    valid[valid] &= cstamp[index[valid]] < following[valid]
    v, w = nan.copy(), nan.copy()
    v[valid], w[valid] = cv[index[valid]], cw[index[valid]]
    return v, w


_REPLAYED = ("v", "omega", "wheel_left", "wheel_right", "e_x", "e_y", "saturated", "near_singular",
             "reference_ended")


def replay(series: BagSeries, controller, *, velocity: str = "state", imu_heading: bool = False,
           joints: tuple[str, str] | None = None, start_stamp_ns: int | None = None, u0: float | None = None,
           odom_timeout_s: float | None = None, restart=None) -> ReplayResult:
    """Step ``controller`` on each odometry message of a bag, offline, as the node would have.

    The measurement of each message is :func:`flatrack.ros2.convert.odometry_measurement`'s (the node's):
    the pose, with ``velocity = "odometry"`` the twist turned into the world frame, with ``imu_heading``
    the IMU's heading at that stamp, with ``joints`` the wheel speeds of the latest joint state. A
    message whose stamp is not later than an earlier one's is dropped, as the node drops it.

    Parameters
    ----------
    series : BagSeries
        From :func:`read_bag`.
    controller : Controller
        Any :class:`flatrack.Controller`, reset here at the first message.
    velocity : {"state", "odometry"}
        What the derivative term uses: the controller's speed state, or the odometry twist.
    imu_heading : bool
        Heading from the IMU orientation.
    joints : (str, str), optional
        Left and right wheel joint names whose speeds (rad/s) go into the measurement.
    start_stamp_ns : int, optional
        ROS time of the reference's time zero, ns (default: the first odometry stamp).
    u0 : float, optional
        Initial speed state, m/s (default: the first odometry's ``twist.linear.x``).
    odom_timeout_s : float, optional
        With ``restart``: after a gap longer than this between two odometry messages (by bag receive
        time, as the node's timeout is by arrival), the controller is ``restart()``-ed from rest at the
        next message's time, as the node restarts it when odometry returns.
    restart : callable, optional
        Returns a fresh controller.

    Returns
    -------
    ReplayResult

    Raises
    ------
    FlatrackError
        A stamp before ``start_stamp_ns``, missing IMU or joints, a measurement the controller refuses
        (one line naming the message).
    """
    if velocity not in ("state", "odometry"):
        raise FlatrackError(f"replay: velocity must be 'state' or 'odometry', got {velocity!r}")
    odom = series.odometry
    index = _increasing(odom.stamp)
    stamps = odom.stamp[index]
    zero = int(stamps[0]) if start_stamp_ns is None else int(start_stamp_ns)
    t = (stamps - zero) * 1e-9
    gaps = np.zeros(len(index), bool)
    if odom_timeout_s is not None and restart is not None:
        gaps[1:] = np.diff(odom.log_time[index]) * 1e-9 > odom_timeout_s
    poses, out = _step_messages(series, controller, index, t, gaps, velocity=velocity == "odometry",
                                heading=_headings(series, stamps, imu_heading),
                                wheels=_wheels(series, stamps, joints), u0=u0, restart=restart)
    out["restarted"] = gaps
    out["x_ref"], out["y_ref"] = poses[:, 0] - out["e_x"], poses[:, 1] - out["e_y"]
    recorded_v, recorded_omega = _recorded(series, stamps)
    return ReplayResult(t=t, stamp=stamps, x=poses[:, 0], y=poses[:, 1], theta=poses[:, 2], commands=out,
                        recorded_v=recorded_v, recorded_omega=recorded_omega,
                        dropped=int(len(odom.stamp) - len(index)))


def _increasing(stamp: np.ndarray) -> np.ndarray:
    """Indices of the messages whose stamp is later than every earlier one's (the ones the node keeps)."""
    kept = np.concatenate([[True], stamp[1:] > np.maximum.accumulate(stamp)[:-1]])
    return np.flatnonzero(kept)


def _step_messages(series: BagSeries, controller, index: np.ndarray, t: np.ndarray, gaps: np.ndarray, *,
                   velocity: bool, heading: np.ndarray | None, wheels: np.ndarray | None, u0: float | None,
                   restart) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Step ``controller`` on the odometry messages ``index`` at times ``t`` (s), as :func:`replay` does.

    Returns the measured poses, shape (N, 3): x (m), y (m), theta (rad, world frame), and the
    :data:`_REPLAYED` command fields, each shape (N,), the flags as bool.
    """
    odom = series.odometry
    out = {n: np.empty(len(index)) for n in _REPLAYED}
    poses = np.empty((len(index), 3))
    for row, k in enumerate(index):
        try:
            wheel = None if wheels is None or not np.all(np.isfinite(wheels[row])) else tuple(wheels[row].tolist())
            m = convert.odometry_measurement(_odometry_message(odom, int(k)), velocity=velocity,
                                             wheels=wheel, heading=None if heading is None else float(heading[row]))
            if row == 0:
                controller.reset(float(t[0]), float(odom.linear[k, 0]) if u0 is None else float(u0))
            elif gaps[row]:
                controller = restart()
                controller.reset(float(t[row]), 0.0)
            cmd = controller.step(float(t[row]), m)
        except (ValueError, TypeError, ArithmeticError) as exc:
            raise FlatrackError(f"{series.source}: odometry message {k} (t = {t[row]:.9g} s): {exc}") from None
        poses[row] = m.x, m.y, m.theta
        for n in _REPLAYED:
            out[n][row] = getattr(cmd, n)
    for n in ("saturated", "near_singular", "reference_ended"):
        out[n] = out[n].astype(bool)
    return poses, out

def replay_node(series: BagSeries, config: NodeConfig) -> ReplayResult:
    """:func:`replay` with the node's controller and its rules: measurement settings (``velocity``,
    ``imu_heading``, the wheel joints when it subscribes joint states), ``reference.start_stamp``, the
    initial speed from the odometry clipped to the controller's speed bounds, and the restart from rest
    after odometry older than ``odom_timeout_s``.

    Raises
    ------
    FlatrackError
        ``reference.source = "path"`` (the replay tracks a scenario's trajectory), odometry in another
        frame than ``frames.world`` (the node drives on none of it), or as :func:`replay`.
    """
    if config.reference.trajectory is None:
        raise FlatrackError(f"{config.source}: reference.source = \"path\": the replay tracks a scenario's "
                            f"trajectory (reference.source = \"scenario\")")
    if series.odometry.frame_id != config.frames.world:
        raise FlatrackError(f"{series.source}: the odometry is in frame {series.odometry.frame_id!r}, not "
                            f"node.frames.world = {config.frames.world!r}: the node would drive on none of it")
    joints = (config.joints.left, config.joints.right) if config.topics.joint_states else None
    start = config.reference.start_stamp
    return replay(series, config.build_controller(), velocity=config.velocity, imu_heading=config.imu_heading,
                  joints=joints, start_stamp_ns=None if start is None else int(round(start * 1e9)),
                  u0=config.initial_speed(series.odometry.linear[0, 0]), odom_timeout_s=config.odom_timeout_s,
                  restart=config.build_controller)
