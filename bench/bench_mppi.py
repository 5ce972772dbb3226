"""Benchmark: MPPI's rollouts in C against numpy, per step and in ``flatrack compare paper``.

1. One MPPI step (``MPPIController.step``, the paper suite's loop settings, its defaults: 1000
   samples x 30 steps) on the paper's case 1, the C rollouts (``rollouts = "c"``, the default when
   the C core is built) and the numpy ones (``rollouts = "numpy"``, the oracle) stepping the same
   closed loop side by side, step by step (so both see the same machine), with the MPPI of commit
   ``PREVIOUS`` (numpy in single precision, before the C rollouts: the "before" figure) stepping a
   third copy: median wall time per step over the run, and the noise draw alone
   (``Generator.standard_normal``, the same on every path), which no path can go below.
2. ``flatrack compare paper`` (6 scenarios x 9 controllers, 54 runs, local Dask cluster, figures
   included) through the command line, alternately as shipped (MPPI's rollouts in C) and with the
   MPPI entry given ``rollouts = "numpy"`` (the baseline, the same comparison otherwise): wall
   time and CPU time (this process's children, the workers included) of each, ``--repeats`` times.
3. Where the C run's time goes: the summed run time per controller in the workers (from its
   table), the report (Markdown and the 7 figures) written again in this process, and each
   controller's six runs once more in this process, one after another, as CPU time (less
   sensitive to other jobs than wall time). Section 1 also times the C kernel alone
   (``ftk_mppi_iterate`` through cffi, 200 calls on the same inputs).

Prints the figures and, unless ``--no-write``, stores them under the key ``"compare_mppi"`` of
``out/bench/results.json`` (or of the tracked ``bench/results.json`` with ``--record``).

Usage: ``python bench/bench_mppi.py [--repeats N] [--workers N] [--record] [--no-write]``
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from flatrack.apps.compare import load_compare
from flatrack.control.interface import Measurement
from flatrack.control.mppi import MPPIController
from flatrack.simulation.plants import rk4_unicycle
from results_store import ROOT, add_output_arguments, store_results

#: The last commit whose MPPI rolled out in numpy only (single precision): the "before" of section 1.
PREVIOUS = "18a3e8716755f23b9a11a4dbdc9a55fe6447b191"


def previous_mppi(directory: Path):
    """``MPPIController`` of commit :data:`PREVIOUS` (its module file from git, imported), or None."""
    shown = subprocess.run(["git", "show", f"{PREVIOUS}:src/flatrack/control/mppi.py"], cwd=ROOT,
                           capture_output=True, text=True)
    if shown.returncode != 0:
        return None
    path = directory / "mppi_previous.py"
    path.write_text(shown.stdout)
    spec = importlib.util.spec_from_file_location("mppi_previous", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.MPPIController


def step_times(steps: int | None, directory: Path) -> dict:
    """Section 1: per-step wall time of the paths on case 1, in lockstep."""
    plan = load_compare("paper")
    scenario, dt = plan.loop_settings(plan.scenarios[0].load())
    ctls = {mode: MPPIController(scenario.controller, scenario.trajectory, dt=dt, rollouts=mode)
            for mode in ("c", "numpy")}
    previous = previous_mppi(directory)
    if previous is not None:
        ctls["previous"] = previous(scenario.controller, scenario.trajectory, dt=dt)
    init = scenario.initial
    state = {mode: (init.x, init.y, init.theta) for mode in ctls}
    for mode, ctl in ctls.items():
        ctl.reset(0.0, init.u)
    n = steps or int(round(scenario.simulation.duration / dt))
    times = {mode: [] for mode in ctls}
    for k in range(n):
        for mode, ctl in ctls.items():
            x, y, th = state[mode]
            started = time.perf_counter()
            cmd = ctl.step(k * dt, Measurement(x=x, y=y, theta=th))
            times[mode].append(time.perf_counter() - started)
            state[mode] = rk4_unicycle(x, y, th, cmd.v, cmd.omega, dt, plan.substeps)
    kernel = kernel_time(ctls["c"], scenario, dt)
    rng = np.random.default_rng(0)
    draws = []
    for _ in range(200):
        started = time.perf_counter()
        rng.standard_normal((1000, 30, 2), dtype=np.float32)
        draws.append(time.perf_counter() - started)
    gap = max(abs(state["c"][i] - state["numpy"][i]) for i in range(3))
    out = {f"{mode}_step_ms": round(float(np.median(t)) * 1e3, 3) for mode, t in times.items()}
    out.update({"noise_draw_ms": round(float(np.median(draws)) * 1e3, 3), "kernel_ms": round(kernel * 1e3, 3),
                "steps": n,
                "numpy_over_c": round(out["numpy_step_ms"] / out["c_step_ms"], 2),
                "final_pose_difference_c_numpy": float(gap), "previous_commit": PREVIOUS if previous else None})
    before = ""
    if previous is not None:
        out["previous_over_c"] = round(out["previous_step_ms"] / out["c_step_ms"], 2)
        before = f", before (numpy, single precision) {out['previous_step_ms']:.2f} ms ({out['previous_over_c']:.2f}x)"
    print(f"MPPI step on case 1 ({n} steps): C {out['c_step_ms']:.2f} ms, numpy {out['numpy_step_ms']:.2f} ms "
          f"({out['numpy_over_c']:.2f}x){before}; the noise draw alone {out['noise_draw_ms']:.2f} ms, the C "
          f"kernel alone {out['kernel_ms']:.2f} ms; "
          f"final poses of C and numpy differ by {gap:.1e}")
    return out


def kernel_time(ctl, scenario, dt: float, calls: int = 200) -> float:
    """Median wall time (s) of one ``ftk_mppi_iterate`` call (through cffi) on the case's first step."""
    init = scenario.initial
    pose = ctl.reference.poses(ctl._sample_times(0.0))
    ref = {"x": pose.x, "y": pose.y, "theta": pose.theta, "v": pose.v, "omega": pose.omega}
    plan = np.column_stack([pose.v[:-1], pose.omega[:-1]])
    noise = np.random.default_rng(1).standard_normal((ctl.options["samples"], ctl.n, 2), dtype=np.float32)
    times = []
    for _ in range(calls):
        started = time.perf_counter()
        ctl._kernel.iterate((init.x, init.y, init.theta), plan, noise, ref, init.u, dt)
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def cpu_budget() -> dict:
    """CPU time (s) of each controller's six runs of the suite, one after another in this process."""
    from flatrack.apps.compare import run_one

    plan = load_compare("paper")
    total: dict = {}
    for scen in plan.scenarios:
        scenario, dt = plan.loop_settings(scen.load())
        for c in plan.controllers:
            started = time.process_time()
            run_one(plan, scenario, dt, c, plan.seeds[0])
            total[c.label] = total.get(c.label, 0.0) + time.process_time() - started
    out = {k: round(v, 2) for k, v in total.items()}
    print("CPU time of each controller's six runs in this process, s: "
          + ", ".join(f"{k} {v}" for k, v in out.items()) + f"; all {sum(total.values()):.1f}")
    return out


def numpy_file(directory: Path) -> Path:
    """The paper suite with its MPPI entry on the numpy rollouts (everything else as shipped)."""
    plan = load_compare("paper")
    paths = ", ".join(f'"{s.path}"' for s in plan.scenarios)
    items = []
    for c in plan.controllers:
        extra = {**c.options, "rollouts": "numpy"} if c.name == "mppi" else dict(c.options)
        fields = [f"name = {json.dumps(c.name)}", f"label = {json.dumps(c.label)}"]
        fields += [f"{k} = {json.dumps(v)}" for k, v in extra.items()]   # numbers, text, lists: TOML's syntax too
        items.append("{ " + ", ".join(fields) + " }")
    text = (f'name = "paper"\nscenarios = [{paths}]\nseeds = 1\nrate_hz = {plan.rate_hz}\n'
            f"substeps = {plan.substeps}\nlost_m = {plan.lost_m}\ncontrollers = [{', '.join(items)}]\n")
    path = directory / "paper_numpy_mppi.toml"
    path.write_text(text)
    return path


def compare_run(source: str, out: Path, workers: int | None) -> dict:
    cmd = [sys.executable, "-m", "flatrack.apps.cli", "compare", source, "--out", str(out), "--quiet"]
    if workers:
        cmd += ["--workers", str(workers)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    table = pd.read_parquet(out / "comparison.parquet")
    return {"wall_s": wall, "cpu_s": cpu, "table": table}


def suite_times(repeats: int, workers: int | None, directory: Path) -> tuple[dict, pd.DataFrame]:
    """Section 2: the suite as shipped and with numpy MPPI, alternately."""
    runs = {"c": [], "numpy": []}
    source = {"c": "paper", "numpy": str(numpy_file(directory))}
    table = None
    for r in range(repeats):
        for mode in ("c", "numpy"):
            res = compare_run(source[mode], directory / f"out_{mode}_{r}", workers)
            mppi = float(res["table"].loc[res["table"]["controller_name"] == "mppi", "elapsed_s"].sum())
            runs[mode].append({"wall_s": round(res["wall_s"], 2), "cpu_s": round(res["cpu_s"], 2),
                               "mppi_runs_s": round(mppi, 2)})
            print(f"flatrack compare paper, MPPI rollouts in {mode}: {res['wall_s']:.1f} s wall, "
                  f"{res['cpu_s']:.1f} s CPU (MPPI's 6 runs {mppi:.1f} s in the workers)")
            if mode == "c":
                table = res["table"]
    med = {mode: {k: round(float(np.median([x[k] for x in v])), 2) for k in v[0]} for mode, v in runs.items()}
    out = {"runs": runs, "median": med, "numpy_over_c_wall": round(med["numpy"]["wall_s"] / med["c"]["wall_s"], 2),
           "target_wall_s": 15.0}
    print(f"median wall: C {med['c']['wall_s']:.1f} s, numpy {med['numpy']['wall_s']:.1f} s "
          f"({out['numpy_over_c_wall']:.2f}x); target <= 15 s: {'met' if med['c']['wall_s'] <= 15 else 'NOT met'}")
    return out, table


def phases(table: pd.DataFrame, directory: Path) -> dict:
    """Section 3: summed run time per controller (workers) and the report written again here."""
    from flatrack.apps.compare_report import write_report

    per = table.groupby("controller_name")["elapsed_s"].sum().round(2).to_dict()
    out = directory / "report_again"
    out.mkdir()
    for name in ("series",):                    # the figures read the stored series of the C run
        os.symlink(directory / "out_c_0" / name, out / name)
    started = time.perf_counter()
    write_report(load_compare("paper"), table, out)
    report = time.perf_counter() - started
    print("summed run time per controller in the workers, s: " + ", ".join(f"{k} {v}" for k, v in per.items()))
    print(f"the report (Markdown and figures) written again here: {report:.1f} s")
    return {"runs_s_by_controller": per, "runs_s_total": round(float(table["elapsed_s"].sum()), 2),
            "report_s": round(report, 2)}


def cpu_model() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.machine()
    return next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), platform.machine())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2, help="runs of each comparison (default 2)")
    parser.add_argument("--workers", type=int, default=None, help="local cluster size (default: CPU count)")
    parser.add_argument("--steps", type=int, default=None, help="steps of section 1 (default: the whole case)")
    add_output_arguments(parser)
    args = parser.parse_args(argv)
    load = round(os.getloadavg()[0], 2)
    with tempfile.TemporaryDirectory() as tmp:
        step = step_times(args.steps, Path(tmp))
        suite, table = suite_times(args.repeats, args.workers, Path(tmp))
        split = phases(table, Path(tmp))
    split["cpu_s_by_controller_in_process"] = cpu_budget()
    entry = {"step": step, "suite": suite, "phases": split, "workers": args.workers or os.cpu_count(),
             "cpu_count": os.cpu_count(), "load_average_1min_at_start": load,
             "load_average_1min_at_end": round(os.getloadavg()[0], 2), "python_version": platform.python_version(),
             "numpy_version": np.__version__, "machine": cpu_model(),
             "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    if not args.no_write:
        store_results("compare_mppi", entry, record=args.record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
