"""Closed-form error dynamics (eq. 56-63) and the continuous-mode simulation against it.

With the inner loop exact and no limit active, each axis error obeys
``e'' + kd e' + kp e = 0`` from ANY initial state, so a correct continuous
simulation (DOP853, rtol 1e-11, atol 1e-12) must match the closed form to
integrator precision. The issue sets the bar at 1e-8 m; the runs here stay below
2e-10 m, so the bound has a 50x margin yet a wrong sign, gain or
feed-forward term (an O(1e-2..1) m effect) cannot pass.

The initial states are drawn from seeded generators and include poses metres
away from the reference with arbitrary headings. The closed form holds only
while the speed state stays away from the singular set ``u = 0``; since the
linearised velocity is ``p' = p_d' + e'`` (known in closed form), each draw is
kept only when ``min_t |p_d' + e'| >= 0.2 m/s`` and the run then must report
``time_near_singular_s == 0`` and ``time_saturated_s == 0``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flatrack
from flatrack import Gains
from flatrack.core.closed_form import closed_form_error, closed_form_error_expm, initial_error

from conftest import TRAJECTORY_TABLES, make_scenario, trajectory_of_kind

TOLERANCE_M = 1e-8
MIN_SPEED = 0.2          # m/s, margin from the singular set along the whole run
DURATION = 10.0          # s


# ----------------------------------------------------------------------------- formulas


GAIN_CASES = {
    "double root": Gains.double_root(1.2),
    "distinct real": Gains.from_poles([-0.7, -2.5]),
    "complex pair": Gains.from_poles([complex(-0.8, 1.9), complex(-0.8, -1.9)]),
    "nearly double": Gains(kp=1.44 * (1 + 1e-13), kd=2.4),
}


@pytest.mark.parametrize("name", sorted(GAIN_CASES))
def test_explicit_forms_agree_with_matrix_exponential(name):
    gains = GAIN_CASES[name]
    rng = np.random.default_rng(3)
    t = np.linspace(0, 15, 301)
    for _ in range(5):
        e0, de0 = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        explicit = closed_form_error(gains, e0, de0, t)
        matrix = closed_form_error_expm(gains, e0, de0, t)
        assert explicit.shape == (301, 2)
        # Both are exact; they differ by rounding only (values up to ~5 m).
        np.testing.assert_allclose(explicit, matrix, rtol=0, atol=1e-11)
        np.testing.assert_allclose(explicit[0], e0, atol=1e-15)


def test_double_root_formula_is_the_papers():
    a, e0, de0 = 1.2, np.array([0.3, -0.4]), np.array([0.1, 0.25])
    t = np.linspace(0, 8, 17)
    expected = ((a * e0 + de0) * t[:, None] + e0) * np.exp(-a * t[:, None])  # eq. 62-63
    np.testing.assert_allclose(closed_form_error(Gains.double_root(a), e0, de0, t), expected, atol=1e-15)


@pytest.mark.parametrize("gains", [Gains.triple_root(1.0), Gains.from_poles([-0.5, complex(-1, 2), complex(-1, -2)])])
def test_pid_matrix_exponential_solves_the_third_order_error_equation(gains):
    # Independent reference: integrate z''' + kd z'' + kp z' + ki z = 0 for z = int e
    # (z(0) = 0, z'(0) = e0, z''(0) = de0) with tight tolerances (error ~1e-11 m).
    e0, de0 = np.array([0.7, -1.1]), np.array([-0.2, 0.9])
    t = np.linspace(0, 12, 121)
    got = closed_form_error_expm(gains, e0, de0, t)
    assert closed_form_error(gains, e0, de0, t) == pytest.approx(got, abs=0)  # PID delegates to expm
    for axis in range(2):
        sol = solve_ivp(lambda _, z: [z[1], z[2], -gains.ki * z[0] - gains.kp * z[1] - gains.kd * z[2]],
                        (0, 12), [0.0, e0[axis], de0[axis]], t_eval=t, rtol=1e-12, atol=1e-13, method="DOP853")
        np.testing.assert_allclose(got[:, axis], sol.y[1], atol=1e-9)


def test_initial_error_rate():
    ref0 = np.array([[1.0, 2.0], [0.5, -0.5]])
    e0, de0 = initial_error((1.5, 1.0), math.pi / 2, 2.0, ref0)
    np.testing.assert_allclose(e0, [0.5, -1.0])
    np.testing.assert_allclose(de0, [-0.5, 2.5], atol=1e-15)


# ----------------------------------------------------------------------------- simulation


def closed_form_velocity_error(gains: Gains, e0, de0, t) -> np.ndarray:
    """e'(t) per axis (m/s): it obeys the same PD equation, from e'(0) and e''(0) = -kp e0 - kd de0."""
    return closed_form_error(gains, de0, -gains.kp * np.asarray(e0) - gains.kd * np.asarray(de0), t)


def speed_margin(kind: str) -> float:
    """Required |p'| along the run: MIN_SPEED, or half the reference's slowest speed if smaller (m/s)."""
    ref_vel = trajectory_of_kind(kind).derivatives(np.linspace(0, DURATION, 2001), 1)[1]
    return min(MIN_SPEED, 0.5 * float(np.min(np.hypot(*ref_vel))))


def far_initial_states(kind: str, gains: Gains, count: int, seed: int) -> list[dict]:
    """Seeded poses 0.5-3 m from p_d(0), any heading, u0 in [0.3, 3] m/s, that keep |p'| >= speed_margin."""
    traj = trajectory_of_kind(kind)
    margin = speed_margin(kind)
    rng = np.random.default_rng(seed)
    t = np.linspace(0, DURATION, 2001)
    ref_vel = traj.derivatives(t, 1)[1].T
    ref0 = traj.derivatives(0.0, 1)
    states = []
    for _ in range(200):
        distance, bearing = rng.uniform(0.5, 3.0), rng.uniform(-np.pi, np.pi)
        x0 = ref0[0] + distance * np.array([math.cos(bearing), math.sin(bearing)])
        theta, u0 = rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 3.0)
        e0, de0 = initial_error(x0, theta, u0, ref0)
        speed = np.hypot(*(ref_vel + closed_form_velocity_error(gains, e0, de0, t)).T)
        if speed.min() >= margin:
            states.append({"x": float(x0[0]), "y": float(x0[1]), "theta": float(theta), "u": float(u0)})
            if len(states) == count:
                return states
    raise AssertionError(f"{kind}: too few admissible initial states")


def assert_matches_closed_form(result: flatrack.SimulationResult, gains: Gains, margin: float) -> float:
    m = result.metrics
    # Preconditions of the closed form; if one fails the comparison below means nothing.
    assert m["time_near_singular_s"] == 0.0
    assert m["time_saturated_s"] == 0.0
    assert result.u.min() > 0.5 * margin
    ini = result.scenario.initial
    e0, de0 = initial_error((ini.x, ini.y), ini.theta, ini.u, result.reference[0])
    # Independent closed form (matrix exponential), not the simulator's own copy.
    expected = closed_form_error_expm(gains, e0, de0, result.t)
    diff = float(np.max(np.abs(result.error - expected)))
    assert diff <= TOLERANCE_M, f"{result.scenario.trajectory.name}: |sim - closed form| = {diff:.3g} m"
    assert m["closed_form_max_abs_diff_m"] is not None
    assert m["closed_form_max_abs_diff_m"] <= TOLERANCE_M
    return diff


@pytest.mark.parametrize("kind", sorted(TRAJECTORY_TABLES))
def test_continuous_simulation_matches_closed_form_from_far_initial_states(kind):
    gains = Gains.double_root(1.2)
    for i, initial in enumerate(far_initial_states(kind, gains, count=3, seed=100 + len(kind))):
        result = flatrack.simulate(make_scenario(kind, initial=initial, controller={"a": 1.2},
                                                 simulation={"duration": DURATION}))
        # "Far": the run starts at least 0.5 m off the reference.
        assert result.error_norm[0] >= 0.5
        assert_matches_closed_form(result, gains, speed_margin(kind))


def test_paper_case_4_initial_state_matches_closed_form():
    # Case 4: (x0, y0, u0, th0) = (0.1, 0.1, 0.5, 0.5), controller A (a = 1.2) and B (a = 6).
    for a in (1.2, 6.0):
        result = flatrack.simulate(make_scenario("polynomial", controller={"a": a},
                                                 simulation={"duration": 20.0}))
        assert_matches_closed_form(result, Gains.double_root(a), speed_margin("polynomial"))


@pytest.mark.parametrize("name, controller", [
    ("distinct real", {"kp": 1.75, "kd": 3.2}),               # poles -0.7, -2.5
    ("complex pair", {"poles": [[-0.8, 1.9], [-0.8, -1.9]]}),
    ("poles as numbers", {"poles": [-0.9, -1.6]}),
])
@pytest.mark.parametrize("kind", ["figure_eight", "circle"])
def test_continuous_simulation_matches_closed_form_for_general_pd_gains(kind, name, controller):
    scenario = make_scenario(kind, initial={"x": 0.0, "y": 0.0, "theta": 0.0, "u": 0.0},
                             controller=controller, simulation={"duration": DURATION})
    gains = scenario.controller.gains
    initial = far_initial_states(kind, gains, count=1, seed=42)[0]
    result = flatrack.simulate(scenario.replace(initial=flatrack.io.scenario.InitialState(**initial)))
    assert_matches_closed_form(result, gains, speed_margin(kind))


@pytest.mark.parametrize("controller", [{"a": 1.0, "type": "pid"}, {"kp": 9.0, "kd": 5.0, "ki": 5.0}])
def test_continuous_pid_simulation_matches_matrix_exponential(controller):
    scenario = make_scenario("sinusoid", initial={"x": -0.6, "y": 0.8, "theta": 0.4, "u": 1.2},
                             controller=controller, simulation={"duration": DURATION})
    gains = scenario.controller.gains
    assert gains.is_pid
    result = flatrack.simulate(scenario)
    assert_matches_closed_form(result, gains, speed_margin("sinusoid"))
    # A PD law would leave a different error: the integral term is really active.
    ini = scenario.initial
    e0, de0 = initial_error((ini.x, ini.y), ini.theta, ini.u, result.reference[0])
    pd = closed_form_error_expm(Gains(kp=gains.kp, kd=gains.kd), e0, de0, result.t)
    assert np.max(np.abs(result.error - pd)) > 1e-2
