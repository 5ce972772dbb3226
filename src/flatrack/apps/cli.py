"""Command line interface: ``flatrack run``, ``flatrack paper`` (and ``synth``, ``sweep``).

User-caused errors print one line ``flatrack: error: ...`` on stderr and exit
with status 2; nothing already written is removed. A feature whose optional
library is missing prints ``flatrack COMMAND: error: FEATURE needs LIBRARY: pip
install 'flatrack[EXTRA]'`` (:mod:`flatrack.extras`) and exits with status 1; but
``flatrack run`` without matplotlib still writes its metrics and CSV and only warns
that the plots need ``[plots]``.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
import warnings
from pathlib import Path

from flatrack import __version__
from flatrack.apps import analyze, synth_cli
from flatrack.apps import tune as tune_cli
from flatrack.apps import replay as replay_cli
from flatrack.apps import compare as compare_cli
from flatrack.apps import ros2_cli
from flatrack.apps.cli_common import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, check_workers, os_error_text, prepare_out
from flatrack.apps.sweep import cli as sweep_cli
from flatrack.errors import FlatrackError
from flatrack.extras import MissingExtraError

METRICS_TABLE = (
    ("max_deviation_m", "max deviation", "m"),
    ("settling_time_s", "settling time", "s"),
    ("steady_state_mean_error_m", "steady-state mean error", "m"),
    ("rms_error_m", "RMS error", "m"),
    ("final_error_m", "final error", "m"),
    ("closed_form_max_abs_diff_m", "max |sim - closed form|", "m"),
    ("peak_radial_accel_m_s2", "peak radial acceleration", "m/s^2"),
    ("time_saturated_s", "time saturated", "s"),
    ("time_near_singular_s", "time near u = 0", "s"),
)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def format_metrics(metrics: dict) -> str:
    """A short aligned table of the main metrics."""
    lines = []
    for key, label, unit in METRICS_TABLE:
        value = metrics.get(key)
        if key == "settling_time_s":
            label = f"{label} (band {metrics['settling_band_m']:g} m)"
        text = "n/a" if value is None else f"{value:.4g} {unit}"
        lines.append(f"  {label:<36} {text}")
    return "\n".join(lines)


def sampling_warnings(scenario, info: dict) -> list[str]:
    """Warnings about the run: a sampled controller slower than the gains' stability bound."""
    mode = info.get("mode")
    rate = info.get("rate_hz") if mode == "sampled" else info.get("outer_rate_hz") if mode == "sensors" else None
    if rate is None:
        return []
    gains = scenario.controller.gains
    bound = gains.min_sample_rate()
    if not rate < bound:
        return []
    key = "simulation.rate_hz" if mode == "sampled" else "loops.outer_rate_hz"
    return [f"{scenario.source}: {key}: the controller runs at {rate:g} Hz, below 2 x the largest "
            f"closed-loop pole |p| = {bound / 2:.4g} 1/s ({gains.describe()}); the sampled loop may be "
            f"unstable: use a rate of at least {bound:.4g} Hz"]


def _cmd_run(args) -> int:
    from flatrack.api import load_scenario
    from flatrack.api import simulate
    from flatrack.errors import ScenarioError

    scenario = load_scenario(args.scenario)
    out = prepare_out(args.out)
    if args.bag is not None:
        _check_bag(args)
    started = time.perf_counter()
    try:
        result = simulate(scenario, backend=args.backend)
    except (ScenarioError, MissingExtraError):
        raise
    except FlatrackError as exc:
        raise FlatrackError(f"{args.scenario}: simulation: {exc}") from None
    except (ArithmeticError, ValueError, RuntimeError, MemoryError) as exc:
        raise FlatrackError(f"{args.scenario}: simulation: {type(exc).__name__}: {exc}") from None
    elapsed = time.perf_counter() - started
    result.info["wall_time_s"] = round(elapsed, 4)
    warns = sampling_warnings(scenario, result.info)
    if warns:
        result.info["warnings"] = result.info.get("warnings", []) + warns
        for text in warns:
            print(f"flatrack: warning: {text}", file=sys.stderr)
    result.write_metrics(out / "metrics.json")
    result.write_csv(out / "trajectory.csv")
    if args.bag is not None:
        from flatrack.ros2.bags import write_run_bag  # noqa: PLC0415

        write_run_bag(result, args.bag, distro=args.bag_distro)
    figures = []
    if not args.no_plots:
        try:
            figures = _plots(result, out, args.quiet)
        except MissingExtraError as exc:
            # The run's results are written: a core install without matplotlib loses only the figures.
            print(f"flatrack run: warning: no plots: {exc} (--no-plots skips them)", file=sys.stderr)
    if not args.quiet:
        print(f"{scenario.name}: {result.info.get('mode')} simulation, {scenario.simulation.duration:g} s, "
              f"backend {result.info.get('backend')}, {elapsed:.2f} s wall")
        print(format_metrics(result.metrics))
        written = ["metrics.json", "trajectory.csv"] + [p.name for p in figures]
        print(f"wrote {', '.join(written)} to {out}" + (f" and the bag {args.bag}" if args.bag else ""))
    return EXIT_OK


def _check_bag(args) -> None:
    """``--bag``: the extra and the output path, checked before the simulation starts."""
    from flatrack.extras import require  # noqa: PLC0415

    require("rosbags", feature="flatrack run --bag")
    from flatrack.ros2.bags import check_bag_output, typestore  # noqa: PLC0415

    typestore(args.bag_distro, "--bag-distro")
    check_bag_output(args.bag)


def _plots(result, out: Path, quiet: bool) -> list[Path]:
    """The run's figures (and the picture strip of a MuJoCo run); MissingExtraError without matplotlib."""
    from flatrack.apps.plotting import plot_run  # noqa: PLC0415 (matplotlib only when figures are drawn)

    figures = plot_run(result, out)
    if getattr(result.scenario.plant, "kind", None) == "mujoco":
        from flatrack.apps.render import render_strip  # noqa: PLC0415

        strip, note = render_strip(result, out / "strip.png")
        figures += [strip] if strip is not None else []
        if note and not quiet:
            print(note)
    return figures


def _cmd_paper(args) -> int:
    from flatrack.extras import require  # noqa: PLC0415

    # Every section of the report: figures, the MuJoCo plant, the loop analysis, the MPC outer loop.
    require("matplotlib", "mujoco", "control", "osqp", feature="the paper's report", extra="all")
    from flatrack.apps.report import reproduce_paper  # noqa: PLC0415

    out = Path(args.out)
    started = time.perf_counter()

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"[{time.perf_counter() - started:6.1f} s] {message}", flush=True)

    workers = check_workers(args.workers)
    prepare_out(out)
    report = reproduce_paper(out, progress=progress, cases=args.case, sensors=not args.no_sensors, workers=workers)
    progress(f"report written to {report}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flatrack",
        description="Flatness-based trajectory tracking of differential-drive robots: simulate scenarios, "
                    "reproduce the paper's cases, synthesize linearizing controllers, run sweeps.",
        epilog="Units are SI throughout (m, s, rad, rad/s); angles are CCW positive in the world frame. "
               "Exit status: 0 ok, 1 failure, 2 bad input.")
    parser.add_argument("--version", action="version", version=f"flatrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    run = sub.add_parser("run", help="simulate one scenario file",
                         description="Simulate one scenario (TOML) and write DIR/metrics.json, "
                                     "DIR/trajectory.csv and plots (path, error vs time with the closed "
                                     "form, speed and heading). See docs/scenarios.md for the schema.")
    run.add_argument("scenario", help="scenario file (.toml)")
    run.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    run.add_argument("--backend", choices=("auto", "python", "c"), default="auto",
                     help="auto: the compiled C core for sensor scenarios (where it applies), python for the "
                          "others; python; or c: the compiled core (sampled mode) (default: %(default)s)")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    run.add_argument("--bag", metavar="OUT.mcap", help="also write the run as a ROS 2 bag (MCAP): odometry, "
                                                      "reference path, commands, joint states, TF (docs/ros2_bags.md)")
    run.add_argument("--bag-distro", metavar="DISTRO",
                     help="humble or jazzy: the ROS 2 message definitions and type hashes of the bag "
                          "(default: a node file's, jazzy)")
    run.set_defaults(func=_cmd_run)

    paper = sub.add_parser("paper", help="reproduce every simulation case of the paper",
                           description="Run the paper's simulation cases 1-6 (controllers A and B), check "
                                       "them against the closed-form error, and write DIR/report.md with "
                                       "tables and figures.")
    paper.add_argument("--out", required=True, metavar="DIR", help="output directory")
    paper.add_argument("--case", action="append", type=int, choices=range(1, 7), metavar="N",
                       help="only case N (1-6); repeatable (default: all)")
    paper.add_argument("--no-sensors", action="store_true", help="skip the sensor-based section")
    paper.add_argument("--workers", type=int, metavar="N",
                       help="worker processes for the report's sections (default: one per CPU; 1: in this process)")
    paper.add_argument("--quiet", "-q", action="store_true", help="no progress output")
    paper.set_defaults(func=_cmd_paper)

    # Each command module registers its own subcommand; their heavy imports wait for the handler.
    synth_cli.register(sub)
    sweep_cli.register(sub)
    analyze.register(sub)
    compare_cli.register(sub)
    tune_cli.register(sub)
    ros2_cli.register(sub)
    replay_cli.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flatrack`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return EXIT_USAGE
    import numpy as np  # noqa: PLC0415 (after parsing: --help and usage errors need no numpy)

    # Numerical warnings (overflow, division by zero in a user's expression) are not output:
    # a failing run is one error line. Child processes (sweep workers) inherit the filter.
    saved = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, [saved, "ignore::RuntimeWarning"]))
    from flatrack.apps.tasks import TaskError  # noqa: PLC0415

    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            status = int(args.func(args) or 0)
        if _console_process():
            # The process ends next: exempting the objects of pandas, pyarrow and matplotlib from the
            # collections at interpreter exit saves about 0.3 s of teardown.
            gc.freeze()
        return status
    except MissingExtraError as exc:
        # Not bad input: this installation lacks an extra. One line naming the extra to install.
        print(f"flatrack {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except TaskError as exc:
        # A report section failed for another reason than bad input: a failure, not a usage error.
        print(f"flatrack: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except FlatrackError as exc:
        print(f"flatrack: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("flatrack: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"flatrack: error: {os_error_text(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        if saved is None:
            os.environ.pop("PYTHONWARNINGS", None)
        else:
            os.environ["PYTHONWARNINGS"] = saved


def _console_process() -> bool:
    """True when this process is the ``flatrack`` command (not a program calling :func:`main`)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return (spec is not None and spec.name == "flatrack.apps.cli") or os.path.basename(sys.argv[0]) == "flatrack"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
