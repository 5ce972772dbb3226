"""Closed-loop simulation of the tracking controller on the unicycle plant.

Two modes (``scenario.simulation.mode``):

- ``"continuous"``: plant, speed state and PID integral as one ODE
  ``s = (x, y, theta, u, ix, iy)``, integrated by DOP853 (8th order, adaptive)
  with tight tolerances; output on a uniform grid at ``output_rate_hz``. With
  PD gains and no active limit the simulated error matches the closed form to
  integrator precision.
- ``"sampled"``: :class:`~flatrack.control.flatness.TrackingController` at
  ``rate_hz``; ``(v, omega)`` held between samples (zero-order hold) and the
  unicycle integrated by fixed-step RK4 with ``substeps`` steps per sample.
  Output at every sample.

Use :func:`simulate`; the result is a :class:`SimulationResult`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from flatrack.core.closed_form import closed_form_error, initial_error
from flatrack.control.flatness import ControllerConfig, Measurement, TrackingController, control_law
from flatrack.errors import FlatrackError
from flatrack.core.metrics import tracking_metrics
from flatrack.io.json_out import write_json
from flatrack.io.scenario import Scenario

__all__ = ["SimulationResult", "simulate", "simulate_continuous", "simulate_sampled",
           "rk4_unicycle", "register_simulator", "CSV_COLUMNS"]

#: Columns of ``trajectory.csv``, in order (SI units; wheel speeds in rad/s).
CSV_COLUMNS = ("t", "x", "y", "theta", "u", "x_ref", "y_ref", "vx_ref", "vy_ref", "ax_ref", "ay_ref",
               "e_x", "e_y", "e_x_closed_form", "e_y_closed_form", "v", "omega", "wheel_left",
               "wheel_right", "a_t", "a_x", "a_y", "saturated", "near_singular")


@dataclass
class SimulationResult:
    """Time series and metrics of one run.

    Attributes
    ----------
    t : ndarray (N,)
        Time, s.
    state : ndarray (N, 4)
        ``x`` (m), ``y`` (m), ``theta`` (rad, CCW, unwrapped), ``u`` (m/s).
    reference : ndarray (N, 3, 2)
        ``p_d``, ``p_d'``, ``p_d''`` (m, m/s, m/s^2).
    error : ndarray (N, 2)
        ``p - p_d``, m.
    commands : dict of ndarray (N,)
        ``v`` (m/s), ``omega`` (rad/s), ``wheel_left``, ``wheel_right`` (rad/s),
        ``a_t``, ``a_x``, ``a_y`` (m/s^2), ``saturated``, ``near_singular`` (bool).
    closed_form : ndarray (N, 2) or None
        Closed-form error where it applies, m.
    metrics : dict
        See :func:`flatrack.core.metrics.tracking_metrics`.
    scenario : Scenario
    info : dict
        Run details: mode, backend, integrator statistics, notes.
    """

    t: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    commands: dict
    closed_form: np.ndarray | None
    metrics: dict
    scenario: Scenario
    info: dict = field(default_factory=dict)

    @property
    def x(self) -> np.ndarray:
        return self.state[:, 0]

    @property
    def y(self) -> np.ndarray:
        return self.state[:, 1]

    @property
    def theta(self) -> np.ndarray:
        return self.state[:, 2]

    @property
    def u(self) -> np.ndarray:
        return self.state[:, 3]

    @property
    def error_norm(self) -> np.ndarray:
        """``|p - p_d|`` in m, shape (N,)."""
        return np.hypot(self.error[:, 0], self.error[:, 1])

    def columns(self) -> dict[str, np.ndarray]:
        """All time series by :data:`CSV_COLUMNS` name."""
        ref, cf = self.reference, self.closed_form
        nan = np.full(len(self.t), np.nan)
        cols = {
            "t": self.t, "x": self.x, "y": self.y, "theta": self.theta, "u": self.u,
            "x_ref": ref[:, 0, 0], "y_ref": ref[:, 0, 1], "vx_ref": ref[:, 1, 0], "vy_ref": ref[:, 1, 1],
            "ax_ref": ref[:, 2, 0], "ay_ref": ref[:, 2, 1], "e_x": self.error[:, 0], "e_y": self.error[:, 1],
            "e_x_closed_form": cf[:, 0] if cf is not None else nan,
            "e_y_closed_form": cf[:, 1] if cf is not None else nan,
        }
        for name in ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y"):
            cols[name] = self.commands[name]
        cols["saturated"] = self.commands["saturated"].astype(int)
        cols["near_singular"] = self.commands["near_singular"].astype(int)
        return cols

    def write_csv(self, path: str | Path) -> None:
        """Write ``trajectory.csv`` (header row, :data:`CSV_COLUMNS`, SI units)."""
        cols = self.columns()
        names = list(cols)
        data = np.column_stack([np.asarray(cols[n], float) for n in names])
        with Path(path).open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            for row in data:
                writer.writerow(["" if math.isnan(v) else repr(float(v)) for v in row])

    def write_metrics(self, path: str | Path) -> None:
        """Write ``metrics.json``: the metrics plus the scenario name and run info (strict JSON, NaN -> null)."""
        payload = dict(self.metrics)
        payload["scenario"] = self.scenario.name
        payload["info"] = self.info
        write_json(path, payload)      # strict JSON: non-finite numbers are written as null


# ----------------------------------------------------------------------------- integrators


def rk4_unicycle(x: float, y: float, theta: float, v: float, omega: float, dt: float,
                 substeps: int = 1) -> tuple[float, float, float]:
    """Advance the unicycle with constant ``(v, omega)`` by ``dt`` (s) using ``substeps`` RK4 steps.

    The C core uses the same arithmetic (``c/src/ftk_sim.c``).
    """
    h = dt / substeps
    for _ in range(substeps):
        # theta' = omega is constant, so the RK4 stages only differ in the heading.
        th2 = theta + 0.5 * h * omega
        th4 = theta + h * omega
        c1, s1 = math.cos(theta), math.sin(theta)
        c2, s2 = math.cos(th2), math.sin(th2)
        c4, s4 = math.cos(th4), math.sin(th4)
        x += h * v * (c1 + 4.0 * c2 + c4) / 6.0
        y += h * v * (s1 + 4.0 * s2 + s4) / 6.0
        theta = th4
    return x, y, theta


def _law_series(cfg: ControllerConfig, t, x, y, th, u, ix, iy, ref) -> dict:
    names = ("v", "omega", "u_dot", "a_t", "a_x", "a_y", "e_x", "e_y", "saturated", "near_singular")
    rows = [control_law(cfg, x[k], y[k], th[k], u[k], ix[k], iy[k], ref[k]) for k in range(len(t))]
    out = {n: np.array([r[i] for r in rows]) for i, n in enumerate(names)}
    out["saturated"] = out["saturated"].astype(bool)
    out["near_singular"] = out["near_singular"].astype(bool)
    return out


def _finish(scenario: Scenario, t, state, ref, cmds, info) -> SimulationResult:
    cfg = scenario.controller
    error = state[:, :2] - ref[:, 0, :]
    wl, wr = cfg.robot.wheel_speeds(cmds["v"], cmds["omega"])
    commands = {"v": cmds["v"], "omega": cmds["omega"], "wheel_left": np.asarray(wl, float),
                "wheel_right": np.asarray(wr, float), "a_t": cmds["a_t"], "a_x": cmds["a_x"],
                "a_y": cmds["a_y"], "saturated": cmds["saturated"], "near_singular": cmds["near_singular"]}
    closed = None
    cf_diff = None
    notes = []
    ini = scenario.initial
    lo, hi = cfg.u_bounds
    u0 = min(max(ini.u, lo), hi)
    e0, de0 = initial_error((ini.x, ini.y), ini.theta, u0, ref[0])
    closed = closed_form_error(cfg.gains, e0, de0, t - t[0])
    applies = not cmds["saturated"].any() and not cmds["near_singular"].any()
    if info.get("mode") == "continuous" and applies:
        cf_diff = float(np.max(np.abs(error - closed)))
    elif info.get("mode") != "continuous":
        notes.append("closed form shown for reference; sampled mode matches it only to O(1/rate_hz)")
    else:
        notes.append("closed form does not apply: a limit or the singular speed |u| < eps was active")
    info["closed_form_applies"] = cf_diff is not None
    if notes:
        info["notes"] = notes
    met = tracking_metrics(t, error, commands["v"], commands["omega"], commands["a_x"], commands["a_y"],
                           commands["saturated"], commands["near_singular"],
                           settling_band=scenario.metrics.settling_band,
                           steady_state_window=scenario.metrics.steady_state_window,
                           closed_form_diff=cf_diff)
    return SimulationResult(t=t, state=state, reference=ref, error=error, commands=commands,
                            closed_form=closed, metrics=met, scenario=scenario, info=info)


#: Right-hand-side evaluations allowed in continuous mode: at least RHS_BUDGET_MIN, else
#: RHS_BUDGET_PER_SECOND per simulated second (smooth runs use a few hundred per second).
RHS_BUDGET_MIN = 200_000
RHS_BUDGET_PER_SECOND = 20_000


class _Stalled(Exception):
    """Raised inside the ODE right-hand side when the evaluation budget is spent."""

    def __init__(self, t: float):
        super().__init__(t)
        self.t = float(t)


def simulate_continuous(scenario: Scenario) -> SimulationResult:
    """The closed loop as one ODE (see the module docstring)."""
    cfg = scenario.controller
    sim = scenario.simulation
    traj = scenario.trajectory
    lo, hi = cfg.u_bounds
    ini = scenario.initial
    s0 = np.array([ini.x, ini.y, ini.theta, min(max(ini.u, lo), hi), 0.0, 0.0])
    pid = cfg.gains.is_pid
    imax = cfg.limits.integral_max
    # A limit whose anti-windup switches on a moving surface (the wheel-speed limit) makes
    # the right-hand side discontinuous; the adaptive integrator then crawls with tiny
    # steps for ever. A smooth run needs a few hundred evaluations per simulated second,
    # so stop with a clear message far beyond that instead of hanging.
    budget = int(max(RHS_BUDGET_MIN, RHS_BUDGET_PER_SECOND * sim.duration))
    evaluations = 0

    def rhs(t, s):
        nonlocal evaluations
        evaluations += 1
        if evaluations > budget:
            raise _Stalled(t)
        ref = traj.derivatives(t, 2)
        out = control_law(cfg, s[0], s[1], s[2], s[3], s[4], s[5], ref)
        c, sn = math.cos(s[2]), math.sin(s[2])
        dix = diy = 0.0
        if pid and not out.saturated:
            dix = out.e_x if abs(s[4]) < imax or s[4] * out.e_x < 0 else 0.0
            diy = out.e_y if abs(s[5]) < imax or s[5] * out.e_y < 0 else 0.0
        return [out.v * c, out.v * sn, out.omega, out.u_dot, dix, diy]

    n = int(round(sim.duration * sim.output_rate_hz))
    t_eval = np.linspace(0.0, sim.duration, n + 1)
    try:
        sol = solve_ivp(rhs, (0.0, sim.duration), s0, method="DOP853", t_eval=t_eval,
                        rtol=sim.rtol, atol=sim.atol)
    except _Stalled as stall:
        raise FlatrackError(
            f"{scenario.name}: continuous integration stalled at t = {stall.t:.6g} s after {budget} "
            f"evaluations (an active limit makes the closed loop discontinuous); use "
            f'simulation.mode = "sampled" or a looser simulation.rtol') from None
    if sol.status != 0:
        raise FlatrackError(f"{scenario.name}: integration failed ({sol.message})")
    s = sol.y.T
    ref = np.moveaxis(traj.derivatives(t_eval, 2), -1, 0)
    cmds = _law_series(cfg, t_eval, s[:, 0], s[:, 1], s[:, 2], s[:, 3], s[:, 4], s[:, 5], ref)
    info = {"mode": "continuous", "backend": "python", "integrator": "DOP853",
            "rtol": sim.rtol, "atol": sim.atol, "rhs_evaluations": int(sol.nfev)}
    return _finish(scenario, t_eval, s[:, :4].copy(), ref, cmds, info)


def simulate_sampled(scenario: Scenario) -> SimulationResult:
    """Controller at ``rate_hz`` with zero-order hold, RK4 plant (see the module docstring)."""
    cfg = scenario.controller
    sim = scenario.simulation
    ini = scenario.initial
    ctl = TrackingController(cfg, scenario.trajectory)
    ctl.reset(0.0, ini.u)
    dt = 1.0 / sim.rate_hz
    n = int(round(sim.duration * sim.rate_hz))
    t = np.arange(n + 1) * dt
    state = np.empty((n + 1, 4))
    names = ("v", "omega", "a_t", "a_x", "a_y")
    cmds = {k: np.empty(n + 1) for k in names}
    sat = np.zeros(n + 1, bool)
    sing = np.zeros(n + 1, bool)
    x, y, th = ini.x, ini.y, ini.theta
    for k in range(n + 1):
        cmd = ctl.step(t[k], Measurement(x, y, th))
        state[k] = (x, y, th, ctl.u)
        for name in names:
            cmds[name][k] = getattr(cmd, name)
        sat[k], sing[k] = cmd.saturated, cmd.near_singular
        if k < n:
            x, y, th = rk4_unicycle(x, y, th, cmd.v, cmd.omega, dt, sim.substeps)
    cmds["saturated"], cmds["near_singular"] = sat, sing
    ref = np.moveaxis(scenario.trajectory.derivatives(t, 2), -1, 0)
    info = {"mode": "sampled", "backend": "python", "rate_hz": sim.rate_hz, "substeps": sim.substeps,
            "integrator": "RK4 (fixed step, zero-order hold)"}
    return _finish(scenario, t, state, ref, cmds, info)


Simulator = Callable[..., SimulationResult]
_SIMULATORS: list[tuple[str, Simulator]] = []


def register_simulator(extra_key: str, simulator: Simulator) -> None:
    """Route scenarios that carry ``scenario.extras[extra_key]`` to ``simulator(scenario, **options)``."""
    _SIMULATORS.append((extra_key, simulator))


def simulate(scenario: Scenario, *, backend: str = "python", **options) -> SimulationResult:
    """Simulate a scenario.

    Parameters
    ----------
    scenario : Scenario
        From :func:`flatrack.load_scenario` or :func:`flatrack.scenario_from_dict`.
    backend : {"python", "c"}
        ``"c"`` runs the sampled mode in the compiled C core (same results to
        1e-9 m); only for ``mode = "sampled"`` scenarios.

    Returns
    -------
    SimulationResult
    """
    for key, simulator in _SIMULATORS:
        if key in scenario.extras:
            return simulator(scenario, backend=backend, **options)
    if backend == "c":
        from flatrack.simulation.backend_c import simulate_c  # noqa: PLC0415 (optional compiled extension)

        return simulate_c(scenario, **options)
    if backend != "python":
        raise FlatrackError(f"unknown backend {backend!r} (python or c)")
    if scenario.simulation.mode == "continuous":
        return simulate_continuous(scenario)
    return simulate_sampled(scenario)
