"""Benchmark: ROS 2 bags written, read and replayed, against rosbags alone and the simulation.

One sampled run of ``examples/ros2/sampled_circle.toml`` lengthened to 400 s at 50 Hz (20 001
samples), the node of ``examples/ros2/sampled_circle_node.toml``, then, round-robin:

1. ``write``: :func:`flatrack.ros2.bags.write_run_bag` (five messages per sample) to a temporary folder;
2. ``read``: :func:`flatrack.ros2.bags.read_bag` of that bag (odometry, joint states, commands: three
   messages per sample, with every check of a hostile file);
3. ``rosbags read`` (the baseline of 2): rosbags' own ``Reader`` decoding the same messages with
   ``deserialize_cdr``, no checks and no arrays;
4. ``replay``: :func:`flatrack.ros2.bags.replay_node` on the bag read (one controller step per odometry
   message; the node without its closed-form monitor, as the simulation);
5. ``simulation`` (the baseline of 4): ``simulate_sampled`` of the same scenario (one controller step
   and one plant step per sample).

Prints per-message and per-sample figures and the two ratios and, unless ``--no-write``, stores them
(``out/bench/results.json``; ``--record``: the tracked ``bench/results.json``) under the key
``"ros2_bags"``. Usage: ``python bench/bench_ros2_bags.py [--repeats N] [--record] [--no-write]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import importlib.metadata
from rosbags.rosbag2 import Reader

import flatrack
from flatrack.cpus import cpu_count, cpu_model
from flatrack.ros2.bags import read_bag, replay_node, typestore, write_run_bag
from flatrack.ros2.config import load_node_config
from flatrack.simulation.sampled import simulate_sampled
from results_store import add_output_arguments, store_results

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "examples" / "ros2" / "sampled_circle.toml"
NODE = ROOT / "examples" / "ros2" / "sampled_circle_node.toml"
DURATION_S = 400.0
READ_TOPICS = ("/odom", "/joint_states", "/cmd_vel")


def _timed(call):
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def _rosbags_read(path: Path) -> int:
    store = typestore()
    count = 0
    with Reader(path) as reader:
        wanted = [c for c in reader.connections if c.topic in READ_TOPICS]
        for conn, _, raw in reader.messages(wanted):
            store.deserialize_cdr(raw, conn.msgtype)
            count += 1
    return count


def _measure(folder: Path, repeats: int) -> tuple[dict, int]:
    scenario = flatrack.load_scenario(SCENARIO)
    scenario = scenario.replace(simulation=replace(scenario.simulation, duration=DURATION_S))
    # Without the closed-form monitor (a node's default), which the simulation does not run either and
    # which takes two thirds of a monitored replay's time.
    config = replace(load_node_config(NODE), monitor=False)
    result = simulate_sampled(scenario)
    bag = write_run_bag(result, folder / "run.mcap")
    series = read_bag(bag)
    assert _rosbags_read(bag) == 3 * len(result.t)
    runs = {"write": lambda: write_run_bag(result, folder / "run.mcap"), "read": lambda: read_bag(bag),
            "rosbags read": lambda: _rosbags_read(bag), "replay": lambda: replay_node(series, config),
            "simulation": lambda: simulate_sampled(scenario)}
    times = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            times[name].append(_timed(run))
    return times, len(result.t)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    add_output_arguments(parser)
    args = parser.parse_args(argv)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        times, samples = _measure(Path(folder), args.repeats)
    med = {name: statistics.median(values) for name, values in times.items()}
    per = {"write": samples, "read": 3 * samples, "rosbags read": 3 * samples, "replay": samples,
           "simulation": samples}
    unit = {"write": "sample", "read": "message", "rosbags read": "message", "replay": "step", "simulation": "step"}
    entry = {"scenario": "examples/ros2/sampled_circle.toml", "samples": samples, "simulated_s": DURATION_S,
             "repeats": args.repeats,
             "rosbags": importlib.metadata.version("rosbags"),
             "python": platform.python_version(), "machine": cpu_model(),
             "cpus": cpu_count(), "load_average_at_start": round(load, 2)}
    print(f"bags of a {DURATION_S:g} s run ({samples} samples); {args.repeats} repeats; "
          f"load average {load:.2f}")
    for name, value in med.items():
        key = name.replace(" ", "_")
        entry[f"{key}_us_per_{unit[name]}"] = round(1e6 * value / per[name], 2)
        entry[f"{key}_s"] = [round(value, 3), round(min(times[name]), 3), round(max(times[name]), 3)]
        print(f"  {name:<13} {value:7.3f} s [{min(times[name]):.3f}, {max(times[name]):.3f}], "
              f"{1e6 * value / per[name]:7.1f} us per {unit[name]}")
    entry["read_over_rosbags_read"] = round(med["read"] / med["rosbags read"], 2)
    entry["replay_over_simulation"] = round(med["replay"] / med["simulation"], 2)
    print(f"  read_bag / rosbags alone: {entry['read_over_rosbags_read']:.2f}; "
          f"replay / simulation: {entry['replay_over_simulation']:.2f}")
    if not args.no_write:
        store_results("ros2_bags", entry, record=args.record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
