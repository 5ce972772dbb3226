"""The results store's chunk files: one file per finished task, named by the hash of its run ids.

The store's healing (damaged files, foreign hashes, temporary files, two writers) is tested on
both layouts, chunk files and the one-row files of earlier versions, in test_hostile_store.py;
here: what is particular to chunks (names, mixed layouts, a run stored twice, ``--retry-failed``
rewriting a chunk without its failed rows, a kill in the middle of that rewrite).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

from flatrack.apps.sweep import ResultStore
from flatrack.apps.sweep.store import BASE_HASH_KEY, chunk_name
from flatrack.errors import FlatrackError

BASE = {"base_hash": "aaaa"}


def row(i: int, status: str = "ok", **metrics) -> dict:
    r = {"run_index": i, "run_id": f"{i:016x}", "point": i // 2, "seed": i % 2, "status": status,
         "error": "" if status == "ok" else "ValueError: bad", "params_json": "{}"}
    if status == "ok":
        r.update({"max_deviation_m": 0.1 * i, **metrics})
    return r


def files(store: ResultStore) -> list:
    return sorted(p.name for p in store.runs_dir.glob("*.parquet") if not p.name.startswith("."))


def opened(tmp_path, manifest=BASE) -> ResultStore:
    store = ResultStore(tmp_path / "out")
    store.open(manifest)
    return store


def test_a_chunk_file_is_named_by_its_run_ids_and_reads_back_whole(tmp_path):
    store = opened(tmp_path)
    rows = [row(0), row(1, "error"), row(2, settling_time_s=None)]
    path = store.write_rows(rows)
    assert path.name == chunk_name([r["run_id"] for r in rows]) + ".parquet" and path.name.startswith("c-")
    assert files(store) == [path.name]
    table = pq.read_table(path)
    assert table.schema.metadata[BASE_HASH_KEY] == b"aaaa" and table.num_rows == 3
    again = opened(tmp_path)
    assert again.statuses() == {"0000000000000000": "ok", "0000000000000001": "error", "0000000000000002": "ok"}
    df = again.read_runs()
    assert list(df["run_index"]) == [0, 1, 2]
    assert math.isnan(df["max_deviation_m"][1]) and math.isnan(df["settling_time_s"][2])
    assert df["max_deviation_m"][2] == pytest.approx(0.2, rel=0, abs=0)


def test_chunk_names_depend_on_the_run_ids_and_their_order():
    assert chunk_name(["a", "b"]) != chunk_name(["b", "a"]) != chunk_name(["a"])
    assert chunk_name(["a", "b"]) == chunk_name(["a", "b"])


def test_a_chunk_renamed_or_with_a_row_removed_is_damaged(tmp_path):
    store = opened(tmp_path)
    path = store.write_rows([row(0), row(1)])
    renamed = path.with_name(chunk_name(["x"]) + ".parquet")
    os.replace(path, renamed)
    other = store.write_rows([row(2), row(3)])
    pq.write_table(pq.read_table(other).slice(0, 1), other)          # one row dropped, name unchanged
    again = opened(tmp_path)
    assert again.statuses() == {}
    assert len(list(again.damaged_dir.iterdir())) == 2
    assert any("2 damaged run files" in note for note in again.notes)


def test_one_row_files_of_earlier_versions_and_chunks_are_read_together(tmp_path):
    store = opened(tmp_path)
    store.write(row(0))                                  # the layout of earlier versions: DIR/runs/<run_id>.parquet
    assert files(store) == ["0000000000000000.parquet"]
    store.write_rows([row(1), row(2)])
    again = opened(tmp_path)
    assert sorted(again.statuses()) == [f"{i:016x}" for i in range(3)]
    _, df = again.consolidate([f"{i:016x}" for i in range(3)])
    assert list(df["run_index"]) == [0, 1, 2]
    _, only = again.consolidate(["0000000000000002", "0000000000000000"])
    assert list(only["run_index"]) == [0, 2]


def test_a_run_stored_twice_is_kept_once_and_ok_wins(tmp_path):
    store = opened(tmp_path)
    store.write_rows([row(0), row(1, "error")])
    store.write_rows([row(1), row(2)])                   # e.g. two writers on one directory
    again = opened(tmp_path)
    assert again.statuses()["0000000000000001"] == "ok"
    df = again.read_runs()
    assert list(df["run_index"]) == [0, 1, 2] and list(df["status"]) == ["ok"] * 3


def test_retry_failed_rewrites_chunks_without_their_failed_rows(tmp_path):
    store = opened(tmp_path)
    mixed = store.write_rows([row(0), row(1, "error"), row(2)])
    all_failed = store.write_rows([row(3, "error"), row(5, "error")])
    store.write(row(4, "error"))                         # a failed run in a one-row file
    store.write_rows([row(6)])
    again = opened(tmp_path)
    dropped = again.drop_failed()
    assert dropped == {f"{i:016x}" for i in (1, 3, 4, 5)}
    assert not mixed.exists() and not all_failed.exists()
    kept = chunk_name(["0000000000000000", "0000000000000002"]) + ".parquet"
    assert files(again) == sorted([kept, chunk_name(["0000000000000006"]) + ".parquet"])
    assert pq.read_table(again.runs_dir / kept).schema.metadata[BASE_HASH_KEY] == b"aaaa"
    assert sorted(again.statuses()) == [f"{i:016x}" for i in (0, 2, 6)]
    fresh = opened(tmp_path)
    assert sorted(fresh.statuses()) == [f"{i:016x}" for i in (0, 2, 6)] and not fresh.notes
    np.testing.assert_array_equal(fresh.read_runs()["max_deviation_m"], [0.0, 0.2, 0.6000000000000001])


def test_a_retry_killed_between_the_rewrite_and_the_removal_loses_nothing(tmp_path):
    # The finished rows are written to their new chunk before the old file goes: a kill in between
    # leaves both files; the runs are read once, and the failed one is still known as failed.
    store = opened(tmp_path)
    old = store.write_rows([row(0), row(1, "error"), row(2)])
    copy = old.read_bytes()
    opened(tmp_path).drop_failed()
    old.write_bytes(copy)                                # as if the process died before the unlink
    again = opened(tmp_path)
    assert again.statuses() == {"0000000000000000": "ok", "0000000000000001": "error", "0000000000000002": "ok"}
    df = again.read_runs()
    assert list(df["run_index"]) == [0, 1, 2] and df["run_id"].is_unique
    assert again.drop_failed() == {"0000000000000001"}
    assert sorted(opened(tmp_path).statuses()) == ["0000000000000000", "0000000000000002"]


def test_a_chunk_of_another_base_is_refused_with_one_line(tmp_path):
    store = opened(tmp_path)
    store.base_hash = "bbbb"
    path = store.write_rows([row(0), row(1)])
    with pytest.raises(FlatrackError, match=f"{path.name} holds a run of a sweep over a different base") as info:
        opened(tmp_path)
    assert "\n" not in str(info.value)
