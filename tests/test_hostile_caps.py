"""Hostile counts, dropped statuses and backend differences: a generated corpus per class.

Classes (issue "hostile input on the new surfaces", 3, 4 and 8):

- **counts**: every count derived from input is capped before the work starts
  (:mod:`flatrack.core.limits`): MuJoCo physics steps per control period and per run (from
  ``[plant] timestep`` and from the MJCF's own ``<option timestep>``, the settle phase included),
  comparison runs (scenarios x controllers x gain points x seeds), a comparison's loop steps
  under ``rate_hz``, the controller options that size work (pure-pursuit samples, NMPC horizon and
  iterations, the LTV LQR's ``table_step`` and C gain table), batch threads, samples per run;
- **statuses**: every status a C call returns is read (an AST check of the package), and
  ``simulate_batch`` with ``threads`` outside ``1..MAX_THREADS`` raises;
- **backend parity**: Python and C refuse alike (threads, soft-iron matrices, latencies) and run
  alike where both accept (``lps.rate_hz = 1e-6``, whose C history ring used to be sized from the
  fix interval: 44 GiB); API entry points (``FlatnessController.reset``, the batch functions, the
  sensing specs) apply the number rule of the scenario files (:mod:`flatrack.core.numbers`, the
  ranges of :mod:`flatrack.core.parameters`).

Command-line members run in one child process per class under a memory limit (RLIMIT_AS, 2 GiB)
and a time limit per member (20 s, SIGALRM; the driver of ``tests/test_hostile_inputs.py``): one
line on stderr, exit status 2, no traceback. In-process members are timed (and their Python
allocations traced) by :func:`bounded`.
"""

from __future__ import annotations

import ast
import copy
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flatrack
from flatrack.control.flatness import FlatnessController
from flatrack.core import limits
from flatrack.core.numbers import MAX_MAGNITUDE
from flatrack.core.parameters import PARAMETERS
from flatrack.errors import FlatrackError
from flatrack.simulation import backend_c
from flatrack.simulation.sensing.config import SOFT_IRON_MAX_CONDITION, MagSpec, soft_iron_problem

from test_hostile_inputs import DRIVER, MEMORY_LIMIT, TIME_LIMIT_S, _env, _limits
from test_hostile_store import bounded

pytestmark = pytest.mark.skipif(not backend_c.available(), reason="C extension not built")

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "flatrack"
SCENARIOS = SRC / "scenarios"
ffi, lib = backend_c.ffi, backend_c.lib

BASE = {
    "name": "hostile caps",
    "trajectory": {"kind": "circle", "center": [1.0, 4.0], "radius": 5.0, "speed": 2.0, "phase": -math.pi / 2},
    "robot": {"initial": {"x": 4.2, "y": 0.8, "theta": 0.1, "u": 1.5}, "wheel_radius": 0.05, "track_width": 0.26},
    "controller": {"a": 1.2},
    "simulation": {"duration": 2.0, "mode": "sampled", "rate_hz": 100.0},
}
SENSING = {"sensors": {"seed": 3, "lps": {"rate_hz": 10.0, "noise_std": 0.02, "latency_s": 0.05}},
           "estimator": {"heading": "ekf", "position": "odometry"}}


def _scenario(**changes) -> flatrack.Scenario:
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return flatrack.scenario_from_dict(data)


def run_cli_members(members: list[list[str]], cwd: Path) -> list[dict]:
    """Each argv through ``flatrack.apps.cli.main`` in one child process (memory and time limits)."""
    proc = subprocess.run([sys.executable, "-c", DRIVER], input=json.dumps([members, TIME_LIMIT_S]),
                          capture_output=True, text=True, cwd=cwd, env=_env(), preexec_fn=_limits,
                          timeout=TIME_LIMIT_S * len(members) + 60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def assert_one_line_refusal(result: dict, *words: str) -> None:
    label = json.dumps(result)[:600]
    assert result["problem"] is None and result["rc"] == 2, label
    lines = [line for line in result["stderr"].splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("flatrack: error: "), label
    for word in words:
        assert word in lines[0], (word, label)


# ---------------------------------------------------------------------------- one place per cap


def test_c_caps_equal_the_python_caps():
    """Where C does the work, its FTK_MAX_* macros are the caps of core/limits.py (and the registry)."""
    from flatrack.simulation.sensing.config import SOFT_IRON_MAX_CONDITION as condition

    assert lib.FTK_MAX_THREADS == limits.MAX_THREADS
    assert lib.FTK_PEER_MAX_SAMPLES == limits.MAX_PURSUIT_SAMPLES
    assert lib.FTK_PEER_MAX_TABLE == limits.MAX_GAIN_TABLE
    assert lib.FTK_MAX_MAGNITUDE == MAX_MAGNITUDE
    assert lib.FTK_SOFT_IRON_MAX_CONDITION == condition
    delays = [p.hi for name, p in PARAMETERS.items() if name.endswith((".latency_s", ".actuator_delay_s"))]
    assert len(delays) == 5 and set(delays) == {lib.FTK_MAX_LATENCY_S}


def test_docs_list_the_caps():
    text = (ROOT / "docs" / "limits.md").read_text()
    caps = {name: getattr(limits, name) for name in (
        "MAX_THREADS", "MAX_PHYSICS_STEPS_PER_PERIOD", "MAX_PHYSICS_STEPS_PER_RUN", "MAX_PURSUIT_SAMPLES",
        "MAX_HORIZON", "MAX_GAIN_TABLE", "MAX_SOLVER_ITERATIONS")}
    assert SOFT_IRON_MAX_CONDITION == 1e6 and "`SOFT_IRON_MAX_CONDITION` = 1e6" in text
    for name, value in caps.items():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{name}` |")), None)
        assert row is not None, name
        assert f"{int(value):,}".replace(",", " ") in row or f"{value:g}" in row, (name, value, row)


# ---------------------------------------------------------------------------- statuses


def _status_functions() -> set[str]:
    """The C functions of the binding that return an ftk_status."""
    return {name for name in dir(lib) if name.startswith("ftk_") and ffi.typeof(getattr(lib, name)).kind == "function"
            and ffi.typeof(getattr(lib, name)).result.cname == "enum ftk_status"}


def _c_call_name(node: ast.AST) -> str | None:
    """``ftk_x`` of a call ``lib.ftk_x(...)`` or ``self.lib.ftk_x(...)``."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr.startswith("ftk_"):
        owner = node.func.value
        if (isinstance(owner, ast.Name) and owner.id == "lib") or (isinstance(owner, ast.Attribute) and owner.attr == "lib"):
            return node.func.attr
    return None


def _is_check(node: ast.AST) -> bool:
    func = node.func if isinstance(node, ast.Call) else None
    name = getattr(func, "attr", None) or getattr(func, "id", None)
    return name == "check_status"


def _status_reads(tree: ast.AST):
    """Every status-returning C call of a module and whether its result is read.

    Read means: passed to ``check_status`` directly, compared (``!= lib.FTK_OK``, ``< 0``), or
    assigned to a name that a later ``check_status`` call or comparison in the same function uses.
    """
    statuses = _status_functions()
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    for node in ast.walk(tree):
        name = _c_call_name(node)
        if name not in statuses:
            continue
        parent = parents[node]
        read = (_is_check(parent) and parent.args and parent.args[0] is node) or isinstance(parent, ast.Compare)
        if not read and isinstance(parent, ast.Assign) and len(parent.targets) == 1 and \
                isinstance(parent.targets[0], ast.Name):
            var = parent.targets[0].id
            scope = parent
            while scope in parents and not isinstance(scope, (ast.FunctionDef, ast.Module)):
                scope = parents[scope]
            read = any((_is_check(n) and n.args and isinstance(n.args[0], ast.Name) and n.args[0].id == var) or
                       (isinstance(n, ast.Compare) and any(isinstance(x, ast.Name) and x.id == var
                                                           for x in [n.left, *n.comparators]))
                       for n in ast.walk(scope) if getattr(n, "lineno", 0) > parent.lineno)
        yield name, node.lineno, read


def test_every_c_status_is_read():
    calls = []
    for path in sorted(SRC.rglob("*.py")):
        if path.name == "_cffi_build.py":
            continue
        tree = ast.parse(path.read_text(), str(path))
        calls += [(path.relative_to(SRC), name, line, read) for name, line, read in _status_reads(tree)]
    dropped = [c for c in calls if not c[3]]
    assert not dropped, f"C statuses dropped: {dropped}"
    # the check sees the calls it must: every binding module and the batch
    assert {str(c[0]) for c in calls} >= {"simulation/backend_c.py", "simulation/peers_c.py", "simulation/continuous.py",
                                          "simulation/sensing/backend_c.py"}
    assert "ftk_simulate_batch" in {c[1] for c in calls}


def test_the_status_check_itself_finds_a_dropped_status():
    tree = ast.parse("def f():\n    status = lib.ftk_simulate_batch(a)\n    lib.ftk_config_check(c)\n    return 1\n")
    assert [read for _, _, read in _status_reads(tree)] == [False, False]
    tree = ast.parse("def f():\n    status = lib.ftk_simulate_batch(a)\n    check_status(status, 'x')\n")
    assert [read for _, _, read in _status_reads(tree)] == [True]


THREADS_REFUSED = [0, -1, 65, 1000, 2.5, float("nan"), float("inf"), True, "2", None]


@pytest.mark.parametrize("threads", THREADS_REFUSED[:-1])
def test_batch_threads_outside_the_range_are_refused(threads):
    scenario = _scenario()
    text = bounded(lambda: backend_c.simulate_batch(scenario, np.zeros((2, 4)), threads=threads))
    assert "threads" in text and str(limits.MAX_THREADS) in text
    sensing = _scenario(**SENSING)
    for backend in ("python", "c"):
        text = bounded(lambda: flatrack.simulation.sensing.simulate_batch(sensing, [1], threads=threads,
                                                                          backend=backend))
        assert "threads" in text


def test_threads_are_refused_alike_by_python_and_c():
    """The Python check and the C core accept the same thread counts (C called directly, no Python check)."""
    scenario = _scenario()
    ref = backend_c.prepare_reference(scenario, "auto", 2.0)
    sim = ffi.new("ftk_sim_settings *", {"duration": 0.1, "rate_hz": 100.0, "substeps": 1})
    configs = ffi.new("ftk_config[]", 1)
    backend_c._fill_config(configs[0], scenario.controller)
    initial = ffi.new("ftk_initial[]", 1)
    summaries = ffi.new("ftk_run_summary[]", 1)
    for threads in range(-3, limits.MAX_THREADS + 4):
        c_ok = lib.ftk_simulate_batch(ref.traj, sim, 1, configs, initial, summaries, threads) == lib.FTK_OK
        try:
            limits.check_threads(threads)
            python_ok = True
        except FlatrackError:
            python_ok = False
        assert c_ok == python_ok, threads


def test_batch_at_the_thread_bounds_runs():
    scenario = _scenario()
    one = backend_c.simulate_batch(scenario, np.tile([4.2, 0.8, 0.1, 1.5], (3, 1)), threads=1)
    top = backend_c.simulate_batch(scenario, np.tile([4.2, 0.8, 0.1, 1.5], (3, 1)), threads=limits.MAX_THREADS)
    assert np.all(one.status == 0) and np.array_equal(one.final_state, top.final_state)


# ---------------------------------------------------------------------------- API numbers = file numbers

RESET_REFUSED = [({"u0": 1e308}, "u0"), ({"u0": -1e308}, "u0"), ({"u0": 2e9}, "u0"), ({"u0": math.nan}, "u0"),
                 ({"u0": math.inf}, "u0"), ({"integral": (1e308, 0.0)}, "integral"),
                 ({"integral": (0.0, -math.inf)}, "integral"), ({"u0": np.array([1.0, 1e300]), "robots": 2}, "u0"),
                 ({"u0": 0.0, "integral": (np.array([0.0, np.nan]), 0.0), "robots": 2}, "integral")]


@pytest.mark.parametrize("kwargs, key", RESET_REFUSED)
def test_reset_applies_the_scenario_number_rule(kwargs, key):
    scenario = _scenario()
    ctl = FlatnessController(scenario.controller, scenario.trajectory)
    text = bounded(lambda: ctl.reset(**kwargs))
    assert key in text and "FlatnessController.reset" in text
    # the same number in a scenario file is refused by the same rule (robot.initial.u)
    if key == "u0" and np.ndim(kwargs["u0"]) == 0 and math.isfinite(kwargs["u0"]):
        with pytest.raises(FlatrackError, match="robot.initial.u"):
            _scenario(robot={"initial": {"x": 4.2, "y": 0.8, "theta": 0.1, "u": kwargs["u0"]}})


def test_reset_at_the_bound_and_the_step_after_are_finite():
    scenario = _scenario()
    ctl = FlatnessController(scenario.controller, scenario.trajectory)
    ctl.reset(u0=MAX_MAGNITUDE)
    cmd = ctl.step(0.0, flatrack.Measurement(x=4.2, y=0.8, theta=0.1))
    assert all(math.isfinite(getattr(cmd, k)) for k in ("v", "omega", "wheel_left", "wheel_right"))


BATCH_ROWS = [([1e308, 0, 0, 0], None, lib.FTK_ERR_RANGE), ([0, 0, 0, -2e9], None, lib.FTK_ERR_RANGE),
              ([0, 0, 1e10, 0], None, lib.FTK_ERR_RANGE), ([np.nan, 0, 0, 0], None, lib.FTK_ERR_NONFINITE),
              ([0, np.inf, 0, 0], None, lib.FTK_ERR_NONFINITE), ([0, 0, 0, 1], [1e308, 2.4, 0], lib.FTK_ERR_RANGE),
              ([0, 0, 0, 1], [1.44, 2.4, -1e300], lib.FTK_ERR_RANGE)]


@pytest.mark.parametrize("row, gain, status", BATCH_ROWS)
def test_batch_rows_follow_the_scenario_number_rule(row, gain, status):
    """A robot whose numbers a scenario file would refuse gets its own error status; the others run."""
    scenario = _scenario()
    good = [4.2, 0.8, 0.1, 1.5]
    initial = np.array([good, row, good], float)
    gains = None if gain is None else np.array([[1.44, 2.4, 0.0], gain, [1.44, 2.4, 0.0]], float)
    res = backend_c.simulate_batch(scenario, initial, gains, threads=2)
    assert list(res.status) == [0, status, 0]
    assert np.array_equal(res.final_state[0], res.final_state[2]) and np.all(res.final_state[1] == 0)
    alone = backend_c.simulate_batch(scenario, initial[:1], None if gains is None else gains[:1], threads=1)
    np.testing.assert_array_equal(alone.final_state[0], res.final_state[0])   # same process, same arithmetic


@pytest.mark.parametrize("duration", [1e300, -1.0, 0.0, math.nan, 1e7, 3e4])
def test_batch_duration_follows_the_scenario_rule(duration):
    text = bounded(lambda: backend_c.simulate_batch(_scenario(), np.zeros((1, 4)), duration=duration))
    assert "duration" in text


SOFT_IRON = [  # matrix, accepted
    ([[1.0, 0.0], [0.0, 1.0]], True), ([[1.05, 0.02], [-0.01, 0.97]], True), ([[1e3, 0.0], [0.0, 1e-2]], True),
    ([[1e-4, 0.0], [0.0, 1e-4]], True), ([[0.0, 2.0], [-3.0, 0.0]], True),
    ([[1e308, 0.0], [0.0, 1.0]], False), ([[1e308, 1e308], [1e308, 1e308]], False), ([[1.0, 1.0], [1.0, 1.0]], False),
    ([[1.0, 0.0], [0.0, 1e-7]], False), ([[0.0, 0.0], [0.0, 0.0]], False), ([[1e-300, 0.0], [0.0, 1e-300]], False),
    ([[2e9, 0.0], [0.0, 2e9]], False), ([[1.0, 1e-9], [1e9, 1.0]], False),
]


def _c_sensing_status(soft) -> int:
    """``ftk_sensing_check`` of a valid configuration with this soft-iron matrix (no Python check on the way)."""
    from flatrack.simulation.sensing import backend_c as c_loop

    scenario = _scenario(**SENSING)
    sc = scenario.sensing
    values = c_loop.config_values(scenario, sc, sc.disturbances, 200.0, 10.0)
    for i, value in enumerate(c for row in soft for c in row):
        values[f"sensors.mag_soft_iron[{i}]"] = value
    scfg = ffi.new("ftk_sensing_config *")
    c_loop._fill_config(scfg, values)
    return lib.ftk_sensing_check(scfg, ffi.NULL)


@pytest.mark.parametrize("soft, accepted", SOFT_IRON)
def test_soft_iron_is_refused_alike_in_files_python_and_c(soft, accepted):
    data = copy.deepcopy(BASE)
    data.update(copy.deepcopy(SENSING))
    data["sensors"]["mag"] = {"soft_iron": soft}
    c_status = _c_sensing_status(soft)
    if accepted:
        assert flatrack.scenario_from_dict(data).sensing.sensors.mag.soft_iron == tuple(map(tuple, soft))
        assert MagSpec(soft_iron=tuple(map(tuple, soft))) is not None
        assert c_status == lib.FTK_OK
    else:
        with pytest.raises(FlatrackError, match="sensors.mag.soft_iron"):
            flatrack.scenario_from_dict(data)
        with pytest.raises(FlatrackError, match="sensors.mag.soft_iron"):
            MagSpec(soft_iron=tuple(map(tuple, soft)))
        assert c_status == lib.FTK_ERR_RANGE


def test_soft_iron_condition_against_the_singular_values():
    """The test without square roots equals cond = s_max / s_min <= the cap (numpy's SVD as oracle)."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        m = rng.standard_normal((2, 2)) * 10.0 ** rng.uniform(-3, 3, (2, 2))
        cond = np.linalg.cond(m)
        if abs(cond / SOFT_IRON_MAX_CONDITION - 1) < 1e-6:    # too close to call in floating point
            continue
        assert (soft_iron_problem(m.tolist()) is None) == (cond <= SOFT_IRON_MAX_CONDITION), (m, cond)


SPEC_REFUSED = [("LpsSpec", {"rate_hz": -1.0}, "sensors.lps.rate_hz"), ("LpsSpec", {"rate_hz": 1e6}, "rate_hz"),
                ("LpsSpec", {"latency_s": 11.0}, "latency_s"), ("LpsSpec", {"bias": (1e308, 0.0)}, "bias"),
                ("GyroSpec", {"noise_std": math.nan}, "noise_std"), ("EncoderSpec", {"ticks_per_rev": 0}, "ticks"),
                ("Faults", {"dropout_prob": 2.0}, "dropout_prob"), ("LoopSpec", {"substeps": 10 ** 6}, "substeps"),
                ("DisturbanceSpec", {"accel": (0.0, 1e300)}, "accel"),
                ("DisturbanceSpec", {"actuator_delay_s": 1e300}, "actuator_delay_s"),
                ("EstimatorSpec", {"position_gain": 0.0}, "position_gain")]


@pytest.mark.parametrize("spec, kwargs, key", SPEC_REFUSED)
def test_sensing_specs_built_in_python_follow_the_registry(spec, kwargs, key):
    from flatrack.simulation.sensing import config

    text = bounded(lambda: getattr(config, spec)(**kwargs))
    assert key in text


# ---------------------------------------------------------------------------- the C sensor ring

LPS_RATES = [1e-6, 1e-3, 0.05]


@pytest.mark.parametrize("rate", LPS_RATES)
def test_slow_fixes_run_alike_in_python_and_c(rate):
    """A fix interval longer than the run: both loops run it (one fix at t = 0) and agree to 1e-9.

    The C history ring is bounded by the run's steps (it was sized from the fix interval: 44 GiB
    at 1e-6 Hz); the run happens in a child with a 2 GiB address-space limit.
    """
    code = f"""
import copy, json, math, numpy as np, flatrack
from flatrack.simulation.sensing import simulate_batch
data = {json.dumps({**BASE, **SENSING})}
data["simulation"] = {{"duration": 2.0}}
data["sensors"]["lps"]["rate_hz"] = {rate!r}
data["sensors"]["lps"]["latency_s"] = 10.0
scenario = flatrack.scenario_from_dict(data)
py = simulate_batch(scenario, [1, 2], backend="python")
c = simulate_batch(scenario, [1, 2], backend="c")
diff = max(float(np.max(np.abs(py.truth[k] - c.truth[k]))) for k in py.truth)
print(json.dumps([c.info["backend"], diff]))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(),
                          preexec_fn=_limits, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    backend, diff = json.loads(proc.stdout.strip().splitlines()[-1])
    assert backend == "c" and diff < 1e-9   # the tolerance of tests/test_sensing_c.py (rounding of arctan2 etc.)


@pytest.mark.parametrize("latency", [10.0 + 1e-9, 1e300])
def test_latency_beyond_the_range_is_refused_in_c_as_in_python(latency):
    with pytest.raises(FlatrackError, match="latency_s"):
        MagSpec(latency_s=latency)
    from flatrack.simulation.sensing import backend_c as c_loop

    scenario = _scenario(**SENSING)
    sc = scenario.sensing
    values = c_loop.config_values(scenario, sc, sc.disturbances, 200.0, 10.0)
    scfg = ffi.new("ftk_sensing_config *")
    for key in [k for k in values if k.endswith("latency_s")] + ["actuator_delay_s"]:
        changed = dict(values, **{key: latency})
        c_loop._fill_config(scfg, changed)
        assert lib.ftk_sensing_check(scfg, ffi.NULL) == lib.FTK_ERR_RANGE, key


# ---------------------------------------------------------------------------- controller options

OPTIONS = [("pure_pursuit", {"samples": limits.MAX_PURSUIT_SAMPLES + 1}, "samples"),
           ("pure_pursuit", {"samples": 10 ** 9}, "samples"), ("pure_pursuit", {"samples": 1e300}, "samples"),
           ("nmpc", {"horizon": limits.MAX_HORIZON + 1}, "horizon"), ("nmpc", {"horizon": 10 ** 9}, "horizon"),
           ("nmpc", {"max_iter": 10 ** 9}, "max_iter"), ("ltv_lqr", {"table_step": 1e300}, "table_step"),
           ("ltv_lqr", {"table_step": 1e-300}, "table_step"), ("ltv_lqr", {"table_step": 1e-9}, "table_step"),
           ("ltv_lqr", {"table_step": 20.0}, "table_step")]


@pytest.mark.parametrize("name, options, key", OPTIONS)
def test_controller_options_that_size_work_are_capped(name, options, key):
    """Refused when the controller is built at planning, naming the file's key (a comparison file)."""
    from flatrack.apps.compare import compare_from_dict

    case = str(SCENARIOS / "paper" / "case1_sinusoid_A.toml")
    data = {"scenarios": [case], "controllers": [{"name": name, **options}]}
    text = bounded(lambda: compare_from_dict(data, "c.toml", ROOT), seconds=5.0)
    assert text.startswith(f"c.toml: controllers[0].{key}: ")


def test_pure_pursuit_at_the_cap_runs_alike_in_python_and_c():
    from flatrack.control.registry import build
    from flatrack.simulation.peers_c import simulate_peer_c
    from flatrack.simulation.sampled import simulate_sampled

    scenario = _scenario()
    options = {"samples": limits.MAX_PURSUIT_SAMPLES}
    c = simulate_peer_c(scenario, build("pure_pursuit", scenario.controller, scenario.trajectory, dt=0.01,
                                        options=options))
    py = simulate_sampled(scenario, controller=build("pure_pursuit", scenario.controller, scenario.trajectory,
                                                     dt=0.01, options=options))
    # tests/test_peers_c.py's bound for a closed loop of the peers: libm's last bits, fed back (1e-11)
    assert max(float(np.max(np.abs(getattr(c, k) - getattr(py, k)))) for k in ("x", "y", "theta", "u")) < 1e-11


@pytest.mark.parametrize("speed", [1e3, 1e6, 1e12])
def test_lqr_gain_table_is_capped_before_it_is_computed(speed):
    from flatrack.control.registry import build
    from flatrack.simulation.peers_c import lqr_table

    scenario = _scenario()
    ctl = build("ltv_lqr", scenario.controller, scenario.trajectory, dt=0.01)
    text = bounded(lambda: lqr_table(ctl, speed), seconds=1.0)
    assert "table_step" in text and limits.count_text(limits.MAX_GAIN_TABLE) in text


def test_c_refuses_a_gain_table_over_the_cap():
    from flatrack.control.registry import build
    from flatrack.simulation.peers_c import CPeer

    scenario = _scenario()
    peer = CPeer(build("ltv_lqr", scenario.controller, scenario.trajectory, dt=0.01))
    assert lib.ftk_peer_config_check(peer.peer) == lib.FTK_OK
    big = ffi.new("ftk_real[]", 6 * (limits.MAX_GAIN_TABLE + 1))
    peer.peer.lqr_gains, peer.peer.lqr_count = big, limits.MAX_GAIN_TABLE + 1
    assert lib.ftk_peer_config_check(peer.peer) == lib.FTK_ERR_RANGE
    peer.peer.lqr_count = limits.MAX_GAIN_TABLE
    assert lib.ftk_peer_config_check(peer.peer) == lib.FTK_OK


# ---------------------------------------------------------------------------- MuJoCo physics steps

def _mujoco_members(directory: Path) -> list[tuple[str, list[str], tuple]]:
    """(id, argv, words of the error) of the physics-step members; the files are written to ``directory``."""
    pytest.importorskip("mujoco")
    from test_mujoco_scenarios import BASE as template, SHIPPED

    xml = (ROOT / "examples" / "scenarios" / "my_robot.xml").read_text()
    own = (ROOT / "examples" / "scenarios" / "mujoco_own_robot.toml").read_text()
    members = []
    loops = "[loops]\ninner_rate_hz = 100.0"        # a sensor loop: the period is known later, settling first
    for i, (timestep, duration, extra, words) in enumerate([
            (1e-9, 20.0, "", ("per control period", "1e7")),     # one period of 1e7 steps at 100 Hz
            (1e-8, 20.0, "", ("per control period", "1e6")),
            (1e-6, 20.0, "", ("for the run", "20300000")),       # 2e7 steps of control + settling
            (1e-5, 300.0, "", ("for the run", "30030000")),
            (1e-8, 20.0, loops, ("to settle", "3e7")),
            (1e-9, 20.0, loops, ("to settle", "3e8"))]):
        text = template.format(robot='preset = "turtlebot3_burger"', duration=duration, simulation="", extra=extra,
                               plant=f"{SHIPPED}\ntimestep = {timestep!r}")
        (directory / f"p{i}.toml").write_text(text)
        members.append((f"plant-timestep-{timestep:g}", ["run", f"p{i}.toml", "--out", f"out_p{i}"],
                        ("plant.timestep", *words)))
    for i, timestep in enumerate(["1e-9", "1e-8"]):             # the MJCF's own <option timestep>
        (directory / f"robot{i}.xml").write_text(re.sub(r'timestep="[^"]*"', f'timestep="{timestep}"', xml))
        (directory / f"own{i}.toml").write_text(own.replace('model = "my_robot.xml"', f'model = "robot{i}.xml"'))
        members.append((f"mjcf-option-{timestep}", ["run", f"own{i}.toml", "--out", f"out_own{i}"],
                        ("plant.timestep", "<option timestep>", f"robot{i}.xml", "physics steps")))
    return members


def check_members(members, directory: Path) -> None:
    """Every member refused with one line holding its words, within 10 s, writing no output directory."""
    results = run_cli_members([argv for _, argv, _ in members], directory)
    for (cid, argv, words), result in zip(members, results):
        assert_one_line_refusal(result, *words)
        assert result["seconds"] < 10, (cid, result["seconds"])
        assert not (directory / argv[-1]).exists(), cid      # refused before any work


def test_mujoco_physics_steps_are_capped_through_the_command_line(tmp_path):
    check_members(_mujoco_members(tmp_path), tmp_path)


def test_mujoco_plant_reset_checks_the_steps_of_the_run():
    """The API path (a plant reset by any loop) is checked too, before the first physics step."""
    pytest.importorskip("mujoco")
    from flatrack.simulation.mujoco_plant import MujocoPlantSpec

    plant = MujocoPlantSpec.shipped("turtlebot3_burger").make()
    plant.reset(0.0, 0.0, 0.0, 0.0, 0.0, dt=0.01, steps=100)
    for dt, steps, words in [(200.0, 1, "per control period"), (0.01, 10 ** 7, "for the run"),
                             (0.01, 10 ** 15, "for the run")]:
        text = bounded(lambda: plant.reset(0.0, 0.0, 0.0, 0.0, 0.0, dt=dt, steps=steps), seconds=1.0)
        assert "plant.timestep" in text and words in text


# ---------------------------------------------------------------------------- comparison runs and loop steps


def _compare_members(directory: Path) -> list[tuple[str, list[str], tuple]]:
    case = SCENARIOS / "paper" / "case1_sinusoid_A.toml"
    long_case = directory / "long.toml"
    long_case.write_text(case.read_text().replace("duration = 20.0", "duration = 100.0"))
    files = {
        "controllers-x-seeds": (f'scenarios = ["{case}"]\nseeds = 10000\ncontrollers = [' +
                                ", ".join(f'{{name = "kanayama", label = "k{i}"}}' for i in range(101)) + "]\n",
                                ("seeds", "1.01e6 runs", "1e6")),
        "suite-seeds": ('scenarios = ["paper", "stress"]\nseeds = 10000\ncontrollers = ["flatness", "kanayama", '
                        '"ramsete", "pure_pursuit", "ltv_lqr", "feedforward", "nmpc", "mppi"]\n', ("seeds", "runs")),
        "pareto-points": (f'scenarios = ["{case}"]\nseeds = 1000\ncontrollers = ["flatness", "kanayama"]\n'
                          "[pareto]\npoints = 1000\n", ("pareto.points", "runs")),
        "rate-1e5-long": (f'scenarios = ["{long_case}"]\nrate_hz = 1e5\ncontrollers = ["flatness"]\n',
                          ("rate_hz", "2e6")),
        "rate-5e4-long": (f'scenarios = ["{case}", "{long_case}"]\nrate_hz = 5e4\ncontrollers = ["flatness"]\n',
                          ("rate_hz", "case 1")),
        "rate-over-range": (f'scenarios = ["{case}"]\nrate_hz = 1e6\ncontrollers = ["flatness"]\n', ("rate_hz",)),
    }
    members = []
    for cid, (text, words) in files.items():
        (directory / f"{cid}.toml").write_text(text)
        members.append((cid, ["compare", f"{cid}.toml", "--out", f"out_{cid}"], words))
    return members


def test_compare_counts_are_capped_before_planning(tmp_path):
    check_members(_compare_members(tmp_path), tmp_path)


@pytest.mark.parametrize("kwargs, key", [({"seeds": 10 ** 12}, "seeds"), ({"seeds": 10 ** 6 + 1}, "seeds"),
                                         ({"seeds": 600_000, "controllers": ["flatness", "kanayama"]}, "seeds"),
                                         ({"rate_hz": 1e300}, "rate_hz"), ({"rate_hz": -5.0}, "rate_hz")])
def test_python_compare_counts_are_capped_before_planning(kwargs, key, tmp_path):
    scenario = _scenario()
    options = {"controllers": ["flatness"], **kwargs}
    text = bounded(lambda: flatrack.compare(scenario, out=tmp_path / "out", processes=False, **options),
                   seconds=5.0, megabytes=50.0)
    assert key in text
    assert not (tmp_path / "out").exists()


def test_compare_loop_steps_on_a_sensing_scenario(tmp_path):
    """The sample cap holds for the sensor loop's inner rate too (the comparison's loop period)."""
    from flatrack.apps.compare import compare_from_dict

    data = {**BASE, **copy.deepcopy(SENSING), "simulation": {"duration": 20_000.0},
            "loops": {"inner_rate_hz": 200.0}}
    (tmp_path / "s.toml").write_text(_toml(data))
    text = bounded(lambda: compare_from_dict({"scenarios": ["s.toml"], "controllers": ["flatness"]}, "c.toml",
                                             tmp_path), seconds=10.0)
    assert "rate_hz" in text and "4e6 loop steps" in text


def _toml(data: dict, prefix: str = "") -> str:
    """A small TOML writer for the nested dicts above (numbers, text, lists, tables)."""
    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)
    plain = "".join(f"{k} = {value(v)}\n" for k, v in data.items() if not isinstance(v, dict))
    tables = "".join(f"\n[{prefix}{k}]\n" + _toml(v, f"{prefix}{k}.") for k, v in data.items() if isinstance(v, dict))
    return plain + tables


def test_corpus_has_several_members_per_class(tmp_path):
    counts = {"counts": len(_compare_members(tmp_path)) + len(OPTIONS) + 3,
              "statuses": len(THREADS_REFUSED) + len(BATCH_ROWS),
              "parity": len(SOFT_IRON) + len(SPEC_REFUSED) + len(RESET_REFUSED) + len(LPS_RATES)}
    assert all(n >= 5 for n in counts.values()), counts
    assert MEMORY_LIMIT <= 2 * 2 ** 30
