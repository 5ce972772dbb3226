"""The tracker as a ROS 2 node: odometry in, velocity commands out, at a fixed rate.

:class:`Node` subscribes the odometry (``nav_msgs/Odometry``), the plan (``nav_msgs/Path``, when
``reference.source = "path"``) and optionally ``sensor_msgs/JointState`` and ``sensor_msgs/Imu``;
it publishes ``geometry_msgs/TwistStamped`` (or ``Twist``) commands and a
``diagnostic_msgs/DiagnosticStatus`` per command. The rules:

- **a fixed rate on the monotonic clock**: tick ``k`` is due at ``start + k / rate_hz``; a tick
  found late is run at once and the schedule kept (no burst of catch-up ticks: those due while
  one ran are skipped and counted);
- **no command before the first odometry** (and, with a path source, before the first plan);
- **time zero of a timed reference** is the instant of its first command (``reference.start_stamp``
  gives a ROS time instead; until then the command is zero); a new plan is timed on a worker
  thread while the loop goes on with the current one, and starts at its own first command, from
  the speed the robot has;
- **fresh odometry**: a message counts when its header stamp is later than the last one's (a
  repeated or older stamp is dropped); when none has arrived for ``odom_timeout_s`` (by arrival,
  on the monotonic clock, so the robot's and this machine's clocks need not agree) the command is
  zero, and the controller restarts from rest at the current reference time when odometry returns;
- **the end of the plan** (the reference's span, or ``reference.duration_s``): the controller's
  stop command (decelerating at ``a_max``) and then zero;
- **exit** (:meth:`Node.stop`, SIGINT, SIGTERM, the end of ``run(duration=...)``): one last zero
  command, then the node leaves the ROS 2 graph.

The reference's x, y are in ``frames.world`` (the odometry's parent frame); odometry or a plan
in another frame is refused (counted on the status), since the node has no transform tree.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

from flatrack.control.interface import Command, Measurement
from flatrack.core.law import LIMIT_FLAGS
from flatrack.core.limits import MAX_PLAN_POSES
from flatrack.core.trajectories import Trajectory
from flatrack.errors import FlatrackError
from flatrack.ros2 import convert
from flatrack.ros2.config import NodeConfig, ended_at
from flatrack.ros2.dds import Participant, take_valid
from flatrack.ros2.messages import message_type

__all__ = ["Node", "NodeStats", "Tick", "plan_from_path"]

#: Status levels of ``diagnostic_msgs/DiagnosticStatus`` (OK, WARN, ERROR).
_OK, _WARN, _ERROR = 0, 1, 2


def plan_from_path(points, config: NodeConfig) -> Trajectory:
    """A timed reference through a plan's points (array (N, 2), m, world frame) under the robot's limits.

    Uses :func:`flatrack.core.trajectories.from_path` (smooth, at rest at both ends, within
    ``config.controller``'s speed, acceleration, turn-rate and wheel limits). A planner may repeat a
    pose (Nav2 does at its goal): a point closer than ``path_timing.MIN_SPACING`` to the last one
    kept is dropped here, since ``from_path`` refuses repeated points.
    """
    import numpy as np  # noqa: PLC0415

    from flatrack.core import path_timing, trajectories  # noqa: PLC0415

    points = np.asarray(points, dtype=float)
    if points.ndim == 2 and len(points) > 1 and np.all(np.isfinite(points)):
        keep = [0]
        for i in range(1, len(points)):
            if np.hypot(*(points[i, :2] - points[keep[-1], :2])) >= path_timing.MIN_SPACING:
                keep.append(i)
        points = points[keep]
    return trajectories.from_path(points, config.controller.robot, config.controller.limits)


@dataclass
class _Latest:
    """The newest message of one subscription, its arrival (monotonic, s) and its stamp (s)."""

    message: object = None
    arrival: float = -math.inf
    stamp: float = -math.inf
    received: int = 0
    dropped: int = 0
    pending: float | None = None     # arrival of data not yet taken (set by Cyclone DDS's thread)


@dataclass(frozen=True)
class Tick:
    """One tick of the node (recorded with ``record=True``).

    Attributes
    ----------
    time : float
        Monotonic time of the publication, s.
    started : float
        Monotonic time at which the tick began (after its wait), s.
    state : str
        ``"tracking"``, ``"stale"``, ``"waiting"`` (before the start stamp), ``"ended"``.
    t_ref : float
        Reference time, s (NaN before time zero).
    v, omega : float
        The command, m/s and rad/s.
    odom_arrival : float
        Monotonic arrival time of the odometry used, s.
    e_x, e_y : float
        Position error ``p - p_d`` of the odometry, m (NaN without a controller step).
    """

    time: float
    started: float
    state: str
    t_ref: float
    v: float
    omega: float
    odom_arrival: float
    e_x: float = math.nan
    e_y: float = math.nan


@dataclass
class NodeStats:
    """What a run did: counts, and the ticks when recorded."""

    commands: int = 0
    skipped_ticks: int = 0
    odometry: int = 0
    odometry_dropped: int = 0
    plans: int = 0
    plans_refused: int = 0
    ticks: list = field(default_factory=list)


class Node:
    """flatrack's tracker on ROS 2 (see the module docstring for the rules).

    Parameters
    ----------
    config : NodeConfig
        From :func:`flatrack.ros2.load_node_config`.
    plan_timing : callable, optional
        ``(points (N, 2), config) -> Trajectory`` timing each received plan (default
        :func:`plan_from_path`).
    record : bool
        Keep every :class:`Tick` in :attr:`stats` (for tests and benchmarks).

    Examples
    --------
    ::

        node = Node(load_node_config("examples/ros2/turtlebot3_node.toml"))
        node.run(duration=60.0)      # or until SIGINT / SIGTERM / node.stop()
    """

    def __init__(self, config: NodeConfig, *, plan_timing: Callable | None = None, record: bool = False):
        self.config = config
        self._plan_timing = plan_timing or plan_from_path
        self.record = record
        self.stats = NodeStats()
        self._stop = threading.Event()
        self._odom, self._joints, self._imu, self._plan = _Latest(), _Latest(), _Latest(), _Latest()
        self._controller = None
        self._reference = config.reference.trajectory
        self._t0 = None                      # monotonic time of the reference's time zero
        self._plan_seen = 0
        self._stale = False
        self._pending_reset = False
        self._tick_started = math.nan
        self._inputs_used: dict[str, bool] = {}
        self._ran = False
        # A plan is timed on a worker thread: timing (and its first imports) takes up to seconds,
        # during which the loop must go on sending commands for the current plan.
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flatrack-plan")
        self._timing: Future | None = None
        self._queued = None
        self._wall_minus_mono = time.time() - time.monotonic()
        self._open()

    # ------------------------------------------------------------------ the graph

    def _open(self) -> None:
        from cyclonedds.core import Listener  # noqa: PLC0415 (Participant checked the extra)

        c = self.config
        self.participant = Participant(c.domain_id, c.distro, c.name, c.namespace)
        cmd_type = f"geometry_msgs/msg/{c.cmd_type}"
        self._cmd_type = message_type(cmd_type, c.distro)
        self._cmd_writer = self.participant.publisher(c.topics.cmd_vel, cmd_type)
        self._status_writer = None
        if c.topics.status is not None:
            self._status_writer = self.participant.publisher(c.topics.status, "diagnostic_msgs/msg/DiagnosticStatus")
        subscriptions = [(c.topics.odom, "nav_msgs/msg/Odometry", self._odom)]
        if c.reference.source == "path":
            subscriptions.append((c.topics.plan, "nav_msgs/msg/Path", self._plan))
        if c.topics.joint_states is not None:
            subscriptions.append((c.topics.joint_states, "sensor_msgs/msg/JointState", self._joints))
        if c.topics.imu is not None:
            subscriptions.append((c.topics.imu, "sensor_msgs/msg/Imu", self._imu))
        self._readers = []
        for topic, type_name, slot in subscriptions:
            # Cyclone DDS's thread only notes the arrival time; the samples are decoded by the loop
            # (_take): decoding there kept the loop's thread waiting for the interpreter lock.
            listener = Listener(on_data_available=lambda reader, slot=slot: self._arrived(slot))
            self._readers.append((self.participant.subscription(topic, type_name, listener=listener), slot))
        self.participant.announce()

    def _arrived(self, slot: _Latest) -> None:
        """Note when data arrived (monotonic, s; Cyclone DDS's thread)."""
        slot.pending = time.monotonic()

    def _take(self) -> None:
        """Keep each subscription's newest message whose stamp is later than the last one's (odometry in
        another frame than ``frames.world`` is dropped, and counted)."""
        for reader, slot in self._readers:
            arrival = slot.pending
            if arrival is None:
                continue
            slot.pending = None
            try:
                messages = take_valid(reader)
            except Exception:  # noqa: BLE001 (bytes that do not decode: dropped and counted, never raised)
                slot.dropped += 1
                continue
            for message in messages:
                stamp = convert.stamp_seconds(message.header.stamp)
                if slot is self._odom and message.header.frame_id != self.config.frames.world:
                    slot.dropped += 1       # another frame: not a pose the reference is in
                elif stamp > slot.stamp or slot is self._plan:
                    slot.message, slot.arrival, slot.stamp = message, arrival, stamp
                    slot.received += 1
                else:
                    slot.dropped += 1

    # ------------------------------------------------------------------ running

    def stop(self) -> None:
        """Ask :meth:`run` to finish (thread- and signal-safe): it sends a zero command and returns."""
        self._stop.set()

    def run(self, duration: float | None = None, *, exit_at_end: bool = False,
            handle_signals: bool = True) -> NodeStats:
        """Run the fixed-rate loop until :meth:`stop`, SIGINT/SIGTERM, ``duration`` (s) or, with
        ``exit_at_end``, the end of the plan; then send a zero command and leave the graph.

        A node runs once: it leaves the graph at the end.

        Returns
        -------
        NodeStats

        Raises
        ------
        FlatrackError
            The node has run already.
        """
        if self._ran:
            raise FlatrackError("this node has run and left the ROS 2 graph: make a new Node")
        self._ran = True
        restore = self._handle_signals() if handle_signals else {}
        period = self.config.period_s
        start = time.monotonic()
        deadline = math.inf if duration is None else start + duration
        k = 0
        try:
            while not self._stop.is_set():
                due = start + k * period
                now = time.monotonic()
                if due > now:
                    self._stop.wait(due - now)
                    if self._stop.is_set():
                        break
                if time.monotonic() >= deadline:
                    break
                state = self._tick()
                if exit_at_end and state == "ended":
                    break
                k += 1
                late = int((time.monotonic() - start) / period) - k
                if late > 0:            # ticks due while this one ran: skipped, the schedule kept
                    self.stats.skipped_ticks += late
                    k += late
        finally:
            try:
                self._publish(0.0, 0.0)
            finally:
                self._planner.shutdown(wait=False, cancel_futures=True)
                self._finish_stats()
                self.participant.close()
                for signum, handler in restore.items():
                    signal.signal(signum, handler)
        return self.stats

    def _handle_signals(self) -> dict:
        if threading.current_thread() is not threading.main_thread():
            return {}
        previous = {}
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: self.stop())
        return previous

    def _finish_stats(self) -> None:
        self.stats.odometry, self.stats.odometry_dropped = self._odom.received, self._odom.dropped
        self.stats.plans = self._plan.received

    # ------------------------------------------------------------------ one tick

    def _tick(self) -> str | None:
        """One control instant: the state it was in, or None when no command was due."""
        self._tick_started = time.monotonic()
        self._take()
        if self._plan.received != self._plan_seen:
            self._plan_seen = self._plan.received
            self._new_plan(self._plan.message)
        self._collect_plan()
        now = time.monotonic()
        odom, arrival = self._odom.message, self._odom.arrival
        if odom is None or self._reference is None:
            return None
        if now - arrival > self.config.odom_timeout_s:
            return self._go_stale(now, arrival)
        try:
            measurement = self._measurement(odom, now)
        except ValueError:             # a non-finite field: not a pose to drive on
            return self._go_stale(now, arrival)
        return self._track(now, measurement, arrival)

    def _go_stale(self, now: float, arrival: float) -> str:
        """Send zero and have the controller restart from rest when valid odometry returns."""
        self._stale = True
        self._send(now, "stale", math.nan, 0.0, 0.0, arrival)
        return "stale"

    def _track(self, now: float, measurement: Measurement, arrival: float) -> str:
        if self._controller is None:
            self._controller = self.config.build_controller(self._reference)
            self._pending_reset = True
            now = time.monotonic()          # building takes a while: time zero is the command's instant
        t_ref = self._reference_time(now)
        start = 0.0 if self._reference.t_span is None else self._reference.t_span[0]
        if t_ref < start:
            self._send(now, "waiting", math.nan, 0.0, 0.0, arrival)
            return "waiting"
        if self._pending_reset or self._stale:
            # From rest after a stop; else from the speed the odometry reports (clipped to the bounds).
            u0 = 0.0 if self._stale else self.config.initial_speed(self._odom_speed())
            self._controller.reset(t0=t_ref, u0=u0)
            self._pending_reset = self._stale = False
        command = self._controller.step(t_ref, measurement)
        ended = bool(command.reference_ended) and command.v == 0.0
        state = "ended" if ended else "tracking"
        self._send(now, state, t_ref, 0.0 if ended else command.v, 0.0 if ended else command.omega, arrival,
                   command)
        return state

    def _reference_time(self, now: float) -> float:
        if self._t0 is None:
            stamp = self.config.reference.start_stamp if self.config.reference.source == "scenario" else None
            self._t0 = now if stamp is None else stamp - self._wall_minus_mono
        return now - self._t0

    def _odom_speed(self) -> float:
        return float(self._odom.message.twist.twist.linear.x)

    def _measurement(self, odom, now: float) -> Measurement:
        c = self.config
        wheels = heading = None
        joints, joints_arrival = self._joints.message, self._joints.arrival
        imu, imu_arrival = self._imu.message, self._imu.arrival
        if joints is not None and now - joints_arrival <= c.odom_timeout_s:
            wheels = convert.wheel_speeds_of(joints, c.joints.left, c.joints.right)
        if c.imu_heading and imu is not None and now - imu_arrival <= c.odom_timeout_s:
            heading = convert.yaw_of(imu.orientation)
        self._inputs_used = {"wheel_speeds_used": wheels is not None, "imu_heading_used": heading is not None}
        return convert.odometry_measurement(odom, velocity=c.velocity == "odometry", wheels=wheels, heading=heading)

    def _new_plan(self, plan) -> None:
        """Refuse a plan in another frame or of a refused size; else have it timed (or queue it)."""
        if plan.header.frame_id != self.config.frames.world or not 2 <= len(plan.poses) <= MAX_PLAN_POSES:
            self.stats.plans_refused += 1
            return
        points = convert.path_poses(plan)[:, :2]
        if self._timing is None:
            self._timing = self._planner.submit(self._plan_timing, points, self.config)
        else:                               # one is being timed: the newest waits, older ones are dropped
            self._queued = points

    def _collect_plan(self) -> None:
        """Track a plan whose timing has finished (timing runs beside the loop, which keeps its rate)."""
        if self._timing is None or not self._timing.done():
            return
        try:
            reference = ended_at(self._timing.result(), self.config.reference.duration_s)
        except (FlatrackError, ValueError):
            self.stats.plans_refused += 1
        else:
            self._reference, self._controller, self._t0 = reference, None, None
        self._timing = None
        if self._queued is not None:
            self._timing, self._queued = self._planner.submit(self._plan_timing, self._queued, self.config), None

    # ------------------------------------------------------------------ output

    def _send(self, now: float, state: str, t_ref: float, v: float, omega: float, arrival: float,
              command: Command | None = None) -> None:
        self._publish(v, omega)
        self.stats.commands += 1
        if self._status_writer is not None:
            self._status_writer.write(self._status(state, t_ref, v, omega, now - arrival, command))
        if self.record:
            e_x, e_y = (command.e_x, command.e_y) if command is not None else (math.nan, math.nan)
            self.stats.ticks.append(Tick(time.monotonic(), self._tick_started, state, t_ref, v, omega, arrival, e_x,
                                         e_y))

    def _publish(self, v: float, omega: float) -> None:
        distro = self.config.distro
        vector = message_type("geometry_msgs/msg/Vector3", distro)
        twist = message_type("geometry_msgs/msg/Twist", distro)(linear=vector(x=float(v)),
                                                                 angular=vector(z=float(omega)))
        if self.config.cmd_type == "Twist":
            self._cmd_writer.write(twist)
            return
        self._cmd_writer.write(self._cmd_type(header=self._header(self.config.frames.base), twist=twist))

    def _header(self, frame_id: str):
        distro = self.config.distro
        sec, nanosec = convert.split_stamp(time.time())
        stamp = message_type("builtin_interfaces/msg/Time", distro)(sec=sec, nanosec=nanosec)
        return message_type("std_msgs/msg/Header", distro)(stamp=stamp, frame_id=frame_id)

    def _status(self, state: str, t_ref: float, v: float, omega: float, odom_age: float, command):
        distro = self.config.distro
        pair = message_type("diagnostic_msgs/msg/KeyValue", distro)
        values = {"state": state, "t_ref_s": t_ref, "v_m_s": v, "omega_rad_s": omega, "odom_age_s": odom_age}
        level = _ERROR if state == "stale" else _OK
        if command is not None:
            values.update(e_x_m=command.e_x, e_y_m=command.e_y, **self._inputs_used)
            for flag in LIMIT_FLAGS + ("near_singular", "reference_ended"):
                values[flag] = bool(getattr(command, flag))
            monitor = self._controller.monitor_output if self._controller is not None else None
            if monitor is not None:
                values["monitor_flagged"] = bool(monitor.flagged)
            if command.saturated or values.get("monitor_flagged"):
                level = _WARN
        text = {key: (("true" if value else "false") if isinstance(value, bool) else
                      value if isinstance(value, str) else f"{value:.6g}") for key, value in values.items()}
        return message_type("diagnostic_msgs/msg/DiagnosticStatus", distro)(
            level=level, name=f"{self.config.name}: tracker", message=state, hardware_id=self.config.name,
            values=[pair(key=k, value=t) for k, t in text.items()])
