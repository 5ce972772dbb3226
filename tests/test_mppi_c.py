"""MPPI's C rollouts (``ftk_mppi_iterate``, ``ftk_mppi_clip``) against the numpy implementation.

The numpy path of :class:`flatrack.control.mppi.MPPIController` (``rollouts = "numpy"``) is the
oracle: on the same seeded draws both paths clip the same samples, roll them out with the same
midpoint rule and weight them the same way. They differ by rounding only: numpy sums a row of the
cost in a different order (pairwise, unrolled) than C (left to right), and numpy's cos/sin may
differ from libm's by an ulp; C rotates the midpoint heading's (cos, sin) from step to step by a
series exact to rounding where the heading changes by 0.5 rad or less (a rounding per step). Each cost is a sum of 30 positive terms and a small signed control
term, so the difference is a few ulp of the cost: 1e-12 relative is four orders above it and far
below any figure that matters. The weights are ``exp(-(S - min S) / 0.3)`` of those costs, so the
update differs by the same relative amount times the costs' spread over the temperature; the plan
is compared relative to its scale (m/s, rad/s) for the same reason.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatrack import ControllerConfig, DifferentialDrive, Gains, Measurement, trajectories
from flatrack.control import c_core
from flatrack.control.common import OptionError
from flatrack.control.mppi import MPPIController
from flatrack.core.law import Limits
from flatrack.core.limits import MAX_MPPI_ROLLOUT_STEPS
from flatrack.simulation.plants import rk4_unicycle

pytestmark = pytest.mark.skipif(not c_core.available("ftk_mppi_iterate"), reason="the C core is not built")

DT = 0.02
ROBOT = DifferentialDrive(wheel_radius=0.05, track_width=0.26)
REFERENCE = trajectories.circle(center=(0.0, 0.0), radius=2.0, speed=1.0, phase=-math.pi / 2)
RTOL = 1e-12
#: Limits that bind on the samples (a_max between steps, the turn rate, the wheel speeds).
TIGHT = Limits(v_max=1.2, omega_max=1.0, a_max=1.5, wheel_speed_max=26.0)


def pair(config, **options):
    """The C and numpy controllers of the same options."""
    return (MPPIController(config, REFERENCE, dt=DT, seed=4, rollouts="c", **options),
            MPPIController(config, REFERENCE, dt=DT, seed=4, rollouts="numpy", **options))


def inputs(ctl, t: float, heading: float):
    """The reference samples (heading continuous with ``heading``) and the clipped plan at ``t``."""
    pose = ctl.reference.poses(ctl._sample_times(t))
    shift = 2.0 * math.pi * round((heading - pose.theta[0]) / (2.0 * math.pi))
    ref = {"x": pose.x, "y": pose.y, "theta": pose.theta + shift, "v": pose.v, "omega": pose.omega}
    plan = np.column_stack([ref["v"][:-1], ref["omega"][:-1]])
    return ref, plan


@pytest.mark.parametrize("limits", [Limits(), TIGHT], ids=["no limits", "tight limits"])
@pytest.mark.parametrize("direction", ["forward", "bidirectional"])
def test_one_iteration_equals_numpy_on_seeded_draws(limits, direction):
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT, limits=limits, direction=direction)
    c, py = pair(cfg)
    rng = np.random.default_rng(11)
    # heading 2 turns away from the reference's: the heading error wraps
    for t, x0, v_prev in ((0.0, (0.3, -2.2, 0.2 + 4 * math.pi), 0.0), (3.1, (1.5, -1.0, 1.1), 1.0)):
        ref, plan = inputs(c, t, x0[2])
        plan_c = c._kernel.clip(plan, v_prev, DT)
        plan_py = py._clip(plan[None], v_prev, DT)[0]
        np.testing.assert_allclose(plan_c, plan_py, rtol=0, atol=1e-15)
        noise = rng.standard_normal((1000, 30, 2), dtype=np.float32)
        new_c, cost_c = c._iterate(x0, plan_c, noise, ref, v_prev, DT)
        new_py, cost_py = py._iterate_numpy(x0, plan_py, noise, ref, v_prev, DT)
        np.testing.assert_allclose(cost_c, cost_py, rtol=RTOL, atol=0)
        np.testing.assert_allclose(new_c, new_py, rtol=0, atol=RTOL * max(1.0, np.abs(new_py).max()))
        # the samples' clipped controls, which C returns in the noise buffer
        controls = py._clip(plan_py[None] + noise * py._std, v_prev, DT)
        np.testing.assert_allclose(c._kernel.samples, controls, rtol=0, atol=1e-15)
        assert np.ptp(cost_py) > 1.0          # the draws spread the costs: the weights are not uniform
        if limits is TIGHT:                   # the limits bind on the samples
            assert np.isclose(np.abs(controls[..., 1]).max(), TIGHT.omega_max)


def test_fast_turns_equal_numpy():
    """Turn-rate noise of 20 rad/s: the midpoint heading changes by more than the 0.5 rad up to which
    C rotates it by a series, so C calls cos and sin there (both branches meet in one sequence)."""
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT)
    c, py = pair(cfg, omega_std=20.0, samples=200)
    ref, plan = inputs(c, 1.0, 0.0)
    noise = np.random.default_rng(5).standard_normal((200, 30, 2), dtype=np.float32)
    turns = 0.5 * c.h * np.abs(plan[None, 1:, 1] + noise[:, 1:, 1] * 20.0 + plan[None, :-1, 1] + noise[:, :-1, 1] * 20.0)
    assert (turns > 0.5).mean() > 0.3 and (turns <= 0.5).mean() > 0.3
    new_c, cost_c = c._iterate((0.3, -2.2, 0.2), plan, noise, ref, 1.0, DT)
    new_py, cost_py = py._iterate_numpy((0.3, -2.2, 0.2), plan, noise, ref, 1.0, DT)
    np.testing.assert_allclose(cost_c, cost_py, rtol=RTOL, atol=0)
    np.testing.assert_allclose(new_c, new_py, rtol=0, atol=RTOL * max(1.0, np.abs(new_py).max()))


def test_a_run_equals_numpy():
    """Forty steps of the closed loop: both paths draw the same noise and send the same commands."""
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT, limits=TIGHT)
    ctls = pair(cfg, samples=300, horizon=20)
    states = [(0.3, -2.2, 0.2), (0.3, -2.2, 0.2)]
    for ctl in ctls:
        ctl.reset(0.0, 1.0)
    for k in range(40):
        cmds = [ctl.step(k * DT, Measurement(x=s[0], y=s[1], theta=s[2])) for ctl, s in zip(ctls, states)]
        assert cmds[0].v == pytest.approx(cmds[1].v, rel=RTOL, abs=1e-14)
        assert cmds[0].omega == pytest.approx(cmds[1].omega, rel=RTOL, abs=1e-14)
        states = [rk4_unicycle(*s, cmd.v, cmd.omega, DT, 5) for s, cmd in zip(states, cmds)]


def test_the_c_path_reaches_the_reference_under_limits():
    """From 0.36 m and 0.2 rad off the circle at rest, on a robot with tight limits, within 0.05 m
    after 10 s (200 samples of 15 steps leave sampling noise of about 0.01 m), every command within
    the limits (the samples are clipped to them, see above)."""
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT, limits=TIGHT)
    ctl = MPPIController(cfg, REFERENCE, dt=DT, seed=1, rollouts="c", samples=200, horizon=15)
    assert ctl._kernel is not None
    x, y, theta = 0.3, -2.2, 0.2
    ctl.reset(0.0, 0.0)
    for k in range(501):
        cmd = ctl.step(k * DT, Measurement(x=x, y=y, theta=theta))
        assert abs(cmd.omega) <= TIGHT.omega_max and abs(cmd.a_t) <= TIGHT.a_max * (1 + 1e-12)
        assert max(abs(cmd.wheel_left), abs(cmd.wheel_right)) <= TIGHT.wheel_speed_max * (1 + 1e-12)
        x, y, theta = rk4_unicycle(x, y, theta, cmd.v, cmd.omega, DT, 5)
    p = REFERENCE.derivatives(500 * DT, 0)[0]
    assert math.hypot(x - p[0], y - p[1]) < 0.05, math.hypot(x - p[0], y - p[1])


def test_what_c_refuses_goes_through_numpy():
    """A non-finite pose or cost (C: FTK_ERR_NONFINITE, plan unchanged) takes the numpy path, whose
    non-finite plan the limits then hold (the step's measurement check refuses a non-finite pose
    before this)."""
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT)
    c, py = pair(cfg, samples=50, horizon=10)
    ref, plan = inputs(c, 0.0, 0.0)
    noise = np.random.default_rng(0).standard_normal((50, 10, 2), dtype=np.float32)
    bad = (math.nan, -2.0, 0.0)
    assert c._kernel.iterate(bad, plan, noise, ref, 0.0, DT) is None
    via_c, via_numpy = c._iterate(bad, plan, noise, ref, 0.0, DT), py._iterate_numpy(bad, plan, noise, ref, 0.0, DT)
    np.testing.assert_array_equal(via_c[1], via_numpy[1])
    assert np.isnan(via_c[0]).all()


def test_work_cap_names_the_option():
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT)
    with pytest.raises(OptionError, match=r"^iterations: samples x horizon x iterations = 1000 x 30 x 1e9"):
        MPPIController(cfg, REFERENCE, dt=DT, iterations=1e9)
    with pytest.raises(OptionError, match="^samples: .* over the cap of 5e6"):
        MPPIController(cfg, REFERENCE, dt=DT, samples=10 ** 6, horizon=10)
    # at the cap exactly: accepted (not run)
    MPPIController(cfg, REFERENCE, dt=DT, samples=MAX_MPPI_ROLLOUT_STEPS // 50, horizon=50)
    # one cap in both languages: C refuses one iteration over it
    assert int(c_core.lib.FTK_MAX_MPPI_ROLLOUT_STEPS) == MAX_MPPI_ROLLOUT_STEPS


def test_rollouts_option():
    cfg = ControllerConfig(Gains.double_root(1.2), ROBOT)
    assert MPPIController(cfg, REFERENCE, dt=DT)._kernel is not None          # auto: C when built
    assert MPPIController(cfg, REFERENCE, dt=DT, rollouts="numpy")._kernel is None
    with pytest.raises(OptionError, match="^rollouts: must be one of auto, c, numpy"):
        MPPIController(cfg, REFERENCE, dt=DT, rollouts="gpu")


def test_cli_refuses_a_work_count_over_the_cap_in_one_line(tmp_path, capsys):
    """``iterations = 1e9`` (which used to hang the comparison) is one line, exit 2, before any run."""
    from flatrack.apps.cli import main
    from flatrack.apps.compare import load_compare

    scenario = load_compare("paper").scenarios[0].path
    (tmp_path / "c.toml").write_text(f'scenarios = ["{scenario}"]\ncontrollers = [{{ name = "mppi", iterations = 1e9 }}]\n')
    assert main(["compare", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "controllers[0].iterations" in err and "over the cap of 5e6" in err
    assert not (tmp_path / "out" / "runs").exists()
