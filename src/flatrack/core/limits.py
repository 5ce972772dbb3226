"""Caps on work and size: every bound on how much a run or a sweep may compute or store.

All checks compute the size from the counts in the input (integers, before
anything is allocated) and compare it with one of these constants; see
``docs/limits.md`` ("Work and size caps") for what each cap guarantees on a
2-core, 24 GB machine.
"""

from __future__ import annotations

__all__ = ["MAX_SAMPLES_PER_RUN", "MAX_BATCH_STEPS", "MAX_SWEEP_RUNS", "MAX_VALUES_PER_PARAMETER",
           "MAX_DRAWS", "MAX_SEEDS", "MAX_PATH_POINTS", "MAX_PATH_SEGMENTS", "count_text"]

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

#: Poses of an untimed path (``trajectories.from_path``, ``[trajectory] kind = "path"``): 5 km of a
#: Nav2 plan at 5 cm spacing. At the cap the work before the segment count is known (the curve,
#: TOPP-RA on its largest grid of 20 001 points) takes about 4 s and 0.26 GB (bench/bench_from_path.py).
MAX_PATH_POINTS = 100_000

#: Cubic segments of the timed reference ``from_path`` builds (counted from the timing before the
#: spline is made). Near the cap (1.5e5 segments: a 1 km path at TurtleBot3 speeds) a timing takes
#: about 10 s and 0.21 GB (bench/bench_from_path.py).
MAX_PATH_SEGMENTS = 200_000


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


# File sizes: every file is checked to be a regular file within its cap before it is opened
# (flatrack.safe_files); at most cap + 1 bytes are ever read.
__all__ += ["TOML_MAX_BYTES", "CSV_MAX_BYTES", "MJCF_MAX_BYTES", "MJCF_ASSET_MAX_BYTES", "MJCF_MAX_FILES",
            "MJCF_MAX_TOTAL_BYTES", "MJCF_MAX_DEPTH", "STORE_FILE_MAX_BYTES", "MANIFEST_MAX_BYTES"]

#: Largest scenario, model or sweep file read, bytes (4 MiB).
TOML_MAX_BYTES = 4 * 1024 * 1024
#: Largest CSV reference read, bytes (64 MiB).
CSV_MAX_BYTES = 64 * 1024 * 1024
#: Largest MJCF file read (the model and each file it includes), bytes (16 MiB).
MJCF_MAX_BYTES = 16 * 1024 * 1024
#: Largest file an MJCF model references (a mesh, texture, heightfield or skin), bytes (256 MiB).
MJCF_ASSET_MAX_BYTES = 256 * 1024 * 1024
#: Files of one MJCF model: the model, its includes and every file they reference.
MJCF_MAX_FILES = 1000
#: Bytes of all the files of one MJCF model together (1 GiB).
MJCF_MAX_TOTAL_BYTES = 1024 * 1024 * 1024
#: Element nesting of an MJCF model with its includes (MuJoCo's own XML parser stops near 500).
MJCF_MAX_DEPTH = 400
#: Largest file of a results store read back: a run file, a stored series, the consolidated table (2 GiB).
STORE_FILE_MAX_BYTES = 2 * 1024 * 1024 * 1024
#: Largest ``sweep.json`` read back, bytes (64 MiB); a larger one counts as damaged and is rewritten.
MANIFEST_MAX_BYTES = 64 * 1024 * 1024
