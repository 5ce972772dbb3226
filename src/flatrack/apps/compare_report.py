"""The report of a controller comparison: tables, "who wins where, and why", figures.

Everything here is computed from the stored rows (``comparison.parquet``) and
time series (``series/<run_id>.npz``): over the seeds of a (scenario,
controller) pair each figure is the median, a failure counts if any seed
failed. The paragraphs name the winner of each figure among the controllers
that did not fail, and explain it by the numbers that differ (control effort,
time at a limit, time near the singular speed, compute per step).
"""

from __future__ import annotations

import math
import os
import zipfile
from pathlib import Path

import numpy as np

from flatrack.core.limits import STORE_FILE_MAX_BYTES
from flatrack.errors import ScenarioError
from flatrack.extras import require
from flatrack.safe_files import open_checked, write_text

pd = require("pandas", feature="a comparison report")

__all__ = ["aggregate", "scenario_paragraph", "write_report", "COLUMNS", "PAPER_METHOD", "PARETO_AXES",
           "pareto_points", "fronts", "lowest_error_segments", "dominates", "pareto_lines"]

#: (column, header, unit) of the per-scenario tables.
COLUMNS = (
    ("max_deviation_m", "max dev", "m"), ("settling_time_s", "settling", "s"),
    ("steady_state_mean_error_m", "steady state", "m"), ("rms_error_m", "RMS", "m"), ("iae_m_s", "IAE", "m s"),
    ("peak_radial_accel_m_s2", "peak radial acc", "m/s^2"), ("effort_m2_s3", "effort", "m^2/s^3"),
    ("correction_effort_m2_s3", "correction effort", "m^2/s^3"), ("time_saturated_s", "saturated", "s"),
)
#: (column, header) of the per-scenario table of the share of time at each limit (percent of the run).
LIMIT_COLUMNS = (("share_accel_limited", "a_max"), ("share_turn_rate_limited", "omega_max"),
                 ("share_speed_limited", "v bounds"), ("share_wheel_limited", "wheel_speed_max"))
#: Built-in name of the paper's method.
PAPER_METHOD = "flatness"
_NUMERIC = tuple(c for c, _, _ in COLUMNS) + tuple(c for c, _ in LIMIT_COLUMNS) + ("peak_accel_m_s2", "compute_p50_us", "compute_p99_us", "time_near_singular_s",
                                               "initial_error_m", "final_error_m", "settling_band_m")


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    x = float(x)
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def aggregate(table: pd.DataFrame, plan) -> dict:
    """Per scenario label, a DataFrame indexed by controller label (in the plan's order) of the medians.

    Columns: the numeric figures, ``runs``, ``errors`` (runs that raised), ``failed`` (runs that
    failed), ``failure`` (the reasons), ``error`` (the first error text), ``never_settles``.
    """
    out = {}
    order = [c.label for c in plan.controllers]
    for scen in plan.scenarios:
        rows = table[table["scenario"] == scen.label] if len(table) else table
        records = {}
        for label in order:
            group = rows[rows["controller"] == label] if len(rows) else rows
            ok = group[group["status"] == "ok"] if len(group) else group
            rec = {"runs": len(group), "errors": int((group["status"] != "ok").sum()) if len(group) else 0}
            for col in _NUMERIC:
                values = pd.to_numeric(ok[col], errors="coerce") if col in ok else pd.Series(dtype=float)
                rec[col] = float(np.nanmedian(values)) if values.notna().any() else math.nan
            # Columns exist only once a run finished: with every run raised there is no failure column.
            reasons = ok["failure"].fillna("") if "failure" in ok else pd.Series("", index=ok.index, dtype=object)
            failed = reasons[reasons != ""]
            rec["failed"] = len(failed)
            rec["failure"] = ",".join(sorted({r for f in failed for r in str(f).split(",") if r}))
            details = ok.loc[failed.index, "failure_detail"].dropna() if "failure_detail" in ok else ()
            rec["failure_detail"] = str(details.iloc[0]) if len(details) else ""
            settling = pd.to_numeric(ok["settling_time_s"], errors="coerce") if "settling_time_s" in ok else None
            rec["never_settles"] = settling is not None and bool(len(ok)) and bool(settling.isna().any())
            rec["error"] = str(group.loc[group["status"] != "ok", "error"].iloc[0]) if rec["errors"] else ""
            records[label] = rec
        out[scen.label] = pd.DataFrame.from_dict(records, orient="index")
    return out


def _table(agg: pd.DataFrame) -> list[str]:
    head = ["controller"] + [f"{h} [{u}]" for _, h, u in COLUMNS] + ["failure", "compute p50 / p99 [us]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, rec in agg.iterrows():
        if rec["runs"] == 0:
            lines.append(f"| {label} |" + " (not run) |" * (len(head) - 1))
            continue
        if rec["errors"] == rec["runs"]:
            lines.append(f"| {label} |" + " |" * (len(head) - 2) + f" error: {rec['error'][:80]} |")
            continue
        cells = [label]
        for col, _, _ in COLUMNS:
            cells.append("never" if col == "settling_time_s" and rec["never_settles"] else _fmt(rec[col]))
        fail = rec["failure"] + (f" ({rec['failed']}/{rec['runs']})" if rec["runs"] > 1 and rec["failed"] else "")
        cells.append(fail or "no")
        cells.append(f"{_fmt(rec['compute_p50_us'])} / {_fmt(rec['compute_p99_us'])}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _limit_table(agg: pd.DataFrame) -> list[str]:
    """Share of the run's time (%) each controller's commands spent at each limit."""
    head = ["controller"] + [f"at {h} [%]" for _, h in LIMIT_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, rec in agg.iterrows():
        if rec["runs"] == 0 or rec["errors"] == rec["runs"]:
            continue
        lines.append("| " + " | ".join([str(label)] + [_fmt(100.0 * rec[c]) for c, _ in LIMIT_COLUMNS]) + " |")
    return lines


def _best(agg: pd.DataFrame, col: str, exclude_never: bool = False):
    """(label, value) of the smallest finite value among controllers that did not fail, or None."""
    pool = agg[(agg["failed"] == 0) & (agg["errors"] < agg["runs"])]
    if exclude_never:
        pool = pool[~pool["never_settles"]]
    values = pool[col].dropna()
    if not len(values):
        return None
    ranked = values.sort_values(kind="stable")
    return ranked.index[0], float(ranked.iloc[0]), ranked


def _why_winner(agg: pd.DataFrame, label: str) -> str:
    """What the numbers say about the most accurate controller's advantage."""
    rec = agg.loc[label]
    pool = agg[agg["failed"] == 0]
    parts = []
    effort = pool["effort_m2_s3"].dropna()
    if len(effort) > 1 and math.isfinite(rec["effort_m2_s3"]) and effort.median() > 0:
        ratio = rec["effort_m2_s3"] / effort.median()
        parts.append(f"at {_fmt(ratio, 3)}x the median control effort of the controllers that did not fail")
    radial = pool["peak_radial_accel_m_s2"].dropna()
    if len(radial) > 1 and rec["peak_radial_accel_m_s2"] >= radial.max() * (1 - 1e-9):
        parts.append(f"with the highest peak radial acceleration ({_fmt(rec['peak_radial_accel_m_s2'])} m/s^2)")
    if rec["time_saturated_s"] > 0:
        parts.append(f"{_fmt(rec['time_saturated_s'])} s at a limit")
    return ", ".join(parts)


def _paper_variant(agg: pd.DataFrame, paper_labels) -> str | None:
    """The best of the flatness tracker's variants here: lowest RMS among those that did not fail."""
    labels = [lab for lab in paper_labels if lab in agg.index and agg.loc[lab, "runs"]]
    if not labels:
        return None
    ok = [lab for lab in labels if not agg.loc[lab, "failed"] and math.isfinite(agg.loc[lab, "rms_error_m"])]
    return min(ok, key=lambda lab: agg.loc[lab, "rms_error_m"]) if ok else labels[0]


def _paper_method(agg: pd.DataFrame, ranked, paper_labels) -> str:
    """A sentence on the flatness tracker's (best variant's) rank and what the numbers say about it."""
    lab = _paper_variant(agg, paper_labels)
    if lab is None or ranked is None:
        return ""
    rec = agg.loc[lab]
    if rec["failed"]:
        return (f"The paper's flatness tracker ({lab}) failed here ({rec['failure']}; max error "
                f"{_fmt(rec['max_deviation_m'])} m from {_fmt(rec['initial_error_m'])} m).")
    if lab not in ranked.index:
        return ""
    rank, best = list(ranked.index).index(lab) + 1, float(ranked.iloc[0])
    which = "its best variant here, " if len(paper_labels) > 1 else ""
    text = f"The paper's flatness tracker ({which}{lab}) ranks {rank} of {len(ranked)} on RMS error"
    text += "." if rank == 1 else f" ({_fmt(rec['rms_error_m'] / best, 3)}x the best)."
    notes = []
    if rec["time_near_singular_s"] > 0:
        notes.append(f"its speed state was within eps of 0 for {_fmt(rec['time_near_singular_s'])} s")
    if rec["time_saturated_s"] > 0:
        notes.append(f"it spent {_fmt(rec['time_saturated_s'])} s at a limit")
    if rank > 1:
        winner = agg.loc[ranked.index[0]]
        if math.isfinite(winner["settling_time_s"]) and math.isfinite(rec["settling_time_s"]) \
                and rec["settling_time_s"] > 1.5 * winner["settling_time_s"]:
            notes.append(f"it settles in {_fmt(rec['settling_time_s'])} s against {_fmt(winner['settling_time_s'])} s "
                         f"for {ranked.index[0]} (its error decays at the rate its gains fix)")
        elif rec["never_settles"]:
            notes.append("it does not settle within the band")
    return text + (" " + "; ".join(notes).capitalize() + "." if notes else "")


def scenario_paragraph(agg: pd.DataFrame, band: float, paper_labels=()) -> str:
    """The "who wins where, and why" paragraph of one scenario, from its aggregated figures.

    ``paper_labels``: the labels of the flatness tracker's variants (the paper's method).
    """
    ranked_rms = _best(agg, "rms_error_m")
    sentences = []
    if ranked_rms is None:
        return " ".join(["Every controller failed or raised here."] + _failure_sentences(agg))
    label, value, ranked = ranked_rms
    text = f"Most accurate: **{label}** (RMS {_fmt(value)} m"
    if len(ranked) > 1:
        text += f"; next {ranked.index[1]}, {_fmt(float(ranked.iloc[1]))} m"
    why = _why_winner(agg, label)
    sentences.append(text + ")" + (f", {why}." if why else "."))
    settle = _best(agg, "settling_time_s", exclude_never=True)
    if settle is None:
        sentences.append(f"No controller stays within {_fmt(band)} m.")
    else:
        sentences.append(f"First to stay within {_fmt(band)} m: {settle[0]} ({_fmt(settle[1])} s).")
    steady = _best(agg, "steady_state_mean_error_m")
    if steady and steady[0] != label:
        sentences.append(f"Smallest steady-state error: {steady[0]} ({_fmt(steady[1])} m).")
    gentle = _best(agg, "effort_m2_s3")
    if gentle and gentle[0] != label:
        rec = agg.loc[gentle[0]]
        sentences.append(f"Least control effort: {gentle[0]} ({_fmt(gentle[1])} m^2/s^3, peak radial acceleration "
                         f"{_fmt(rec['peak_radial_accel_m_s2'])} m/s^2, RMS {_fmt(rec['rms_error_m'])} m).")
    corr = _best(agg, "correction_effort_m2_s3") if "correction_effort_m2_s3" in agg else None
    if corr and corr[0] != label:
        rec = agg.loc[corr[0]]
        sentences.append(f"Least correction effort (beyond the reference's own acceleration): {corr[0]} "
                         f"({_fmt(corr[1])} m^2/s^3, RMS {_fmt(rec['rms_error_m'])} m).")
    sentences += _failure_sentences(agg)
    sentences.append(_paper_method(agg, ranked, list(paper_labels)))
    cost = agg["compute_p50_us"].dropna()
    if len(cost) > 1:
        hi = cost.idxmax()
        sentences.append(f"Compute per step: {cost.idxmin()} is cheapest ({_fmt(cost.min())} us median), "
                         f"{hi} the most expensive ({_fmt(cost.max())} us, p99 {_fmt(agg.loc[hi, 'compute_p99_us'])} us).")
    return " ".join(s for s in sentences if s)


def _failure_sentences(agg: pd.DataFrame) -> list[str]:
    """One sentence per controller that failed (why, with its figures or its non-finite command) or raised."""
    sentences = []
    for lab, rec in agg[agg["failed"] > 0].iterrows():
        if rec.get("failure_detail"):         # a controller's non-finite command: where and what
            sentences.append(f"{lab} failed ({rec['failure']}: {rec['failure_detail'][:160]}).")
            continue
        sentences.append(f"{lab} failed ({rec['failure']}: max error {_fmt(rec['max_deviation_m'])} m from "
                         f"{_fmt(rec['initial_error_m'])} m at the start).")
    for lab, rec in agg[agg["errors"] > 0].iterrows():
        sentences.append(f"{lab} raised in {rec['errors']} of {rec['runs']} runs: {rec['error'][:120]}.")
    return sentences


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").lower()[:60] or "scenario"


def _paper_labels(plan) -> list[str]:
    """Labels of the flatness tracker's variants in the comparison."""
    return [c.label for c in plan.controllers if c.name == PAPER_METHOD]


def overall_lines(plan, aggs: dict) -> list[str]:
    """The all-scenarios RMS table and where the paper's method wins and loses, with the numbers."""
    labels = [c.label for c in plan.controllers]
    head = ["controller"] + [s.label for s in plan.scenarios] + ["best RMS in"]
    lines = ["## All scenarios: RMS error [m]", "", "(x: failed, e: raised)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    winners = {s: (_best(a, "rms_error_m") or (None,))[0] for s, a in aggs.items()}
    for lab in labels:
        cells = [lab]
        for scen in plan.scenarios:
            rec = aggs[scen.label].loc[lab]
            mark = " x" if rec["failed"] else (" e" if rec["errors"] else "")
            cells.append(_fmt(rec["rms_error_m"]) + mark)
        cells.append(str(sum(1 for w in winners.values() if w == lab)))
        lines.append("| " + " | ".join(cells) + " |")
    papers = _paper_labels(plan)
    if not papers:
        return lines + [""]
    loses, wins = [], []
    for scen in plan.scenarios:
        agg = aggs[scen.label]
        best = _best(agg, "rms_error_m")
        paper = _paper_variant(agg, papers)
        if best is None or paper is None:
            continue
        rec = agg.loc[paper]
        if rec["failed"]:
            loses.append(f"- {scen.label}: {paper} failed ({rec['failure']}); best {best[0]}, RMS {_fmt(best[1])} m.")
        elif best[0] == paper:
            second = best[2]
            tail = (f" ({_fmt(float(second.iloc[1]) / best[1], 3)}x lower than the next, {second.index[1]})"
                    if len(second) > 1 else "")
            wins.append(f"- {scen.label}: {paper}, RMS {_fmt(best[1])} m{tail}.")
        else:
            win = agg.loc[best[0]]
            loses.append(f"- {scen.label}: {best[0]} RMS {_fmt(best[1])} m against {_fmt(rec['rms_error_m'])} m for "
                         f"{paper} ({_fmt(rec['rms_error_m'] / best[1], 3)}x); steady state "
                         f"{_fmt(win['steady_state_mean_error_m'])} m against {_fmt(rec['steady_state_mean_error_m'])} m; "
                         f"effort {_fmt(win['effort_m2_s3'])} against {_fmt(rec['effort_m2_s3'])} m^2/s^3.")
    name = "its best variant of " + ", ".join(papers) if len(papers) > 1 else papers[0]
    lines += ["", f"### Where the paper's method ({name}) loses", ""] + (loses or ["- nowhere in this comparison."])
    lines += ["", "### Where it is the most accurate", ""] + (wins or ["- nowhere in this comparison."])
    return lines + [""]


def _series_for(table: pd.DataFrame, plan, scenario: str, out: Path) -> dict:
    """Controller label -> time series of its first-seed run (those stored)."""
    rows = table[(table["scenario"] == scenario) & (table["status"] == "ok") & (table["seed"] == plan.seeds[0])]
    found = {}
    for c in plan.controllers:
        match = rows[rows["controller"] == c.label]
        path = out / "series" / f"{match['run_id'].iloc[0]}.npz" if len(match) else None
        if path is not None and os.path.lexists(path):
            found_series = _read_series(path)
            if found_series is not None:
                found[c.label] = found_series
    return found


def _read_series(path: Path) -> dict | None:
    """The arrays of a stored series file; None when it is not a regular file within the cap or unreadable."""
    try:
        with open_checked(path, STORE_FILE_MAX_BYTES, follow_symlinks=False) as fh, \
                np.load(fh, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (ScenarioError, OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None           # a damaged or planted file only loses that controller's curve


def _limits(series: dict, keep, key: str):
    """Axis limits covering the series of the controllers in ``keep`` (those that did not fail), or None."""
    values = [s[key] for name, s in series.items() if name in keep and np.all(np.isfinite(s[key]))]
    if not values:
        return None
    lo, hi = min(float(np.min(v)) for v in values), max(float(np.max(v)) for v in values)
    pad = 0.08 * max(hi - lo, 1e-6)
    return lo - pad, hi + pad


def plot_scenario(label: str, series: dict, path: Path, failed=()) -> Path | None:
    """Overlay of the controllers' paths, error norms (log scale) and commands (v, omega) against time.

    The axes are scaled to the controllers that did not fail (a failed one may leave the panel).
    """
    if not series:
        return None
    matplotlib = require("matplotlib", feature="a figure")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from flatrack.apps.plotting import plain_text, save_figure  # noqa: PLC0415

    fig, axes = plt.subplots(2, 2, figsize=(11.0, 8.0))
    (ax_p, ax_e), (ax_v, ax_w) = axes
    colors = plt.get_cmap("tab10").colors
    first = next(iter(series.values()))
    ax_p.plot(first["x_ref"], first["y_ref"], "k--", lw=1.2, label="reference")
    for (name, s), color in zip(series.items(), colors):
        err = np.hypot(s["x"] - s["x_ref"], s["y"] - s["y_ref"])
        ax_p.plot(s["x"], s["y"], color=color, lw=1.2, label=plain_text(name))
        ax_e.semilogy(s["t"], np.maximum(err, 1e-9), color=color, lw=1.0, label=plain_text(name))
        ax_v.plot(s["t"], s["v"], color=color, lw=1.0)
        ax_w.plot(s["t"], s["omega"], color=color, lw=1.0)
    keep = [name for name in series if name not in failed]
    for ax, key in ((ax_v, "v"), (ax_w, "omega")):
        lim = _limits(series, keep, key)
        if lim is not None:
            ax.set_ylim(*lim)
    xs, ys = _limits(series, keep, "x"), _limits(series, keep, "y")
    if xs is not None and ys is not None:
        ax_p.set_xlim(*xs)
        ax_p.set_ylim(*ys)
    ax_p.set_aspect("equal", adjustable="box")
    for ax, xl, yl, title in ((ax_p, "x [m]", "y [m]", "path"), (ax_e, "t [s]", "|p - p_r| [m]", "error norm"),
                              (ax_v, "t [s]", "v [m/s]", "speed command"),
                              (ax_w, "t [s]", "omega [rad/s]", "turn-rate command")):
        ax.set_xlabel(plain_text(xl))
        ax.set_ylabel(plain_text(yl))
        ax.set_title(plain_text(title), fontsize=9)
        ax.grid(True, alpha=0.3)
    ax_p.legend(fontsize=7, loc="best")
    fig.suptitle(plain_text(label), fontsize=10)
    return save_figure(fig, path)


def plot_summary(plan, aggs: dict, path: Path) -> Path | None:
    """RMS error per scenario and controller (log scale; hatched: failed)."""
    matplotlib = require("matplotlib", feature="a figure")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from flatrack.apps.plotting import plain_text, save_figure  # noqa: PLC0415

    labels = [c.label for c in plan.controllers]
    n_s, n_c = len(plan.scenarios), len(labels)
    fig, ax = plt.subplots(figsize=(max(7.0, 1.6 * n_s + 3.5), 4.2))
    width = 0.8 / n_c
    colors = plt.get_cmap("tab10").colors
    for j, lab in enumerate(labels):
        values = [aggs[s.label].loc[lab, "rms_error_m"] for s in plan.scenarios]
        failed = [aggs[s.label].loc[lab, "failed"] > 0 for s in plan.scenarios]
        xs = np.arange(n_s) + (j - (n_c - 1) / 2) * width
        bars = ax.bar(xs, np.nan_to_num(values, nan=0.0), width, color=colors[j % 10], label=plain_text(lab))
        for bar, bad in zip(bars, failed):
            if bad:
                bar.set_hatch("xx")
                bar.set_alpha(0.5)
    rms = np.array([[aggs[s.label].loc[lab, "rms_error_m"] for s in plan.scenarios] for lab in labels], float)
    if np.any(np.isfinite(rms) & (rms > 0)):          # every run raised: no bar to put on a log scale
        ax.set_yscale("log")
    ax.set_xticks(np.arange(n_s))
    ax.set_xticklabels([plain_text(s.label) for s in plan.scenarios], fontsize=7, rotation=15, ha="right")
    ax.set_ylabel("RMS error [m]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(plain_text(f"{plan.name}: RMS tracking error (hatched: failed)"), fontsize=9)
    return save_figure(fig, path)


def _setup_lines(plan, table: pd.DataFrame) -> list[str]:
    ok = table[table["status"] == "ok"] if len(table) else table
    period = {s: _fmt(1.0 / float(ok.loc[ok["scenario"] == s, "loop_period_s"].iloc[0]))
              for s in ok["scenario"].unique()} if len(ok) else {}
    lines = [f"# Controller comparison: {plan.name}", ""]
    if plan.description:
        lines += [plan.description, ""]
    lines += [f"{len(plan.scenarios)} scenarios x {len(plan.controllers)} controllers x {len(plan.seeds)} seeds "
              f"({len(table)} runs stored; {int((table['status'] != 'ok').sum()) if len(table) else 0} raised). "
              "Every controller runs on the same plant, sensors, limits and reference; each figure is the median "
              "over the seeds. Failure: non-finite outputs, *diverged* (the final error exceeds both its initial "
              f"value and {_fmt(plan.lost_m)} m) or *lost* (the steady-state mean error exceeds "
              f"{_fmt(plan.lost_m)} m: it did not come back). Effort: the integral of the robot's squared acceleration from its "
              "commands, (dv/dt)^2 + (v omega)^2; correction effort: the same integral of the commanded acceleration "
              "minus the reference's own, |a_cmd - p_r''|^2 (world frame), which is what the feedback adds and so "
              "separates the controllers where the reference's acceleration dominates the first. Compute: wall time of one controller step in this Python "
              "process (percentiles over the run's steps).", ""]
    if getattr(plan, "backend", "python") == "c" and len(table):
        lines += [f"Backend c: {c_runs(table)} of {len(table)} runs ran in C (compute there: the C run's wall time / steps), "
                  "the rest in Python.", ""]
    if period:
        lines += ["Loop rates: " + "; ".join(f"{s}: {r} Hz" for s, r in period.items()) + ".", ""]
    return lines


def c_runs(table) -> int:
    """How many runs of a comparison table ran in C (its ``backend`` column)."""
    return int((table["backend"] == "c").sum()) if "backend" in getattr(table, "columns", ()) else 0


# --------------------------------------------------------------------------- the Pareto mode

#: (cost column, name, unit) of the Pareto fronts; the error is always the RMS error (m).
PARETO_AXES = (("correction_effort_m2_s3", "correction effort", "m^2/s^3"),
               ("peak_accel_m_s2", "peak acceleration", "m/s^2"))


def pareto_points(table: pd.DataFrame, scenario: str) -> dict:
    """Per controller family, its gain points on ``scenario``: a DataFrame indexed by scale (ascending).

    Columns: ``rms_error_m`` and the :data:`PARETO_AXES` costs (medians over the seeds), ``failed``
    (a seed failed or raised). Families are the default-gain labels (rows without ``family``, as
    stored before the Pareto mode, are their own family at scale 1).
    """
    rows = table[table["scenario"] == scenario] if len(table) else table
    if not len(rows):
        return {}
    family = rows["family"].fillna(rows["controller"]) if "family" in rows else rows["controller"]
    scale = pd.to_numeric(rows["scale"], errors="coerce").fillna(1.0) if "scale" in rows else 1.0
    rows = rows.assign(_family=family, _scale=scale)
    out = {}
    for fam, group in rows.groupby("_family", sort=False):
        recs = {}
        for sc, g in group.groupby("_scale"):
            ok = g[g["status"] == "ok"]
            rec = {}
            for col in ("rms_error_m",) + tuple(c for c, _, _ in PARETO_AXES):
                values = pd.to_numeric(ok[col], errors="coerce") if col in ok else pd.Series(dtype=float)
                rec[col] = float(np.nanmedian(values)) if values.notna().any() else math.nan
            failures = ok["failure"].fillna("") != "" if "failure" in ok else pd.Series(dtype=bool)
            rec["failed"] = bool(len(ok) < len(g) or failures.any())
            recs[float(sc)] = rec
        out[fam] = pd.DataFrame.from_dict(recs, orient="index").sort_index()
    return out


def fronts(points: dict, cost: str) -> dict:
    """Per family, its Pareto front (RMS error against ``cost``) among the points that did not fail.

    A DataFrame of the front's points, ascending cost (so descending error), indexed by scale.
    """
    from flatrack.core.metrics import pareto_front  # noqa: PLC0415

    out = {}
    for fam, pts in points.items():
        ok = pts[~pts["failed"].astype(bool)]
        idx = pareto_front(ok[cost].to_numpy(float), ok["rms_error_m"].to_numpy(float))
        if len(idx):
            out[fam] = ok.iloc[idx]
    return out


def lowest_error_segments(front_costs: dict, rtol: float = 0.02) -> list[tuple]:
    """Who has the lowest error at each cost level, from the fronts.

    Parameters
    ----------
    front_costs : dict
        Family -> sequence of (cost, error) front points (any order).
    rtol : float
        A change of leader needs an error lower by more than this fraction than the current
        leader's (2 % by default: fronts that cross back and forth within a couple of percent
        are a tie, not a list of alternating winners); 0 gives the strict lowest.

    Returns
    -------
    list of (cost_from, cost_to, family, error_at_from, error_at_to)
        Consecutive cost intervals ``[cost_from, cost_to)`` (the last one open: ``cost_to`` inf) on
        which ``family`` reaches the lowest error with at most that cost; the error it reaches at
        the interval's start and just before its end. Below the smallest front cost nobody runs.
        Ties go to the family named first, then to the current leader (``rtol``).
    """
    events = sorted({float(c) for pts in front_costs.values() for c, _ in pts})
    order = list(front_costs)
    best = {f: math.inf for f in order}
    segments = []
    for i, c in enumerate(events):
        for f in order:
            for cost, err in front_costs[f]:
                if float(cost) <= c and float(err) < best[f]:
                    best[f] = float(err)
        winner = min(order, key=lambda f: (best[f], order.index(f)))
        if segments and best[segments[-1][2]] <= (1.0 + rtol) * best[winner]:
            winner = segments[-1][2]
        hi = events[i + 1] if i + 1 < len(events) else math.inf
        if segments and segments[-1][2] == winner:
            lo, _, _, e0, _ = segments[-1]
            segments[-1] = (lo, hi, winner, e0, best[winner])
        else:
            segments.append((c, hi, winner, best[winner], best[winner]))
    return segments


def dominates(a, b) -> bool:
    """Whether front ``a`` dominates front ``b``: every point of ``b`` is matched or beaten by one of ``a``.

    ``a``, ``b``: sequences of (cost, error), lower is better in both; identical fronts do not
    dominate each other.
    """
    a, b = [tuple(map(float, p)) for p in a], [tuple(map(float, p)) for p in b]
    if not a or not b or sorted(a) == sorted(b):
        return False
    return all(any(ca <= cb and ea <= eb for ca, ea in a) for cb, eb in b)


def plot_pareto(label: str, points: dict, path: Path, defaults: dict) -> Path | None:
    """Every controller's gain points and Pareto front: RMS error against each cost of :data:`PARETO_AXES`
    (None when no point of any controller finished with a positive error and cost: nothing to plot on log axes)."""
    if not any(_plottable(pts, cost).any() for pts in points.values() for cost, _, _ in PARETO_AXES):
        return None
    matplotlib = require("matplotlib", feature="a figure")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from flatrack.apps.plotting import plain_text, save_figure  # noqa: PLC0415

    fig, axes = plt.subplots(1, len(PARETO_AXES), figsize=(12.0, 4.8))
    colors = plt.get_cmap("tab10").colors
    for ax, (cost, name, unit) in zip(axes, PARETO_AXES):
        fr = fronts(points, cost)
        for (fam, pts), color in zip(points.items(), colors * 3):
            ok = pts[~pts["failed"].astype(bool)]
            pos = _plottable(ok, cost)
            ax.scatter(ok.loc[pos, cost], ok.loc[pos, "rms_error_m"], s=10, color=color, alpha=0.35)
            if fam in fr:
                f = fr[fam][(fr[fam][cost] > 0) & (fr[fam]["rms_error_m"] > 0)]
                ax.step(f[cost], f["rms_error_m"], where="post", color=color, lw=1.4, label=plain_text(fam))
            d = defaults.get(fam)
            if d is not None and d in pts.index and not pts.loc[d, "failed"] and pts.loc[d, cost] > 0:
                ax.scatter([pts.loc[d, cost]], [pts.loc[d, "rms_error_m"]], s=40, marker="D", color=color,
                           edgecolor="k", zorder=3)
        if any(_plottable(pts, cost).any() for pts in points.values()):
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(plain_text(f"{name} [{unit}]"))
        ax.set_ylabel("RMS error [m]")
        ax.grid(True, which="both", alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(plain_text(f"{label}: Pareto fronts over each controller's gain family (diamond: default gains)"),
                 fontsize=10)
    return save_figure(fig, path)


def _plottable(pts: pd.DataFrame, cost: str) -> pd.Series:
    """Which gain points of ``pts`` finished with a positive error and ``cost`` (what log axes can show)."""
    return ~pts["failed"].astype(bool) & (pts[cost] > 0) & (pts["rms_error_m"] > 0)


def _pareto_scenario(label: str, points: dict) -> list[str]:
    """The Pareto section of one scenario: fronts, who has the lowest error at each effort, dominance."""
    lines = [f"### {label}", ""]
    cost, name, unit = PARETO_AXES[0]
    fr_effort, fr_peak = fronts(points, cost), fronts(points, PARETO_AXES[1][0])
    head = ["controller", "points (failed)", "front points", "lowest RMS [m] (scale, effort)",
            "least effort [m^2/s^3] (scale, RMS)", "lowest RMS within the median peak acc [m] (scale)"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    peaks = [v for p in points.values() for v in p.loc[~p["failed"].astype(bool), PARETO_AXES[1][0]] if math.isfinite(v)]
    peak_cap = float(np.median(peaks)) if peaks else math.nan
    for fam, pts in points.items():
        f = fr_effort.get(fam)
        cells = [fam, f"{len(pts)} ({int(pts['failed'].sum())})", str(0 if f is None else len(f))]
        if f is None:
            lines.append("| " + " | ".join(cells + ["-", "-", "-"]) + " |")
            continue
        lo = f.iloc[-1]
        gentle = f.iloc[0]
        cells.append(f"{_fmt(lo['rms_error_m'])} (x{_fmt(f.index[-1])}, {_fmt(lo[cost])})")
        cells.append(f"{_fmt(gentle[cost])} (x{_fmt(f.index[0])}, {_fmt(gentle['rms_error_m'])})")
        fp = fr_peak.get(fam)
        within = fp[fp[PARETO_AXES[1][0]] <= peak_cap] if fp is not None else None
        cells.append(f"{_fmt(within['rms_error_m'].iloc[-1])} (x{_fmt(within.index[-1])})"
                     if within is not None and len(within) else "-")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for cost, name, unit in PARETO_AXES:
        fr = fronts(points, cost)
        segs = lowest_error_segments({f: list(zip(p[cost], p["rms_error_m"])) for f, p in fr.items()})
        if not segs:
            continue
        parts = []
        for lo, hi, fam, e0, e1 in segs:
            span = f"{_fmt(lo)} to {_fmt(hi)}" if math.isfinite(hi) else f"{_fmt(lo)} and above"
            err = f"RMS {_fmt(e0)} m" if e0 == e1 else f"RMS {_fmt(e0)} down to {_fmt(e1)} m"
            parts.append(f"{span}: **{fam}** ({err})")
        lines.append(f"Lowest error at each {name} [{unit}] (a controller's best gain point with at most that "
                     f"{name}; a new leader must be more than 2 % lower): " + "; ".join(parts) + ".")
        lines.append("")
        dom = [(a, b) for a in fr for b in fr if a != b
               and dominates(list(zip(fr[a][cost], fr[a]["rms_error_m"])), list(zip(fr[b][cost], fr[b]["rms_error_m"])))]
        if dom:
            by = {}
            for a, b in dom:
                by.setdefault(a, []).append(b)
            lines.append(f"Fronts that dominate others (against {name}): "
                         + "; ".join(f"{a} dominates {', '.join(bs)}" for a, bs in by.items()) + ".")
        else:
            lines.append(f"No controller's front dominates another's whole front against {name}.")
        lines.append("")
    return lines


def _coarse_text(plan) -> str:
    """The sentence on the coarser fronts of the costly controllers (flatrack.apps.compare.ParetoSpec.scales_of)."""
    p = plan.pareto
    full = len(p.scales())
    coarse = [c for c in plan.controllers if c.name is not None and (not p.controllers or c.label in p.controllers)
              and len(p.scales_of(c.name)) < full]
    if not coarse:
        return ""
    scales = ", ".join(_fmt(float(s)) for s in p.scales_of(coarse[0].name))
    return (f" {', '.join(c.label for c in coarse)} (an optimisation or sampled rollouts at every step) over "
            f"{len(p.scales_of(coarse[0].name))} of those scalings only ({scales}): coarser fronts.")


def pareto_lines(plan, table: pd.DataFrame, out: Path) -> list[str]:
    """The Pareto mode's part of ``comparison.md`` (and its figures), or nothing without it."""
    if getattr(plan, "pareto", None) is None or "family" not in table:
        return []
    p = plan.pareto
    lines = ["## Pareto fronts", "",
             f"Each controller over {p.points} scalings of its default gains' bandwidth, geometric from "
             f"{_fmt(p.min_scale)} to {_fmt(p.max_scale)} (flatrack.apps.compare.scaled_options gives each law's "
             "rule), RMS error against correction effort and against peak acceleration; a point is on a front "
             "when no other point of the same controller has both a lower error and a lower cost, and points "
             "whose run failed are left out. The default-gain tables above are the scale-1 points." + _coarse_text(plan),
             ""]
    defaults = {c.label: 1.0 for c in plan.controllers}
    for scen in plan.scenarios:
        points = pareto_points(table, scen.label)
        if not points:
            continue
        lines += _pareto_scenario(scen.label, points)
        if plan.plots:
            png = plot_pareto(scen.label, points, out / f"pareto_{_slug(scen.label)}.png", defaults)
            if png is not None:
                lines += [f"![{scen.label}: Pareto fronts]({png.name})", ""]
    return lines


def _scenario_figure(say, label: str, series: dict, path: Path, failed: set) -> str:
    """A figure task of :func:`write_report` (in a worker process): :func:`plot_scenario`'s file name."""
    return plot_scenario(label, series, path, failed=failed).name


def write_report(plan, table: pd.DataFrame, out_dir) -> Path:
    """Write ``comparison.md`` and the figures into ``out_dir``; return the Markdown path.

    The scenarios' overlay figures are drawn side by side in forked worker processes
    (:func:`flatrack.apps.tasks.run_tasks`, one per CPU): they are most of the report's time.
    """
    from flatrack.apps.tasks import Task, run_tasks  # noqa: PLC0415

    out = Path(out_dir)
    aggs = aggregate(table, plan)
    md = _setup_lines(plan, table)
    figures = []
    for scen in plan.scenarios:
        agg = aggs[scen.label]
        band = agg["settling_band_m"].dropna()
        paragraph = scenario_paragraph(agg, float(band.iloc[0]) if len(band) else 0.01, _paper_labels(plan))
        md += [f"## {scen.label}", ""] + _table(agg) + [""]
        md += ["Share of the run at each limit (the commands' limit flags; a command may be at several):", ""]
        md += _limit_table(agg) + ["", paragraph, ""]
        series = _series_for(table, plan, scen.label, out) if plan.plots else {}
        if series:              # plot_scenario draws a figure exactly when there are series
            path = out / f"compare_{_slug(scen.label)}.png"
            figures.append(Task(f"figure {len(figures)}", f"the figure of {scen.label}", _scenario_figure,
                                (scen.label, series, path, set(agg.index[agg["failed"] > 0]))))
            md += [f"![{scen.label}]({path.name})", ""]
    if figures:
        # imported once here, before the workers fork (the summary figure below needs it too)
        require("matplotlib", feature="a figure").use("Agg")
        import matplotlib.pyplot  # noqa: F401, PLC0415
    run_tasks(figures, say=lambda message: None)
    md += overall_lines(plan, aggs)
    if plan.plots and len(table):
        png = plot_summary(plan, aggs, out / "summary.png")
        if png is not None:
            md += ["![RMS error per scenario and controller](summary.png)", ""]
    md += pareto_lines(plan, table, out)
    path = out / "comparison.md"
    write_text(path, "\n".join(md))
    return path
