"""``flatrack tune SCENARIO.toml``: gains for the flatness tracker from its closed-form transient.

:func:`tune` reads what the choice depends on from the scenario (the robot's
geometry and limits, the initial state and the reference at t = 0, the run's
length, the position sensor's noise and rate, the loop's delay) and calls
:func:`flatrack.core.tuning.tune_poles`: the fastest poles of a family whose
predicted transient stays within the limits, the noise target and the delay
margin, best for the objective. The command prints the chosen gains, the
predicted figures next to those of one simulated run with them, and which
constraint binds; with ``--out`` it writes ``tune.json`` and ``tune.png``
(predicted error and effort against the pole ``a``). See docs/tuning.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

__all__ = ["TuneResult", "tune", "loop_delay", "position_noise", "with_gains", "register", "handler",
           "COMPARED", "PEER_GAINS", "PeerTuneResult", "tune_controller", "peer_run", "initial_error_spread",
           "simulate_worst_case", "SIMULATED_DRAWS"]

#: Figures printed side by side: (prediction field, label, unit, simulated figure's key or a function).
COMPARED = (
    ("rms_error_m", "RMS error", "m"),
    ("iae_m_s", "IAE", "m s"),
    ("settling_time_s", "settling time", "s"),
    ("control_effort_m2_s3", "control effort", "m^2/s^3"),
    ("peak_error_accel_m_s2", "peak |a - p_d''|", "m/s^2"),
    ("peak_tangential_accel_m_s2", "peak |a_t|", "m/s^2"),
    ("peak_speed_m_s", "peak speed", "m/s"),
    ("peak_turn_rate_rad_s", "peak |omega|", "rad/s"),
    ("peak_wheel_speed_rad_s", "peak wheel speed", "rad/s"),
)


@dataclass
class TuneResult:
    """What :func:`tune` chose for a scenario.

    Attributes
    ----------
    scenario : Scenario
        The scenario with the chosen gains.
    gains : Gains
        The chosen gains (kp 1/s^2, kd 1/s, ki 1/s^3).
    a : float
        The slowest pole's magnitude, 1/s.
    objective, family : str
    ratio : float
        Spacing of distinct poles (families ``pair`` and ``pid``).
    binding : str
        The constraint at whose edge the choice sits (``a_max``, ``v_max``, ``omega_max``,
        ``wheel_speed_max``, ``forward``, ``delay``, ``noise``, ``settling``), or ``objective``
        (an interior optimum) or ``search range``.
    predicted : dict
        :class:`flatrack.core.tuning.Prediction` as plain values.
    bounds : dict
        Each constraint's bound (the limits less the headroom; m/s, rad/s, m/s^2, s, m; ``delay``: 1, on
        2 x loop delay / delay margin).
    delay_s : float
        The loop delay the margin must tolerate, s.
    noise : tuple or None
        (std m, rate Hz) of the position fixes.
    scan : list of dict
        The scanned poles: ``a``, the objective figures and the failed constraints.
    simulated : dict or None
        The metrics of one run with the chosen gains (``simulate=True``), plus the peaks of its commands.
    spread : InitialErrorSpread or None
        The stated distribution of the initial error the constraints were checked over.
    worst : dict or None
        With ``spread``: ``figures`` (the predicted worst of each figure over it), ``states`` (the initial
        state of each), ``extreme_count``, ``draw_count`` (:class:`flatrack.core.tuning.WorstCase`).
    simulated_worst : dict or None
        With ``spread`` and ``simulate``: per figure, the simulated value at the predicted worst state
        (``at_worst``), and over the first simulated draws the largest predicted and simulated
        (``draws_predicted``, ``draws_simulated``); ``limit_active``: a limit bound in one of these runs.
    """

    scenario: object
    gains: object
    a: float
    objective: str
    family: str
    ratio: float
    binding: str
    predicted: dict
    bounds: dict
    delay_s: float
    noise: tuple | None
    scan: list = field(repr=False)
    simulated: dict | None = None
    spread: object = None
    worst: dict | None = None
    simulated_worst: dict | None = None

    def as_dict(self) -> dict:
        """Plain JSON values (what ``tune.json`` holds)."""
        from dataclasses import asdict  # noqa: PLC0415

        return {"scenario": self.scenario.name, "objective": self.objective, "family": self.family,
                "ratio": self.ratio, "a_per_s": self.a,
                "gains": {"kp": self.gains.kp, "kd": self.gains.kd, "ki": self.gains.ki},
                "binding": self.binding, "bounds": self.bounds, "delay_s": self.delay_s,
                "position_noise": None if self.noise is None else {"std_m": self.noise[0], "rate_hz": self.noise[1]},
                "predicted": self.predicted, "simulated": self.simulated,
                "initial_error": None if self.spread is None else asdict(self.spread),
                "worst_case": self.worst, "simulated_worst_case": self.simulated_worst, "scan": self.scan}


def position_noise(scenario) -> tuple[float, float] | None:
    """(std in m, rate in Hz) of the scenario's position fixes, or None without a noisy position sensor."""
    sens = scenario.sensing
    if sens is None or sens.sensors.ideal or not sens.sensors.lps.enabled:
        return None
    return float(sens.sensors.lps.noise_std), float(sens.sensors.lps.rate_hz)


def loop_delay(scenario) -> float:
    """The delay the loop must tolerate, s: the position sensor's latency plus one outer-loop period
    (sensor scenarios), one control period (sampled), 0 (continuous)."""
    sens = scenario.sensing
    if sens is not None:
        lps = sens.sensors.lps
        latency = 0.0 if sens.sensors.ideal or not lps.enabled else float(lps.latency_s)
        rate = sens.loops.outer_rate_hz or (lps.rate_hz if lps.enabled else None) or scenario.simulation.rate_hz
        return latency + 1.0 / float(rate)
    if scenario.simulation.mode == "sampled":
        return 1.0 / scenario.simulation.rate_hz
    return 0.0


def with_gains(scenario, gains):
    """``scenario`` with the controller's gains replaced (validated again)."""
    return scenario.replace(controller=replace(scenario.controller, gains=gains))


#: Draws of the initial error simulated besides the worst-case states (``simulate=True`` with a spread).
SIMULATED_DRAWS = 4


def initial_error_spread(scenario, initial_error, source: str = "initial_error"):
    """The distribution of the initial error :func:`tune` checks: ``initial_error`` as given, or the scenario's.

    ``None``: the scenario's ``[tune.initial_error]`` (or none); ``False``: none; an
    :class:`~flatrack.core.initial_error.InitialErrorSpread`; or a dict of that table's keys, read by the
    scenario parser's own rules (a problem is one :class:`~flatrack.errors.ScenarioError` naming ``source``
    and the key).
    """
    from flatrack.core.initial_error import InitialErrorSpread  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    if initial_error is None:
        settings = getattr(scenario, "tune", None)
        return None if settings is None else settings.initial_error
    if initial_error is False or isinstance(initial_error, InitialErrorSpread):
        return initial_error or None
    if isinstance(initial_error, dict):
        from flatrack.io.tables import Section  # noqa: PLC0415
        from flatrack.io.tune_section import parse_initial_error  # noqa: PLC0415

        return parse_initial_error(Section(source, "tune.initial_error", initial_error))
    raise FlatrackError("initial_error: give an InitialErrorSpread, a dict of [tune.initial_error] keys, "
                        f"False or None, got {type(initial_error).__name__}")


def tune(scenario, *, objective: str = "rms", family: str = "double", ratio: float = 2.0,
         a_range: tuple[float, float] = (0.05, 50.0), points: int = 97, noise_target: float | None = None,
         settle_by: float | None = None, headroom: float = 0.01, simulate: bool = False,
         initial_error=None) -> TuneResult:
    """Gains for the scenario's flatness tracker from the closed-form transient.

    Parameters
    ----------
    scenario : Scenario
        Its robot (geometry, limits, direction), initial state, reference, duration, settling band,
        position sensor (noise, rate, latency) and loop rate are what the choice depends on.
    objective : {"rms", "iae", "settling", "energy"}
        Minimised over the feasible poles (``energy``: the control effort, subject to settling by
        ``settle_by``, default half the run).
    family : {"double", "pair", "triple", "pid"}
        :func:`flatrack.core.tuning.family_gains`; ``ratio`` (> 1) spaces distinct poles.
    a_range : (float, float)
        Range of the slowest pole scanned, 1/s; ``points`` log-spaced values.
    noise_target : float, optional
        Largest steady-state error std per axis from the position noise, m (needs a noisy position sensor).
    settle_by : float, optional
        Latest settling time, s.
    headroom : float
        Fraction of each limit kept in reserve.
    simulate : bool
        Also run the scenario once with the chosen gains (``TuneResult.simulated``); with a distribution
        of the initial error, also from each predicted worst-case state and :data:`SIMULATED_DRAWS` draws
        (``TuneResult.simulated_worst``).
    initial_error : InitialErrorSpread, dict, False or None
        A stated distribution of the initial error about the scenario's initial state
        (:func:`initial_error_spread`; default: the scenario's ``[tune.initial_error]``): every
        constraint must then hold for the worst case over it (:func:`flatrack.core.tuning.worst_case`),
        the objective is the scenario's own initial state's.

    Returns
    -------
    TuneResult

    Raises
    ------
    FlatrackError
        A scenario the closed form does not describe (a synthesized model, an observer or MPC outer
        loop), a bad option, or no pole meeting the constraints (one line naming them).
    """
    from flatrack.core import tuning  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    _check_closed_form_applies(scenario)
    spread = initial_error_spread(scenario, initial_error)
    noise = _noise_for_target(scenario, noise_target)
    ini = scenario.initial
    delay = loop_delay(scenario)
    try:
        choice = tuning.tune_poles(
            scenario.trajectory, scenario.controller, (ini.x, ini.y, ini.theta, ini.u), scenario.simulation.duration,
            objective=objective, family=family, ratio=ratio, a_range=a_range, points=points,
            settling_band=scenario.metrics.settling_band, noise=noise, noise_target=noise_target,
            delay_s=delay, settle_by=settle_by, headroom=headroom, step=_grid_step(scenario), spread=spread)
    except ValueError as exc:
        raise FlatrackError(f"{scenario.name}: tune: {exc}") from None
    result = TuneResult(scenario=with_gains(scenario, choice.gains), gains=choice.gains, a=choice.a,
                        objective=objective, family=family, ratio=ratio, binding=choice.binding,
                        predicted=choice.prediction.as_dict(), bounds=choice.bounds, delay_s=delay, noise=noise,
                        scan=_scan_rows(choice.scan), spread=spread)
    if simulate:
        result.simulated = simulated_figures(result.scenario)
    if choice.worst is not None:
        _attach_worst_case(result, choice.worst, simulate)
    return result


def _check_closed_form_applies(scenario) -> None:
    """Refuse a scenario whose error dynamics the closed-form transient does not describe.

    Raises
    ------
    FlatrackError
        A synthesized model (its own error polynomial) or an observer/MPC outer loop.
    """
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    if scenario.model is not None:
        raise FlatrackError(f"{scenario.name}: tune: a synthesized model has its own error polynomial; "
                            "tune the differential-drive tracker only")
    if scenario.outer_loop is not None:
        raise FlatrackError(f"{scenario.name}: tune: controller.{scenario.outer_loop.key} replaces the PD/PID "
                            "outer loop the closed form describes")


def _noise_for_target(scenario, noise_target: float | None):
    """The scenario's :func:`position_noise`, after checking ``noise_target`` (m) can be met against it.

    Raises
    ------
    FlatrackError
        A target that is not a finite length > 0, or a target without a noisy position sensor.
    """
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    noise = position_noise(scenario)
    if noise_target is not None:
        if not (math.isfinite(noise_target) and noise_target > 0):
            raise FlatrackError(f"noise target must be a finite length > 0 (m), got {noise_target!r}")
        if noise is None:
            raise FlatrackError(f"{scenario.name}: a noise target needs a noisy position sensor ([sensors.lps])")
    return noise


def _scan_rows(scan) -> list[dict]:
    """One row per scanned pole (``a_per_s`` 1/s, predicted figures in m, m*s, s, m^2/s^3, failed constraints)."""
    return [{"a_per_s": c.a, "rms_error_m": c.prediction.rms_error_m, "iae_m_s": c.prediction.iae_m_s,
             "settling_time_s": c.prediction.settling_time_s,
             "control_effort_m2_s3": c.prediction.control_effort_m2_s3, "failed": list(c.failed)}
            for c in scan]


def _attach_worst_case(result: TuneResult, worst, simulate: bool) -> None:
    """``result.worst`` from the chosen pole's :class:`~flatrack.core.tuning.WorstCase`, and its simulated runs."""
    result.worst = {"figures": worst.figures, "states": {k: list(v) for k, v in worst.states.items()},
                    "extreme_count": worst.extreme_count, "draw_count": worst.draw_count}
    if simulate:
        result.simulated_worst = simulate_worst_case(result, worst)


def _from_state(scenario, state):
    """``scenario`` started from ``state`` ``(x, y, theta, u)`` (m, m, rad, m/s)."""
    return scenario.replace(initial=replace(scenario.initial, **dict(zip(("x", "y", "theta", "u"), map(float, state)))))


def simulate_worst_case(result: TuneResult, worst, draws: int = SIMULATED_DRAWS) -> dict:
    """Runs from the predicted worst states and from the first ``draws`` draws of the spread, beside the predictions.

    Returns per figure of :data:`flatrack.core.tuning.WORST_FIGURES` that a run reports: ``at_worst``
    (the simulated figure of the run from the state the prediction puts its worst at), and over the
    draws the largest predicted and simulated figure (``draws_predicted``, ``draws_simulated``; the
    least for ``min_speed_m_s``, the latest for ``settling_time_s``); ``limit_active``: whether a
    limit bound in any of these runs (where one does, the closed form no longer describes the run).
    """
    import numpy as np  # noqa: PLC0415

    from flatrack.core import tuning  # noqa: PLC0415

    sc = result.scenario
    runs = {state: simulated_figures(_from_state(sc, state)) for state in dict.fromkeys(worst.states.values())}
    ini = sc.initial
    _, all_draws = tuning.spread_states(result.spread, (ini.x, ini.y, ini.theta, ini.u), sc.controller)
    chosen = all_draws[1:1 + draws]
    sim = [simulated_figures(_from_state(sc, d)) for d in chosen]
    pred = None if not len(chosen) else tuning.worst_case(
        result.gains, sc.trajectory, sc.controller, np.zeros((0, 4)), chosen, sc.simulation.duration,
        settling_band=sc.metrics.settling_band, step=_grid_step(sc))
    out = {"limit_active": any(r["any_limit_active"] for r in list(runs.values()) + sim), "draws": len(chosen),
           "figures": {}}
    for name in tuning.WORST_FIGURES:
        if name == "speed_bound_m_s":        # a bound, not a figure of a run
            continue
        pick = min if name == "min_speed_m_s" else max
        values = [r.get(name) for r in sim]
        out["figures"][name] = {
            "at_worst": runs[worst.states[name]].get(name),
            "draws_predicted": None if pred is None else pred.figures[name],
            "draws_simulated": None if not values or any(v is None for v in values) else pick(values)}
    return out


def _grid_step(scenario) -> float:
    """The largest grid step of the predictions, s: the run's output step (continuous) or control period."""
    sim = scenario.simulation
    return 1.0 / (sim.output_rate_hz if sim.mode == "continuous" else sim.rate_hz)


def simulated_figures(scenario) -> dict:
    """One run's metrics and the peaks of its commands (the figures :data:`COMPARED` names)."""
    import numpy as np  # noqa: PLC0415

    from flatrack.api import simulate  # noqa: PLC0415

    res = simulate(scenario, backend="auto")
    c, ref = res.commands, res.reference
    out = dict(res.metrics)
    out.update(peak_error_accel_m_s2=float(np.max(np.hypot(c["a_x"] - ref[:, 2, 0], c["a_y"] - ref[:, 2, 1]))),
               peak_accel_m_s2=float(np.max(np.hypot(c["a_x"], c["a_y"]))),
               peak_tangential_accel_m_s2=float(np.max(np.abs(c["a_t"]))),
               peak_speed_m_s=float(np.max(np.abs(c["v"]))),
               peak_turn_rate_rad_s=float(np.max(np.abs(c["omega"]))),
               peak_wheel_speed_rad_s=float(max(np.max(np.abs(c["wheel_left"])), np.max(np.abs(c["wheel_right"])))),
               min_speed_m_s=float(np.min(c["v"])),
               any_limit_active=bool(np.any(c["saturated"])))
    return out


# ---------------------------------------------------------------------------------- the other controllers

#: The options :func:`tune_controller` scales, per built-in controller (control/registry.py): each one's
#: gains among its published defaults; a tuple option (the LQR's tolerances) is scaled as a whole. The
#: exact feedforward has no gain; NMPC and MPPI (a solver's cost weights, 0.6-4 ms a step) are left out.
PEER_GAINS = {
    "kanayama": ("k_x", "k_y", "k_th"),
    "ramsete": ("b", "zeta"),
    "ltv_lqr": ("q_tolerances", "r_tolerances"),
    "pure_pursuit": ("min_lookahead", "max_lookahead", "k_along"),
}

#: Rate of the discrete loop a continuous scenario is run at for a peer controller, Hz (peers are sampled laws).
PEER_RATE_HZ = 100.0


@dataclass
class PeerTuneResult:
    """What :func:`tune_controller` found for one controller on one scenario.

    Attributes
    ----------
    controller : str
        The built-in controller's name.
    objective : str
    options : dict
        The tuned options (the defaults scaled by ``scales``).
    scales : dict
        The factor applied to each default, by option name.
    value, default_value : float
        The penalised objective of the tuned and the default options (m, m s, s or m^2/s^3).
    tuned, default : dict
        Figures of the two runs: ``rms_error_m``, ``iae_m_s``, ``settling_time_s``, ``effort_m2_s3``,
        ``time_saturated_s``.
    runs : int
        Simulated runs the search took.
    """

    controller: str
    objective: str
    options: dict
    scales: dict
    value: float
    default_value: float
    tuned: dict
    default: dict
    runs: int

    def as_dict(self) -> dict:
        """Plain JSON values."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _peer_scenario(scenario):
    """The scenario prepared for a sampled peer: a continuous one runs at :data:`PEER_RATE_HZ`; its loop period (s)."""
    if scenario.sensing is not None:
        from flatrack.simulation.sensing.loop import loop_rates  # noqa: PLC0415

        return scenario, 1.0 / loop_rates(scenario)[0]
    sim = scenario.simulation
    if sim.mode == "continuous":
        scenario = scenario.replace(simulation=replace(sim, mode="sampled", rate_hz=PEER_RATE_HZ))
    return scenario, 1.0 / scenario.simulation.rate_hz


def peer_run(scenario, name: str, options: dict, seed: int = 0) -> dict:
    """One run of built-in controller ``name`` with ``options`` on ``scenario`` (sampled; seeded): its figures.

    The limits are the scenario's, applied by the same pipeline as for every controller. ``effort_m2_s3``
    is ``integral (a_t^2 + (v omega)^2) dt`` of the robot's own motion, which for the flatness tracker is
    its ``control_effort_m2_s3`` where no limit binds.
    """
    import numpy as np  # noqa: PLC0415

    from flatrack.control.registry import build  # noqa: PLC0415

    scenario, dt = _peer_scenario(scenario)
    controller = build(name, scenario.controller, scenario.trajectory, dt=dt, seed=seed, options=options)
    if scenario.sensing is not None:
        from flatrack.simulation.sensing.loop import simulate_batch  # noqa: PLC0415

        b = simulate_batch(scenario, [seed], controller=controller)
        t, v, omega, m = b.t, b.commands["v"][:, 0], b.commands["omega"][:, 0], b.metrics[0]
    else:
        from flatrack.simulation.sampled import simulate_sampled  # noqa: PLC0415

        r = simulate_sampled(scenario, controller=controller)
        t, v, omega, m = r.t, r.commands["v"], r.commands["omega"], r.metrics
    dt_s = np.diff(t)
    with np.errstate(all="ignore"):       # a diverging run's effort is inf, and never chosen
        effort = float(np.sum(((np.diff(v) / dt_s) ** 2 + (v[:-1] * omega[:-1]) ** 2) * dt_s))
    return {"rms_error_m": m["rms_error_m"], "iae_m_s": m["iae_m_s"], "settling_time_s": m["settling_time_s"],
            "effort_m2_s3": effort, "time_saturated_s": m["time_saturated_s"], "duration_s": m["duration_s"]}


def _peer_value(fig: dict, objective: str, saturation_weight: float) -> float:
    """The objective of a run, times ``1 + weight * (share of the run at a limit)`` (a soft constraint)."""
    import numpy as np  # noqa: PLC0415

    raw = {"rms": fig["rms_error_m"], "iae": fig["iae_m_s"],
           "settling": 2.0 * fig["duration_s"] if fig["settling_time_s"] is None else fig["settling_time_s"],
           "energy": fig["effort_m2_s3"]}[objective]
    raw = float(raw) if np.isfinite(raw) else 1e300
    return raw * (1.0 + saturation_weight * fig["time_saturated_s"] / fig["duration_s"])


def _peer_search_space(name: str, objective: str, span: float, seed: int, maxiter: int, popsize: int):
    """Controller ``name``'s default options and the keys scaled, once the search's arguments are checked."""
    from flatrack.control.registry import defaults  # noqa: PLC0415
    from flatrack.core.tuning import OBJECTIVES  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    if name not in PEER_GAINS:
        raise FlatrackError(f"tune: controller must be flatness or one of {', '.join(PEER_GAINS)}, got {name!r}")
    if objective not in OBJECTIVES:
        raise FlatrackError(f"tune: objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if not (math.isfinite(span) and span > 1.0):
        raise FlatrackError(f"tune: span must be finite and > 1, got {span!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 32:
        raise FlatrackError(f"tune: seed must be a whole number in [0, 2^32), got {seed!r}")
    if not (int(maxiter) >= 1 and int(popsize) >= 2):
        raise FlatrackError(f"tune: maxiter must be >= 1 and popsize >= 2, got {maxiter!r}, {popsize!r}")
    return defaults(name), PEER_GAINS[name]


def _scaled_options(base: dict, keys, log_factors) -> dict:
    """The options ``keys`` of ``base``, each (or each element of a tuple) times ``10 ** log_factor``."""
    out = {}
    for key, lg in zip(keys, log_factors):
        value, factor = base[key], 10.0 ** float(lg)
        out[key] = tuple(float(v) * factor for v in value) if isinstance(value, tuple) else float(value) * factor
    return out


def _search_log_factors(cost, n: int, span: float, seed: int, maxiter: int, popsize: int):
    """The ``n`` log10 factors in ``[-log10 span, log10 span]`` minimising ``cost`` (differential evolution from 0)."""
    import numpy as np  # noqa: PLC0415
    from scipy.optimize import differential_evolution  # noqa: PLC0415

    half = math.log10(span)
    return differential_evolution(cost, [(-half, half)] * n, seed=seed, maxiter=int(maxiter), popsize=int(popsize),
                                  polish=False, tol=1e-3, x0=np.zeros(n), init="latinhypercube").x


def tune_controller(scenario, name: str, *, objective: str = "rms", span: float = 10.0, seed: int = 0,
                    maxiter: int = 8, popsize: int = 5, saturation_weight: float = 100.0) -> PeerTuneResult:
    """The gains of built-in controller ``name`` (:data:`PEER_GAINS`) tuned on simulated runs of ``scenario``.

    Each gain is its published default times a factor in ``[1/span, span]``, searched on a log scale by
    SciPy's ``differential_evolution`` (seeded, so the same call gives the same gains; the defaults are
    in its first population, so the result is never worse than them). Why this optimiser: the
    objective is a simulated run's figure, without gradients and piecewise (a limit starting to bind, a
    settling time jumping from one error crossing to the next), over two or three gains whose good
    region can be narrow and far from the defaults; a global, derivative-free, bounded search with a
    small population costs tens of runs and does not stall on the plateaus where a local method
    (Nelder-Mead, Powell) or a one-dimensional bounded minimiser would. Every run uses the scenario's
    limits through the same pipeline as every controller, the same seed, and the flatness tuner's rule
    that a good choice does not ride the limits: the objective is multiplied by ``1 + saturation_weight
    x (share of the run with a limit active)``.

    Parameters
    ----------
    scenario : Scenario
        A continuous scenario runs sampled at :data:`PEER_RATE_HZ`.
    name : str
        A key of :data:`PEER_GAINS`.
    objective : {"rms", "iae", "settling", "energy"}
        As for :func:`tune` (``energy``: the effort of :func:`peer_run`; not settling is twice the run).
    span : float
        Largest factor (> 1) on each default.
    seed : int
        Seed of the search and of the runs (sensor noise, MPPI).
    maxiter, popsize : int
        ``differential_evolution``'s generations and population per gain.
    saturation_weight : float
        Weight (>= 0) of the share of the run at a limit.

    Raises
    ------
    FlatrackError
        An unknown controller or objective, or a bad option (one line).
    """
    base, keys = _peer_search_space(name, objective, span, seed, maxiter, popsize)
    runs = 0

    def cost(x) -> float:
        nonlocal runs
        runs += 1
        try:
            return _peer_value(peer_run(scenario, name, _scaled_options(base, keys, x), seed), objective,
                               saturation_weight)
        except (ArithmeticError, ValueError, RuntimeError):
            return 1e300          # a gain set the controller refuses, or a run that fails: never chosen

    x = _search_log_factors(cost, len(keys), span, seed, maxiter, popsize)
    options = _scaled_options(base, keys, x)
    default_fig = peer_run(scenario, name, _scaled_options(base, keys, [0.0] * len(keys)), seed)
    tuned_fig = peer_run(scenario, name, options, seed)
    return PeerTuneResult(controller=name, objective=objective, options=options,
                          scales={k: 10.0 ** float(v) for k, v in zip(keys, x)},
                          value=_peer_value(tuned_fig, objective, saturation_weight),
                          default_value=_peer_value(default_fig, objective, saturation_weight),
                          tuned=tuned_fig, default=default_fig, runs=runs + 2)


# ---------------------------------------------------------------------------------------- the command


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``tune`` subcommand."""
    # No choices= from flatrack.core.tuning here: it imports NumPy, which --help and usage errors do not
    # need; tune_poles checks the names (one line, exit 2).
    parser = subparsers.add_parser(
        "tune", help="gains for the flatness tracker from its closed-form transient",
        description="The fastest poles whose predicted peak acceleration, speeds and wheel speeds for the "
                    "scenario's initial error stay within its limits (and noise target, and loop delay), best "
                    "for the objective; prints the predicted figures next to one simulated run's.")
    parser.add_argument("scenario", help="scenario file (.toml)")
    parser.add_argument("--controller", default="flatness", metavar="NAME",
                        help="flatness (closed form, default), or kanayama, ramsete, ltv_lqr, pure_pursuit: their "
                             "gains by differential evolution on simulated runs under the same limits and seed")
    parser.add_argument("--seed", type=int, default=0, help="seed of a peer's search and runs (default: 0)")
    parser.add_argument("--maxiter", type=int, default=8,
                        help="generations of a peer's search (default: %(default)s)")
    parser.add_argument("--objective", default="rms", help="rms, iae, settling or energy: what to minimise "
                        "(energy: the control effort, subject to settling by --settle-by) (default: %(default)s)")
    parser.add_argument("--family", default="double",
                        help="double (s+a)^2, pair (s+a)(s+ra), triple (s+a)^3 PID, pid (s+a)(s+ra)(s+r^2a) "
                             "(default: %(default)s)")
    parser.add_argument("--ratio", type=float, default=2.0, help="r of the pair and pid families (default: 2)")
    parser.add_argument("--a-range", type=float, nargs=2, default=(0.05, 50.0), metavar=("LO", "HI"),
                        help="range of the pole a scanned, 1/s (default: 0.05 50)")
    parser.add_argument("--points", type=int, default=97, help="log-spaced poles scanned (default: %(default)s)")
    parser.add_argument("--noise-target", type=float, default=None, metavar="M",
                        help="largest steady-state error std per axis from the position noise, m")
    parser.add_argument("--settle-by", type=float, default=None, metavar="S", help="latest settling time, s")
    parser.add_argument("--headroom", type=float, default=0.01,
                        help="fraction of each limit kept in reserve (default: %(default)s)")
    parser.add_argument("--initial-error", metavar="TABLE", default=None,
                        help="the initial-error distribution as the keys of a [tune.initial_error] table, e.g. "
                             "'distribution = \"box\", x = 0.1, y = 0.1, theta = 0.3' (replaces the scenario's)")
    parser.add_argument("--no-initial-error", action="store_true",
                        help="ignore the scenario's [tune.initial_error]: the single initial state only")
    parser.add_argument("--out", metavar="DIR", default=None, help="write tune.json and tune.png there")
    parser.add_argument("--no-sim", action="store_true", help="skip the simulated run")
    parser.add_argument("--no-plots", action="store_true", help="skip tune.png")
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    parser.set_defaults(func=handler)
    return parser


def _fmt(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf"
    return f"{value:.4g}"


#: Units of each constraint's bound, for the report.
_BOUND_UNITS = {"a_max": "m/s^2", "v_max": "m/s", "omega_max": "rad/s", "wheel_speed_max": "rad/s", "noise": "m",
                "settling": "s"}


def _binding_text(result: TuneResult) -> str:
    name = result.binding
    if name == "delay":
        return f"delay (the delay margin is twice the loop delay of {result.delay_s:.4g} s)"
    if name == "forward":
        return "forward (faster poles would need the speed below 0, a reversal the forward rule forbids)"
    if name in _BOUND_UNITS and name in result.bounds:
        return f"{name} (bound {_fmt(result.bounds[name])} {_BOUND_UNITS[name]})"
    return name


def report(result: TuneResult) -> str:
    """The chosen gains, the predicted figures beside the simulated ones, and the binding constraint."""
    p, s = result.predicted, result.simulated
    lines = [f"{result.scenario.name}: {result.family} poles, objective {result.objective}",
             f"  chosen a = {result.a:.4g} 1/s: {result.gains.describe()}",
             f"  binding constraint: {_binding_text(result)}"
             + (" at the worst case over the initial error" if result.worst is not None else ""),
             f"  loop delay {result.delay_s:.4g} s, delay margin {p['delay_margin_s']:.4g} s"
             + ("" if p["noise_std_m"] is None else f"; noise std per axis {p['noise_std_m']:.3g} m"),
             "", f"  {'figure':<28} {'predicted':>12} {'simulated':>12}"]
    for key, label, unit in COMPARED:
        lines.append(f"  {label + ' [' + unit + ']':<28} {_fmt(p[key]):>12} "
                     f"{_fmt(s.get(key)) if s else '-':>12}")
    if s and s.get("any_limit_active"):
        lines.append("  note: a limit was active in the simulated run (the closed form holds only where none binds)")
    if result.worst is not None:
        lines += [""] + _worst_lines(result)
    return "\n".join(lines)


#: Labels of the worst-case figures in the report: (name, label, unit).
_WORST_LABELS = (
    ("peak_error_accel_m_s2", "peak |a - p_d''|", "m/s^2"), ("peak_accel_m_s2", "peak |a|", "m/s^2"),
    ("peak_speed_m_s", "peak speed", "m/s"), ("peak_tangential_accel_m_s2", "peak |a_t|", "m/s^2"),
    ("peak_turn_rate_rad_s", "peak |omega|", "rad/s"), ("peak_wheel_speed_rad_s", "peak wheel speed", "rad/s"),
    ("min_speed_m_s", "lowest speed", "m/s"), ("settling_time_s", "settling time", "s"),
)


def _worst_lines(result: TuneResult) -> list[str]:
    """The worst case over the initial-error distribution: predicted, and simulated where it was run."""
    from flatrack.core.tuning import CONVEX_FIGURES  # noqa: PLC0415

    w, sw = result.worst, result.simulated_worst
    lines = [f"  worst case over the {result.spread.describe()}:",
             f"  {w['extreme_count']} extreme states of the covered box (a bound for the figures marked *: convex in "
             f"the initial error) and {w['draw_count']} draws with the nominal state (a check for the others)",
             f"  {'figure':<28} {'predicted':>12} {'simulated':>12}"
             + (f" {'draws: pred':>12} {'draws: sim':>12}" if sw else "")]
    for name, label, unit in _WORST_LABELS:
        star = "*" if name in CONVEX_FIGURES else " "
        row = f"  {star}{label + ' [' + unit + ']':<27} {_fmt(w['figures'][name]):>12}"
        if sw:
            f = sw["figures"][name]
            row += f" {_fmt(f['at_worst']):>12} {_fmt(f['draws_predicted']):>12} {_fmt(f['draws_simulated']):>12}"
        else:
            row += f" {'-':>12}"
        lines.append(row)
    if sw:
        lines.append(f"  simulated: from the state of each predicted worst, and from {sw['draws']} seeded draws")
        if sw["limit_active"]:
            lines.append("  note: a limit was active in one of these runs (the closed form holds only where none "
                         "binds)")
    return lines


def plot(result: TuneResult, path: Path) -> Path:
    """``tune.png``: predicted RMS error and control effort against the pole a, the feasible range shaded."""
    from flatrack.extras import require  # noqa: PLC0415

    matplotlib = require("matplotlib", feature="a figure", extra="plots")
    matplotlib.use("Agg")
    from flatrack.apps.plotting import plain_text, plt, save_figure  # noqa: PLC0415

    a = [row["a_per_s"] for row in result.scan]
    fig, ax1 = plt.subplots(figsize=(7.0, 4.2))
    ax1.loglog(a, [row["rms_error_m"] for row in result.scan], "-", color="tab:blue", label="RMS error")
    ax1.set_xlabel("pole a [1/s]")
    ax1.set_ylabel("predicted RMS error [m]", color="tab:blue")
    ax2 = ax1.twinx()
    ax2.loglog(a, [row["control_effort_m2_s3"] for row in result.scan], "--", color="tab:red", label="effort")
    ax2.set_ylabel("predicted control effort [m^2/s^3]", color="tab:red")
    for row, lo, hi in zip(result.scan, a, a[1:] + a[-1:]):
        if row["failed"]:
            ax1.axvspan(lo, hi, color="0.85", lw=0)
    ax1.axvline(result.a, color="k", ls=":", lw=1.0)
    ax1.set_title(plain_text(f"{result.scenario.name}: chosen a = {result.a:.3g} 1/s ({result.binding}); grey: a constraint fails"))
    ax1.grid(True, which="both", alpha=0.3)
    return save_figure(fig, path)


def handler(args) -> int:
    """Run ``flatrack tune``; returns the exit status."""
    from flatrack.api import load_scenario  # noqa: PLC0415
    from flatrack.apps.cli_common import EXIT_OK, prepare_out  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415
    from flatrack.extras import MissingExtraError  # noqa: PLC0415
    from flatrack.strict_json import write_json  # noqa: PLC0415

    for name, value in (("--ratio", args.ratio), ("--headroom", args.headroom)):
        if not math.isfinite(value):
            raise FlatrackError(f"{name}: must be finite, got {value}")
    if args.settle_by is not None and not (math.isfinite(args.settle_by) and args.settle_by > 0):
        raise FlatrackError(f"--settle-by: must be a time > 0 (s), got {args.settle_by}")
    scenario = load_scenario(args.scenario)
    out = prepare_out(args.out) if args.out else None
    if args.controller != "flatness":
        return _peer_handler(args, scenario, out)
    result = tune(scenario, objective=args.objective, family=args.family, ratio=args.ratio,
                  a_range=tuple(args.a_range), points=args.points, noise_target=args.noise_target,
                  settle_by=args.settle_by,
                  headroom=args.headroom, simulate=not args.no_sim, initial_error=_cli_initial_error(args))
    written = []
    if out is not None:
        write_json(out / "tune.json", result.as_dict())
        written.append("tune.json")
        if not args.no_plots:
            try:
                written.append(plot(result, out / "tune.png").name)
            except MissingExtraError as exc:
                print(f"flatrack tune: warning: no plot: {exc} (--no-plots skips it)", file=sys.stderr)
    if not args.quiet:
        print(report(result))
        if written:
            print(f"wrote {', '.join(written)} to {out}")
    return EXIT_OK


def _cli_initial_error(args):
    """``--initial-error`` (TOML inline-table syntax, never evaluated) as an InitialErrorSpread, False, or None
    (the scenario's)."""
    import tomllib  # noqa: PLC0415

    from flatrack.core.limits import MAX_TUNE_OPTION_CHARS  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    if args.no_initial_error and args.initial_error is not None:
        raise FlatrackError("--initial-error and --no-initial-error exclude each other")
    if args.no_initial_error:
        return False
    if args.initial_error is None:
        return None
    if len(args.initial_error) > MAX_TUNE_OPTION_CHARS:
        raise FlatrackError(f"--initial-error: longer than {MAX_TUNE_OPTION_CHARS} characters")
    try:
        table = tomllib.loads(f"t = {{ {args.initial_error} }}")["t"]
    except tomllib.TOMLDecodeError as exc:
        raise FlatrackError(f"--initial-error: not the keys of a TOML table ({exc})") from None
    return initial_error_spread(None, table, source="--initial-error")


def peer_report(result: PeerTuneResult, scenario) -> str:
    """The tuned options of a peer controller and its figures at its defaults and tuned."""
    lines = [f"{scenario.name}: {result.controller}, objective {result.objective} ({result.runs} simulated runs)"]
    for key, value in result.options.items():
        shown = ", ".join(f"{v:.4g}" for v in value) if isinstance(value, tuple) else f"{value:.4g}"
        lines.append(f"  {key} = {shown} (x{result.scales[key]:.3g} the default)")
    lines += ["", f"  {'figure':<28} {'default':>12} {'tuned':>12}"]
    for key, label, unit in (("rms_error_m", "RMS error", "m"), ("iae_m_s", "IAE", "m s"),
                             ("settling_time_s", "settling time", "s"), ("effort_m2_s3", "effort", "m^2/s^3"),
                             ("time_saturated_s", "time at a limit", "s")):
        lines.append(f"  {label + ' [' + unit + ']':<28} {_fmt(result.default[key]):>12} {_fmt(result.tuned[key]):>12}")
    return "\n".join(lines)


def _peer_handler(args, scenario, out) -> int:
    from flatrack.apps.cli_common import EXIT_OK  # noqa: PLC0415
    from flatrack.strict_json import write_json  # noqa: PLC0415

    result = tune_controller(scenario, args.controller, objective=args.objective, seed=args.seed,
                             maxiter=args.maxiter)
    if out is not None:
        write_json(out / "tune.json", {"scenario": scenario.name, **result.as_dict()})
    if not args.quiet:
        print(peer_report(result, scenario))
        if out is not None:
            print(f"wrote tune.json to {out}")
    return EXIT_OK
