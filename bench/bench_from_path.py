"""Benchmark: wall time and peak memory of ``trajectories.from_path`` by path size.

Paths of 100, 1 000 and 20 000 poses 5 cm apart along a sine (5 m to 1 km) are timed under a
TurtleBot3 Burger's limits (``a_max`` 0.5 m/s^2, 0.9 of each limit), each case in its own child
process (so that its peak resident memory is its own) after a warm-up call (imports, TOPP-RA's
first use); the baseline, timed in the same child, is ``trajectories.waypoints`` through the
same points at a constant speed (the untimed spline, no limits). A path at ``MAX_PLAN_POSES``
(5 km) is refused by the segment cap: the time and memory spent before the refusal are measured
too. Prints a table and stores it under ``"from_path"`` in ``out/bench/results.json``
(``--record``: the tracked ``bench/results.json``).

Usage: ``python bench/bench_from_path.py [--repeat N] [--record] [--no-write]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from results_store import add_output_arguments, store_results

ROOT = Path(__file__).resolve().parents[1]
SIZES = (100, 1000, 20_000)


def _case(count: int, repeat: int) -> dict:
    """Run in the child: the figures of one path size."""
    import resource
    from dataclasses import replace

    import numpy as np

    from flatrack.core.law import Limits
    from flatrack.core.robot import DifferentialDrive
    from flatrack.core.trajectories import from_path, waypoints
    from flatrack.errors import FlatrackError

    robot = DifferentialDrive.preset("turtlebot3_burger")
    limits = replace(Limits.preset("turtlebot3_burger"), a_max=0.5)
    s = np.arange(count) * 0.05
    points = np.column_stack([s, 2.0 * np.sin(s / 5.0)])
    from_path([[0.0, 0.0], [1.0, 0.0]], robot, limits)            # warm-up: imports, first TOPP-RA call
    timed, base, segments, refused = [], [], None, None
    for _ in range(repeat):
        start = time.perf_counter()
        try:
            traj = from_path(points, robot, limits)
            segments = traj.info["segments"]
        except FlatrackError as exc:
            refused = str(exc)
        timed.append(time.perf_counter() - start)
        start = time.perf_counter()
        waypoints(points, speed=0.2)
        base.append(time.perf_counter() - start)
    return {"poses": count, "length_m": round(float(s[-1]), 2), "from_path_s": statistics.median(timed),
            "from_path_runs_s": [round(t, 4) for t in timed], "waypoints_s": statistics.median(base),
            "ratio": statistics.median(timed) / statistics.median(base), "segments": segments, "refused": refused,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _run_child(count: int, repeat: int) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), str(ROOT / "bench")]))
    code = f"import json, bench_from_path as b; print(json.dumps(b._case({count}, {repeat})))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    add_output_arguments(parser)
    args = parser.parse_args(argv)
    from flatrack.core.limits import MAX_PLAN_POSES

    cases = [_run_child(n, args.repeat) for n in SIZES] + [_run_child(MAX_PLAN_POSES, 1)]
    print("| poses | length [m] | from_path [s] | waypoints [s] | ratio | segments | peak RSS [MB] |")
    print("|---|---|---|---|---|---|---|")
    for c in cases:
        segments = c["segments"] if c["refused"] is None else "refused (segment cap)"
        print(f"| {c['poses']} | {c['length_m']:g} | {c['from_path_s']:.3f} | {c['waypoints_s']:.4f} | "
              f"{c['ratio']:.0f} | {segments} | {c['peak_rss_mb']:.0f} |")
    entry = {"cases": cases, "python": platform.python_version(), "machine": platform.machine(),
             "cpus": os.cpu_count(), "load_average": os.getloadavg()[0],
             "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    if not args.no_write:
        store_results("from_path", entry, record=args.record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
