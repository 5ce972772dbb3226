"""Sampling MPC in the style of Nav2's MPPI controller, tracking the time-indexed reference.

Model predictive path integral control (G. Williams, A. Aldrich, E. Theodorou,
"Model predictive path integral control using covariance variable importance
sampling", arXiv:1509.01149, 2015; G. Williams et al., "Information theoretic
MPC for model-based reinforcement learning", ICRA 2017), as Nav2's
``nav2_mppi_controller`` runs it: at every step ``samples`` control sequences
``U + eps`` (``eps ~ N(0, diag(v_std^2, omega_std^2))`` per step) of
``horizon`` steps of ``step`` seconds are rolled out on the unicycle (midpoint
rule), each clipped to the robot's limits (speed bounds, ``omega_max``, the
wheel-speed scaling of :func:`flatrack.core.law.wheel_limit`, ``a_max`` between
steps and from the previous command); each gets the cost

    S = sum_{k=1..N} (q_k - q_r,k)' Q (q_k - q_r,k) + sum_{k=0..N-1} [(u_k - u_r,k)' R (u_k - u_r,k)
        + gamma (U_k - u_r,k)' Sigma^-1 eps_k]

(the tracking cost of :mod:`flatrack.control.nmpc`, heading error wrapped,
and Nav2's control-cost term, taken here relative to the reference's controls:
Nav2's ``gamma U' Sigma^-1 eps`` pulls every sequence towards standstill, which
at the paper's 5 m/s costs more than the whole tracking error), and the nominal sequence moves to the weighted
mean ``U <- U + sum_i w_i eps_i`` with ``w_i ~ exp(-(S_i - min S) / temperature)``.
Its first control is sent; the sequence, shifted by the elapsed time, starts
the next step (the first step starts from the reference's controls).

Defaults: Nav2 MPPI's ``batch_size = 1000`` samples, ``model_dt = 0.05 s``,
``temperature = 0.3``, ``gamma = 0.015``, ``vx_std = 0.2 m/s``,
``wz_std = 0.4 rad/s``, ``iteration_count = 1``; ``horizon = 30`` steps (1.5 s;
Nav2's default is 56 steps, 2.8 s, for path following at navigation speeds);
the weights ``Q = diag(1, 1, 0.5)``, ``R = diag(0.5, 0.05)`` are the NMPC's.
Nav2's path critics and its Savitzky-Golay smoothing of the sequence are not
used (the reference here is a trajectory, not a path). The noise comes from
``numpy.random.default_rng(seed + i)`` for robot ``i`` (``seed`` defaults to the
run's seed given to the constructor). Samples and rollouts are computed in
single precision, the nominal sequence in double.
"""

from __future__ import annotations

import math

import numpy as np

from flatrack.control.common import OptionError, PoseTracker
from flatrack.core.law import wheel_limit

__all__ = ["MPPIController"]


class MPPIController(PoseTracker):
    """MPPI tracking of the reference (see the module docstring); one sampler state per robot of a batch.

    Options: ``samples``, ``horizon`` (steps), ``step`` (s), ``temperature``, ``gamma``,
    ``v_std`` (m/s), ``omega_std`` (rad/s), ``q`` (3 weights), ``r`` (2 weights),
    ``iterations``, ``seed``.
    """

    name = "mppi"
    KEEPS_LIMITS = True
    DEFAULTS = {"samples": 1000, "horizon": 30, "step": 0.05, "temperature": 0.3, "gamma": 0.015, "v_std": 0.2,
                "omega_std": 0.4, "q": (1.0, 1.0, 0.5), "r": (0.5, 0.05), "iterations": 1, "seed": 0}

    def __init__(self, config, trajectory, *, dt: float, seed: int = 0, **options):
        options.setdefault("seed", seed)
        super().__init__(config, trajectory, dt=dt, **options)

    def _setup(self) -> None:
        self._positive("samples", "horizon", "step", "temperature", "v_std", "omega_std", "r", "iterations")
        o = self.options
        if not all(w >= 0 for w in o["q"]) or o["gamma"] < 0:
            raise OptionError("q", "weights and gamma must be >= 0")
        if o["samples"] * o["horizon"] > 5e6:
            raise OptionError("samples", "samples x horizon must be <= 5e6")
        if o["seed"] < 0:
            raise OptionError("seed", f"must be >= 0, got {o['seed']}")
        self.n, self.h = int(o["horizon"]), float(o["step"])
        self._std = np.array([o["v_std"], o["omega_std"]])

    def _reset_state(self) -> None:
        self._rngs = [np.random.default_rng(int(self.options["seed"]) + i) for i in range(self._n)]
        self._plans: list = [None] * self._n          # per robot: (t, U (N, 2))

    def _sample_times(self, t: float) -> np.ndarray:
        return t + self.h * np.arange(self.n + 1)

    def _clip(self, u, v_prev: float, dt: float):
        """Controls (S, N, 2) within the robot's limits, ``a_max`` applied along the sequence."""
        cfg = self.config
        lim = cfg.limits
        lo, hi = cfg.u_bounds
        v = np.clip(u[..., 0], lo, hi)
        omega = np.clip(u[..., 1], -lim.omega_max, lim.omega_max)
        if math.isfinite(lim.a_max):
            prev = np.full(v.shape[0], v_prev)
            for k in range(v.shape[1]):
                bound = lim.a_max * (dt if k == 0 else self.h)
                v[:, k] = np.clip(v[:, k], prev - bound, prev + bound)
                prev = v[:, k]
        v, omega, _ = wheel_limit(cfg, v, omega)
        return np.stack([v, omega], axis=-1)

    def _rollout_cost(self, x0, controls, ref):
        """Tracking cost (S,) of control sequences (S, N, 2) from pose ``x0`` (in the controls' precision)."""
        q, r = self.options["q"], self.options["r"]
        h = self.h
        f = controls.dtype
        rx, ry, rth, rv, rw = (np.asarray(ref[k], f) for k in ("x", "y", "theta", "v", "omega"))
        v, w = controls[..., 0], controls[..., 1]
        th = f.type(x0[2]) + f.type(h) * np.cumsum(w, axis=1)      # heading after each step
        mid = th - f.type(0.5 * h) * w                              # midpoint rule
        x = f.type(x0[0]) + f.type(h) * np.cumsum(v * np.cos(mid), axis=1)
        y = f.type(x0[1]) + f.type(h) * np.cumsum(v * np.sin(mid), axis=1)
        e_th = (th - rth[1:] + f.type(math.pi)) % f.type(2.0 * math.pi) - f.type(math.pi)
        cost = (q[0] * (x - rx[1:]) ** 2 + q[1] * (y - ry[1:]) ** 2 + q[2] * e_th ** 2
                + r[0] * (v - rv[:-1]) ** 2 + r[1] * (w - rw[:-1]) ** 2)
        return cost.sum(axis=1, dtype=float)

    def _plan(self, i: int, t: float, ref) -> np.ndarray:
        """Robot ``i``'s nominal sequence (N, 2) at ``t``: the previous one shifted, else the reference's."""
        if self._plans[i] is None:
            return np.column_stack([ref["v"][:-1], ref["omega"][:-1]])
        t_prev, plan = self._plans[i]
        old, new = t_prev + self.h * np.arange(self.n), t + self.h * np.arange(self.n)
        return np.column_stack([np.interp(new, old, plan[:, j]) for j in range(2)])

    def _optimise(self, i: int, t: float, x0, ref, dt: float):
        o = self.options
        plan = self._clip(self._plan(i, t, ref)[None], float(self._v[i]), dt)[0]
        inv_var = 1.0 / self._std ** 2
        ref_u = np.column_stack([ref["v"][:-1], ref["omega"][:-1]])
        for _ in range(int(o["iterations"])):
            # Samples and rollouts in single precision (half the memory traffic); the plan stays double.
            noise = self._rngs[i].standard_normal((int(o["samples"]), self.n, 2), dtype=np.float32)
            controls = self._clip(plan[None].astype(np.float32) + noise * self._std.astype(np.float32),
                                  float(self._v[i]), dt)
            eps = controls - plan[None]
            cost = self._rollout_cost(x0, controls, ref)
            cost += o["gamma"] * np.einsum("kj,skj->s", (plan - ref_u) * inv_var, eps)
            weights = np.exp(-(cost - cost.min()) / o["temperature"]).astype(float)
            weights /= weights.sum()
            plan = self._clip((plan + np.einsum("s,skj->kj", weights, eps))[None], float(self._v[i]), dt)[0]
        self._plans[i] = (t, plan)
        return plan[0]

    def _law(self, t, pose, x, y, theta):
        v, omega = np.empty(self._n), np.empty(self._n)
        for i in range(self._n):
            shift = 2.0 * math.pi * round((theta[i] - pose.theta[0]) / (2.0 * math.pi))
            ref = {"x": pose.x, "y": pose.y, "theta": pose.theta + shift, "v": pose.v, "omega": pose.omega}
            v[i], omega[i] = self._optimise(i, t, (x[i], y[i], theta[i]), ref, self._elapsed)
        return v, omega
