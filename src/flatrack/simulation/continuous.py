"""Continuous-time simulation: the closed loop as one ODE.

The state ``s = (x, y, theta, u, ix, iy)`` (m, m, rad, m/s, m s, m s) of the
unicycle, the controller's speed state and the PID integral is integrated by
DOP853 (8th order, adaptive) with tight tolerances; the output is a uniform
grid at ``output_rate_hz``. The right-hand side evaluates the law of
:mod:`flatrack.core.law` on floats; the outputs on the grid are evaluated by
the same function on arrays over time. With PD gains and no active limit the
simulated error matches the closed form to integrator precision.
"""

from __future__ import annotations

import math

import numpy as np

from flatrack.core.law import control_law
from flatrack.errors import FlatrackError
from flatrack.simulation.result import SimulationResult, build_result
from flatrack.simulation.scenario import Scenario

__all__ = ["simulate_continuous", "law_series", "RHS_BUDGET_MIN", "RHS_BUDGET_PER_SECOND", "RHS_CHOICES"]

#: Right-hand-side evaluations allowed: at least RHS_BUDGET_MIN, else RHS_BUDGET_PER_SECOND per
#: simulated second (smooth runs use a few hundred per second).
RHS_BUDGET_MIN = 200_000
RHS_BUDGET_PER_SECOND = 20_000


class _Stalled(Exception):
    """Raised inside the ODE right-hand side when the evaluation budget is spent."""

    def __init__(self, t: float):
        super().__init__(t)
        self.t = float(t)


def law_series(cfg, x, y, theta, u, ix, iy, ref: np.ndarray) -> dict:
    """The law's outputs along a trajectory: arrays (N,) in, a dict of arrays (N,) out.

    ``ref`` has shape (N, 3, 2). Evaluated by :func:`flatrack.core.law.control_law`
    on arrays, so each sample equals the scalar evaluation bit for bit.
    """
    out = control_law(cfg, x, y, theta, u, ix, iy, np.moveaxis(ref, 0, -1))
    return {name: np.asarray(value) for name, value in out._asdict().items()}


#: Right-hand sides of :func:`simulate_continuous`: "auto" is the C one where the reference has a native
#: C evaluator, else the Python one.
RHS_CHOICES = ("auto", "c", "python")


def _python_rhs(scenario: Scenario, budget: int, reference=None):
    """The right-hand side on the Python law and reference; raises _Stalled past ``budget`` calls.

    ``reference(t)`` (shape (3, 2)) replaces ``scenario.trajectory.derivatives(t, 2)`` if given.
    """
    cfg = scenario.controller
    derivatives = scenario.trajectory.derivatives if reference is None else (lambda t, _: reference(t))
    pid = cfg.gains.is_pid
    imax = cfg.limits.integral_max
    evaluations = 0

    def rhs(t, s):
        nonlocal evaluations
        evaluations += 1
        if evaluations > budget:
            raise _Stalled(t)
        ref = derivatives(t, 2)
        x, y, th, u, ix, iy = (float(v) for v in s)
        out = control_law(cfg, x, y, th, u, ix, iy, ref)
        dix = diy = 0.0
        if pid and not out.saturated:
            dix = out.e_x if abs(ix) < imax or ix * out.e_x < 0 else 0.0
            diy = out.e_y if abs(iy) < imax or iy * out.e_y < 0 else 0.0
        return [out.v * math.cos(th), out.v * math.sin(th), out.omega, out.u_dot, dix, diy]

    return rhs


def _c_rhs(scenario: Scenario, budget: int):
    """The right-hand side in the C core (``ftk_continuous_rhs``), or None without a native reference.

    The reference is the C backend's (:mod:`flatrack.simulation.backend_c`): a native evaluator
    checked against the Python one, never a callback (the Python right-hand side is faster then).
    """
    from flatrack.simulation import backend_c  # noqa: PLC0415 (compiled extension)

    if not backend_c.available():
        return None
    ref = backend_c._reference(scenario, "auto", scenario.simulation.duration)
    if ref.source != "native":
        return None
    ffi, lib = backend_c.ffi, backend_c.lib
    cfg = backend_c.c_config(scenario.controller)
    counter = ffi.new("ftk_eval_budget *")
    counter.limit = budget
    fn, traj, from_buffer, empty = lib.ftk_continuous_rhs, ref.traj, ffi.from_buffer, np.empty
    capacity, n_states = lib.FTK_ERR_CAPACITY, lib.FTK_CONTINUOUS_STATES
    keep = ref.keep  # the arrays the C trajectory points into live as long as rhs

    def rhs(t, s):
        # A fresh output array a call: the integrator keeps the derivatives it is given.
        ds = empty(n_states)
        status = fn(cfg, traj, t, from_buffer("double[]", s), from_buffer("double[]", ds), counter)
        if status < 0:
            if status == capacity:
                raise _Stalled(t)
            backend_c._check(status, f"{scenario.name}: continuous right-hand side at t = {t:.6g} s")
        return ds

    rhs.keep = keep
    return rhs


def simulate_continuous(scenario: Scenario, *, rhs: str = "auto") -> SimulationResult:
    """Simulate the scenario's closed loop as one ODE (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        A scenario (its ``simulation`` settings: ``duration``, ``output_rate_hz``, ``rtol``, ``atol``).
    rhs : {"auto", "c", "python"}
        The right-hand side: ``"c"`` the C core's (``ftk_continuous_rhs``; needs a reference with a
        native C evaluator), ``"python"`` :func:`flatrack.core.law.control_law` on floats with the
        Python reference, ``"auto"`` the C one where it applies. Both evaluate the same law and
        reference (to rounding), so the runs agree to integrator precision.

    Returns
    -------
    SimulationResult
        ``info["rhs"]`` says which right-hand side ran (``"c"`` or ``"python"``),
        ``info["rhs_evaluations"]`` how many times.
    """
    from scipy.integrate import solve_ivp  # noqa: PLC0415 (keeps `import flatrack` light)

    if rhs not in RHS_CHOICES:
        raise FlatrackError(f"rhs must be {', '.join(RHS_CHOICES)}, got {rhs!r}")
    cfg = scenario.controller
    sim = scenario.simulation
    traj = scenario.trajectory
    lo, hi = cfg.u_bounds
    ini = scenario.initial
    s0 = np.array([ini.x, ini.y, ini.theta, min(max(ini.u, lo), hi), 0.0, 0.0])
    # A limit whose anti-windup switches on a moving surface (the wheel-speed limit) makes
    # the right-hand side discontinuous; the adaptive integrator then crawls with tiny
    # steps for ever. A smooth run needs a few hundred evaluations per simulated second,
    # so stop with a clear message far beyond that instead of hanging.
    budget = int(max(RHS_BUDGET_MIN, RHS_BUDGET_PER_SECOND * sim.duration))
    chosen = None if rhs == "python" else _c_rhs(scenario, budget)
    if chosen is None and rhs == "c":
        raise FlatrackError(f"{scenario.name}: the C right-hand side needs a reference with a native C evaluator")
    used = "python" if chosen is None else "c"
    fun = _python_rhs(scenario, budget) if chosen is None else chosen

    n = int(round(sim.duration * sim.output_rate_hz))
    t_eval = np.linspace(0.0, sim.duration, n + 1)
    try:
        sol = solve_ivp(fun, (0.0, sim.duration), s0, method="DOP853", t_eval=t_eval,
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
    cmds = law_series(cfg, s[:, 0], s[:, 1], s[:, 2], s[:, 3], s[:, 4], s[:, 5], ref)
    info = {"mode": "continuous", "backend": "python", "integrator": "DOP853", "rhs": used,
            "rtol": sim.rtol, "atol": sim.atol, "rhs_evaluations": int(sol.nfev)}
    return build_result(scenario, t_eval, s[:, :4].copy(), ref, cmds, info)
