"""What every ``flatrack`` subcommand shares: exit statuses and the checks made before any work starts.

This module imports no subcommand (``apps/cli.py`` imports them and they import this), so the
command line has no import circle; ``tests/test_import_graph.py`` keeps it so.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from flatrack.cpus import cpu_count
from flatrack.errors import FlatrackError
from flatrack.safe_files import OutputError

__all__ = ["EXIT_OK", "EXIT_FAILURE", "EXIT_USAGE", "WORKERS_PER_CPU", "prepare_out", "check_workers",
           "os_error_text"]

EXIT_OK = 0
#: A run that failed for another reason than its input (a report section, a missing optional library).
EXIT_FAILURE = 1
#: Bad input: a scenario, a model, an option.
EXIT_USAGE = 2

#: Local workers per CPU at most: more buys nothing and, as processes, can exhaust the memory.
WORKERS_PER_CPU = 8


def prepare_out(path: str | Path, option: str = "--out") -> Path:
    """Create the output directory and check that it can be written, before any work starts.

    A path that is a file, cannot be created or is not writable is one
    :class:`FlatrackError` line naming the option and the path (exit status 2).
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise FlatrackError(f"{option} {out}: is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FlatrackError(f"{option} {out}: cannot create the directory ({exc.strerror or exc})") from None
    try:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".flatrack-write-test-"):
            pass
    except OSError as exc:
        raise FlatrackError(f"{option} {out}: the directory is not writable ({exc.strerror or exc})") from None
    return out


def check_workers(workers: int | None, option: str = "--workers") -> int | None:
    """``workers`` when it is None or 1 to :data:`WORKERS_PER_CPU` per CPU of this machine, else one
    :class:`FlatrackError` line naming the option (checked before any work starts)."""
    if workers is None:
        return None
    most = WORKERS_PER_CPU * cpu_count()
    if not 1 <= workers <= most:
        raise FlatrackError(f"{option} must be 1 to {most} on this machine ({WORKERS_PER_CPU} per CPU), "
                            f"got {workers}")
    return workers


def os_error_text(exc: OSError) -> str:
    """The one line of an operating-system failure, naming the file whenever there is one.

    An output that could not be written (:class:`flatrack.safe_files.OutputError`) says
    ``cannot write OUT/metrics.json: No space left on device``; another error with a file
    ``PATH: reason`` (``PATH -> OTHER: reason`` for a rename); one without a file its reason alone.
    """
    if isinstance(exc, OutputError):
        return str(exc)
    reason = exc.strerror or str(exc) or type(exc).__name__
    if not exc.filename:
        return reason
    names = f"{exc.filename} -> {exc.filename2}" if exc.filename2 else f"{exc.filename}"
    return f"{names}: {reason}"
