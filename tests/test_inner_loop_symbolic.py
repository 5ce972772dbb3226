"""The linearising inner loop (eq. 52-53, 55), derived symbolically with SymPy.

System Q: ``px' = u cos th, py' = u sin th, u' = a_t, th' = omega``. Substituting
the inner-loop feedback must give ``p'' = (a_x, a_y)`` identically, for any
state with ``u != 0``; the assertions are that ``simplify(p'' - a)`` is exactly
zero (no tolerance: symbolic identity).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from flatrack import ControllerConfig, DifferentialDrive, Gains, control_law

t = sp.Symbol("t", real=True)
ax, ay = sp.symbols("a_x a_y", real=True)
th = sp.Function("theta", real=True)(t)
u = sp.Function("u", real=True)(t)


def second_derivative_of_position(a_t, omega, speed=u, heading=th):
    """p'' of system Q after substituting u' = a_t and th' = omega (velocity = speed (cos, sin) heading)."""
    velocity = speed * sp.Matrix([sp.cos(heading), sp.sin(heading)])
    acc = velocity.diff(t)
    return acc.subs({sp.Derivative(u, t): a_t, sp.Derivative(th, t): omega})


def paper_feedback(speed=u, heading=th):
    a_t = ax * sp.cos(heading) + ay * sp.sin(heading)
    omega = (ay * sp.cos(heading) - ax * sp.sin(heading)) / speed
    return a_t, omega


def test_inner_loop_makes_p_double_dot_equal_a():
    a_t, omega = paper_feedback()
    residual = sp.simplify(second_derivative_of_position(a_t, omega) - sp.Matrix([ax, ay]))
    assert residual == sp.zeros(2, 1)


def test_identity_holds_for_negative_speed_too():
    # Eq. 55 uses the same formula for backward motion: nothing in the derivation needs
    # u > 0, only u != 0. Check with u declared negative.
    s = sp.Symbol("s", negative=True)
    a_t, omega = (ax * sp.cos(th) + ay * sp.sin(th), (ay * sp.cos(th) - ax * sp.sin(th)) / s)
    velocity = s * sp.Matrix([sp.cos(th), sp.sin(th)])
    # s is constant here; its rate a_t enters through the product rule explicitly.
    acc = velocity.diff(t) + a_t * sp.Matrix([sp.cos(th), sp.sin(th)])
    acc = acc.subs(sp.Derivative(th, t), omega)
    assert sp.simplify(acc - sp.Matrix([ax, ay])) == sp.zeros(2, 1)


def test_backward_chart_variant():
    # Backward chart: describe a reversing robot by its rear-facing heading
    # phi = theta + pi and a positive speed s = -u. Then p' = s (cos phi, sin phi),
    # s' = -a_t, phi' = omega, and the chart's own feedback
    #   s' = a_x cos phi + a_y sin phi,  omega = (a_y cos phi - a_x sin phi) / s
    # must again give p'' = a; mapping it back (a_t = -s', u = -s) is the same law as
    # eq. 52-53 in the forward chart.
    phi = sp.Function("phi", real=True)(t)
    s = sp.Function("s", real=True)(t)
    s_dot = ax * sp.cos(phi) + ay * sp.sin(phi)
    omega_b = (ay * sp.cos(phi) - ax * sp.sin(phi)) / s
    acc = (s * sp.Matrix([sp.cos(phi), sp.sin(phi)])).diff(t)
    acc = acc.subs({sp.Derivative(s, t): s_dot, sp.Derivative(phi, t): omega_b})
    assert sp.simplify(acc - sp.Matrix([ax, ay])) == sp.zeros(2, 1)
    # Same law in forward-chart variables: phi = th + pi, s = -u.
    a_t_fwd, omega_fwd = paper_feedback()
    back = {phi: th + sp.pi, s: -u}
    assert sp.simplify(-s_dot.subs(back) - a_t_fwd) == 0
    assert sp.simplify(omega_b.subs(back) - omega_fwd) == 0


def test_extracted_text_sign_does_not_linearise():
    # The extracted paper text reads omega = (a_x sin th - a_y cos th) / u.
    a_t, _ = paper_feedback()
    wrong_omega = (ax * sp.sin(th) - ay * sp.cos(th)) / u
    residual = sp.simplify(second_derivative_of_position(a_t, wrong_omega) - sp.Matrix([ax, ay]))
    assert residual != sp.zeros(2, 1)
    # The residual is the normal component counted twice: -2 (n . a) n with n = (-sin, cos).
    n = sp.Matrix([-sp.sin(th), sp.cos(th)])
    expected = -2 * (n.dot(sp.Matrix([ax, ay]))) * n
    assert sp.simplify(residual - expected) == sp.zeros(2, 1)


@pytest.mark.parametrize("direction", ["forward", "bidirectional"])
def test_implemented_law_satisfies_the_identity_numerically(direction):
    # The code path (control_law, math floats) against the same identity: feeding its
    # (a_t, omega) into system Q gives p'' = (a_x, a_y) up to rounding (1e-12 relative).
    cfg = ControllerConfig(gains=Gains.double_root(1.3), robot=DifferentialDrive(0.05, 0.26), direction=direction)
    rng = np.random.default_rng(7)
    lo = 0.05 if direction == "forward" else -2.0
    for _ in range(200):
        x, y, theta = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-4, 4)
        speed = rng.uniform(lo, 2.0)
        if abs(speed) < 0.05:
            continue
        ref = rng.uniform(-3, 3, (3, 2))
        out = control_law(cfg, x, y, theta, speed, 0.0, 0.0, ref)
        c, s = math.cos(theta), math.sin(theta)
        pdd = np.array([out.u_dot * c - speed * s * out.omega, out.u_dot * s + speed * c * out.omega])
        scale = 1.0 + abs(out.a_x) + abs(out.a_y)
        np.testing.assert_allclose(pdd, [out.a_x, out.a_y], rtol=0, atol=1e-12 * scale)
        assert out.v == speed
