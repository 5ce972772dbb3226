"""Caps on work and size: every bound on how much a run or a sweep may compute or store.

All checks compute the size from the counts in the input (integers, before
anything is allocated) and compare it with one of these constants; see
``docs/limits.md`` ("Work and size caps") for what each cap guarantees on a
2-core, 24 GB machine.
"""

from __future__ import annotations

__all__ = ["MAX_SAMPLES_PER_RUN", "MAX_BATCH_STEPS", "MAX_SWEEP_RUNS", "MAX_VALUES_PER_PARAMETER",
           "MAX_DRAWS", "MAX_SEEDS", "count_text"]

#: Output samples of one run (``duration * output_rate_hz``) and controller steps of one
#: sampled run (``duration * rate_hz``; the inner-loop steps of a sensor-based run). At the
#: cap a run takes about 2 minutes, writes a CSV of about 0.9 GB and needs under 2 GB of memory.
MAX_SAMPLES_PER_RUN = 2_000_000

#: Robot-steps (inner-loop steps x robots) of one vectorised sensor-based batch, about
#: 250 bytes each: at most about 2.5 GB per batch (a sweep worker holds one batch).
MAX_BATCH_STEPS = 10_000_000

#: Runs of one sweep (parameter points x seeds). A run id and its bookkeeping take about
#: 1 kB of memory; a stored run file about 5 kB of disk.
MAX_SWEEP_RUNS = 1_000_000

#: Values of one swept parameter (a list or a ``linspace`` count).
MAX_VALUES_PER_PARAMETER = 100_000

#: Random draws of a random-mode sweep (points x parameters).
MAX_DRAWS = 10_000_000

#: Seeds per parameter point.
MAX_SEEDS = 1_000_000


def count_text(n: float) -> str:
    """A count as a short number: ``2000000`` -> ``"2e6"``, ``100000`` -> ``"1e5"``, ``1234`` -> ``"1234"``."""
    n = float(n)
    if n >= 1e5:
        mantissa, exponent = f"{n:.3e}".split("e")
        mantissa = mantissa.rstrip("0").rstrip(".")
        return f"{mantissa}e{int(exponent)}"
    return f"{n:g}"
