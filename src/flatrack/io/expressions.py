"""Safe parsing of math expressions given as text.

User text (scenario expressions, model files) is never passed to ``eval``,
``sympify`` or ``parse_expr``: it is parsed by Python's :mod:`ast` and only a
whitelist of node types, functions and names is turned into a SymPy
expression. Anything else is an :class:`~flatrack.errors.ExpressionError`
naming what is not allowed.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Iterable, Mapping

import sympy as sp

from flatrack.errors import ExpressionError

#: Functions an expression may call, by the name used in the text.
FUNCTIONS: dict[str, object] = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan,
    "asin": sp.asin, "acos": sp.acos, "atan": sp.atan, "atan2": sp.atan2,
    "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs,
    "sign": sp.sign, "min": sp.Min, "max": sp.Max,
}

#: Named constants an expression may use.
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi, "e": sp.E}

MAX_LENGTH = 2000
MAX_DEPTH = 60

_BINOPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a ** b,
}


def parse_expression(text: str, symbols: Mapping[str, sp.Symbol] | Iterable[str] = (),
                     *, functions: Mapping[str, object] | None = None) -> sp.Expr:
    """Parse ``text`` into a SymPy expression, allowing only whitelisted syntax.

    Parameters
    ----------
    text : str
        The expression, in Python syntax (``**`` or ``^`` for powers).
    symbols : mapping or iterable of str
        The free names allowed (e.g. ``["t"]``); a mapping gives the symbol
        object to use for each name. ``pi`` and ``e`` are always allowed.
    functions : mapping, optional
        Replaces :data:`FUNCTIONS`.

    Returns
    -------
    sympy.Expr

    Raises
    ------
    ExpressionError
        On syntax errors, unknown names or functions, or disallowed syntax
        (attributes, subscripts, lambdas, comparisons, strings, ...).
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expression must be text, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters")
    if not text.strip():
        raise ExpressionError("expression is empty")
    if isinstance(symbols, Mapping):
        table = dict(symbols)
    else:
        table = {name: sp.Symbol(name, real=True) for name in symbols}
    funcs = FUNCTIONS if functions is None else functions
    source = text.replace("^", "**")
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"invalid syntax in {text!r} at column {exc.offset}") from None

    def build(node: ast.AST, depth: int) -> sp.Expr:
        if depth > MAX_DEPTH:
            raise ExpressionError(f"expression {text!r} is nested too deeply")
        if isinstance(node, ast.Expression):
            return build(node.body, depth + 1)
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ExpressionError(f"only numbers are allowed as constants in {text!r}")
            if isinstance(value, float) and not math.isfinite(value):
                raise ExpressionError(f"non-finite number in {text!r}")
            return sp.Integer(value) if isinstance(value, int) else sp.Float(repr(value), 17)
        if isinstance(node, ast.Name):
            if node.id in table:
                return table[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            allowed = ", ".join(sorted(table)) or "none"
            raise ExpressionError(f"unknown name {node.id!r} in {text!r} (allowed: {allowed}, pi, e)")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = build(node.left, depth + 1), build(node.right, depth + 1)
            if isinstance(node.op, ast.Pow) and right.is_number and abs(float(right)) > 64:
                raise ExpressionError(f"exponent larger than 64 in {text!r}")
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            operand = build(node.operand, depth + 1)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in funcs:
                name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise ExpressionError(
                    f"function {name!r} is not allowed in {text!r} "
                    f"(allowed: {', '.join(sorted(funcs))})")
            if node.keywords:
                raise ExpressionError(f"keyword arguments are not allowed in {text!r}")
            args = [build(arg, depth + 1) for arg in node.args]
            try:
                return funcs[node.func.id](*args)
            except TypeError:
                raise ExpressionError(
                    f"wrong number of arguments to {node.func.id} in {text!r}") from None
        raise ExpressionError(f"{type(node).__name__} syntax is not allowed in {text!r}")

    return build(tree, 0)
