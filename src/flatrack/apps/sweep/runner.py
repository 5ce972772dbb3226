"""Running a sweep on local worker threads or processes, or on a Dask ``distributed`` cluster.

The runs of one parameter point are grouped in chunks (several seeds); a chunk
is one task. For sensor-based scenarios the seeds of a chunk are simulated as
one vectorised batch (:func:`flatrack.simulation.sensing.simulate_batch`); other
scenarios run :func:`flatrack.simulate` once per seed (they are
deterministic, so their seeds repeat the same run). The client collects
finished tasks as they complete and stores each one's rows at once, as one
chunk file (:class:`~flatrack.apps.sweep.store.ResultStore`); a run that raises
is stored with ``status = "error"`` and its message, and the sweep goes on.

Local workers are threads of this process when every run goes to the compiled
C sensor loop, which releases the interpreter lock (:func:`runs_on_c_loop`),
and the worker processes of a Dask ``LocalCluster`` otherwise.
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from flatrack.apps.cli_common import check_scheduler, no_run_finished
from flatrack.cpus import cpu_count
from flatrack.errors import FlatrackError
from flatrack.extras import require
from flatrack.strict_json import dumps as json_dumps
from flatrack.apps.sweep.spec import Run, SweepSpec, build_scenario

__all__ = ["run_chunk", "run_merged_chunk", "run_sweep", "runs_on_c_loop", "SweepOutcome", "plan_chunks",
           "MERGEABLE"]

#: Disturbance fields that :func:`flatrack.simulation.sensing.simulate_batch` accepts per robot: a sweep over
#: these only runs many parameter points in one vectorised batch.
MERGEABLE = ("wheel_radius_scale", "track_width_scale", "longitudinal_slip", "lateral_slip_s", "accel_std",
             "accel_time_constant_s", "wheel_speed_max", "wheel_accel_max")


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= 2000 else text[:1997] + "..."


def _row(run: tuple, params: dict, status: str, error: str, metrics: dict | None, elapsed: float) -> dict:
    index, rid, point, seed = run
    row = {"run_index": index, "run_id": rid, "point": point, "seed": seed, "status": status,
           "error": error, "elapsed_s": elapsed, "params_json": json_dumps(params, sort_keys=True)}
    for key, value in params.items():
        row[key] = value
    if metrics:
        for key, value in metrics.items():
            if key not in row:
                row[key] = value
    return row


def run_chunk(base: dict, source: str, base_dir: str, params: dict, runs: list[tuple],
              backend: str = "auto") -> list[dict]:
    """Simulate the runs of one parameter point; never raises for a failing run.

    Parameters
    ----------
    base : dict
        Base scenario table.
    source, base_dir : str
        Scenario file path and its directory (for relative paths inside it).
    params : dict
        Dotted-key parameter values of this point.
    runs : list of (run_index, run_id, point, seed)
    backend : {"auto", "python", "c"}
        See :func:`flatrack.simulate`; a worker runs the C loop on one thread (one worker per core).

    Returns
    -------
    list of dict
        One row per run: identification, parameters, status, error text, metrics.
    """
    started = time.perf_counter()
    try:
        scenario = build_scenario(base, params, source, Path(base_dir))
    except Exception as exc:  # noqa: BLE001 - every failure becomes a stored row
        return [_row(r, params, "error", _error_text(exc), None, 0.0) for r in runs]
    rows = []
    if scenario.sensing is not None:
        from flatrack.simulation.sensing.loop import simulate_batch  # noqa: PLC0415

        try:
            batch = simulate_batch(scenario, [r[3] for r in runs], backend=backend, threads=1, series=False)
            each = (time.perf_counter() - started) / len(runs)
            return [_row(r, params, "ok", "", m, each) for r, m in zip(runs, batch.metrics)]
        except Exception:  # noqa: BLE001 - retry one by one so that only the failing seeds fail
            pass
        for r in runs:
            t0 = time.perf_counter()
            try:
                m = simulate_batch(scenario, [r[3]], backend=backend, threads=1, series=False).metrics[0]
                rows.append(_row(r, params, "ok", "", m, time.perf_counter() - t0))
            except Exception as exc:  # noqa: BLE001
                rows.append(_row(r, params, "error", _error_text(exc), None, time.perf_counter() - t0))
        return rows
    from flatrack.api import simulate  # noqa: PLC0415

    for r in runs:
        t0 = time.perf_counter()
        try:
            m = simulate(scenario, backend=backend).metrics
            rows.append(_row(r, params, "ok", "", m, time.perf_counter() - t0))
        except Exception as exc:  # noqa: BLE001
            rows.append(_row(r, params, "error", _error_text(exc), None, time.perf_counter() - t0))
    return rows


def run_merged_chunk(base: dict, source: str, base_dir: str, runs: list[tuple], backend: str = "auto") -> list[dict]:
    """Simulate runs of several points that differ only in :data:`MERGEABLE` disturbances, as one batch.

    ``runs`` is a list of ``(run_index, run_id, point, seed, params)``. Falls back to
    :func:`run_chunk` per point if the batch fails.
    """
    from flatrack.io.tables import Section  # noqa: PLC0415
    from flatrack.simulation.sensing.loop import simulate_batch  # noqa: PLC0415
    from flatrack.io.sensing_sections import parse_disturbances  # noqa: PLC0415
    from flatrack.apps.sweep.spec import apply_parameters  # noqa: PLC0415

    started = time.perf_counter()
    rows: dict[int, dict] = {}
    valid = []
    specs = {}
    for r in runs:
        key = json.dumps(r[4], sort_keys=True)
        if key not in specs:
            try:
                table = apply_parameters(base, r[4]).get("disturbances", {})
                specs[key] = parse_disturbances(Section(source, "disturbances", table))
            except Exception as exc:  # noqa: BLE001
                specs[key] = exc
        if isinstance(specs[key], Exception):
            rows[r[0]] = _row(r[:4], r[4], "error", _error_text(specs[key]), None, 0.0)
        else:
            valid.append((r, specs[key]))
    if valid:
        try:
            scenario = build_scenario(base, valid[0][0][4], source, Path(base_dir))
            fields = sorted({k.split(".", 1)[1] for r, _ in valid for k in r[4]})
            overrides = {f: [getattr(d, f) for _, d in valid] for f in fields}
            batch = simulate_batch(scenario, [r[3] for r, _ in valid], disturbance_overrides=overrides,
                                   backend=backend, threads=1, series=False)
            each = (time.perf_counter() - started) / len(runs)
            for (r, _), m in zip(valid, batch.metrics):
                rows[r[0]] = _row(r[:4], r[4], "ok", "", m, each)
        except Exception:  # noqa: BLE001 - redo point by point so that only failing runs fail
            by_point: dict[int, list] = {}
            for r, _ in valid:
                by_point.setdefault(r[2], []).append(r)
            for point_runs in by_point.values():
                for row in run_chunk(base, source, base_dir, point_runs[0][4], [r[:4] for r in point_runs],
                                     backend):
                    rows[row["run_index"]] = row
    return [rows[r[0]] for r in runs]


def mergeable(spec: SweepSpec) -> bool:
    """True when every swept parameter is a per-robot disturbance of a sensor-based scenario."""
    return all(p.startswith("disturbances.") and p.split(".", 1)[1] in MERGEABLE for p in spec.parameters)


def plan_chunks(spec: SweepSpec, pending: list[Run], workers: int, max_chunk: int = 25,
                max_merged: int = 50) -> list[list[Run]]:
    """Group pending runs into tasks.

    Normally a chunk holds seeds of one point (at most ``max_chunk``); when only
    :data:`MERGEABLE` disturbances are swept, a chunk spans points (at most
    ``max_merged`` runs). Chunks are smaller when there are few runs, so that
    every worker gets several tasks (about four each).
    """
    share = math.ceil(len(pending) / max(1, 4 * workers))
    if mergeable(spec):
        size = max(1, min(max_merged, share))
        return [pending[i:i + size] for i in range(0, len(pending), size)]
    size = max(1, min(max_chunk, share))
    by_point: dict[int, list[Run]] = {}
    for run in pending:
        by_point.setdefault(run.point, []).append(run)
    chunks = []
    for runs in by_point.values():
        for i in range(0, len(runs), size):
            chunks.append(runs[i:i + size])
    return chunks


@dataclass
class SweepOutcome:
    """What a sweep call did."""

    total: int
    skipped: int
    done: int
    failed: int
    wall_time_s: float
    results: Path
    summary: Path | None
    notes: list = field(default_factory=list)    #: what the store repaired, one line each
    damaged: int = 0                             #: damaged run files moved aside (their runs redone)
    #: When no run of the sweep finished (every one raised), the line saying so
    #: (:func:`~flatrack.apps.cli_common.no_run_finished`); None otherwise.
    unfinished: str | None = None


def _quiet_logs() -> None:
    for name in ("distributed", "distributed.worker", "distributed.scheduler", "distributed.nanny",
                 "distributed.core", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.ERROR)


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              processes: bool | None = None, progress: bool = True, summary: bool = True,
              retry_failed: bool = False, say: Callable[[str], None] | None = None,
              max_chunk: int = 25, task: Callable | None = None, inline: bool = False,
              results_name: str = "results.parquet", backend: str = "auto") -> SweepOutcome:
    """Run (or resume) a sweep and write its results store.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path
        Results directory (see :mod:`flatrack.apps.sweep.store`).
    scheduler : str, optional
        Address ``tcp://HOST:PORT`` of an existing Dask scheduler; default a
        ``LocalCluster`` on this machine.
    workers : int, optional
        Local cluster worker count (one thread each); default the CPU count.
    processes : bool, optional
        Local workers in processes (a Dask ``LocalCluster``) or threads of this process (a thread
        pool, no Dask). Default: threads when every run goes to the compiled C sensor loop
        (:func:`runs_on_c_loop`; it releases the interpreter lock) and no ``task`` is given,
        processes otherwise.
    progress : bool
        Show a progress bar (runs done, failed, remaining, rate) on stderr.
    retry_failed : bool
        Rerun runs stored as failed instead of skipping them.
    task : callable, optional
        Runs one chunk instead of the scenario simulation: ``task(params, runs)``
        with the point's parameters and its ``(run_index, run_id, point, seed)``
        tuples, returning one row dict per run (with those four keys, ``status``
        and ``error``); it must be picklable for a cluster. Other studies (the
        controller comparison) reuse the store, the chunking and the cluster this way.
    inline : bool
        Run the chunks one after the other in this process (no cluster).
    results_name : str
        File name of the consolidated table in ``out_dir``.
    backend : {"auto", "python", "c"}
        Simulator of the runs (see :func:`flatrack.simulate`): ``auto`` runs sensor scenarios on
        the C loop where it applies.
    """
    from flatrack.apps.sweep.store import ResultStore  # noqa: PLC0415 (pandas and pyarrow: not in the workers)

    check_scheduler(scheduler, "scheduler")
    say = say or (lambda message: None)
    started = time.perf_counter()
    store = ResultStore(out_dir)
    store.open({"name": spec.name, "sweep_file": spec.source, "scenario": str(spec.scenario_path),
                "base_hash": spec.base_hash, "parameters": spec.parameters, "mode": spec.mode,
                "points": len(spec.points), "seeds": spec.seeds, "runs": len(spec.runs)})
    # Said once the store is verified: a refused directory is then the only line of output.
    say(f"{spec.name}: {len(spec.points)} points x {len(spec.seeds)} seeds = {len(spec.runs)} runs -> {out_dir}")
    for note in store.notes:
        say(note)
    finished = set(store.statuses())     # runs whose file read back whole (damaged ones were moved aside)
    if retry_failed and finished:
        finished -= store.drop_failed()
    pending = [r for r in spec.runs if r.run_id not in finished]
    skipped = len(spec.runs) - len(pending)
    if processes is None and pending and not inline and not scheduler:
        processes = task is not None or not runs_on_c_loop(spec, backend)
    if pending and not inline:
        _prefetch(summary)
    done = failed = 0
    closing = None
    if pending and inline:
        done, failed = _execute_inline(spec, store, pending, task, backend)
    elif pending:
        done, failed, closing = _execute(spec, store, pending, skipped, scheduler, workers, processes, progress,
                                         say, max_chunk, task, backend)
    try:
        return _finish(spec, store, summary, say, started, skipped, done, failed, results_name)
    finally:
        if closing is not None:
            closing.join()


def _prefetch(summary: bool) -> None:
    """Import what consolidation and the summary need in a background thread while the workers run.

    The main thread only waits for results then, and the workers' C loop leaves the interpreter
    lock free most of the time, so the imports (pandas, matplotlib: about half a second of CPU)
    use time that would otherwise pass on one core after the runs. A failed import is left for
    the real import to report.
    """
    names = ["pandas"] + (["matplotlib.figure", "matplotlib.backends.backend_agg"] if summary else [])

    def load():
        for name in names:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001, S112 - reported by the import that needs it
                return

    threading.Thread(target=load, name="flatrack-sweep-imports", daemon=True).start()


def _finish(spec, store, summary, say, started, skipped, done, failed, results_name) -> SweepOutcome:
    """Consolidate the store and write the summary (while the cluster shuts down)."""
    seen = len(store.notes)
    results, rows = store.consolidate([r.run_id for r in spec.runs], results_name)
    for note in store.notes[seen:]:
        say(note)
    summary_path = None
    if summary:
        from flatrack.apps.sweep.summary import write_summary  # noqa: PLC0415

        summary_path = write_summary(spec, rows, store.dir)
    return SweepOutcome(total=len(spec.runs), skipped=skipped, done=done, failed=failed,
                        wall_time_s=time.perf_counter() - started, results=results, summary=summary_path,
                        notes=list(store.notes), damaged=len(store.damaged),
                        unfinished=no_run_finished(spec.source, rows, "sweep", summary_path or results))


def _execute_inline(spec, store, pending, task, backend) -> tuple[int, int]:
    """Every pending run in this process, one chunk per point."""
    done = failed = 0
    by_point: dict[int, list[Run]] = {}
    for run in pending:
        by_point.setdefault(run.point, []).append(run)
    base_dir = str(spec.scenario_path.parent)
    for chunk in by_point.values():
        runs = [(r.index, r.run_id, r.point, r.seed) for r in chunk]
        rows = (task(chunk[0].params, runs) if task is not None
                else run_chunk(spec.base, str(spec.scenario_path), base_dir, chunk[0].params, runs, backend))
        store.write_rows(rows)
        for row in rows:
            done, failed = (done + 1, failed) if row["status"] == "ok" else (done, failed + 1)
    return done, failed


def runs_on_c_loop(spec: SweepSpec, backend: str = "auto", sample: int = 100) -> bool:
    """True when the sweep's runs go to the compiled C sensor loop (which releases the interpreter lock).

    A sweep over :data:`MERGEABLE` disturbances only is decided by its first point; otherwise up to
    ``sample`` points spread over the sweep are built and checked (about 2 ms each). The answer only
    chooses threads or processes for the local workers: the results are the same either way.
    """
    if backend == "python" or not spec.points:
        return False
    from flatrack.simulation.sensing import backend_c  # noqa: PLC0415 (compiled extension)

    points = (spec.points[:1] if mergeable(spec)
              else spec.points[::max(1, math.ceil(len(spec.points) / sample))])
    for params in points:
        try:
            scenario = spec.scenario(params)
        except Exception:  # noqa: BLE001 - a point that fails is stored as failed; it decides nothing
            continue
        if scenario.sensing is None or backend_c.unsupported(scenario) is not None:
            return False
    return True


class _Threads:
    """Local thread workers with the part of a Dask client that :func:`_execute` uses."""

    def __init__(self, n_workers: int):
        # The chunks' imports done here, once: the worker threads then never import concurrently
        # with each other or with the background imports of _prefetch.
        for name in ("flatrack.simulation.sensing.loop", "flatrack.io.sensing_sections", "flatrack.api"):
            importlib.import_module(name)
        self.pool = ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="flatrack-sweep")

    def submit(self, fn, *args, pure=False):  # noqa: ARG002 - Dask's signature
        return self.pool.submit(fn, *args)

    @staticmethod
    def as_completed(futures):
        from concurrent.futures import as_completed  # noqa: PLC0415

        return as_completed(futures)

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


def _connect(scheduler, workers, processes, say):
    """``(client, cluster, as_completed, n_workers)``: an existing scheduler, a local cluster of worker
    processes, or local threads (no Dask at all: a cluster of threads would only add its start-up)."""
    n_workers = workers or cpu_count()
    if not scheduler and not processes:
        client = _Threads(n_workers)
        say(f"local workers: {n_workers} threads")
        return client, None, client.as_completed, n_workers
    dd = require("distributed", "dask.distributed", feature="a Dask cluster (--scheduler, worker processes)")[1]
    Client, LocalCluster, as_completed = dd.Client, dd.LocalCluster, dd.as_completed
    _quiet_logs()
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise FlatrackError(f"cannot connect to the Dask scheduler {scheduler}: {' '.join(str(exc).split())}") \
                from None
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        say(f"connected to {scheduler} ({n_workers} workers)")
    else:
        # ":0": the scheduler's HTTP server on a free port. With None it still binds 8787, and when that is
        # taken (another cluster on the machine) Dask warns on stderr, several lines around the error line.
        # CRITICAL: a worker whose heartbeat meets the scheduler already closing logs an ERROR with a
        # traceback on stderr (a race of Dask's shutdown on a loaded machine); a run's own failure comes
        # back as its task's exception, a lost worker as KilledWorker, neither through these logs.
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.CRITICAL)
        client = Client(cluster)
        say(f"local Dask cluster: {n_workers} worker processes")
    return client, cluster, as_completed, n_workers


def _submit_all(client, spec, chunks, task, backend) -> dict:
    base_dir = str(spec.scenario_path.parent)
    futures = {}
    merged = task is None and mergeable(spec)
    for chunk in chunks:
        runs = [(r.index, r.run_id, r.point, r.seed) for r in chunk]
        if task is not None:
            fut = client.submit(task, chunk[0].params, runs, pure=False)
        elif merged:
            runs = [run + (r.params,) for run, r in zip(runs, chunk)]
            fut = client.submit(run_merged_chunk, spec.base, str(spec.scenario_path), base_dir, runs, backend,
                                pure=False)
        else:
            fut = client.submit(run_chunk, spec.base, str(spec.scenario_path), base_dir, chunk[0].params,
                                runs, backend, pure=False)
        futures[fut] = chunk
    return futures


def _execute(spec, store, pending, skipped, scheduler, workers, processes, progress, say, max_chunk, task=None,
             backend="auto"):
    tqdm = require("tqdm", feature="a sweep's progress bar").tqdm

    client, cluster, as_completed, n_workers = _connect(scheduler, workers, processes, say)
    done = failed = 0
    # The chunk files are written by a thread (Parquet encoding releases the interpreter lock), so
    # that the client keeps up with the workers.
    writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flatrack-store")
    writes: list = []
    try:
        futures = _submit_all(client, spec, plan_chunks(spec, pending, n_workers, max_chunk), task, backend)
        bar = tqdm(total=len(spec.runs), initial=skipped, unit="run", disable=not progress,
                   file=sys.stderr, dynamic_ncols=True, desc=spec.name[:30])
        remaining = len(pending)
        for fut in as_completed(list(futures)):
            chunk = futures.pop(fut)
            try:
                rows = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker or unpicklable result
                rows = [_row((r.index, r.run_id, r.point, r.seed), r.params, "error", _error_text(exc), None, 0.0)
                        for r in chunk]
            writes.append(writer.submit(store.write_rows, rows))
            for row in rows:
                if row["status"] == "ok":
                    done += 1
                else:
                    failed += 1
                remaining -= 1
            bar.set_postfix(done=done + skipped, failed=failed, remaining=remaining, refresh=False)
            bar.update(len(rows))
            if hasattr(fut, "release"):
                fut.release()
        for write in writes:
            write.result()  # every row on disk (a failed write is an error of the sweep)
        bar.close()
    except BaseException:
        _close(client, cluster)
        raise
    finally:
        writer.shutdown(wait=True)
    # Every result is stored: the cluster shuts down (about a second) while the caller consolidates.
    closing = threading.Thread(target=_close, args=(client, cluster), name="flatrack-sweep-close")
    closing.start()
    return done, failed, closing


def _close(client, cluster) -> None:
    client.close()
    if cluster is not None:
        cluster.close()
