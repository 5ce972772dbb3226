"""The controller a scenario runs: the flatness tracker, or the outer loop its ``outer_loop`` names."""

from __future__ import annotations

from flatrack.control.flatness import FlatnessController
from flatrack.simulation.scenario import Scenario

__all__ = ["make_controller"]


def make_controller(scenario: Scenario):
    """A new controller for the scenario (its configuration, reference and outer loop).

    Returns
    -------
    Controller
        :class:`~flatrack.control.flatness.FlatnessController` when
        ``scenario.outer_loop`` is None, else ``scenario.outer_loop.make(...)``.
    """
    if scenario.outer_loop is None:
        return FlatnessController(scenario.controller, scenario.trajectory)
    return scenario.outer_loop.make(scenario.controller, scenario.trajectory)
