"""Hostile input to sweeps: work bounded before it grows, and a results store that heals.

A generated corpus, member by member:

- work caps: grids of growing dimension (1 to 12 parameters of 10 values, 100 of 2),
  ``linspace`` counts from 1e5 + 1 to 1e300, random draws and runs just above the caps,
  run sample counts just above the cap (checked in time and memory);
- damaged run files: truncated at many lengths, garbage bytes, empty, a wrong run id,
  wrong row counts, a directory; each is set aside and redone;
- mixed-type parameter values in several orders (grid and random mode);
- damaged ``sweep.json`` (empty, truncated, wrong JSON type, not UTF-8, no hash);
- two writers on one output directory.

One small real sweep is run once (module fixture) and copied for each member.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
import tomllib
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import runs_of, stored_ids
from flatrack.apps.sweep import ResultStore, load_sweep, run_sweep, sweep_from_dict
from flatrack.apps.sweep.store import BASE_HASH_KEY, STALE_TEMP_S, is_stale_temp, temp_path
from flatrack.errors import FlatrackError
from flatrack.core import limits
from flatrack.api import scenario_from_dict

SRC = Path(__file__).resolve().parents[1] / "src"

BASE = """
name = "hostile base"
[trajectory]
kind = "circle"
center = [1.0, 4.0]
radius = 5.0
speed = 5.0
phase = -1.5707963267948966
[robot]
initial = { x = 4.0, y = 1.0, theta = 0.0, u = 5.0 }
preset = "paper_cases"
[controller]
a = 1.2
[simulation]
duration = 1.0
[sensors]
seed = 0
[loops]
inner_rate_hz = 100.0
between = "predict"
"""

SWEEP = """
[sweep]
name = "hostile"
scenario = "base.toml"
seeds = 3
[parameters]
"controller.a" = [1.0, 2.0]
"""

#: Valid numeric keys of BASE with a base value and a step: the first grid point is valid.
GRID_KEYS = [("controller.a", 1.0, 0.1), ("robot.initial.x", 4.0, 0.01), ("robot.initial.y", 1.0, 0.01),
             ("robot.initial.theta", 0.0, 0.01), ("robot.initial.u", 5.0, 0.01),
             ("disturbances.wheel_radius_scale", 1.0, 0.001), ("disturbances.track_width_scale", 1.0, 0.001),
             ("disturbances.longitudinal_slip", 0.0, 0.01), ("disturbances.lateral_slip_s", 0.0, 0.01),
             ("sensors.lps.noise_std", 0.02, 0.001), ("sensors.gyro.noise_std", 0.005, 0.001),
             ("sensors.accel.noise_std", 0.05, 0.001)]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def _limit_memory(gib: float = 3.0):
    def apply():
        size = int(gib * 2 ** 30)
        resource.setrlimit(resource.RLIMIT_AS, (size, size))
    return apply


def cli(*args, timeout=60.0, gib=3.0, cwd=None) -> subprocess.CompletedProcess:
    """``flatrack ARGS`` in a child process with a time limit and an address-space limit."""
    return subprocess.run([sys.executable, "-m", "flatrack.apps.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=_env(), preexec_fn=_limit_memory(gib), cwd=cwd)


def one_error_line(proc: subprocess.CompletedProcess, *words: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr[-2000:]
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("flatrack: error: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def bounded(fn, seconds: float = 2.0, megabytes: float = 50.0):
    """Run ``fn`` (which must raise FlatrackError) within a time and a traced-memory budget."""
    tracemalloc.start()
    started = time.perf_counter()
    try:
        with pytest.raises(FlatrackError) as info:
            fn()
    finally:
        elapsed = time.perf_counter() - started
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert elapsed < seconds, f"took {elapsed:.2f} s"
    assert peak < megabytes * 2 ** 20, f"peak {peak / 2 ** 20:.1f} MB"
    text = str(info.value)
    assert "\n" not in text
    return text


@pytest.fixture(scope="module")
def base_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    (d / "base.toml").write_text(BASE)
    (d / "sweep.toml").write_text(SWEEP)
    return d


def sweep_dict(params: dict, **sw) -> dict:
    return {"sweep": {"scenario": "base.toml", **sw}, "parameters": params}


@pytest.fixture(scope="module", params=["chunks", "one-row files"])
def reference(base_dir, request):
    """One real sweep (2 points x 3 seeds), stored once; members work on copies of it.

    Two layouts of ``DIR/runs``: the chunk files a sweep writes (per point one file of two runs and one of one), and
    the one-row files named by run id of stores written by earlier versions.
    """
    spec = load_sweep(base_dir / "sweep.toml")
    out = base_dir / f"reference-{request.param.replace(' ', '-')}"
    outcome = run_sweep(spec, out, workers=1, processes=False, progress=False, summary=False)
    assert (outcome.total, outcome.done, outcome.failed) == (6, 6, 0)
    df = pd.read_parquet(out / "results.parquet")
    files = list((out / "runs").glob("*.parquet"))
    assert len(files) == 4 and stored_ids(out) == sorted(df["run_id"])       # per point: 2 + 1 runs
    if request.param == "one-row files":
        store = ResultStore(out)
        store.open(manifest(spec))
        for f in files:
            f.unlink()
        for row in df.to_dict("records"):
            store.write(row)
        assert sorted(p.stem for p in (out / "runs").glob("*.parquet")) == sorted(df["run_id"])
    return spec, out, df


def file_of(out: Path, rid: str) -> Path:
    """The run file of ``out`` that holds run ``rid``."""
    return next(p for p in sorted((out / "runs").glob("*.parquet")) if rid in runs_of(p))


def copy_store(reference, tmp_path) -> tuple:
    spec, out, df = reference
    dest = tmp_path / "out"
    shutil.copytree(out, dest)
    return spec, dest, df


def manifest(spec) -> dict:
    return {"name": spec.name, "scenario": str(spec.scenario_path), "base_hash": spec.base_hash}


# ----------------------------------------------------------------------------- class 1: work caps

GRID_MEMBERS = [(d, 10, 1) for d in (1, 2, 3, 4)] + [(6, 10, 2)] + [(d, 10, 1) for d in range(7, 13)] + \
    [(9, 10, 10), (12, 10, 1000), (100, 2, 1)]


@pytest.mark.parametrize("dims,values,seeds", GRID_MEMBERS, ids=[f"{d}x{v}x{s}seeds" for d, v, s in GRID_MEMBERS])
def test_grids_of_growing_dimension_are_sized_before_they_are_built(base_dir, dims, values, seeds):
    keys = GRID_KEYS * (dims // len(GRID_KEYS) + 1)
    params = {}
    for i in range(dims):
        key, start, step = keys[i]
        name = key if i < len(GRID_KEYS) else f"disturbances.extra_{i}"
        params[name] = [start + step * k for k in range(values)]
    data = sweep_dict(params, seeds=seeds)
    runs = values ** dims * seeds
    if runs <= limits.MAX_SWEEP_RUNS and dims <= len(GRID_KEYS):
        spec = sweep_from_dict(data, source=str(base_dir / "s.toml"), base_dir=base_dir)
        assert len(spec.runs) == runs
        return
    text = bounded(lambda: sweep_from_dict(data, source=str(base_dir / "s.toml"), base_dir=base_dir))
    assert "s.toml: parameters: " in text and "runs, more than the cap of 1e6 per sweep" in text


LINSPACE_COUNTS = [limits.MAX_VALUES_PER_PARAMETER + 1, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e300]


@pytest.mark.parametrize("count", LINSPACE_COUNTS, ids=lambda c: f"{c:g}")
def test_linspace_counts_are_checked_before_numpy_allocates(base_dir, count):
    data = sweep_dict({"controller.a": {"linspace": [0.5, 2.0, count]}})
    text = bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir))
    assert "s.toml: parameters.controller.a: " in text and "per parameter" in text


@pytest.mark.parametrize("spec", [[0.5, 2.0, float("inf")], [0.5, float("nan"), 3], [0.5, 2.0, 2.5],
                                  [0.5, 2.0, 0], [0.5, 2.0, -1e12], [0.5, 2.0], "x"], ids=str)
def test_bad_linspace_is_one_line(base_dir, spec):
    data = sweep_dict({"controller.a": {"linspace": spec}})
    text = bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir))
    assert "parameters.controller.a" in text


def test_a_linspace_at_the_cap_is_accepted(base_dir):
    data = sweep_dict({"controller.a": {"linspace": [0.5, 2.0, limits.MAX_VALUES_PER_PARAMETER]}})
    assert len(sweep_from_dict(data, source="s.toml", base_dir=base_dir).runs) == limits.MAX_VALUES_PER_PARAMETER


def test_a_long_value_list_is_capped(base_dir):
    data = sweep_dict({"controller.a": [1.0 + 1e-9 * i for i in range(limits.MAX_VALUES_PER_PARAMETER + 1)]})
    assert "per parameter" in bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir),
                                      megabytes=80)


RANDOM_MEMBERS = [
    # (points, seeds, parameters, words)
    (limits.MAX_SWEEP_RUNS + 1, 1, 1, "sweep.points"),
    (10 ** 12, 1, 1, "sweep.points"),
    (limits.MAX_SWEEP_RUNS // 2 + 1, 2, 1, "runs, more than the cap"),
    (limits.MAX_SWEEP_RUNS, 1, 11, "draws, more than the cap"),
    (limits.MAX_SWEEP_RUNS // 10, 11, 1, "runs, more than the cap"),
]


@pytest.mark.parametrize("points,seeds,n_params,words", RANDOM_MEMBERS)
def test_random_draws_and_runs_are_checked_before_drawing(base_dir, points, seeds, n_params, words):
    params = {key: {"uniform": [start, start + 10 * step]} for key, start, step in GRID_KEYS[:n_params]}
    data = sweep_dict(params, mode="random", points=points, seeds=seeds)
    assert words in bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir))


def test_seed_counts_are_capped(base_dir):
    data = sweep_dict({"controller.a": [1.0]}, seeds=limits.MAX_SEEDS + 1)
    assert "sweep.seeds" in bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir))


def _sampled(duration, **sim):
    return {"name": "cap", "trajectory": {"kind": "circle", "radius": 1.0, "speed": 1.0},
            "robot": {"preset": "paper_cases"}, "controller": {"a": 1.2}, "simulation": {"duration": duration, **sim}}


CAP = limits.MAX_SAMPLES_PER_RUN
SAMPLE_MEMBERS = [
    ("sampled, cap + 1", _sampled((CAP + 1) / 1000.0, mode="sampled", rate_hz=1000.0), "simulation.rate_hz"),
    ("sampled, 2 x cap", _sampled(2 * CAP / 1e4, mode="sampled", rate_hz=1e4), "simulation.rate_hz"),
    ("sampled, 1e11", _sampled(1e6, mode="sampled", rate_hz=1e5), "simulation.rate_hz"),
    ("output, cap + 1", _sampled((CAP + 1) / 1e5, output_rate_hz=1e5), "simulation.output_rate_hz"),
    ("output, 500 s at 1e5 Hz", _sampled(500.0, output_rate_hz=1e5), "simulation.output_rate_hz"),
    ("output, 1e6 s at 100 Hz", _sampled(1e6), "simulation.output_rate_hz"),
]


@pytest.mark.parametrize("label,data,key", SAMPLE_MEMBERS, ids=[m[0] for m in SAMPLE_MEMBERS])
def test_run_samples_just_above_the_cap_are_refused(label, data, key):
    text = bounded(lambda: scenario_from_dict(data))
    assert text.startswith(f"<dict>: {key}: ") and "2e6 samples" in text


@pytest.mark.parametrize("data", [_sampled(CAP / 1000.0, mode="sampled", rate_hz=1000.0),
                                  _sampled(CAP / 1e5, output_rate_hz=1e5)], ids=["sampled", "output"])
def test_run_samples_at_the_cap_are_accepted(data):
    scenario_from_dict(data)


@pytest.mark.parametrize("duration,robots", [(CAP / 100.0 + 1.0, 1), (limits.MAX_BATCH_STEPS / 100.0 / 10 + 1, 10),
                                             (1e6, 1)])
def test_sensing_batches_are_capped_before_they_allocate(base_dir, duration, robots):
    from flatrack.simulation.sensing.loop import simulate_batch

    table = tomllib.loads(BASE.replace("duration = 1.0", f"duration = {duration}\noutput_rate_hz = 1.0"))
    scenario = scenario_from_dict(table)
    text = bounded(lambda: simulate_batch(scenario, list(range(robots))), seconds=5.0)
    assert "too large a batch" in text


def test_cli_grid_of_9_parameters_x_10_values_is_one_line_fast(base_dir):
    lines = ["[sweep]", 'scenario = "base.toml"', "[parameters]"]
    lines += [f'"{key}" = [{", ".join(repr(start + step * k) for k in range(10))}]' for key, start, step in GRID_KEYS[:9]]
    path = base_dir / "grid9.toml"
    path.write_text("\n".join(lines) + "\n")
    started = time.perf_counter()
    proc = cli("sweep", path, "--out", base_dir / "grid9", timeout=30, gib=2.0)
    one_error_line(proc, str(path), "parameters: ", "1e9 runs")
    assert time.perf_counter() - started < 30
    assert not (base_dir / "grid9").exists()


# ----------------------------------------------------------------------------- class 5: mixed types

MIXED = [
    ("loops.between", [1.2, "fast", 2.0]),
    ("loops.between", ["fast", 1.2]),
    ("loops.between", ["hold", "predict", 3]),
    ("controller.a", [True, 1.0]),
    ("controller.a", [1, True]),
    ("controller.a", [1.0, False, "x"]),
    ("sensors.lps.enabled", ["yes", False]),
    ("trajectory.center", [[1.0, 4.0], 3.0]),
    ("trajectory.center", ["[1, 4]", [1.0, 4.0]]),
    ("robot.initial", [{"x": 4.0, "y": 1.0, "theta": 0.0, "u": 5.0}, "x"]),
]


@pytest.mark.parametrize("mode", ["grid", "random"])
@pytest.mark.parametrize("key,values", MIXED, ids=[f"{k}={v}" for k, v in MIXED])
def test_mixed_type_values_are_refused_up_front(base_dir, mode, key, values):
    data = sweep_dict({key: values}, **({"mode": "random", "points": 4} if mode == "random" else {}))
    text = bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir))
    assert text.startswith(f"s.toml: parameters.{key}: mixes ")
    assert "all values of a parameter must be numbers, or all text, or all booleans" in text


def test_values_that_cannot_be_stored_are_refused(base_dir):
    import datetime

    data = sweep_dict({"controller.a": [datetime.date(2024, 1, 1)]})
    assert "parameters.controller.a[0]" in bounded(lambda: sweep_from_dict(data, source="s.toml", base_dir=base_dir))


@pytest.mark.parametrize("key,values", [("loops.between", ["hold", "predict"]), ("sensors.lps.enabled", [True, False]),
                                        ("controller.a", [1, 2.5])])
def test_values_of_one_kind_are_accepted(base_dir, key, values):
    assert len(sweep_from_dict(sweep_dict({key: values}), source="s.toml", base_dir=base_dir).points) == 2


def test_cli_mixed_type_values_exit_2_before_anything_is_stored(base_dir):
    path = base_dir / "mixed.toml"
    path.write_text('[sweep]\nscenario = "base.toml"\n[parameters]\n"controller.a" = [1.2, "fast", 2.0]\n')
    proc = cli("sweep", path, "--out", base_dir / "mixed_out", timeout=30)
    one_error_line(proc, str(path), "parameters.controller.a", "numbers, or all text")
    assert not (base_dir / "mixed_out").exists()


# ----------------------------------------------------------------------------- class 5: damaged run files

def _truncate(n):
    return lambda data: data[:n] if n >= 0 else data[:len(data) + n]


def _other_row(spec, store_dir, rid):
    """A good run file of other runs, to be copied under this run's file name."""
    other = next(p for p in (store_dir / "runs").glob("*.parquet") if rid not in runs_of(p))
    return other.read_bytes()


def _table_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


RNG = np.random.default_rng(7)
DAMAGE = {
    **{f"truncated_to_{n}": _truncate(n) for n in (0, 1, 3, 4, 8, 12, 64, 256)},
    **{f"truncated_by_{-n}": _truncate(n) for n in (-1, -4, -5, -8, -9, -100)},
    "truncated_to_half": lambda data: data[:len(data) // 2],
    "garbage_16": lambda data: RNG.bytes(16),
    "garbage_same_size": lambda data: RNG.bytes(len(data)),
    "garbage_between_magic": lambda data: b"PAR1" + RNG.bytes(len(data) - 8) + b"PAR1",
    "zeros": lambda data: bytes(len(data)),
    "text": lambda data: b"this is not a parquet file\n",
    "footer_zeroed": lambda data: data[:-12] + bytes(8) + b"PAR1",
    "zero_rows": lambda data: _table_bytes(pq.read_table(pa.BufferReader(data)).slice(0, 0)),
    "two_rows": lambda data: _table_bytes(pa.concat_tables([pq.read_table(pa.BufferReader(data))] * 2)),
    "no_run_id_column": lambda data: _table_bytes(pa.table({"x": [1.0]})),
}


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_a_damaged_run_file_is_set_aside_not_finished(reference, tmp_path, kind):
    spec, out, df = copy_store(reference, tmp_path)
    rid = spec.runs[2].run_id
    path = file_of(out, rid)
    lost = runs_of(path)
    path.write_bytes(DAMAGE[kind](path.read_bytes()))
    store = ResultStore(out)
    store.open(manifest(spec))
    assert rid not in store.statuses() and len(store.statuses()) == 6 - len(lost)
    assert not path.exists() and len(list((out / "damaged").iterdir())) == 1
    assert any("1 damaged run file" in note for note in store.notes)
    _, rows = store.consolidate([r.run_id for r in spec.runs])          # no ArrowInvalid
    assert len(rows) == 6 - len(lost) and not set(lost) & set(rows["run_id"])
    again = ResultStore(out)
    again.open(manifest(spec))
    assert not again.notes                                                # healed: nothing left to repair


def test_a_run_file_under_another_runs_name_is_damaged(reference, tmp_path):
    spec, out, df = copy_store(reference, tmp_path)
    rid = spec.runs[0].run_id
    path = file_of(out, rid)
    path.write_bytes(_other_row(spec, out, rid))
    store = ResultStore(out)
    store.open(manifest(spec))
    assert rid not in store.statuses()


def test_a_directory_in_place_of_a_run_file_is_set_aside(reference, tmp_path):
    spec, out, df = copy_store(reference, tmp_path)
    rid = spec.runs[1].run_id
    path = file_of(out, rid)
    path.unlink()
    path.mkdir()
    store = ResultStore(out)
    store.open(manifest(spec))
    assert rid not in store.statuses() and not path.exists()


#: What can stand in place of a file the store wrote: never opened (a FIFO would block, /dev/zero never
#: ends), never followed (a link to a good run file elsewhere is not this store's file).
NOT_REGULAR = ("fifo", "dev_zero", "dev_null", "link_to_passwd", "link_to_good_file_outside", "symlink_loop",
               "link_to_fifo", "socket")


def _plant_not_regular(path: Path, member: str, good: bytes) -> Path | None:
    """Put ``member`` at ``path``; returns the outside file a link points to (that must stay unchanged)."""
    if member == "fifo":
        os.mkfifo(path)
    elif member in ("dev_zero", "dev_null"):
        path.symlink_to(f"/dev/{member[4:]}")
    elif member == "link_to_passwd":
        path.symlink_to("/etc/passwd")
    elif member == "link_to_good_file_outside":
        outside = path.parents[2] / "outside.parquet"
        outside.write_bytes(good)
        path.symlink_to(outside)
        return outside
    elif member == "symlink_loop":
        path.symlink_to(path.name + ".loop")
        path.with_name(path.name + ".loop").symlink_to(path.name)
    elif member == "link_to_fifo":
        os.mkfifo(path.parents[2] / "pipe")
        path.symlink_to(path.parents[2] / "pipe")
    elif member == "socket":
        import socket  # noqa: PLC0415

        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    return None


class _Alarm(Exception):
    pass


def _alarm(signum, frame):
    raise _Alarm("blocked: more than 20 s")


@pytest.mark.parametrize("member", NOT_REGULAR)
def test_a_run_file_that_is_not_a_regular_file_is_damaged_unopened(reference, tmp_path, member):
    import signal  # noqa: PLC0415

    spec, out, df = copy_store(reference, tmp_path)
    rid = spec.runs[2].run_id
    path = file_of(out, rid)
    good = path.read_bytes()
    path.unlink()
    outside = _plant_not_regular(path, member, good)
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)                   # a blocking open is interrupted: the test fails instead of hanging
    try:
        store = ResultStore(out)
        store.open(manifest(spec))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert rid not in store.statuses() and not os.path.lexists(path)
    assert any("1 damaged run file" in note for note in store.notes), store.notes
    if outside is not None:
        assert outside.read_bytes() == good


@pytest.mark.parametrize("member", ["fifo", "dev_zero", "link_to_passwd", "symlink_loop", "socket"])
def test_a_sweep_json_that_is_not_a_regular_file_is_rewritten_unopened(reference, tmp_path, member):
    spec, out, df = copy_store(reference, tmp_path)
    (out / "sweep.json").unlink()
    _plant_not_regular(out / "sweep.json", member, b"")
    store = ResultStore(out)
    store.open(manifest(spec))
    assert any("sweep.json was unreadable" in note for note in store.notes), store.notes
    assert os.path.isfile(out / "sweep.json") and not os.path.islink(out / "sweep.json")
    assert json.loads((out / "sweep.json").read_text())["base_hash"] == spec.base_hash
    assert len(store.statuses()) == 6


def test_cli_fifos_as_sweep_json_and_as_a_run_file_do_not_hang(reference, tmp_path):
    """``flatrack sweep`` on an --out whose sweep.json and one run file are FIFOs: it finishes (time limit)."""
    spec, out, df = copy_store(reference, tmp_path)
    rid = spec.runs[4].run_id
    path = file_of(out, rid)
    lost = runs_of(path)
    path.unlink()
    os.mkfifo(path)
    (out / "sweep.json").unlink()
    os.mkfifo(out / "sweep.json")
    proc = cli("sweep", spec.source, "--out", out, "--workers", "1", "--no-progress", timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    said = proc.stdout + proc.stderr
    assert "1 damaged run file" in said and "sweep.json was unreadable" in said, said
    assert os.path.isfile(out / "sweep.json") and len(pd.read_parquet(out / "results.parquet")) == 6
    assert set(lost) <= set(pd.read_parquet(out / "results.parquet")["run_id"])


def test_a_rerun_redoes_damaged_runs_and_reports_them(reference, tmp_path):
    spec, out, df = copy_store(reference, tmp_path)
    damaged = [file_of(out, spec.runs[i].run_id) for i in (0, 3, 5)]
    lost = {rid for path in damaged for rid in runs_of(path)}
    for path, kind in zip(damaged, ("truncated_to_half", "garbage_same_size", "truncated_to_0")):
        path.write_bytes(DAMAGE[kind](path.read_bytes()))
    said = []
    outcome = run_sweep(spec, out, workers=1, processes=False, progress=False, summary=False, say=said.append)
    assert (outcome.skipped, outcome.done, outcome.damaged) == (6 - len(lost), len(lost), 3)
    assert any("3 damaged run files" in line and "redone" in line for line in said), said
    rows = pd.read_parquet(out / "results.parquet")
    assert list(rows["run_id"]) == list(df["run_id"])
    np.testing.assert_allclose(rows["max_deviation_m"], df["max_deviation_m"], rtol=1e-12)
    for p in (out / "runs").glob("*.parquet"):
        assert pq.read_table(p).schema.metadata[BASE_HASH_KEY].decode() == spec.base_hash


# ----------------------------------------------------------------------------- class 5: damaged sweep.json

SWEEP_JSON = {
    "empty": lambda text: "",
    "whitespace": lambda text: "  \n",
    "truncated": lambda text: text[: len(text) // 2],
    "one_brace": lambda text: "{",
    "list": lambda text: "[]",
    "null": lambda text: "null",
    "number": lambda text: "3",
    "string": lambda text: '"sweep"',
    "no_base_hash": lambda text: '{"name": "x"}',
    "base_hash_not_text": lambda text: '{"base_hash": 7}',
    "not_utf8": lambda text: "\udcff",
}


def _damage_manifest(out: Path, kind: str) -> None:
    path = out / "sweep.json"
    new = SWEEP_JSON[kind](path.read_text())
    if kind == "not_utf8":
        path.write_bytes(b"\xff\xfe{\x00garbage")
    else:
        path.write_text(new)


@pytest.mark.parametrize("kind", sorted(SWEEP_JSON))
def test_a_damaged_sweep_json_is_rewritten_and_the_runs_kept(reference, tmp_path, kind):
    spec, out, df = copy_store(reference, tmp_path)
    _damage_manifest(out, kind)
    store = ResultStore(out)
    store.open(manifest(spec))
    assert len(store.statuses()) == 6
    assert any("sweep.json was" in note and "rewritten" in note for note in store.notes), store.notes
    assert json.loads((out / "sweep.json").read_text())["base_hash"] == spec.base_hash


@pytest.mark.parametrize("kind", sorted(SWEEP_JSON))
def test_a_damaged_sweep_json_does_not_let_another_base_mix_in(reference, tmp_path, kind):
    spec, out, df = copy_store(reference, tmp_path)
    _damage_manifest(out, kind)
    other = dict(manifest(spec), base_hash="0123456789abcdef")
    with pytest.raises(FlatrackError, match="different base scenario") as info:
        ResultStore(out).open(other)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kind", ["empty", "list", "no_base_hash"])
def test_old_run_files_without_a_hash_are_redone_when_sweep_json_cannot_vouch(tmp_path, kind):
    out = tmp_path / "out"
    store = ResultStore(out)
    store.open({"base_hash": "aaaa"})
    store.base_hash = None                      # as written before run files carried the hash
    store.write({"run_index": 0, "run_id": "abc", "point": 0, "seed": 0, "status": "ok", "error": ""})
    assert BASE_HASH_KEY not in (pq.read_table(out / "runs" / "abc.parquet").schema.metadata or {})
    vouched = ResultStore(out)
    vouched.open({"base_hash": "aaaa"})         # sweep.json names this base: trusted
    assert vouched.statuses() == {"abc": "ok"}
    _damage_manifest(out, kind)
    healed = ResultStore(out)
    healed.open({"base_hash": "bbbb"})          # nothing vouches for it: set aside, never mixed in
    assert healed.statuses() == {} and len(list((out / "damaged").iterdir())) == 1


def test_cli_emptied_sweep_json_and_a_changed_base_is_one_line(reference, tmp_path):
    spec, out, df = copy_store(reference, tmp_path)
    (out / "sweep.json").write_text("")
    base = tmp_path / "base.toml"
    base.write_text(BASE.replace("radius = 5.0", "radius = 6.0"))
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(SWEEP)
    proc = cli("sweep", sweep, "--out", out, "--workers", "1", "--no-progress", timeout=60)
    one_error_line(proc, "different base scenario", "another --out")
    assert stored_ids(out) == sorted(df["run_id"])


def test_a_run_file_of_another_base_is_refused_even_with_a_good_sweep_json(reference, tmp_path):
    spec, out, df = copy_store(reference, tmp_path)
    store = ResultStore(out)
    store.open(manifest(spec))
    store.base_hash = "0123456789abcdef"
    store.write({"run_index": 99, "run_id": "ffffffffffffffff", "point": 9, "seed": 0, "status": "ok", "error": ""})
    with pytest.raises(FlatrackError, match="ffffffffffffffff.parquet holds a run of a sweep over a different base"):
        ResultStore(out).open(manifest(spec))


# ----------------------------------------------------------------------------- class 5: two writers

@pytest.fixture
def live_pid():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    yield proc.pid
    proc.kill()
    proc.wait()


def _tmp_named(folder: Path, final: str, pid: int, host: str | None = None) -> Path:
    name = temp_path(folder / final).name.replace(f".tmp-{os.getpid()}-", f".tmp-{pid}-", 1)
    if host is not None:
        parts = name.split("-", 4)
        parts[3] = host
        name = "-".join(parts)
    path = folder / name
    path.write_bytes(b"PAR1 in flight")
    return path


def test_temporary_files_of_live_writers_survive_and_stale_ones_go(tmp_path, live_pid):
    out = tmp_path / "out"
    first = ResultStore(out)
    first.open({"base_hash": "aaaa"})
    runs = out / "runs"
    keep = {"live": _tmp_named(runs, "a.parquet", live_pid),
            "own": _tmp_named(runs, "b.parquet", os.getpid()),
            "other host": _tmp_named(runs, "c.parquet", 99999999, host="00000000"),
            "old name": runs / ".tmp-d-123.parquet",
            "results": _tmp_named(out, "results.parquet", live_pid)}
    keep["old name"].write_bytes(b"x")
    gone = {"dead": _tmp_named(runs, "e.parquet", 99999999),
            "dead results": _tmp_named(out, "results.parquet", 99999999),
            "old, live writer": _tmp_named(runs, "f.parquet", live_pid),
            "old, other host": _tmp_named(runs, "g.parquet", live_pid, host="00000000"),
            "old name, old": runs / ".tmp-h-123.parquet"}
    gone["old name, old"].write_bytes(b"x")
    past = time.time() - STALE_TEMP_S - 60
    for key in ("old, live writer", "old, other host", "old name, old"):
        os.utime(gone[key], (past, past))
    ResultStore(out).open({"base_hash": "aaaa"})          # the second writer
    for label, path in keep.items():
        assert path.exists(), label
    for label, path in gone.items():
        assert not path.exists(), label
    assert is_stale_temp(keep["live"]) is False


def test_a_second_writer_leaves_the_first_writers_file_in_flight(reference, tmp_path):
    spec, out, df = copy_store(reference, tmp_path)
    rid = spec.runs[4].run_id
    path = file_of(out, rid)
    lost = runs_of(path)
    path.unlink()
    # The first writer: a live process that has written a temporary run file and not yet moved it.
    code = ("import os, sys, time\n"
            "from pathlib import Path\n"
            "from flatrack.apps.sweep.store import temp_path\n"
            "final = Path(sys.argv[1])\n"
            "tmp = temp_path(final)\n"
            "tmp.write_bytes(Path(sys.argv[2]).read_bytes())\n"
            "print(tmp, flush=True)\n"
            "sys.stdin.readline()\n"
            "os.replace(tmp, final)\n")
    donor = reference[1] / "runs" / path.name
    first = subprocess.Popen([sys.executable, "-c", code, str(path), str(donor)],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_env())
    try:
        tmp = Path(first.stdout.readline().strip())
        assert tmp.exists()
        said = []
        second = run_sweep(spec, out, workers=1, processes=False, progress=False, summary=False, say=said.append)
        assert tmp.exists(), "the second writer removed the first writer's temporary file"
        assert second.done == len(lost)
        first.communicate("go\n", timeout=30)
    finally:
        first.kill()
    assert first.returncode == 0 and not tmp.exists()
    store = ResultStore(out)
    store.open(manifest(spec))
    assert len(store.statuses()) == 6 and not store.notes


def test_two_cli_writers_on_one_out(reference, tmp_path):
    spec, _, df = reference
    out = tmp_path / "shared"
    cmd = [sys.executable, "-m", "flatrack.apps.cli", "sweep", str(spec.source), "--out", str(out),
           "--workers", "1", "--no-progress", "--no-summary"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                              preexec_fn=_limit_memory(4.0)) for _ in range(2)]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert "Traceback" not in err
    rows = pd.read_parquet(out / "results.parquet")
    assert list(rows["run_id"]) == list(df["run_id"]) and rows["run_id"].is_unique
    assert not list((out / "runs").glob(".tmp-*")) and not list(out.glob(".tmp-*"))
    store = ResultStore(out)
    store.open(manifest(spec))
    assert len(store.statuses()) == 6 and not store.notes


# ----------------------------------------------------------------------------- class 8: summary figures

@pytest.mark.parametrize("name", ["$\\frac{a$", "$x^$", "costs $5"])
def test_mathtext_in_a_sweep_name_does_not_stop_the_summary(reference, tmp_path, name):
    import dataclasses

    from flatrack.apps.sweep.summary import write_summary

    spec, out, df = reference
    renamed = dataclasses.replace(spec, name=name, runs=list(spec.runs))
    md = write_summary(renamed, df, tmp_path)
    assert md.read_text().startswith(f"# Sweep: {name}")
    assert (tmp_path / "summary_controller_a.png").stat().st_size > 1000
