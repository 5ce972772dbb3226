"""References read from user text: math expressions in ``t`` and CSV files of samples.

The expression parser is the safe one of :mod:`flatrack.io.expressions` (an
AST whitelist, never ``eval``); a CSV file is made C2 by a natural cubic spline
through its samples (:func:`flatrack.core.trajectories.from_samples`).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from flatrack.core.trajectories import (PiecewisePolynomialTrajectory, SymbolicTrajectory, from_samples,
                                        time_symbol, with_spec)
from flatrack.errors import ExpressionError, FlatrackError
from flatrack.io.expressions import parse_expression

__all__ = ["parse_component", "expression", "from_csv"]


def parse_component(text: str) -> sp.Expr:
    """Parse one coordinate of an expression reference: math text in ``t`` only."""
    t = time_symbol()
    expr = parse_expression(text, {"t": t})
    if not expr.free_symbols <= {t}:
        raise ExpressionError(f"expression {text!r} may only use t")
    return expr


def expression(x: str, y: str) -> SymbolicTrajectory:
    """Reference from math text in ``t`` (parsed safely, see :mod:`flatrack.io.expressions`).

    Example: ``expression("2*cos(2*pi*t/20)", "sin(4*pi*t/20)")``.
    """
    traj = SymbolicTrajectory(parse_component(x), parse_component(y), name=f"x = {x}, y = {y}")
    return with_spec(traj, "expression", x=x, y=y)


def from_csv(path: str | Path) -> PiecewisePolynomialTrajectory:
    """Read a sampled reference from a CSV file with a header ``t,x,y`` (s, m, m)."""
    path = Path(path)
    try:
        # utf-8-sig: spreadsheet exports often start with a byte-order mark.
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh, skipinitialspace=True))
    except OSError as exc:
        raise FlatrackError(f"{path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise FlatrackError(f"{path}: cannot read ({exc})") from None
    rows = [{(k or "").strip(): v for k, v in row.items()} for row in rows]
    if not rows or not {"t", "x", "y"} <= set(rows[0]):
        raise FlatrackError(f"{path}: needs a header with columns t, x, y")
    try:
        data = np.array([[float(r["t"]), float(r["x"]), float(r["y"])] for r in rows])
    except (TypeError, ValueError):
        raise FlatrackError(f"{path}: every t, x, y value must be a number") from None
    traj = from_samples(data[:, 0], data[:, 1], data[:, 2])
    return with_spec(traj, "csv", file=str(path))
