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
run's seed given to the constructor), drawn in single precision; everything
else is computed in double precision.

Rollouts (option ``rollouts``): ``"auto"`` (the default) rolls the samples out
and makes the weighted update in the C core (``ftk_mppi_iterate``,
``c/src/ftk_mppi.c``) when the extension is built, else in numpy; ``"c"``
requires the C core, ``"numpy"`` forces the numpy implementation (the oracle of
the C kernel: the two agree to rounding on the same draws, see
``tests/test_mppi_c.py``). The noise is drawn here in both cases.
"""

from __future__ import annotations

import math

import numpy as np

from flatrack.control import c_core
from flatrack.control.common import OptionError, PoseTracker
from flatrack.core.law import wheel_limit
from flatrack.core.limits import MAX_MPPI_ROLLOUT_STEPS, count_text

__all__ = ["MPPIController"]


class MPPIController(PoseTracker):
    """MPPI tracking of the reference (see the module docstring); one sampler state per robot of a batch.

    Options: ``samples``, ``horizon`` (steps), ``step`` (s), ``temperature``, ``gamma``,
    ``v_std`` (m/s), ``omega_std`` (rad/s), ``q`` (3 weights), ``r`` (2 weights),
    ``iterations``, ``seed``, ``rollouts`` (``"auto"``, ``"c"`` or ``"numpy"``).
    """

    name = "mppi"
    KEEPS_LIMITS = True
    DEFAULTS = {"samples": 1000, "horizon": 30, "step": 0.05, "temperature": 0.3, "gamma": 0.015, "v_std": 0.2,
                "omega_std": 0.4, "q": (1.0, 1.0, 0.5), "r": (0.5, 0.05), "iterations": 1, "seed": 0,
                "rollouts": "auto"}
    CHOICES = {"rollouts": ("auto", "c", "numpy")}

    def __init__(self, config, trajectory, *, dt: float, seed: int = 0, **options):
        options.setdefault("seed", seed)
        super().__init__(config, trajectory, dt=dt, **options)

    def _setup(self) -> None:
        self._positive("samples", "horizon", "step", "temperature", "v_std", "omega_std", "r", "iterations")
        o = self.options
        if not all(w >= 0 for w in o["q"]) or o["gamma"] < 0:
            raise OptionError("q", "weights and gamma must be >= 0")
        self._check_work()
        if o["seed"] < 0:
            raise OptionError("seed", f"must be >= 0, got {o['seed']}")
        self.n, self.h = int(o["horizon"]), float(o["step"])
        self._std = np.array([o["v_std"], o["omega_std"]])
        use_c = o["rollouts"] == "c" or (o["rollouts"] == "auto" and c_core.available("ftk_mppi_iterate"))
        if use_c and not c_core.available("ftk_mppi_iterate"):
            raise OptionError("rollouts", "the C core (flatrack._ftk) is not built; reinstall with `pip install -e .` "
                              "or use rollouts = \"numpy\"")
        self._kernel = None
        if use_c:
            try:
                self._kernel = _CRollouts(self.config, o)
            except OptionError:
                if o["rollouts"] == "c":    # "auto" keeps to numpy where C refuses the configuration
                    raise

    def _check_work(self) -> None:
        """Refuse ``samples x horizon x iterations`` over :data:`flatrack.core.limits.MAX_MPPI_ROLLOUT_STEPS`,
        naming the option furthest above its default (the one that most likely made it large)."""
        o = self.options
        keys = ("samples", "horizon", "iterations")
        work = int(o["samples"]) * int(o["horizon"]) * int(o["iterations"])
        if work > MAX_MPPI_ROLLOUT_STEPS:
            key = max(keys, key=lambda k: o[k] / self.DEFAULTS[k])
            raise OptionError(key, f"samples x horizon x iterations = {count_text(o['samples'])} x "
                              f"{count_text(o['horizon'])} x {count_text(o['iterations'])} = {count_text(work)} "
                              f"rollout steps per control step, over the cap of {count_text(MAX_MPPI_ROLLOUT_STEPS)}")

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
        """Tracking cost (S,) of control sequences (S, N, 2) from pose ``x0``."""
        q, r = self.options["q"], self.options["r"]
        h = self.h
        v, w = controls[..., 0], controls[..., 1]
        th = x0[2] + h * np.cumsum(w, axis=1)      # heading after each step
        mid = th - 0.5 * h * w                      # midpoint rule
        x = x0[0] + h * np.cumsum(v * np.cos(mid), axis=1)
        y = x0[1] + h * np.cumsum(v * np.sin(mid), axis=1)
        e_th = (th - ref["theta"][1:] + math.pi) % (2.0 * math.pi) - math.pi
        cost = (q[0] * (x - ref["x"][1:]) ** 2 + q[1] * (y - ref["y"][1:]) ** 2 + q[2] * e_th ** 2
                + r[0] * (v - ref["v"][:-1]) ** 2 + r[1] * (w - ref["omega"][:-1]) ** 2)
        return cost.sum(axis=1)

    def _plan(self, i: int, t: float, ref) -> np.ndarray:
        """Robot ``i``'s nominal sequence (N, 2) at ``t``: the previous one shifted, else the reference's."""
        if self._plans[i] is None:
            return np.column_stack([ref["v"][:-1], ref["omega"][:-1]])
        t_prev, plan = self._plans[i]
        old, new = t_prev + self.h * np.arange(self.n), t + self.h * np.arange(self.n)
        return np.column_stack([np.interp(new, old, plan[:, j]) for j in range(2)])

    def _iterate_numpy(self, x0, plan, noise, ref, v_prev: float, dt: float):
        """One iteration in numpy: the new nominal sequence (N, 2) and the samples' costs (S,) from
        the clipped ``plan`` (N, 2) and standard normal ``noise`` (S, N, 2)."""
        o = self.options
        inv_var = 1.0 / self._std ** 2
        ref_u = np.column_stack([ref["v"][:-1], ref["omega"][:-1]])
        controls = self._clip(plan[None] + noise * self._std, v_prev, dt)
        eps = controls - plan[None]
        cost = self._rollout_cost(x0, controls, ref)
        cost += o["gamma"] * np.einsum("kj,skj->s", (plan - ref_u) * inv_var, eps)
        weights = np.exp(-(cost - cost.min()) / o["temperature"])
        weights /= weights.sum()
        return self._clip((plan + np.einsum("s,skj->kj", weights, eps))[None], v_prev, dt)[0], cost

    def _iterate(self, x0, plan, noise, ref, v_prev: float, dt: float):
        """One iteration (see :meth:`_iterate_numpy`) in C when the kernel is in use; a non-finite
        pose or cost, which C refuses, goes through numpy (whose commands are then held)."""
        if self._kernel is not None:
            out = self._kernel.iterate(x0, plan, noise, ref, v_prev, dt)
            if out is not None:
                return out
        return self._iterate_numpy(x0, plan, noise, ref, v_prev, dt)

    def _optimise(self, i: int, t: float, x0, ref, dt: float):
        o = self.options
        v_prev = float(self._v[i])
        plan = self._plan(i, t, ref)
        plan = self._clip(plan[None], v_prev, dt)[0] if self._kernel is None else self._kernel.clip(plan, v_prev, dt)
        for _ in range(int(o["iterations"])):
            # Single-precision draws (the same stream on both paths), used in double.
            noise = self._rngs[i].standard_normal((int(o["samples"]), self.n, 2), dtype=np.float32)
            plan, _ = self._iterate(x0, plan, noise, ref, v_prev, dt)
        self._plans[i] = (t, plan)
        return plan[0]

    def _law(self, t, pose, x, y, theta):
        v, omega = np.empty(self._n), np.empty(self._n)
        for i in range(self._n):
            shift = 2.0 * math.pi * round((theta[i] - pose.theta[0]) / (2.0 * math.pi))
            ref = {"x": pose.x, "y": pose.y, "theta": pose.theta + shift, "v": pose.v, "omega": pose.omega}
            v[i], omega[i] = self._optimise(i, t, (x[i], y[i], theta[i]), ref, self._elapsed)
        return v, omega


class _CRollouts:
    """The C kernel of :class:`MPPIController` (``ftk_mppi_clip``, ``ftk_mppi_iterate``) with its buffers."""

    def __init__(self, config, options: dict):
        ffi, lib = c_core.ffi, c_core.lib
        self.ffi, self.lib = ffi, lib
        self.cfg = ffi.new("ftk_config *")
        c_core.fill_config(self.cfg, config)
        m = self.mcfg = ffi.new("ftk_mppi_config *")
        m.samples, m.horizon, m.step = int(options["samples"]), int(options["horizon"]), float(options["step"])
        m.temperature, m.gamma = float(options["temperature"]), float(options["gamma"])
        m.v_std, m.omega_std = float(options["v_std"]), float(options["omega_std"])
        m.q = [float(x) for x in options["q"]]
        m.r = [float(x) for x in options["r"]]
        status = lib.ftk_config_check(self.cfg)
        if status < 0:
            self._refuse(status, "the robot's configuration")
        status = lib.ftk_mppi_config_check(m)
        if status < 0:
            self._refuse(status, "the options")
        n = int(options["horizon"])
        self.pose = np.empty(3)
        self.ref = np.empty((5, n + 1))
        self.costs = np.empty(int(options["samples"]))
        self.work = np.empty(int(lib.FTK_MPPI_WORK_PER_STEP) * n)
        self.samples = np.empty((int(options["samples"]), n, 2))

    def _refuse(self, status: int, what: str):
        raise OptionError("rollouts", f"the C kernel refuses {what}: {c_core.status_text(status)}")

    def _ptr(self, a):
        return self.ffi.cast("ftk_real *", self.ffi.from_buffer(a))

    def clip(self, plan, v_prev: float, dt: float):
        """``plan`` (N, 2) within the limits (a new array)."""
        out = np.array(plan, float, order="C")
        status = self.lib.ftk_mppi_clip(self.cfg, self.mcfg, v_prev, dt, self._ptr(out))
        if status < 0:
            raise ValueError(f"ftk_mppi_clip: {c_core.status_text(status)}")
        return out

    def iterate(self, x0, plan, noise, ref, v_prev: float, dt: float):
        """(new plan (N, 2), costs (S,)) as :meth:`MPPIController._iterate_numpy`; None when C refuses a
        non-finite pose or cost."""
        self.pose[:] = x0
        for row, key in enumerate(("x", "y", "theta", "v", "omega")):
            self.ref[row] = ref[key]
        out = np.array(plan, float, order="C")
        # the noise in double; C replaces it by the samples' clipped controls (kept for inspection)
        self.samples[...] = noise      # reused buffer: one (S, N, 2) allocation per controller, not per iteration
        status = self.lib.ftk_mppi_iterate(self.cfg, self.mcfg, self._ptr(self.pose), v_prev, dt, self._ptr(self.ref),
                                           self._ptr(self.samples), self._ptr(out), self._ptr(self.costs),
                                           self._ptr(self.work))
        if status == self.lib.FTK_ERR_NONFINITE:
            return None
        if status < 0:
            raise ValueError(f"ftk_mppi_iterate: {c_core.status_text(status)}")
        return out, self.costs.copy()
