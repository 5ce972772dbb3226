"""Strict JSON output: every JSON file flatrack writes is RFC 8259 JSON.

``json.dumps`` writes ``NaN``, ``Infinity`` and ``-Infinity`` for non-finite
floats, which strict parsers (browsers, ``jq``, most languages) reject. Here a
non-finite float becomes ``null``, NumPy scalars and arrays become plain
numbers and lists, and ``allow_nan=False`` guarantees that nothing else slips
through.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from flatrack.safe_files import write_text

__all__ = ["strict", "dumps", "write_json"]


def strict(value: Any) -> Any:
    """``value`` with non-finite floats replaced by ``None``, recursively (NumPy values made plain)."""
    if isinstance(value, bool) or value is None or isinstance(value, (str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k) if not isinstance(k, (str, int, float, bool)) else k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if hasattr(value, "tolist"):          # NumPy arrays and scalars
        return strict(value.tolist())
    if isinstance(value, (set, frozenset)):
        return [strict(v) for v in sorted(value, key=str)]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return str(value)


def dumps(value: Any, **kwargs) -> str:
    """:func:`json.dumps` of :func:`strict` ``(value)`` with ``allow_nan=False``."""
    kwargs.pop("allow_nan", None)
    kwargs.pop("default", None)
    return json.dumps(strict(value), allow_nan=False, **kwargs)


def write_json(path: str | Path, value: Any, *, indent: int | None = 2) -> Path:
    """Write ``value`` as strict JSON (:func:`dumps`) plus a newline, atomically
    (:func:`flatrack.safe_files.write_text`); returns the path."""
    return write_text(path, dumps(value, indent=indent) + "\n")
