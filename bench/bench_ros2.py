"""The ROS 2 node's timing at 50 Hz: odometry-received to command-published latency and the command jitter.

Two processes over loopback in a private network namespace (``unshare -n``, Cyclone DDS on
``flatrack.ros2.dds.LOOPBACK_CONFIG``): the robot stand-in (``python -m flatrack.ros2.standin``,
odometry at 50 Hz) and the node (``flatrack.ros2.Node`` with ``record=True``, 50 Hz) tracking the
example circle for ``--duration`` s. Figures (median, p99, max; ms):

- ``odom_to_cmd``: from the arrival of the odometry a command used (the Cyclone DDS listener's
  monotonic time) to that command's publication: the wait for the next tick (the node and the
  robot are not synchronised, so up to one period) plus the tick's work;
- ``tick_work``: from the start of a tick to its publication (the controller step, the messages);
- ``wire``: from a command's publication (the node) to its arrival at the stand-in (same
  machine, same monotonic clock; matched in order, the QoS is reliable);
- ``interval``: the intervals between publications and between arrivals at the stand-in, and the
  deviation from 20 ms of those and of the intervals between tick starts (the wake-up alone); the
  baselines are a bare ``time.sleep`` fixed-rate loop (no DDS, no controller) after the node's run,
  and the same loop while this process receives the stand-in's odometry (a reader and its
  listener, no controller, no publication) before it, each for up to 10 s.

Usage: ``python bench/bench_ros2.py [--duration S] [--record] [--no-write]`` (as root: it needs
``unshare -n``). Figures go to ``out/bench/results.json`` under ``"ros2"``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from results_store import add_output_arguments, store_results

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.02


def _stats(values_s) -> dict:
    ms = np.asarray(values_s, dtype=float) * 1e3
    return {"median_ms": round(float(np.median(ms)), 3), "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "max_ms": round(float(ms.max()), 3), "n": int(ms.size)}


def _bare_loop(seconds: float) -> list[float]:
    start, intervals, last, k = time.monotonic(), [], None, 0
    while k * PERIOD < seconds:
        time.sleep(max(0.0, start + k * PERIOD - time.monotonic()))
        now = time.monotonic()
        if last is not None:
            intervals.append(now - last)
        last, k = now, k + 1
    return intervals


def _loop_with_odometry(seconds: float) -> list[float]:
    """The bare loop while this process receives the stand-in's odometry (a reader with a listener)."""
    from cyclonedds.core import Listener

    from flatrack.ros2.dds import Participant, take_valid

    participant = Participant(0, "jazzy", "bench_baseline")
    participant.subscription("/odom", "nav_msgs/msg/Odometry", listener=Listener(on_data_available=take_valid))
    participant.announce()
    try:
        return _bare_loop(seconds)
    finally:
        participant.close()


def inner(duration: float, out: Path) -> None:
    """Inside the namespace: the stand-in as a process, the node here."""
    from flatrack.ros2 import Node, load_node_config

    record = out / "standin.json"
    standin = subprocess.Popen([sys.executable, "-m", "flatrack.ros2.standin", "--duration",
                                str(duration + min(duration, 10.0) + 4),
                                "--out", str(record)])
    time.sleep(1.0)
    with_odometry = _loop_with_odometry(min(duration, 10.0))
    node_file = out / "node.toml"
    node_file.write_text('[node]\nrate_hz = 50.0\n[reference]\nsource = "scenario"\n'
                         f'scenario = "{ROOT / "examples" / "ros2" / "circle.toml"}"\n'
                         '[robot]\npreset = "turtlebot3_burger"\n[controller]\na = 1.0\n')
    node = Node(load_node_config(node_file), record=True)
    stats = node.run(duration=duration, handle_signals=False)
    standin.wait(timeout=60)
    arrivals = json.loads(record.read_text())["commands"]
    ticks = [t for t in stats.ticks if t.state == "tracking"]
    published = np.array([t.time for t in stats.ticks])
    received = np.array([a[0] for a in arrivals[:len(published)]])
    baseline = _bare_loop(min(duration, 10.0))
    result = {
        "odom_to_cmd": _stats([t.time - t.odom_arrival for t in ticks]),
        "tick_work": _stats([t.time - t.started for t in ticks]),
        "wire": _stats(received - published[:len(received)]),
        "interval_published": _stats(np.diff(published)),
        "interval_received": _stats(np.diff(received)),
        "deviation_tick_start": _stats(np.abs(np.diff([t.started for t in stats.ticks]) - PERIOD)),
        "deviation_published": _stats(np.abs(np.diff(published) - PERIOD)),
        "deviation_received": _stats(np.abs(np.diff(received) - PERIOD)),
        "deviation_bare_loop": _stats(np.abs(np.asarray(baseline) - PERIOD)),
        "deviation_loop_with_odometry": _stats(np.abs(np.asarray(with_odometry) - PERIOD)),
        "commands": stats.commands, "skipped_ticks": stats.skipped_ticks, "odometry": stats.odometry,
    }
    (out / "result.json").write_text(json.dumps(result))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="s of tracking (default: %(default)s)")
    parser.add_argument("--inner", metavar="DIR", help=argparse.SUPPRESS)
    add_output_arguments(parser)
    args = parser.parse_args()
    if args.inner:
        inner(args.duration, Path(args.inner))
        return 0
    from flatrack.ros2.dds import LOOPBACK_CONFIG

    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "CYCLONEDDS_URI": LOOPBACK_CONFIG, "ROS_DOMAIN_ID": "0",
               "PYTHONPATH": str(Path(__file__).parent)}
        script = f"ip link set lo up && exec {sys.executable} {__file__} --inner {tmp} --duration {args.duration}"
        load = os.getloadavg()[0]
        subprocess.run(["unshare", "-n", "sh", "-c", script], check=True, env=env)
        result = json.loads((Path(tmp) / "result.json").read_text())
    from flatrack.cpus import cpu_count, cpu_model

    result.update(machine=f"{cpu_model()}, {cpu_count()} cores",
                  python=platform.python_version(), load_average_start=round(load, 2),
                  date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), duration_s=args.duration)
    for key in ("odom_to_cmd", "tick_work", "wire", "interval_published", "interval_received",
                "deviation_tick_start", "deviation_published", "deviation_received", "deviation_bare_loop",
                "deviation_loop_with_odometry"):
        s = result[key]
        print(f"{key:<22} median {s['median_ms']:8.3f} ms  p99 {s['p99_ms']:8.3f} ms  max {s['max_ms']:8.3f} ms  "
              f"(n = {s['n']})")
    print(f"commands {result['commands']}, skipped ticks {result['skipped_ticks']}, odometry {result['odometry']}")
    if not args.no_write:
        print(f"wrote {store_results('ros2', result, args.record)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
