"""The synthesis procedure: does a class C linearizing transformation exist, and which one.

Given system B ``y' = g(y, w)`` and the trivial linear system ``T(n, k)``
(``x = (x_1, ..., x_k)``, ``x_j' = x_(j+1)``, ``x_k' = u``, each block in R^n),
a class C transformation is a pair ``y = M(x)``, ``w = rho(x, u)`` with
``rho(x, .)`` invertible such that (paper eq. 14, 28-33)::

    J(x) f(x, u) = g(M(x), rho(x, u)),    J = dM/dx,  f = (x_2, ..., x_k, u).

Chart mode (the chart ``M`` is given):

1. the Jacobian ``J(x)``;
2. the rows of ``g`` that do not involve ``w`` must hold identically
   (the structure of form (32)); a failing row is named with its residual;
3. the other rows are solved for ``rho(x, u)`` (all solutions are listed);
4. Condition 1: ``det d rho / d u`` must not vanish identically; where it
   vanishes or is undefined is reported (the singular set);
5. ``M^-1`` (given, or found from the rows of ``M`` in the first block and
   Lie derivatives along ``g``), the flat output ``h`` (its first block) and
   the feedback in measured coordinates ``d(y, u) = rho(M^-1(y), u)``.

Flat-output mode (a candidate ``h(y)`` is given; paper eq. 17-19): build
``M^-1 = (h, L_g h, ..., L_g^(k-1) h)``, check that none of these involves
``w`` and that the map is invertible (Jacobian determinant not identically
zero), then solve ``L_g^k h (y, w) = u`` for ``w = d(y, u)``.

Solving for the input is bounded: every call of the SymPy solver runs in a
forked worker process with a wall-time budget (:data:`SOLVE_TIME_BUDGET_S`).
When the solver cannot solve the equations, or runs out of time, the answer
is "no closed-form feedback found" (``exists`` False, ``unsolved`` True), not
a claim that no transformation exists. A single equation polynomial in a
single input ``w`` is solved by formula for its *real* branch: ``w**d = r``
gives the real root ``sign(r)*|r|**(1/d)`` for odd ``d`` (and ``+-r**(1/d)``,
real where ``r >= 0``, for even ``d``); a cubic gives its real root by
Cardano's formula where it has one real root and the largest of the three
(trigonometric form) where it has three; a quadratic is solved by SymPy (both
branches, real where the discriminant is >= 0); other polynomials of degree 4
and more are not solved in closed form. Solutions that contain the imaginary
unit are dropped (the generated C has no complex arithmetic).

Identities are decided symbolically (``simplify``); each is first evaluated at
seeded random points at 30 significant digits, so that a failing identity is
shown quickly and an identity that holds but that SymPy cannot simplify to 0
is reported as verified numerically (noted in the result).
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from flatrack.synthesis.model import Model

__all__ = ["Synthesis", "RowCheck", "synthesize", "is_identically_zero", "zero_set", "SOLVE_TIME_BUDGET_S",
           "call_with_budget"]

#: Wall-time budget of one call of the SymPy solver (``solve``, ``solveset``), s.
SOLVE_TIME_BUDGET_S = 10.0


@dataclass
class RowCheck:
    """One row of ``J f = g(M, rho)`` (chart mode) or one Lie derivative (flat-output mode).

    Attributes
    ----------
    index : int
        Row number (1-based) or Lie derivative order.
    label : str
        What the row is, e.g. ``"d(px)/dt"`` or ``"L_g^1 h"``.
    kind : {"structural", "input", "lie"}
        ``structural`` rows must hold identically; ``input`` rows determine
        ``rho``; ``lie`` rows must not depend on ``w``.
    lhs, rhs, residual : sympy.Expr
    holds : bool
    how : str
        ``"exact"``, ``"symbolic"`` or ``"numeric"``.
    """

    index: int
    label: str
    kind: str
    lhs: sp.Expr
    rhs: sp.Expr
    residual: sp.Expr
    holds: bool
    how: str = "symbolic"


@dataclass
class Synthesis:
    """Result of :func:`synthesize`.

    Attributes
    ----------
    model : Model
    exists : bool
        Whether a class C linearizing transformation was found for the chart
        (or the candidate flat output).
    reason : str or None
        Why not (names the failing equation), or None.
    unsolved : bool
        True when ``exists`` is False only because the equations for the input
        were not solved in closed form (the solver cannot, or ran out of its time
        budget): a transformation may still exist.
    mode : {"chart", "flat_output"}
    n, k : int
        ``T(n, k)``.
    chart : list of sympy.Expr or None
        ``M(x)``.
    jacobian : sympy.Matrix or None
        ``dM/dx`` (chart mode) or ``d(M^-1)/dy`` (flat-output mode).
    jacobian_of : str
    rows : list of RowCheck
    rho : list of sympy.Expr or None
        ``w = rho(x, u)``.
    rho_solutions : list of list of sympy.Expr
        Every solution found (``rho`` is the first).
    condition1_det : sympy.Expr or None
        ``det d rho/du`` (in measured coordinates when available).
    singular_set : str
        Where Condition 1 fails or the feedback is undefined.
    chart_singular_set : str
        Where the chart is not a local diffeomorphism.
    flat_output : list of sympy.Expr or None
        ``h(y)``.
    inverse : list of sympy.Expr or None
        ``M^-1(y)``.
    inverse_source : str or None
        ``"given"``, ``"first block and Lie derivatives"``, ``"solved"`` or
        ``"Lie derivatives of h"``.
    feedback : list of sympy.Expr or None
        ``w = d(y, u)``.
    notes : list of str
    seconds : float
        Wall time of the synthesis, s.
    """

    model: Model
    exists: bool = False
    reason: str | None = None
    unsolved: bool = False
    mode: str = "chart"
    n: int = 0
    k: int = 0
    chart: list | None = None
    jacobian: sp.Matrix | None = None
    jacobian_of: str = ""
    rows: list = field(default_factory=list)
    rho: list | None = None
    rho_solutions: list = field(default_factory=list)
    condition1_det: sp.Expr | None = None
    condition1_det_x: sp.Expr | None = None
    singular_set: str = ""
    chart_singular_set: str = ""
    flat_output: list | None = None
    inverse: list | None = None
    inverse_source: str | None = None
    feedback: list | None = None
    notes: list = field(default_factory=list)
    seconds: float = 0.0

    def fail(self, reason: str) -> "Synthesis":
        self.exists = False
        self.reason = reason
        return self

    def give_up(self, reason: str) -> "Synthesis":
        """No closed-form feedback was found (which does not mean none exists)."""
        self.exists = False
        self.unsolved = True
        self.reason = f"no closed-form feedback found: {reason}"
        return self


# ----------------------------------------------------------------------------- helpers


def _sample_point(symbols, rng) -> dict:
    point = {}
    for s in sorted(symbols, key=lambda s: s.name):
        mag = rng.uniform(0.3, 2.0)
        if s.is_positive or s.is_nonnegative:
            val = mag
        elif s.is_negative or s.is_nonpositive:
            val = -mag
        else:
            val = mag * rng.choice((-1.0, 1.0))
        point[s] = sp.Float(val, 30)
    return point


def _numeric_values(expr: sp.Expr, trials: int = 6, seed: int = 12345) -> list[tuple[complex, float]]:
    """``(value, scale)`` at seeded random points; ``scale`` is the largest term's magnitude."""
    rng = np.random.default_rng(seed)
    symbols = expr.free_symbols
    terms = sp.Add.make_args(sp.expand(expr)) if expr.is_Add else (expr,)
    values = []
    for _ in range(trials):
        point = _sample_point(symbols, rng)
        try:
            val = complex(sp.N(expr.xreplace(point), 30))
            scale = max(abs(complex(sp.N(t.xreplace(point), 30))) for t in terms)
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if all(np.isfinite(v) for v in (val.real, val.imag, scale)):
            values.append((val, scale))
    return values


def is_identically_zero(expr: sp.Expr) -> tuple[bool, str]:
    """Decide ``expr == 0`` identically.

    Returns
    -------
    (bool, str)
        The verdict and how it was reached: ``"exact"`` (already 0),
        ``"symbolic"`` (simplified to 0), ``"numeric"`` (0 to 1e-15 at every
        random point but not simplified to 0) or ``"counterexample"``.
    """
    expr = sp.sympify(expr)
    if expr == 0:
        return True, "exact"
    values = _numeric_values(expr)
    # 30-digit evaluation: round-off is ~1e-25 of the largest term, so 1e-15 of it separates
    # zero from non-zero safely.
    if any(abs(v) > 1e-15 * max(1.0, scale) for v, scale in values):
        return False, "counterexample"
    steps = [sp.cancel, lambda e: sp.cancel(sp.expand_trig(e))]
    if sp.count_ops(expr) <= 4 * SIMPLIFY_MAX_OPS:
        steps.append(sp.simplify)
    for step in steps:
        try:
            if step(sp.together(expr)) == 0:
                return True, "symbolic"
        except (sp.PolynomialError, TypeError, ValueError):
            continue
    if len(values) >= 3:
        return True, "numeric"
    return False, "undecided"


#: Above this operation count ``simplify`` is skipped (it can take minutes on large rational
#: expressions); ``cancel`` (functions as polynomial generators) is used alone.
SIMPLIFY_MAX_OPS = 80


def _simp(expr: sp.Expr) -> sp.Expr:
    """A simplified form: ``cancel`` first, then ``simplify`` if the expression is small."""
    expr = sp.sympify(expr)
    if not expr.free_symbols:
        return sp.nsimplify(expr) if expr.is_Float else expr
    try:
        best = sp.cancel(sp.together(expr))
    except (sp.PolynomialError, TypeError, ValueError):
        best = expr
    if sp.count_ops(best) <= SIMPLIFY_MAX_OPS:
        candidate = sp.simplify(best)
        # Reject rewrites into new functions (sin(2*q) from sin(q)*cos(q)): they spoil later cancels.
        if (sp.count_ops(candidate) <= sp.count_ops(best)
                and candidate.atoms(sp.Function) <= best.atoms(sp.Function)):
            best = candidate
    return best


def zero_set(expr: sp.Expr, constants=()) -> list[str]:
    """Conditions (text) where ``expr`` vanishes or is undefined.

    Factors the numerator and the denominator of ``expr``; each factor that
    contains a variable (a symbol not in ``constants``, the parameters) gives
    one ``"<factor> = 0"``. A sign assumption on a state (``u > 0``) does not
    hide its boundary ``u = 0``.
    """
    constants = set(constants)
    expr = sp.together(sp.sympify(expr))
    num, den = sp.fraction(expr)
    out = []
    for part, what in ((num, "zero"), (den, "undefined")):
        try:
            part = sp.factor(part)
        except (sp.PolynomialError, TypeError, ValueError):
            pass
        for fac in sp.Mul.make_args(part):
            base = fac.base if fac.is_Pow and fac.exp.is_positive else fac
            if fac.is_Pow and fac.exp.is_negative:
                base = fac.base
            # A sum of squares plus a constant never vanishes; a positive state (u > 0) is kept
            # because u = 0 is the boundary of the chart's domain.
            if base.free_symbols - constants and not (base.is_positive and not base.is_Symbol) \
                    and not _no_real_root(base):
                entry = f"{sp.sstr(base)} = 0"
                if entry not in out:
                    out.append(entry)
    return out


def _no_real_root(expr: sp.Expr) -> bool:
    """True if ``expr`` (in one variable) provably has no real root, e.g. ``3*cos(q) - 4``."""
    free = list(expr.free_symbols)
    if len(free) != 1:
        return False
    var = free[0]
    plain = sp.Symbol("_root_var", real=True)
    status, value = call_with_budget(_has_no_real_root, expr.xreplace({var: plain}), plain)
    return status == "ok" and value is True


def _has_no_real_root(expr: sp.Expr, var: sp.Symbol) -> bool:
    return sp.solveset(expr, var, sp.S.Reals) is sp.S.EmptySet


def _subs(exprs, mapping):
    return [sp.sympify(e).xreplace(mapping) for e in exprs]


def _jacobian(exprs, symbols) -> sp.Matrix:
    return sp.Matrix(exprs).jacobian(sp.Matrix(symbols))


class _NoClosedForm(Exception):
    """The equations for w were not solved in closed form (the message says why)."""


def _budget_child(conn, fn, args) -> None:  # pragma: no cover - runs in the forked worker
    try:
        result = ("ok", fn(*args))
    except Exception as exc:  # noqa: BLE001 - reported to the parent as text
        result = ("error", f"{type(exc).__name__}: {exc}")
    try:
        conn.send(result)
    except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be pickled
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    conn.close()


def call_with_budget(fn, *args, budget: float | None = None):
    """``fn(*args)`` in a forked worker process, stopped after ``budget`` s.

    Returns
    -------
    (status, value)
        ``("ok", result)``, ``("error", message)`` (the exception ``fn`` raised, as text) or
        ``("timeout", None)``. Without the ``fork`` start method (not POSIX), or where this
        process may not start children (a daemonic worker), ``fn`` runs in this process,
        without a time limit.
    """
    budget = SOLVE_TIME_BUDGET_S if budget is None else budget
    try:
        ctx = multiprocessing.get_context("fork")
    except ValueError:
        ctx = None
    proc = None
    if ctx is not None:
        recv, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_budget_child, args=(send, fn, args), daemon=True)
        try:
            proc.start()
        except (AssertionError, OSError):
            # A daemonic process (e.g. a sweep worker) may not have children, or fork failed.
            recv.close()
            send.close()
            proc = None
    if proc is None:
        try:
            return "ok", fn(*args)
        except Exception as exc:  # noqa: BLE001
            return "error", f"{type(exc).__name__}: {exc}"
    send.close()
    try:
        if recv.poll(budget):
            try:
                return recv.recv()
            except (EOFError, OSError):
                return "error", "the solver process ended without an answer"
        return "timeout", None
    finally:
        recv.close()
        if proc.is_alive():
            proc.kill()
        proc.join()


def _solve_dict(eqs, unknowns):
    return sp.solve(list(eqs), list(unknowns), dict=True)


def _budgeted_solve(eqs, unknowns) -> tuple[str, object]:
    """``sympy.solve(..., dict=True)`` within the budget: ``(status, value)`` of :func:`call_with_budget`."""
    return call_with_budget(_solve_dict, list(eqs), list(unknowns))


def _budgeted_solutions(eqs, unknowns) -> list[dict]:
    """Like :func:`_budgeted_solve`, but an empty list when the solver fails or times out."""
    status, value = _budgeted_solve(eqs, unknowns)
    return value if status == "ok" else []


def _real_nth_root(r: sp.Expr, n: int) -> sp.Expr:
    """The real n-th root of r for odd n (sign(r) |r|^(1/n)), defined for every real r."""
    return sp.sign(r) * sp.Abs(r) ** sp.Rational(1, n)


def _cubic_real_root(a, b, c, d) -> sp.Expr:
    """A real root of ``a w^3 + b w^2 + c w + d`` (a != 0), real-valued everywhere.

    With ``w = s - b/(3a)``, ``s^3 + p s + q = 0`` and ``D = q^2/4 + p^3/27``: where ``D >= 0``
    (one real root) Cardano's formula with real cube roots; where ``D < 0`` (three real roots,
    ``p < 0``) the largest, ``2 sqrt(-p/3) cos(phi/3)`` with ``phi = atan2(sqrt(-D), -q/2)``. The
    square roots are of ``|D|`` and ``|p|``, equal to ``D`` and ``-p`` on their branch, so no
    intermediate is complex. When ``p >= 0`` is known, ``D >= 0`` everywhere and only Cardano's
    formula is used.
    """
    p = _simp((3 * a * c - b ** 2) / (3 * a ** 2))
    q = _simp((2 * b ** 3 - 9 * a * b * c + 27 * a ** 2 * d) / (27 * a ** 3))
    shift = _simp(-b / (3 * a))
    disc = _simp(q ** 2 / 4 + p ** 3 / 27)
    root_disc = sp.sqrt(sp.Abs(disc))
    cardano = _real_nth_root(-q / 2 + root_disc, 3) + _real_nth_root(-q / 2 - root_disc, 3) + shift
    if p.is_nonnegative or (p.is_number and p >= 0):
        return cardano
    trig = 2 * sp.sqrt(sp.Abs(p) / 3) * sp.cos(sp.atan2(root_disc, -q / 2) / 3) + shift
    return sp.Piecewise((cardano, disc >= 0), (trig, True))


def _polynomial_in(eq: sp.Expr, w: sp.Symbol) -> sp.Poly | None:
    """The numerator of ``eq`` as a polynomial in ``w`` (coefficients free of w), or None."""
    num, _ = sp.fraction(sp.together(eq))
    try:
        poly = sp.Poly(sp.expand(num), w)
    except (sp.PolynomialError, sp.GeneratorsNeeded, ValueError, TypeError):
        return None
    if any(c.has(w) for c in poly.all_coeffs()):
        return None
    return poly


def _solve_polynomial(poly: sp.Poly, w: sp.Symbol, text: str) -> tuple[list[sp.Expr], str] | None:
    """Real-branch formulas for one polynomial equation in one input; None for degree <= 2."""
    deg = poly.degree()
    if deg <= 2:
        return None
    coeffs = [_simp(c) for c in poly.all_coeffs()]
    if all(c == 0 for c in coeffs[1:-1]):
        r = _simp(-coeffs[-1] / coeffs[0])
        if deg % 2:
            return [_real_nth_root(r, deg)], f"w**{deg} = r: the real root sign(r)*|r|**(1/{deg})"
        root = r ** sp.Rational(1, deg)
        return [root, -root], f"w**{deg} = r: the real roots +-r**(1/{deg}) (real where r >= 0)"
    if deg == 3:
        return [_cubic_real_root(*coeffs)], ("cubic in w: the real root (Cardano's formula; where three "
                                             "real roots exist, the largest)")
    parity = "it has a real root for every state and input, but " if deg % 2 else ""
    raise _NoClosedForm(f"{text} is a polynomial of degree {deg} in {w.name}; {parity}real roots of "
                        "polynomials of degree 4 and more are not synthesized in closed form")


def _solve_for(eqs, unknowns, inputs=()) -> tuple[list[list[sp.Expr]], str, sp.Expr | None]:
    """All (real-branch) solutions of ``eqs = 0`` for ``unknowns``; linear systems by elimination.

    The third element is, for a single polynomial equation ``P(w, u) = 0`` solved by formula,
    ``det d rho/du = -P_u / P_w`` (implicit function theorem) as an expression in ``w`` (to be
    read at ``w = rho``), else None: differentiating the root formulas gives unreadable results.

    Raises
    ------
    _NoClosedForm
        When the solver cannot solve the equations or runs out of its time budget.
    """
    eq_vec = sp.Matrix(eqs)
    a = eq_vec.jacobian(sp.Matrix(unknowns))
    if not a.has(*unknowns) and a.shape[0] == a.shape[1]:
        det = _simp(a.det())
        if not is_identically_zero(det)[0]:
            b0 = eq_vec.xreplace({w: 0 for w in unknowns})
            sol = a.LUsolve(-b0)
            return [[_simp(s) for s in sol]], "linear in w: unique solution", None
    text = "; ".join(f"{sp.sstr(e)} = 0" for e in eqs)
    names = ", ".join(w.name for w in unknowns)
    if len(eqs) == 1 and len(unknowns) == 1:
        poly = _polynomial_in(eqs[0], unknowns[0])
        formula = None if poly is None else _solve_polynomial(poly, unknowns[0], text)
        if formula is not None:
            sols, how = formula
            implicit = None
            if len(inputs) == 1:
                num = poly.as_expr()
                implicit = _simp(-sp.diff(num, inputs[0]) / sp.diff(num, unknowns[0]))
            return [[s] for s in sols], how, implicit
    # SymPy's solve is complete for linear systems only: an empty answer for a nonlinear system
    # (even a polynomial one) is not a proof that no solution exists.
    linear = not a.has(*unknowns)
    status, sols = _budgeted_solve(eqs, unknowns)
    if status == "timeout":
        raise _NoClosedForm(f"the solver did not solve {text} for {names} within its time budget of "
                            f"{SOLVE_TIME_BUDGET_S:g} s")
    if status == "error":
        raise _NoClosedForm(f"the solver cannot solve {text} for {names} ({sols})")
    full, complex_ = [], 0
    for s in sols:
        if all(w in s for w in unknowns):
            candidate = [_simp(s[w]) for w in unknowns]
            if any(e.has(sp.I) for e in candidate):
                complex_ += 1
                continue
            full.append(candidate)
    if sols and not full and complex_:
        raise _NoClosedForm(f"the {complex_} solution(s) of {text} that SymPy found are complex (contain I)")
    if sols and not full:
        return [], "the equations leave some of w undetermined", None
    if not full and not linear:
        raise _NoClosedForm(f"the solver found no solution of {text} for {names}")
    note = f"; {complex_} complex solution(s) dropped" if complex_ else ""
    return full, f"{len(full)} solution(s){note}", None


def _has_function(exprs) -> bool:
    return any(sp.sympify(e).atoms(sp.Function) for e in exprs)


def _lie_chain(h, y, g, w, count):
    """``[h, L_g h, ..., L_g^(count-1) h]`` and the first order that involves ``w`` (or None)."""
    blocks = [[sp.sympify(e) for e in h]]
    for j in range(1, count):
        nxt = [_simp((sp.Matrix([e]).jacobian(sp.Matrix(y)) * sp.Matrix(g))[0]) for e in blocks[-1]]
        if any(e.has(*w) for e in nxt):
            return blocks, j, nxt
        blocks.append(nxt)
    return blocks, None, None


def _verify_left_inverse(inverse, chart, x, y) -> tuple[bool, str]:
    """``M^-1(M(x)) == x`` component-wise."""
    back = _subs(inverse, dict(zip(y, chart)))
    hows = []
    for xi, bi in zip(x, back):
        ok, how = is_identically_zero(bi - xi)
        if not ok:
            return False, how
        hows.append(how)
    return True, "numeric" if "numeric" in hows else "symbolic"


# ----------------------------------------------------------------------------- procedure


def synthesize(model: Model) -> Synthesis:
    """Run the synthesis procedure for a model (see the module docstring).

    Parameters
    ----------
    model : Model
        From :func:`flatrack.synthesis.load_model`.

    Returns
    -------
    Synthesis
        ``exists`` False with ``reason`` when no class C transformation exists
        for the given chart (or the candidate flat output does not work).
    """
    start = time.perf_counter()
    res = Synthesis(model=model, mode=model.mode, n=model.n, k=model.k or 0)
    m = len(model.states)
    if model.k is None:
        res.fail(f"T(n, k) needs the linear states in k blocks of n = {model.n}; "
                 f"{len(model.linear_states)} states do not split")
    elif len(model.inputs) != model.n:
        res.fail(f"system B has {len(model.inputs)} inputs and T(n, k) has {model.n}: rho(x, .) cannot be "
                 "invertible between spaces of different dimension")
    elif len(model.linear_states) != m:
        res.fail(f"system B has {m} states and T({model.n}, {model.k}) has {len(model.linear_states)}: "
                 "no diffeomorphism between them")
    elif model.mode == "chart":
        _chart_mode(model, res)
    else:
        _flat_mode(model, res)
    res.seconds = time.perf_counter() - start
    return res


def _chart_mode(model: Model, res: Synthesis) -> None:
    """Given the chart M: the structural rows of J f = g(M(x), w), rho from the input rows, Condition 1,
    then (with M^-1) the flat output and the feedback in measured coordinates."""
    x, u, y = model.linear_states, model.linear_inputs, model.states
    chart = [sp.sympify(e) for e in model.chart]
    res.chart = chart
    jac = _jacobian(chart, x).applyfunc(_simp)
    res.jacobian, res.jacobian_of = jac, "M: J = dM/dx (rows: states of B, columns: states of T(n, k))"
    det_j = _simp(jac.det())
    if is_identically_zero(det_j)[0]:
        res.fail("the chart Jacobian det(dM/dx) is identically 0: M is not a local diffeomorphism")
        return
    res.chart_singular_set = "; ".join(zero_set(det_j, list(model.symbolic_params) + list(model.params))) or "none"
    f = list(x[model.n:]) + list(u)
    lhs = [_simp(e) for e in (jac * sp.Matrix(f))]
    on_chart = dict(zip(y, chart))
    rhs = [_simp(sp.sympify(gi).xreplace(on_chart)) for gi in model.dynamics]
    input_rows = _structural_rows(model, res, lhs, rhs)
    if input_rows is None:
        return
    solved = _solve_rho(model, res, lhs, rhs, input_rows)
    if solved is None:
        return
    rho, implicit = solved
    det_x = implicit if implicit is not None else _simp(_jacobian(rho, u).det())
    res.condition1_det_x = det_x
    if is_identically_zero(det_x)[0]:
        res.fail("Condition 1 fails: det(d rho/du) is identically 0, rho(x, .) is not invertible")
        return
    res.exists = True
    _measured_feedback(model, res, chart, rho, implicit, det_x)


def _structural_rows(model: Model, res: Synthesis, lhs: list, rhs: list) -> list[int] | None:
    """Check the rows of J f = g(M(x)) free of w identically; the indices of the rows with w, or None on failure."""
    failures = []
    input_rows = []
    for i, (li, ri, yi) in enumerate(zip(lhs, rhs, model.states), start=1):
        label = f"d({yi.name})/dt"
        if ri.has(*model.inputs):
            input_rows.append(i - 1)
            continue
        residual = _simp(li - ri)
        ok, how = is_identically_zero(residual)
        res.rows.append(RowCheck(i, label, "structural", li, ri, residual, ok, how))
        if not ok:
            failures.append(f"equation {i} ({label}): J f = {sp.sstr(li)} but g(M(x)) = {sp.sstr(ri)}, "
                            f"residual {sp.sstr(residual)} is not identically 0")
    if failures:
        res.fail("; ".join(failures))
        return None
    if not input_rows:
        res.fail("no row of g(y, w) involves the input w: nothing determines rho")
        return None
    return input_rows


def _solve_rho(model: Model, res: Synthesis, lhs: list, rhs: list, input_rows: list[int]):
    """Solve the input rows for w = rho(x, u) and verify the solutions; ``(rho, implicit det or None)`` or None."""
    w, y = model.inputs, model.states
    eqs = [lhs[i] - rhs[i] for i in input_rows]
    rows_text = ", ".join(str(i + 1) for i in input_rows)

    def unsolved() -> None:
        for i in input_rows:
            res.rows.append(RowCheck(i + 1, f"d({y[i].name})/dt", "input", lhs[i], rhs[i],
                                     sp.sympify(lhs[i] - rhs[i]), False, "unsolved"))

    try:
        solutions, how, implicit = _solve_for(eqs, w, model.linear_inputs)
    except _NoClosedForm as exc:
        res.give_up(f"equations {rows_text} (J f = g(M(x), w)): {exc}")
        unsolved()
        return None
    if not solutions:
        res.fail(f"equations {rows_text} (J f = g(M(x), w)) have no solution for "
                 f"w = ({', '.join(s.name for s in w)}): {how}")
        unsolved()
        return None
    verified = []
    for sol in solutions:
        subs = dict(zip(w, sol))
        checks = [is_identically_zero(_simp(e.xreplace(subs))) for e in eqs]
        if all(ok for ok, _ in checks):
            verified.append((sol, checks))
    if not verified:
        res.fail(f"the solutions of equations {rows_text} for w do not satisfy them identically")
        return None
    res.rho_solutions = [sol for sol, _ in verified]
    rho, checks = verified[0]
    for i, (ok, how_) in zip(input_rows, checks):
        res.rows.append(RowCheck(i + 1, f"d({y[i].name})/dt", "input", lhs[i],
                                 rhs[i].xreplace(dict(zip(w, rho))), sp.Integer(0), ok, how_))
    res.rows.sort(key=lambda r: r.index)
    if len(verified) > 1:
        res.notes.append(f"{len(verified)} solutions for rho; the first is used, all are listed")
    res.rho = rho
    if implicit is not None:
        res.notes.append(f"w solves a polynomial equation P = 0 ({how}); Condition 1 is "
                         f"det d rho/du = -P_u/P_w read at w = rho (implicit function theorem)")
    return rho, implicit


def _measured_feedback(model: Model, res: Synthesis, chart: list, rho, implicit, det_x) -> None:
    """With M^-1 (given or found): the flat output, the feedback in measured coordinates, Condition 1 there."""
    inverse, source = _chart_inverse(model, res, chart)
    if inverse is None:
        res.notes.append("M^-1 was not found in closed form; give it as [linear] inverse to get the "
                         "flat output and the feedback in measured coordinates")
        res.condition1_det = det_x
        res.singular_set = _singular_text(det_x, "x", model)
        return
    res.inverse, res.inverse_source = inverse, source
    res.flat_output = inverse[:model.n]
    to_x = dict(zip(model.linear_states, inverse))
    res.feedback = [_simp(e.xreplace(to_x)) for e in rho]
    if implicit is not None:
        res.condition1_det = _simp(implicit.xreplace(to_x))
    else:
        res.condition1_det = _simp(_jacobian(res.feedback, model.linear_inputs).det())
    res.singular_set = _singular_text(res.condition1_det, "y", model)


def _singular_text(det: sp.Expr, coords: str, model: Model) -> str:
    conds = zero_set(det, list(model.symbolic_params) + list(model.params))
    where = "measured coordinates y" if coords == "y" else "coordinates x of T(n, k)"
    if det.has(*model.inputs):
        where += f", read at {', '.join(w.name for w in model.inputs)} = rho"
    if not conds:
        return f"none found (det d rho/du = {sp.sstr(det)}, in {where})"
    return (f"{' or '.join(conds)} (det d rho/du = {sp.sstr(det)} in {where}: Condition 1 fails "
            f"or the feedback is undefined there)")


def _chart_inverse(model: Model, res: Synthesis, chart) -> tuple[list | None, str | None]:
    n, k = model.n, model.k
    x, y, w = model.linear_states, model.states, model.inputs
    if model.inverse is not None:
        ok, how = _verify_left_inverse(model.inverse, chart, x, y)
        if not ok:
            from flatrack.errors import ScenarioError

            raise ScenarioError(model.source, "linear.inverse", "is not the inverse of the chart "
                                "(M^-1(M(x)) differs from x)")
        if how == "numeric":
            res.notes.append("M^-1(M(x)) = x verified numerically at random points")
        return [sp.sympify(e) for e in model.inverse], "given"
    x1 = set(x[:n])
    rows = [i for i, mi in enumerate(chart) if mi.free_symbols & set(x) and mi.free_symbols & set(x) <= x1]
    candidates = []
    if len(rows) >= n:
        try:
            sols = _budgeted_solutions([chart[i] - y[i] for i in rows], list(x[:n]))
        except (NotImplementedError, ValueError, TypeError):
            sols = []
        for sol in sols:
            if all(xi in sol for xi in x[:n]):
                h = [_simp(sol[xi]) for xi in x[:n]]
                blocks, bad, _ = _lie_chain(h, y, model.dynamics, w, k)
                if bad is None:
                    candidates.append(([e for b in blocks for e in b], "first block and Lie derivatives"))
    if not candidates and not _has_function(chart):
        try:
            sols = _budgeted_solutions([c - yi for c, yi in zip(chart, y)], list(x))
        except (NotImplementedError, ValueError, TypeError):
            sols = []
        for sol in sols:
            if all(xi in sol for xi in x):
                candidates.append(([_simp(sol[xi]) for xi in x], "solved"))
    for inverse, source in candidates:
        ok, how = _verify_left_inverse(inverse, chart, x, y)
        if ok:
            if how == "numeric":
                res.notes.append("M^-1(M(x)) = x verified numerically at random points")
            return inverse, source
    return None, None


def _flat_mode(model: Model, res: Synthesis) -> None:
    n, k = model.n, model.k
    x, u, y, w = model.linear_states, model.linear_inputs, model.states, model.inputs
    h = [sp.sympify(e) for e in model.flat_output]
    res.flat_output = h
    if any(e.has(*w) for e in h):
        res.fail("the candidate flat output depends on the input w; a flat output of type A "
                 "depends on the state only")
        return
    blocks, bad, bad_exprs = _lie_chain(h, y, model.dynamics, w, k)
    for j, block in enumerate(blocks[1:], start=1):
        for i, e in enumerate(block):
            res.rows.append(RowCheck(j, f"L_g^{j} h_{i + 1}", "lie", e, e, sp.Integer(0), True, "exact"))
    if bad is not None:
        dep = [f"L_g^{bad} h_{i + 1} = {sp.sstr(e)}" for i, e in enumerate(bad_exprs) if e.has(*w)]
        for i, e in enumerate(bad_exprs):
            res.rows.append(RowCheck(bad, f"L_g^{bad} h_{i + 1}", "lie", e, e, e, not e.has(*w), "exact"))
        res.fail(f"{'; '.join(dep)} depends on the input w at order {bad} < k = {k}: h is not a flat "
                 f"output for T({n}, {k})")
        return
    inverse = [e for b in blocks for e in b]
    jac = _jacobian(inverse, y).applyfunc(_simp)
    res.jacobian, res.jacobian_of = jac, "M^-1: d(M^-1)/dy (rows: states of T(n, k), columns: states of B)"
    det_j = _simp(jac.det())
    if is_identically_zero(det_j)[0]:
        res.fail("M^-1 = (h, L_g h, ..., L_g^(k-1) h) is not invertible: its Jacobian determinant is "
                 "identically 0")
        return
    res.chart_singular_set = "; ".join(zero_set(det_j, list(model.symbolic_params) + list(model.params))) or "none"
    top = [_simp((sp.Matrix([e]).jacobian(sp.Matrix(y)) * sp.Matrix(model.dynamics))[0]) for e in blocks[-1]]
    for i, e in enumerate(top):
        res.rows.append(RowCheck(k, f"L_g^{k} h_{i + 1}", "input", e, u[i], e - u[i], True, "exact"))
    if not any(e.has(*w) for e in top):
        res.fail(f"L_g^{k} h does not depend on the input w: nothing determines the feedback")
        return
    try:
        solutions, how, implicit = _solve_for([e - ui for e, ui in zip(top, u)], w, u)
    except _NoClosedForm as exc:
        res.give_up(f"L_g^{k} h (y, w) = u: {exc}")
        return
    if not solutions:
        res.fail(f"L_g^{k} h (y, w) = u has no solution for w: {how}")
        return
    res.rho_solutions = solutions
    if len(solutions) > 1:
        res.notes.append(f"{len(solutions)} solutions for the feedback; the first is used, all are listed")
    res.feedback = solutions[0]
    if implicit is not None:
        res.notes.append(f"w solves a polynomial equation P = 0 ({how}); Condition 1 is "
                         f"det d rho/du = -P_u/P_w read at w = rho (implicit function theorem)")
        det = implicit
    else:
        det = _simp(_jacobian(res.feedback, u).det())
    res.condition1_det = det
    if is_identically_zero(det)[0]:
        res.fail("Condition 1 fails: det(d d/du) is identically 0")
        return
    res.exists = True
    res.inverse, res.inverse_source = inverse, "Lie derivatives of h"
    res.singular_set = _singular_text(det, "y", model)
    # The chart M = (M^-1)^-1 (and with it rho in x) only where SymPy can solve it algebraically.
    if not _has_function(inverse):
        try:
            sols = _budgeted_solutions([e - xi for e, xi in zip(inverse, x)], list(y))
        except (NotImplementedError, ValueError, TypeError):
            sols = []
        for sol in sols:
            if all(yi in sol for yi in y):
                chart = [_simp(sol[yi]) for yi in y]
                if _verify_left_inverse(inverse, chart, x, y)[0]:
                    res.chart = chart
                    res.rho = [_simp(e.xreplace(dict(zip(y, chart)))) for e in res.feedback]
                    res.condition1_det_x = (_simp(implicit.xreplace(dict(zip(y, chart)))) if implicit is not None
                                            else _simp(_jacobian(res.rho, u).det()))
                    break
    if res.rho is None:
        res.notes.append("the chart M = (M^-1)^-1 has no closed form found here; rho(x, u) = d(M(x), u) "
                         "is given in measured coordinates only")
