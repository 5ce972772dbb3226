"""``flatrack ros2 NODE.toml``: the tracker as a ROS 2 node (see docs/ros2.md)."""

from __future__ import annotations

import argparse
import math
import sys

from flatrack.apps.cli_common import EXIT_OK
from flatrack.errors import FlatrackError

__all__ = ["register", "handler", "MAX_DURATION_S"]

#: Largest ``--duration``, s (a year); without it the node runs until SIGINT or SIGTERM.
MAX_DURATION_S = 3.2e7


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``ros2`` subcommand to an argparse ``subparsers`` object."""
    parser = subparsers.add_parser(
        "ros2", help="run the tracker as a ROS 2 node (odometry in, velocity commands out)",
        description="Run the tracker as a ROS 2 node on the ROS 2 wire protocol (Cyclone DDS, no ROS 2 "
                    "install needed): subscribe the odometry (and the plan), publish velocity commands at "
                    "a fixed rate, stop the robot on stale odometry, at the end of the plan and on exit. "
                    "Cyclone DDS reads CYCLONEDDS_URI. See docs/ros2.md for the node file.")
    parser.add_argument("node", help="node file (TOML)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: run until "
                                                                    "SIGINT or SIGTERM)")
    parser.add_argument("--exit-at-end", action="store_true", help="stop once the plan has ended and the robot "
                                                                   "was commanded to rest")
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    parser.set_defaults(func=handler)
    return parser


def handler(args) -> int:
    """Run ``flatrack ros2``; returns the exit status."""
    from flatrack.extras import require  # noqa: PLC0415

    if args.duration is not None and not (math.isfinite(args.duration) and 0 < args.duration <= MAX_DURATION_S):
        raise FlatrackError(f"--duration must be > 0 and at most {MAX_DURATION_S:g} s, got {args.duration:g}")
    from flatrack.ros2.config import load_node_config  # noqa: PLC0415

    config = load_node_config(args.node)
    require("cyclonedds", feature="flatrack ros2", extra="ros2")
    from flatrack.ros2.node import Node  # noqa: PLC0415

    node = Node(config)
    topics = config.topics
    if not args.quiet:
        print(f"flatrack ros2: node {config.namespace.rstrip('/')}/{config.name} on domain {config.domain_id} "
              f"({config.distro}): {topics.odom} -> {topics.cmd_vel} ({config.cmd_type}) at {config.rate_hz:g} Hz; "
              "SIGINT or SIGTERM stops", file=sys.stderr, flush=True)
    stats = node.run(duration=args.duration, exit_at_end=args.exit_at_end)
    if not args.quiet:
        print(f"flatrack ros2: {stats.commands} commands sent, {stats.odometry} odometry messages "
              f"({stats.odometry_dropped} dropped), {stats.skipped_ticks} ticks skipped; sent zero on exit",
              file=sys.stderr)
    return EXIT_OK
