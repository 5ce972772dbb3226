"""``bench/results.json``: one key per benchmark script, updated in place and atomically."""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results.json"


def store_results(key: str, entry: dict) -> Path:
    """Replace ``key`` in ``bench/results.json`` with ``entry``; other keys are kept."""
    data = {}
    if RESULTS.is_file():
        try:
            data = json.loads(RESULTS.read_text())
        except json.JSONDecodeError:
            data = {}
    data[key] = entry
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(RESULTS)
    return RESULTS
