"""Reports of a synthesis: ``synthesis.json``, ``derivation.md`` (LaTeX) and plain text.

``synthesis.json`` keys (expressions are SymPy strings, parseable by
:func:`flatrack.io.expressions.parse_expression`):

``exists`` (bool), ``reason`` (null or text), ``unsolved`` (bool: ``exists`` is
false only because no closed-form feedback was found, see
:attr:`~flatrack.synthesis.engine.Synthesis.unsolved`), ``mode`` (``"chart"`` or
``"flat_output"``), ``n``, ``k``, ``system`` (states, inputs, dynamics with
parameters substituted), ``linear`` (states, inputs), ``params`` (numbers),
``symbolic_params``, ``chart`` (``M(x)`` or null), ``jacobian`` (rows of
expressions) and ``jacobian_of``, ``equations`` (one entry per checked row:
index, label, kind, lhs, rhs, residual, holds, how), ``rho`` (``rho(x, u)`` or
null), ``rho_solutions``, ``condition1_det``, ``singular_set`` (text),
``chart_singular_set`` (text), ``flat_output``, ``inverse_chart`` (``M^-1(y)``),
``inverse_source``, ``feedback_measured`` (``d(y, u)`` or null), ``notes``.
"""

from __future__ import annotations

from pathlib import Path

import sympy as sp

from flatrack.safe_files import write_text
from flatrack.strict_json import dumps as json_dumps
from flatrack.synthesis.engine import Synthesis

__all__ = ["to_dict", "to_json", "derivation_markdown", "derivation_text", "write_outputs"]


def _s(e) -> str:
    return sp.sstr(sp.sympify(e))


def _list(exprs):
    return None if exprs is None else [_s(e) for e in exprs]


def to_dict(res: Synthesis, model_file: str | None = None) -> dict:
    """The content of ``synthesis.json`` (see the module docstring)."""
    m = res.model
    return {
        "model": Path(model_file or m.source).name,
        "name": m.name,
        "exists": bool(res.exists),
        "reason": res.reason,
        "unsolved": bool(res.unsolved),
        "mode": res.mode,
        "n": res.n,
        "k": res.k,
        "system": {"states": [s.name for s in m.states], "inputs": [s.name for s in m.inputs],
                   "dynamics": _list(m.dynamics)},
        "linear": {"states": [s.name for s in m.linear_states], "inputs": [s.name for s in m.linear_inputs]},
        "params": {s.name: float(v) for s, v in sorted(m.params.items(), key=lambda kv: kv[0].name)},
        "symbolic_params": [s.name for s in m.symbolic_params],
        "chart": _list(res.chart),
        "jacobian": None if res.jacobian is None else [[_s(e) for e in res.jacobian.row(i)]
                                                       for i in range(res.jacobian.rows)],
        "jacobian_of": res.jacobian_of or None,
        "equations": [{"index": r.index, "label": r.label, "kind": r.kind, "lhs": _s(r.lhs),
                       "rhs": _s(r.rhs), "residual": _s(r.residual), "holds": bool(r.holds), "how": r.how}
                      for r in res.rows],
        "rho": _list(res.rho),
        "rho_solutions": [_list(s) for s in res.rho_solutions],
        "condition1_det": None if res.condition1_det is None else _s(res.condition1_det),
        "singular_set": res.singular_set or None,
        "chart_singular_set": res.chart_singular_set or None,
        "flat_output": _list(res.flat_output),
        "inverse_chart": _list(res.inverse),
        "inverse_source": res.inverse_source,
        "feedback_measured": _list(res.feedback),
        "notes": list(res.notes),
    }


def to_json(res: Synthesis, model_file: str | None = None) -> str:
    """``synthesis.json`` text (indented, trailing newline; no timing, so it is reproducible)."""
    return json_dumps(to_dict(res, model_file), indent=2) + "\n"


def _tex_vec(exprs) -> str:
    return r"\begin{pmatrix}" + r" \\ ".join(sp.latex(sp.sympify(e)) for e in exprs) + r"\end{pmatrix}"


def _tex_names(syms) -> str:
    return r"\left(" + ", ".join(sp.latex(s) for s in syms) + r"\right)"


def derivation_markdown(res: Synthesis, model_file: str | None = None) -> str:
    """``derivation.md``: the derivation step by step, equations in LaTeX (``$$ ... $$``)."""
    m = res.model
    name = Path(model_file or m.source).name
    y, w, x, u = m.states, m.inputs, m.linear_states, m.linear_inputs
    out = [f"# Synthesis of a class C linearizing transformation: `{name}`", ""]
    if m.description:
        out += [m.description, ""]
    out += ["## System B", "", "$$", r"\dot y = g(y, w),\quad y = " + _tex_names(y) + r",\quad w = "
            + _tex_names(w) + r",\quad g = " + _tex_vec(m.dynamics), "$$", ""]
    if m.params:
        out += ["Parameters: " + ", ".join(f"${sp.latex(s)} = {sp.latex(v)}$" for s, v in m.params.items()), ""]
    if m.symbolic_params:
        out += ["Symbolic parameters (no value given, taken positive): "
                + ", ".join(f"${sp.latex(s)}$" for s in m.symbolic_params), ""]
    out += [f"## Target: the trivial linear system T({res.n}, {res.k})", "", "$$",
            r"x = " + _tex_names(x) + r",\quad u = " + _tex_names(u) + r",\quad \dot x = f(x, u) = "
            + _tex_vec(list(x[res.n:]) + list(u) if res.n and len(x) >= res.n else u), "$$", ""]
    if res.mode == "chart":
        out += ["## 1. Chart and Jacobian", "", "$$", r"y = M(x) = " + _tex_vec(res.chart or m.chart), "$$", ""]
        if res.jacobian is not None:
            out += ["$$", r"J(x) = \frac{\partial M}{\partial x} = " + sp.latex(res.jacobian), "$$", ""]
        if res.chart_singular_set:
            out += [f"The chart is singular where: {res.chart_singular_set}.", ""]
        out += ["## 2. Structural rows of $J(x) f(x, u) = g(M(x), \\rho(x, u))$", ""]
        for r in res.rows:
            if r.kind == "structural":
                mark = "holds" if r.holds else "**fails**"
                out += [f"- equation {r.index} (`{r.label}`): $"
                        + sp.latex(r.lhs) + " = " + sp.latex(r.rhs) + f"$ {mark} (residual $"
                        + sp.latex(r.residual) + f"$, decided {r.how})"]
        out += [""]
    else:
        out += ["## 1. Flat output and $M^{-1}$ from Lie derivatives", "", "$$",
                r"h(y) = " + _tex_vec(m.flat_output) + "$$", ""]
        for r in res.rows:
            if r.kind == "lie":
                dep = "" if r.holds else " — **depends on the input**"
                out += [f"- $L_g^{{{r.index}}} h_{{{r.label.rsplit('_', 1)[-1]}}} = " + sp.latex(r.lhs) + f"${dep}"]
        out += [""]
        if res.jacobian is not None:
            out += ["$$", r"\frac{\partial M^{-1}}{\partial y} = " + sp.latex(res.jacobian), "$$", ""]
    if not res.exists and res.unsolved:
        out += ["## Result", "", f"**No closed-form feedback was found** (a class C transformation may "
                f"still exist): {res.reason}.", ""]
        return "\n".join(out)
    if not res.exists:
        out += ["## Result", "", f"**No class C transformation exists for this model**: {res.reason}.", ""]
        return "\n".join(out)
    out += ["## 3. The linearizing feedback", ""]
    if res.rho is not None:
        out += ["$$", r"w = \rho(x, u) = " + _tex_vec(res.rho), "$$", ""]
    if len(res.rho_solutions) > 1:
        out += [f"{len(res.rho_solutions)} solutions were found; the first is used:", ""]
        for sol in res.rho_solutions:
            out += ["$$", _tex_vec(sol), "$$", ""]
    out += ["## 4. Condition 1", "", "$$", r"\det \frac{\partial \rho}{\partial u} = "
            + sp.latex(res.condition1_det), "$$", "", f"Singular set: {res.singular_set}.", ""]
    if res.flat_output is not None:
        out += ["## 5. Flat output and feedback in measured coordinates", "", "$$",
                r"z_1 = h(y) = " + _tex_vec(res.flat_output) + "$$", ""]
    if res.inverse is not None:
        out += ["$$", r"x = M^{-1}(y) = " + _tex_vec(res.inverse) + "$$", "",
                f"($M^{{-1}}$: {res.inverse_source}.)", ""]
    if res.feedback is not None:
        out += ["$$", r"w = d(y, u) = " + _tex_vec(res.feedback) + "$$", ""]
    if res.notes:
        out += ["## Notes", ""] + [f"- {n}" for n in res.notes] + [""]
    return "\n".join(out)


def derivation_text(res: Synthesis, model_file: str | None = None) -> str:
    """A readable plain-text derivation for the terminal."""
    m = res.model
    name = Path(model_file or m.source).name
    lines = [f"flatrack synth: {name} ({res.mode} mode, target T({res.n}, {res.k}))"]

    def vec(label, exprs):
        lines.append(f"  {label}" if label.endswith("=") else f"  {label}:")
        for e in exprs:
            lines.append(f"      {_s(e)}")

    vec(f"system B  d/dt ({', '.join(s.name for s in m.states)}) =", m.dynamics)
    if m.symbolic_params:
        lines.append(f"  symbolic parameters: {', '.join(s.name for s in m.symbolic_params)}")
    if res.mode == "chart" and res.chart is not None:
        vec(f"1. chart y = M({', '.join(s.name for s in m.linear_states)}) =", res.chart)
        if res.jacobian is not None:
            lines.append("     Jacobian J(x) = dM/dx =")
            for i in range(res.jacobian.rows):
                lines.append("      [" + ", ".join(_s(e) for e in res.jacobian.row(i)) + "]")
        lines.append("  2. structural rows of J f = g(M(x), rho):")
        for r in res.rows:
            if r.kind == "structural":
                lines.append(f"      eq. {r.index} {r.label}: {_s(r.lhs)} = {_s(r.rhs)}  "
                             f"{'holds' if r.holds else 'FAILS, residual ' + _s(r.residual)}")
    else:
        vec("1. candidate flat output h(y) =", m.flat_output)
        for r in res.rows:
            if r.kind == "lie":
                lines.append(f"      {r.label} = {_s(r.lhs)}{'' if r.holds else '  (depends on the input)'}")
        top = [r for r in res.rows if r.kind == "input"]
        if top:
            lines.append(f"  2. L_g^{res.k} h (y, w) = ({', '.join(s.name for s in m.linear_inputs)}) "
                         f"solved for w = ({', '.join(s.name for s in m.inputs)})")
    if not res.exists and res.unsolved:
        lines.append(f"result: {res.reason} (a class C transformation may still exist)")
        return "\n".join(lines) + "\n"
    if not res.exists:
        lines.append(f"result: NO class C transformation: {res.reason}")
        return "\n".join(lines) + "\n"
    if res.rho is not None:
        vec(f"3. rho(x, {', '.join(s.name for s in m.linear_inputs)}) =", res.rho)
    lines.append(f"  4. Condition 1: det d rho/du = {_s(res.condition1_det)}; singular set: {res.singular_set}")
    if res.flat_output is not None:
        vec("5. flat output h(y) =", res.flat_output)
    if res.inverse is not None:
        vec(f"   M^-1(y) ({res.inverse_source}) =", res.inverse)
    if res.feedback is not None:
        vec(f"   feedback ({', '.join(s.name for s in m.inputs)}) = d(y, u) =", res.feedback)
    for n in res.notes:
        lines.append(f"  note: {n}")
    lines.append(f"result: a class C linearizing transformation exists ({res.seconds:.2f} s)")
    return "\n".join(lines) + "\n"


def write_outputs(res: Synthesis, out_dir: str | Path, model_file: str | None = None) -> list[Path]:
    """Write ``synthesis.json`` and ``derivation.md`` and, when the transformation exists and the
    feedback is known in measured coordinates, ``controller.py``, ``controller.c``, ``controller.h``.

    Returns the paths written.
    """
    from flatrack.synthesis.codegen import generate  # noqa: PLC0415 (keeps report importable on its own)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "synthesis.json", out / "derivation.md"]
    write_text(paths[0], to_json(res, model_file))
    write_text(paths[1], derivation_markdown(res, model_file))
    if res.exists and res.feedback is not None:
        paths += generate(res, model_file).write(out)
    return paths
