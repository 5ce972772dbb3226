"""Model files (TOML) for the synthesis engine: parsing and validation.

A model file describes a control system B ``y' = g(y, w)`` and the target
trivial linear system ``T(n, k)`` together with either a chart map
``y = M(x)`` or a candidate flat output ``h(y)``; the keys are documented in
``docs/synthesis.md``. Expressions are parsed by
:func:`flatrack.io.expressions.parse_expression` (an AST whitelist; user text is
never evaluated). Every problem is one :class:`~flatrack.errors.ScenarioError`
naming the file and the dotted key.
"""

from __future__ import annotations

import keyword
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import sympy as sp

from flatrack.errors import ExpressionError, ScenarioError
from flatrack.io.expressions import CONSTANTS, FUNCTIONS, free_names, parse_expression
from flatrack.io.tables import MAX_MAGNITUDE, Section, is_finite_number, read_toml

__all__ = ["Model", "load_model", "model_from_dict", "ASSUMPTIONS"]

#: Sign assumptions a state may carry (``assume = { u = "positive" }``).
ASSUMPTIONS = ("real", "positive", "negative", "nonzero", "nonnegative", "nonpositive")

_IDENTIFIER = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass
class Model:
    """A validated model: system B, the target ``T(n, k)`` and a chart or a flat output.

    Attributes
    ----------
    name : str
        Identifier used for generated C symbols (``<name>_feedback``).
    source : str
        Model file path (or ``"<dict>"``).
    states, inputs : list of sympy.Symbol
        ``y`` and ``w`` of system B.
    dynamics : list of sympy.Expr
        ``g(y, w)``, one per state, with numeric parameters substituted.
    linear_states, linear_inputs : list of sympy.Symbol
        ``x`` (k blocks of n) and ``u`` (n) of ``T(n, k)``.
    chart : list of sympy.Expr or None
        ``M(x)``, one per state of B (chart mode).
    inverse : list of sympy.Expr or None
        ``M^-1(y)`` if the file gives it (optional in chart mode).
    flat_output : list of sympy.Expr or None
        ``h(y)`` (flat-output mode).
    params : dict
        Numeric parameters by name (exact rationals of the given numbers).
    symbolic_params : list of sympy.Symbol
        Names used in expressions without a value (positive real symbols).
    """

    name: str
    source: str
    states: list
    inputs: list
    dynamics: list
    linear_states: list
    linear_inputs: list
    chart: list | None = None
    inverse: list | None = None
    flat_output: list | None = None
    params: dict = field(default_factory=dict)
    symbolic_params: list = field(default_factory=list)
    description: str = ""
    text: dict = field(default_factory=dict)
    unused_params: list = field(default_factory=list)

    @property
    def mode(self) -> str:
        """``"chart"`` or ``"flat_output"``."""
        return "chart" if self.chart is not None else "flat_output"

    @property
    def n(self) -> int:
        """Block size of ``T(n, k)`` (number of linear inputs)."""
        return len(self.linear_inputs)

    @property
    def k(self) -> int | None:
        """Number of blocks of ``T(n, k)``, or None if the states do not split into blocks of n."""
        m = len(self.linear_states)
        return m // self.n if self.n and m % self.n == 0 else None

    @property
    def param_values(self) -> dict:
        """``{Symbol: number}`` for the numeric parameters."""
        return dict(self.params)


def _free_names(text: str) -> set[str]:
    """Names used as variables in ``text`` (not called functions); syntax errors are left to the parser.

    The length cap of :mod:`flatrack.io.expressions` is applied before the text is parsed.
    """
    return free_names(text)


class _Parser:
    """Builds the symbol tables while reading one model file."""

    def __init__(self, source: str, data: Mapping, param_overrides: Mapping | None,
                 keep_symbolic: bool):
        self.source = source
        self.top = Section(source, "", data)
        self.keep_symbolic = keep_symbolic
        self.param_overrides = dict(param_overrides or {})
        self.reserved: dict[str, str] = {}
        self.symbols: dict[str, sp.Symbol] = {}
        self.param_symbols: dict[str, sp.Symbol] = {}
        self.param_values: dict[sp.Symbol, sp.Expr] = {}
        self.symbolic: dict[str, sp.Symbol] = {}
        self.used_params: set[str] = set()

    def names(self, sec: Section, key: str, role: str, assume: Mapping[str, str]) -> list[sp.Symbol]:
        raw = sec.raw(key)
        if not isinstance(raw, list) or not raw or not all(isinstance(v, str) for v in raw):
            raise sec.error(key, "must be a non-empty list of names")
        out = []
        for i, name in enumerate(raw):
            if not _IDENTIFIER.match(name):
                raise sec.error(f"{key}[{i}]", f"{name!r} is not a valid name (letters, digits, _)")
            if name in FUNCTIONS or name in CONSTANTS or keyword.iskeyword(name):
                raise sec.error(f"{key}[{i}]", f"{name!r} is a function, constant or reserved name")
            if name in self.reserved:
                raise sec.error(f"{key}[{i}]", f"{name!r} is already used as {self.reserved[name]}")
            self.reserved[name] = role
            kind = assume.get(name, "real")
            sym = sp.Symbol(name, real=True, **({kind: True} if kind != "real" else {}))
            self.symbols[name] = sym
            out.append(sym)
        return out

    def assumptions(self, sec: Section) -> dict[str, str]:
        raw = sec.raw("assume", {})
        if not isinstance(raw, Mapping):
            raise sec.error("assume", "must be a table name = \"positive\" | \"negative\" | ...")
        for name, kind in raw.items():
            if kind not in ASSUMPTIONS:
                raise sec.error(f"assume.{name}", f"must be one of {', '.join(ASSUMPTIONS)}; got {kind!r}")
        return dict(raw)

    def read_params(self, sec: Section) -> None:
        raw = sec.raw("params", {})
        if not isinstance(raw, Mapping):
            raise sec.error("params", "must be a table name = number")
        values = dict(raw)
        for name, value in self.param_overrides.items():
            values[name] = value
        for name, value in values.items():
            if (not _IDENTIFIER.match(name) or name in FUNCTIONS or name in CONSTANTS
                    or keyword.iskeyword(name)):
                raise sec.error(f"params.{name}", "is not a valid parameter name")
            if name in self.reserved:
                raise sec.error(f"params.{name}", f"{name!r} is already used as {self.reserved[name]}")
            if isinstance(value, str):
                # A constant expression such as "1/12" or "pi/2", kept exact.
                try:
                    exact = parse_expression(value, {})
                except ExpressionError as exc:
                    raise sec.error(f"params.{name}", str(exc)) from None
                if exact.free_symbols or not exact.is_real or not exact.is_finite:
                    raise sec.error(f"params.{name}", f"must be a finite real constant, got {value!r}")
                if abs(float(exact)) > MAX_MAGNITUDE:
                    raise sec.error(f"params.{name}", f"must be at most {MAX_MAGNITUDE:g} in magnitude, "
                                                      f"got {value!r}")
            elif not is_finite_number(value, None):
                raise sec.error(f"params.{name}", f"must be a finite number or a constant expression "
                                                  f"such as \"1/12\", got {value!r}")
            elif abs(float(value)) > MAX_MAGNITUDE:
                raise sec.error(f"params.{name}", f"must be at most {MAX_MAGNITUDE:g} in magnitude, "
                                                  f"got {value!r}")
            elif isinstance(value, float):
                # Exact rationals keep the symbolic simplification exact; C prints them as p/q.
                exact = sp.Rational(repr(value))
            else:
                exact = sp.Integer(value)
            self.reserved[name] = "a parameter"
            sym = sp.Symbol(name, real=True, positive=True) if exact > 0 else sp.Symbol(name, real=True)
            self.param_symbols[name] = sym
            if not self.keep_symbolic:
                self.param_values[sym] = exact

    def expression(self, sec: Section, key: str, text: Any, allowed: Mapping[str, sp.Expr],
                   context: str) -> sp.Expr:
        if not isinstance(text, str):
            raise sec.error(key, f"must be an expression as text, got {text!r}")
        table = dict(allowed)
        try:
            names = _free_names(text)
        except ExpressionError as exc:
            raise sec.error(key, str(exc)) from None
        for name in names:
            if name in table or name in CONSTANTS:
                continue
            if name in self.param_symbols:
                table[name] = self.param_symbols[name]
                self.used_params.add(name)
            elif name in self.reserved:
                raise sec.error(key, f"uses {name!r} ({self.reserved[name]}); {context}")
            elif name in FUNCTIONS:
                raise sec.error(key, f"uses the function name {name!r} as a variable")
            else:
                self.symbolic.setdefault(name, sp.Symbol(name, real=True, positive=True))
                table[name] = self.symbolic[name]
        try:
            expr = parse_expression(text, table)
        except ExpressionError as exc:
            raise sec.error(key, str(exc)) from None
        # Decimal numbers are taken as the exact decimals written (0.26 -> 13/50), so that
        # identities are decided exactly.
        return expr.xreplace({f: sp.Rational(repr(float(f))) for f in expr.atoms(sp.Float)})

    def expressions(self, sec: Section, key: str, count: int | None, allowed, context: str,
                    count_text: str = "") -> list[sp.Expr]:
        raw = sec.raw(key)
        if not isinstance(raw, list) or not raw:
            raise sec.error(key, "must be a non-empty list of expressions")
        if count is not None and len(raw) != count:
            raise sec.error(key, f"must have {count} expressions ({count_text}), got {len(raw)}")
        return [self.expression(sec, f"{key}[{i}]", text, allowed, context) for i, text in enumerate(raw)]


def model_from_dict(data: Mapping, source: str = "<dict>", *, params: Mapping | None = None,
                    keep_symbolic: bool = False) -> Model:
    """Validate a model table (as loaded from TOML) and build the :class:`Model`.

    Parameters
    ----------
    data : mapping
        The whole file as a table.
    source : str
        File name for messages.
    params : mapping, optional
        Parameter values that replace (or add to) ``[system] params``.
    keep_symbolic : bool
        Keep every parameter symbolic (for symbolic comparisons).

    Raises
    ------
    ScenarioError
        One line naming the file and key.
    """
    p = _Parser(source, data, params, keep_symbolic)
    top = p.top
    name = _c_identifier(top.string("name", Path(source).stem if source != "<dict>" else "model"))
    description = top.string("description", "")

    sys_sec = top.table("system")
    lin_sec = top.table("linear")
    sys_assume = p.assumptions(sys_sec)
    lin_assume = p.assumptions(lin_sec)
    states = p.names(sys_sec, "states", "a state of [system]", sys_assume)
    inputs = p.names(sys_sec, "inputs", "an input of [system]", sys_assume)
    for name_ in sys_assume:
        if name_ not in {s.name for s in states + inputs}:
            raise sys_sec.error(f"assume.{name_}", "is not a state or input of [system]")

    flat_given = lin_sec.has("flat_output")
    if flat_given == lin_sec.has("chart"):
        raise lin_sec.error("chart", "give exactly one of chart or flat_output")
    if flat_given:
        _default_linear_names(lin_sec, len(states))
    lin_states = p.names(lin_sec, "states", "a state of [linear]", lin_assume)
    lin_inputs = p.names(lin_sec, "inputs", "an input of [linear]", lin_assume)
    for name_ in lin_assume:
        if name_ not in {s.name for s in lin_states + lin_inputs}:
            raise lin_sec.error(f"assume.{name_}", "is not a state or input of [linear]")
    p.read_params(sys_sec)

    yw_table = {s.name: s for s in states + inputs}
    dyn_table = dict(yw_table)
    dyn_table.update(_definitions(p, sys_sec, yw_table))
    dynamics = p.expressions(sys_sec, "dynamics", len(states), dyn_table,
                             "dynamics may use the states and inputs of [system]",
                             "one per state")
    sys_sec.finish()
    chart, inverse, flat_output = _linear_maps(p, lin_sec, flat_given, states, inputs, lin_states, lin_inputs)
    lin_sec.finish()
    top.finish()

    subs = p.param_values

    def num(exprs):
        return None if exprs is None else [sp.sympify(e).xreplace(subs) for e in exprs]

    symbolic = sorted(p.symbolic.values(), key=lambda s: s.name)
    if keep_symbolic:
        symbolic = sorted(list(p.symbolic.values()) + list(p.param_symbols.values()), key=lambda s: s.name)
    text = {"dynamics": list(sys_sec.data["dynamics"]), "states": [s.name for s in states],
            "inputs": [s.name for s in inputs]}
    return Model(name=name, source=source, states=states, inputs=inputs, dynamics=num(dynamics),
                 linear_states=lin_states, linear_inputs=lin_inputs, chart=num(chart),
                 inverse=num(inverse), flat_output=num(flat_output),
                 params={s: v for s, v in subs.items()}, symbolic_params=symbolic,
                 description=description, text=text,
                 unused_params=sorted(set(p.param_symbols) - p.used_params))


def _c_identifier(name: str) -> str:
    """The model name as a C identifier (generated code uses it as a prefix)."""
    c_name = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return "model_" + c_name if not c_name or c_name[0].isdigit() else c_name


def _default_linear_names(lin_sec, n_states: int) -> None:
    """With a flat output and no names given: inputs v1.., states z{block}_{input} (one chain per flat output)."""
    n_flat = len(lin_sec.data["flat_output"]) if isinstance(lin_sec.data["flat_output"], list) else 0
    if lin_sec.raw("inputs", None) is None:
        lin_sec.data["inputs"] = [f"v{i + 1}" for i in range(max(n_flat, 1))]
    if lin_sec.raw("states", None) is None:
        blocks = max(n_states // max(n_flat, 1), 1)
        lin_sec.data["states"] = [f"z{j + 1}_{i + 1}" for j in range(blocks) for i in range(max(n_flat, 1))]


def _definitions(p: _Parser, sys_sec, yw_table: dict) -> dict[str, sp.Expr]:
    """``[system.definitions]``: named subexpressions, each over states, inputs, parameters and earlier ones."""
    definitions: dict[str, sp.Expr] = {}
    if not sys_sec.has("definitions"):
        return definitions
    defs = sys_sec.table("definitions")
    for def_name, text in defs.data.items():
        defs.used.add(def_name)
        if (not _IDENTIFIER.match(def_name) or def_name in FUNCTIONS or def_name in CONSTANTS
                or keyword.iskeyword(def_name)):
            raise defs.error(def_name, "is not a valid name")
        if def_name in p.reserved:
            raise defs.error(def_name, f"{def_name!r} is already used as {p.reserved[def_name]}")
        table = dict(yw_table)
        table.update(definitions)
        definitions[def_name] = p.expression(defs, def_name, text, table,
                                             "definitions may use states, inputs, parameters and "
                                             "earlier definitions")
        p.reserved[def_name] = "a definition"
    return definitions


def _linear_maps(p: _Parser, lin_sec, flat_given: bool, states, inputs, lin_states, lin_inputs):
    """``(chart, inverse, flat_output)`` of ``[linear]``: the chart (and its inverse, if given) or the flat output."""
    if flat_given:
        flat_output = p.expressions(lin_sec, "flat_output", len(lin_inputs), {s.name: s for s in states + inputs},
                                    "the flat output may use only the states of [system]",
                                    "one per input of [linear]")
        return None, None, flat_output
    chart = p.expressions(lin_sec, "chart", len(states), {s.name: s for s in lin_states},
                          "the chart y = M(x) may use only the states of [linear]",
                          "one per state of [system]")
    inverse = None
    if lin_sec.has("inverse"):
        inverse = p.expressions(lin_sec, "inverse", len(lin_states), {s.name: s for s in states},
                                "the inverse chart x = M^-1(y) may use only the states of [system]",
                                "one per state of [linear]")
    return chart, inverse, None


def load_model(path: str | Path, *, params: Mapping | None = None, keep_symbolic: bool = False) -> Model:
    """Load and validate a model TOML file (see :func:`model_from_dict`).

    Raises
    ------
    ScenarioError
        One line naming the file and key for any problem.
    """
    path = Path(path)
    return model_from_dict(read_toml(path), source=str(path), params=params, keep_symbolic=keep_symbolic)
