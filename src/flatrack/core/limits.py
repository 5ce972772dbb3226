"""Caps on work and size: every bound on how much a run or a sweep may compute or store.

All checks compute the size from the counts in the input (integers, before
anything is allocated) and compare it with one of these constants; see
``docs/limits.md`` ("Work and size caps") for what each cap guarantees on a
2-core, 24 GB machine.
"""

from __future__ import annotations

from flatrack.core.numbers import number_problem
from flatrack.errors import FlatrackError

__all__ = ["MAX_SAMPLES_PER_RUN", "MAX_BATCH_STEPS", "MAX_SWEEP_RUNS", "MAX_VALUES_PER_PARAMETER",
           "MAX_DRAWS", "MAX_SEEDS", "MAX_MPPI_ROLLOUT_STEPS", "MAX_PLAN_POSES", "MAX_TUNE_DRAWS", "MAX_TUNE_OPTION_CHARS", "count_text",
           "MAX_THREADS",
           "MAX_PHYSICS_STEPS_PER_PERIOD", "MAX_PHYSICS_STEPS_PER_RUN", "MAX_PURSUIT_SAMPLES", "MAX_HORIZON",
           "MAX_GAIN_TABLE", "MAX_SOLVER_ITERATIONS", "check_threads", "MAX_BAG_BYTES",
           "MAX_BAG_CHUNK_BYTES", "MAX_BAG_MESSAGES", "MAX_BAG_JOINTS", "MAX_BAG_CHANNEL_BYTES", "MAX_BAG_SUMMARY_BYTES",
           "MAX_PATH_SEGMENTS"]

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

#: Seeded draws of the initial error per pole of ``flatrack tune`` (``[tune.initial_error] samples``):
#: each is one closed-form transient per scanned pole (about 0.1 ms on the run's grid).
MAX_TUNE_DRAWS = 1000

#: Characters of ``flatrack tune --initial-error`` (a one-line TOML table; a file's table has the file cap).
MAX_TUNE_OPTION_CHARS = 4096

#: Size of a ROS 2 bag file read (``flatrack replay``, ``flatrack.ros2.bags.read_bag``), bytes, and
#: of all its chunks once decompressed: 4 GiB, the bag ``flatrack run --bag`` writes of a run at
#: ``MAX_SAMPLES_PER_RUN`` (1.4 kB per sample: odometry, TF, joint states, command, reference pose).
MAX_BAG_BYTES = 4 * 1024 ** 3

#: One chunk of a bag once decompressed, bytes (64 MiB; rosbag2 writes chunks of about 1 MiB): a
#: chunk is held in memory whole while its messages are read.
MAX_BAG_CHUNK_BYTES = 64 * 1024 ** 2

#: Messages read from one bag (the topics read: odometry, IMU, joint states, commands). The replay
#: steps the controller once per odometry message, as a sampled run at ``MAX_SAMPLES_PER_RUN``.
MAX_BAG_MESSAGES = 2_000_000

#: Distinct joint names of a bag's ``sensor_msgs/JointState`` messages.
MAX_BAG_JOINTS = 256

#: Channel records (topic, encoding, QoS text) of a bag's summary, bytes (1 MiB, about 1500 topics):
#: rosbags parses each channel's QoS as YAML when it opens a bag, at 10 to 20 us per byte.
MAX_BAG_CHANNEL_BYTES = 1024 ** 2

#: The summary section of a bag (its index: schemas, channels, one record per chunk, statistics),
#: bytes (16 MiB; a 4 GiB bag of 1 MiB chunks has about 0.5 MB, mostly chunk indexes): walked record by record.
MAX_BAG_SUMMARY_BYTES = 16 * 1024 ** 2

#: Poses of one nav_msgs/Path plan the ROS 2 node times (a larger one is refused and counted):
#: 1e5 poses are 5 km of path at a planner's usual 5 cm spacing. The same cap bounds the points of
#: ``trajectories.from_path`` and of ``[trajectory] kind = "path"``: at the cap the work before the
#: segment count is known (the curve, TOPP-RA on its largest grid of 20 001 points) takes about 4 s
#: and 0.26 GB (bench/bench_from_path.py).
MAX_PLAN_POSES = 100_000

#: Cubic segments of the timed reference ``trajectories.from_path`` builds (counted from the timing
#: before the spline is made). Near the cap (1.5e5 segments: a 1 km path at TurtleBot3 speeds) a
#: timing takes about 10 s and 0.21 GB (bench/bench_from_path.py).
MAX_PATH_SEGMENTS = 200_000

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

# ---- counts that size the work of one run (each checked before the work starts)

#: Worker threads of one C batch (the C core's ``FTK_MAX_THREADS``; ``simulate_batch(threads=...)``).
MAX_THREADS = 64

#: MuJoCo physics steps per control period (``period / timestep``, from ``[plant] timestep`` or the
#: MJCF's ``<option timestep>``): about 0.7 s of physics a period at 7 us a step.
MAX_PHYSICS_STEPS_PER_PERIOD = 100_000

#: MuJoCo physics steps of one robot's run: the settle phase plus ``steps x steps per period``
#: (about 2.5 minutes at 7 us a step).
MAX_PHYSICS_STEPS_PER_RUN = 20_000_000

#: Goal candidates of pure pursuit per step (option ``samples``; the C core's ``FTK_PEER_MAX_SAMPLES``).
MAX_PURSUIT_SAMPLES = 256

#: Prediction steps of the NMPC (option ``horizon``): a problem of ``5 x horizon`` unknowns a step.
MAX_HORIZON = 500

#: Entries of the LTV LQR's gain table handed to C (``2 x speed / table_step``; the C core's
#: ``FTK_PEER_MAX_TABLE``): one Riccati solve each, about 20 s for a full table at 1 ms a solve.
MAX_GAIN_TABLE = 20_000

#: Solver iterations per step of the NMPC (option ``max_iter``).
MAX_SOLVER_ITERATIONS = 10_000


def check_threads(threads) -> int:
    """``threads`` as an int in ``[1, MAX_THREADS]``; a :class:`~flatrack.errors.FlatrackError` otherwise."""
    problem, count = number_problem(threads, lo=1, hi=MAX_THREADS, integer=True)
    if problem is not None:
        raise FlatrackError(f"threads: must be a whole number from 1 to {MAX_THREADS}, got {threads!r}")
    return count
