"""Reference trajectories: exact derivatives, vectorisation, splines, CSV and safe expressions.

Finite-difference check: the k-th derivative returned by a trajectory is
compared with the fourth-order central difference of its (k-1)-th derivative,
``(-f(t+2h) + 8 f(t+h) - 8 f(t-h) + f(t-2h)) / (12 h)`` with ``h = 1e-3`` s.
Its truncation error is ``h^4/30 |f^(k+4)|`` (about 1e-13 relative for the
smooth references, 2e-8 for the sharp-cornered superellipse n = 16, whose
high derivatives are ~1e3 times its low ones) and its rounding error about
``eps |f| / h`` = 1e-13 relative, so a relative tolerance of 1e-6 (of the
largest magnitude of that derivative on the grid) leaves two orders of margin
over the worst case and is still far below any real mistake (a wrong factor or
sign is an O(1) relative error). The plain second-order stencil with
h = 1e-4 reaches 9e-7 on the superellipse, too close to 1e-6 to be a robust
test, which is why the fourth-order one is used.
"""

from __future__ import annotations

import ast
import inspect
import math

import numpy as np
import pytest

from flatrack import ExpressionError, FlatrackError
from flatrack.io import expressions
from flatrack.core import trajectories as tr
from flatrack.io import references as refs
from flatrack.io.expressions import FUNCTIONS, parse_expression

from conftest import CUBIC_X, CUBIC_Y, trajectory_of_kind

FD_STEP = 1e-3
FD_RTOL = 1e-6


def fd_check(traj: tr.Trajectory, t: np.ndarray, max_order: int = 3) -> None:
    """Assert each derivative 1..max_order matches the 4th-order central difference of the one below."""
    exact = traj.derivatives(t, max_order)
    h = FD_STEP
    shifted = {k: traj.derivatives(t + k * h, max_order) for k in (-2, -1, 1, 2)}
    for order in range(1, max_order + 1):
        fd = (-shifted[2][order - 1] + 8 * shifted[1][order - 1]
              - 8 * shifted[-1][order - 1] + shifted[-2][order - 1]) / (12 * h)
        scale = max(np.max(np.abs(exact[order])), 1e-12)
        worst = np.max(np.abs(fd - exact[order])) / scale
        assert worst < FD_RTOL, f"{traj.name}: derivative {order} off by {worst:.3g} (relative)"


ANALYTIC_KINDS = ["polynomial", "circle", "sinusoid", "figure_eight", "superellipse"]
# Grid avoids nothing special for the analytic kinds; 97 points over two periods of most.
ANALYTIC_GRID = np.linspace(0.05, 19.93, 97)


@pytest.mark.parametrize("kind", ANALYTIC_KINDS)
def test_analytic_derivatives_match_finite_differences(kind):
    fd_check(trajectory_of_kind(kind), ANALYTIC_GRID)


def test_superellipse_non_even_exponent_uses_abs_and_is_differentiable_off_the_axes():
    traj = tr.superellipse(radius=1.5, period=8.0, exponent=4.5, center=(0.5, -1.0))
    # |cos|^4.5 is not analytic where cos = 0 (t = 2, 6 s) nor |sin|^4.5 where sin = 0
    # (t = 0, 4, 8 s); stay 0.1 s away from those.
    t = np.concatenate([np.linspace(0.1, 1.9, 10), np.linspace(2.1, 3.9, 10), np.linspace(4.1, 5.9, 10)])
    fd_check(traj, t)
    # On the axes the radius is exactly R.
    p = traj.position(np.array([0.0, 2.0, 4.0]))
    np.testing.assert_allclose(np.hypot(p[0] - 0.5, p[1] + 1.0), 1.5, rtol=1e-12)


def test_paper_reference_shapes():
    # Case 1 sinusoid: x = t, y = sin(0.5 t).
    t = np.linspace(0, 20, 41)
    p = tr.sinusoid(speed=1.0, amplitude=1.0, omega=0.5).position(t)
    np.testing.assert_allclose(p[0], t, atol=1e-14)
    np.testing.assert_allclose(p[1], np.sin(0.5 * t), atol=1e-14)
    # Case 2 figure eight: x = 2 cos(w t), y = sin(2 w t), w = 2 pi / 20.
    w = 2 * np.pi / 20
    p = tr.figure_eight().position(t)
    np.testing.assert_allclose(p[0], 2 * np.cos(w * t), atol=1e-14)
    np.testing.assert_allclose(p[1], np.sin(2 * w * t), atol=1e-14)
    # Case 3 rounded rectangle: polar radius R (cos^16 + sin^16)^(-1/16), angle w t.
    w = 2 * np.pi / 10
    p = tr.superellipse(radius=2.0, period=10.0, exponent=16).position(t)
    r = 2.0 * (np.cos(w * t) ** 16 + np.sin(w * t) ** 16) ** (-1 / 16)
    np.testing.assert_allclose(p[0], r * np.cos(w * t), atol=1e-13)
    np.testing.assert_allclose(p[1], r * np.sin(w * t), atol=1e-13)
    # Case 4 cubic polynomial, ascending powers.
    p = tr.polynomial(CUBIC_X, CUBIC_Y).position(t)
    np.testing.assert_allclose(p[0], 3.75e-4 * t ** 3 - 1.125e-2 * t ** 2 + 0.15 * t, atol=1e-13)
    np.testing.assert_allclose(p[1], -3e-4 * t ** 3 + 9e-3 * t ** 2, atol=1e-13)


@pytest.mark.parametrize("speed", [5.0, -5.0])
def test_circle_radius_speed_direction_and_phase(speed):
    traj = tr.circle(center=(1.0, 4.0), radius=5.0, speed=speed, phase=-np.pi / 2)
    t = np.linspace(0, 10, 51)
    p, dp, ddp = traj.derivatives(t, 2)
    np.testing.assert_allclose(np.hypot(p[0] - 1.0, p[1] - 4.0), 5.0, rtol=1e-13)
    np.testing.assert_allclose(np.hypot(*dp), abs(speed), rtol=1e-13)
    # Centripetal acceleration v^2 / R pointing to the centre.
    np.testing.assert_allclose(np.hypot(*ddp), speed ** 2 / 5.0, rtol=1e-12)
    # Phase -pi/2: start straight below the centre, at (1, -1).
    np.testing.assert_allclose(p[:, 0], [1.0, -1.0], atol=1e-13)
    # Angular momentum sign: positive speed is counter-clockwise.
    cross = (p[0] - 1.0) * dp[1] - (p[1] - 4.0) * dp[0]
    assert np.all(np.sign(cross) == np.sign(speed))


def test_polynomial_high_degree_and_derivatives_beyond_degree():
    traj = tr.polynomial([1.0, -2.0, 0.5, 0.25, -0.125, 0.0625], [3.0])
    fd_check(traj, np.linspace(-2, 2, 41))
    d = traj.derivatives(np.array([0.0, 1.0]), 3)
    np.testing.assert_array_equal(d[:, 1], [[3.0, 3.0], [0, 0], [0, 0], [0, 0]])
    np.testing.assert_allclose(d[3, 0, 0], 6 * 0.25)  # x''' (0) = 3! * c3


# ----------------------------------------------------------------------------- vectorisation


def all_kinds(tmp_path) -> dict[str, tr.Trajectory]:
    csv_path = tmp_path / "ref.csv"
    ts = np.linspace(0, 10, 101)
    csv_path.write_text("t,x,y\n" + "".join(f"{float(a)!r},{math.cos(a)!r},{math.sin(2 * a)!r}\n" for a in ts))
    kinds = {k: trajectory_of_kind(k) for k in ANALYTIC_KINDS}
    kinds["waypoints"] = tr.waypoints([[0, 0], [1, 1], [2, 0], [3, -1], [4, 0]], times=[0, 2, 4, 7, 10])
    kinds["expression"] = refs.expression("2*cos(2*pi*t/20)", "sin(4*pi*t/20)")
    kinds["csv"] = refs.from_csv(csv_path)
    return kinds


def test_every_kind_vectorised_equals_scalar(tmp_path):
    t = np.array([[0.3, 1.7, 2.9], [4.4, 6.1, 9.6]])
    for name, traj in all_kinds(tmp_path).items():
        vec = traj.derivatives(t, 3)
        assert vec.shape == (4, 2, 2, 3), name
        for idx in np.ndindex(t.shape):
            scalar = traj.derivatives(float(t[idx]), 3)
            assert scalar.shape == (4, 2), name
            np.testing.assert_allclose(vec[(..., *idx)], scalar, rtol=1e-14, atol=1e-14, err_msg=name)
        for order in range(3):
            assert traj.derivatives(t, order).shape == (order + 1, 2, 2, 3)
        np.testing.assert_array_equal(traj.position(t), vec[0])
        np.testing.assert_array_equal(traj.velocity(t), vec[1])
        np.testing.assert_array_equal(traj.acceleration(t), vec[2])


def test_every_kind_finite_differences_including_data_kinds(tmp_path):
    # Spline kinds are piecewise cubic: the stencil must not straddle a knot (the third
    # derivative jumps there), so sample mid-segment; knots are at multiples of 0.1 s (csv)
    # and at 0, 2, 4, 7, 10 s (waypoints).
    mid = np.arange(0.05, 9.9, 0.1) + 1e-9
    for name, traj in all_kinds(tmp_path).items():
        fd_check(traj, mid if name in ("csv", "waypoints") else ANALYTIC_GRID[:50])


def test_derivative_order_out_of_range_is_rejected(cubic):
    with pytest.raises(ValueError, match="order 4"):
        cubic.derivatives(1.0, 4)
    with pytest.raises(ValueError):
        cubic.derivatives(1.0, -1)


# ----------------------------------------------------------------------------- waypoints


POINTS = [[0.0, 0.0], [1.0, 2.0], [3.0, 2.5], [4.0, 0.0], [2.0, -1.0]]


def segment_values(traj: tr.PiecewisePolynomialTrajectory):
    """Exact value and derivatives 0..3 of each segment at its left and right ends, from the coefficients."""
    c = traj.coeffs  # (4, K, 2), highest power first
    h = np.diff(traj.breaks)[:, None]
    c3, c2, c1, c0 = c
    left = np.stack([c0, c1, 2 * c2, 6 * c3])
    right = np.stack([c3 * h ** 3 + c2 * h ** 2 + c1 * h + c0, 3 * c3 * h ** 2 + 2 * c2 * h + c1,
                      6 * c3 * h + 2 * c2, 6 * c3])
    return left, right


@pytest.mark.parametrize("boundary", ["natural", "clamped", "not-a-knot"])
def test_waypoints_through_given_times_are_c2(boundary):
    times = [0.0, 1.5, 4.0, 5.0, 8.0]
    traj = tr.waypoints(POINTS, times=times, boundary=boundary)
    assert traj.t_span == (0.0, 8.0)
    np.testing.assert_allclose(traj.position(np.array(times)).T, POINTS, atol=1e-12)
    left, right = segment_values(traj)
    # C2: value, first and second derivative agree across every interior knot (exact
    # polynomial arithmetic, so only rounding: 1e-9 relative to their size).
    scale = np.max(np.abs(left[:3]), axis=(1, 2), keepdims=True) + 1.0
    jumps = np.abs(right[:3, :-1] - left[:3, 1:]) / scale
    assert np.max(jumps) < 1e-9
    if boundary == "natural":
        # Zero curvature at both ends.
        np.testing.assert_allclose(traj.derivatives(np.array([0.0, 8.0]), 2)[2], 0.0, atol=1e-12)
    elif boundary == "clamped":
        # Rest to rest.
        np.testing.assert_allclose(traj.derivatives(np.array([0.0, 8.0]), 1)[1], 0.0, atol=1e-12)
    else:
        # Not-a-knot: the third derivative is continuous at the second and second-last knots.
        np.testing.assert_allclose(right[3, 0], left[3, 1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(right[3, -2], left[3, -1], rtol=1e-9, atol=1e-9)
    if boundary != "not-a-knot":
        # The third derivative does jump somewhere: the continuity check above is not vacuous.
        assert np.max(np.abs(right[3, :-1] - left[3, 1:])) > 1e-3


def test_waypoints_by_speed_use_chord_lengths():
    speed = 0.8
    traj = tr.waypoints(POINTS, speed=speed)
    chord = np.hypot(*np.diff(np.asarray(POINTS), axis=0).T)
    times = np.concatenate([[0.0], np.cumsum(chord) / speed])
    np.testing.assert_allclose(traj.breaks, times, rtol=1e-14)
    np.testing.assert_allclose(traj.position(times).T, POINTS, atol=1e-12)
    assert traj.t_span == pytest.approx((0.0, times[-1]))


@pytest.mark.parametrize("kwargs, match", [
    ({"points": [[0, 0]], "times": [0]}, "at least two"),
    ({"points": [[0, 0, 0], [1, 1, 1]], "times": [0, 1]}, "at least two"),
    ({"points": POINTS}, "exactly one"),
    ({"points": POINTS, "times": [0, 1, 2, 3, 4], "speed": 1.0}, "exactly one"),
    ({"points": POINTS, "times": [0, 1, 1, 3, 4]}, "strictly increasing"),
    ({"points": POINTS, "times": [0, 1, 2]}, "one time per point"),
    ({"points": POINTS, "speed": 0.0}, "speed must be > 0"),
    ({"points": [[0, 0], [0, 0], [1, 1]], "speed": 1.0}, "must differ"),
    ({"points": POINTS, "speed": 1.0, "boundary": "periodic"}, "boundary"),
])
def test_waypoints_reject_bad_input(kwargs, match):
    with pytest.raises(FlatrackError, match=match):
        tr.waypoints(**kwargs)


# ----------------------------------------------------------------------------- csv


def test_csv_reference_interpolates_samples(tmp_path):
    ts = np.linspace(0.0, 10.0, 201)  # 0.05 s spacing
    path = tmp_path / "ref.csv"
    # Extra columns are allowed and ignored; column order does not matter.
    path.write_text("y,note,t,x\n" + "".join(f"{math.sin(a)!r},n,{float(a)!r},{0.5 * float(a)!r}\n" for a in ts))
    traj = refs.from_csv(path)
    assert traj.t_span == (0.0, 10.0)
    p = traj.position(ts)
    np.testing.assert_allclose(p[0], 0.5 * ts, atol=1e-12)
    np.testing.assert_allclose(p[1], np.sin(ts), atol=1e-12)
    # Between the samples, a cubic spline of sin with 0.05 s spacing is accurate to
    # ~h^4/384 = 2e-8 in position and ~h^3/24 = 5e-6 in velocity away from the natural
    # ends (where the imposed zero curvature differs from sin's); allow 1e-6 and 1e-4.
    t = np.linspace(1.0, 9.0, 77) + 0.013
    d = traj.derivatives(t, 1)
    np.testing.assert_allclose(d[0, 1], np.sin(t), atol=1e-6)
    np.testing.assert_allclose(d[1, 1], np.cos(t), atol=1e-4)
    np.testing.assert_allclose(d[1, 0], 0.5, atol=1e-10)


@pytest.mark.parametrize("text, match", [
    ("t,x\n0,1\n1,2\n", "header"),
    ("", "header"),
    ("t,x,y\n0,1,2\n1,abc,2\n", "number"),
    ("t,x,y\n0,1,2\n", "at least two"),
    ("t,x,y\n0,1,2\n0,1,3\n", "strictly increasing"),
    ("t,x,y\n0,1,2\n1,nan,3\n", "finite"),
])
def test_csv_bad_content_is_a_clear_error(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(FlatrackError, match=match):
        refs.from_csv(path)


def test_csv_missing_file_names_the_path(tmp_path):
    path = tmp_path / "nope.csv"
    with pytest.raises(FlatrackError, match="nope.csv: cannot read"):
        refs.from_csv(path)


# ----------------------------------------------------------------------------- expressions


def test_expression_equals_the_factory_it_spells():
    t = np.linspace(0, 20, 81)
    a = refs.expression("2*cos(2*pi*t/20)", "sin(4*pi*t/20)").derivatives(t, 3)
    b = tr.figure_eight().derivatives(t, 3)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
    # '^' is accepted as a power.
    c = refs.expression("t^3/6", "-t**2").derivatives(t, 3)
    np.testing.assert_allclose(c[3, 0], 1.0)
    np.testing.assert_allclose(c[2, 1], -2.0)


# Each whitelisted function, with arguments in its domain, against its math counterpart.
FUNCTION_CASES = {
    "sin": ("sin(0.3)", math.sin(0.3)), "cos": ("cos(0.3)", math.cos(0.3)),
    "tan": ("tan(0.3)", math.tan(0.3)), "asin": ("asin(0.3)", math.asin(0.3)),
    "acos": ("acos(0.3)", math.acos(0.3)), "atan": ("atan(0.3)", math.atan(0.3)),
    "atan2": ("atan2(0.3, -0.7)", math.atan2(0.3, -0.7)), "sinh": ("sinh(0.3)", math.sinh(0.3)),
    "cosh": ("cosh(0.3)", math.cosh(0.3)), "tanh": ("tanh(0.3)", math.tanh(0.3)),
    "exp": ("exp(0.3)", math.exp(0.3)), "log": ("log(0.3)", math.log(0.3)),
    "sqrt": ("sqrt(0.3)", math.sqrt(0.3)), "abs": ("abs(-0.3)", 0.3),
    "sign": ("sign(-0.3)", -1.0), "min": ("min(0.3, -0.7)", -0.7), "max": ("max(0.3, -0.7)", 0.3),
}


def test_function_cases_cover_the_whole_whitelist():
    assert set(FUNCTION_CASES) == set(FUNCTIONS)


@pytest.mark.parametrize("name", sorted(FUNCTION_CASES))
def test_whitelisted_functions_are_accepted(name):
    text, value = FUNCTION_CASES[name]
    assert float(parse_expression(text)) == pytest.approx(value, rel=1e-14, abs=1e-15)


def test_constants_and_symbols():
    t = parse_expression("2*pi*t + e", ["t"])
    assert float(t.subs({list(t.free_symbols)[0]: 1.0})) == pytest.approx(2 * math.pi + math.e)
    assert float(parse_expression("-(+3) ** 2")) == -9.0


@pytest.mark.parametrize("text, match", [
    ("__import__('os').system('true')", "not allowed"),
    ("__import__('os')", "'__import__' is not allowed"),
    ("t.real", "Attribute"),
    ("sin.__class__", "Attribute"),
    ("().__class__.__bases__[0]", "not allowed"),
    ("(lambda: 1)()", "not allowed"),
    ("lambda t: t", "Lambda"),
    ("foo + t", "unknown name 'foo'"),
    ("os", "unknown name 'os'"),
    ("eval('1')", "'eval' is not allowed"),
    ("exec('1')", "'exec' is not allowed"),
    ("t[0]", "Subscript"),
    ("t if t else 1", "IfExp"),
    ("t < 1", "Compare"),
    ("'abc'", "only numbers"),
    ("True", "only numbers"),
    ("[t, t]", "List"),
    ("sin(t, t)", "wrong number of arguments"),
    ("sin(x=t)", "keyword"),
    ("t ** 100", "exponent"),
    ("2 ** 2 ** 2 ** 2 ** 2", "exponent"),
    ("1e999 * t", "non-finite"),
    ("sin(t", "syntax"),
    ("t; t", "syntax"),
    ("", "empty"),
    ("t" + "+t" * 1200, "longer than"),
    ("(" * 70 + "t" + ")" * 70 + "+" + "-" * 70 + "t", "nested too deeply"),
    ("t // 2", "BinOp"),
    ("t @ t", "BinOp"),
    ("not t", "UnaryOp"),
    ("f'{t}'", "not allowed|only numbers"),
])
def test_unsafe_or_invalid_expressions_are_rejected(text, match):
    with pytest.raises(ExpressionError, match=match):
        parse_expression(text, ["t"])


def test_non_text_expression_is_rejected():
    with pytest.raises(ExpressionError, match="must be text"):
        parse_expression(3.0, ["t"])


def test_expression_trajectory_rejects_other_symbols():
    # 'x' is not a name an expression of t may use.
    with pytest.raises(ExpressionError, match="unknown name 'x'"):
        refs.expression("x*t", "t")


def test_expression_that_is_not_finite_at_a_time_is_reported():
    traj = refs.expression("1/(t - 1)", "t")
    traj.derivatives(np.array([0.0, 2.0]), 2)
    with np.errstate(divide="ignore", invalid="ignore"), pytest.raises(FlatrackError, match="not finite"):
        traj.derivatives(np.array([0.0, 1.0]), 2)


def test_parser_source_never_evaluates_text():
    # Static check of the parser module: no eval/exec/compile/sympify/parse_expr call
    # anywhere, so user text can only reach SymPy through the AST whitelist.
    tree = ast.parse(inspect.getsource(expressions))
    forbidden = {"eval", "exec", "compile", "sympify", "parse_expr", "__import__"}
    called = {node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", None)
              for node in ast.walk(tree) if isinstance(node, ast.Call)}
    assert not (called & forbidden)


def test_expression_with_kinks_has_finite_derivatives_off_the_kinks():
    # abs/sign/max differentiate to DiracDelta terms symbolically; off the kink they are
    # zero, so every derivative must evaluate (and match finite differences there).
    traj = refs.expression("abs(t - 5)**3 + max(t, 2)**2", "sign(t - 5)*t**2")
    t = np.concatenate([np.linspace(0.1, 1.9, 7), np.linspace(2.1, 4.9, 7), np.linspace(5.1, 9.0, 7)])
    fd_check(traj, t)
    d = traj.derivatives(np.array([1.0, 7.0]), 3)
    np.testing.assert_allclose(d[3, 0], [-6.0, 6.0])  # d3/dt3 |t-5|^3 = 6 sign(t-5)
    np.testing.assert_allclose(d[2, 1], [-2.0, 2.0])


def test_csv_spreadsheet_exports_are_read(tmp_path):
    # A byte-order mark and spaces after the commas, as spreadsheets write them.
    path = tmp_path / "export.csv"
    path.write_bytes("\ufefft, x, y\n0, 0.0, 1.0\n1, 0.5, 1.5\n2, 1.0, 2.0\n".encode("utf-8"))
    traj = refs.from_csv(path)
    np.testing.assert_allclose(traj.position(np.array([0.0, 1.0, 2.0])), [[0.0, 0.5, 1.0], [1.0, 1.5, 2.0]])


def test_csv_that_is_not_text_is_a_clear_error(tmp_path):
    path = tmp_path / "binary.csv"
    path.write_bytes(b"t,x,y\n0,\xff\xfe,1\n")
    with pytest.raises(FlatrackError, match="binary.csv: cannot read"):
        refs.from_csv(path)


HARMONIC_CASES = [
    ("circle", {"center": [1.0, 4.0], "radius": 5.0, "speed": 5.0, "phase": -0.6435011087932844}),
    ("circle", {"center": [-2.0, 0.5], "radius": 0.8, "speed": -1.1, "phase": 2.0}),
    ("sinusoid", {}),
    ("sinusoid", {"speed": -0.7, "amplitude": 2.5, "omega": 1.3, "phase": 0.4, "offset": [1.5, -2.0]}),
    ("figure_eight", {}),
    ("figure_eight", {"x_amplitude": 3.0, "y_amplitude": -1.5, "period": 13.0, "center": [0.5, 0.25]}),
    ("superellipse", {}),
    ("superellipse", {"radius": 0.7, "period": 4.0, "exponent": 2.0, "center": [-1.0, 2.0]}),
    ("superellipse", {"radius": 3.0, "period": 25.0, "exponent": 64, "center": [0.5, 0.5]}),
]


@pytest.mark.parametrize("kind, params", HARMONIC_CASES)
def test_closed_form_kinds_equal_their_sympy_derivatives(kind, params):
    """The numeric closed forms of circle, sinusoid, figure eight and the even-exponent superellipse
    (Taylor series) against SymPy's derivatives of the same expressions (compiled by
    SymbolicTrajectory), orders 0..3, on arrays and on single times; the two differ only by rounding
    (the arguments w t are rounded in another order, the series sum in another order), far below
    1e-12 relative to max(1, |value|)."""
    traj = getattr(tr, kind)(**params)
    assert traj.spec["kind"] == kind
    assert not isinstance(traj, tr.SymbolicTrajectory)
    oracle = tr.SymbolicTrajectory(traj.x_expr, traj.y_expr)
    t = np.linspace(-7.0, 60.0, 2001)
    expected = oracle.derivatives(t, 3)
    got = traj.derivatives(t, 3)
    scale = np.maximum(1.0, np.abs(expected))
    assert np.max(np.abs(got - expected) / scale) < 1e-12
    for ti in t[::97]:
        one = traj.derivatives(float(ti), 3)
        assert one.shape == (4, 2)
        ref = oracle.derivatives(float(ti), 3)
        assert np.max(np.abs(one - ref) / np.maximum(1.0, np.abs(ref))) < 1e-12
    for order in range(4):
        assert traj.derivatives(t[:5], order).shape == (order + 1, 2, 5)
    assert len(traj.exprs) == 4


def test_closed_form_kinds_do_not_import_sympy():
    """Building and evaluating a circle, sinusoid, figure eight or superellipse (n = 16) leaves SymPy unimported (a fresh
    interpreter: the import is most of a scenario load's time)."""
    import subprocess
    import sys

    code = ("import sys\nfrom flatrack.core import trajectories as tr\n"
            "for f in (tr.circle, tr.sinusoid, tr.figure_eight, tr.superellipse):\n"
            "    f().derivatives(1.0, 3); f().derivatives([0.0, 1.0], 3)\n"
            "print('sympy' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_closed_form_reports_a_non_finite_time():
    with pytest.raises(FlatrackError, match="not finite"):
        tr.circle().derivatives(np.array([0.0, np.inf]), 1)
    with pytest.raises(FlatrackError, match="not finite"):
        tr.sinusoid().derivatives(math.inf, 0)
    with pytest.raises(FlatrackError, match="not finite"):
        tr.superellipse().derivatives(np.array([0.0, np.nan]), 2)


def test_superellipse_with_another_exponent_stays_symbolic():
    """An odd or fractional exponent needs abs(cos), abs(sin): the symbolic path. Checked where one of
    cos, sin is 0 (t = 0, T/4, T/2), at which r = R for any exponent."""
    for n in (15, 7.5):
        traj = tr.superellipse(radius=2.0, period=8.0, exponent=n)
        assert isinstance(traj, tr.SymbolicTrajectory)
        p = traj.derivatives(np.array([0.0, 2.0, 4.0]), 0)[0]
        assert np.allclose(np.hypot(p[0], p[1]), 2.0, rtol=0, atol=1e-12)
