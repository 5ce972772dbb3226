"""Reading input files with bounded time and memory.

Every file flatrack reads as input (scenario, model and sweep TOML files, CSV
references, MJCF models and their files) goes through the checked reader of
:mod:`flatrack.safe_files` (:func:`read_text` here): only regular files are read
(FIFOs, sockets, devices such as ``/dev/zero`` and directories are refused
before they are opened, and again on the open descriptor), the size is checked
against a cap of :mod:`flatrack.core.limits` before reading, and at most
``cap + 1`` bytes are ever read.

Every problem is a :class:`~flatrack.errors.ScenarioError` naming the file.
The caps are listed in ``docs/limits.md``.
"""

from __future__ import annotations

from flatrack.core.limits import CSV_MAX_BYTES, TOML_MAX_BYTES
from flatrack.safe_files import describe_mode, read_text

__all__ = ["read_text", "TOML_MAX_BYTES", "CSV_MAX_BYTES", "describe_mode"]
