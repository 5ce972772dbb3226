"""The public entry points: load a scenario, simulate it.

This module sits above every layer (core, control, simulation, io,
synthesis): it is where a scenario is routed to the simulator it needs, by
its typed fields, so that a :class:`~flatrack.simulation.scenario.Scenario`
built in Python runs exactly like the same scenario loaded from TOML.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from flatrack.errors import FlatrackError
from flatrack.io import scenario as _io
from flatrack.simulation.result import SimulationResult
from flatrack.simulation.scenario import Scenario

__all__ = ["load_scenario", "scenario_from_dict", "simulate", "BACKENDS"]

BACKENDS = ("python", "c", "auto")


def _parse_model(rob):
    from flatrack.synthesis.scenario import parse_robot_model  # noqa: PLC0415 (SymPy only when asked)

    return parse_robot_model(rob)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario TOML file (sensor sections and synthesized models included).

    Raises
    ------
    ScenarioError
        One line naming the file and key for any problem.
    """
    return _io.load_scenario(path, parse_model=_parse_model)


def scenario_from_dict(data: Mapping, source: str = "<dict>", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario table (as loaded from TOML) and build the :class:`Scenario`."""
    return _io.scenario_from_dict(data, source, base_dir, parse_model=_parse_model)


def simulate(scenario: Scenario, *, backend: str = "python", **options) -> SimulationResult:
    """Simulate a scenario.

    Parameters
    ----------
    scenario : Scenario
        From :func:`load_scenario`, :func:`scenario_from_dict` or built in Python.
    backend : {"python", "c", "auto"}
        ``"c"`` runs the sampled loop in the compiled C core (the same results
        to 1e-9 m; a continuous scenario is run sampled at its ``rate_hz``),
        and the sensor loop in C where it applies (the scenario's flatness
        controller on the kinematic plant; otherwise Python, with a note).
        ``"auto"``: the C core for sensor scenarios where it applies, Python
        for everything else (a continuous scenario stays continuous).
    **options
        Passed to the simulator: ``seed`` for sensor-based runs, ``reference``
        for the C backend, ``controller`` and ``plant`` for sampled runs, ``rhs``
        and ``solver`` for continuous runs (the ODE's right-hand side,
        ``"auto"``, ``"c"`` or ``"python"``, and its DOP853, ``"auto"``,
        ``"c"`` or ``"scipy"``; see
        :func:`~flatrack.simulation.continuous.simulate_continuous`: by
        default both are the C core's where the reference has a native
        evaluator).

    Returns
    -------
    SimulationResult
    """
    if not isinstance(scenario, Scenario):
        raise FlatrackError(f"simulate needs a Scenario, got {type(scenario).__name__}")
    if backend not in BACKENDS:
        raise FlatrackError(f"unknown backend {backend!r} ({' or '.join(BACKENDS)})")
    if scenario.model is not None:
        from flatrack.synthesis.simulation import simulate_model  # noqa: PLC0415

        return simulate_model(scenario, backend="python" if backend == "auto" else backend, **options)
    if scenario.sensing is not None:
        from flatrack.simulation.sensing.loop import simulate_sensing  # noqa: PLC0415

        return simulate_sensing(scenario, backend=backend, **options)
    if backend == "auto":
        backend = "python"
    if backend == "c" and scenario.outer_loop is not None:
        raise FlatrackError(f"{scenario.name}: controller.{scenario.outer_loop.key} runs on the python backend only")
    if backend == "c" and (scenario.plant is not None or scenario.controller.wheel_speed_feedback):
        raise FlatrackError(f"{scenario.name}: the C backend runs the kinematic plant and the paper's law only "
                            f"([plant] needs backend python)")
    if backend == "c":
        from flatrack.simulation.backend_c import simulate_c  # noqa: PLC0415 (compiled extension)

        return simulate_c(scenario, **options)
    if scenario.simulation.mode == "continuous":
        unknown = set(options) - {"rhs", "solver"}
        if unknown:
            raise FlatrackError(f"unknown simulation option(s): {', '.join(sorted(unknown))}")
        from flatrack.simulation.continuous import simulate_continuous  # noqa: PLC0415

        return simulate_continuous(scenario, **options)
    unknown = set(options) - {"controller", "plant"}
    if unknown:
        raise FlatrackError(f"unknown simulation option(s): {', '.join(sorted(unknown))}")
    from flatrack.simulation.sampled import simulate_sampled  # noqa: PLC0415

    return simulate_sampled(scenario, **options)
