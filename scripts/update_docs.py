"""Write the tables of run results in docs/ from the stored runs, so that no doc quotes a stale run.

Every table of run results in the docs sits between two marker comments::

    <!-- BEGIN GENERATED compare-paper-rms (python scripts/update_docs.py) -->
    ...
    <!-- END GENERATED compare-paper-rms -->

and is rendered from a stored run: ``docs/results/<source>.json`` (written by this script with
``--run SOURCE``) or the recorded benchmark run ``bench/results.json`` (written by
``python bench/<script>.py --record``). Prose points to these tables instead of restating their
figures. tests/test_docs_results.py checks that every block is what its stored run renders and
reruns a sample of each stored run against today's code.

Usage::

    python scripts/update_docs.py                 # rewrite the blocks from the stored runs
    python scripts/update_docs.py --check         # exit 1 if a block differs (names it)
    python scripts/update_docs.py --run compare   # rerun `flatrack compare paper`, `stress`, `turtlebot3`
                                                  # (a few minutes), store, rewrite
    python scripts/update_docs.py --run pareto    # rerun the Pareto mode of `paper` (closed-form laws, in C;
                                                  # --pareto-all: every controller of the suite), store,
                                                  # redraw docs/img/pareto_*.png, rewrite
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
BENCH_RESULTS = ROOT / "bench" / "results.json"
OUT = ROOT / "out" / "docs"
MARKER = re.compile(r"<!-- BEGIN GENERATED (?P<name>[a-z0-9-]+) \(python scripts/update_docs.py\) -->\n"
                    r"(?P<body>.*?)"
                    r"<!-- END GENERATED (?P=name) -->", re.S)
ANY_MARKER = re.compile(r"<!-- (BEGIN|END) GENERATED (?P<name>[^ ]+)")


# ----------------------------------------------------------------------------- stored runs


def load_source(name: str) -> dict:
    """A stored run: ``docs/results/NAME.json``, or ``bench`` for ``bench/results.json``."""
    path = BENCH_RESULTS if name == "bench" else RESULTS / f"{name}.json"
    return json.loads(path.read_text())


def _machine() -> dict:
    from flatrack.cpus import cpu_model  # noqa: PLC0415

    cpu = cpu_model()
    import numpy as np  # noqa: PLC0415

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "platform": platform.platform()}


#: The per-(scenario, controller) figures kept from a comparison (medians over seeds, see
#: flatrack.apps.compare_report.aggregate); the compute times are this machine's.
COMPARE_FIELDS = ("rms_error_m", "max_deviation_m", "settling_time_s", "steady_state_mean_error_m", "iae_m_s",
                  "peak_radial_accel_m_s2", "effort_m2_s3", "correction_effort_m2_s3", "peak_accel_m_s2",
                  "share_accel_limited", "share_turn_rate_limited", "share_speed_limited", "share_wheel_limited",
                  "time_saturated_s", "time_near_singular_s",
                  "initial_error_m", "final_error_m", "settling_band_m", "compute_p50_us", "compute_p99_us",
                  "runs", "errors", "failed", "failure", "never_settles", "error")
#: Figures of a run that do not depend on the machine's speed (checked against a rerun).
COMPARE_DETERMINISTIC = ("rms_error_m", "max_deviation_m", "steady_state_mean_error_m", "iae_m_s",
                         "peak_radial_accel_m_s2", "effort_m2_s3", "correction_effort_m2_s3", "final_error_m")
COMPARE_SUITES = ("paper", "stress", "turtlebot3")


def _plain(value):
    """A JSON value of a pandas/numpy cell (NaN as None)."""
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def compare_summary(table, plan) -> dict:
    """The stored form of one comparison: ``{scenario: {controller: {field: value}}}``."""
    from flatrack.apps.compare_report import aggregate  # noqa: PLC0415

    aggs = aggregate(table, plan)
    return {scen: {ctl: {f: _plain(row[f]) for f in COMPARE_FIELDS} for ctl, row in agg.iterrows()}
            for scen, agg in aggs.items()}


#: The conditioning probe of a comparison run: its initial x moved by this much (m). A run whose
#: RMS error then changes by more than CONDITION_RTOL (relative), or whose failure verdict changes,
#: is chaotic (it lost the reference): its figures depend on the last bits of the arithmetic, so
#: another CPU or maths library gives other numbers, and the tables mark it.
CONDITION_SHIFT_M = 1e-12
CONDITION_RTOL = 1e-6


def perturbed(scenario):
    """``scenario`` with its initial x moved by :data:`CONDITION_SHIFT_M`."""
    from dataclasses import replace  # noqa: PLC0415

    return scenario.replace(initial=replace(scenario.initial, x=scenario.initial.x + CONDITION_SHIFT_M))


def ill_conditioned(base: dict, moved: dict) -> bool:
    """Whether a run and its perturbed twin (run_one rows) differ beyond rounding."""
    a, b = base["rms_error_m"], moved["rms_error_m"]
    return (not math.isclose(a, b, rel_tol=CONDITION_RTOL, abs_tol=1e-12)
            or bool(base.get("failure")) != bool(moved.get("failure")))


def _condition(plan, figures: dict) -> None:
    """Probe every (scenario, controller) of a plan on its first seed; mark ``ill_conditioned``."""
    from flatrack.apps.compare import run_one  # noqa: PLC0415

    for scen in plan.scenarios:
        sc, dt = plan.loop_settings(scen.load())
        for entry in plan.controllers:
            seed = plan.seeds[0]
            base = run_one(plan, sc, dt, entry, seed)[0]
            moved = run_one(plan, perturbed(sc), dt, entry, seed)[0]
            rec = figures[scen.label][entry.label]
            rec["ill_conditioned"] = ill_conditioned(base, moved)
            rec["perturbed_rms_error_m"] = _plain(moved["rms_error_m"])
            rec["perturbed_failure"] = moved.get("failure") or ""
            print(f"conditioning {plan.name} / {scen.label} / {entry.label}: "
                  f"{'ILL-CONDITIONED' if rec['ill_conditioned'] else 'ok'}", flush=True)


def run_compare(workers: int | None) -> dict:
    """Rerun the shipped comparison suites into out/docs/ and return the stored form."""
    from flatrack.apps.compare import load_compare, run_plan  # noqa: PLC0415

    stored = {"generated_by": "python scripts/update_docs.py --run compare", "machine": _machine(),
              "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "suites": {},
              "condition_shift_m": CONDITION_SHIFT_M, "condition_rtol": CONDITION_RTOL}
    for suite in COMPARE_SUITES:
        plan = load_compare(suite)
        outcome = run_plan(plan, OUT / f"compare_{suite}", workers=workers, progress=True)
        figures = compare_summary(outcome.table, plan)
        _condition(plan, figures)
        stored["suites"][suite] = {"seeds": list(plan.seeds), "rate_hz": plan.rate_hz,
                                   "scenarios": [s.label for s in plan.scenarios],
                                   "controllers": [c.label for c in plan.controllers],
                                   "figures": figures}
    return stored


def _stamp(command: str) -> dict:
    return {"generated_by": command, "machine": _machine(), "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


#: The metrics of a physics run kept (flatrack.simulation metrics, SI units).
PHYSICS_FIELDS = ("rms_error_m", "steady_state_mean_error_m", "physics_max_lateral_slip_m_s",
                  "physics_max_wheel_torque_n_m", "physics_time_at_torque_limit_s")


def run_physics(workers: int | None) -> dict:
    """The kinematic-vs-MuJoCo rows of docs/physics.md, without and with wheel-speed feedback."""
    from flatrack.apps.physics_report import physics_gap  # noqa: PLC0415

    stored = _stamp("python scripts/update_docs.py --run physics")
    for feedback in (0.0, 1.0):
        rows = physics_gap(cases=(1, 2, 3, 4, 5, 6), feedback=feedback)
        stored[f"feedback_{feedback:g}"] = [
            {**{k: r[k] for k in ("case", "title", "robot", "radius_error", "space", "time", "duration_s")},
             "kinematic": {f: _plain(r["kinematic"].get(f)) for f in PHYSICS_FIELDS},
             "mujoco": {f: _plain(r["mujoco"].get(f)) for f in PHYSICS_FIELDS}} for r in rows]
    return stored


def run_physics_choices(workers: int | None) -> dict:
    """The modelling-choice tables of docs/physics.md (scripts/physics_choices.py)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import physics_choices  # noqa: PLC0415

    return {**_stamp("python scripts/update_docs.py --run physics_choices"), "tables": physics_choices.tables()}


#: Sections of the ``flatrack paper`` report whose tables the docs show.
PAPER_SECTIONS = ("Summary", "Acceptance figures", "Flat MPC on the rounded rectangle at speed", "Online calibration",
                  "Run")


def report_sections(text: str) -> dict:
    """``{heading: body}`` of a Markdown report (every level; the body up to the next heading)."""
    out, name, body = {}, None, []
    for line in text.splitlines():
        if line.startswith("#"):
            if name is not None:
                out[name] = "\n".join(body).strip()
            name, body = line.lstrip("#").strip(), []
        else:
            body.append(line)
    if name is not None:
        out[name] = "\n".join(body).strip()
    return out


def run_paper(workers: int | None) -> dict:
    """Rerun ``flatrack paper`` into out/docs/paper and keep the sections the docs show."""
    import subprocess  # noqa: PLC0415

    out = OUT / "paper"
    cmd = [str(Path(sys.executable).parent / "flatrack"), "paper", "--out", str(out), "-q"]
    subprocess.run(cmd, check=True)
    sections = report_sections((out / "report.md").read_text())
    return {**_stamp("python scripts/update_docs.py --run paper (flatrack paper)"),
            "sections": {k: sections[k] for k in PAPER_SECTIONS}}


#: The observers of docs/robust.md section 2: None (PD) or (order, bandwidth rad/s).
OBSERVERS = (None, (1, 0.1), (1, 0.3), (1, 2.0), (1, 8.0), (2, 4.0), (2, 6.0), (2, 8.0))
#: The sensing cases of that table and the wheel-radius scales measured on them.
OBSERVER_CASES = (("circle", "circle_sensors.toml"), ("polynomial", "polynomial_sensors.toml"))
OBSERVER_SCALES = (1.0, 1.05)


def run_observers(workers: int | None) -> dict:
    """docs/robust.md section 2: each observer's analysis and its measured steady-state errors.

    The analysis (:func:`flatrack.control.analysis.analyse_loop`, controller A of the circle at +5 %
    radius) and the median over the sensor report's mismatch seeds of the steady-state mean error
    on the circle and the cubic polynomial with the paper's sensors, true radius and +5 %.
    """
    import numpy as np  # noqa: PLC0415

    from flatrack.api import load_scenario  # noqa: PLC0415
    from flatrack.apps.analyze import reference_motion  # noqa: PLC0415
    from flatrack.apps.sensing_report import MISMATCH_SEEDS, scenario_path  # noqa: PLC0415
    from flatrack.control.analysis import OuterLoop, analyse_loop  # noqa: PLC0415
    from flatrack.control.flatness import FlatnessController  # noqa: PLC0415
    from flatrack.control.observer import ObserverConfig, ObserverController  # noqa: PLC0415
    from flatrack.simulation.sensing.loop import simulate_batch  # noqa: PLC0415

    stored = {**_stamp("python scripts/update_docs.py --run observers"), "seeds": MISMATCH_SEEDS, "rows": []}
    circle = load_scenario(scenario_path("circle_sensors.toml"))
    speed, rate = reference_motion(circle)
    scenarios = {case: load_scenario(scenario_path(f)) for case, f in OBSERVER_CASES}
    for obs in OBSERVERS:
        cfg = None if obs is None else ObserverConfig(bandwidth=obs[1], order=obs[0])
        a = analyse_loop(OuterLoop("loop", circle.controller.gains, cfg), delta=0.05, speed=speed, path_rate=rate,
                         transfer_functions=False)
        row = {"order": 0 if obs is None else obs[0], "bandwidth": None if obs is None else obs[1],
               "disturbance_peak": a.disturbance_peak, "noise_h2_per_sqrt_s": a.noise_h2,
               "predicted_circle_m": a.mismatch_error_m, "measured": {}}
        for case, sc in scenarios.items():
            seeds = list(range(MISMATCH_SEEDS)) * len(OBSERVER_SCALES)
            radius = np.repeat(OBSERVER_SCALES, MISMATCH_SEEDS)
            ctl = (FlatnessController(sc.controller, sc.trajectory) if cfg is None
                   else ObserverController(sc.controller, sc.trajectory, cfg))
            batch = simulate_batch(sc, seeds, controller=ctl, disturbance_overrides={"wheel_radius_scale": radius},
                                   backend="auto", series=())
            ss = np.array([m["steady_state_mean_error_m"] for m in batch.metrics]).reshape(len(OBSERVER_SCALES), -1)
            row["measured"][case] = {f"{scale:g}": float(np.median(v)) for scale, v in zip(OBSERVER_SCALES, ss)}
        stored["rows"].append(row)
    return stored


#: The stored Pareto run: the Pareto mode of this shipped suite (``flatrack compare paper --pareto --backend c``).
PARETO_SUITE = "paper"
#: Built-in controllers of the suite left out of the stored Pareto run unless ``--pareto-all``: their steps
#: cost 0.6-4 ms in Python, so 16 gain points each on six cases take minutes where the six closed-form
#: laws take seconds in C. With coarser fronts for them, ``--run pareto --pareto-all`` adds them.
PARETO_LEFT_OUT = ("nmpc", "mppi")
#: The figures kept per gain point (medians over the seeds; flatrack.apps.compare_report.pareto_points).
PARETO_FIELDS = ("rms_error_m", "correction_effort_m2_s3", "peak_accel_m_s2", "failed")
#: Where the Pareto figures go, and the colours their PNGs are reduced to (a palette keeps them small).
PARETO_IMG = ROOT / "docs" / "img"
PARETO_IMG_COLORS = 64


def pareto_plan(include_all: bool = False):
    """The plan of the stored Pareto run: :data:`PARETO_SUITE` with its published-default entries.

    The controllers are the suite's own list, each entry whose label is its built-in name (the suite's
    variants, such as ``flatness a=1.6``, are points near the family of their law), less
    :data:`PARETO_LEFT_OUT` unless ``include_all``; the family is the suite's ``[pareto]`` table or the
    Pareto mode's default (:class:`flatrack.apps.compare.ParetoSpec`); backend C where a run has a C twin.
    """
    from dataclasses import replace  # noqa: PLC0415

    from flatrack.apps.compare import ParetoSpec, load_compare  # noqa: PLC0415

    plan = load_compare(PARETO_SUITE)
    plan.controllers = [c for c in plan.controllers if c.name is not None and c.label == c.name
                        and (include_all or c.name not in PARETO_LEFT_OUT)]
    plan.pareto = replace(plan.pareto or ParetoSpec(), controllers=tuple(c.label for c in plan.controllers))
    plan.backend = "c"
    return plan


def run_pareto(workers: int | None, include_all: bool = False) -> dict:
    """Rerun the Pareto mode of :data:`PARETO_SUITE` into out/docs/ and return the stored form."""
    from flatrack.apps.compare import run_plan  # noqa: PLC0415
    from flatrack.apps.compare_report import pareto_points  # noqa: PLC0415

    plan = pareto_plan(include_all)
    started = time.perf_counter()
    outcome = run_plan(plan, OUT / f"pareto_{PARETO_SUITE}", workers=workers, progress=True)
    wall = time.perf_counter() - started
    points = {}
    for scen in plan.scenarios:
        fams = pareto_points(outcome.table, scen.label)
        points[scen.label] = {fam: [{"scale": float(sc), **{f: _plain(row[f]) for f in PARETO_FIELDS}}
                                    for sc, row in pts.iterrows()] for fam, pts in fams.items()}
    p = plan.pareto
    command = "python scripts/update_docs.py --run pareto" + (" --pareto-all" if include_all else "")
    return {**_stamp(command), "suite": PARETO_SUITE, "backend": plan.backend, "seeds": list(plan.seeds),
            "rate_hz": plan.rate_hz, "family": {"points": p.points, "min_scale": p.min_scale, "max_scale": p.max_scale},
            "controllers": [c.label for c in plan.controllers],
            "left_out": [] if include_all else list(PARETO_LEFT_OUT), "scenarios": [s.label for s in plan.scenarios],
            "runs": len(outcome.table), "failed_runs": int(outcome.failed), "wall_s": wall, "workers": workers,
            "points": points}


SOURCES: dict[str, Callable[[int | None], dict]] = {"observers": run_observers, "compare": run_compare, "physics": run_physics,
                                                     "physics_choices": run_physics_choices, "paper": run_paper,
                                                     "pareto": run_pareto}


# ----------------------------------------------------------------------------- rendering


def fmt(x, digits: int = 3) -> str:
    """A figure as the comparison report prints it (3 significant digits; ``-`` for none)."""
    from flatrack.apps.compare_report import _fmt  # noqa: PLC0415

    return _fmt(x, digits)


def _suite(name: str) -> dict:
    return load_source("compare")["suites"][name]


def compare_table(suite: str, field: str, bold_lowest: bool = True) -> str:
    """Controllers x scenarios of one figure; **bold** the lowest among the runs that did not fail, x failed."""
    s = _suite(suite)
    figs = s["figures"]
    best = {}
    for scen in s["scenarios"]:
        ok = {c: r[field] for c, r in figs[scen].items() if not r["failed"] and not r["errors"] and r[field] is not None}
        best[scen] = min(ok, key=ok.get) if ok and bold_lowest else None
    lines = ["| controller | " + " | ".join(s["scenarios"]) + " |", "|---|" + "---|" * len(s["scenarios"])]
    for ctl in s["controllers"]:
        cells = []
        for scen in s["scenarios"]:
            rec = figs[scen][ctl]
            text = fmt(rec[field])
            if best[scen] == ctl:
                text = f"**{text}**"
            if rec["failed"]:
                text += " x"
            elif rec["errors"]:
                text += " e"
            if rec.get("ill_conditioned"):
                text += " ~"
            cells.append(text)
        lines.append(f"| {ctl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compare_chaotic() -> str:
    """The runs of the stored comparison that are ill-conditioned, with their perturbed twin."""
    rows = [(suite, scen, ctl, r) for suite in COMPARE_SUITES for scen in _suite(suite)["scenarios"]
            for ctl, r in _suite(suite)["figures"][scen].items() if r.get("ill_conditioned")]
    c = load_source("compare")
    head = (f"Ill-conditioned runs (`~` in the tables): moving the initial x by {c['condition_shift_m']:g} m "
            f"changes the RMS error by more than {c['condition_rtol']:g} relative or the verdict. Their figures "
            "depend on the last bits of the arithmetic, so another CPU or maths library gives others: by as much "
            "as the perturbed column shows, from below the printed digits (an iterative solver's tolerance) to "
            "another verdict (a run that lost its reference).")
    if not rows:
        return head + "\n\nNone in the stored run."
    lines = [head, "", "| suite | scenario | controller | RMS [m], failure | perturbed: RMS [m], failure |",
             "|---|---|---|---|---|"]
    lines += [f"| {suite} | {scen} | {ctl} | {fmt(r['rms_error_m'])}, {r['failure'] or 'ok'} | "
              f"{fmt(r['perturbed_rms_error_m'])}, {r['perturbed_failure'] or 'ok'} |" for suite, scen, ctl, r in rows]
    return "\n".join(lines)


def compare_failures(suite: str) -> str:
    s = _suite(suite)
    rows = [(scen, ctl, r) for scen in s["scenarios"] for ctl, r in s["figures"][scen].items() if r["failed"]]
    if not rows:
        return "No run failed."
    lines = ["| scenario | controller | failure | RMS [m] | final error [m] |", "|---|---|---|---|---|"]
    lines += [f"| {scen} | {ctl} | {r['failure']} | {fmt(r['rms_error_m'])} | {fmt(r['final_error_m'])} |"
              for scen, ctl, r in rows]
    return "\n".join(lines)


def compare_where(suite: str) -> str:
    """The comparison report's own "where the paper's method loses / is the most accurate" lists."""
    import pandas as pd  # noqa: PLC0415

    from flatrack.apps.compare import load_compare  # noqa: PLC0415
    from flatrack.apps.compare_report import overall_lines  # noqa: PLC0415

    s = _suite(suite)
    plan = load_compare(suite)
    aggs = {scen: pd.DataFrame.from_dict({c: {k: (math.nan if v is None else v) for k, v in r.items()}
                                          for c, r in s["figures"][scen].items()}, orient="index")
            for scen in s["scenarios"]}
    lines = overall_lines(plan, aggs)
    start = next(i for i, line in enumerate(lines) if line.startswith("### Where the paper"))
    return "\n".join(line.replace("### ", "#### ", 1) for line in lines[start:]).strip()


def _least_summary(key: str, title: str, what: str) -> str:
    """In how many scenarios a flatness variant has the least ``key`` among the runs that did not fail
    (or within 1 % of it)."""
    from flatrack.apps.compare import load_compare  # noqa: PLC0415
    from flatrack.apps.compare_report import PAPER_METHOD  # noqa: PLC0415

    least, total = [], 0
    for suite in COMPARE_SUITES:
        s = _suite(suite)
        papers = [c.label for c in load_compare(suite).controllers if c.name == PAPER_METHOD]
        for scen in s["scenarios"]:
            figs = s["figures"][scen]
            ok = {c: r[key] for c, r in figs.items()
                  if not r["failed"] and not r["errors"] and r.get(key) is not None}
            total += 1
            if ok and min(ok.get(c, math.inf) for c in papers) <= 1.01 * min(ok.values()):
                least.append(f"{suite}: {scen}")
    return (f"- **{title}.** {what} among the runs that did not fail, or within 1 % of it, in {len(least)} of the "
            f"{total} scenarios" + (": " + "; ".join(least) if least else "") + ".")


def compare_effort_summary() -> str:
    """In how many scenarios a flatness variant has the least effort (or within 1 % of it)."""
    return _least_summary("effort_m2_s3", "Least effort", "The flatness tracker (a variant of it) has the least effort")


def compare_correction_summary() -> str:
    """In how many scenarios a flatness variant has the least correction effort (or within 1 % of it)."""
    return _least_summary("correction_effort_m2_s3", "Least correction effort",
                          "A variant of the flatness tracker has the least correction effort")


def compare_limits_table(suite: str) -> str:
    """Controllers x scenarios: percent of the run at a_max / omega_max / v bounds / wheel_speed_max."""
    s = _suite(suite)
    figs = s["figures"]
    keys = ("share_accel_limited", "share_turn_rate_limited", "share_speed_limited", "share_wheel_limited")
    lines = ["| controller | " + " | ".join(s["scenarios"]) + " |", "|---|" + "---|" * len(s["scenarios"])]
    for ctl in s["controllers"]:
        cells = []
        for scen in s["scenarios"]:
            rec = figs[scen][ctl]
            shares = [rec.get(k) for k in keys]
            cells.append("-" if any(v is None for v in shares) else "/".join(f"{100 * v:.0f}" for v in shares))
        lines.append(f"| {ctl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compare_stored_run() -> str:
    c = load_source("compare")
    m = c["machine"]
    return (f"Stored run: `docs/results/compare.json`, {c['date_utc']}, {m['cpu']} ({m['cores']} cores), "
            f"Python {m['python']}, numpy {m['numpy']}; `{c['generated_by']}`.")


def bench_compare_compute() -> str:
    b = load_source("bench")["compare"]
    lines = ["| controller | compute per step, p50 [us] | p99 [us] |", "|---|---|---|"]
    for ctl, r in b["compute_per_step"].items():
        lines.append(f"| {ctl} | {r['p50_us']:.0f} | {r['p99_us']:.0f} |")
    solvers = b.get("nmpc_solvers")
    if solvers:
        lines += ["", f"NMPC solve per step (median of the six cases): SQP {solvers['sqp']['solve_p50_us_median_of_cases']:.0f} us, "
                      f"IPOPT {solvers['ipopt']['solve_p50_us_median_of_cases']:.0f} us "
                      f"({solvers['ipopt_over_sqp']:.1f}x); largest RMS difference between the two "
                      f"{solvers['max_rms_difference_m']:.0e} m."]
    lines += ["", f"Recorded run: `python bench/bench_compare.py --record`, {b['date_utc']}, {b['machine']}, "
                  f"{b['cpu_count']} cores, {b['workers']} workers, load average {b['load_average_1min_at_start']} "
                  f"at the start; `flatrack compare paper` {b['runs']} runs in {b['wall_s']:.0f} s wall "
                  f"(target {b['target_wall_s']:.0f} s)."]
    return "\n".join(lines)


def first_table(text: str) -> str:
    """The first Markdown table of a report section."""
    lines, out = text.splitlines(), []
    for line in lines:
        if line.startswith("|"):
            out.append(line)
        elif out:
            break
    return "\n".join(out)


def table_rows(table: str) -> list[list[str]]:
    """The cells of a Markdown table's body rows."""
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:]]


def _stored_line(source: str, what: str) -> str:
    c = load_source(source)
    m = c["machine"]
    return (f"Stored run: `docs/results/{source}.json` ({what}), {c['date_utc']}, {m['cpu']} ({m['cores']} cores), "
            f"Python {m['python']}; `{c['generated_by']}`.")


def paper_section(name: str) -> str:
    return load_source("paper")["sections"][name]


def robust_acceptance() -> str:
    return first_table(paper_section("Acceptance figures")) + "\n\n" + _stored_line(
        "paper", "`flatrack paper`, section \"Robust outer loops\", \"Acceptance figures\"")


def robust_mpc() -> str:
    return first_table(paper_section("Flat MPC on the rounded rectangle at speed")) + "\n\n" + _stored_line(
        "paper", "`flatrack paper`, \"Flat MPC on the rounded rectangle at speed\"; the fallbacks and solve "
        "times depend on the machine's speed")


def robust_calibration() -> str:
    return first_table(paper_section("Online calibration")) + "\n\n" + _stored_line(
        "paper", "`flatrack paper`, \"Online calibration\"")


def robust_observers() -> str:
    rows = load_source("observers")["rows"]
    lines = ["| observer | peak abs(W_f) [s^2] | H2 of E/N [1/sqrt(s)] | circle +5 % radius, predicted [m] | "
             "circle, measured: true radius / +5 % [m] | polynomial, measured: true radius / +5 % [m] |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        name = "none (PD)" if not r["order"] else f"order {r['order']}, {r['bandwidth']:g} rad/s"
        m = r["measured"]
        lines.append(f"| {name} | {fmt(r['disturbance_peak'])} | {fmt(r['noise_h2_per_sqrt_s'])} | "
                     f"{fmt(r['predicted_circle_m'])} | {fmt(m['circle']['1'])} / {fmt(m['circle']['1.05'])} | "
                     f"{fmt(m['polynomial']['1'])} / {fmt(m['polynomial']['1.05'])} |")
    return "\n".join(lines) + "\n\n" + _stored_line("observers", f"median over {load_source('observers')['seeds']} seeds")


def paper_closed_form_max() -> float:
    """The largest ``abs(sim - closed form)`` of the paper report's summary (m)."""
    return max(float(r[-1]) for r in table_rows(first_table(paper_section("Summary"))) if r[-1] != "n/a")


def _physics_rows(feedback: float) -> list[dict]:
    return load_source("physics")[f"feedback_{feedback:g}"]


def physics_gap_table() -> str:
    from flatrack.apps.physics_report import gap_table  # noqa: PLC0415

    return "\n".join(gap_table(_physics_rows(0.0))) + "\n\n" + _stored_line("physics", "feedback 0")


def physics_feedback_cases() -> str:
    from flatrack.apps.physics_report import _mm  # noqa: PLC0415

    lines = ["| case | robot | r error | MuJoCo steady [mm], feedback 0 | feedback 1 |", "|---|---|---|---|---|"]
    for r0, r1 in zip(_physics_rows(0.0), _physics_rows(1.0)):
        assert (r0["case"], r0["robot"], r0["radius_error"]) == (r1["case"], r1["robot"], r1["radius_error"])
        lines.append(f"| {r0['case']} {r0['title']} | {r0['robot']} | {r0['radius_error']:.0%} | "
                     f"{_mm(r0['mujoco']['steady_state_mean_error_m'])} | {_mm(r1['mujoco']['steady_state_mean_error_m'])} |")
    return "\n".join(lines) + "\n\n" + _stored_line("physics", "feedback 0 and 1")


def physics_choices_table(name: str) -> str:
    return "\n".join(load_source("physics_choices")["tables"][name]) + "\n\n" + _stored_line(
        "physics_choices", "scripts/physics_choices.py")


def bench_mujoco_speed() -> str:
    m = load_source("bench")["mujoco"]
    med, lo, hi = m["closed_loop_real_time_factor"]
    return (f"`python bench/bench_mujoco.py` (recorded run, bench/README.md): the TurtleBot at a "
            f"{1000 * m['physics_step_s']:g} ms physics step with the controller at {m['control_rate_hz']:g} Hz, on "
            f"one core: {med:.1f}x real time (median of {m['repeats']}; range {lo:.1f}x to {hi:.1f}x) under a "
            f"load average of {m['load_average_at_start']:.1f}; the physics step itself "
            f"{m['physics_ms_per_simulated_s']:.1f} ms per simulated second.")


def bench_sweep_speed() -> str:
    sp = load_source("bench")["speed"]
    sw, ph = sp["sweep"], sp["sweep"]["phases_in_process"]
    w = sw["cli_wall_s"]
    return (f"Recorded run of `bench/bench_speed.py` ({sp['date_utc']}; bench/README.md, section 4), a fresh "
            f"process with `-q`: **{w['median']:.2f} s wall** (median of {w['repeats']}, [{w['min']:.2f}, "
            f"{w['max']:.2f}]) for the 1 000 runs, including worker start-up, the consolidated table and the "
            f"summary plots; {sw['cli_wall_processes_s']:.1f} s with `--processes` (a Dask `LocalCluster` of 2 worker "
            f"processes; an empty cluster's start alone {sw['empty_cluster_process_s']['median']:.1f} s); "
            f"{sw['cli_wall_python_backend_s']:.1f} s with `--backend python`. In one process, after the imports: "
            f"sweep file {ph['load_sweep_s']:.3f} s; the runs {ph['workers_runs_writes_s']:.2f} s on two worker "
            f"threads ({ph['chunk_files']} chunk files written meanwhile); consolidation {ph['consolidate_s']:.2f} s; "
            f"summary (table and two figures) {ph['summary_close_s']:.1f} s.")


def readme_figures() -> str:
    """README.md's table of headline figures, from the recorded benchmark runs and the stored paper run."""
    b = load_source("bench")
    core, speed, cmp = b["core"], b["speed"], b["compare"]
    step, floor = core["step"]["ftk_step_ns"]["median"], core["step"]["inline_floor_ns"]["median"]
    c4 = core["case4"]["runs"][core["case4"]["target_refers_to"]]["speedup_vs_python_control"]
    batch = next(r for r in core["batch"]["runs"] if r["robots"] == 100_000 and r["threads"] > 1)
    sweep = speed["sweep"]
    per = cmp["compute_per_step"]
    trackers = [per[c]["p50_us"] for c in ("kanayama", "ramsete", "ltv_lqr", "pure_pursuit")]
    accept = table_rows(first_table(paper_section("Acceptance figures")))[0]
    rows = [
        ("paper cases 1-6, simulated vs closed-form error",
         f"max abs difference {paper_closed_form_max():.0e} m (tolerance 1e-8 m)",
         f"`flatrack paper --out out/paper` (the whole report with the sensor, robust-loop and physics sections: "
         f"{speed['paper']['wall_s']['median']:.1f} s wall, median of {speed['paper']['wall_s']['repeats']}, "
         f"sections side by side; bench/README.md)"),
        ("synthesis of the differential-drive controller (example 1)",
         f"{b['synthesis']['synthesis_median_s']:.2f} s median", "`python bench/bench_synthesis.py`"),
        ("C controller step", f"{step:.1f} ns (inline floor {floor:.1f} ns)", "`make bench`"),
        ("paper case 4, C sampled 1 kHz vs python-control `input_output_response` at equal or better accuracy",
         f"{c4:.0f}x faster", "`make bench`"),
        (f"batch of 100 000 robots, {batch['threads']} threads", f"{batch['robot_steps_per_s']:.1e}".replace("e+0", "e") + " robot-steps/s",
         "`make bench`"),
        ("TurtleBot3 on MuJoCo, 1 ms physics, controller at 100 Hz, one core",
         f"{b['mujoco']['closed_loop_real_time_factor'][0]:.1f}x real time", "`python bench/bench_mujoco.py`"),
        ("1 000-run sensor-based circle sweep",
         f"{sweep['cli_wall_s']['median']:.2f} s wall on two local worker threads with the C sensor loop, start-up, "
         f"store and summary included ({sweep['cli_wall_processes_s']:.1f} s on a Dask `LocalCluster` of worker "
         f"processes, `--processes`; {sweep['cli_wall_python_backend_s']:.0f} s with the Python loop)",
         "`flatrack sweep src/flatrack/scenarios/sensing/sweep_circle_1000.toml --out out/sweep_1000`"),
        ("5 m/s circle, paper sensors, wheel radius +5 %: steady-state error with the disturbance observer (PD alone)",
         f"{accept[2].split(' (')[0]} ({accept[1]})",
         "`flatrack paper --out out/paper` (section \"Robust outer loops\"; docs/robust.md)"),
        ("flat MPC, OSQP solve for a 20-step horizon (median)", f"{1000 * b['flat_mpc']['solve_median_s'][0]:.2f} ms",
         "`.venv/bin/python bench/bench_flat_mpc.py`"),
        (f"controller comparison, paper's six cases x 9 controllers ({cmp['runs']} runs, local Dask cluster)",
         f"{cmp['wall_s']:.0f} s wall (target {cmp['target_wall_s']:.0f} s); per step: flatness "
         f"{per['flatness']['p50_us']:.0f} us, closed-form pose trackers {min(trackers):.0f}-{max(trackers):.0f} us, "
         f"NMPC {per['nmpc']['p50_us'] / 1000:.2f} ms, MPPI {per['mppi']['p50_us'] / 1000:.1f} ms",
         "`flatrack compare paper --out out/compare_paper`, `python bench/bench_compare.py`"),
    ]
    lines = ["| what | figure | command |", "|---|---|---|"] + [f"| {a} | {f} | {c} |" for a, f, c in rows]
    dates = sorted({str(b[k].get("date_utc", "")) for k in ("core", "speed", "compare", "flat_mpc", "synthesis")})
    lines += ["", f"The recorded benchmark runs of `bench/results.json` ({dates[0][:10]} to {dates[-1][:10]}) and "
                  f"the stored run `docs/results/paper.json` ({load_source('paper')['date_utc'][:10]})."]
    return "\n".join(lines)


def _pareto_points(scenario: str) -> dict:
    """The stored gain points of one scenario as :func:`flatrack.apps.compare_report.pareto_points` gives them."""
    import pandas as pd  # noqa: PLC0415

    stored = load_source("pareto")["points"][scenario]
    return {fam: pd.DataFrame(recs).set_index("scale").sort_index() for fam, recs in stored.items()}


def _pareto_fronts(scenario: str, cost: str) -> dict:
    """Family -> its front's (cost, RMS error) points on ``scenario`` (compare_report.fronts)."""
    from flatrack.apps.compare_report import fronts  # noqa: PLC0415

    return {f: list(zip(p[cost], p["rms_error_m"])) for f, p in fronts(_pareto_points(scenario), cost).items()}


def pareto_stored_run() -> str:
    s = load_source("pareto")
    m, fam = s["machine"], s["family"]
    left = f"; left out: {', '.join(s['left_out'])} (`--pareto-all` adds them)" if s["left_out"] else ""
    return (f"Stored run: `docs/results/pareto.json`, {s['date_utc']}, {m['cpu']} ({m['cores']} cores), Python "
            f"{m['python']}; `{s['generated_by']}`: suite `{s['suite']}`, backend {s['backend']}, controllers "
            f"{', '.join(s['controllers'])}{left}; {fam['points']} gain scalings of each from {fmt(fam['min_scale'])} "
            f"to {fmt(fam['max_scale'])}; {s['runs']} runs ({s['failed_runs']} failed), {s['wall_s']:.0f} s wall.")


def pareto_where(axis: int) -> str:
    """Who reaches the lowest RMS error at each cost level of :data:`PARETO_AXES` ``[axis]``, per scenario."""
    from flatrack.apps.compare_report import PARETO_AXES, lowest_error_segments  # noqa: PLC0415

    cost, name, unit = PARETO_AXES[axis]
    lines = [f"| scenario | {name} [{unit}] | lowest RMS error | its RMS [m] |", "|---|---|---|---|"]
    for scen in load_source("pareto")["scenarios"]:
        for k, (lo, hi, fam, e0, e1) in enumerate(lowest_error_segments(_pareto_fronts(scen, cost))):
            span = f"{fmt(lo)} to {fmt(hi)}" if math.isfinite(hi) else f"{fmt(lo)} and above"
            err = fmt(e0) if e0 == e1 else f"{fmt(e0)} to {fmt(e1)}"
            lines.append(f"| {scen if k == 0 else ''} | {span} | **{fam}** | {err} |")
    return "\n".join(lines)


def pareto_dominance() -> str:
    """Per scenario, which controllers' fronts dominate which, against each cost."""
    from flatrack.apps.compare_report import PARETO_AXES, dominates  # noqa: PLC0415

    heads = [f"against {name}" for _, name, _ in PARETO_AXES]
    lines = ["| scenario | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for scen in load_source("pareto")["scenarios"]:
        cells = []
        for cost, _, _ in PARETO_AXES:
            fr = _pareto_fronts(scen, cost)
            parts = []
            for a in fr:
                beaten = [b for b in fr if b != a and dominates(fr[a], fr[b])]
                if beaten:
                    parts.append(f"{a} > {', '.join(beaten)}")
            cells.append("; ".join(parts) or "none")
        lines.append(f"| {scen} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pareto_leaders(cost: str) -> dict:
    """Per family: the scenarios where it leads the least-cost band, the highest-cost band, and any band."""
    from flatrack.apps.compare_report import lowest_error_segments  # noqa: PLC0415

    s = load_source("pareto")
    out = {f: {"cheapest": [], "most accurate": [], "somewhere": []} for f in s["controllers"]}
    for scen in s["scenarios"]:
        segs = lowest_error_segments(_pareto_fronts(scen, cost))
        if not segs:
            continue
        out[segs[0][2]]["cheapest"].append(scen)
        out[segs[-1][2]]["most accurate"].append(scen)
        for fam in dict.fromkeys(seg[2] for seg in segs):
            out[fam]["somewhere"].append(scen)
    return out


def pareto_summary() -> str:
    """Per controller, in how many scenarios it has the lowest error at the least and at the most correction effort."""
    from flatrack.apps.compare_report import PARETO_AXES  # noqa: PLC0415

    cost = PARETO_AXES[0][0]
    n = len(load_source("pareto")["scenarios"])
    lines = [f"| controller | lowest error at the least correction effort (of {n}) | at the most (of {n}) | "
             f"at some effort level (of {n}) |", "|---|---|---|---|"]
    for fam, r in pareto_leaders(cost).items():
        lines.append(f"| {fam} | {len(r['cheapest'])} | {len(r['most accurate'])} | {len(r['somewhere'])} |")
    return "\n".join(lines)


def pareto_figures() -> list[Path]:
    """docs/img/pareto_<scenario>.png for each stored scenario, from the stored points, as a small palette PNG."""
    from PIL import Image  # noqa: PLC0415  (matplotlib's own dependency)

    from flatrack.apps.compare_report import _slug, plot_pareto  # noqa: PLC0415

    s = load_source("pareto")
    written = []
    for scen in s["scenarios"]:
        path = PARETO_IMG / f"pareto_{_slug(scen)}.png"
        plot_pareto(scen, _pareto_points(scen), path, {f: 1.0 for f in s["controllers"]})
        Image.open(path).convert("RGB").quantize(colors=PARETO_IMG_COLORS).save(path, optimize=True)
        written.append(path)
    return written


@dataclass(frozen=True)
class Block:
    """A generated block: the doc it lives in, the stored run it reads and how it is rendered."""

    doc: str
    source: str
    render: Callable[[], str]


BLOCKS: dict[str, Block] = {
    "compare-stored-run": Block("docs/compare.md", "compare", compare_stored_run),
    "compare-paper-rms": Block("docs/compare.md", "compare", lambda: compare_table("paper", "rms_error_m")),
    "compare-stress-rms": Block("docs/compare.md", "compare", lambda: compare_table("stress", "rms_error_m")),
    "compare-paper-steady": Block("docs/compare.md", "compare",
                                  lambda: compare_table("paper", "steady_state_mean_error_m")),
    "compare-stress-steady": Block("docs/compare.md", "compare",
                                   lambda: compare_table("stress", "steady_state_mean_error_m")),
    "compare-paper-effort": Block("docs/compare.md", "compare", lambda: compare_table("paper", "effort_m2_s3")),
    "compare-stress-effort": Block("docs/compare.md", "compare", lambda: compare_table("stress", "effort_m2_s3")),
    "compare-turtlebot3-rms": Block("docs/compare.md", "compare", lambda: compare_table("turtlebot3", "rms_error_m")),
    "compare-paper-correction": Block("docs/compare.md", "compare",
                                      lambda: compare_table("paper", "correction_effort_m2_s3")),
    "compare-stress-correction": Block("docs/compare.md", "compare",
                                       lambda: compare_table("stress", "correction_effort_m2_s3")),
    "compare-turtlebot3-correction": Block("docs/compare.md", "compare",
                                           lambda: compare_table("turtlebot3", "correction_effort_m2_s3")),
    "compare-paper-limits": Block("docs/compare.md", "compare", lambda: compare_limits_table("paper")),
    "compare-stress-limits": Block("docs/compare.md", "compare", lambda: compare_limits_table("stress")),
    "compare-turtlebot3-limits": Block("docs/compare.md", "compare", lambda: compare_limits_table("turtlebot3")),
    "compare-turtlebot3-where": Block("docs/compare.md", "compare", lambda: compare_where("turtlebot3")),
    "compare-correction-summary": Block("docs/compare.md", "compare", compare_correction_summary),
    "compare-failures": Block("docs/compare.md", "compare",
                              lambda: "\n\n".join(f"`{s}`:\n\n{compare_failures(s)}" for s in COMPARE_SUITES)),
    "compare-chaotic": Block("docs/compare.md", "compare", compare_chaotic),
    "compare-paper-where": Block("docs/compare.md", "compare", lambda: compare_where("paper")),
    "compare-stress-where": Block("docs/compare.md", "compare", lambda: compare_where("stress")),
    "compare-effort-summary": Block("docs/compare.md", "compare", compare_effort_summary),
    "robust-acceptance": Block("docs/robust.md", "paper", robust_acceptance),
    "robust-observers": Block("docs/robust.md", "observers", robust_observers),
    "robust-mpc": Block("docs/robust.md", "paper", robust_mpc),
    "robust-calibration": Block("docs/robust.md", "paper", robust_calibration),
    "physics-choices-variants": Block("docs/physics.md", "physics_choices",
                                      lambda: physics_choices_table("variants")),
    "physics-choices-feedback": Block("docs/physics.md", "physics_choices",
                                      lambda: physics_choices_table("feedback")),
    "physics-feedback-cases": Block("docs/physics.md", "physics", physics_feedback_cases),
    "physics-gap": Block("docs/physics.md", "physics", physics_gap_table),
    "bench-mujoco-speed": Block("docs/physics.md", "bench", bench_mujoco_speed),
    "bench-sweep-speed": Block("docs/sweeps.md", "bench", bench_sweep_speed),
    "readme-figures": Block("README.md", "bench", readme_figures),
    "bench-compare-compute": Block("docs/compare.md", "bench", bench_compare_compute),
    "pareto-stored-run": Block("docs/compare.md", "pareto", pareto_stored_run),
    "pareto-summary": Block("docs/compare.md", "pareto", pareto_summary),
    "pareto-effort-where": Block("docs/compare.md", "pareto", lambda: pareto_where(0)),
    "pareto-peak-where": Block("docs/compare.md", "pareto", lambda: pareto_where(1)),
    "pareto-dominance": Block("docs/compare.md", "pareto", pareto_dominance),
}


# ----------------------------------------------------------------------------- docs


def _begin(name: str) -> str:
    return f"<!-- BEGIN GENERATED {name} (python scripts/update_docs.py) -->\n"


def render_doc(path: Path, text: str) -> tuple[str, list[str]]:
    """The doc with every block re-rendered, and the problems (unknown or malformed markers)."""
    rel = path.relative_to(ROOT).as_posix()
    problems, seen = [], set()

    def sub(m: re.Match) -> str:
        name = m["name"]
        seen.add(name)
        block = BLOCKS.get(name)
        if block is None:
            problems.append(f"{rel}: unknown block {name}")
            return m[0]
        if block.doc != rel:
            problems.append(f"{rel}: block {name} belongs to {block.doc}")
            return m[0]
        return _begin(name) + block.render().rstrip("\n") + "\n" + f"<!-- END GENERATED {name} -->"

    new = MARKER.sub(sub, text)
    names = [m["name"] for m in ANY_MARKER.finditer(text)]
    for name in set(names):
        if names.count(name) != 2 or name not in seen:
            problems.append(f"{rel}: block {name}: needs exactly one BEGIN and one END marker, in that order")
    for name, block in BLOCKS.items():
        if block.doc == rel and name not in seen:
            problems.append(f"{rel}: block {name} is missing")
    return new, problems


def docs() -> list[Path]:
    return sorted({ROOT / b.doc for b in BLOCKS.values()})


def check() -> list[str]:
    """Problems: blocks that differ from what their stored run renders, unknown or missing blocks."""
    problems = []
    for path in docs():
        text = path.read_text()
        new, found = render_doc(path, text)
        problems += found
        if new != text:
            old_blocks = {m["name"]: m[0] for m in MARKER.finditer(text)}
            for m in MARKER.finditer(new):
                if old_blocks.get(m["name"]) != m[0]:
                    problems.append(f"{path.relative_to(ROOT)}: block {m['name']} is not what its stored run "
                                    f"renders; run python scripts/update_docs.py")
    return problems


def write() -> list[str]:
    problems = []
    for path in docs():
        text = path.read_text()
        new, found = render_doc(path, text)
        problems += found
        if new != text and not found:
            path.write_text(new)
            print(f"wrote {path.relative_to(ROOT)}")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a generated block differs")
    parser.add_argument("--run", choices=sorted(SOURCES), action="append", default=[],
                        help="rerun a stored run first (docs/results/SOURCE.json)")
    parser.add_argument("--workers", type=int, default=None, help="local workers of the reruns (default: CPUs)")
    parser.add_argument("--pareto-all", action="store_true",
                        help=f"--run pareto: every built-in controller of the suite (also {', '.join(PARETO_LEFT_OUT)})")
    args = parser.parse_args(argv)
    for source in args.run:
        stored = (run_pareto(args.workers, args.pareto_all) if source == "pareto" else SOURCES[source](args.workers))
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / f"{source}.json").write_text(json.dumps(stored, indent=1, allow_nan=False) + "\n")
        print(f"wrote {(RESULTS / f'{source}.json').relative_to(ROOT)}")
        if source == "pareto":
            for path in pareto_figures():
                print(f"wrote {path.relative_to(ROOT)} ({path.stat().st_size // 1024} KiB)")
    problems = check() if args.check else write()
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
