"""Summary of a sweep: error statistics against each swept parameter (PNG and Markdown).

For each parameter and each summary metric: the median over all runs that
share the parameter value (all seeds and all values of the other
parameters), with the 5-95 % range. With exactly two swept parameters the
plot has one median line per value of the other parameter (e.g. steady-state
error against wheel-radius mismatch, one line per noise level). Random
sweeps are summarised in eight quantile bins of each parameter and plotted
as scatter.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flatrack.apps.sweep.spec import SweepSpec
from flatrack.extras import require
from flatrack.safe_files import write_text

pd = require("pandas", feature="a sweep summary")

__all__ = ["write_summary", "parameter_table"]


def _numeric(series: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(series)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def _fmt(x) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _groups(spec: SweepSpec, rows: pd.DataFrame, param: str):
    """(label, rows) per value of ``param`` (per quantile bin in random mode)."""
    col = rows[param]
    if spec.mode == "random" and _numeric(col) and col.nunique() > 8:
        edges = np.unique(np.quantile(col, np.linspace(0, 1, 9)))
        bins = pd.cut(col, edges, include_lowest=True)
        for interval, group in rows.groupby(bins, observed=True):
            yield f"{interval.left:.4g} .. {interval.right:.4g}", group
        return
    for value, group in rows.groupby(param, sort=True):
        yield _fmt(value), group


def parameter_table(spec: SweepSpec, df: pd.DataFrame, param: str) -> list[str]:
    """Markdown table: per value of ``param``, run counts and metric statistics of the successful runs."""
    metrics = [m for m in spec.summary_metrics if m in df.columns]
    head = ["value", "runs ok", "failed"] + [f"{m} median [5 %, 95 %]" for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if not len(df) or param not in df:
        return lines + ["| (no runs) |" + " |" * (len(head) - 1)]
    for label, group in _groups(spec, df, param):
        ok = group[group["status"] == "ok"]
        cells = [label, str(len(ok)), str(len(group) - len(ok))]
        for m in metrics:
            v = pd.to_numeric(ok[m], errors="coerce").dropna()
            if len(v):
                cells.append(f"{np.median(v):.4g} [{np.quantile(v, 0.05):.3g}, {np.quantile(v, 0.95):.3g}]")
            else:
                cells.append("n/a")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _plot(spec: SweepSpec, ok: pd.DataFrame, param: str, path: Path) -> Path | None:
    from flatrack.apps.plotting import new_figure, plain_text, save_figure  # noqa: PLC0415 (matplotlib when plotting)

    metrics = [m for m in spec.summary_metrics if m in ok.columns][:3]
    if not metrics or not _numeric(ok[param]):
        return None
    others = [p for p in spec.parameters if p != param and p in ok.columns]
    width, height = 4.6 * len(metrics), 3.6
    # Fixed margins in inches (room for tick labels, axis labels and the title): a tight layout
    # would measure every text first, about a third of the figure's time.
    margins = {"left": 0.8 / width, "right": 1 - 0.2 / width, "bottom": 0.5 / height, "top": 1 - 0.45 / height,
               "wspace": 0.35}
    fig, axes = new_figure((width, height), 1, len(metrics), margins=margins, squeeze=False)
    for ax, m in zip(axes[0], metrics):
        values = pd.to_numeric(ok[m], errors="coerce")
        if spec.mode == "random":
            ax.scatter(ok[param], values, s=8, alpha=0.5)
        elif len(others) == 1 and ok[others[0]].nunique() <= 8:
            other = others[0]
            for level, rows in ok.groupby(other, sort=True):
                stats = rows.groupby(param)[m].median()
                ax.plot(stats.index, stats.values, marker="o", label=plain_text(f"{other} = {_fmt(level)}"))
            ax.legend(fontsize=7)
        else:
            grouped = pd.DataFrame({"x": ok[param], "y": values}).groupby("x")["y"]
            med = grouped.median()
            lo, hi = grouped.quantile(0.05), grouped.quantile(0.95)
            ax.fill_between(med.index, lo.values, hi.values, alpha=0.25, label="5-95 %")
            ax.plot(med.index, med.values, marker="o", label="median")
            ax.legend(fontsize=7)
        ax.set_xlabel(plain_text(param))
        ax.set_ylabel(plain_text(m))
        ax.grid(True, alpha=0.3)
    fig.suptitle(plain_text(f"{spec.name}: against {param}"), fontsize=9)
    return save_figure(fig, path)


def write_summary(spec: SweepSpec, df: pd.DataFrame, out_dir: str | Path) -> Path:
    """Write ``summary.md`` and ``summary_<parameter>.png`` into ``out_dir``; return the Markdown path."""
    out = Path(out_dir)
    total = len(spec.runs)
    n_ok = int((df["status"] == "ok").sum()) if len(df) else 0
    n_failed = int((df["status"] != "ok").sum()) if len(df) else 0
    md = [f"# Sweep: {spec.name}", "",
          f"Base scenario `{spec.scenario_path.name}`, {spec.mode} over {', '.join(f'`{p}`' for p in spec.parameters)}; "
          f"{len(spec.points)} points x {len(spec.seeds)} seeds = {total} runs. "
          f"Stored: {n_ok} ok, {n_failed} failed, {total - n_ok - n_failed} missing. "
          "Statistics over all runs sharing a parameter value (seeds and the other parameters).", ""]
    ok = df[df["status"] == "ok"] if len(df) else df
    for param in spec.parameters:
        if param not in df.columns:
            continue
        md += [f"## Against `{param}`", ""] + parameter_table(spec, df, param) + [""]
        if len(ok):
            png = _plot(spec, ok, param, out / f"summary_{_slug(param)}.png")
            if png is not None:
                md += [f"![{param}]({png.name})", ""]
    if n_failed:
        bad = df[df["status"] != "ok"].head(10)
        md += ["## Failed runs", "", "| run id | parameters | seed | error |", "|---|---|---|---|"]
        for _, row in bad.iterrows():
            params = json.loads(row["params_json"]) if row.get("params_json") else {}
            err = str(row["error"]).replace("|", "/").replace("\n", " ")
            md.append(f"| {row['run_id']} | {params} | {int(row['seed'])} | {err} |")
        if n_failed > 10:
            md.append(f"| ... | {n_failed - 10} more | | |")
        md.append("")
    path = out / "summary.md"
    write_text(path, "\n".join(md))
    return path
