"""Paper-style figures of simulation results (matplotlib, Agg backend, PNG files).

- path: the robot centre's path with the reference (world frame, m);
- error: ``e_x``, ``e_y`` vs time with the closed-form error dashed;
- speed and heading: ``u`` (m/s) and ``theta`` (rad) vs time.

Each function takes one or several results (e.g. controllers A and B of a
paper case) and returns the paths of the files written.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from flatrack.simulation.result import SimulationResult  # noqa: E402

__all__ = ["plain_text", "save_figure", "plot_path", "plot_errors", "plot_speed_heading", "plot_run", "plot_comparison"]

_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange")
DPI = 110


def plain_text(text) -> str:
    """``text`` shown as typed in a figure: every ``$`` escaped, so that no name starts mathtext.

    A scenario named ``"$\\frac{a$"`` would otherwise be parsed as TeX math and stop the
    figure with a parse error after the other outputs are written.
    """
    return str(text).replace("\\$", "$").replace("$", "\\$")


def _as_mapping(results) -> Mapping[str, SimulationResult]:
    if isinstance(results, SimulationResult):
        return {plain_text(results.scenario.name): results}
    return {plain_text(label): res for label, res in results.items()}


def save_figure(fig, path: Path) -> Path:
    """Lay out, write as PNG at the common resolution, close; returns the path."""
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return Path(path)


def _style_time_panels(axes, ylabels, title: str, legend_size: int) -> None:
    """Labels, grid, legend and title of a stack of panels sharing the time axis."""
    for ax, label in zip(axes, ylabels):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize=legend_size)
    axes[0].set_title(plain_text(title))


def plot_path(results, path: Path, title: str | None = None) -> Path:
    """Path of the robot centre against the reference, equal axes, m."""
    results = _as_mapping(results)
    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    first = next(iter(results.values()))
    ax.plot(first.reference[:, 0, 0], first.reference[:, 0, 1], "k--", lw=1.2, label="reference")
    for (label, res), color in zip(results.items(), _COLORS):
        ax.plot(res.x, res.y, color=color, lw=1.5, label=label)
        ax.plot(res.x[0], res.y[0], "o", color=color, ms=5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(plain_text(title or "path (o = start)"))
    return save_figure(fig, path)


def plot_errors(results, path: Path, title: str | None = None) -> Path:
    """``e_x`` and ``e_y`` (m) vs time, simulation solid and closed form dashed."""
    results = _as_mapping(results)
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    for (label, res), color in zip(results.items(), _COLORS):
        for axis, ax in enumerate(axes):
            ax.plot(res.t, res.error[:, axis], color=color, lw=1.5, label=f"{label}: simulation")
            if res.closed_form is not None:
                ax.plot(res.t, res.closed_form[:, axis], color="k", ls="--", lw=0.9,
                        label=f"{label}: closed form" if axis == 0 else None)
    for ax in axes:
        ax.axhline(0.0, color="0.5", lw=0.6)
    _style_time_panels(axes, ("e_x = x - x_d [m]", "e_y = y - y_d [m]"), title or "tracking error", 7)
    return save_figure(fig, path)


def plot_speed_heading(results, path: Path, title: str | None = None) -> Path:
    """Speed state ``u`` (m/s) and heading ``theta`` (rad) vs time."""
    results = _as_mapping(results)
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    for (label, res), color in zip(results.items(), _COLORS):
        axes[0].plot(res.t, res.u, color=color, lw=1.5, label=label)
        axes[1].plot(res.t, res.theta, color=color, lw=1.5, label=label)
    _style_time_panels(axes, ("u [m/s]", "theta [rad]"), title or "speed and heading", 8)
    return save_figure(fig, path)


def plot_run(result: SimulationResult, out_dir: Path) -> list[Path]:
    """The three figures of one run: path.png, error.png, speed_heading.png in ``out_dir``."""
    out_dir = Path(out_dir)
    return [plot_path(result, out_dir / "path.png"),
            plot_errors(result, out_dir / "error.png"),
            plot_speed_heading(result, out_dir / "speed_heading.png")]


def plot_comparison(results: Mapping[str, SimulationResult], out_dir: Path, stem: str,
                    title: str) -> list[Path]:
    """The three figures for several results on common axes, files ``{stem}_*.png``."""
    out_dir = Path(out_dir)
    return [plot_path(results, out_dir / f"{stem}_path.png", f"{title}: path"),
            plot_errors(results, out_dir / f"{stem}_error.png", f"{title}: tracking error"),
            plot_speed_heading(results, out_dir / f"{stem}_speed_heading.png", f"{title}: speed and heading")]
