"""The results store of a sweep: one Parquet file per finished run, then one table.

Layout of the output directory::

    DIR/sweep.json            what was swept (and the base scenario's hash)
    DIR/runs/<run_id>.parquet one row per finished run, written atomically
    DIR/results.parquet       all rows of the sweep, in run order (rewritten at the end)
    DIR/summary.md, DIR/*.png summary table and plots

A run file is written to a temporary name in the same directory and moved in
place with :func:`os.replace`, so a process killed at any moment leaves either
the complete file or none; rerunning the sweep skips the runs whose file
exists, so no row is lost or duplicated.
"""

from __future__ import annotations

import json
import math
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from flatrack.errors import FlatrackError

__all__ = ["ResultStore", "row_frame"]


def _cell(value):
    """A Parquet-friendly scalar: numbers as float, None as NaN, lists/dicts as JSON text."""
    if value is None:
        return math.nan
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        return value
    if hasattr(value, "item"):
        return float(value.item())
    return json.dumps(value, sort_keys=True)


def row_frame(row: dict) -> pd.DataFrame:
    """One-row DataFrame with the fixed identification columns typed consistently."""
    clean = {}
    for key, value in row.items():
        if key in ("run_id", "status", "error", "params_json"):
            clean[key] = "" if value is None else str(value)
        elif key in ("run_index", "point", "seed"):
            clean[key] = int(value)
        else:
            clean[key] = _cell(value)
    return pd.DataFrame([clean])


class ResultStore:
    """Per-run Parquet files in ``DIR/runs`` and the consolidated ``DIR/results.parquet``."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.runs_dir = self.dir / "runs"

    def open(self, manifest: dict) -> None:
        """Create the directory; refuse results of a sweep over a different base scenario."""
        try:
            self.runs_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FlatrackError(f"cannot create {self.runs_dir}: {exc.strerror or exc}") from None
        path = self.dir / "sweep.json"
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError):
                old = {}
            if old.get("base_hash") not in (None, manifest["base_hash"]):
                raise FlatrackError(f"{self.dir} holds results of a sweep over a different base scenario "
                                    f"({old.get('scenario')}); use another --out directory")
        for stale in self.runs_dir.glob(".tmp-*"):
            stale.unlink(missing_ok=True)      # left by a killed process; its run is simply redone
        self._atomic_write_text(path, json.dumps(manifest, indent=2, default=str) + "\n")

    def finished(self) -> set[str]:
        """Run ids with a stored row."""
        if not self.runs_dir.is_dir():
            return set()
        return {p.stem for p in self.runs_dir.glob("*.parquet") if not p.name.startswith(".")}

    def write(self, row: dict) -> Path:
        """Store one run's row atomically (temporary file + os.replace)."""
        final = self.runs_dir / f"{row['run_id']}.parquet"
        tmp = self.runs_dir / f".tmp-{row['run_id']}-{os.getpid()}.parquet"
        table = pa.Table.from_pandas(row_frame(row), preserve_index=False)
        pq.write_table(table, tmp)
        os.replace(tmp, final)
        return final

    def read_runs(self, run_ids=None) -> pd.DataFrame:
        """All stored rows (or those of ``run_ids``), sorted by ``run_index``."""
        files = [f for f in sorted(self.runs_dir.glob("*.parquet")) if not f.name.startswith(".")]
        if run_ids is not None:
            wanted = set(run_ids)
            files = [f for f in files if f.stem in wanted]
        if not files:
            return pd.DataFrame(columns=["run_index", "run_id", "point", "seed", "status", "error"])
        # Reading many small files is latency-bound; pyarrow releases the GIL, so threads help.
        with ThreadPoolExecutor(max_workers=8) as pool:
            tables = list(pool.map(pq.read_table, files))
        # Failed runs have no metric columns: unify the schemas (missing values become null).
        table = pa.concat_tables(tables, promote_options="default")
        df = table.to_pandas()
        return df.sort_values("run_index", kind="stable").reset_index(drop=True)

    def consolidate(self, run_ids, name: str = "results.parquet") -> tuple[Path, pd.DataFrame]:
        """Write ``name`` (default ``results.parquet``) with the rows of ``run_ids`` (atomically); return it and the rows."""
        df = self.read_runs(run_ids)
        path = self.dir / name
        tmp = self.dir / f".tmp-results-{os.getpid()}.parquet"
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
        return path, df

    @staticmethod
    def _atomic_write_text(path: Path, text: str) -> None:
        tmp = path.with_name(f".tmp-{path.name}-{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
