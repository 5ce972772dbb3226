"""One closed-loop property per compared controller: it converges on a circle from a small offset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatrack.control.registry import CONTROLLERS, build
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig, Limits
from flatrack.core.robot import DifferentialDrive
from flatrack.simulation.sampled import simulate_sampled
from flatrack.simulation.scenario import InitialState, Scenario, SimulationSettings

RATE = 50.0


def circle_scenario(limits=Limits(), duration=15.0):
    traj = tr.circle((0.0, 0.0), 2.0, 1.0, -math.pi / 2)          # starts at (0, -2) heading 0
    cfg = ControllerConfig(Gains.double_root(1.5), DifferentialDrive(0.05, 0.26), limits=limits)
    return Scenario("circle", traj, InitialState(0.05, -2.05, 0.05, 1.0), cfg,
                    SimulationSettings(duration=duration, mode="sampled", rate_hz=RATE, substeps=5))


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_converges_on_a_circle_from_a_small_offset(name):
    scenario = circle_scenario()
    ctl = build(name, scenario.controller, scenario.trajectory, dt=1.0 / RATE, seed=1)
    result = simulate_sampled(scenario, controller=ctl)
    err = result.error_norm
    assert np.all(np.isfinite(err))
    # In the last 2 s the error is below a tenth of the initial 7 cm (MPPI's sampling noise leaves ~5 mm).
    assert err[-int(2 * RATE):].max() < 0.1 * err[0], name


def test_nmpc_with_inactive_constraints_tracks_a_circle_to_a_millimetre():
    limits = Limits(v_max=3.0, omega_max=3.0, a_max=5.0, wheel_speed_max=200.0)
    scenario = circle_scenario(limits)
    ctl = build("nmpc", scenario.controller, scenario.trajectory, dt=1.0 / RATE)
    result = simulate_sampled(scenario, controller=ctl)
    steady = result.t >= 10.0
    assert result.error_norm[steady].max() <= 1e-3
    assert not result.commands["saturated"][steady].any()
