"""``flatrack sweep SWEEP.toml --out DIR``: run or resume a sweep on local workers or a Dask cluster."""

from __future__ import annotations

import sys

__all__ = ["register"]


def _handler(args) -> int:
    from flatrack.extras import require

    # Before anything else: the store, its table, the progress bar, the cluster, the summary's plots.
    require("pandas", "pyarrow", "tqdm", "dask", "distributed", *(() if args.no_summary else ("matplotlib",)),
            feature="a sweep", extra="sweep")
    from flatrack.apps.cli_common import check_scheduler, check_workers, prepare_out
    from flatrack.apps.tasks import TaskError
    from flatrack.apps.sweep.runner import run_sweep
    from flatrack.apps.sweep.spec import load_sweep
    from flatrack.errors import FlatrackError

    check_workers(args.workers)
    check_scheduler(args.scheduler)
    if args.scheduler and args.workers is not None:
        raise FlatrackError("--workers applies to the local cluster; an existing --scheduler brings its own workers")
    if args.scheduler and args.processes:
        raise FlatrackError("--processes applies to the local workers; an existing --scheduler brings its own")
    spec = load_sweep(args.sweep)
    prepare_out(args.out)

    def say(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    outcome = run_sweep(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                        processes=True if args.processes else None,
                        progress=not (args.quiet or args.no_progress), summary=not args.no_summary,
                        retry_failed=args.retry_failed, say=say, backend=args.backend)
    if outcome.skipped:
        say(f"skipped {outcome.skipped} runs already stored")
    say(f"{outcome.done} runs ok, {outcome.failed} failed this time; {outcome.total} in the sweep; "
        f"{outcome.wall_time_s:.1f} s wall")
    say(f"results: {outcome.results}" + (f"; summary: {outcome.summary}" if outcome.summary else ""))
    if outcome.unfinished:
        raise TaskError(outcome.unfinished)
    return 0


def register(subparsers) -> None:
    """Add the ``sweep`` subcommand to the ``flatrack`` argument parser."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep / Monte Carlo study on local workers or a Dask cluster",
        description="Run a grid or random sweep over scenario parameters (dotted keys such as controller.a, "
                    "disturbances.wheel_radius_scale, sensors.lps.noise_std) with several seeds per point. "
                    "The runs of each finished task are stored at once in DIR/runs/ (Parquet, one file per "
                    "chunk of runs); rerunning skips stored runs, so an interrupted sweep resumes where it stopped. Failed runs are "
                    "stored with their error. Writes DIR/results.parquet, DIR/summary.md and PNG plots. "
                    "See docs/sweeps.md.")
    p.add_argument("sweep", help="sweep file (.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="results directory (created if missing)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="address of an existing Dask scheduler (default: a local cluster on this machine)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="local workers (default: the number of CPU cores)")
    p.add_argument("--processes", action="store_true",
                   help="local workers in processes (a Dask LocalCluster) even when every run goes to the "
                        "compiled C sensor loop, which runs in threads of this process by default")
    p.add_argument("--resume", action="store_true",
                   help="continue a sweep in DIR (stored runs are always skipped; this states the intent)")
    p.add_argument("--backend", choices=("auto", "python", "c"), default="auto",
                   help="auto: sensor scenarios on the compiled C loop where it applies, the rest in Python; "
                        "python; or c (default: %(default)s)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the runs stored as failed")
    p.add_argument("--no-summary", action="store_true", help="skip summary.md and the plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=_handler)
