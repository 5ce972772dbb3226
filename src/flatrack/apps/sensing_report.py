"""The "sensor-based" section of ``flatrack paper``.

The paper's circle (case 6) and cubic polynomial (case 4) cases, controller A,
with the shipped sensor scenarios (``scenarios/sensing/*_sensors.toml``):
tracking-error statistics over 100 seeds against the same loop with ideal
sensors, and a model-mismatch study (wheel radius and track width +-5 %).
Every study is one vectorised batch (:func:`flatrack.simulation.sensing.simulate_batch`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from importlib.resources import files
from pathlib import Path

import numpy as np

from flatrack.api import load_scenario
from flatrack.apps.analyze import reference_motion
from flatrack.control.analysis import todays_formula
from flatrack.control.composite import SideBySide
from flatrack.simulation.sensing.config import EstimatorSpec, SensingConfig, SensorSuite
from flatrack.simulation.sensing.loop import simulate_batch

__all__ = ["paper_section", "CASES", "SEEDS", "MISMATCH_SCALES"]

CASES = (("circle (case 6, controller A)", "circle_sensors.toml"),
         ("cubic polynomial (case 4, controller A)", "polynomial_sensors.toml"))
SEEDS = 100
MISMATCH_SCALES = (0.95, 0.975, 1.0, 1.025, 1.05)
MISMATCH_SEEDS = 10
STATS = (("max_deviation_m", "max abs(e) [m]"), ("steady_state_mean_error_m", "steady-state mean abs(e) [m]"),
         ("peak_error_m", "steady-state peak abs(e) [m]"), ("rms_error_m", "RMS abs(e) [m]"),
         ("heading_rms_error_rad", "heading estimate RMS error [rad]"),
         ("position_estimate_rms_m", "position estimate RMS error [m]"))


def scenario_path(name: str) -> Path:
    """Path of a shipped sensing scenario."""
    return Path(str(files("flatrack") / "scenarios" / "sensing" / name))


def _sensor_text(sc: SensingConfig, inner: float, outer: float) -> str:
    s = sc.sensors
    return (f"local positioning {s.lps.rate_hz:g} Hz with {s.lps.noise_std * 100:g} cm noise per axis and "
            f"{s.lps.latency_s * 1000:g} ms latency; gyroscope {s.gyro.rate_hz:g} Hz, noise "
            f"{s.gyro.noise_std:g} rad/s per sample, initial bias std {s.gyro.bias_std:g} rad/s, bias walk "
            f"{s.gyro.bias_walk:g} rad/s/sqrt(s); accelerometer {s.accel.rate_hz:g} Hz, "
            f"{s.accel.noise_std:g} m/s^2; magnetometer {s.mag.rate_hz:g} Hz, noise {s.mag.noise_std:g} of the "
            f"field; encoders {s.encoders.ticks_per_rev} ticks/rev. Heading: {sc.estimator.heading.upper()} "
            f"(gyro + magnetometer + course from fixes); position: {sc.estimator.position} between fixes, "
            f"gain {sc.estimator.position_gain:g} per fix. Inner loop {inner:g} Hz; outer loop "
            f"{outer:g} Hz, `between = \"{sc.loops.between}\"`; derivative term velocity "
            f"`{sc.estimator.velocity}`.")


def _stats_table(label: str, metrics: list[dict], ideal: dict) -> list[str]:
    lines = [f"| {label} | ideal sensors | mean | median | 95th pct | max |", "|---|---|---|---|---|---|"]
    for key, name in STATS:
        v = np.array([m[key] for m in metrics], float)
        ref = ideal.get(key)
        ref_text = "-" if ref is None or key.startswith(("heading", "position")) else f"{ref:.4g}"
        lines.append(f"| {name} | {ref_text} | {np.mean(v):.4g} | {np.median(v):.4g} | "
                     f"{np.quantile(v, 0.95):.4g} | {np.max(v):.4g} |")
    return lines


def _mismatch_values(study: dict, kind: str, scale: float):
    """Steady-state errors at one mismatch point; the nominal point (scale 1) is shared by both kinds."""
    return study[(kind, scale)] if (kind, scale) in study else study[("wheel_radius_scale", 1.0)]


def _draw_error_bands(panels: list[dict], path: Path) -> Path:
    """One panel per case: the 5-95 % band and median of |e| over the seeds, and the ideal-sensor run."""
    from flatrack.apps.plotting import panel_row, plain_text, save_figure  # noqa: PLC0415 (when drawing)

    fig, axes = panel_row((11, 3.8), len(panels), log_y=True)
    for ax, p in zip(axes, panels):
        ax.fill_between(p["t"], p["q05"], p["q95"], alpha=0.3, label=plain_text(f"5-95 % of {p['seeds']} seeds"))
        ax.plot(p["t"], p["median"], lw=1.2, label="median, with sensors")
        ax.plot(p["t"], p["ideal"], "k--", lw=1.0, label="ideal sensors")
        ax.set_yscale("log")
        ax.set_ylim(1e-4, None)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|e| [m]")
        ax.set_title(plain_text(p["label"]), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def _draw_mismatch(mismatch: dict, labels: list[str], path: Path) -> Path:
    """Steady-state error against the wheel-radius and track-width mismatch, median and 5-95 %."""
    from flatrack.apps.plotting import panel_row, plain_text, save_figure  # noqa: PLC0415 (when drawing)

    fig, axes = panel_row((11, 3.6), len(labels), log_y=True)
    for ax, lab in zip(axes, labels):
        for kind, marker in (("wheel_radius_scale", "o"), ("track_width_scale", "s")):
            xs = [s for s in MISMATCH_SCALES]
            vals = [_mismatch_values(mismatch[lab], kind, s) for s in xs]
            med = [np.median(v) for v in vals]
            ax.errorbar([100 * (s - 1) for s in xs], med,
                        yerr=[[m - np.quantile(v, 0.05) for m, v in zip(med, vals)],
                              [np.quantile(v, 0.95) - m for m, v in zip(med, vals)]],
                        marker=marker, capsize=3, label=plain_text(kind.replace("_scale", "").replace("_", " ")))
        ax.set_xlabel("true / nominal - 1 [%]")
        ax.set_ylabel("steady-state mean |e| [m]")
        ax.set_yscale("log")
        ax.set_title(plain_text(lab), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def paper_section(out_dir: Path, progress: Callable[[str], None] | None = None, backend: str = "auto",
                  draw: Callable | None = None, studies: dict | None = None,
                  extra_loops: Callable | None = None) -> str:
    """Run the sensor-based studies, write the figures into ``out_dir``, return the Markdown.

    Parameters
    ----------
    out_dir : Path
        Directory for the PNG figures (the Markdown links them as ``<out_dir name>/<file>``).
    progress : callable, optional
        ``progress(message)`` is called as each study starts.
    studies : dict, optional
        Receives the mismatch study: case label -> {loop name: {(kind, scale): steady-state errors of
        the seeds}}, the loop "PD" and those of ``extra_loops``.
    extra_loops : callable, optional
        ``extra_loops(filename, scenario)`` -> [(name, batch controller)]: more outer loops run on the
        mismatch robots, side by side in one batch of their own
        (:class:`flatrack.control.composite.SideBySide`; the flatness loop's batch stays on the C loop).
    backend : {"auto", "python", "c"}
        Sensor loop (:func:`flatrack.simulation.sensing.simulate_batch`): ``auto`` runs it in C.
    draw : callable, optional
        ``draw(function, *args)`` draws a figure (e.g. in another process); default: at once.

    Returns
    -------
    str
        The section, starting with a level-2 heading.
    """
    say = progress or (lambda message: None)
    draw = draw or (lambda function, *args: function(*args))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    md = ["## Sensor-based operation", ""]
    panels: list[dict] = []
    mismatch: dict[str, dict] = {}
    scenarios = {}
    for label, filename in CASES:
        say(f"sensor-based: {label}, {SEEDS} seeds and the mismatch study")
        study = _case_study(filename, backend, extra_loops)
        scenarios[label] = study["scenario"]
        mismatch[label] = study["loops"]["PD"]
        if studies is not None:
            studies[label] = study["loops"]
        batch, ideal = study["batch"], study["ideal"]
        if len(panels) == 0:
            sc = study["scenario"].sensing
            md += ["The paper's circle and cubic-polynomial cases (controller A, a = 1.2 1/s) on a robot with "
                   "realistic sensors (scenario files `scenarios/sensing/circle_sensors.toml` and "
                   "`polynomial_sensors.toml`): " + _sensor_text(sc, batch.info["inner_rate_hz"],
                                                                  batch.info["outer_rate_hz"]),
                   "", f"Statistics over {SEEDS} seeds (each seed draws all sensor noise, biases and encoder "
                   "phases); the *ideal sensors* column is the same multi-rate loop fed with the true state. "
                   "Steady state: the last quarter of the run.", ""]
        md += [f"### {label}", ""] + _stats_table("metric", batch.metrics[:SEEDS], ideal.metrics[0]) + [""]
        q05, median, q95 = np.quantile(batch.error_norm[:, :SEEDS], (0.05, 0.5, 0.95), axis=1)
        panels.append({"label": label, "t": batch.t, "q05": q05, "median": median, "q95": q95,
                       "ideal": ideal.error_norm[:, 0], "seeds": SEEDS})

    name = "sensing_error.png"
    draw(_draw_error_bands, panels, out / name)
    link = out.name
    md += [f"![tracking error with sensors]({link}/{name})", ""]
    labels = [label for label, _ in CASES]
    md += _mismatch_lines(mismatch, labels, scenarios)
    name = "sensing_mismatch.png"
    draw(_draw_mismatch, mismatch, labels, out / name)
    md += [f"![model mismatch]({link}/{name})", "",
           f"Sensor-based section: {time.perf_counter() - started:.1f} s wall. Larger studies: "
           "`flatrack sweep` (see docs/sweeps.md), e.g. `scenarios/sensing/sweep_circle_mismatch.toml`.", ""]
    return "\n".join(md)


def _mismatch_points() -> list[tuple[str, float]]:
    """The mismatch study's points: every wheel-radius scale, and the track-width scales but the nominal one."""
    return [("wheel_radius_scale", s) for s in MISMATCH_SCALES] + \
        [("track_width_scale", s) for s in MISMATCH_SCALES if s != 1.0]


def _case_study(filename: str, backend: str, extra_loops: Callable | None) -> dict:
    """One sensing case: the Monte Carlo seeds and the mismatch robots in one batch, the extra loops'
    mismatch robots in a batch of their own, and the ideal-sensor run.

    Returns ``scenario``, ``batch`` (the seeds first, then the mismatch robots), ``ideal`` and
    ``loops``: loop name ("PD" and those of ``extra_loops``) -> {(kind, scale): steady-state errors (m)}.
    """
    scenario = load_scenario(scenario_path(filename))
    sc = scenario.sensing
    points = _mismatch_points()
    radius = np.concatenate([np.ones(SEEDS), np.repeat(
        [s if k == "wheel_radius_scale" else 1.0 for k, s in points], MISMATCH_SEEDS)])
    width = np.concatenate([np.ones(SEEDS), np.repeat(
        [s if k == "track_width_scale" else 1.0 for k, s in points], MISMATCH_SEEDS)])
    mismatch_seeds = list(range(MISMATCH_SEEDS)) * len(points)
    # One batch holds the Monte Carlo seeds and the mismatch points (robots are independent).
    batch = simulate_batch(scenario, list(range(SEEDS)) + mismatch_seeds, config=sc,
                           disturbance_overrides={"wheel_radius_scale": radius, "track_width_scale": width},
                           backend=backend, series=("truth",))
    ss = [np.array([m["steady_state_mean_error_m"] for m in batch.metrics[SEEDS:]])]
    # Other outer loops (the robust section's) on the same mismatch robots, side by side in a batch of their
    # own, one C batch per loop (robots are independent, so the split changes no run).
    extra = extra_loops(filename, scenario) if extra_loops is not None else []
    if extra:
        n_mis = len(mismatch_seeds)
        others = simulate_batch(scenario, mismatch_seeds * len(extra), config=sc,
                                controller=SideBySide([(ctl, n_mis) for _, ctl in extra]),
                                disturbance_overrides={"wheel_radius_scale": np.tile(radius[SEEDS:], len(extra)),
                                                       "track_width_scale": np.tile(width[SEEDS:], len(extra))},
                                backend=backend, series=())
        ss.append(np.array([m["steady_state_mean_error_m"] for m in others.metrics]))
    ss = np.concatenate(ss).reshape(1 + len(extra), len(points), MISMATCH_SEEDS)
    names = ["PD"] + [name for name, _ in extra]
    loops = {name: {p: ss[j, i] for i, p in enumerate(points)} for j, name in enumerate(names)}
    ideal_cfg = replace(sc, sensors=SensorSuite(ideal=True),
                        estimator=EstimatorSpec(heading="truth", position="truth", velocity=sc.estimator.velocity),
                        loops=replace(sc.loops, inner_rate_hz=batch.info["inner_rate_hz"],
                                      outer_rate_hz=batch.info["inner_rate_hz"]))
    ideal = simulate_batch(scenario, [0], config=ideal_cfg, backend=backend, series=("truth",))
    return {"scenario": scenario, "batch": batch, "ideal": ideal, "loops": loops}


def _mismatch_lines(mismatch: dict, labels: list[str], scenarios: dict) -> list[str]:
    """The mismatch table and its reading; the predicted error kd V delta / kp from the circle's gains and speed."""
    md = ["### Model mismatch", "",
          "The plant's true wheel radius or track width differs from the controller's nominal value "
          f"(`[disturbances] wheel_radius_scale`, `track_width_scale`); {MISMATCH_SEEDS} seeds per point, "
          "same sensors. Steady-state mean abs(e) in m, median [5 %, 95 %]:", ""]
    md += ["| true / nominal | " + " | ".join(f"{lab}: wheel radius | {lab}: track width" for lab in labels) + " |",
           "|---|" + "---|---|" * len(labels)]
    for s in MISMATCH_SCALES:
        cells = [f"{s:g}"]
        for lab in labels:
            for kind in ("wheel_radius_scale", "track_width_scale"):
                v = _mismatch_values(mismatch[lab], kind, s)
                cells.append(f"{np.median(v):.3g} [{np.quantile(v, 0.05):.2g}, {np.quantile(v, 0.95):.2g}]")
        md.append("| " + " | ".join(cells) + " |")
    circle, poly = (mismatch[lab] for lab in labels)
    circle_scenario = scenarios[labels[0]]
    gains = circle_scenario.controller.gains
    speed = reference_motion(circle_scenario)[0]
    delta = max(MISMATCH_SCALES) - 1.0
    md += ["", "A wheel-radius error scales the true speed against the controller's speed state `u`, which the "
           "derivative term uses (`velocity = \"state\"`): at the reference speed V the loop settles with an "
           "along-track error of about kd V delta / kp (delta the relative radius error), linear in delta: "
           f"{np.median(circle[('wheel_radius_scale', 1.0 + delta)]):.2g} m at +{100 * delta:g} % on the "
           f"{speed:g} m/s circle (kd V delta / kp = {todays_formula(gains, speed, delta):.2g} m). On the slow "
           f"polynomial path (at most 0.15 m/s) the same error is "
           f"{np.median(poly[('wheel_radius_scale', 1.0 + delta)]):.2g} m, of the order of the "
           "sensor-noise floor. A track-width error scales the turn rate only; the heading fusion absorbs most "
           "of it. This is the sensitivity to model mismatch the paper names (section 6). Odometry does not "
           "remove it (encoders measure wheel rotation, converted with the nominal radius); the positioning "
           "fixes correct the position, not the speed bias in the derivative term.", ""]
    return md
