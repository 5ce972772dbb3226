"""Reading input files with bounded time and memory.

Every file flatrack reads as input (scenario, model and sweep TOML files, CSV
references) goes through :func:`read_text`:

- only regular files are read: the path is ``stat``-ed before it is opened, and
  FIFOs, sockets, devices (``/dev/zero``) and directories are refused, so a
  read never blocks or runs without end;
- the size is checked against a cap before reading (:data:`TOML_MAX_BYTES`,
  :data:`CSV_MAX_BYTES`), and at most ``cap + 1`` bytes are ever read, so a
  file that grows (or is swapped) between the check and the read is refused
  too;
- the file is opened non-blocking and checked again on the open descriptor.

Every problem is a :class:`~flatrack.errors.ScenarioError` naming the file.
The caps are listed in ``docs/limits.md``.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from flatrack.errors import ScenarioError

__all__ = ["read_text", "TOML_MAX_BYTES", "CSV_MAX_BYTES", "describe_mode"]

#: Largest scenario, model or sweep file read, bytes (4 MiB).
TOML_MAX_BYTES = 4 * 1024 * 1024
#: Largest CSV reference read, bytes (64 MiB).
CSV_MAX_BYTES = 64 * 1024 * 1024


def describe_mode(mode: int) -> str:
    """What kind of file a ``st_mode`` is, in words ("a directory", "a FIFO", ...)."""
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a special file"


def _mib(size: int) -> str:
    return f"{size / (1024 * 1024):g} MiB"


def read_text(path: str | Path, max_bytes: int, *, encoding: str = "utf-8",
              source: str | None = None, not_found: str = "file not found") -> str:
    """The text of a regular file of at most ``max_bytes`` bytes.

    Parameters
    ----------
    path : str or Path
    max_bytes : int
        Size cap; larger files are refused without being read.
    encoding : str
        Text encoding (``"utf-8-sig"`` drops a byte-order mark).
    source : str, optional
        The name used in messages (default: ``path``).
    not_found : str
        The message for a missing file.

    Raises
    ------
    ScenarioError
        ``file not found``, ``cannot read (a FIFO (named pipe), not a regular file)``,
        ``is larger than 4 MiB``, ``cannot read (...)``, ``is not valid UTF-8 text``.
    """
    path = Path(path)
    name = str(path) if source is None else source
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(name, "", not_found) from None
    except (OSError, ValueError) as exc:
        raise ScenarioError(name, "", f"cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError(name, "", f"cannot read ({describe_mode(info.st_mode)}, not a regular file)")
    if info.st_size > max_bytes:
        raise ScenarioError(name, "", f"is larger than {_mib(max_bytes)} ({info.st_size} bytes)")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ScenarioError(name, "", f"cannot read ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):  # replaced between stat and open
            raise ScenarioError(name, "", f"cannot read ({describe_mode(info.st_mode)}, not a regular file)")
        chunks = []
        remaining = max_bytes + 1
        while remaining > 0:
            chunk = os.read(fd, min(remaining, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            remaining -= len(chunk)
    except OSError as exc:
        raise ScenarioError(name, "", f"cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise ScenarioError(name, "", f"is larger than {_mib(max_bytes)}")
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise ScenarioError(name, "", f"cannot read (not valid UTF-8 text: {exc.reason} at byte "
                                      f"{exc.start})") from None
