"""Paper-style figures of simulation results (matplotlib, PNG files).

- path: the robot centre's path with the reference (world frame, m);
- error: ``e_x``, ``e_y`` vs time with the closed-form error dashed;
- speed and heading: ``u`` (m/s) and ``theta`` (rad) vs time.

Each function takes one or several results (e.g. controllers A and B of a
paper case) and returns the paths of the files written.

Figures are :class:`matplotlib.figure.Figure` objects drawn straight to PNG
(the Agg canvas is picked by ``savefig``): pyplot is not used, so no global
backend is selected or switched (a user's interactive backend is left alone)
and no figure manager holds the figures. The repeated figure kinds have
fixed margins, which cost nothing, instead of a tight layout computed from
every text's extent (about a third of a figure's time).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatrack._lazy import LazyModule
from flatrack.extras import require
from flatrack.simulation.result import SimulationResult

#: pyplot, for the report sections that draw with it; imported on first use only.
plt = LazyModule("matplotlib.pyplot", feature="a figure")

__all__ = ["plain_text", "new_figure", "save_figure", "preload_figures", "plot_path", "plot_errors",
           "plot_speed_heading", "plot_run",
           "plot_comparison", "comparison_paths", "FigureData", "DPI", "PANEL_ROW_MARGINS", "panel_row"]

_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange")
DPI = 110
#: PNG compression (zlib level): 1 writes a figure several times faster than the default 6 for
#: files about a third larger.
_PNG = {"compress_level": 1}
#: Fixed margins (figure fractions) of the figure kinds drawn here.
_PATH_MARGINS = {"left": 0.13, "right": 0.97, "bottom": 0.1, "top": 0.93}
_PANELS_MARGINS = {"left": 0.12, "right": 0.97, "bottom": 0.1, "top": 0.93, "hspace": 0.1}
#: Fixed margins of a row of panels about 11 x 3.5 inches (the report's sensor, robust and physics figures).
PANEL_ROW_MARGINS = {"left": 0.065, "right": 0.985, "bottom": 0.14, "top": 0.92, "wspace": 0.26}


def new_figure(figsize, nrows: int = 1, ncols: int = 1, margins: dict | None = None, *,
               titles_at_top: bool = False, **subplots):
    """A figure and its axes, without pyplot.

    Parameters
    ----------
    figsize : (float, float)
        Inches.
    nrows, ncols : int
        Axes grid; ``subplots`` go to :meth:`matplotlib.figure.Figure.subplots` (``sharex``, ``squeeze``...).
    margins : dict, optional
        Fixed subplot parameters (``left``, ``right``, ``bottom``, ``top``, ``hspace``, ``wspace``);
        without them :func:`save_figure` lays the figure out tightly.
    titles_at_top : bool
        Axes titles at the top of their axes (plus the usual pad) instead of matplotlib's automatic
        placement, which lays out every tick label of the axes (up to 0.15 s per axes) to lift a
        title above top ticks or a y-axis offset text (``1e-5``). For figures that have neither
        whatever their data, such as log-scale or fixed-range panels.
    """
    # matplotlib when a figure is drawn, not at import
    rc_context = require("matplotlib", feature="a figure").rc_context
    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=figsize)
    with rc_context({"axes.titley": 1.0} if titles_at_top else {}):
        axes = fig.subplots(nrows, ncols, **subplots)
    if margins:
        fig.subplots_adjust(**margins)
    fig._flatrack_fixed = bool(margins)
    return fig, axes


def panel_row(figsize, n: int, *, log_y: bool = False):
    """A row of ``n`` panels with the report's fixed margins (:data:`PANEL_ROW_MARGINS`): the figure and
    its axes, shape (n,). ``log_y``: panels on a log-scale y axis, which shows no offset text, so their
    titles go at the top without matplotlib's placement (``titles_at_top`` of :func:`new_figure`)."""
    fig, axes = new_figure(figsize, 1, n, margins=PANEL_ROW_MARGINS, titles_at_top=log_y, squeeze=False)
    return fig, axes[0]


#: Figures kept by :func:`plot_comparison` for its next call, per kind: creating a figure's axes and
#: their ticks is about a third of drawing it, and the report draws each kind once per case.
_KEPT: dict = {}


def _figure(kind: str, reuse: bool, figsize, nrows: int = 1, ncols: int = 1, margins: dict | None = None,
            **subplots):
    """:func:`new_figure`, or with ``reuse`` the last figure of this kind emptied of its lines and legends
    (its axes, labels, grid, aspect and margins are those every figure of the kind sets again)."""
    if not reuse:
        return new_figure(figsize, nrows, ncols, margins, **subplots)
    kept = _KEPT.get(kind)
    if kept is None:
        kept = _KEPT[kind] = new_figure(figsize, nrows, ncols, margins, **subplots)
        return kept
    for ax in np.atleast_1d(kept[1]):
        for line in list(ax.lines):
            line.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        ax.relim()   # no artists left: the data limits start afresh, as in a new figure
    return kept


def preload_figures() -> None:
    """Import and warm up what drawing needs: matplotlib's Figure and Agg canvas, the font, the PNG
    writer and the mathtext parser of log-axis labels (about 0.5 s the first time in a process).

    Called before forking worker processes that draw, so that they share it instead of each paying it.
    """
    import io  # noqa: PLC0415

    fig, ax = new_figure((1.0, 1.0), margins=_PATH_MARGINS)
    ax.plot([1.0, 10.0], [1.0, 10.0], label="x")
    ax.set_yscale("log")
    ax.set_title("x")
    ax.legend()
    fig.savefig(io.BytesIO(), format="png", dpi=DPI, pil_kwargs=_PNG)


def plain_text(text) -> str:
    """``text`` shown as typed in a figure: every ``$`` escaped, so that no name starts mathtext.

    A scenario named ``"$\\frac{a$"`` would otherwise be parsed as TeX math and stop the
    figure with a parse error after the other outputs are written.
    """
    return str(text).replace("\\$", "$").replace("$", "\\$")


@dataclass
class FigureData:
    """The series the figures read from a result (SI units): plain arrays that pickle cheaply, so that
    figures can be drawn in another process (no scenario, no reference object).

    Attributes: ``t`` (N,) s; ``x``, ``y`` (N,) m; ``u`` (N,) m/s; ``theta`` (N,) rad; ``error`` (N, 2) m;
    ``closed_form`` (N, 2) m or None; ``reference`` (N, 3, 2).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    error: np.ndarray
    closed_form: np.ndarray | None
    reference: np.ndarray

    @classmethod
    def of(cls, result: SimulationResult) -> "FigureData":
        return cls(result.t, result.x, result.y, result.u, result.theta, result.error, result.closed_form,
                   result.reference)


def _as_mapping(results) -> Mapping[str, SimulationResult]:
    if isinstance(results, SimulationResult):
        return {plain_text(results.scenario.name): results}
    return {plain_text(label): res for label, res in results.items()}


def save_figure(fig, path: Path) -> Path:
    """Write as PNG at the common resolution (tight layout unless the margins are fixed), atomically
    (:func:`flatrack.safe_files.atomic_output`: a symbolic link named ``path`` is replaced, not
    followed); returns the path."""
    from flatrack.safe_files import atomic_output  # noqa: PLC0415

    if not getattr(fig, "_flatrack_fixed", False):
        fig.tight_layout()
    with atomic_output(path) as fh:
        fig.savefig(fh, format="png", dpi=DPI, pil_kwargs=_PNG)
    return Path(path)


def _style_time_panels(axes, ylabels, title: str, legend_size: int) -> None:
    """Labels, grid, legend and title of a stack of panels sharing the time axis."""
    for ax, label in zip(axes, ylabels):
        ax.set_ylabel(plain_text(label))
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize=legend_size)
    axes[0].set_title(plain_text(title))


def plot_path(results, path: Path, title: str | None = None, *, reuse: bool = False) -> Path:
    """Path of the robot centre against the reference, equal axes, m (``reuse``: see :func:`plot_comparison`)."""
    results = _as_mapping(results)
    fig, ax = _figure("path", reuse, (6.0, 5.0), margins=_PATH_MARGINS)
    first = next(iter(results.values()))
    ax.plot(first.reference[:, 0, 0], first.reference[:, 0, 1], "k--", lw=1.2, label="reference")
    for (label, res), color in zip(results.items(), _COLORS):
        ax.plot(res.x, res.y, color=color, lw=1.5, label=plain_text(label))
        ax.plot(res.x[0], res.y[0], "o", color=color, ms=5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(plain_text(title or "path (o = start)"))
    return save_figure(fig, path)


def plot_errors(results, path: Path, title: str | None = None, *, reuse: bool = False) -> Path:
    """``e_x`` and ``e_y`` (m) vs time, simulation solid and closed form dashed."""
    results = _as_mapping(results)
    fig, axes = _figure("errors", reuse, (7.0, 5.0), 2, 1, margins=_PANELS_MARGINS, sharex=True)
    for (label, res), color in zip(results.items(), _COLORS):
        for axis, ax in enumerate(axes):
            ax.plot(res.t, res.error[:, axis], color=color, lw=1.5, label=plain_text(f"{label}: simulation"))
            if res.closed_form is not None:
                ax.plot(res.t, res.closed_form[:, axis], color="k", ls="--", lw=0.9,
                        label=plain_text(f"{label}: closed form") if axis == 0 else None)
    for ax in axes:
        ax.axhline(0.0, color="0.5", lw=0.6)
    _style_time_panels(axes, ("e_x = x - x_d [m]", "e_y = y - y_d [m]"), title or "tracking error", 7)
    return save_figure(fig, path)


def plot_speed_heading(results, path: Path, title: str | None = None, *, reuse: bool = False) -> Path:
    """Speed state ``u`` (m/s) and heading ``theta`` (rad) vs time."""
    results = _as_mapping(results)
    fig, axes = _figure("speed_heading", reuse, (7.0, 5.0), 2, 1, margins=_PANELS_MARGINS, sharex=True)
    for (label, res), color in zip(results.items(), _COLORS):
        axes[0].plot(res.t, res.u, color=color, lw=1.5, label=plain_text(label))
        axes[1].plot(res.t, res.theta, color=color, lw=1.5, label=plain_text(label))
    _style_time_panels(axes, ("u [m/s]", "theta [rad]"), title or "speed and heading", 8)
    return save_figure(fig, path)


def plot_run(result: SimulationResult, out_dir: Path) -> list[Path]:
    """The three figures of one run: path.png, error.png, speed_heading.png in ``out_dir``."""
    out_dir = Path(out_dir)
    return [plot_path(result, out_dir / "path.png"),
            plot_errors(result, out_dir / "error.png"),
            plot_speed_heading(result, out_dir / "speed_heading.png")]


def comparison_paths(out_dir: Path, stem: str) -> list[Path]:
    """The files :func:`plot_comparison` writes: ``{stem}_path.png``, ``_error.png``, ``_speed_heading.png``."""
    return [Path(out_dir) / f"{stem}_{kind}.png" for kind in ("path", "error", "speed_heading")]


def plot_comparison(results: Mapping[str, SimulationResult], out_dir: Path, stem: str,
                    title: str) -> list[Path]:
    """The three figures for several results (or their :class:`FigureData`) on common axes, files ``{stem}_*.png``.

    Each call draws into the figures of the previous call, emptied (``reuse``), instead of new ones:
    the files are the same, for about two thirds of the time. Not for concurrent use from threads.
    """
    path, error, speed = comparison_paths(out_dir, stem)
    return [plot_path(results, path, f"{title}: path", reuse=True),
            plot_errors(results, error, f"{title}: tracking error", reuse=True),
            plot_speed_heading(results, speed, f"{title}: speed and heading", reuse=True)]
