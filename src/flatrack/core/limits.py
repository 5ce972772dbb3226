"""Caps on work and size: every bound on how much a run or a sweep may compute or store.

All checks compute the size from the counts in the input (integers, before
anything is allocated) and compare it with one of these constants; see
``docs/limits.md`` ("Work and size caps") for what each cap guarantees on a
2-core, 24 GB machine.
"""

from __future__ import annotations

__all__ = ["MAX_SAMPLES_PER_RUN", "MAX_BATCH_STEPS", "MAX_SWEEP_RUNS", "MAX_VALUES_PER_PARAMETER",
           "MAX_DRAWS", "MAX_SEEDS", "MAX_MPPI_ROLLOUT_STEPS", "count_text"]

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

#: Rollout steps of one MPPI control step (``samples x horizon x iterations``; the C core's
#: FTK_MAX_MPPI_ROLLOUT_STEPS bounds one iteration's ``samples x horizon`` by the same number). At the
#: cap a control step takes 0.3-0.5 s (C rollouts, loaded 2-core machine) and 230 MB of memory (the
#: noise in single and double precision): a 1000-step run 5 to 8 minutes, where it used to be unbounded.
MAX_MPPI_ROLLOUT_STEPS = 5_000_000


def count_text(n: float) -> str:
    """A count, exactly and briefly: ``2000000`` -> ``"2e6"``, ``1500000`` -> ``"1.5e6"``, ``100001`` -> ``"100001"``."""
    if n != int(n):
        return f"{n:g}"
    n = int(n)
    if abs(n) >= 10 ** 15:                  # far from every cap: three digits are enough
        mantissa, exponent = f"{n:.2e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    if abs(n) >= 100_000:
        mantissa, exponent = f"{n:.2e}".split("e")
        mantissa = mantissa.rstrip("0").rstrip(".")
        if int(float(mantissa) * 10 ** 3) * 10 ** (int(exponent) - 3) == n:
            return f"{mantissa}e{int(exponent)}"
    return str(n)
