"""Independent report tasks run side by side in forked worker processes.

``flatrack paper`` is a set of sections that do not depend on one another
(the cases, the sensor-based studies, the physics runs, ...) and a few that
need another's result (the robust section reads the sensor section's
mismatch study). :func:`run_tasks` runs them on a pool of forked processes,
one per CPU, handing each task the values of the tasks it waits for, so the
wall time is about the total over the CPUs rather than the sum. Each task
draws its own figures; only its return value (Markdown lines, numbers)
travels back, pickled.

- **Progress**: a task's ``say(message)`` writes one line to a pipe the
  parent reads and passes on to its own ``say`` as it arrives (a write of
  under ``PIPE_BUF`` bytes is atomic, so lines from two workers never mix).
- **Failures**: a task that raises gives one line, naming the task:
  :class:`flatrack.errors.FlatrackError` for bad input as raised, and
  :class:`TaskError` for anything else, a worker that died, or a value that
  cannot travel back. The other workers are stopped; nothing waits forever.
  When a worker dies, every task still running fails with it; the failure
  names the task that was running in the process that died (each worker
  says on the pipe which task it starts).
- Where processes cannot be forked (not POSIX) or there is one CPU, the tasks
  run here, one after another, in the order given.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from flatrack.cpus import cpu_count
from flatrack.errors import FlatrackError

__all__ = ["Task", "TaskError", "run_tasks", "pool_size", "cpu_count"]

#: Longest progress line sent from a worker, bytes: below POSIX's PIPE_BUF (512 at least, 4096 on Linux).
_LINE_BYTES = 500
#: First byte of a line that says which task a worker starts (``\x00<pid> <task name>``), not progress.
_STARTS = b"\x00"


class TaskError(FlatrackError):
    """A task failed for another reason than bad input (a bug, a crashed worker); one line."""


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(say, *args, *values of after)`` in a worker.

    Attributes
    ----------
    name : str
        Key of the task's value in :func:`run_tasks`'s result.
    title : str
        What a failure message calls it ("the sensor-based section").
    fn : callable
        A module-level function (it is sent to the worker by reference).
    args : tuple
        Its arguments after ``say`` (picklable).
    after : tuple of str
        Tasks whose values are appended to ``args``, in this order; the task starts when they are done.
    """

    name: str
    title: str
    fn: Callable
    args: tuple = ()
    after: tuple = ()


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_tasks(tasks: Sequence[Task], say: Callable[[str], None], workers: int | None = None):
    """Run ``tasks`` (in worker processes when possible); their values and durations.

    Parameters
    ----------
    tasks : sequence of Task
        In the order to start them (the longest first balances the CPUs best); a task's ``after``
        must name tasks listed before it.
    say : callable
        ``say(message)``: the progress lines of every task, as they come.
    workers : int, optional
        Worker processes (default: one per CPU, at most one per task); 1 runs the tasks here.

    Returns
    -------
    (dict, dict)
        Task name -> value, and task name -> its run time in its process, s.
    """
    names = [t.name for t in tasks]
    for i, t in enumerate(tasks):
        if names.count(t.name) > 1 or any(d not in names[:i] for d in t.after):
            raise ValueError(f"task {t.name!r}: duplicate, or waits for a task not listed before it")
    workers = pool_size(workers, len(tasks))
    if workers < 2:
        return _run_here(tasks, say)
    return _run_forked(tasks, say, workers)


def pool_size(workers: int | None, n_tasks: int) -> int:
    """Worker processes :func:`run_tasks` forks for ``n_tasks`` tasks (1: it runs them here, in turn)."""
    if os.name != "posix":
        return 1
    return max(1, min(cpu_count() if workers is None else workers, n_tasks))


def _outcome(fn, args, say):
    """``("ok", value, seconds)`` or ``("error", message, was_bad_input)``: exceptions as one line."""
    started = time.perf_counter()
    try:
        value = fn(say, *args)
    except FlatrackError as exc:
        return "error", str(exc), True
    except Exception as exc:  # noqa: BLE001 - every failure of a section becomes one line
        return "error", _one_line(exc), False
    return "ok", value, time.perf_counter() - started


def _raise(task: Task, message: str, bad_input: bool):
    if bad_input:
        raise FlatrackError(message)
    raise TaskError(f"{task.title} failed: {message}")


def _run_here(tasks, say):
    values, seconds = {}, {}
    for t in tasks:
        status, value, extra = _outcome(t.fn, t.args + tuple(values[d] for d in t.after), say)
        if status == "error":
            _raise(t, value, extra)
        values[t.name], seconds[t.name] = value, extra
    return values, seconds


# ------------------------------------------------------------------ worker side

_PIPE: int | None = None


def _worker_init(fd: int) -> None:
    global _PIPE
    _PIPE = fd
    # Ctrl-C reaches the whole process group: the parent stops the workers, which must not each
    # print a traceback of their own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_say(message: str) -> None:
    data = (" ".join(str(message).split()).encode()[:_LINE_BYTES - 1] + b"\n")
    os.write(_PIPE, data)


def _worker_call(name, fn, args):
    os.write(_PIPE, _STARTS + f"{os.getpid()} {name}".encode()[:_LINE_BYTES - 2] + b"\n")
    return _outcome(fn, args, _worker_say)


# ------------------------------------------------------------------ parent side

def _relay(fd: int, say, started: dict) -> None:
    """Pass the workers' lines on until every write end is closed (the workers have exited); the
    task each worker process started last goes into ``started`` (process id -> task name)."""
    pending = b""
    with os.fdopen(fd, "rb", buffering=0) as pipe:
        while chunk := pipe.read(65536):
            *lines, pending = (pending + chunk).split(b"\n")
            for line in lines:
                if line.startswith(_STARTS):
                    pid, _, name = line[1:].decode(errors="replace").partition(" ")
                    started[int(pid)] = name
                    continue
                try:
                    say(line.decode(errors="replace"))
                except Exception:  # noqa: BLE001 - keep draining, or a worker would block on a full pipe
                    pass


def _stop(pool) -> None:
    """Stop the pool's worker processes (this pool's own children, by their process ids)."""
    for process in list(getattr(pool, "_processes", {}).values()):
        if process.is_alive():
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def _run_forked(tasks, say, workers: int):
    import multiprocessing  # noqa: PLC0415
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait  # noqa: PLC0415

    read_fd, write_fd = os.pipe()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                               initializer=_worker_init, initargs=(write_fd,))
    started: dict[int, str] = {}
    relay = threading.Thread(target=_relay, args=(read_fd, say, started), name="flatrack-progress", daemon=True)
    values, seconds, running, waiting = {}, {}, {}, list(tasks)
    failed = None
    try:
        def start_ready():
            for t in [t for t in waiting if all(d in values for d in t.after)]:
                waiting.remove(t)
                running[pool.submit(_worker_call, t.name, t.fn, t.args + tuple(values[d] for d in t.after))] = t

        start_ready()
        processes = list(getattr(pool, "_processes", {}).values())  # forked at the first submit
        # The first submit forked every worker with a copy of the write end: close ours, so that the
        # relay sees the end of the pipe when the last worker exits (or dies).
        os.close(write_fd)
        write_fd = None
        relay.start()
        while running and failed is None:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: tasks.index(running[f])):
                t = running.pop(future)
                try:
                    status, value, extra = future.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker, a value that did not pickle
                    # None: attributed to the task of the worker that died, once the relay has read all.
                    failed = (t, f"its worker process stopped or its result could not be returned "
                                 f"({_one_line(exc)})", None)
                    break
                if status == "error":
                    failed = (t, value, extra)
                    break
                values[t.name], seconds[t.name] = value, extra
            if failed is None:
                start_ready()
    finally:
        if write_fd is not None:
            os.close(write_fd)
        if failed is not None or running or waiting:
            _stop(pool)
        else:
            pool.shutdown(wait=True)
        if relay.ident is not None:
            relay.join()
        else:
            os.close(read_fd)
    if failed is not None:
        if failed[2] is None:
            failed = (_died(processes, started, tasks) or failed[0],) + failed[1:]
        _raise(*failed)
    return values, seconds


def _died(processes, started: dict, tasks):
    """The task that was running in the one worker process that died (not stopped by the pool), if known."""
    dead = [p.pid for p in processes if p.exitcode not in (None, 0, -signal.SIGTERM)]
    names = {started.get(pid) for pid in dead}
    if len(dead) == 1 and None not in names:
        return next(t for t in tasks if t.name in names)
    return None
