"""The public API's contract, checked over every public name (as python-control checks its own).

The public names are ``flatrack.__all__``, the ``__all__`` of every module of
``flatrack.control`` and of ``flatrack.core.trajectories``. For them:

- every class and function, and every public method and property a public class defines,
  has a docstring;
- every field of a public dataclass is described in the class docstring's ``Attributes``
  (or ``Parameters``) section with its unit (m, s, rad, m/s, rad/s, Hz, 1/s, ...), or says
  it is dimensionless, a count, a flag, a name or text, or has a type that is itself a
  documented class (its units are there);
- unknown keyword arguments are refused: a public callable either takes no ``**kwargs``
  (Python then raises ``TypeError`` naming the typo) or is listed in :data:`OPTIONS`
  with the test that shows it refuses an unknown key.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import pkgutil
import re

import numpy as np
import pytest

import flatrack
import flatrack.control


def _public() -> dict:
    """Qualified name -> object, each object once (its first name), for the names above."""
    out, seen = {}, set()

    def add(qualified, obj):
        if id(obj) not in seen:
            seen.add(id(obj))
            out[qualified] = obj

    for name in flatrack.__all__:
        if name == "__version__":
            continue
        try:
            obj = getattr(flatrack, name)
        except ModuleNotFoundError as exc:       # an optional dependency (the MuJoCo plant)
            assert not exc.name.startswith("flatrack"), exc
            continue
        if not inspect.ismodule(obj):
            add(f"flatrack.{name}", obj)
    modules = [f"flatrack.control.{m.name}" for m in pkgutil.iter_modules(flatrack.control.__path__)]
    for module_name in modules + ["flatrack.core.trajectories"]:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            assert not exc.name.startswith("flatrack"), exc
            continue
        for name in module.__all__:
            add(f"{module_name}.{name}", getattr(module, name))
    return out


PUBLIC = _public()
CALLABLES = {name: obj for name, obj in PUBLIC.items() if inspect.isclass(obj) or inspect.isfunction(obj)}
DATACLASSES = {name: obj for name, obj in CALLABLES.items() if inspect.isclass(obj) and dataclasses.is_dataclass(obj)}


def _is_protocol(obj) -> bool:
    return inspect.isclass(obj) and bool(getattr(obj, "_is_protocol", False))


def test_the_public_names_are_collected():
    # Guards the collection itself: were it empty, every test below would pass vacuously.
    for name in ("flatrack.Gains", "flatrack.Limits", "flatrack.ControllerConfig", "flatrack.DifferentialDrive",
                 "flatrack.Measurement", "flatrack.Command", "flatrack.PlantState", "flatrack.SimulationSettings",
                 "flatrack.control.kanayama.KanayamaController", "flatrack.core.trajectories.circle"):
        assert name in PUBLIC, name
    assert len(DATACLASSES) >= 15


# ----------------------------------------------------------------------------- docstrings

def _members(cls):
    """Public methods, class methods, static methods and properties the class itself defines."""
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(member, (classmethod, staticmethod)):
            yield name, member.__func__
        elif isinstance(member, property):
            yield name, member.fget
        elif inspect.isfunction(member):
            yield name, member


@pytest.mark.parametrize("name", sorted(CALLABLES))
def test_public_names_have_docstrings(name):
    obj = CALLABLES[name]
    assert (obj.__doc__ or "").strip(), f"{name} has no docstring"
    if inspect.isclass(obj):
        missing = [m for m, f in _members(obj) if not (f.__doc__ or "").strip()]
        assert not missing, f"{name}: no docstring on {', '.join(missing)}"


# ----------------------------------------------------------------------------- units of dataclass fields

#: A unit written as a word of its own: "m", "rad/s", "m/s^2", "1/s^3", "N m", ...
UNIT = re.compile(r"(?:^|(?<=[\s,(\[]))(?:m|s|rad|Hz|kg|N m|m/s|rad/s|m/s\^2|rad/s\^2|1/s|1/s\^2|1/s\^3|m s|s\^2|"
                  r"m\^2 s|m\^2/s\^3|1/sqrt\(s\))(?=[\s,.;:)\]]|$)")
#: What a field without a unit says it is instead.
NO_UNIT = re.compile(r"\b(dimensionless|count|flag|name|text)\b")
#: Types that are self-describing: a flag, a name or text, a path, a mapping of documented keys.
PLAIN_TYPES = re.compile(r"^(bool|str|Path|dict|dict of \w+|list of str|\{.*\})\b")


def _attribute_entries(doc: str) -> dict:
    """Field name -> ``(type, description)`` from the numpydoc Attributes / Parameters sections."""
    lines = doc.splitlines()
    entries, current, inside = {}, [], False
    for i, line in enumerate(lines):
        text = line.strip()
        underline = i + 1 < len(lines) and lines[i + 1].strip() and set(lines[i + 1].strip()) == {"-"}
        if underline:
            inside, current = text in ("Attributes", "Parameters"), []
            continue
        if not inside or not text or set(text) == {"-"}:
            continue
        if not line.startswith(" "):
            names, _, kind = text.partition(" : ")
            current = [n.strip() for n in names.split(",")]
            for n in current:
                entries[n] = [kind, ""]
        else:
            for n in current:
                entries[n][1] += " " + text
    return {n: (k, d.strip()) for n, (k, d) in entries.items()}


def _documented_class(kind: str) -> bool:
    """The type names a class (its fields and units are documented in its own docstring)."""
    known = {obj.__name__ for obj in CALLABLES.values() if inspect.isclass(obj)}
    known |= {"Trajectory", "SensingConfig", "PlantSpec", "ModelSpec", "RobotNames", "Robot", "ndarray", "TuneSettings"}
    return any(word in known for word in re.findall(r"[A-Za-z_]\w*", kind))


@pytest.mark.parametrize("name", sorted(DATACLASSES))
def test_dataclass_fields_document_their_units(name):
    cls = DATACLASSES[name]
    entries = _attribute_entries(inspect.getdoc(cls) or "")
    problems = []
    for f in dataclasses.fields(cls):
        if f.name not in entries:
            problems.append(f"{f.name}: not described")
            continue
        kind, text = entries[f.name]
        if not (UNIT.search(f"{kind} {text}") or NO_UNIT.search(text) or PLAIN_TYPES.match(kind)
                or _documented_class(kind)):
            problems.append(f"{f.name}: no unit ({kind}: {text[:60]})")
    assert not problems, f"{name}: " + "; ".join(problems)


def test_the_unit_check_can_fail():
    @dataclasses.dataclass
    class Bad:
        """A dataclass with one field documented without a unit and one not at all.

        Attributes
        ----------
        speed : float
            How fast.
        """

        speed: float
        other: float

    entries = _attribute_entries(inspect.getdoc(Bad))
    kind, text = entries["speed"]
    assert not (UNIT.search(f"{kind} {text}") or NO_UNIT.search(text) or PLAIN_TYPES.match(kind)
                or _documented_class(kind))
    assert "other" not in entries
    assert UNIT.search("float Largest speed, m/s.") and UNIT.search("float Horizon, s.")
    assert not UNIT.search("float the robot's speed")


# ----------------------------------------------------------------------------- unknown keyword arguments

#: Public callables that take ``**kwargs`` by design, and why; each is shown to refuse a typo below.
OPTIONS = {
    "flatrack.simulate": "simulator options, checked against the chosen simulator's",
    "flatrack.control.common.PoseTracker": "controller options, checked against DEFAULTS (OptionError)",
    "flatrack.core.trajectories.with_spec": "records a factory's own parameters as data, not options",
}


def _takes_kwargs(obj) -> bool:
    try:
        params = inspect.signature(obj).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.kind is p.VAR_KEYWORD for p in params)


def _kwargs_reason(name, obj):
    if name in OPTIONS:
        return OPTIONS[name]
    if inspect.isclass(obj) and issubclass(obj, flatrack.control.common.PoseTracker):
        return OPTIONS["flatrack.control.common.PoseTracker"]
    return None


@pytest.mark.parametrize("name", sorted(n for n, o in CALLABLES.items() if not _is_protocol(o)))
def test_unknown_keyword_arguments_are_refused(name):
    obj = CALLABLES[name]
    if _takes_kwargs(obj):
        assert _kwargs_reason(name, obj) is not None, f"{name} takes **kwargs that may swallow a typo"
        return
    # Python refuses the keyword while binding the arguments, before any code of the callable runs
    # (exception classes and classes without __init__ say they take no keyword arguments).
    with pytest.raises(TypeError, match=r"flatrack_typo|takes no (keyword )?arguments"):
        obj(flatrack_typo=1.0)


def _circle_setup():
    cfg = flatrack.ControllerConfig(flatrack.Gains.double_root(1.0), flatrack.DifferentialDrive(0.05, 0.26))
    return cfg, flatrack.trajectories.circle(radius=2.0, speed=1.0)


@pytest.mark.parametrize("name", sorted(n for n, o in CALLABLES.items()
                                        if inspect.isclass(o) and issubclass(o, flatrack.control.common.PoseTracker)
                                        and o is not flatrack.control.common.PoseTracker))
def test_controllers_with_options_refuse_an_unknown_one(name):
    from flatrack.control.common import OptionError

    if name.endswith("NMPCController"):
        pytest.importorskip("casadi")           # the [compare] extra
    cfg, ref = _circle_setup()
    with pytest.raises(OptionError) as info:
        CALLABLES[name](cfg, ref, dt=0.02, flatrack_typo=1.0)
    assert info.value.key == "flatrack_typo"


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_simulate_refuses_an_unknown_option(mode):
    cfg, ref = _circle_setup()
    scenario = flatrack.Scenario("s", ref, flatrack.InitialState(2.0, 0.0, math.pi / 2, 1.0), cfg,
                                 flatrack.SimulationSettings(duration=1.0, mode=mode))
    with pytest.raises(flatrack.FlatrackError, match="unknown simulation option.*flatrack_typo"):
        flatrack.simulate(scenario, flatrack_typo=1)


# ----------------------------------------------------------------------------- Measurement.from_state

def test_measurement_from_a_plant_state():
    plant = flatrack.KinematicUnicycle.from_robot(flatrack.DifferentialDrive.preset("turtlebot3_burger"))
    state = plant.reset(1.0, 2.0, 0.5, 3.0, 4.0, dt=0.02, steps=1)
    state = plant.advance(state, 0.02)              # a PlantState carries wheel speeds: drive on them
    m = flatrack.Measurement.from_state(state)
    assert (m.x, m.y, m.theta) == (state.x, state.y, state.theta)
    assert m.velocity is None and m.wheel_left is None
    m = flatrack.Measurement.from_state(state, velocity=True, wheel_speeds=True)
    assert (m.wheel_left, m.wheel_right) == (state.wheel_left, state.wheel_right)
    # v (cos, sin)(theta), with v = r (w_l + w_r) / 2 = 0.033 x 3.5 m/s: exact to rounding.
    assert state.v == pytest.approx(0.033 * 3.5, rel=1e-12)
    assert m.velocity == pytest.approx((state.v * math.cos(state.theta), state.v * math.sin(state.theta)),
                                       rel=1e-12)


def test_measurement_from_any_object_and_a_batch():
    from types import SimpleNamespace

    m = flatrack.Measurement.from_state(SimpleNamespace(x=1.0, y=2.0, theta=0.1, vx=0.3, vy=-0.1), velocity=True)
    assert m.velocity == (0.3, -0.1)                # given velocities are taken as they are
    batch = SimpleNamespace(x=np.zeros(3), y=np.ones(3), theta=np.full(3, math.pi / 2), v=np.full(3, 2.0))
    m = flatrack.Measurement.from_state(batch, velocity=True)
    np.testing.assert_allclose(m.vx, 0.0, atol=1e-15)
    np.testing.assert_allclose(m.vy, 2.0, rtol=1e-15)
    with pytest.raises(AttributeError):
        flatrack.Measurement.from_state(SimpleNamespace(x=1.0, y=2.0, theta=0.1), wheel_speeds=True)
    with pytest.raises(ValueError, match="finite"):
        flatrack.Measurement.from_state(SimpleNamespace(x=math.nan, y=2.0, theta=0.1))


def test_a_robot_loop_runs_on_measurements_from_plant_states():
    # The point of from_state: a simulated robot loop in three lines per step.
    robot = flatrack.DifferentialDrive.preset("turtlebot3_burger")
    ctl = flatrack.FlatnessController(
        flatrack.ControllerConfig(flatrack.Gains.double_root(1.0), robot,
                                  limits=flatrack.Limits.preset("turtlebot3_burger")),
        flatrack.trajectories.circle(radius=1.0, speed=0.15))
    plant = flatrack.KinematicUnicycle.from_robot(robot)
    state = plant.reset(1.05, 0.0, math.pi / 2, 0.0, 0.0, dt=0.02, steps=1000)
    ctl.reset(u0=0.0)
    for k in range(1000):
        cmd = ctl.step(0.02 * k, flatrack.Measurement.from_state(state))
        state = plant.advance(cmd, 0.02)
    assert math.hypot(cmd.e_x, cmd.e_y) < 1e-4       # 5 cm initial error, 20 s at a = 1 1/s


def test_typing_protocols_are_not_constructors():
    # The Controller and Plant interfaces are Protocols: not called, so not checked for kwargs.
    assert _is_protocol(flatrack.Controller) and _is_protocol(flatrack.Plant)
    assert not _is_protocol(flatrack.FlatnessController)
