"""References read from user text: math expressions in ``t``, CSV files of samples and of path poses.

The expression parser is the safe one of :mod:`flatrack.io.expressions` (an
AST whitelist, never ``eval``); a CSV file is made C2 by a natural cubic spline
through its samples (:func:`flatrack.core.trajectories.from_samples`).
"""

from __future__ import annotations

import csv
import io
from array import array
from pathlib import Path

import numpy as np

from flatrack.core.trajectories import (PiecewisePolynomialTrajectory, SymbolicTrajectory, from_samples,
                                        time_symbol, with_spec)
from flatrack.core.limits import MAX_PLAN_POSES
from flatrack.core.symbolic import derivatives
from flatrack.errors import ExpressionError, FlatrackError
from flatrack.io.files import CSV_MAX_BYTES, read_text

__all__ = ["parse_component", "expression", "from_csv", "read_csv_columns", "path_points_from_csv", "CSV_MAX_ROWS"]

#: Most data rows of a CSV reference.
CSV_MAX_ROWS = 1_000_000


def parse_component(text: str, max_order: int = 3):
    """Parse one coordinate of an expression reference: math text in ``t`` only.

    The derivatives up to ``max_order`` are taken here (bounded and cached, see
    :func:`flatrack.core.symbolic.derivatives`), so that an expression too complex to
    differentiate is reported for its own coordinate.
    """
    from flatrack.io.expressions import parse_expression  # noqa: PLC0415 (SymPy: not for CSV references)

    t = time_symbol()
    expr = parse_expression(text, {"t": t})
    if not expr.free_symbols <= {t}:
        raise ExpressionError(f"expression {text!r} may only use t")
    derivatives(expr, t, max_order)
    return expr


def expression(x: str, y: str) -> SymbolicTrajectory:
    """Reference from math text in ``t`` (parsed safely, see :mod:`flatrack.io.expressions`).

    Example: ``expression("2*cos(2*pi*t/20)", "sin(4*pi*t/20)")``.
    """
    traj = SymbolicTrajectory(parse_component(x), parse_component(y), name=f"x = {x}, y = {y}")
    return with_spec(traj, "expression", x=x, y=y)


def read_csv_columns(path: str | Path, columns: tuple[str, ...], optional: tuple[str, ...] = (),
                     max_rows: int | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """The numeric ``columns`` (and those of ``optional`` present) of a CSV file with a header.

    The file is read by :func:`flatrack.io.files.read_text` (a regular file of at most
    :data:`~flatrack.io.files.CSV_MAX_BYTES`); at most ``max_rows`` data rows (default
    :data:`CSV_MAX_ROWS`); each column name
    once (a repeated ``x`` is refused, not silently overridden); other columns are ignored.

    Returns
    -------
    values : ndarray, shape (rows, len(names))
    names : tuple of str
        ``columns`` followed by the optional columns the header has, the order of ``values``.
    """
    path = Path(path)
    max_rows = CSV_MAX_ROWS if max_rows is None else max_rows
    # utf-8-sig: spreadsheet exports often start with a byte-order mark.
    text = read_text(path, CSV_MAX_BYTES, encoding="utf-8-sig",
                     not_found="cannot read (No such file or directory)")
    listed = ", ".join(columns)
    try:
        reader = csv.reader(io.StringIO(text, newline=""), skipinitialspace=True)
        header = [name.strip() for name in next(reader, [])]
        seen = set()
        for name in header:
            if name in seen and name:
                raise FlatrackError(f"{path}: column {name!r} appears more than once in the header")
            seen.add(name)
        if not set(columns) <= seen:
            raise FlatrackError(f"{path}: needs a header with columns {listed}")
        names = tuple(columns) + tuple(c for c in optional if c in seen)
        cols = [header.index(c) for c in names]
        width = max(cols) + 1
        values = array("d")
        rows = 0
        for row in reader:
            if not row:
                continue
            rows += 1
            if rows > max_rows:
                raise FlatrackError(f"{path}: more than {max_rows} rows")
            if len(row) < width:
                raise FlatrackError(f"{path}: row {rows + 1} has fewer columns than the header")
            try:
                values.extend(float(row[c]) for c in cols)
            except ValueError:
                raise FlatrackError(f"{path}: every {', '.join(names)} value must be a number "
                                    f"(row {rows + 1})") from None
    except csv.Error as exc:
        raise FlatrackError(f"{path}: cannot read ({exc})") from None
    if not rows:
        raise FlatrackError(f"{path}: needs a header with columns {listed} and at least two rows")
    return np.frombuffer(values, dtype=float).reshape(-1, len(names)), names


def from_csv(path: str | Path) -> PiecewisePolynomialTrajectory:
    """Read a sampled reference from a CSV file with a header ``t,x,y`` (s, m, m).

    Read by :func:`read_csv_columns` (its caps: file size, :data:`CSV_MAX_ROWS` rows, each column once).
    """
    data, _ = read_csv_columns(path, ("t", "x", "y"))
    traj = from_samples(data[:, 0], data[:, 1], data[:, 2])
    return with_spec(traj, "csv", file=str(path))


def path_points_from_csv(path: str | Path) -> np.ndarray:
    """The poses of an untimed path from a CSV file with a header ``x,y`` and optionally ``heading``
    (m, m, rad CCW from +x, world frame), for :func:`flatrack.core.trajectories.from_path`.

    Read by :func:`read_csv_columns` with at most :data:`flatrack.core.limits.MAX_PLAN_POSES` rows.

    Returns
    -------
    ndarray, shape (N, 2) or (N, 3)
    """
    data, _ = read_csv_columns(path, ("x", "y"), optional=("heading",), max_rows=MAX_PLAN_POSES)
    return data
