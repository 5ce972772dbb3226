"""Scenario integration: ``[robot] model = "file.toml"`` runs a synthesized controller.

:func:`parse_robot_model` is the ``parse_model`` that :func:`flatrack.load_scenario`
hands to :func:`flatrack.io.scenario.scenario_from_dict`; :func:`flatrack.simulate`
runs a scenario with a model by :func:`flatrack.synthesis.simulation.simulate_model`.
Keys read from the ``[robot]`` table of a scenario:

``model`` (text)
    Model file, relative to the scenario file.
``model_initial`` (table)
    Initial state of system B, one number per state name of the model.
``model_params`` (table, optional)
    Parameter values that replace or complete ``[system] params`` of the model.

The built-in robot's keys (``initial``, ``wheel_radius``, ``track_width``,
limits) do not apply to a model and are rejected when given.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import sympy as sp

from flatrack.io.files import TOML_MAX_BYTES, read_text
from flatrack.io.tables import Section, is_finite_number
from flatrack.synthesis.engine import Synthesis, synthesize
from flatrack.synthesis.model import load_model

__all__ = ["ModelSpec", "parse_robot_model", "synthesize_cached"]

_ROBOT_KEYS_NOT_FOR_MODELS = ("initial", "wheel_radius", "track_width", "v_max", "omega_max", "a_max",
                              "wheel_speed_max")
_CACHE: dict = {}


def synthesize_cached(path: Path, params: Mapping | None = None) -> Synthesis:
    """:func:`synthesize` of a model file, cached by its content and the parameter overrides."""
    # The checked reader: a FIFO, a device or an oversized file is refused before it is read.
    text = read_text(path, TOML_MAX_BYTES)
    key = (str(Path(path).resolve()), text, tuple(sorted((params or {}).items())))
    if key not in _CACHE:
        _CACHE[key] = synthesize(load_model(path, params=params))
    return _CACHE[key]


@dataclass
class ModelSpec:
    """What ``[robot] model`` parsed to (``scenario.model``).

    Attributes
    ----------
    path : Path
        The model file.
    synthesis : Synthesis
    initial : ndarray
        Initial state of system B in the model's state order.
    params : dict
        Parameter overrides given in the scenario.
    """

    path: Path
    synthesis: Synthesis
    initial: np.ndarray
    params: dict = field(default_factory=dict)
    _functions: SimpleNamespace | None = field(default=None, repr=False)

    def functions(self) -> SimpleNamespace:
        """Numeric callables (scalars in, lists out): ``dynamics(*y, *w)``, ``feedback(*y, *u)``,
        ``inverse(*y)`` (lambdified once from the synthesized expressions, not from user text)."""
        if self._functions is None:
            res = self.synthesis
            model = res.model
            y, w, u = model.states, model.inputs, model.linear_inputs
            self._functions = SimpleNamespace(
                dynamics=sp.lambdify(list(y) + list(w), list(model.dynamics), modules="math", cse=True),
                feedback=sp.lambdify(list(y) + list(u), list(res.feedback), modules="math", cse=True),
                inverse=sp.lambdify(list(y), list(res.inverse), modules="math", cse=True))
        return self._functions


def parse_robot_model(rob: Section) -> ModelSpec:
    """Parse the model keys of a scenario's ``[robot]`` table (see the module docstring)."""
    for key in _ROBOT_KEYS_NOT_FOR_MODELS:
        if rob.has(key):
            hint = "; give robot.model_initial in the model's state names" if key == "initial" else ""
            raise rob.error(key, f"does not apply to a synthesized model{hint}")
    path = rob.path("model")
    params_raw = rob.raw("model_params", {})
    if not isinstance(params_raw, Mapping):
        raise rob.error("model_params", "must be a table name = number")
    for name, value in params_raw.items():
        if not is_finite_number(value):
            raise rob.error(f"model_params.{name}", f"must be a finite number of magnitude at most 1e9, "
                                                    f"got {value!r}")
    params = dict(params_raw)
    res = synthesize_cached(path, params)
    model = res.model
    for name in params:
        if name in model.unused_params:
            raise rob.error(f"model_params.{name}", f"{path.name} uses no parameter named {name!r}")
    if model.symbolic_params:
        raise rob.error("model_params", "the model's parameters "
                        f"{', '.join(s.name for s in model.symbolic_params)} have no value; give them here "
                        "or in [system] params of the model")
    if not res.exists:
        what = res.reason if res.unsolved else f"no class C transformation: {res.reason}"
        raise rob.error("model", f"{path.name}: {what}")
    if res.feedback is None or res.inverse is None:
        raise rob.error("model", f"{path.name}: M^-1 was not found in closed form; give [linear] inverse "
                                 "in the model file")
    if res.n != 2:
        raise rob.error("model", f"{path.name}: the reference is planar, so the flat output must have 2 "
                                 f"components; this model's has {res.n}")
    init = rob.table("model_initial")
    initial = np.array([init.number(s.name) for s in model.states], float)
    init.finish()
    return ModelSpec(path=path, synthesis=res, initial=initial, params=params)

