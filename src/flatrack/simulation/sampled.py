"""Sampled-data simulation: a controller at ``rate_hz`` driving a plant.

At each sample ``t_k = k / rate_hz`` the controller reads the plant's true
pose, computes a command, and the plant applies it over the sample period
(zero-order hold). By default the controller is the scenario's flatness
tracker (:class:`flatrack.control.flatness.FlatnessController`) and the plant
the kinematic unicycle with the controller's own geometry
(:class:`flatrack.simulation.plants.KinematicUnicycle`, RK4 with
``substeps`` steps per sample); any :class:`~flatrack.control.interface.Controller`
and :class:`~flatrack.simulation.plants.Plant` can be given instead. The
output has one row per sample.
"""

from __future__ import annotations

import numpy as np

from flatrack.control.interface import Measurement
from flatrack.core.law import LIMIT_FLAGS
from flatrack.simulation.controllers import make_controller
from flatrack.simulation.plants import KinematicUnicycle
from flatrack.simulation.result import SimulationResult, build_result
from flatrack.simulation.scenario import Scenario

__all__ = ["simulate_sampled"]

_RECORDED = ("v", "omega", "a_t", "a_x", "a_y")


def simulate_sampled(scenario: Scenario, *, controller=None, plant=None) -> SimulationResult:
    """Simulate the scenario's sampled closed loop.

    Parameters
    ----------
    scenario : Scenario
        Reference, initial state, controller configuration, ``rate_hz``,
        ``substeps`` and ``duration``.
    controller : Controller, optional
        Default: the scenario's (:func:`~flatrack.simulation.controllers.make_controller`).
    plant : Plant, optional
        Default: the scenario's ``plant`` if it has one, else the kinematic
        unicycle with the controller's robot geometry.

    Returns
    -------
    SimulationResult
    """
    sim = scenario.simulation
    ini = scenario.initial
    ctl = controller if controller is not None else make_controller(scenario)
    robot = scenario.controller.robot
    if plant is None:
        plant = (scenario.plant.make(scenario) if scenario.plant is not None
                 else KinematicUnicycle.from_robot(robot, substeps=sim.substeps))
    dt = 1.0 / sim.rate_hz
    n = int(round(sim.duration * sim.rate_hz))
    t = np.arange(n + 1) * dt
    ctl.reset(0.0, ini.u)
    lo, hi = scenario.controller.u_bounds
    wheels = robot.wheel_speeds(min(max(ini.u, lo), hi), 0.0)
    pose = plant.reset(ini.x, ini.y, ini.theta, float(wheels[0]), float(wheels[1]), dt=dt, steps=n)
    state = np.empty((n + 1, 4))
    cmds = {k: np.empty(n + 1) for k in _RECORDED}
    flags = {k: np.zeros(n + 1, bool) for k in LIMIT_FLAGS + ("near_singular",)}
    for k in range(n + 1):
        cmd = ctl.step(t[k], Measurement(pose.x, pose.y, pose.theta, wheel_left=pose.wheel_left,
                                         wheel_right=pose.wheel_right))
        state[k] = (pose.x, pose.y, pose.theta, ctl.speed_state)
        for name in _RECORDED:
            cmds[name][k] = getattr(cmd, name)
        for name in flags:
            flags[name][k] = getattr(cmd, name)
        if k < n:
            pose = plant.advance(cmd, dt)
    cmds.update(flags)
    cmds["saturated"] = np.logical_or.reduce([flags[n] for n in LIMIT_FLAGS])
    ref = np.moveaxis(scenario.trajectory.derivatives(t, 2), -1, 0)
    info = {"mode": "sampled", "backend": "python", "rate_hz": sim.rate_hz, "substeps": sim.substeps,
            "integrator": "RK4 (fixed step, zero-order hold)", "controller": getattr(ctl, "name", type(ctl).__name__),
            "plant": type(plant).__name__}
    if hasattr(ctl, "diagnostics"):
        info["controller_diagnostics"] = ctl.diagnostics()  # e.g. the flat MPC's solves and fallbacks
    result = build_result(scenario, t, state, ref, cmds, info)
    if hasattr(plant, "diagnostics"):
        extra = plant.diagnostics()
        result.metrics.update(extra.metrics)
        result.extra_columns.update(extra.columns)
        result.info["physics"] = extra.info
    return result
