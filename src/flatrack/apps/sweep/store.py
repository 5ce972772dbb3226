"""The results store of a sweep: one Parquet file per finished task (a chunk of runs), then one table.

Layout of the output directory::

    DIR/sweep.json               what was swept (and the base scenario's hash)
    DIR/runs/c-<hash>.parquet    the rows of one finished task, written atomically; <hash> is
                                 :func:`chunk_name` of its run ids (SHA-256, in order)
    DIR/runs/<run_id>.parquet    one row: the layout of earlier versions, still read
    DIR/results.parquet          all rows of the sweep, in run order (rewritten at the end)
    DIR/damaged/                 run files that did not read back whole (moved aside, redone)
    DIR/summary.md, DIR/*.png    summary table and plots

A run file is written to a temporary name in the same directory and moved in
place with :func:`os.replace`, so a process killed at any moment leaves either
the complete file or none; rerunning the sweep skips the runs stored in the
files that exist, so no row is lost or duplicated.

The store heals (see ``docs/limits.md``, "Results store"):

- **Verified on read.** A run file counts as finished only if it reads back
  whole: rows whose run ids hash to the file's name (a chunk file), or one row
  whose ``run_id`` is the file's name (a one-row file), and the base-scenario
  hash (Parquet schema metadata ``flatrack.base_hash``) of this sweep. A
  truncated, empty or garbage file is moved to ``DIR/damaged/`` and its runs
  are redone; the caller is told how many (:attr:`ResultStore.notes`).
- **A run stored twice is read once** (two writers on one directory, or
  ``--retry-failed`` killed half-way), a finished row before a failed one.
  :meth:`ResultStore.drop_failed` rewrites a chunk without its failed rows by
  writing the chunk of the finished ones first, then removing the old file.
- **The base check does not depend on sweep.json.** Every run file carries the
  hash of its base scenario, so a damaged, emptied or deleted ``sweep.json``
  cannot let rows of two base scenarios mix: a run file with another hash
  stops the sweep with one line. A damaged ``sweep.json`` is rewritten. Run
  files written before the hash existed are trusted only while ``sweep.json``
  vouches for them; otherwise they are moved aside and redone.
- **Temporary files are private.** Their names carry the writer's pid, a random
  token and a host tag (``.tmp-<pid>-<token>-<host>-<name>``). A writer removes
  its own temporary files, and another's only when that process is gone (same
  host) or the file is older than :data:`STALE_TEMP_S`; a second writer on the
  same directory never deletes the first one's files in flight.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import secrets
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from flatrack._lazy import LazyModule
from flatrack.core.limits import MANIFEST_MAX_BYTES, STORE_FILE_MAX_BYTES
from flatrack.errors import FlatrackError, ScenarioError
from flatrack.extras import require
from flatrack.safe_files import (HOST_TAG, TEMP_NAME, atomic_output, open_checked, output_folder, read_text,
                                 temp_path, write_text)
from flatrack.strict_json import dumps as json_dumps

pa, pc, pq = require("pyarrow", "pyarrow.compute", "pyarrow.parquet", feature="a sweep's results store")

#: pandas on first use (reading the rows back), not when the store is opened: the writer thread of
#: a sweep imports it while the workers run.
pd = LazyModule("pandas", feature="a sweep's results table")

__all__ = ["ResultStore", "row_frame", "chunk_name", "temp_path", "is_stale_temp", "STALE_TEMP_S", "BASE_HASH_KEY"]

#: A temporary file of another live writer is removed only after this many seconds (6 h);
#: writing one run file takes milliseconds, consolidating a million rows about a minute.
STALE_TEMP_S = 6 * 3600

#: Parquet schema-metadata key holding the base scenario's hash in every run file.
BASE_HASH_KEY = b"flatrack.base_hash"

CHUNK_PREFIX = "c-"             # run ids are hex digits: a chunk file's name never is one
_SLICE = 2_000                   # run files read and concatenated at a time (about 100 MB)
_ID_COLUMNS = ("run_index", "run_id", "point", "seed", "status", "error")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return pid < 2 ** 31          # exists but is not ours / an impossible pid
    except OSError:
        return False
    return True


def is_stale_temp(path: Path, now: float | None = None, max_age: float = STALE_TEMP_S) -> bool:
    """True for a temporary file whose writer is gone (same host) or that is older than ``max_age`` s.

    Files of this process, of a live process, of another host, or with a name
    not made by :func:`temp_path` count as in flight until they are ``max_age`` old.
    """
    try:
        age = (time.time() if now is None else now) - path.stat().st_mtime
    except OSError:
        return False
    if age > max_age:
        return True
    match = TEMP_NAME.match(path.name)
    if match is None or match["host"] != HOST_TAG:
        return False
    pid = int(match["pid"])
    return pid != os.getpid() and not _pid_alive(pid)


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
    return json_dumps(value, sort_keys=True)


def _clean_row(row: dict) -> dict:
    """The row's cells: identification columns typed consistently, the rest by :func:`_cell`."""
    clean = {}
    for key, value in row.items():
        if key in ("run_id", "status", "error", "params_json"):
            clean[key] = "" if value is None else str(value)
        elif key in ("run_index", "point", "seed"):
            clean[key] = int(value)
        else:
            clean[key] = _cell(value)
    return clean


def row_frame(row: dict) -> pd.DataFrame:
    """One-row DataFrame with the fixed identification columns typed consistently."""
    return pd.DataFrame([_clean_row(row)])


@functools.cache
def _arrow_kinds() -> dict:
    """Arrow types of the cells as pandas hands them to Arrow (its string type depends on the pandas version)."""
    schema = pa.Table.from_pandas(pd.DataFrame({"i": [1], "f": [0.5], "s": [""]}), preserve_index=False).schema
    return {int: schema.field("i").type, float: schema.field("f").type, str: schema.field("s").type}


def _rows_table(rows: list[dict]) -> pa.Table:
    """The Arrow table of several rows, with the schema :func:`row_frame` gives one row, built without
    pandas (a tenth of the time); columns in order of first appearance, a cell missing in a row
    (e.g. the metrics of a failed run) is null."""
    kinds = _arrow_kinds()
    clean = [_clean_row(row) for row in rows]
    columns: dict[str, type] = {}
    for row in clean:
        for key, value in row.items():
            columns.setdefault(key, type(value))
    # from_pandas: NaN is stored as null, as pandas hands it to Arrow
    return pa.table({key: pa.array([row.get(key) for row in clean], type=kinds[kind], from_pandas=True)
                     for key, kind in columns.items()})


def chunk_name(run_ids) -> str:
    """File stem of a chunk file: ``c-`` and the first 24 hex digits of SHA-256 of its run ids in order."""
    return CHUNK_PREFIX + hashlib.sha256("\n".join(run_ids).encode()).hexdigest()[:24]


class ResultStore:
    """Chunk files (Parquet, one per finished task) in ``DIR/runs`` and the consolidated ``DIR/results.parquet``.

    Attributes
    ----------
    notes : list of str
        What :meth:`open` and :meth:`read_runs` repaired (damaged run files moved
        aside, a damaged ``sweep.json`` rewritten), one line each, for the progress output.
    damaged : list of Path
        Where the damaged run files were moved.
    """

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.runs_dir = self.dir / "runs"
        self.damaged_dir = self.dir / "damaged"
        self.base_hash: str | None = None
        self._vouched = False           # sweep.json names this base: legacy run files without a hash are trusted
        self._status: dict[str, str] = {}
        self._holders: dict[str, list[Path]] = {}     # run_id -> the verified files holding its row
        self.notes: list[str] = []
        self.damaged: list[Path] = []

    # ------------------------------------------------------------------ opening

    def open(self, manifest: dict) -> None:
        """Create the directory; verify every stored run; refuse results of a different base scenario."""
        output_folder(self.runs_dir)
        self.base_hash = manifest.get("base_hash")
        path = self.dir / "sweep.json"
        old, problem = self._read_manifest(path)
        if old is not None and old.get("base_hash") not in (None, self.base_hash):
            raise FlatrackError(f"{self.dir} holds results of a sweep over a different base scenario "
                                f"({old.get('scenario')}); use another --out directory")
        self._vouched = old is not None and old.get("base_hash") == self.base_hash
        now = time.time()
        for folder in (self.runs_dir, self.dir):
            for tmp in folder.glob(".tmp-*"):
                if is_stale_temp(tmp, now):
                    tmp.unlink(missing_ok=True)   # left by a killed process; its run is simply redone
        self._status = self._verify_all()
        if problem:
            self.notes.append(f"{path} was {problem}; rewritten (every run file carries the base-scenario hash)")
        write_text(path, json_dumps(manifest, indent=2) + "\n")

    @staticmethod
    def _read_manifest(path: Path) -> tuple[dict | None, str | None]:
        """``(manifest, None)``, ``(None, what is wrong)``, or ``(None, None)`` when there is none."""
        if not os.path.lexists(path):
            return None, None
        try:
            # Not following a symbolic link, and refusing a FIFO or a device unopened: flatrack wrote this file.
            text = read_text(path, MANIFEST_MAX_BYTES, follow_symlinks=False)
        except ScenarioError as exc:
            return None, f"unreadable ({exc.message})"
        try:
            data = json.loads(text)
        except ValueError:
            return None, "empty" if not text.strip() else "not valid JSON"
        if not isinstance(data, dict):
            return None, f"not a JSON object (a {type(data).__name__})"
        if not isinstance(data.get("base_hash"), str):
            return None, "missing its base_hash"
        return data, None

    # ------------------------------------------------------------------ verification

    def _run_files(self) -> list[Path]:
        if not self.runs_dir.is_dir():
            return []
        return [p for p in sorted(self.runs_dir.glob("*.parquet")) if not p.name.startswith(".")]

    def _check(self, path: Path) -> tuple[str, pa.Table | None, str]:
        """``("ok", table, "")``, ``("damaged", None, why)`` or ``("foreign", None, hash)`` for one run file."""
        try:
            # A symbolic link, a FIFO or a device is damaged, refused before it is opened.
            with open_checked(path, STORE_FILE_MAX_BYTES, follow_symlinks=False) as fh, pq.ParquetFile(fh) as pf:
                table = pf.read(use_threads=False)
        except ScenarioError as exc:
            return "damaged", None, exc.message
        except Exception as exc:  # noqa: BLE001 - whatever a damaged file raises, it is damaged
            return "damaged", None, f"{type(exc).__name__}: {exc}"
        names = set(table.column_names)
        if table.num_rows < 1 or not {"run_id", "run_index", "status"} <= names:
            return "damaged", None, "no run rows"
        if not pa.types.is_string(table.schema.field("run_id").type) and \
                not pa.types.is_large_string(table.schema.field("run_id").type):
            return "damaged", None, "run_id is not text"
        ids = table.column("run_id").to_pylist()
        if path.stem.startswith(CHUNK_PREFIX):
            if path.stem != chunk_name(ids):
                return "damaged", None, "its run ids do not hash to the file name"
        elif table.num_rows != 1:
            return "damaged", None, "not one run row"
        elif ids[0] != path.stem:
            return "damaged", None, "run_id differs from the file name"
        stored = (table.schema.metadata or {}).get(BASE_HASH_KEY)
        if stored is None:
            if self.base_hash is not None and not self._vouched:
                return "damaged", None, "no base-scenario hash and no sweep.json to vouch for it"
        elif self.base_hash is not None and stored.decode(errors="replace") != self.base_hash:
            return "foreign", None, stored.decode(errors="replace")
        return "ok", table, ""

    def _set_aside(self, path: Path, why: str) -> None:
        """Move a damaged run file to ``DIR/damaged/`` (delete it if that fails)."""
        output_folder(self.damaged_dir)
        target = self.damaged_dir / f"{path.stem}-{secrets.token_hex(4)}{path.suffix}"
        try:
            os.replace(path, target)
        except FileNotFoundError:
            return                      # another writer moved it first
        except OSError:
            try:
                path.unlink(missing_ok=True)
            except OSError as exc:
                raise FlatrackError(f"{path} is damaged ({why}) and cannot be removed: "
                                    f"{exc.strerror or exc}") from None
            target = path
        self.damaged.append(target)

    def _verify(self, files: list[Path], keep: bool = False) -> dict[Path, tuple[str, object, str]]:
        """Check ``files``; move the damaged ones aside; raise for a run of another base scenario.

        Returns ``path -> (verdict, payload, why)`` where the payload of a good file
        is its table (``keep``) or its ``[(run_id, status), ...]``.
        """
        stats = {}
        for f in files:
            try:
                st = f.lstat()
                stats[f] = (st.st_ino, st.st_size, st.st_mtime_ns)
            except OSError:
                stats[f] = None

        def check(f):
            verdict, table, why = self._check(f)
            if verdict == "ok" and not keep:
                return verdict, list(zip(table.column("run_id").to_pylist(),
                                         table.column("status").to_pylist())), why
            return verdict, table, why

        # Reading many small files is latency-bound; pyarrow releases the GIL, so a few threads help
        # (about 0.5 ms per one-row file on two cores).
        if len(files) > 8:
            with ThreadPoolExecutor(max_workers=4) as pool:
                checked = dict(zip(files, pool.map(check, files)))
        else:
            checked = {f: check(f) for f in files}
        moved = 0
        for f, (verdict, _, why) in checked.items():
            if verdict == "foreign":
                raise FlatrackError(f"{f} holds a run of a sweep over a different base scenario (hash {why}, "
                                    f"this one {self.base_hash}); use another --out directory")
            if verdict == "damaged":
                try:
                    st = f.lstat()
                    same = stats[f] == (st.st_ino, st.st_size, st.st_mtime_ns)
                except OSError:
                    same = False
                if same:                # not replaced by a good file since it was read
                    self._set_aside(f, why)
                    moved += 1
        if moved:
            self.notes.append(f"{moved} damaged run file{'s' if moved != 1 else ''} (truncated, empty or "
                              f"unreadable) moved to {self.damaged_dir}; "
                              f"{'their runs are' if moved != 1 else 'its run is'} redone")
        return checked

    def _verify_all(self) -> dict[str, str]:
        checked = self._verify(self._run_files())
        status: dict[str, str] = {}
        self._holders = {}
        for f, (verdict, pairs, _) in checked.items():
            if verdict != "ok":
                continue
            for rid, st in pairs:
                self._holders.setdefault(rid, []).append(f)
                if status.get(rid) != "ok":        # a run stored twice (two writers): ok wins
                    status[rid] = st
        return status

    def finished(self) -> set[str]:
        """Run ids with a stored row that reads back whole (damaged files are moved aside)."""
        self._status = self._verify_all()
        return set(self._status)

    def statuses(self) -> dict[str, str]:
        """``run_id -> status`` of the runs verified by the last :meth:`open` or :meth:`finished`."""
        return dict(self._status)

    def drop_failed(self) -> set[str]:
        """Remove the rows of the runs stored as failed (for ``--retry-failed``); return their run ids.

        A file holding failed and finished runs is replaced by a chunk file of the finished ones
        (written atomically) before it is removed: a process killed in between leaves both files,
        whose common rows :meth:`read_runs` keeps once.
        """
        failed = {rid for rid, st in self._status.items() if st != "ok"}
        files = sorted({f for rid in failed for f in self._holders.get(rid, [])})
        for f in files:
            verdict, table, _ = self._check(f)
            if verdict != "ok":
                continue                # gone or replaced since open(): the next open() sorts it out
            keep = pc.equal(table.column("status"), "ok")
            kept = table.filter(pc.fill_null(keep, False))
            if kept.num_rows:
                self._write_table(kept)
            f.unlink(missing_ok=True)
        for rid in failed:
            self._status.pop(rid, None)
        return failed

    # ------------------------------------------------------------------ writing and reading

    def write(self, row: dict) -> Path:
        """Store one run's row as a one-row file named by its run id (the layout of earlier versions)."""
        return self._write_table(_rows_table([row]), self.runs_dir / f"{row['run_id']}.parquet")

    def write_rows(self, rows: list[dict]) -> Path:
        """Store the rows of finished runs (a task's chunk) as one chunk file, atomically.

        The file is named by :func:`chunk_name` of its run ids and carries the base-scenario hash.
        """
        if not rows:
            raise ValueError("write_rows needs at least one row")
        try:
            table = _rows_table(rows)
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise FlatrackError(f"{self.runs_dir}: the runs of a chunk disagree on a column's type ({exc})") from None
        return self._write_table(table)

    def _write_table(self, table: pa.Table, final: Path | None = None) -> Path:
        """Write ``table`` (temporary file + os.replace) with the base-scenario hash; default name: its chunk name."""
        if final is None:
            final = self.runs_dir / f"{chunk_name(table.column('run_id').to_pylist())}.parquet"
        # No pandas metadata and no column statistics (useless here): about 8 kB for one row
        # instead of 23 kB.
        table = table.replace_schema_metadata(
            None if self.base_hash is None else {BASE_HASH_KEY: self.base_hash.encode()})
        with atomic_output(final) as fh:
            pq.write_table(table, fh, write_statistics=False)
        return final

    def read_runs(self, run_ids=None) -> pd.DataFrame:
        """All stored rows (or those of ``run_ids``), sorted by ``run_index``, each run once;
        damaged files are moved aside."""
        files = self._run_files()
        wanted = None if run_ids is None else set(run_ids)
        if wanted is not None:
            files = [f for f in files if f.stem.startswith(CHUNK_PREFIX) or f.stem in wanted]
        # In slices, so that a million one-row tables never sit in memory at once.
        parts = []
        for i in range(0, len(files), _SLICE):
            checked = self._verify(files[i:i + _SLICE], keep=True)
            tables = [table for verdict, table, _ in checked.values() if verdict == "ok"]
            if tables:
                parts.append(self._concat(tables))
        if not parts:
            return pd.DataFrame(columns=list(_ID_COLUMNS))
        table = self._concat(parts)
        if wanted is not None:
            ids = table.column("run_id")
            table = table.filter(pc.is_in(ids, value_set=pa.array(sorted(wanted), ids.type)))
        df = table.to_pandas()
        # A run stored twice (two writers, or --retry-failed killed half-way) is kept once, ok first.
        order = df.assign(_failed=df["status"] != "ok").sort_values(["run_index", "_failed"], kind="stable")
        df = order.drop(columns="_failed").drop_duplicates("run_id", keep="first")
        return df.reset_index(drop=True)

    def _concat(self, tables: list) -> pa.Table:
        # Failed runs have no metric columns: unify the schemas (missing values become null).
        try:
            return pa.concat_tables([t.replace_schema_metadata(None) for t in tables], promote_options="default")
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise FlatrackError(f"{self.runs_dir}: the run files disagree on a column's type ({exc}); "
                                "move the runs of the other sweep out or use another --out directory") from None

    def consolidate(self, run_ids, name: str = "results.parquet") -> tuple[Path, pd.DataFrame]:
        """Write ``name`` (default ``results.parquet``) with the rows of ``run_ids`` (atomically); return it and the rows."""
        df = self.read_runs(run_ids)
        path = self.dir / name
        with atomic_output(path) as fh:
            df.to_parquet(fh, index=False)
        return path, df
