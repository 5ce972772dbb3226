"""The "robust outer loops" section of ``flatrack paper``.

The sensor section's model-mismatch study (wheel radius and track width
+-5 %, the same seeds and sensors) repeated with the PID loop and with the
disturbance observer, the online calibration on the circle, and the flat MPC
against the PD law with its clamps on the rounded rectangle at speed. The
loops ride along in the sensor section's batches (:func:`extra_loops`,
:class:`flatrack.control.composite.SideBySide`), so they cost no extra pass
of the sensor loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from importlib.resources import files
from pathlib import Path

import numpy as np

from flatrack.api import load_scenario, simulate
from flatrack.apps.analyze import reference_motion
from flatrack.apps.sensing_report import CASES, MISMATCH_SCALES, MISMATCH_SEEDS, scenario_path
from flatrack.apps.sensing_report import paper_section as sensing_section
from flatrack.control.flatness import FlatnessController
from flatrack.control.observer import ObserverController
from flatrack.core.gains import Gains
from flatrack.simulation.sensing.loop import simulate_batch

__all__ = ["paper_section", "extra_loops", "robust_scenario_path", "OBSERVER_SCENARIOS", "CALIBRATION_CASES",
           "calibration_runs", "observer_analysis", "mpc_lines", "turtlebot_errors", "assemble", "timing_line"]

#: The shipped observer scenario of each sensing case (the observer settings live there).
OBSERVER_SCENARIOS = {"circle_sensors.toml": "circle_observer.toml", "polynomial_sensors.toml": "polynomial_observer.toml"}
LOOPS = ("PD", "PID", "PD + observer")
#: The calibration runs (label, scenario, duration s): on the circle it converges within seconds, so
#: the first 12 s show it (and the error once the start transient is gone); the slow polynomial needs its
#: whole run.
CALIBRATION_CASES = ((CASES[0][0], "circle_calibration.toml", 12.0), (CASES[1][0], "polynomial_calibration.toml", 20.0))


def robust_scenario_path(name: str) -> Path:
    """Path of a shipped robust-outer-loop scenario."""
    return Path(str(files("flatrack") / "scenarios" / "robust" / name))


def _cell(values) -> str:
    return f"{np.median(values):.3g} [{np.quantile(values, 0.05):.2g}, {np.quantile(values, 0.95):.2g}]"


def extra_loops(filename: str, scenario) -> list:
    """The loops compared with PD on a sensing case: PID (triple root at a = kd / 2) and PD + observer."""
    cfg = scenario.controller
    pid = replace(cfg, gains=Gains.triple_root(cfg.gains.kd / 2.0))
    observer = load_scenario(robust_scenario_path(OBSERVER_SCENARIOS[filename])).outer_loop
    return [("PID", FlatnessController(pid, scenario.trajectory)),
            ("PD + observer", ObserverController(cfg, scenario.trajectory, observer))]


def _point(study: dict, kind: str, scale: float):
    return study[(kind, scale)] if (kind, scale) in study else study[("wheel_radius_scale", 1.0)]


def _mismatch_tables(results: dict, analysis: dict) -> list[str]:
    md = []
    for label, by_loop in results.items():
        obs = analysis[label].loop.observer
        md += [f"#### {label}: observer omega_o = {obs.bandwidth:g} rad/s, order {obs.order}", "",
               "| true / nominal | " + " | ".join(f"{loop}: wheel radius" for loop in LOOPS) + " | "
               + " | ".join(f"{loop}: track width" for loop in LOOPS) + " |",
               "|---|" + "---|" * (2 * len(LOOPS))]
        for s in MISMATCH_SCALES:
            cells = [f"{s:g}"] + [_cell(_point(by_loop[loop], kind, s)) for kind in
                                  ("wheel_radius_scale", "track_width_scale") for loop in LOOPS]
            md.append("| " + " | ".join(cells) + " |")
        md.append("")
    return md


def _mismatch_figure(results: dict, path: Path) -> Path:
    """Steady-state error against the wheel-radius mismatch, one panel per case, one line per loop."""
    from flatrack.apps.plotting import panel_row, plain_text, save_figure  # noqa: PLC0415

    fig, axes = panel_row((11, 3.6), len(results), log_y=True)
    for ax, (label, by_loop) in zip(axes, results.items()):
        for loop, marker in zip(LOOPS, ("o", "s", "^")):
            vals = [_point(by_loop[loop], "wheel_radius_scale", s) for s in MISMATCH_SCALES]
            ax.plot([100 * (s - 1) for s in MISMATCH_SCALES], [np.median(v) for v in vals], marker=marker, label=plain_text(loop))
        ax.set_xlabel("true / nominal wheel radius - 1 [%]")
        ax.set_ylabel("steady-state mean |e| [m]")
        ax.set_yscale("log")
        ax.set_title(plain_text(label), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def _acceptance(results: dict, predictions: dict, turtlebot: tuple) -> list[str]:
    (c_label, _), (p_label, _) = CASES
    circle, poly = results[c_label], results[p_label]
    c_pd, c_obs = (np.median(circle[k][("wheel_radius_scale", 1.05)]) for k in ("PD", "PD + observer"))
    p_pd, p_obs = (np.median(poly[k][("wheel_radius_scale", 1.0)]) for k in ("PD", "PD + observer"))
    q_pd, q_obs = (np.median(poly[k][("wheel_radius_scale", 1.05)]) for k in ("PD", "PD + observer"))
    verdict = {True: "met", False: "**not met**"}
    md = ["| acceptance figure | today (PD) | with the observer | target | |", "|---|---|---|---|---|",
          f"| circle at 5 m/s, paper sensors, +5 % wheel radius | {c_pd:.3g} m | {c_obs:.3g} m "
          f"(settled prediction {predictions[c_label].mismatch_error_m:.2g} m) | <= 0.05 m | "
          f"{verdict[c_obs <= 0.05]} |",
          f"| cubic polynomial, true radius | {p_pd:.3g} m | {p_obs:.3g} m ({100 * (p_obs / p_pd - 1):+.0f} %) | "
          f"<= +20 % | {verdict[p_obs <= 1.2 * p_pd]} |",
          f"| cubic polynomial, +5 % wheel radius | {q_pd:.3g} m | {q_obs:.3g} m | better than today | "
          f"{verdict[q_obs < q_pd]} |",
          _turtlebot_row(verdict, *turtlebot), ""]
    for label, a in predictions.items():
        obs = a.loop.observer
        md.append(f"- {label}, observer omega_o = {obs.bandwidth:g} rad/s, order {obs.order}: Criterion 1 "
                  f"{'holds' if a.hurwitz else 'fails'}, Criterion 2 {'holds' if a.criterion2 else '**fails**'} "
                  f"(peak |W_f| = {a.disturbance_peak:.3g} s^2 at {a.disturbance_peak_frequency:.2g} rad/s); "
                  f"settled error of a +5 % radius {a.mismatch_error_m:.2g} m; noise H2 norm "
                  f"{a.noise_h2:.3g} 1/sqrt(s).")
    md += ["", "The observer's bandwidth trades disturbance against noise. On the circle the disturbance of a "
           "radius error rotates with the path at 1 rad/s and needs omega_o = 6 rad/s with the ramp model. On "
           "the slow polynomial the 2 cm fixes dominate: an observer fast enough for Criterion 2 (omega_o >= 2 "
           "rad/s) more than doubles the noise error there, and the slow one that meets the noise target amplifies "
           "disturbances near its bandwidth and has not settled within the 20 s run (docs/robust.md). For "
           "that case the calibration below is the better remedy.", ""]
    return md


def turtlebot_errors(say=None) -> tuple[float, float]:
    """Steady-state mean error (m) of the MuJoCo TurtleBot3 told a 0.035 m wheel radius (its MJCF's is
    0.033 m): with the PD law alone, and with the observer."""
    if say:
        say("robust outer loops: TurtleBot3 on MuJoCo, with and without the observer")
    scenario = load_scenario(robust_scenario_path("turtlebot_mujoco_observer.toml"))
    pd = simulate(scenario.replace(outer_loop=None)).metrics["steady_state_mean_error_m"]
    obs = simulate(scenario).metrics["steady_state_mean_error_m"]
    return pd, obs


def _turtlebot_row(verdict, pd: float, obs: float) -> str:
    return (f"| TurtleBot3 on the MuJoCo physics plant, told r = 0.035 m (true 0.033 m), 0.5 m circle at 0.15 m/s "
            f"(`turtlebot_mujoco_observer.toml`, true pose at 100 Hz) | {1000 * pd:.3g} mm | {1000 * obs:.3g} mm "
            f"| <= 3 mm | {verdict[obs <= 0.003]} |")


def calibration_runs(say, out: Path) -> list[dict]:
    """Both sensing cases with a +5 % radius and -3 % track width, the calibration on, 3 seeds each.

    Draws ``out/robust_calibration.png`` (the scale estimates against time); returns per case its
    ``label``, ``duration`` (s) and the seeds' range (``*_min``, ``*_max``) of the final radius and
    track-width scale estimates and of the steady-state mean error (m).
    """
    if say:
        say("robust outer loops: online calibration")
    runs = []
    for label, filename, duration in CALIBRATION_CASES:
        scenario = load_scenario(robust_scenario_path(filename))
        scenario = scenario.replace(simulation=replace(scenario.simulation, duration=duration))
        dist = scenario.sensing.disturbances
        batch = simulate_batch(scenario, [0, 1, 2], backend="auto")   # the C loop (equal to 1e-9 m)
        m = batch.measurements
        ss = [mm["steady_state_mean_error_m"] for mm in batch.metrics]
        r_end, w_end = m["calibration_radius_scale"][-1], m["calibration_track_scale"][-1]
        runs.append({"label": label, "duration": duration, "t": m["calibration_t"],
                     "radius": m["calibration_radius_scale"], "track": m["calibration_track_scale"],
                     "truth": (dist.wheel_radius_scale, dist.track_width_scale),
                     "radius_min": np.min(r_end), "radius_max": np.max(r_end), "track_min": np.min(w_end),
                     "track_max": np.max(w_end), "ss_min": np.min(ss), "ss_max": np.max(ss)})
    _calibration_figure(runs, out / "robust_calibration.png")
    return [{k: v for k, v in run.items() if k not in ("t", "radius", "track", "truth")} for run in runs]


def _calibration_figure(runs: list[dict], path: Path) -> Path:
    from flatrack.apps.plotting import panel_row, plain_text, save_figure  # noqa: PLC0415

    fig, axes = panel_row((11, 3.4), len(runs))
    for ax, run in zip(axes, runs):
        for i in range(run["radius"].shape[1]):
            ax.plot(run["t"], run["radius"][:, i], color="tab:blue", lw=1.0,
                    label="wheel radius scale" if i == 0 else None)
            ax.plot(run["t"], run["track"][:, i], color="tab:red", lw=1.0,
                    label="track width scale" if i == 0 else None)
        for value in run["truth"]:
            ax.axhline(value, color="k", ls=":", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("estimated true / nominal")
        ax.set_title(plain_text(f"{run['label']} ({run['radius'].shape[1]} seeds; dotted: the truth)"), fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def _calibration(runs: list[dict], pd_errors: dict) -> list[str]:
    md = ["### Online calibration", "",
          "Each case with the wheel radius 5 % larger and the track width 3 % smaller than the controller "
          "assumes, PD law, `[calibration]` on (`scenarios/robust/*_calibration.toml`): the chord between "
          "positioning fixes against the chord of dead reckoning gives the radius scale, the heading change "
          "against the odometry's the ratio of the scales (recursive least squares with forgetting, one sample "
          "per second); the loop then converts odometry and commands with the calibrated geometry.", "",
          "| case | run [s] | radius scale at the end | track-width scale at the end | steady-state mean abs(e) "
          "[m] | PD without, +5 % radius [m] |", "|---|---|---|---|---|---|"]
    for r in runs:
        md.append(f"| {r['label']} | {r['duration']:g} | {r['radius_min']:.4f} to {r['radius_max']:.4f} | "
                  f"{r['track_min']:.4f} to {r['track_max']:.4f} | {r['ss_min']:.3g} to {r['ss_max']:.3g} | "
                  f"{pd_errors[r['label']]:.3g} |")
    return md + ["", "![online calibration](figures/robust_calibration.png)", ""]


def mpc_lines(say=None) -> list[str]:
    """The flat MPC against the PD law with its clamps on the rounded rectangle at speed (Markdown lines)."""
    if say:
        say("robust outer loops: flat MPC")
    scenario = load_scenario(robust_scenario_path("rounded_rectangle_mpc.toml"))
    runs = {"PD law with clamps": simulate(scenario.replace(outer_loop=None)), "flat MPC": simulate(scenario)}
    w_max = scenario.controller.limits.wheel_speed_max
    rows = [("max abs(e) [m]", lambda r: f"{r.metrics['max_deviation_m']:.3g}"),
            ("RMS abs(e) [m]", lambda r: f"{r.metrics['rms_error_m']:.3g}"),
            ("steady-state mean abs(e) [m]", lambda r: f"{r.metrics['steady_state_mean_error_m']:.3g}"),
            ("time a limit of the law bound [s]", lambda r: f"{r.metrics['time_saturated_s']:.3g}"),
            ("time the wheel limit bound [s]",
             lambda r: f"{np.sum(r.commands['wheel_limited'][:-1]) / scenario.simulation.rate_hz:.3g}")]
    md = ["### Flat MPC on the rounded rectangle at speed", "",
          f"Paper case 3 (controller A) with wheels limited to {w_max:g} rad/s: its corners ask up to 58.5 "
          "rad/s (`scenarios/robust/rounded_rectangle_mpc.toml`, 50 Hz, OSQP, horizon "
          f"{scenario.outer_loop.horizon} x {scenario.outer_loop.dt:g} s).", "",
          "| | " + " | ".join(runs) + " |", "|---|" + "---|" * len(runs)]
    for name, fmt in rows:
        md.append(f"| {name} | " + " | ".join(fmt(r) for r in runs.values()) + " |")
    diag = runs["flat MPC"].info["controller_diagnostics"]
    md += [f"| solves, fallbacks to PD (failed / late) | - | {diag['solves']}, {diag['fallbacks_failed']} / "
           f"{diag['fallbacks_late']} |",
           f"| median solve [ms] | - | {1000 * diag['solve_median_s']:.3g} |", "",
           "The MPC keeps its plan inside the limits, so the law's wheel clamp rarely acts; the PD law meets the "
           "wheel limit at every corner and its clamp scales speed and turn rate together there. On this "
           "reference, which the wheels cannot follow at its own timing, the clamp's path-preserving slow-down "
           "gives the smaller error: the MPC tracks a time-parametrised reference and its speed constraint is a "
           "conservative linear approximation (docs/robust.md).", ""]
    return md


def observer_analysis(say=None) -> dict:
    """The observer loop of each sensing case analysed (:func:`flatrack.control.analysis.analyse_loop`).

    Returns case label -> :class:`~flatrack.control.analysis.LoopAnalysis` without transfer functions
    (so python-control, about 1 s to import, stays unloaded; it travels between processes as it is).
    """
    from flatrack.control.analysis import OuterLoop, analyse_loop  # noqa: PLC0415

    if say:
        say("robust outer loops: the observer's analysis")
    analyses = {}
    for label, filename in CASES:
        base = load_scenario(scenario_path(filename))
        observer = load_scenario(robust_scenario_path(OBSERVER_SCENARIOS[filename])).outer_loop
        speed, rate = reference_motion(base)
        analyses[label] = analyse_loop(OuterLoop("obs", base.controller.gains, observer), delta=0.05, speed=speed,
                                       path_rate=rate, transfer_functions=False)
    return analyses


def assemble(out: Path, studies: dict, calibration: list[dict], analysis: dict, mpc: list[str],
             turtlebot: tuple[float, float]) -> str:
    """The section's Markdown (without its timing line) from its parts; draws ``out/robust_mismatch.png``.

    ``studies`` is the sensor section's mismatch study with :func:`extra_loops` on board, the other
    arguments the values of :func:`calibration_runs`, :func:`observer_analysis`, :func:`mpc_lines` and
    :func:`turtlebot_errors`.
    """
    results = {label: studies[label] for label, _ in CASES}
    md = ["## Robust outer loops", "",
          "The paper names the method's weak spot: the inner loop contains the model, so a model mismatch "
          "degrades tracking (section 6). Three remedies, each configured in the scenario file "
          "(docs/robust.md): a disturbance observer on the flat outputs (`[controller] observer`), online "
          "calibration of the wheel-radius and track-width scales (`[calibration]`), and a flat MPC outer loop "
          "with the robot's limits as constraints (`[controller] mpc`). `flatrack analyze SCENARIO.toml` gives "
          "each loop's criteria, transfer functions and predicted mismatch error.", "",
          "### The mismatch study with each outer loop", "",
          f"The sensor section's mismatch points and seeds ({MISMATCH_SEEDS} per point); PID: the triple root at "
          "a = 1.2 1/s; the observer with the PD gains and the settings of `scenarios/robust/*_observer.toml`. "
          "Steady-state mean abs(e) in m, median [5 %, 95 %]:", ""]
    md += _mismatch_tables(results, analysis)
    name = _mismatch_figure(results, Path(out) / "robust_mismatch.png").name
    md += [f"![mismatch by outer loop](figures/{name})", "",
           "### Acceptance figures", ""] + _acceptance(results, analysis, turtlebot)
    pd_errors = {label: float(np.median(results[label]["PD"][("wheel_radius_scale", 1.05)])) for label, _ in CASES}
    md += _calibration(calibration, pd_errors) + mpc
    return "\n".join(md + [""])


def timing_line(seconds: float, parallel: bool = False) -> str:
    """The section's last line: its run time (summed over its parts when they ran alongside others)."""
    if parallel:
        return (f"Robust-outer-loop section: {seconds:.1f} s of computing in all (its parts run alongside the "
                "other sections).\n")
    return f"Robust-outer-loop section: {seconds:.1f} s wall.\n"


def paper_section(out_dir: Path, progress: Callable[[str], None] | None = None, studies: dict | None = None) -> str:
    """Run the robust-outer-loop studies, write the figures into ``out_dir``, return the Markdown.

    ``studies`` is the mismatch study the sensor section ran with :func:`extra_loops` on board
    (its ``studies`` argument); without it that study is run here. ``flatrack paper`` runs the
    parts (:func:`calibration_runs`, :func:`observer_analysis`, :func:`mpc_lines`,
    :func:`turtlebot_errors`) alongside its other sections and puts them together with :func:`assemble`.
    """
    say = progress or (lambda message: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if studies is None:
        # Standalone: the sensor section's batches, with the other loops on board (its Markdown unused).
        studies = {}
        sensing_section(out, say, studies=studies, extra_loops=extra_loops)
    md = assemble(out, studies, calibration_runs(say, out), observer_analysis(say), mpc_lines(say),
                  turtlebot_errors(say))
    return md + timing_line(time.perf_counter() - started)
