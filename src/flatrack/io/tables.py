"""TOML tables: reading files and validating keys, types and ranges.

:func:`read_toml` reads a file (every problem a :class:`~flatrack.errors.ScenarioError`
naming the file); :class:`Section` reads one table of it, checks each value as
it is asked for, and reports keys that nobody asked for. Scenario, model and
sweep files all go through these two.

Policies (the numbers are listed in ``docs/limits.md``):

- files are read by :func:`flatrack.io.files.read_text` (regular files only, at
  most :data:`~flatrack.io.files.TOML_MAX_BYTES`), and TOML nested deeper than
  :data:`TOML_MAX_DEPTH` brackets is refused before it is parsed;
- every number is finite and at most :data:`MAX_MAGNITUDE` in magnitude, and a
  quantity that must be positive is at least :data:`MIN_POSITIVE`, unless the
  caller gives its own range (``lo``/``hi``, ``max_abs``, ``min_positive``):
  see :meth:`Section.number`.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flatrack.core.numbers import MAX_MAGNITUDE, MIN_POSITIVE, number_problem
from flatrack.errors import ScenarioError
from flatrack.io.files import TOML_MAX_BYTES, read_text

__all__ = ["Section", "read_toml", "show_value", "MISSING", "MAX_MAGNITUDE", "MIN_POSITIVE",
           "POLE_MAX", "TOML_MAX_DEPTH", "is_finite_number"]


MISSING = object()

#: Largest magnitude of a gain pole (``controller.a``, ``controller.poles``), 1/s: with a <= 1e3
#: the gains kp = a^2, ki = a^3 stay within MAX_MAGNITUDE.
POLE_MAX = 1e3
#: Deepest nesting of arrays and inline tables accepted in a TOML file.
TOML_MAX_DEPTH = 32


def is_finite_number(value: Any, max_abs: float | None = MAX_MAGNITUDE) -> bool:
    """True for an int or float (not bool) that is finite and at most ``max_abs`` in magnitude."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        number = float(value)
    except OverflowError:  # an int beyond the float range
        return False
    return math.isfinite(number) and (max_abs is None or abs(number) <= max_abs)


class Section:
    """Reader for one TOML table that checks types and ranges and finds unknown keys."""

    def __init__(self, source: str, prefix: str, data: Any, base_dir: Path | None = None):
        self.source = source
        self.prefix = prefix
        self.base_dir = base_dir
        if not isinstance(data, Mapping):
            raise ScenarioError(source, prefix, f"must be a table, got {type(data).__name__}")
        self.data = dict(data)
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(name), message)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = MISSING) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is MISSING:
                raise self.error(name, "is required")
            return default
        return self.data[name]

    def number(self, name: str, default: Any = MISSING, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False, allow_inf: bool = False,
               integer: bool = False, max_abs: float | None = MAX_MAGNITUDE,
               min_positive: float | None = MIN_POSITIVE) -> Any:
        """A number: finite (``inf`` only with ``allow_inf``), whole with ``integer``, in range.

        The range is ``[lo, hi]`` where the caller gives them; a side left open is capped
        by the policy: ``|x| <= max_abs`` (default :data:`MAX_MAGNITUDE`), and with
        ``positive`` ``x >= min_positive`` (default :data:`MIN_POSITIVE`). Pass
        ``max_abs=None`` or ``min_positive=None`` to lift a cap.
        """
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"must be a number, got {show_value(value)}")
        problem, value = number_problem(value, lo=lo, hi=hi, positive=positive, allow_inf=allow_inf,
                                        integer=integer, max_abs=max_abs, min_positive=min_positive)
        if problem is not None:
            raise self.error(name, problem)
        return value

    def string(self, name: str, default: Any = MISSING, choices: tuple[str, ...] | None = None) -> Any:
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return value
        if not isinstance(value, str):
            raise self.error(name, f"must be text, got {show_value(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, name: str, default: Any = MISSING) -> Any:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {show_value(value)}")
        return value

    def numbers(self, name: str, default: Any = MISSING, *, length: int | None = None,
                min_length: int = 1, max_abs: float | None = MAX_MAGNITUDE) -> Any:
        """A list of finite numbers, each at most ``max_abs`` in magnitude (default :data:`MAX_MAGNITUDE`)."""
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return value
        if not isinstance(value, list):
            raise self.error(name, f"must be a list of numbers, got {show_value(value)}")
        if length is not None and len(value) != length:
            raise self.error(name, f"must have {length} numbers, got {len(value)}")
        if len(value) < min_length:
            raise self.error(name, f"must have at least {min_length} numbers")
        out = []
        for i, item in enumerate(value):
            if not is_finite_number(item, None):
                raise self.error(f"{name}[{i}]", f"must be a finite number, got {show_value(item)}")
            if max_abs is not None and abs(float(item)) > max_abs:
                raise self.error(f"{name}[{i}]", f"must be at most {max_abs:g} in magnitude, "
                                                 f"got {float(item):g}")
            out.append(float(item))
        return out

    def table(self, name: str, default: Any = MISSING) -> "Section":
        value = self.raw(name, {} if default is MISSING else default)
        if name not in self.data and default is MISSING:
            raise self.error(name, "is required")
        return Section(self.source, self.key(name), value, self.base_dir)

    def path(self, name: str) -> Path:
        text = self.string(name)
        path = Path(text)
        if not path.is_absolute() and self.base_dir is not None:
            path = self.base_dir / path
        return path

    def finish(self) -> None:
        """Raise for the first key that no reader asked for."""
        for name in self.data:
            if name not in self.used:
                raise self.error(name, "unknown key")


def show_value(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


_TOML_TOKEN = re.compile(r'"""|\'\'\'|["\'#\[\]{}]')
_TOML_STRING_END = {
    '"': re.compile(r'(?:[^"\\\n]|\\.)*"'),
    "'": re.compile(r"[^'\n]*'"),
    '"""': re.compile(r'(?:[^\\]|\\.)*?"""', re.DOTALL),
    "'''": re.compile(r".*?'''", re.DOTALL),
}


def toml_depth(text: str, limit: int = TOML_MAX_DEPTH) -> int:
    """Deepest nesting of ``[``/``{`` outside strings and comments (stops counting past ``limit``)."""
    depth = deepest = 0
    pos, end = 0, len(text)
    while pos < end:
        match = _TOML_TOKEN.search(text, pos)
        if match is None:
            break
        token, pos = match.group(), match.end()
        if token in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > limit:
                break
        elif token in "]}":
            depth = max(depth - 1, 0)
        elif token == "#":
            newline = text.find("\n", pos)
            pos = end if newline < 0 else newline + 1
        else:
            closed = _TOML_STRING_END[token].match(text, pos)
            if closed is None:  # unterminated: left to the parser to report
                break
            pos = closed.end()
    return deepest


def read_toml(path: str | Path) -> dict:
    """Read a TOML file; a missing, unreadable, oversized or malformed file is a :class:`ScenarioError`.

    Only regular files of at most :data:`~flatrack.io.files.TOML_MAX_BYTES` are read, and
    nesting deeper than :data:`TOML_MAX_DEPTH` is refused before parsing.
    """
    path = Path(path)
    text = read_text(path, TOML_MAX_BYTES)
    if toml_depth(text) > TOML_MAX_DEPTH:
        raise ScenarioError(str(path), "", f"arrays or tables nested more than {TOML_MAX_DEPTH} deep")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"not valid TOML ({exc})") from None
    except (RecursionError, MemoryError):
        raise ScenarioError(str(path), "", "not valid TOML (nested too deeply)") from None
