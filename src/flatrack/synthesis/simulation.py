"""Closed-loop simulation of a synthesized controller on its original system B.

The plant is system B ``y' = g(y, w)`` of the model file, closed by the
synthesized feedback ``w = d(y, u)`` and the outer linear loop on the state
``z = M^-1(y)`` of ``T(2, k)`` (per axis, ``e_j = z_j - p_d^(j-1)``)::

    u = p_d^(k) - c_1 e_k - c_2 e_(k-1) - ... - c_k e_1  [- c_(k+1) int e_1]

where ``s^k + c_1 s^(k-1) + ... + c_k`` (times ``s`` plus ``c_(k+1)`` with
integral action) is the characteristic polynomial chosen in ``[controller]``.
The error then obeys that linear ODE exactly, for any initial state; its
solution from the matrix exponential of the companion matrix is computed
independently of the simulation and compared with it
(``closed_form_max_abs_diff_m``).

Gains for ``k`` blocks (see ``docs/synthesis.md``): ``a = A`` gives the
repeated root ``(s + A)^k`` (``(s + A)^(k+1)`` with ``type = "pid"``);
``poles`` or ``kp``/``kd``/``ki`` give a polynomial of degree 2 or 3 that must
be of degree ``k`` (state feedback) or ``k + 1`` (integral action). For
``k = 3``, ``kp, kd, ki`` are then the coefficients of
``s^3 + kd s^2 + kp s + ki`` with no integral.
"""

from __future__ import annotations

import numpy as np
import sympy as sp
from scipy.linalg import expm

from flatrack.errors import FlatrackError, ScenarioError
from flatrack.core.law import chain_outer_loop
from flatrack.core.metrics import tracking_metrics
from flatrack.simulation.continuous import output_times, solve_scipy
from flatrack.simulation.result import SimulationResult

__all__ = ["simulate_model", "error_polynomial", "closed_form_error_k"]


def error_polynomial(scenario, k: int) -> tuple[np.ndarray, bool]:
    """Characteristic polynomial of the error (highest power first) and whether it has integral action.

    Raises
    ------
    ScenarioError
        If the ``[controller]`` gains do not fit ``k`` blocks.
    """
    raw = dict(scenario.raw.get("controller", {}))
    pid = raw.get("type") == "pid"
    if "a" in raw:
        degree = k + (1 if pid else 0)
        return np.poly([-float(raw["a"])] * degree).real, pid
    coeffs = scenario.controller.gains.characteristic
    degree = len(coeffs) - 1
    if degree == k:
        return coeffs, False
    if degree == k + 1:
        return coeffs, True
    raise ScenarioError(scenario.source, "controller",
                        f"the model is linearized to T(2, {k}): the gains must give a characteristic "
                        f"polynomial of degree {k} (or {k + 1} with integral action), got degree {degree}; "
                        f"use a = ... for the repeated root (s + a)^{k}")


def companion(coeffs: np.ndarray) -> np.ndarray:
    """Companion matrix of the monic polynomial ``coeffs`` (highest power first)."""
    d = len(coeffs) - 1
    a = np.zeros((d, d))
    a[:-1, 1:] = np.eye(d - 1)
    a[-1, :] = -np.asarray(coeffs[1:], float)[::-1]
    return a


def closed_form_error_k(coeffs, integral: bool, e0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Error ``e_1(t)`` per axis from ``expm`` of the companion matrix.

    Parameters
    ----------
    coeffs : array, monic characteristic polynomial, highest power first.
    integral : bool
        The first companion state is the error integral (starts at 0).
    e0 : ndarray, shape (k, 2)
        Initial ``e_j(0) = z_j(0) - p_d^(j-1)(0)`` per axis, m / s^(j-1).
    t : ndarray (N,), s.

    Returns
    -------
    ndarray (N, 2), m.
    """
    a = companion(coeffs)
    x0 = np.vstack([np.zeros((1, 2)), e0]) if integral else e0
    row = 1 if integral else 0
    # One batched call: expm accepts a stack of matrices (much faster than a loop of tiny calls).
    phi = expm(a[None, :, :] * np.asarray(t, float)[:, None, None])
    return (phi @ x0)[:, row, :]


def simulate_model(scenario, *, backend: str = "python", **options) -> SimulationResult:
    """Simulate a scenario whose ``[robot] model`` names a model file.

    Returns
    -------
    SimulationResult
        ``state`` columns: the two flat outputs (as x, y; m), the model's
        ``theta`` state if it has one (else NaN) and its ``u`` or ``v`` state
        if it has one (else NaN). ``commands``: ``v`` = speed of the flat
        output (m/s), ``omega`` = turn rate of its velocity (rad/s), ``a_x``,
        ``a_y`` = its acceleration (m/s^2), ``a_t`` the tangential part,
        wheel speeds NaN; plus ``input_<name>`` for each input of system B and
        ``linear_input_<name>`` for the outer-loop command ``u``. The
        model's whole state is ``result.model_state`` (dict name -> (N,)).
    """
    _check_model_run(scenario, backend, options)
    traj, res = scenario.trajectory, scenario.model.synthesis
    k = res.k
    coeffs, integral = error_polynomial(scenario, k)
    law, rhs, s0 = _closed_loop(scenario, coeffs, integral)
    m = len(res.model.states)
    t_eval = output_times(scenario.simulation)
    s, nfev = solve_scipy(scenario, rhs, s0, t_eval)
    z_all, u_all, w_all = _along(law, t_eval, s, m)
    ref = np.moveaxis(traj.derivatives(t_eval, 2), -1, 0)
    error = z_all[:, 0, :] - ref[:, 0, :]
    e0 = z_all[0] - np.moveaxis(traj.derivatives(t_eval[:1], k), -1, 0)[0, :k]   # derivatives 0..k-1 at t = 0
    closed = closed_form_error_k(coeffs, integral, e0, t_eval)
    cf_diff = float(np.max(np.abs(error - closed)))

    names = [sym.name for sym in res.model.states]
    model_state = {name: s[:, i] for i, name in enumerate(names)}
    nan = np.full(len(t_eval), np.nan)
    theta = model_state.get("theta", nan)
    speed_state = model_state.get("u", model_state.get("v", nan))
    state = np.column_stack([z_all[:, 0, 0], z_all[:, 0, 1], theta, speed_state])

    commands = _model_commands(res, k, z_all, u_all, w_all)

    met = tracking_metrics(t_eval, error, commands["v"], commands["omega"], commands["a_x"],
                           commands["a_y"], commands["saturated"], commands["near_singular"],
                           settling_band=scenario.metrics.settling_band,
                           steady_state_window=scenario.metrics.steady_state_window,
                           closed_form_diff=cf_diff)
    info = _model_info(scenario, nfev, coeffs, integral)
    result = SimulationResult(t=t_eval, state=state, reference=ref, error=error, commands=commands,
                              closed_form=closed, metrics=met, scenario=scenario, info=info)
    result.model_state = model_state
    return result


def _closed_loop(scenario, coeffs, integral: bool):
    """``(law, rhs, s0)`` of a model scenario: ``law(t, y, integral) -> (z, e, u, w)`` (flat output and
    its derivatives, their errors, the outer-loop command, the input of system B), the ODE's
    right-hand side in ``s = (y, integral)`` and its initial state."""
    spec, traj = scenario.model, scenario.trajectory
    res = spec.synthesis
    k, n = res.k, res.n
    # Outer-loop gains: c[i] multiplies e_(k - i + 1), i = 1..k; c[k + 1] the integral.
    c = np.asarray(coeffs, float)
    fns = spec.functions()
    m = len(res.model.states)

    def law(t, y, integ):
        z = np.asarray(fns.inverse(*y), float).reshape(k, n)
        ref = traj.derivatives(t, k)
        e = z - ref[:k]
        u = chain_outer_loop(c, e, ref[k], integ if integral else None)
        w = np.asarray(fns.feedback(*y, *u), float)
        return z, e, u, w

    def rhs(t, s):
        y = s[:m]
        _, e, _, w = law(t, y, s[m:])
        dy = np.asarray(fns.dynamics(*y, *w), float)
        if not np.all(np.isfinite(dy)):
            raise FlatrackError(f"{scenario.name}: the synthesized feedback is undefined at t = {t:.6g} s "
                                f"(singular set: {res.singular_set})")
        return np.concatenate([dy, e[0]]) if integral else dy

    s0 = np.concatenate([spec.initial, np.zeros(n)]) if integral else np.array(spec.initial, float)
    return law, rhs, s0


def _along(law, t_eval, s, m: int):
    """The law along the solution on the output grid (the same function as in the right-hand side):
    arrays of z (N, k, n), u (N, n) and w (N, inputs)."""
    z_all, u_all, w_all = [], [], []
    for i, tk in enumerate(t_eval):
        z, _, u, w = law(tk, s[i, :m], s[i, m:])
        z_all.append(z)
        u_all.append(u)
        w_all.append(w)
    return np.array(z_all), np.array(u_all), np.array(w_all)


def _model_commands(res, k: int, z_all, u_all, w_all) -> dict:
    """The flat output's motion as commands (v, omega, a_x, a_y, a_t) plus the model's inputs."""
    nan = np.full(len(z_all), np.nan)
    vel = z_all[:, 1, :] if k >= 2 else nan[:, None] * np.ones((1, 2))
    acc = z_all[:, 2, :] if k >= 3 else (u_all if k == 2 else nan[:, None] * np.ones((1, 2)))
    speed = np.hypot(vel[:, 0], vel[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        turn = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / speed ** 2
        tangential = (vel[:, 0] * acc[:, 0] + vel[:, 1] * acc[:, 1]) / speed
    finite = np.all(np.isfinite(w_all), axis=1)
    commands = {"v": speed, "omega": turn, "wheel_left": nan.copy(), "wheel_right": nan.copy(),
                "a_t": tangential, "a_x": acc[:, 0], "a_y": acc[:, 1],
                "saturated": np.zeros(len(z_all), bool), "near_singular": ~finite}
    for i, sym in enumerate(res.model.inputs):
        commands[f"input_{sym.name}"] = w_all[:, i]
    for i, sym in enumerate(res.model.linear_inputs):
        commands[f"linear_input_{sym.name}"] = u_all[:, i]

    return commands


def _check_model_run(scenario, backend: str, options: dict) -> None:
    """Refuse what a synthesized-model run cannot do, naming the key."""
    if backend != "python":
        raise FlatrackError(f"{scenario.source}: synthesized models run with the python backend only")
    if options:
        raise FlatrackError(f"unknown simulation options for a model scenario: {', '.join(options)}")
    if scenario.simulation.mode != "continuous":
        raise ScenarioError(scenario.source, "simulation.mode",
                            "synthesized models are simulated in continuous mode only")
    k = scenario.model.synthesis.k
    if scenario.trajectory.max_order < k:
        raise ScenarioError(scenario.source, "trajectory",
                            f"the model needs reference derivatives up to order {k}; "
                            f"this trajectory gives {scenario.trajectory.max_order}")


def _model_info(scenario, nfev: int, coeffs, integral: bool) -> dict:
    sim, spec = scenario.simulation, scenario.model
    res = spec.synthesis
    n, k = res.n, res.k
    info = {"mode": "continuous", "backend": "python", "integrator": "DOP853", "rtol": sim.rtol,
            "atol": sim.atol, "rhs_evaluations": nfev, "model": spec.path.name,
            "linear_system": f"T({n}, {k})", "flat_output": [sp.sstr(e) for e in res.flat_output],
            "feedback": [sp.sstr(e) for e in res.feedback],
            "error_polynomial": [float(x) for x in coeffs], "integral_action": integral,
            "closed_form_applies": True,
            "notes": ["state columns theta and u are the model's theta and u (or v) states where it has "
                      "them; v, omega, a_x, a_y describe the flat output's motion"]}
    return info
