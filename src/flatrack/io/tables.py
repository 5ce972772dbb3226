"""TOML tables: reading files and validating keys, types and ranges.

:func:`read_toml` reads a file (every problem a :class:`~flatrack.errors.ScenarioError`
naming the file); :class:`Section` reads one table of it, checks each value as
it is asked for, and reports keys that nobody asked for. Scenario, model and
sweep files all go through these two.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flatrack.errors import ScenarioError

__all__ = ["Section", "read_toml", "show_value", "MISSING"]


MISSING = object()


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
               integer: bool = False) -> Any:
        value = self.raw(name, default)
        if value is default and default is not MISSING:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"must be a number, got {show_value(value)}")
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise self.error(name, f"must be finite, got {value}")
        if integer and value != int(value):
            raise self.error(name, f"must be a whole number, got {value:g}")
        if positive and not value > 0:
            raise self.error(name, f"must be > 0, got {value:g}")
        if lo is not None and value < lo:
            raise self.error(name, f"must be >= {lo:g}, got {value:g}")
        if hi is not None and value > hi:
            raise self.error(name, f"must be <= {hi:g}, got {value:g}")
        return int(value) if integer else value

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
                min_length: int = 1) -> Any:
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
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                raise self.error(f"{name}[{i}]", f"must be a finite number, got {show_value(item)}")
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


def read_toml(path: str | Path) -> dict:
    """Read a TOML file; a missing, unreadable or malformed file is a :class:`ScenarioError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(str(path), "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(path), "", f"cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"not valid TOML ({exc})") from None
