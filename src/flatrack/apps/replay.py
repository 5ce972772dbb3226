"""``flatrack replay BAG NODE.toml --out DIR``: the node's controller on a recorded bag, offline.

Reads the bag's odometry (and IMU and joint states where the node uses them) with
:func:`flatrack.ros2.bags.read_bag`, steps the controller of NODE.toml on each odometry message
(:func:`flatrack.ros2.bags.replay_node`) and writes, in DIR:

- ``replay.csv``: per odometry message the measurement, the reference, the error, the command
  the node would have sent and the recorded command answering that message (SI units; the
  columns are :data:`CSV_COLUMNS`);
- ``replay.json``: metrics (strict JSON, units in the key names and in ``units``): the
  difference between the replayed and the recorded commands, the tracking error, the time
  limits bound;
- ``replay_commands.png`` (speed and turn rate, replayed and recorded) and ``replay_path.png``
  (the odometry path against the reference), unless ``--no-plots``.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

from flatrack.apps.cli_common import EXIT_OK, prepare_out
from flatrack.safe_files import atomic_output

__all__ = ["register", "handler", "replay_metrics", "write_replay_csv", "plot_replay", "CSV_COLUMNS", "UNITS"]

#: Columns of ``replay.csv``, in order.
CSV_COLUMNS = ("t", "stamp_ns", "x", "y", "theta", "x_ref", "y_ref", "e_x", "e_y", "v", "omega", "wheel_left",
               "wheel_right", "v_recorded", "omega_recorded", "saturated", "near_singular", "reference_ended",
               "restarted")

#: Unit of each column of ``replay.csv`` and each metric of ``replay.json``.
UNITS = {"t": "s", "stamp_ns": "ns", "x": "m", "y": "m", "theta": "rad", "x_ref": "m", "y_ref": "m", "e_x": "m",
         "e_y": "m", "v": "m/s", "omega": "rad/s", "wheel_left": "rad/s", "wheel_right": "rad/s",
         "v_recorded": "m/s", "omega_recorded": "rad/s", "saturated": "-", "near_singular": "-",
         "reference_ended": "-", "restarted": "-", "steps": "-", "odometry_dropped": "-", "restarts": "-",
         "duration_s": "s", "odometry_rate_hz": "Hz",
         "recorded_commands": "-", "v_max_abs_diff_m_s": "m/s", "v_rms_diff_m_s": "m/s",
         "omega_max_abs_diff_rad_s": "rad/s", "omega_rms_diff_rad_s": "rad/s", "max_error_m": "m",
         "rms_error_m": "m", "final_error_m": "m", "time_saturated_s": "s", "time_near_singular_s": "s",
         "reference_ended_at_s": "s"}


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``replay`` subcommand."""
    parser = subparsers.add_parser(
        "replay", help="the ROS 2 node's controller on a recorded bag, offline",
        description="Step the controller of a node file on each odometry message of a ROS 2 bag (MCAP), "
                    "offline, and write DIR/replay.csv (its commands next to the recorded ones), "
                    "DIR/replay.json (metrics with units) and figures. See docs/ros2_bags.md.")
    parser.add_argument("bag", help="ROS 2 bag: one .mcap file")
    parser.add_argument("node", help="node file (NODE.toml, as for flatrack ros2)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    parser.set_defaults(func=handler)
    return parser


def handler(args) -> int:
    """Run ``flatrack replay``; bad input raises FlatrackError (one line, exit 2)."""
    from flatrack.extras import require  # noqa: PLC0415

    require("rosbags", feature="flatrack replay")
    from flatrack.ros2 import bags  # noqa: PLC0415
    from flatrack.ros2.config import load_node_config  # noqa: PLC0415

    config = load_node_config(args.node)
    out = prepare_out(args.out)
    started = time.perf_counter()
    series = bags.read_bag(args.bag, names=bags.BagNames.of(config), distro=config.distro)
    result = bags.replay_node(series, config)
    metrics = replay_metrics(result)
    metrics.update(bag=str(args.bag), node=str(args.node), topics=series.topics,
                   wall_time_s=round(time.perf_counter() - started, 4))
    written = [write_replay_csv(result, out / "replay.csv"), _write_metrics(metrics, out / "replay.json")]
    if not args.no_plots:
        written += plot_replay(result, out, title=Path(args.bag).name)
    if not args.quiet:
        print(f"{args.bag}: {metrics['steps']} odometry messages over {metrics['duration_s']:.4g} s, "
              f"{metrics['recorded_commands']} recorded commands")
        for key in ("v_max_abs_diff_m_s", "omega_max_abs_diff_rad_s", "max_error_m", "rms_error_m"):
            value = metrics[key]
            print(f"  {key:<28} {'n/a' if value is None else f'{value:.4g}'} {UNITS[key]}")
        print(f"wrote {', '.join(p.name for p in written)} to {out}")
    return EXIT_OK


def _max_rms(diff: np.ndarray) -> tuple[float | None, float | None]:
    import numpy as np  # noqa: PLC0415  (the command line imports this module: numpy only when used)
    diff = diff[np.isfinite(diff)]
    if diff.size == 0:
        return None, None
    return float(np.max(np.abs(diff))), float(np.sqrt(np.mean(diff ** 2)))


def replay_metrics(result) -> dict:
    """The metrics of ``replay.json`` (keys carry their unit; :data:`UNITS` lists them) for a ReplayResult."""
    import numpy as np  # noqa: PLC0415  (the command line imports this module: numpy only when used)
    t, c = result.t, result.commands
    dt = np.append(np.diff(t), 0.0)       # each step's command holds until the next
    error = np.hypot(c["e_x"], c["e_y"])
    v_max, v_rms = _max_rms(c["v"] - result.recorded_v)
    w_max, w_rms = _max_rms(c["omega"] - result.recorded_omega)
    ended = np.flatnonzero(c["reference_ended"])
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return {
        "steps": int(len(t)), "duration_s": float(t[-1] - t[0]),
        "odometry_rate_hz": 1.0 / period if period > 0 else None,
        "recorded_commands": int(np.count_nonzero(np.isfinite(result.recorded_v))),
        "odometry_dropped": result.dropped, "restarts": int(np.count_nonzero(c["restarted"])),
        "v_max_abs_diff_m_s": v_max, "v_rms_diff_m_s": v_rms,
        "omega_max_abs_diff_rad_s": w_max, "omega_rms_diff_rad_s": w_rms,
        "max_error_m": float(np.max(error)), "rms_error_m": float(np.sqrt(np.mean(error ** 2))),
        "final_error_m": float(error[-1]),
        "time_saturated_s": float(np.sum(dt[c["saturated"]])), "time_near_singular_s": float(np.sum(dt[c["near_singular"]])),
        "reference_ended_at_s": float(t[ended[0]]) if ended.size else None,
        "units": UNITS,
    }


def write_replay_csv(result, path: Path) -> Path:
    """Write ``replay.csv`` (header row, :data:`CSV_COLUMNS`, SI units; empty cells for NaN)."""
    c = result.commands
    columns = {"t": result.t, "stamp_ns": result.stamp, "x": result.x, "y": result.y, "theta": result.theta,
               **{k: c[k] for k in ("x_ref", "y_ref", "e_x", "e_y", "v", "omega", "wheel_left", "wheel_right")},
               "v_recorded": result.recorded_v, "omega_recorded": result.recorded_omega,
               **{k: c[k].astype(int) for k in ("saturated", "near_singular", "reference_ended", "restarted")}}
    path = Path(path)
    with atomic_output(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for row in zip(*(columns[k] for k in CSV_COLUMNS)):
            writer.writerow(["" if isinstance(v, float) and v != v else repr(v.item() if hasattr(v, "item") else v)
                             for v in row])
    return path


def _write_metrics(metrics: dict, path: Path) -> Path:
    from flatrack.strict_json import write_json  # noqa: PLC0415

    return write_json(path, metrics)


def plot_replay(result, out: Path, title: str) -> list[Path]:
    """``replay_commands.png`` (v, omega: replayed solid, recorded dashed) and ``replay_path.png`` (the
    odometry path on the reference, equal axes, m) in ``out``; ``title`` is shown as typed."""
    import numpy as np  # noqa: PLC0415  (the command line imports this module: numpy only when used)
    from flatrack.apps.plotting import FigureData, new_figure, plain_text, plot_path, save_figure  # noqa: PLC0415

    c = result.commands
    fig, axes = new_figure((7.0, 5.0), 2, 1, sharex=True)
    for ax, key, recorded, label in ((axes[0], "v", result.recorded_v, "v [m/s]"),
                                     (axes[1], "omega", result.recorded_omega, "omega [rad/s]")):
        ax.plot(result.t, c[key], color="tab:blue", lw=1.4, label="replayed")
        if np.any(np.isfinite(recorded)):
            ax.plot(result.t, recorded, color="k", ls="--", lw=0.9, label="recorded")
        ax.set_ylabel(plain_text(label))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(plain_text(f"{title}: commands"))
    commands = save_figure(fig, Path(out) / "replay_commands.png")
    reference = np.full((len(result.t), 3, 2), np.nan)      # the path figure reads positions only
    reference[:, 0, 0], reference[:, 0, 1] = c["x_ref"], c["y_ref"]
    data = FigureData(result.t, result.x, result.y, c["v"], result.theta, np.stack([c["e_x"], c["e_y"]], 1), None,
                      reference)
    return [commands, plot_path({"odometry": data}, Path(out) / "replay_path.png", f"{title}: path (o = start)")]
