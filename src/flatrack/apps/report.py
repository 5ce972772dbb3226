"""``flatrack paper``: reproduce every simulation case of the paper and write a report.

The cases (docs/method.md, section 4) are shipped as scenario files in
``flatrack/scenarios/paper/``; the assumptions made where the paper's text is
ambiguous are the ``ASSUMPTION`` comments of those files and are copied into
the report verbatim, so the report and the inputs cannot drift apart.
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from flatrack import __version__
from flatrack.core import trajectories
from flatrack.core.closed_form import initial_error
from flatrack.core.gains import Gains
from flatrack.core.parameters import default
from flatrack.apps.paper_cases import PAPER_CASES, PaperCase, paper_scenario_path
from flatrack.apps.plotting import new_figure, plot_comparison, preload_figures, save_figure
from flatrack.apps.tasks import Task, pool_size, run_tasks
from flatrack.api import load_scenario
from flatrack.api import simulate
from flatrack.core.limits import TOML_MAX_BYTES
from flatrack.safe_files import output_folder, read_text, write_text
from flatrack.simulation.result import SimulationResult

__all__ = ["PAPER_CASES", "PaperCase", "paper_scenario_path", "reproduce_paper"]

#: Tolerance of the closed-form check, m: integrator precision (DOP853, rtol 1e-11) over 20 s.
CLOSED_FORM_TOLERANCE_M = 1e-8
#: The paper's steady-state claim for the circle, m.
PAPER_STEADY_STATE_BOUND_M = 0.01
#: The paper's settling-time figure for the circle, s.
PAPER_CIRCLE_SETTLING_S = 120.0


def double_root(gains) -> float | None:
    """``a`` (1/s) when the PD gains are the double root ``(s + a)^2``, else None."""
    a = gains.kd / 2
    return a if not gains.is_pid and abs(gains.kp - a * a) <= 1e-12 * max(1.0, a * a) else None


def _assumptions(path: Path) -> list[str]:
    """The ASSUMPTION sentences of a scenario file's header comments."""
    comments = []
    for line in read_text(path, TOML_MAX_BYTES).splitlines():
        if not line.startswith("#"):
            break
        comments.append(line.lstrip("# ").rstrip())
    text = " ".join(comments)
    parts = text.split("ASSUMPTION:")
    return [p.strip() for p in parts[1:]]


def _fmt(value, unit: str = "", digits: int = 4) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float) and (value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5)):
        return f"{value:.2e} {unit}".strip()
    return f"{value:.{digits}g} {unit}".strip()


_TABLE_ROWS = (
    ("max_deviation_m", "max deviation abs(e)", "m"),
    ("settling_time_s", "settling time (abs(e) < band)", "s"),
    ("steady_state_mean_error_m", "steady-state mean abs(e)", "m"),
    ("rms_error_m", "RMS abs(e)", "m"),
    ("iae_m_s", "IAE", "m s"),
    ("final_error_m", "final abs(e)", "m"),
    ("closed_form_max_abs_diff_m", "max abs(sim - closed form)", "m"),
    ("peak_radial_accel_m_s2", "peak radial acceleration", "m/s^2"),
    ("mean_radial_accel_m_s2", "mean radial acceleration", "m/s^2"),
    ("control_effort_m2_s3", "control effort (integral of a^2)", "m^2/s^3"),
    ("time_saturated_s", "time saturated", "s"),
    ("time_near_singular_s", "time near u = 0", "s"),
)


def _metrics_table(results: dict[str, SimulationResult]) -> list[str]:
    labels = list(results)
    lines = ["| metric | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for key, label, unit in _TABLE_ROWS:
        lines.append(f"| {label} | " + " | ".join(_fmt(r.metrics[key], unit) for r in results.values()) + " |")
    return lines


def _closed_form_lines(results: dict[str, SimulationResult]) -> list[str]:
    lines = []
    for label, res in results.items():
        sc = res.scenario
        g = sc.controller.gains
        lo, hi = sc.controller.u_bounds
        e0, de0 = initial_error((sc.initial.x, sc.initial.y), sc.initial.theta,
                                min(max(sc.initial.u, lo), hi), res.reference[0])
        diff = res.metrics["closed_form_max_abs_diff_m"]
        verdict = ("**pass**" if diff is not None and diff <= CLOSED_FORM_TOLERANCE_M else "**FAIL**")
        a = double_root(g)
        if a is not None:
            forms = ", ".join(f"e_{ax}(t) = ({a * e0[i] + de0[i]:.4f} t {'+' if e0[i] >= 0 else '-'} "
                              f"{abs(e0[i]):.4f}) exp(-{a:g} t)" for i, ax in enumerate("xy"))
        else:
            forms = (f"e'' + {g.kd:g} e' + {g.kp:g} e = 0 with e(0) = ({e0[0]:.4f}, {e0[1]:.4f}) m, "
                     f"e'(0) = ({de0[0]:.4f}, {de0[1]:.4f}) m/s")
        lines.append(f"- {label} ({g.describe()}): {forms}; max abs(sim - closed form) = "
                     f"{_fmt(diff, 'm')} (tolerance {CLOSED_FORM_TOLERANCE_M:g} m) {verdict}")
    for label, res in results.items():
        g = res.scenario.controller.gains
        margin = g.disturbance_margin()
        lines.append(f"- {label}: Criterion 1 (Hurwitz) {'holds' if g.is_hurwitz else 'fails'}, poles "
                     f"{', '.join(f'{p.real:.3g}' if abs(p.imag) < 1e-6 * max(1.0, abs(p)) else f'{p:.3g}' for p in g.poles)} 1/s; "
                     f"Criterion 2 (disturbance gain below 1): min over w of abs(G(iw) - w^2) = {margin:.3g} "
                     f"({'holds' if margin > 1 else 'fails: disturbances near w = 0 are amplified'})")
    return lines


def _c_available() -> bool:
    try:
        from flatrack.simulation.backend_c import available  # noqa: PLC0415 (compiled extension)
    except ImportError:  # pragma: no cover - a broken install
        return False
    return available()


def _draw_energy(rates: list, rows: list, path: Path) -> Path:
    """Settling time and radial acceleration against the double root a."""
    fig, ax1 = new_figure((6.5, 4.0), margins={"left": 0.12, "right": 0.87, "bottom": 0.12, "top": 0.92})
    ax1.plot(rates, [m["settling_time_s"] or float("nan") for _, m in rows], "o-", color="tab:blue")
    ax1.set_xlabel("double root a [1/s]")
    ax1.set_ylabel(f"settling time, band {rows[0][1]['settling_band_m']:g} m [s]", color="tab:blue")
    ax2 = ax1.twinx()
    ax2.plot(rates, [m["peak_radial_accel_m_s2"] for _, m in rows], "s--", color="tab:red", label="peak")
    ax2.plot(rates, [m["mean_radial_accel_m_s2"] for _, m in rows], "^:", color="tab:red", label="mean")
    ax2.set_ylabel("radial acceleration [m/s^2]", color="tab:red")
    ax2.set_yscale("log")
    ax2.legend(loc="upper center", fontsize=8)
    ax1.grid(True, alpha=0.3)
    ax1.set_title("Case 4: convergence rate against radial acceleration")
    return save_figure(fig, path)


def _energy_section(say, out: Path) -> list[str]:
    """Convergence rate against radial acceleration on case 4, over the double-root a (section 6)."""
    base = load_scenario(paper_scenario_path("case4_cubic_polynomial_A.toml"))
    rates = [0.4, 0.6, 0.8, 1.2, 1.6, 2.4, 3.2, 4.8, 6.0]
    say(f"energy study: case 4 over {len(rates)} values of a")
    rows = []
    # Metrics only (no closed-form check): the compiled core, sampled at the scenario's rate (1 kHz),
    # where the C extension is built.
    backend = "c" if _c_available() else "python"
    for a in rates:
        res = simulate(base.replace(controller=replace(base.controller, gains=Gains.double_root(a))), backend=backend)
        rows.append((a, res.metrics))
    how = (f"sampled at {base.simulation.rate_hz:g} Hz on the C core" if backend == "c"
           else "continuous, as the cases above")
    _draw_energy(rates, rows, out / "energy_case4.png")
    lines = ["## Convergence rate and radial acceleration (section 6)", "",
             "The paper argues that faster convergence costs larger radial (centripetal) acceleration of the "
             "robot centre, so more energy and more risk of slip, and that one should pick the slowest rate "
             "that meets the accuracy needed. Case 4 (cubic polynomial, same initial state) over the "
             f"double root a ({how}):", "",
             "| a [1/s] | settling time [s] | peak radial accel. [m/s^2] | mean radial accel. [m/s^2] | "
             "control effort [m^2/s^3] |", "|---|---|---|---|---|"]
    lines += [f"| {a:g} | {_fmt(m['settling_time_s'])} | {m['peak_radial_accel_m_s2']:.3g} | "
              f"{m['mean_radial_accel_m_s2']:.3g} | {m['control_effort_m2_s3']:.3g} |" for a, m in rows]
    lines += ["", "![energy_case4](figures/energy_case4.png)", ""]
    return lines


def _closed_form_claim(results: dict[str, SimulationResult]) -> tuple[str, str, str]:
    cf = max((r.metrics["closed_form_max_abs_diff_m"] or math.inf) for r in results.values())
    verdict = (f"agree (within {CLOSED_FORM_TOLERANCE_M:g} m): the inner loop linearises the plant exactly, so only "
               "integrator error remains" if cf <= CLOSED_FORM_TOLERANCE_M else
               f"differ: {cf:.1e} m exceeds the {CLOSED_FORM_TOLERANCE_M:g} m tolerance")
    return ("simulated error coincides with the closed form (eq. 62-63)",
            f"max abs(sim - closed form) = {cf:.1e} m over all runs of the case", verdict)


def _case4_claim(res: SimulationResult) -> tuple[str, str, str]:
    sc = res.scenario
    a = double_root(sc.controller.gains)
    e0, de0 = initial_error((sc.initial.x, sc.initial.y), sc.initial.theta, sc.initial.u, res.reference[0])
    printed = (np.array([0.07, 0.12]), np.array([0.1, -0.1]))   # eq. 69-70 as extracted: C1 and C2 per axis
    c1 = a * e0 + de0
    same = bool(np.allclose(c1, printed[0], atol=5e-3) and np.allclose(e0, printed[1], atol=5e-3))
    return ("eq. 69-70 (as extracted): e1*(t) = exp(-1.2 t)(0.07 t + 0.1), e2*(t) = exp(-1.2 t)(0.12 t - 0.1)",
            f"eq. 63 with the stated initial state: e_x(t) = ({c1[0]:.4f} t + {e0[0]:.1f}) exp(-{a:g} t), "
            f"e_y(t) = ({c1[1]:.4f} t + {e0[1]:.1f}) exp(-{a:g} t)",
            "agree" if same else
            f"differ: the printed constants do not follow from eq. 63 and the stated (x0, y0, u0, theta0) = "
            f"({sc.initial.x:g}, {sc.initial.y:g}, {sc.initial.u:g}, {sc.initial.theta:g}) (C2 = e(0) = "
            f"({e0[0]:.2g}, {e0[1]:.2g}) m); the extracted text lost signs and digits, so we use eq. 63 and "
            "check the simulation against it")


def _circle_claims(results: dict[str, SimulationResult], extra: dict) -> list[tuple[str, str, str]]:
    a_res = results["A"]
    m = a_res.metrics
    a = double_root(a_res.scenario.controller.gains)
    over = float(np.max(a_res.error_norm[1:] - a_res.error_norm[0])) if len(a_res.t) > 1 else 0.0
    alt = extra.get("circle_alt")
    alt_text = ""
    if alt is not None:
        alt_text = (f"; with the reference starting at the circle point nearest the robot (phase -pi/4), "
                    f"max abs(e) = {alt.metrics['max_deviation_m']:.3f} m, settling {alt.metrics['settling_time_s']:.2f} s")
    rows = [("maximum transient deviation 0.28 m",
             f"max abs(e) = {m['max_deviation_m']:.3f} m (the initial offset); growth beyond it "
             f"{max(over, 0.0):.1e} m{alt_text}",
             "agree" if abs(m["max_deviation_m"] - 0.28) <= 0.01 else
             "differ: the reference phase and exact initial posture are garbled in the text; with e'(0) = 0 "
             "the error decays monotonically from its initial value, so no 0.28 m transient appears")]
    settle = m["settling_time_s"]
    if settle is not None and a is not None:
        # With e'(0) = 0 the error is e0 (a t + 1) exp(-a t): the settling time scales as 1/a.
        needed = a * settle / PAPER_CIRCLE_SETTLING_S
        verdict = ("agree" if abs(settle - PAPER_CIRCLE_SETTLING_S) <= 0.1 * PAPER_CIRCLE_SETTLING_S else
                   f"differ: the error dynamics are fixed by the gains: (C1 t + C2) exp(-{a:g} t) falls below the "
                   f"band in {settle:.2f} s; {PAPER_CIRCLE_SETTLING_S:g} s would need a of about {needed:.2g} 1/s. "
                   "The figure likely comes from the compared controllers of refs. [53,54], not from this method")
        rows.append((f"settling time about {PAPER_CIRCLE_SETTLING_S:g} s",
                     f"{_fmt(settle, 's')} (band {m['settling_band_m']:g} m, controller A, a = {a:g}); "
                     f"controller B: {_fmt(results['B'].metrics['settling_time_s'], 's')}", verdict))
    ss = m["steady_state_mean_error_m"]
    rows.append((f"steady-state mean tracking error below {PAPER_STEADY_STATE_BOUND_M:g} m",
                 f"{ss:.1e} m (last {m['steady_state_window_s']:g} s)",
                 "agree (ours is at integrator precision: the kinematic model has no disturbance)"
                 if ss < PAPER_STEADY_STATE_BOUND_M else f"differ: {ss:.3g} m"))
    return rows


def _energy_claim(results: dict[str, SimulationResult]) -> tuple[str, str, str]:
    a, b = results["A"].metrics, results["B"].metrics
    fast, slow = (("B", "A") if b["settling_time_s"] is not None and
                  (a["settling_time_s"] is None or b["settling_time_s"] < a["settling_time_s"]) else ("A", "B"))
    f, s = results[fast].metrics, results[slow].metrics
    return ("faster convergence costs larger radial acceleration (section 6, energy)",
            f"faster controller {fast}: peak {f['peak_radial_accel_m_s2']:.3g} vs "
            f"{s['peak_radial_accel_m_s2']:.3g} m/s^2, mean {f['mean_radial_accel_m_s2']:.3g} vs "
            f"{s['mean_radial_accel_m_s2']:.3g} m/s^2",
            "agree" if f["peak_radial_accel_m_s2"] >= s["peak_radial_accel_m_s2"] else
            "not on this case: the slower loop lets the robot swing wider before it converges")


def _claims(case: PaperCase, results: dict[str, SimulationResult], extra: dict) -> list[tuple[str, str, str]]:
    """Each paper claim with our figure and a verdict computed from the numbers."""
    rows = []
    if case.number in (1, 2, 3, 4, 5):
        rows.append(_closed_form_claim(results))
    if case.number == 4:
        rows.append(_case4_claim(results["A"]))
    if case.number == 6:
        rows += _circle_claims(results, extra)
    if "A" in results and "B" in results:
        rows.append(_energy_claim(results))
    return rows


def reproduce_paper(out: Path, progress: Callable[[str], None] | None = None, cases=None,
                    sensors: bool = True, workers: int | None = None) -> Path:
    """Run the paper's cases and write ``out/report.md`` with figures; returns the report path.

    The sections are independent tasks (:mod:`flatrack.apps.tasks`) run side by side in forked
    worker processes, one per CPU, each drawing its own figures; the report is put together here
    in its fixed order, so it does not depend on which task finished first.

    Parameters
    ----------
    out : Path
        Output directory (created).
    progress : callable, optional
        Called with a short message as each run starts and ends (from whichever task runs it).
    cases : iterable of int, optional
        Case numbers to run (default all, 1-6; the energy and physics sections only with all).
    sensors : bool
        Include the sensor-based and robust sections when ``flatrack.simulation.sensing`` is installed.
    workers : int, optional
        Worker processes (default one per CPU; 1 runs every section in this process).

    Raises
    ------
    FlatrackError
        A section met bad input; :class:`flatrack.apps.tasks.TaskError` when it failed otherwise.
    """
    out = Path(out)
    figures = out / "figures"
    output_folder(figures)
    say = progress or (lambda message: None)
    selected = [c for c in PAPER_CASES if not cases or c.number in cases]
    started = time.perf_counter()
    tasks, robust_parts = _plan(selected, figures, everything=not cases, sensors=sensors)
    preload_figures()      # before the workers fork: they share matplotlib, imported and warmed up
    values, seconds = run_tasks(tasks, say, workers)
    md = ["# flatrack: reproduction of the paper's simulation cases", "",
          "Krasavin et al., *Sensor-Based Differential Flatness-Based Trajectory Tracking Method and Its "
          "Application to Wheeled Mobile Robot Control*, Sensors 2026. Every case below is a scenario file "
          "shipped in `flatrack/scenarios/paper/` (run one with `flatrack run FILE --out DIR`). Units: m, s, "
          "rad; the error is e = p - p_d of the robot centre. Simulation: the closed loop as one ODE (DOP853, "
          "rtol 1e-11, atol 1e-12), metrics on a 100 Hz grid, settling band "
          f"{default('metrics.settling_band'):g} m, steady-state window the "
          "last quarter of each run.", ""]
    summary = ["| case | controller | gains | max abs(e) [m] | settling [s] | steady-state [m] | "
               "abs(sim - closed form) [m] |", "|---|---|---|---|---|---|---|"]
    body: list[str] = []
    all_claims: list[tuple[int, tuple[str, str, str]]] = []
    for case in selected:
        rows, lines, claims = values[f"case{case.number}"]
        summary += rows
        body += lines
        all_claims += [(case.number, claim) for claim in claims]
    md += ["## Summary", ""] + summary + [""] + body
    if all_claims:
        md += ["## The paper's claims and our figures", "",
               "| case | paper's claim | our figure | verdict (computed from the figures) |", "|---|---|---|---|"]
        md += [f"| {n} | {c} | {o} | {w} |" for n, (c, o, w) in all_claims] + [""]
    md += values.get("energy", [])
    if "sensing" in values:
        from flatrack.apps.robust_report import timing_line  # noqa: PLC0415

        md += [values["sensing"][0], ""]
        md += [values["robust"] + timing_line(sum(seconds[name] for name in robust_parts),
                                              parallel=len(robust_parts) > 1 and pool_size(workers, len(tasks)) > 1),
               ""]
    if "monitor" in values:
        md += [values["monitor"], ""]
    if "physics" in values:
        md += [values["physics"], ""]
    md += ["## Run", "", f"flatrack {__version__}, Python {platform.python_version()}, "
           f"{platform.machine()}, {time.perf_counter() - started:.1f} s wall.", ""]
    report = out / "report.md"
    write_text(report, "\n".join(md))
    return report


def _sensing_installed() -> bool:
    try:
        import flatrack.apps.sensing_report  # noqa: F401, PLC0415 (the sensing package is optional)
    except ModuleNotFoundError:
        return False
    return True


def _plan(selected, figures: Path, everything: bool, sensors: bool) -> tuple[list[Task], tuple]:
    """The report's tasks, the longest first (so the CPUs finish together), and the robust section's parts.

    Measured shares of one report (s of CPU on the 2-core machine of bench/README.md, this order):
    the physics runs (1.6, MuJoCo and the Python sampled loop), the sensor-based batches (1.2, half
    of it their figures), the TurtleBot on MuJoCo (0.5), the flat MPC (0.4-0.6), the cases with their
    figures (0.2 to 0.3 each), the energy study, the calibration runs and the observer analysis (0.1
    to 0.2); the robust section's tables and mismatch figure last, once the sensor section's study is in.
    """
    by_number = {c.number: c for c in selected}
    case = {n: Task(f"case{n}", f"case {n}", _case_task, (by_number[n], figures)) for n in by_number}
    tasks: list[Task] = []
    if everything:
        tasks.append(Task("physics", "the physics-engine section", _physics_task, (figures,)))
    parts: list[Task] = []
    if sensors and _sensing_installed():
        from flatrack.apps import robust_report as rr  # noqa: PLC0415

        tasks.append(Task("sensing", "the sensor-based section", _sensing_task, (figures,)))
        parts = [Task("robust.turtlebot", "the robust section (TurtleBot on MuJoCo)", rr.turtlebot_errors),
                 Task("robust.mpc", "the robust section (flat MPC)", rr.mpc_lines),
                 Task("robust.calibration", "the robust section (online calibration)", rr.calibration_runs,
                      (figures,)),
                 Task("robust.analysis", "the robust section (observer analysis)", rr.observer_analysis)]
    tasks += parts[:2] + [case.pop(n) for n in (5, 6, 3) if n in case] + list(case.values())
    if everything:
        tasks.append(Task("energy", "the energy study", _energy_section, (figures,)))
    tasks += parts[2:]
    if parts:
        tasks.append(Task("monitor", "the closed-form monitor section", _monitor_task, (figures,)))
    robust_parts: tuple = ()
    if parts:
        names = ("robust.calibration", "robust.analysis", "robust.mpc", "robust.turtlebot")
        tasks.append(Task("robust", "the robust section", _robust_task, (figures,), ("sensing",) + names))
        robust_parts = names + ("robust",)
    return tasks, robust_parts


def _physics_task(say, figures: Path) -> str:
    from flatrack.apps.physics_report import paper_section  # noqa: PLC0415

    return paper_section(figures, say)


def _monitor_task(say, figures: Path) -> str:
    from flatrack.apps.monitor_report import REPORT_SEEDS, paper_section  # noqa: PLC0415

    return paper_section(figures, say, seeds=REPORT_SEEDS)


def _sensing_task(say, figures: Path) -> tuple[str, dict]:
    """The sensor-based section with the robust section's loops on its mismatch robots: (Markdown, study)."""
    from flatrack.apps.robust_report import extra_loops  # noqa: PLC0415
    from flatrack.apps.sensing_report import paper_section  # noqa: PLC0415

    say("sensor-based section")
    studies: dict = {}
    md = paper_section(figures, say, studies=studies, extra_loops=extra_loops)
    return md, studies


def _robust_task(say, figures: Path, sensing, calibration, analysis, mpc, turtlebot) -> str:
    from flatrack.apps.robust_report import assemble  # noqa: PLC0415

    return assemble(figures, sensing[1], calibration, analysis, mpc, turtlebot)


def _case_task(say, case: PaperCase, figures: Path) -> tuple[list[str], list[str], list]:
    """Simulate one case and draw its figures; its summary rows, its section's lines and its claims."""
    results: dict[str, SimulationResult] = {}
    assumptions: list[str] = []
    summary: list[str] = []
    for label, filename in case.files.items():
        path = paper_scenario_path(filename)
        scenario = load_scenario(path)
        say(f"case {case.number} ({case.title}), controller {label}: simulating")
        results[label] = simulate(scenario)
        m = results[label].metrics
        say(f"case {case.number}, controller {label}: max |e| {m['max_deviation_m']:.3f} m, "
            f"closed-form diff {_fmt(m['closed_form_max_abs_diff_m'], 'm')}")
        for a in _assumptions(path):
            if a not in assumptions:
                assumptions.append(a)
        summary.append(f"| {case.number} {case.title} | {label} | {scenario.controller.gains.describe()} | "
                       f"{m['max_deviation_m']:.4g} | {_fmt(m['settling_time_s'])} | "
                       f"{_fmt(m['steady_state_mean_error_m'])} | {_fmt(m['closed_form_max_abs_diff_m'])} |")
    extra = {}
    if case.number == 6:
        alt = results["A"].scenario.replace(trajectory=trajectories.circle((1.0, 4.0), 5.0, 5.0, -math.pi / 4))
        extra["circle_alt"] = simulate(alt)
    stem = f"case{case.number}"
    say(f"case {case.number}: plotting")
    paths = plot_comparison(results, figures, stem, f"Case {case.number}, {case.title.lower()}")
    first = next(iter(results.values())).scenario
    body = [f"## Case {case.number}: {case.title}", "", f"Reference: {first.trajectory.name}. "
            f"Paper: {case.paper_text}", ""]
    if assumptions:
        body += ["Assumptions (from the scenario files):", ""] + [f"- {a}" for a in assumptions] + [""]
    body += _metrics_table(results) + ["", "Closed-form check (eq. 62-63):", ""] + _closed_form_lines(results)
    body += [""] + [f"![{p.stem}](figures/{p.name})" for p in paths] + [""]
    return summary, body, _claims(case, results, extra)
