"""The closed-form peers in the C core (``c/include/ftk_peers_api.h``), driven from Python.

:class:`CPeer` steps the C twin of a Python reference-pose tracker (Kanayama, Ramsete, the exact
feedforward, pure pursuit, the LTV LQR) with the same configuration, reference, loop period and options
as the Python controller it is built from, and returns the same :class:`~flatrack.control.interface.Command`;
:func:`simulate_peer_c` runs a peer's sampled closed loop on the kinematic unicycle in C and returns the
series of :func:`flatrack.simulation.sampled.simulate_sampled`.

The C core solves no Riccati equation: the LTV LQR's gain table is computed here by the Python
controller's own :func:`flatrack.control.ltv_lqr.lqr_gain` (the one copy of the gain) at every table speed
the reference reaches, and passed to C as an array. Units: SI, world frame, angles CCW positive.
"""

from __future__ import annotations

import math

import numpy as np

from flatrack.control.common import SPAN_SLACK, SPEED_EPS, PoseTracker, reference_ended
from flatrack.control.feedforward import FeedforwardController
from flatrack.control.interface import Command, Measurement, check_time
from flatrack.control.kanayama import KanayamaController
from flatrack.control.ltv_lqr import LTVUnicycleController, lqr_gain
from flatrack.control.pure_pursuit import PurePursuitController
from flatrack.control.ramsete import RamseteController
from flatrack.core.law import LIMIT_FLAGS
from flatrack.core.limits import MAX_GAIN_TABLE, count_text
from flatrack.errors import FlatrackError
from flatrack.simulation import backend_c
from flatrack.simulation.backend_c import check_status, ffi, lib, native_reference
from flatrack.simulation.result import SimulationResult, build_result

__all__ = ["PEERS", "CPeer", "build_c", "lqr_table", "simulate_peer_c"]

#: Python peer class -> its C kind name (``FTK_PEER_<NAME>``).
PEERS = {KanayamaController: "KANAYAMA", RamseteController: "RAMSETE", FeedforwardController: "FEEDFORWARD",
         PurePursuitController: "PURE_PURSUIT", LTVUnicycleController: "LTV_LQR"}

# Command flags of the C limit bits, in the order of flatrack.core.law.LIMIT_FLAGS.
_BITS = {"accel_limited": 1, "turn_rate_limited": 2, "speed_limited": 4, "wheel_limited": 8, "held": 16}


def lqr_table(controller: LTVUnicycleController, speed_max: float):
    """The LQR gains of ``controller`` at every table speed within ``[-speed_max, speed_max]`` (m/s).

    Returns
    -------
    gains : ndarray (n, 2, 3)
        ``lqr_gain`` at the speeds ``(index0 + i) table_step`` (the keys of the Python table).
    index0 : int
        Table index of the first entry.
    """
    h = controller.table_step
    lo = math.floor(-speed_max / h) - 1
    hi = math.floor(speed_max / h) + 2
    if hi - lo + 1 > MAX_GAIN_TABLE:      # one Riccati solve an entry: refused before the first
        raise FlatrackError(f"table_step: a gain table for reference speeds up to {speed_max:g} m/s at steps of "
                            f"{h:g} m/s has {count_text(hi - lo + 1)} entries, over the cap of "
                            f"{count_text(MAX_GAIN_TABLE)}; use a larger table_step")
    gains = np.array([lqr_gain(round(i * h, 12), controller.q, controller.r, controller.dt)
                      for i in range(lo, hi + 1)], float)
    return gains, lo


class CPeer:
    """The C twin of a Python peer controller (same configuration, reference, ``dt`` and options).

    Parameters
    ----------
    controller : PoseTracker
        One of :data:`PEERS` (one robot). Its state is not used or changed.
    speed_max : float, optional
        LTV LQR only: the largest reference speed (m/s) the gain table covers at first; the table
        grows when a step's reference is faster.
    """

    def __init__(self, controller: PoseTracker, *, speed_max: float = 1.0):
        backend_c._require()
        kind = PEERS.get(type(controller))
        if kind is None:
            raise ValueError(f"no C peer for {type(controller).__name__}; C peers: "
                             f"{', '.join(c.name for c in PEERS)}")
        self.controller = controller
        self.trajectory = controller.trajectory
        self.config = backend_c.c_config(controller.config)
        if isinstance(controller, FeedforwardController):
            # its PD gains are read from the ftk_config (c/include/ftk_peers_api.h)
            self.config.kp, self.config.kd, self.config.ki = controller.gains.kp, controller.gains.kd, 0.0
        self.peer = ffi.new("ftk_peer_config *")
        check_status(lib.ftk_peer_config_default(self.peer, getattr(lib, f"FTK_PEER_{kind}"), controller.dt),
                     "peer configuration")
        self._fill(controller)
        self._keep: list = []
        if kind == "LTV_LQR":
            self._table(speed_max)
        check_status(lib.ftk_peer_config_check(self.peer), "peer configuration")
        self.state = ffi.new("ftk_peer_state *")
        self._m = ffi.new("ftk_measurement *")
        self._ref = ffi.new("ftk_reference_point *")
        self._cmd = ffi.new("ftk_command *")
        self._times = ffi.new("ftk_real[]", int(lib.FTK_PEER_MAX_SAMPLES))
        self._goals = ffi.new("ftk_real[]", 2 * int(lib.FTK_PEER_MAX_SAMPLES))
        self._n = ffi.new("size_t *")
        self._t_last: float | None = None
        self.reset()

    def _fill(self, ctl: PoseTracker) -> None:
        p, o = self.peer, ctl.options
        if isinstance(ctl, KanayamaController):
            p.k_x, p.k_y, p.k_th = ctl.k_x, ctl.k_y, ctl.k_th
        elif isinstance(ctl, RamseteController):
            p.b, p.zeta = ctl.b, ctl.zeta
        elif isinstance(ctl, PurePursuitController):
            p.lookahead_by_time = int(o["lookahead"] == "time")
            p.lookahead_time, p.min_lookahead, p.max_lookahead = (o["lookahead_time"], o["min_lookahead"],
                                                                   o["max_lookahead"])
            p.k_along, p.samples = o["k_along"], o["samples"]
            p.rotate_min_angle, p.rotate_omega = o["rotate_min_angle"], o["rotate_omega"]

    def _table(self, speed_max: float) -> None:
        gains, index0 = lqr_table(self.controller, speed_max)
        buf = np.ascontiguousarray(gains.reshape(-1))
        cbuf = ffi.from_buffer("ftk_real[]", buf)
        self._keep = [buf, cbuf]
        self.peer.lqr_gains, self.peer.lqr_count, self.peer.lqr_index0 = cbuf, len(gains), index0
        self.peer.lqr_step = self.controller.table_step
        self._speed_max = speed_max

    def reset(self, t0: float = 0.0, u0: float = 0.0) -> None:
        """Start over (``PoseTracker.reset``): previous speed command ``u0`` (m/s); ``t0`` (s) is checked only."""
        check_time(t0, None)
        check_status(lib.ftk_peer_reset(self.config, self.peer, self.state, float(u0)), "peer reset")
        self._t_last = None

    def _reference(self, t: float) -> np.ndarray:
        """``p_r, p_r', p_r''`` at ``t`` as the Python sampler evaluates them (clamped to the span, at rest after)."""
        span = self.trajectory.t_span
        tt = t if span is None else min(max(t, span[0]), span[1])
        d = np.array(self.trajectory.derivatives(tt, 2), float).reshape(3, 2)
        if span is not None and t > span[1] + SPAN_SLACK:
            d[1:] = 0.0
        return d

    def _positions(self, times) -> np.ndarray:
        span = self.trajectory.t_span
        times = np.asarray(times, float)
        tt = times if span is None else np.clip(times, span[0], span[1])
        return np.asarray(self.trajectory.derivatives(tt, 2), float)[0]        # (2, K)

    def step(self, t: float, measurement: Measurement) -> Command:
        """The C peer's command at ``t`` (s) from ``measurement`` (one robot, floats); ``PoseTracker.step``."""
        t = check_time(t, self._t_last)
        ended = reference_ended(self.trajectory, t)
        d = self._reference(t)
        speed = math.hypot(d[1, 0], d[1, 1])
        if self.peer.kind == lib.FTK_PEER_LTV_LQR and speed >= self._speed_max:
            self._table(2.0 * speed)
        for i, value in enumerate(d.reshape(-1)):
            self._ref.ref[i] = value
        m = self._m
        m.x, m.y, m.theta = measurement.x, measurement.y, measurement.theta
        m.has_velocity = int(measurement.vx is not None)
        m.vx, m.vy = (measurement.vx, measurement.vy) if measurement.vx is not None else (0.0, 0.0)
        goals, n = ffi.NULL, 0
        if self.peer.kind == lib.FTK_PEER_PURE_PURSUIT:
            check_status(lib.ftk_peer_goal_times(self.peer, t, speed if speed > SPEED_EPS else 0.0, self._times, self._n),
                         "pure pursuit goal times")
            n = int(self._n[0])
            xy = self._positions(ffi.unpack(self._times, n))
            self._goals[0:2 * n] = np.ascontiguousarray(xy.T).reshape(-1).tolist()
            goals = self._goals
        status = lib.ftk_peer_step(self.config, self.peer, self.state, t, m, self._ref, int(ended), goals, n,
                                   self._cmd, ffi.NULL)
        check_status(status, "peer step")
        self._t_last = t
        return _command(self._cmd)

    @property
    def speed_state(self) -> float:
        """The speed state (m/s): the feedforward's ``u``, the previous speed command otherwise."""
        return float(self.state.u if self.peer.kind == lib.FTK_PEER_FEEDFORWARD else self.state.v)


def build_c(name: str, config, trajectory, *, dt: float, options: dict | None = None) -> CPeer:
    """The C twin of the registry's controller ``name`` (:func:`flatrack.control.registry.build`, same options).

    Raises
    ------
    ValueError
        ``name`` has no C twin (the flatness tracker has its own C step, ``ftk_step``; NMPC and MPPI none),
        or an option is wrong (:class:`~flatrack.control.common.OptionError`).
    """
    from flatrack.control.registry import build
    names = sorted(c.name for c in PEERS)
    if name not in names:
        raise ValueError(f"no C peer named {name!r}; C peers: {', '.join(names)}")
    return CPeer(build(name, config, trajectory, dt=dt, options=options))


def _command(c) -> Command:
    flags = {name: bool(c.limits & bit) for name, bit in _BITS.items()}
    return Command(v=c.v, omega=c.omega, wheel_left=c.wheel_left, wheel_right=c.wheel_right, a_t=c.a_t,
                   a_x=c.a_x, a_y=c.a_y, e_x=c.e_x, e_y=c.e_y, near_singular=bool(c.near_singular),
                   reference_ended=bool(c.reference_ended), **flags)


def simulate_peer_c(scenario, controller: PoseTracker) -> SimulationResult:
    """The sampled closed loop of a peer in C (``ftk_peer_simulate``), as ``simulate_sampled`` runs it.

    The plant is the kinematic unicycle with the controller's geometry (RK4, ``substeps`` per period),
    the controller ``controller``'s C twin at the scenario's ``rate_hz`` from its initial state.

    Parameters
    ----------
    scenario : Scenario
        A scenario without a ``plant`` (the kinematic unicycle) whose reference has a native C evaluator.
    controller : PoseTracker
        The Python peer (one of :data:`PEERS`) whose twin runs; its ``dt`` must be ``1 / rate_hz``.

    Returns
    -------
    SimulationResult
        The series of :func:`flatrack.simulation.sampled.simulate_sampled` with ``controller`` (N + 1
        samples: state, reference, commands, limit flags) and its metrics; ``info["backend"]`` is ``"c"``.
    """
    sim, ini = scenario.simulation, scenario.initial
    if scenario.plant is not None:
        raise ValueError("simulate_peer_c: the C peers run on the kinematic unicycle only; the scenario has a plant")
    dt = 1.0 / sim.rate_hz
    if controller.dt != dt:
        raise ValueError(f"simulate_peer_c: the controller's dt {controller.dt:g} s is not 1 / rate_hz = {dt:g} s")
    native = native_reference(scenario.trajectory)
    if native is None:
        raise FlatrackError("simulate_peer_c: the reference has no native C evaluator")
    traj, keep = native
    n = int(round(sim.duration * sim.rate_hz))
    t = np.arange(n + 1) * dt
    speed_max = 1.0
    if isinstance(controller, LTVUnicycleController):
        # the table covers every reference speed of the run's steps (v_r is evaluated there only)
        span = scenario.trajectory.t_span
        tt = t if span is None else np.clip(t, span[0], span[1])
        vel = np.asarray(scenario.trajectory.derivatives(tt, 2), float)[1]
        speed_max = float(np.max(np.hypot(vel[0], vel[1]))) + 1.0
    peer = CPeer(controller, speed_max=speed_max)
    rows = np.empty((n + 1, int(lib.FTK_PEER_SIM_COLUMNS)))
    status = lib.ftk_peer_simulate(peer.config, peer.peer, traj, 0.0, ini.x, ini.y, ini.theta, ini.u, n + 1,
                                   sim.substeps, ffi.from_buffer("ftk_real[]", rows))
    check_status(status, "peer simulation")
    del keep
    bits = rows[:, 10].astype(np.uint32)
    cmds = {name: rows[:, 5 + i].copy() for i, name in enumerate(("v", "omega", "a_t", "a_x", "a_y"))}
    for name in LIMIT_FLAGS:
        cmds[name] = (bits & _BITS[name]) != 0
    cmds["near_singular"] = rows[:, 11] != 0
    cmds["saturated"] = bits != 0
    ref = np.moveaxis(scenario.trajectory.derivatives(t, 2), -1, 0)
    info = {"mode": "sampled", "backend": "c", "rate_hz": sim.rate_hz, "substeps": sim.substeps,
            "integrator": "RK4 (fixed step, zero-order hold)", "controller": controller.name,
            "plant": "KinematicUnicycle"}
    return build_result(scenario, rows[:, 0].copy(), rows[:, 1:5].copy(), ref, cmds, info)
