"""`trajectories.from_path`: untimed paths timed under a robot's limits (TOPP-RA), C2, rest to rest.

The oracles are independent of the code under test: the limited quantities are recomputed here
from the reference's derivatives on 100 000 random times per path (not the module's own check
grid); durations are compared with the closed-form bang-bang time on a straight line and on a
circular arc (constant curvature, so one speed cap) and with TOPP-RA's optimum under the same caps;
C2 continuity by finite differences across every knot.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import flatrack
from flatrack import trajectories as tr
from flatrack.core.law import Limits
from flatrack.core.limits import MAX_PLAN_POSES
from flatrack.core.robot import DifferentialDrive
from flatrack.errors import FlatrackError

pytest.importorskip("toppra")

TB3 = DifferentialDrive.preset("turtlebot3_burger")
#: The TurtleBot3 Burger's documented limits with a tangential acceleration (it publishes none).
TB3_LIMITS = Limits(v_max=0.22, omega_max=2.84, a_max=0.5, wheel_speed_max=Limits.preset("turtlebot3_burger")
                    .wheel_speed_max)
#: A robot whose turn rate binds first (no wheel cap): the turn-rate cap is exercised on curves.
AGILE = DifferentialDrive(wheel_radius=0.05, track_width=0.3)
AGILE_LIMITS = Limits(v_max=1.0, omega_max=0.8, a_max=1.0, wheel_speed_max=math.inf)

_S = np.arange(0.0, 4.0, 0.05)
PATHS = {
    "line": [[0.0, 0.0], [2.0, 0.0]],
    # A smooth S at Nav2's 5 cm spacing, and the same with 5 mm of noise on each point.
    "s_curve": np.column_stack([_S, 0.5 * np.sin(1.5 * _S)]),
    "noisy_s_curve": np.column_stack([_S, 0.5 * np.sin(1.5 * _S)])
    + np.random.default_rng(0).normal(0.0, 0.005, (len(_S), 2)),
    "square_zigzag": [[0.0, 0.0], [0.3, 0.0], [0.3, 0.3], [0.0, 0.3], [0.0, 0.6]],
}


def limited_quantities(traj, robot, times):
    """Speed, turn rate, tangential and lateral acceleration, the larger wheel speed at ``times``,
    from the reference's velocity and acceleration (m/s, rad/s, m/s^2, rad/s).

    The turn rate ``p' x p'' / |p'|^2`` is taken where the speed exceeds 1e-9 m/s: at the two
    ends the velocity is a rounding residue of 0 (about 1e-17 m/s), which has no direction.
    """
    d = traj.derivatives(times, 2)
    vel, acc = d[1], d[2]
    speed = np.hypot(vel[0], vel[1])
    cross = vel[0] * acc[1] - vel[1] * acc[0]
    moving = speed > 1e-9
    safe = np.where(moving, speed, 1.0)
    omega = np.where(moving, cross / safe ** 2, 0.0)
    tangential = np.where(moving, (vel[0] * acc[0] + vel[1] * acc[1]) / safe, np.hypot(acc[0], acc[1]))
    lateral = np.where(moving, np.abs(cross) / safe, 0.0)
    half = 0.5 * robot.track_width
    wheel = np.maximum(np.abs(speed - omega * half), np.abs(speed + omega * half)) / robot.wheel_radius
    return {"speed": speed, "turn_rate": np.abs(omega), "tangential_accel": np.abs(tangential),
            "lateral_accel": lateral, "wheel_speed": wheel}


def dense_times(traj, count=100_000, seed=1):
    t0, t1 = traj.t_span
    return np.sort(np.concatenate([np.random.default_rng(seed).uniform(t0, t1, count), traj.breaks]))


def caps_of(limits, fraction, lateral=None):
    return {"speed": fraction * limits.v_max, "turn_rate": fraction * limits.omega_max,
            "tangential_accel": fraction * limits.a_max,
            "lateral_accel": fraction * (limits.a_max if lateral is None else lateral),
            "wheel_speed": fraction * limits.wheel_speed_max}


# ----------------------------------------------------------------------------- limits

@pytest.mark.parametrize("fraction", [0.9, 1.0])
@pytest.mark.parametrize("robot, limits", [(TB3, TB3_LIMITS), (AGILE, AGILE_LIMITS)], ids=["tb3", "agile"])
@pytest.mark.parametrize("name", sorted(PATHS))
def test_limits_hold_along_the_whole_reference(name, robot, limits, fraction):
    traj = tr.from_path(PATHS[name], robot, limits, limit_fraction=fraction)
    values = limited_quantities(traj, robot, dense_times(traj))
    caps = caps_of(limits, fraction)
    for key, value in values.items():
        # 1e-9 relative: the module checks 8 times per segment and keeps every ratio <= 1; between
        # them a quantity may rise by rounding only (the pieces are cubics, far shorter than any
        # feature), so random times must find nothing above the cap beyond that.
        assert np.max(value) <= caps[key] * (1.0 + 1e-9), (key, float(np.max(value) / caps[key]))
    # Some limit binds (within 3 %): the timing is not merely slow.
    assert max(np.max(v) / caps[k] for k, v in values.items()) > 0.97


@pytest.mark.parametrize("seed", range(12))
def test_random_paths_and_robots_keep_every_limit_or_are_refused_in_one_line(seed):
    # Random walks with random turning, noise, geometry and limits (the kind of case that found
    # the dip and refinement steps of the re-timing): a reference within every cap on random
    # times, or one FlatrackError line (a near reversal, the segment cap).
    rng = np.random.default_rng(seed)
    n, step = int(rng.integers(2, 40)), 10 ** rng.uniform(-1.5, 0.0)
    heading = np.cumsum(rng.normal(0.0, rng.uniform(0.0, 0.8), n))
    points = np.column_stack([np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading))])
    points += rng.normal(0.0, step * rng.uniform(0.0, 0.1), points.shape)
    robot = DifferentialDrive(10 ** rng.uniform(-1.7, -0.7), 10 ** rng.uniform(-1.0, -0.2))
    limits = Limits(v_max=10 ** rng.uniform(-1.0, 0.3), omega_max=10 ** rng.uniform(-0.3, 1.0),
                    a_max=10 ** rng.uniform(-1.0, 0.5),
                    wheel_speed_max=math.inf if rng.uniform() < 0.5 else 10 ** rng.uniform(0.5, 1.5))
    fraction, lateral = rng.uniform(0.5, 1.0), 10 ** rng.uniform(-1.0, 0.5)
    try:
        traj = tr.from_path(points, robot, limits, limit_fraction=fraction, lateral_accel_max=lateral)
    except FlatrackError as exc:
        assert "\n" not in str(exc) and ("turns back" in str(exc) or "segments" in str(exc)), str(exc)
        return
    values = limited_quantities(traj, robot, dense_times(traj, 20_000, seed))
    caps = caps_of(limits, fraction, lateral)
    for key, value in values.items():
        assert np.max(value) <= caps[key] * (1.0 + 1e-9), (key, float(np.max(value) / caps[key]))


def test_lateral_acceleration_cap_binds_on_a_curve():
    lateral = 0.05
    traj = tr.from_path(PATHS["s_curve"], AGILE, AGILE_LIMITS, lateral_accel_max=lateral, limit_fraction=1.0)
    values = limited_quantities(traj, AGILE, dense_times(traj))
    assert np.max(values["lateral_accel"]) <= lateral * (1 + 1e-9)
    assert np.max(values["lateral_accel"]) > 0.97 * lateral


# ----------------------------------------------------------------------------- durations

def bang_bang_time(length, v, a):
    """Shortest rest-to-rest time over ``length`` (m) with speed cap ``v`` (m/s), acceleration cap ``a``."""
    return length / v + v / a if length >= v * v / a else 2.0 * math.sqrt(length / a)


#: Stated margin of the duration over the optimum: the smoothing window tau = 0.1 v_peak / a_max,
#: at most 5 % of any rest-to-rest optimum (which takes at least 2 v_peak / a_max), plus the
#: tightening of the caps that absorbs the interpolation (about 0.1 % on these paths).
DURATION_MARGIN = 0.06
#: On a path whose caps dip at every point (5 mm of noise every 5 cm), a re-timing takes each cap
#: as its least within the reach of one window around it (which keeps the average within the
#: caps): measured 7.8 % over the optimum for the TurtleBot3, 5 % for the agile robot.
SPIKY_MARGIN = 0.10


@pytest.mark.parametrize("length, fraction", [(2.0, 0.9), (0.05, 1.0), (10.0, 1.0)])
def test_straight_line_duration_is_near_the_bang_bang_time(length, fraction):
    traj = tr.from_path([[0.0, 0.0], [length * 0.6, length * 0.8]], TB3, TB3_LIMITS, limit_fraction=fraction)
    v = fraction * min(TB3_LIMITS.v_max, TB3_LIMITS.wheel_speed_max * TB3.wheel_radius)
    optimum = bang_bang_time(length, v, fraction * TB3_LIMITS.a_max)
    duration = traj.t_span[1]
    assert optimum <= duration <= optimum * (1 + DURATION_MARGIN)
    # TOPP-RA's own optimum on the same path equals the closed form (its grid: 1e-3 relative).
    assert traj.info["optimal_duration_s"] == pytest.approx(optimum, rel=1e-3)


def test_circular_arc_duration_is_near_the_closed_form():
    radius, angle = 0.5, 3.0
    phi = np.linspace(0.0, angle, 31)                       # 5 cm spacing
    points = np.column_stack([radius * np.cos(phi), radius * np.sin(phi)])
    traj = tr.from_path(points, AGILE, AGILE_LIMITS, limit_fraction=1.0)
    # On the arc every cap is one speed: turn rate 0.8 rad/s x 0.5 m = 0.4 m/s < v_max and
    # sqrt(a_lat R) = 0.707 m/s. The interpolating spline's curvature departs from 1/R by well
    # under 1 % at this spacing (and more at the two free ends), hence the 2 % on the optimum.
    v = min(AGILE_LIMITS.v_max, AGILE_LIMITS.omega_max * radius, math.sqrt(AGILE_LIMITS.a_max * radius))
    optimum = bang_bang_time(radius * angle, v, AGILE_LIMITS.a_max)
    assert traj.info["length_m"] == pytest.approx(radius * angle, rel=1e-3)
    assert traj.info["optimal_duration_s"] == pytest.approx(optimum, rel=0.02)
    assert traj.t_span[1] <= traj.info["optimal_duration_s"] * (1 + DURATION_MARGIN)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_duration_within_the_margin_of_the_toppra_optimum(name):
    traj = tr.from_path(PATHS[name], TB3, TB3_LIMITS)
    optimum = traj.info["optimal_duration_s"]
    margin = SPIKY_MARGIN if name == "noisy_s_curve" else DURATION_MARGIN
    assert optimum * (1 - 1e-9) <= traj.t_span[1] <= optimum * (1 + margin)


# ----------------------------------------------------------------------------- smoothness, rest, shape

@pytest.mark.parametrize("name", ["s_curve", "square_zigzag"])
def test_reference_is_c2_across_every_knot(name):
    traj = tr.from_path(PATHS[name], TB3, TB3_LIMITS)
    knots = traj.breaks[1:-1]
    delta = 1e-7                                          # s
    left, right = traj.derivatives(knots - delta, 3), traj.derivatives(knots + delta, 3)
    jerk = np.max(np.abs(traj.derivatives(dense_times(traj, 20_000), 3)[3]))
    # Across 2 delta a C2 function's second derivative moves by at most 2 delta max|jerk|, its
    # first by 2 delta max|a|; a jump at a knot would show as a difference of its own size.
    accel = np.max(np.abs(traj.derivatives(dense_times(traj, 20_000), 2)[2]))
    assert np.max(np.abs(right[2] - left[2])) <= 2 * delta * jerk * 1.01 + 1e-12
    assert np.max(np.abs(right[1] - left[1])) <= 2 * delta * accel * 1.01 + 1e-12
    assert np.max(np.abs(right[0] - left[0])) <= 2 * delta * TB3_LIMITS.v_max + 1e-12
    # The jerk is bounded (C2 with a piecewise-constant third derivative): 2 a_max / tau at most,
    # plus the curvature terms (v^3 kappa'), well under 50 a_max / tau here.
    assert jerk <= 50 * TB3_LIMITS.a_max / traj.info["tau_s"]


def test_derivatives_match_finite_differences():
    traj = tr.from_path(PATHS["s_curve"], TB3, TB3_LIMITS)
    t = np.linspace(0.1, traj.t_span[1] - 0.1, 997)
    h = 1e-5
    # The jerk (k = 2) steps at the knots: its differences are taken away from them.
    nearest = np.min(np.abs(t[:, None] - traj.breaks[None, :]), axis=1)
    for k in range(3):
        at = t if k < 2 else t[nearest > 2 * h]
        fd = (traj.derivatives(at + h, k)[k] - traj.derivatives(at - h, k)[k]) / (2 * h)
        exact = traj.derivatives(at, k + 1)[k + 1]
        # Central difference error h^2/6 max|f'''| plus rounding eps |f| / h.
        np.testing.assert_allclose(fd, exact, atol=1e-6 * (1 + np.max(np.abs(exact))))


@pytest.mark.parametrize("name", sorted(PATHS))
def test_starts_and_ends_at_rest_on_the_end_points(name):
    traj = tr.from_path(PATHS[name], TB3, TB3_LIMITS)
    t0, t1 = traj.t_span
    points = np.asarray(PATHS[name], float)
    assert t0 == 0.0
    for t, point in ((t0, points[0]), (t1, points[-1])):
        d = traj.derivatives(t, 2)
        np.testing.assert_allclose(d[0], point, atol=1e-9)
        assert np.max(np.abs(d[1])) < 1e-12 and np.max(np.abs(d[2])) < 1e-9


def test_passes_through_every_point():
    points = PATHS["square_zigzag"]
    traj = tr.from_path(points, TB3, TB3_LIMITS)
    xy = traj.derivatives(np.linspace(*traj.t_span, 200_001), 0)[0]
    for p in points:
        # Time samples every 1e-4 s at <= 0.2 m/s: the closest sample is within 1e-5 m plus the
        # time interpolation error (sub-micrometre).
        assert np.min(np.hypot(xy[0] - p[0], xy[1] - p[1])) < 2e-5


def test_headings_ends_sets_the_start_direction():
    points = [[0.0, 0.0, 0.5], [1.0, 0.0, 0.0], [2.0, 0.0, -0.5]]
    ignored = tr.from_path(points, TB3, TB3_LIMITS)
    ends = tr.from_path(points, TB3, TB3_LIMITS, headings="ends")
    for traj, start, end in ((ignored, 0.0, 0.0), (ends, 0.5, -0.5)):
        for t, heading in ((0.02, start), (traj.t_span[1] - 0.02, end)):
            vel = traj.derivatives(t, 1)[1]
            assert math.atan2(vel[1], vel[0]) == pytest.approx(heading, abs=1e-3)


def staircase(step=0.05, count=60):
    """A diagonal as a planner on a 5 cm grid gives it: alternating x and y steps."""
    moves = np.array([[step, 0.0], [0.0, step]] * (count // 2))
    return np.vstack([[0.0, 0.0], np.cumsum(moves, axis=0)])


@pytest.mark.parametrize("points, tolerance", [(PATHS["noisy_s_curve"], 0.01), (staircase(), 0.03)],
                         ids=["noisy_s_curve", "staircase"])
def test_tolerance_smooths_noisy_plans_within_it(points, tolerance):
    exact = tr.from_path(points, TB3, TB3_LIMITS)
    smooth = tr.from_path(points, TB3, TB3_LIMITS, tolerance=tolerance)
    # The noise's curvature spikes bind the wheel cap on the interpolating curve; within the
    # tolerance the robot is not held back by them.
    assert smooth.t_span[1] < 0.9 * exact.t_span[1]
    xy = smooth.derivatives(np.linspace(*smooth.t_span, 200_001), 0)[0]
    points = np.asarray(points)
    distance = np.min(np.hypot(xy[0][None, :] - points[:, :1], xy[1][None, :] - points[:, 1:]), axis=1)
    # Within the tolerance of every point (plus the 200 001-sample resolution, under 1e-4 m).
    assert np.max(distance) <= tolerance + 1e-4
    np.testing.assert_allclose(smooth.derivatives(smooth.t_span[0], 0)[0], points[0], atol=1e-5)
    np.testing.assert_allclose(smooth.derivatives(smooth.t_span[1], 0)[0], points[-1], atol=1e-5)
    values = limited_quantities(smooth, TB3, dense_times(smooth))
    for key, value in values.items():
        assert np.max(value) <= caps_of(TB3_LIMITS, 0.9)[key] * (1 + 1e-9), key


def test_spec_and_export():
    traj = flatrack.trajectories.from_path(PATHS["line"], TB3, TB3_LIMITS)
    assert traj.spec == {"kind": "path", "points": 2, "headings": "ignore", "tolerance": 0.0, "lateral_accel_max": None,
                         "limit_fraction": 0.9, "smoothing_window": 0.1}
    assert isinstance(traj, tr.PiecewisePolynomialTrajectory) and traj.max_order == 3


# ----------------------------------------------------------------------------- C core

def test_c_reference_equals_python():
    from flatrack.simulation.backend_c import available, native_reference

    if not available():
        pytest.skip("C extension not built")
    from flatrack._ftk import ffi, lib

    traj = tr.from_path(PATHS["noisy_s_curve"], TB3, TB3_LIMITS)
    native, _keep = native_reference(traj)
    point = ffi.new("ftk_reference_point *")
    for t in np.linspace(0.0, traj.t_span[1], 2001):
        assert lib.ftk_reference_eval(native, t, point) == lib.FTK_OK
        # The same cubic coefficients evaluated by Horner in C and by SciPy: rounding only.
        np.testing.assert_allclose(list(point.ref), traj.derivatives(t, 2).ravel(), rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("points, limits, match", [
    ([[0.0, 0.0]], TB3_LIMITS, "at least two points"),
    ([], TB3_LIMITS, "at least two points"),
    ([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]], TB3_LIMITS, "points 0 and 1 coincide"),
    ([[0.0, 0.0], [float("nan"), 0.0]], TB3_LIMITS, "point 1 is not finite"),
    ([[0.0, 0.0], [1.0, float("inf"), 0.0]], TB3_LIMITS, "all of one length|point 1"),
    ([[0.0, 0.0, 0.0], [1.0, 0.0, math.inf]], TB3_LIMITS, "point 1 is not finite"),
    ([[0.0, 0.0], [1e300, 0.0]], TB3_LIMITS, "point 1 exceeds 1e\\+09 in magnitude"),
    ([[0.0, 0.0], [1.0]], TB3_LIMITS, "all of one length"),
    ([[0.0, 0.0], [1.0, 0.0]], None, "limits are required"),
    ([[0.0, 0.0], [1.0, 0.0]], Limits.preset("turtlebot3_burger"), "a_max is inf"),
    ([[0.0, 0.0], [1.0, 0.0]], Limits(a_max=1.0), "both inf"),
    ([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]], TB3_LIMITS, "turns back on itself between points"),
    ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 1e-4], [0.0, 2e-4]], TB3_LIMITS, "turns back on itself"),
])
def test_bad_input_is_one_line(points, limits, match):
    with pytest.raises(FlatrackError, match=match) as err:
        tr.from_path(points, TB3, limits)
    assert "\n" not in str(err.value)


def test_huge_point_count_is_refused_before_any_work():
    class Huge:
        def __len__(self):
            return 10 ** 12

    with pytest.raises(FlatrackError, match="more than the cap of 1e5"):
        tr.from_path(Huge(), TB3, TB3_LIMITS)
    with pytest.raises(FlatrackError, match="more than the cap"):
        tr.from_path(np.zeros((MAX_PLAN_POSES + 1, 2)), TB3, TB3_LIMITS)


@pytest.mark.parametrize("options, match", [
    ({"headings": "tangent"}, "headings must be one of"),
    ({"headings": "ends"}, "needs points of"),
    ({"limit_fraction": 0.0}, "limit_fraction"),
    ({"limit_fraction": 1.5}, "limit_fraction"),
    ({"smoothing_window": 0.0}, "smoothing_window"),
    ({"lateral_accel_max": -1.0}, "lateral_accel_max"),
    ({"tolerance": -0.01}, "tolerance must be in"),
    ({"tolerance": float("nan")}, "tolerance must be in"),
])
def test_bad_options_are_one_line(options, match):
    with pytest.raises(FlatrackError, match=match):
        tr.from_path(PATHS["line"], TB3, TB3_LIMITS, **options)


def test_segment_count_is_capped(monkeypatch):
    from flatrack.core import path_timing

    # 2 m at the TurtleBot3's speeds: about 300 segments (a 1.3 km path reaches the real cap).
    monkeypatch.setattr(path_timing, "MAX_PATH_SEGMENTS", 100)
    with pytest.raises(FlatrackError, match="spline segments, more than the cap of 100"):
        tr.from_path(PATHS["line"], TB3, TB3_LIMITS)


def test_end_headings_need_an_interpolating_curve():
    with pytest.raises(FlatrackError, match="needs tolerance = 0"):
        tr.from_path([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], TB3, TB3_LIMITS, headings="ends", tolerance=0.01)


def test_robot_must_be_a_differential_drive():
    with pytest.raises(FlatrackError, match="DifferentialDrive"):
        tr.from_path(PATHS["line"], None, TB3_LIMITS)
