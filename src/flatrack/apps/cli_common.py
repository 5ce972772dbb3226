"""What every ``flatrack`` subcommand shares: exit statuses and the checks made before any work starts.

This module imports no subcommand (``apps/cli.py`` imports them and they import this), so the
command line has no import circle; ``tests/test_import_graph.py`` keeps it so.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

from flatrack.cpus import cpu_count
from flatrack.errors import FlatrackError
from flatrack.safe_files import OutputError

__all__ = ["EXIT_OK", "EXIT_FAILURE", "EXIT_USAGE", "WORKERS_PER_CPU", "SCHEDULER_SCHEMES", "prepare_out",
           "check_workers", "os_error_text", "check_scheduler", "check_option", "no_run_finished"]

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


#: Address schemes of a Dask scheduler that ``--scheduler`` accepts (``HOST:PORT`` alone means tcp).
SCHEDULER_SCHEMES = ("tcp", "tls")
#: A host name or IPv4 address (letters, digits, dots, hyphens), or an IPv6 address in brackets.
_HOST = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.-]{0,252})|\[[0-9A-Fa-f:.]{2,45}\]")


def check_scheduler(address: str | None, option: str = "--scheduler") -> str | None:
    """``address`` when it is None or ``SCHEME://HOST:PORT`` (a scheme of :data:`SCHEDULER_SCHEMES`, a port
    1 to 65535), else one :class:`FlatrackError` line naming the option (checked before any work starts)."""
    if address is None:
        return None
    shown = repr(address) if len(address) <= 200 else repr(address[:200]) + "..."
    text = address if "://" in address else f"tcp://{address}"
    expected = f"must be {'|'.join(SCHEDULER_SCHEMES)}://HOST:PORT (a port 1 to 65535), got {shown}"
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError:                                # a port that is no number or beyond 65535, a bad bracket
        raise FlatrackError(f"{option} {expected}") from None
    host = parts.netloc.rpartition(":")[0]
    if (parts.scheme not in SCHEDULER_SCHEMES or port is None or not 1 <= port <= 65535
            or not _HOST.fullmatch(host) or parts.path or parts.query or parts.fragment or "@" in parts.netloc):
        raise FlatrackError(f"{option} {expected}")
    return address


def check_option(option: str, name: str, value):
    """``value`` of command-line option ``option`` read as the declared parameter ``name`` (dotted, e.g.
    ``"controller.observer.bandwidth"``) is read from a file: the same default, range and policy caps
    (:meth:`flatrack.core.parameters.Param.read`); None stays None. A value out of range is one
    :class:`~flatrack.errors.ScenarioError` line ``OPTION: NAME: what is wrong``."""
    if value is None:
        return None
    from flatrack.core.parameters import param  # noqa: PLC0415 (the registry only where an option is read)
    from flatrack.io.tables import Section  # noqa: PLC0415

    declared = param(name)
    return declared.read(Section(option, declared.table, {declared.key: value}))


def no_run_finished(source: str, table, what: str, report) -> str | None:
    """None when some run of ``table`` (rows with ``status`` and ``error``) finished; when every run raised,
    the one line naming the first error and the ``report`` that lists them, which the command raises as a
    :class:`~flatrack.apps.tasks.TaskError` (exit status 1): a study of which no run finished has no result."""
    if not len(table) or (table["status"] == "ok").any():
        return None
    first = " ".join(str(table.loc[table["status"] != "ok", "error"].iloc[0]).split())
    return f"{source}: every run of the {what} raised (the first: {first[:300]}); {report} lists them"
