"""Nonlinear model predictive control of the unicycle with CasADi, the robot's limits as hard constraints.

At every step, from the measured pose ``q_0 = (x, y, theta)``, over ``horizon``
steps of ``step`` seconds (multiple shooting, one RK4 step per interval)::

    min  sum_{k=1..N} (q_k - q_r,k)' Q (q_k - q_r,k) + sum_{k=0..N-1} (u_k - u_r,k)' R (u_k - u_r,k)
    s.t. q_(k+1) = RK4(q_k, u_k, step)             unicycle, u = (v, omega)
         lo <= v_k <= hi                           [0, v_max] forward, [-v_max, v_max] bidirectional
         |omega_k| <= omega_max
         |v_k -+ omega_k d / 2| <= r wheel_speed_max
         |v_0 - v_prev| <= a_max dt,  |v_(k+1) - v_k| <= a_max step

with the reference pose and controls ``u_r = (v_r, omega_r)`` of
:class:`flatrack.control.common.ReferenceSampler` at ``t + k step`` (its
heading shifted by a multiple of 2 pi to within pi of the measured one). The
first control ``u_0`` is sent. Defaults: ``horizon = 20``, ``step = 0.05 s``,
``Q = diag(1, 1, 0.5)`` (1/m^2, 1/m^2, 1/rad^2), ``R = diag(0.5, 0.05)``
(s^2/m^2, s^2/rad^2), the figures of flatrack's comparison specification (no
single published default exists for a unicycle tracking MPC); ``terminal``
multiplies the weight of the last state error (default 1: none added).

Solvers: ``"sqp"`` (default: CasADi's ``sqpmethod`` with its bundled active-set
QP solver ``qrqp``, exact Hessian) or ``"ipopt"`` (interior point with MUMPS);
both warm-start from the previous solution shifted by the elapsed time and
stop after ``max_iter`` iterations. On the shipped ``paper`` and ``stress``
suites the two give the same trajectories to 1e-6 m, and IPOPT takes 2 to 5
times longer per step (docs/compare.md; ``bench/bench_compare.py``): with IPOPT the
``paper`` suite does not fit its 60 s budget on a 2-core machine. The solve
time is measured at every step (:attr:`NMPCController.solve_times_us`); with
``delay = "measured"`` the loop sees it as dead time: a command is sent at the
first step at least its solve time after the measurement it was computed from
(the previous command holds until then), so any solve time delays the command
by at least one loop period.

Commands at a limit are flagged like the other controllers' (an active
constraint of ``u_0``, to a relative 1e-6). Built solvers are cached per
process (by horizon, step, weights, solver and which limits are finite).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from flatrack.control.common import OptionError, PoseTracker
from flatrack.core.limits import MAX_HORIZON, MAX_SOLVER_ITERATIONS

__all__ = ["NMPCController"]


@functools.lru_cache(maxsize=32)
def _solver(horizon: int, step: float, q: tuple, r: tuple, terminal: float, solver: str, max_iter: int,
            half_track, accel: bool):
    """The CasADi NLP solver of one problem structure (``half_track`` None: no wheel constraint)."""
    from flatrack.extras import require  # noqa: PLC0415

    ca = require("casadi", feature="the nmpc controller")  # CasADi only when an NMPC is built

    n = horizon
    xs, us = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    f = ca.Function("f", [xs, us], [ca.vertcat(us[0] * ca.cos(xs[2]), us[0] * ca.sin(xs[2]), us[1])])
    k1 = f(xs, us)
    k2 = f(xs + 0.5 * step * k1, us)
    k3 = f(xs + 0.5 * step * k2, us)
    k4 = f(xs + step * k3, us)
    rk4 = ca.Function("rk4", [xs, us], [xs + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])
    x = ca.SX.sym("X", 3, n + 1)
    u = ca.SX.sym("U", 2, n)
    p = ca.SX.sym("P", 5 * n)
    ref_x = ca.reshape(p[:3 * n], 3, n)
    ref_u = ca.reshape(p[3 * n:], 2, n)
    qm, rm = ca.diag(ca.DM(q)), ca.diag(ca.DM(r))
    cost = 0
    g = []
    for k in range(n):
        e, du = x[:, k + 1] - ref_x[:, k], u[:, k] - ref_u[:, k]
        cost += (terminal if k == n - 1 else 1.0) * ca.mtimes([e.T, qm, e]) + ca.mtimes([du.T, rm, du])
        g.append(x[:, k + 1] - rk4(x[:, k], u[:, k]))
    if half_track is not None:
        g += [u[0, :].T - half_track * u[1, :].T, u[0, :].T + half_track * u[1, :].T]
    if accel:
        g += [u[0, 0], (u[0, 1:] - u[0, :-1]).T]
    nlp = {"x": ca.vertcat(ca.vec(x), ca.vec(u)), "f": cost, "g": ca.vertcat(*g), "p": p}
    if solver == "ipopt":
        opts = {"print_time": False, "error_on_fail": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-8,
                          "warm_start_init_point": "yes", "mu_init": 1e-4, "bound_relax_factor": 0.0}}
        return ca.nlpsol("nmpc", "ipopt", nlp, opts)
    opts = {"print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
            "error_on_fail": False, "max_iter": max_iter, "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False, "max_iter": 200}}
    return ca.nlpsol("nmpc", "sqpmethod", nlp, opts)


class NMPCController(PoseTracker):
    """Nonlinear MPC with CasADi (see the module docstring); one solver state per robot of a batch.

    Options: ``horizon`` (steps), ``step`` (s), ``q`` (3 weights), ``r`` (2 weights),
    ``terminal`` (weight factor of the last state error), ``solver`` (``"sqp"`` or ``"ipopt"``),
    ``max_iter``, ``delay`` (``"none"`` or ``"measured"``).
    """

    name = "nmpc"
    KEEPS_LIMITS = True
    DEFAULTS = {"horizon": 20, "step": 0.05, "q": (1.0, 1.0, 0.5), "r": (0.5, 0.05), "terminal": 1.0,
                "solver": "sqp",
                "max_iter": 100, "delay": "none"}
    CHOICES = {"solver": ("sqp", "ipopt"), "delay": ("none", "measured")}

    def _setup(self) -> None:
        o = self.options
        self._positive("horizon", "step", "r", "max_iter", "terminal")
        if not all(w >= 0 for w in o["q"]):
            raise OptionError("q", f"weights must be >= 0, got {o['q']!r}")
        if o["horizon"] > MAX_HORIZON:
            raise OptionError("horizon", f"must be <= {MAX_HORIZON}, got {o['horizon']}")
        if o["max_iter"] > MAX_SOLVER_ITERATIONS:
            raise OptionError("max_iter", f"must be <= {MAX_SOLVER_ITERATIONS}, got {o['max_iter']}")
        lim, robot = self.config.limits, self.config.robot
        self.n, self.h = int(o["horizon"]), float(o["step"])
        wheels = math.isfinite(lim.wheel_speed_max)
        self._accel = math.isfinite(lim.a_max)
        self._wheel_v = robot.wheel_radius * lim.wheel_speed_max if wheels else None
        self._half = 0.5 * robot.track_width if wheels else None
        self._key = (self.n, self.h, o["q"], o["r"], o["terminal"], o["solver"], int(o["max_iter"]), self._half, self._accel)
        self._bounds()

    def _bounds(self) -> None:
        lim = self.config.limits
        lo, hi = self.config.u_bounds
        n = self.n
        nx = 3 * (n + 1)
        self._lbx = np.full(nx + 2 * n, -np.inf)
        self._ubx = np.full(nx + 2 * n, np.inf)
        self._lbx[nx::2], self._ubx[nx::2] = lo, hi
        self._lbx[nx + 1::2], self._ubx[nx + 1::2] = -lim.omega_max, lim.omega_max
        g_lo, g_hi = [np.zeros(3 * n)], [np.zeros(3 * n)]
        if self._half is not None:
            g_lo.append(np.full(2 * n, -self._wheel_v))
            g_hi.append(np.full(2 * n, self._wheel_v))
        if self._accel:
            g_lo.append(np.full(n, -lim.a_max * self.h))
            g_hi.append(np.full(n, lim.a_max * self.h))
        self._lbg, self._ubg = np.concatenate(g_lo), np.concatenate(g_hi)

    def _reset_state(self) -> None:
        self.solver = _solver(*self._key)
        self._warm = [None] * self._n          # per robot: (t, w, lam_x, lam_g)
        self._queue = [[] for _ in range(self._n)]   # per robot: (release time, v, omega)
        self._applied = [(float(v), 0.0) for v in self._v]
        self.solve_times_us: list[float] = []
        self.failures = 0
        self.iterations: list[int] = []

    def _sample_times(self, t: float) -> np.ndarray:
        return t + self.h * np.arange(self.n + 1)

    def _guess(self, i: int, t: float, x0, ref_x, ref_u):
        """Initial point: the robot's previous solution shifted to ``t``, else the reference."""
        n, warm = self.n, self._warm[i]
        if warm is None:
            xs = np.column_stack([x0, ref_x])
            return np.concatenate([xs.T.ravel(), ref_u.T.ravel()]), None, None
        t_prev, w, lam_x, lam_g = warm
        old_t, new_t = t_prev + self.h * np.arange(n + 1), t + self.h * np.arange(n + 1)
        xs = w[:3 * (n + 1)].reshape(n + 1, 3)
        us = w[3 * (n + 1):].reshape(n, 2)
        xs = np.column_stack([np.interp(new_t, old_t, xs[:, j]) for j in range(3)])
        us = np.column_stack([np.interp(new_t[:-1], old_t[:-1], us[:, j]) for j in range(2)])
        xs[0] = x0
        return np.concatenate([xs.ravel(), us.ravel()]), lam_x, lam_g

    def _solve(self, i: int, t: float, x0, pose, dt: float):
        """Solve robot ``i``'s problem; returns ``u_0`` and the solve time (s)."""
        n = self.n
        theta_r = pose.theta + 2.0 * math.pi * round((x0[2] - pose.theta[0]) / (2.0 * math.pi))
        ref_x = np.vstack([pose.x[1:], pose.y[1:], theta_r[1:]])
        ref_u = np.vstack([pose.v[:-1], pose.omega[:-1]])
        w0, lam_x, lam_g = self._guess(i, t, x0, ref_x, ref_u)
        lbx, ubx, lbg, ubg = self._lbx.copy(), self._ubx.copy(), self._lbg, self._ubg
        lbx[:3], ubx[:3] = x0, x0
        if self._accel:
            lbg, ubg = lbg.copy(), ubg.copy()
            a = self.config.limits.a_max * dt
            lbg[-n], ubg[-n] = self._v[i] - a, self._v[i] + a
        args = {"x0": w0, "p": np.concatenate([ref_x.T.ravel(), ref_u.T.ravel()]), "lbx": lbx, "ubx": ubx,
                "lbg": lbg, "ubg": ubg}
        if lam_x is not None:
            args.update(lam_x0=lam_x, lam_g0=lam_g)
        started = time.perf_counter()
        sol = self.solver(**args)
        elapsed = time.perf_counter() - started
        stats = self.solver.stats()
        if not stats.get("success", False):
            self.failures += 1
        self.iterations.append(int(stats.get("iter_count", 0)))
        w = np.asarray(sol["x"]).ravel()
        if np.all(np.isfinite(w)):
            self._warm[i] = (t, w, np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel())
        else:
            self._warm[i] = None
        k = 3 * (n + 1)
        return (w[k], w[k + 1]), elapsed

    def _law(self, t, pose, x, y, theta):
        v, omega = np.empty(self._n), np.empty(self._n)
        for i in range(self._n):
            u0, elapsed = self._solve(i, t, np.array([x[i], y[i], theta[i]]), pose, self._elapsed)
            self.solve_times_us.append(1e6 * elapsed)
            if self.options["delay"] == "none":
                v[i], omega[i] = u0
                continue
            self._queue[i].append((t + elapsed, *u0))
            while self._queue[i] and self._queue[i][0][0] <= t + 1e-12:
                self._applied[i] = self._queue[i].pop(0)[1:]
            v[i], omega[i] = self._applied[i]
        return v, omega

    def diagnostics(self) -> dict:
        """Solve-time percentiles (µs), failed solves and mean iterations since :meth:`reset`."""
        times = np.asarray(self.solve_times_us)
        if not len(times):
            return {}
        return {"solve_p50_us": float(np.percentile(times, 50)), "solve_p99_us": float(np.percentile(times, 99)),
                "solve_max_us": float(times.max()), "solver_failures": int(self.failures),
                "solver_iterations_mean": float(np.mean(self.iterations))}
