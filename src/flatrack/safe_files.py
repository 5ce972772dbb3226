"""Every file flatrack opens: checked reads and atomic, symlink-safe writes.

Reading (:func:`open_checked`, :func:`read_bytes`, :func:`read_text`): a file is
read only if it is a **regular file within a size cap**, checked before it is
opened and again on the open descriptor:

- the path is ``stat``-ed (``lstat`` with ``follow_symlinks=False``) and FIFOs,
  sockets, character and block devices (``/dev/zero``, ``/dev/null``),
  directories (and, not following, symbolic links) are refused without being
  opened, so a read never blocks or runs without end;
- the file is opened with ``O_NONBLOCK`` (and ``O_NOFOLLOW`` when not following
  links), ``fstat``-ed, and refused unless it is still a regular file within the
  cap, so a file swapped between the check and the open is refused too;
- at most ``cap + 1`` bytes are ever read (a file that grows is refused).

Every refusal is one :class:`~flatrack.errors.ScenarioError` naming the path and
what it is: ``cannot read (a FIFO (named pipe), not a regular file)``. The caps
are the callers' (``flatrack.core.limits``); ``docs/limits.md`` lists them.

Writing (:func:`atomic_output`, :func:`write_bytes`, :func:`write_text`): every
output is written to a private temporary file in its own folder (created with
``O_EXCL | O_NOFOLLOW``, so nothing planted there is followed) and renamed into
place with :func:`os.replace`. A symbolic link under the output's name is
replaced by the file, never followed; a process killed at any moment leaves the
old file or the new one, never half of one. An operating-system failure is an
:class:`OutputError` whose text names the output: ``cannot write
OUT/metrics.json: No space left on device``.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import secrets
import socket
import stat
from pathlib import Path
from typing import IO, Iterator

from flatrack.errors import ScenarioError

__all__ = ["open_checked", "read_bytes", "read_text", "describe_mode", "atomic_output", "write_bytes",
           "write_text", "output_folder", "temp_path", "TEMP_NAME", "HOST_TAG", "OutputError"]

#: A short tag of this host in temporary names, so that a writer tells its own host's files apart.
HOST_TAG = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
#: Temporary names made by :func:`temp_path`: ``.tmp-<pid>-<token>-<host>-<name>``.
TEMP_NAME = re.compile(r"^\.tmp-(?P<pid>\d+)-(?P<token>[0-9a-f]{12})-(?P<host>[0-9a-f]{8})-")
#: Bytes of the output's own name kept in a temporary name (a file name has at most 255).
_TEMP_NAME_KEEP = 200


#: Kinds of file that are not regular files, in words, by their ``stat`` test.
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link"))


def describe_mode(mode: int) -> str:
    """What kind of file a ``st_mode`` is, in words ("a directory", "a FIFO (named pipe)", ...)."""
    return next((words for test, words in _KINDS if test(mode)), "a special file")


def _size_text(size: int) -> str:
    mib = size / (1024 * 1024)
    return f"{mib:g} MiB" if mib >= 1 else f"{size} bytes"


def _os_reason(exc: BaseException) -> str:
    if getattr(exc, "errno", None) == errno.ELOOP:
        return "a symbolic link loop, or a symbolic link where none is followed"
    return getattr(exc, "strerror", None) or str(exc)


def _refuse_kind(name: str, info: os.stat_result, max_bytes: int) -> None:
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError(name, "", f"cannot read ({describe_mode(info.st_mode)}, not a regular file)")
    if info.st_size > max_bytes:
        raise ScenarioError(name, "", f"is larger than {_size_text(max_bytes)} ({info.st_size} bytes)")


def open_checked(path: str | Path, max_bytes: int, *, follow_symlinks: bool = True, source: str | None = None,
                 not_found: str = "file not found") -> IO[bytes]:
    """A binary file object on ``path``, checked to be a regular file of at most ``max_bytes`` bytes.

    Parameters
    ----------
    path : str or Path
    max_bytes : int
        Size cap, bytes; a larger file is refused without being read.
    follow_symlinks : bool
        False: a symbolic link (at the last component) is refused, as for files flatrack wrote itself.
    source : str, optional
        The name used in messages (default: ``path``).
    not_found : str
        The message for a missing file.

    Raises
    ------
    ScenarioError
        ``file not found``, ``cannot read (a FIFO (named pipe), not a regular file)``,
        ``is larger than 4 MiB (... bytes)``, ``cannot read (<OS reason>)``.
    """
    name = str(path) if source is None else source
    try:
        info = os.stat(path, follow_symlinks=follow_symlinks)
    except FileNotFoundError:
        raise ScenarioError(name, "", not_found) from None
    except (OSError, ValueError) as exc:
        raise ScenarioError(name, "", f"cannot read ({_os_reason(exc)})") from None
    _refuse_kind(name, info, max_bytes)
    flags = (os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
             | (0 if follow_symlinks else getattr(os, "O_NOFOLLOW", 0)))
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ScenarioError(name, "", f"cannot read ({_os_reason(exc)})") from None
    try:
        _refuse_kind(name, os.fstat(fd), max_bytes)     # replaced between the check and the open
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | Path, max_bytes: int, *, follow_symlinks: bool = True, source: str | None = None,
               not_found: str = "file not found") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` bytes (see :func:`open_checked`)."""
    name = str(path) if source is None else source
    with open_checked(path, max_bytes, follow_symlinks=follow_symlinks, source=source, not_found=not_found) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise ScenarioError(name, "", f"cannot read ({_os_reason(exc)})") from None
    if len(data) > max_bytes:
        raise ScenarioError(name, "", f"is larger than {_size_text(max_bytes)}")
    return data


def read_text(path: str | Path, max_bytes: int, *, encoding: str = "utf-8", follow_symlinks: bool = True,
              source: str | None = None, not_found: str = "file not found") -> str:
    """The text of a regular file of at most ``max_bytes`` bytes (see :func:`open_checked`).

    ``encoding="utf-8-sig"`` drops a byte-order mark; text that is not valid in the encoding is
    ``cannot read (not valid UTF-8 text: ... at byte N)``.
    """
    data = read_bytes(path, max_bytes, follow_symlinks=follow_symlinks, source=source, not_found=not_found)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        name = str(path) if source is None else source
        raise ScenarioError(name, "", f"cannot read (not valid UTF-8 text: {exc.reason} at byte "
                                      f"{exc.start})") from None


# --------------------------------------------------------------------------- writing


class OutputError(OSError):
    """An output that could not be written; its text names the file: ``cannot write PATH: REASON``."""

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.strerror}"


def temp_path(final: str | Path) -> Path:
    """A private temporary name next to ``final``: ``.tmp-<pid>-<token>-<host>-<name>`` (:data:`TEMP_NAME`)."""
    final = Path(final)
    keep = final.name.encode()[:_TEMP_NAME_KEEP].decode(errors="ignore")
    return final.with_name(f".tmp-{os.getpid()}-{secrets.token_hex(6)}-{HOST_TAG}-{keep}")


def _output_error(exc: OSError, path: Path) -> OutputError:
    if isinstance(exc, OutputError):
        return exc
    code = exc.errno if exc.errno is not None else errno.EIO
    return OutputError(code, exc.strerror or str(exc) or os.strerror(code), str(path))


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "wb", *, encoding: str | None = None,
                  newline: str | None = None) -> Iterator[IO]:
    """A file object whose content replaces ``path`` when the block ends without an exception.

    The content goes to :func:`temp_path` ``(path)``, created with ``O_EXCL | O_NOFOLLOW`` (mode 0666
    less the umask), and is moved over ``path`` with :func:`os.replace`: an existing symbolic link
    named ``path`` is replaced, never followed. The temporary file is removed on any failure.

    Parameters
    ----------
    path : str or Path
    mode : str
        ``"wb"`` (bytes) or ``"w"`` (text, in ``encoding``, default UTF-8).
    encoding, newline : str, optional
        As for :func:`open`, text mode only.

    Raises
    ------
    OutputError
        Any operating-system failure (a full disk, a read-only folder, a directory named ``path``),
        naming ``path``.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_output: mode must be 'wb' or 'w', not {mode!r}")
    path = Path(path)
    tmp = temp_path(path)
    flags = (os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
             | getattr(os, "O_NOCTTY", 0))
    try:
        fd = os.open(tmp, flags, 0o666)
    except OSError as exc:
        raise _output_error(exc, path) from None
    try:
        try:
            if mode == "wb":
                fh = os.fdopen(fd, "wb")
            else:
                fh = os.fdopen(fd, "w", encoding=encoding or "utf-8", newline=newline)
        except BaseException:
            os.close(fd)
            raise
        with fh:
            yield fh
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise _output_error(exc, path) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def output_folder(path: str | Path) -> Path:
    """Create the folder ``path`` inside an output directory (``runs/``, ``figures/``, ...), checked to be
    a directory itself: a symbolic link planted under its name would send the outputs elsewhere.

    Raises
    ------
    OutputError
        ``cannot write OUT/runs: a symbolic link, not a directory``, or the OS failure that stopped ``mkdir``.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        pass                                  # a file or a dangling link: refused below
    except OSError as exc:
        raise _output_error(exc, path) from None
    info = os.lstat(path)
    if not stat.S_ISDIR(info.st_mode):
        kind = "a file" if stat.S_ISREG(info.st_mode) else describe_mode(info.st_mode)
        raise OutputError(errno.ENOTDIR, f"{kind}, not a directory", str(path))
    return path


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_output`); returns the path."""
    with atomic_output(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | Path, text: str, *, encoding: str = "utf-8", newline: str | None = None) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_output`); returns the path."""
    with atomic_output(path, "w", encoding=encoding, newline=newline) as fh:
        fh.write(text)
    return Path(path)
