"""The parameter declarations (flatrack.core.parameters) against everything derived from them.

The dataclass defaults, the scenario parsers (defaults and ranges), the documentation
tables and the C core's defaults must all agree with the one declaration of each
parameter; each test here fails when one of them drifts.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import math
import sys
from pathlib import Path

import pytest

from flatrack.control.mpc import MPCConfig
from flatrack.control.observer import OBSERVER_ORDERS, ObserverConfig
from flatrack.core import metrics, parameters
from flatrack.core.law import AT_END, DIRECTIONS, ControllerConfig, Limits
from flatrack.core.parameters import PARAMETERS, REQUIRED, Param, param, table
from flatrack.errors import ScenarioError
from flatrack.io.scenario import scenario_from_dict
from flatrack.ros2.config import node_config_from_dict
from flatrack.simulation import scenario as sim_scenario
from flatrack.simulation.backend_c import available
from flatrack.simulation.sensing import config as sensing_config
from flatrack.simulation.sensing.calibration import CalibrationSpec

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import gen_parameter_docs  # noqa: E402  (the generator is what the docs must match)

BASE = {
    "name": "parameters",
    "trajectory": {"kind": "circle", "radius": 2.0, "speed": 1.0},
    "robot": {"wheel_radius": 0.05, "track_width": 0.26},
    "controller": {"a": 1.2},
    "simulation": {"duration": 1.0},
}

#: Parameters whose parser words its own range error (tested on their own below).
OWN_MESSAGES = ("controller.observer.order",)

#: The dataclass each TOML table fills, and the fields of it that are not keys of that table.
HOLDERS = {
    "sensors.*": (sensing_config.Faults, ()),
    "sensors.lps": (sensing_config.LpsSpec, ("faults",)),
    "sensors.gyro": (sensing_config.GyroSpec, ("faults",)),
    "sensors.accel": (sensing_config.AccelSpec, ("faults",)),
    "sensors.mag": (sensing_config.MagSpec, ("faults",)),
    "sensors.encoders": (sensing_config.EncoderSpec, ("faults",)),
    "estimator": (sensing_config.EstimatorSpec, ("velocity",)),
    "loops": (sensing_config.LoopSpec, ()),
    "disturbances": (sensing_config.DisturbanceSpec, ()),
    "simulation": (sim_scenario.SimulationSettings, ()),
    "metrics": (sim_scenario.MetricSettings, ()),
    "robot.initial": (sim_scenario.InitialState, ()),
    "controller.observer": (ObserverConfig, ()),
    "controller.mpc": (MPCConfig, ()),
    "calibration": (CalibrationSpec, ()),
}


def _with(table_name: str, key: str, value) -> dict:
    """BASE with ``key = value`` in the TOML table ``table_name`` (``sensors.*``: the gyro's)."""
    data = copy.deepcopy(BASE)
    node = data
    for part in table_name.replace("*", "gyro").split("."):
        node = node.setdefault(part, {})
    node[key] = value
    if table_name == "plant":
        node.update({"kind": "mujoco", "robot": "turtlebot3_burger"})
    return data


#: The tables of the ROS 2 node's file (NODE.toml), read by flatrack.ros2.config.
NODE_TABLES = ("node", "node.topics", "node.frames", "node.joints", "reference")
NODE_BASE = {"reference": {"source": "path"}, "robot": {"preset": "turtlebot3_burger", "a_max": 0.5},
             "controller": {"a": 1.0}}


def _parse(table_name: str, key: str, value):
    """The scenario (or, for a node table, the node file) with ``key = value`` in ``table_name``."""
    if table_name not in NODE_TABLES:
        return scenario_from_dict(_with(table_name, key, value))
    data = copy.deepcopy(NODE_BASE)
    node = data
    for part in table_name.split("."):
        node = node.setdefault(part, {})
    node[key] = value
    return node_config_from_dict(data)


def _field_defaults(cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


# ---------------------------------------------------------------- the declarations themselves

def test_every_declaration_is_complete_and_its_default_in_range():
    for name, p in PARAMETERS.items():
        assert p.doc and "\n" not in p.doc, name
        assert p.unit, name
        if p.kind == "choice":
            assert p.default in p.choices, name
        if isinstance(p.default, (int, float)) and not isinstance(p.default, bool):
            assert p.contains(p.default), name


def test_a_bad_declaration_is_refused():
    with pytest.raises(ValueError, match="outside"):
        Param("t", "k", 2.0, "-", "doc", lo=0, hi=1.0)
    with pytest.raises(ValueError, match="default_text"):
        Param("t", "k", None, "-", "doc")
    with pytest.raises(ValueError, match="not one of"):
        Param("t", "k", "c", "-", "doc", kind="choice", choices=("a", "b"))
    with pytest.raises(KeyError, match="no parameter"):
        param("estimator.no_such_key")


def test_open_bounds_other_than_zero_are_enforced():
    from flatrack.io.tables import Section

    p = Param("t", "k", 0.5, "-", "doc", lo=0.1, lo_open=True, hi=1.0, hi_open=True)
    assert p.range_text() == "(0.1, 1)"
    assert p.read(Section("<f>", "t", {"k": 0.2})) == 0.2
    assert p.read(Section("<f>", "t", {})) == 0.5
    with pytest.raises(ScenarioError, match=r"t\.k: must be < 1, got 1$"):
        p.read(Section("<f>", "t", {"k": 1.0}))
    with pytest.raises(ScenarioError, match=r"t\.k: must be > 0\.1, got 0\.1$"):
        p.read(Section("<f>", "t", {"k": 0.1}))


def test_range_text_is_interval_notation():
    assert param("estimator.position_gain").range_text() == "(0, 1]"
    assert param("estimator.speed_gain").range_text() == "[0, 1]"
    assert param("estimator.gate_m").range_text() == "(0, inf]"
    assert param("metrics.settling_band").range_text() == "(0, inf)"
    assert param("disturbances.lateral_slip_s").range_text() == "[-10, 10]"


# ---------------------------------------------------------------- dataclasses take their defaults from here

@pytest.mark.parametrize("table_name", sorted(HOLDERS))
def test_dataclass_fields_are_the_declared_keys_with_their_defaults(table_name):
    cls, extra = HOLDERS[table_name]
    names = {f.name for f in dataclasses.fields(cls)} - set(extra)
    defaults = _field_defaults(cls)
    declared = table(table_name)
    assert names == set(declared), f"{cls.__name__} and the [{table_name}] declarations differ"
    for key, p in declared.items():
        if p.default is REQUIRED:
            assert key not in defaults, f"{cls.__name__}.{key} has a default the declaration does not"
        else:
            assert defaults[key] == p.default, f"{cls.__name__}.{key}"


def test_defaults_outside_the_sensing_tables():
    assert sensing_config.SensorSuite().seed == param("sensors.seed").default
    assert sensing_config.EstimatorSpec().velocity == param("controller.velocity").default
    assert sensing_config.HEADING_FILTERS == param("estimator.heading").choices
    assert sensing_config.BETWEEN_MODES == param("loops.between").choices
    assert sim_scenario.MODES == param("simulation.mode").choices
    assert sim_scenario.MAX_SUBSTEPS == param("simulation.substeps").hi == param("loops.substeps").hi
    fields = _field_defaults(ControllerConfig)
    assert fields["eps"] == param("controller.eps").default
    assert fields["direction"] == param("controller.direction").default
    assert DIRECTIONS == param("controller.direction").choices
    assert fields["wheel_speed_feedback"] == param("plant.wheel_speed_feedback").default
    limits = Limits()
    for key in ("v_max", "omega_max", "a_max", "wheel_speed_max"):
        assert getattr(limits, key) == param(f"robot.{key}").default, key
    assert limits.integral_max == param("controller.integral_max").default
    order = param("controller.observer.order")
    assert OBSERVER_ORDERS == tuple(range(int(order.lo), int(order.hi) + 1))
    signature = metrics.tracking_metrics.__defaults__
    assert param("metrics.settling_band").default in signature


def test_a_scenario_without_the_keys_gets_the_declared_defaults():
    data = copy.deepcopy(BASE)
    data.update({"sensors": {}, "estimator": {}, "loops": {}, "disturbances": {}, "metrics": {},
                 "calibration": {}})
    data["simulation"] = {}
    data["controller"]["mpc"] = {}
    s = scenario_from_dict(data)
    sc = s.sensing
    objects = {"sensors": sc.sensors, "sensors.lps": sc.sensors.lps, "sensors.gyro": sc.sensors.gyro,
               "sensors.accel": sc.sensors.accel, "sensors.mag": sc.sensors.mag,
               "sensors.encoders": sc.sensors.encoders, "sensors.*": sc.sensors.lps.faults,
               "estimator": sc.estimator, "loops": sc.loops, "disturbances": sc.disturbances,
               "simulation": s.simulation, "metrics": s.metrics, "robot.initial": s.initial,
               "controller": s.controller, "controller.mpc": s.outer_loop, "calibration": sc.calibration}
    checked = 0
    for name, p in PARAMETERS.items():
        if p.table not in objects or p.default is REQUIRED:
            continue
        holder = objects[p.table]
        if p.table == "controller" and p.key == "integral_max":
            holder = s.controller.limits
        if p.table == "controller" and p.key == "velocity":
            holder = sc.estimator
        assert getattr(holder, p.key) == p.default, name
        checked += 1
    for key in ("v_max", "omega_max", "a_max", "wheel_speed_max"):
        assert getattr(s.controller.limits, key) == param(f"robot.{key}").default
        checked += 1
    assert checked >= 80
    observer = scenario_from_dict({**BASE, "controller": {"a": 1.2, "observer": {"bandwidth": 4.0}},
                                   "simulation": {"mode": "sampled", "duration": 1.0}}).outer_loop
    assert observer.order == param("controller.observer.order").default


# ---------------------------------------------------------------- the parsers read range and default from here

def _out_of_range_cases():
    """One value beyond each finite bound of each declared number: (name, value, bound text)."""
    for name, p in PARAMETERS.items():
        # plant.model: figures read from the MJCF, not keys (tests/test_hostile_reports.py tests the gear's range).
        if (p.kind not in ("number", "integer") or name in OWN_MESSAGES or name == "plant.timestep"
                or p.table == "plant.model"):
            continue
        if p.hi is not None and math.isfinite(p.hi):
            value = p.hi + 1 if p.kind == "integer" else p.hi + max(1.0, abs(p.hi))
            yield pytest.param(name, value, f"<= {p.hi:g}", id=f"{name}-hi")
        if p.lo is not None:
            value = p.lo if p.lo_open else p.lo - 1
            yield pytest.param(name, value, f"> {p.lo:g}" if p.lo_open else f">= {p.lo:g}", id=f"{name}-lo")


@pytest.mark.parametrize("name, value, bound", list(_out_of_range_cases()))
def test_an_out_of_range_value_names_the_key_and_the_declared_bound(name, value, bound):
    p = param(name)
    with pytest.raises(ScenarioError) as info:
        _parse(p.table, p.key, value)
    message = str(info.value)
    dotted = p.name.replace("*", "gyro")
    assert f"{dotted}: must be {bound}, got" in message, message


def test_the_physics_timestep_range_is_the_declared_one():
    pytest.importorskip("mujoco")
    p = param("plant.timestep")
    for value, bound in ((p.hi * 2, f"<= {p.hi:g}"), (0.0, "> 0")):
        with pytest.raises(ScenarioError, match=rf"plant\.timestep: must be {bound}, got"):
            scenario_from_dict(_with("plant", "timestep", value))


def test_the_observer_order_error_says_what_each_order_means():
    p = param("controller.observer.order")
    for value in (p.lo - 1, p.hi + 1):
        data = _with("controller.observer", "order", int(value))
        with pytest.raises(ScenarioError, match=r"controller\.observer\.order: must be 1 \(constant disturbance\) "
                                                r"or 2 \(ramp\), got"):
            scenario_from_dict(data)


def test_the_declared_bounds_are_accepted():
    for name in ("estimator.position_gain", "disturbances.longitudinal_slip", "loops.substeps",
                 "simulation.substeps", "disturbances.lateral_slip_s"):
        p = param(name)
        s = scenario_from_dict(_with(p.table, p.key, p.hi))
        holder = {"estimator": lambda: s.sensing.estimator, "disturbances": lambda: s.sensing.disturbances,
                  "loops": lambda: s.sensing.loops, "simulation": lambda: s.simulation}[p.table]()
        assert getattr(holder, p.key) == p.hi, name


def test_inf_is_accepted_exactly_where_declared():
    for name, p in PARAMETERS.items():
        if p.kind != "number" or p.default is REQUIRED or p.table in ("plant", "plant.model", "robot.initial"):
            continue
        if p.allows_inf:
            _parse(p.table, p.key, math.inf)
        else:
            with pytest.raises(ScenarioError, match=p.name.replace("*", "gyro").replace(".", r"\.")):
                _parse(p.table, p.key, math.inf)


def test_an_undeclared_reader_cannot_come_back():
    """The parsers read declared keys only through the declarations (no literal defaults or ranges).

    Any ``sec.number("key", <literal default>)`` or ``sec.number("key", lo=..., hi=...)`` (or
    string/boolean/numbers) with a declared key of that module's tables restates a default or a
    range: the declaration is the one place.
    """
    restating = {"lo", "hi", "positive", "allow_inf", "choices", "length", "max_abs", "min_positive"}
    modules = {"src/flatrack/io/sensing_sections.py": {"sensors", "sensors.lps", "sensors.gyro", "sensors.accel",
                                                       "sensors.mag", "sensors.encoders", "sensors.*",
                                                       "estimator", "loops", "disturbances"},
               "src/flatrack/io/plant_section.py": {"plant"},
               "src/flatrack/io/scenario.py": {"robot", "controller", "simulation", "metrics"},
               "src/flatrack/io/robust_sections.py": {"controller.observer", "controller.mpc", "calibration"},
               "src/flatrack/ros2/config.py": set(NODE_TABLES)}
    for rel, tables in modules.items():
        keys = {p.key for p in PARAMETERS.values() if p.table in tables}
        tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("number", "numbers", "string", "boolean") and node.args
                    and isinstance(node.args[0], ast.Constant) and node.args[0].value in keys
                    and ((len(node.args) > 1 and isinstance(node.args[1], ast.Constant))
                         or any(kw.arg in restating for kw in node.keywords))):
                raise AssertionError(f"{rel}:{node.lineno}: reads {node.args[0].value!r} with its own default "
                                     "or range instead of its declaration")


# ---------------------------------------------------------------- the docs are written from here

def test_docs_tables_are_current():
    stale = [str(path.relative_to(ROOT)) for path, (now, new) in gen_parameter_docs.expected().items() if now != new]
    assert not stale, (f"the parameter tables in {', '.join(stale)} differ from flatrack.core.parameters: "
                       "run python scripts/gen_parameter_docs.py")


def test_every_table_is_in_the_docs_and_lists_every_declaration():
    documented = [name for names in gen_parameter_docs.FILES.values() for name in names]
    assert sorted(documented) == sorted(parameters.TABLES)
    listed = {tbl for name in documented for tbl in parameters.TABLES[name][0]}
    assert listed == {p.table for p in PARAMETERS.values()}


def test_the_generator_refuses_a_missing_or_foreign_marker():
    with pytest.raises(ValueError, match="marked exactly once"):
        gen_parameter_docs.render("no markers here\n", ("loops",))
    text = "<!-- parameters:loops begin -->\nold\n<!-- parameters:loops end -->\n"
    assert gen_parameter_docs.render(text, ("loops",)).count("`substeps`") == 1
    with pytest.raises(ValueError, match="does not belong"):
        gen_parameter_docs.render(text + text.replace("loops", "metrics"), ("loops",))


def test_the_generator_check_mode_reports_a_stale_file(tmp_path, monkeypatch, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    for rel in gen_parameter_docs.FILES:
        (tmp_path / rel).write_text((ROOT / rel).read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.setattr(gen_parameter_docs, "ROOT", tmp_path)
    monkeypatch.setattr(gen_parameter_docs, "expected", lambda root=tmp_path: _expected_at(root))
    assert gen_parameter_docs.main(["--check"]) == 0
    path = tmp_path / "docs/sensors.md"
    path.write_text(path.read_text(encoding="utf-8").replace("| `substeps` | 2 |", "| `substeps` | 3 |"),
                    encoding="utf-8")
    assert gen_parameter_docs.main(["--check"]) == 1
    assert "gen_parameter_docs.py" in capsys.readouterr().err
    assert gen_parameter_docs.main([]) == 0
    assert gen_parameter_docs.main(["--check"]) == 0


def _expected_at(root: Path) -> dict:
    out = {}
    for rel, names in gen_parameter_docs.FILES.items():
        text = (root / rel).read_text(encoding="utf-8")
        out[root / rel] = (text, gen_parameter_docs.render(text, names, rel))
    return out


# ---------------------------------------------------------------- the C core's defaults are checked against here

needs_c = pytest.mark.skipif(not available(), reason="C extension not built")


def _c_tolerance(ffi) -> float:
    # The C literal and the Python one are the same decimal, so in double they are the same
    # double; a single-precision ftk_real (FTK_USE_FLOAT) rounds it to about 6e-8 relative.
    return 1e-15 if ffi.sizeof("ftk_real") == 8 else 1e-6


@needs_c
def test_c_controller_defaults_are_the_declared_ones():
    from flatrack._ftk import ffi, lib

    cfg = ffi.new("ftk_config *")
    lib.ftk_config_default(cfg, 1.44, 2.4)
    rel = _c_tolerance(ffi)
    assert cfg.eps == pytest.approx(param("controller.eps").default, rel=rel, abs=0.0)
    assert cfg.direction == param("controller.direction").choices.index(param("controller.direction").default)
    assert cfg.direction == lib.FTK_FORWARD
    for key in ("v_max", "omega_max", "a_max", "wheel_speed_max"):
        assert getattr(cfg.limits, key) == param(f"robot.{key}").default == math.inf, key
    assert cfg.limits.integral_max == param("controller.integral_max").default == math.inf
    assert cfg.ki == 0.0  # PD: the PID gain is not a parameter of its own but of the gains
    # at_end is no scenario key: its default is ControllerConfig's, its C values the positions in AT_END
    assert [lib.FTK_AT_END_STOP, lib.FTK_AT_END_HOLD] == [AT_END.index("stop"), AT_END.index("hold")]
    assert cfg.at_end == AT_END.index(_field_defaults(ControllerConfig)["at_end"])


@needs_c
def test_c_substeps_limit_is_the_declared_one_for_both_loops():
    from flatrack._ftk import ffi, lib

    assert lib.FTK_MAX_SUBSTEPS == parameters.MAX_SUBSTEPS
    assert param("simulation.substeps").hi == param("loops.substeps").hi == lib.FTK_MAX_SUBSTEPS
    sim = ffi.new("ftk_sim_settings *", {"duration": 1.0, "rate_hz": 10.0, "substeps": lib.FTK_MAX_SUBSTEPS})
    assert lib.ftk_sim_sample_count(sim) > 0
    sim.substeps = lib.FTK_MAX_SUBSTEPS + 1
    assert lib.ftk_sim_sample_count(sim) == 0


@needs_c
def test_the_c_sensor_loop_runs_the_largest_declared_substeps():
    from flatrack.simulation.sensing import simulate_batch

    data = _with("loops", "substeps", param("loops.substeps").hi)
    data["simulation"] = {"duration": 0.05}
    data["sensors"] = {"seed": 1}
    batch = simulate_batch(scenario_from_dict(data), seeds=[1], backend="c")
    assert batch.info["backend"] == "c"
    assert batch.info["substeps"] == param("loops.substeps").hi
