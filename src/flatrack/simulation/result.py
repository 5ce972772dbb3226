"""The result of a simulation run: time series, metrics, CSV and JSON output.

Produced by the simulators of this package (continuous, sampled, C backend,
sensor loop); :func:`build_result` assembles one from a run's time series,
adding wheel speeds, the closed-form error and the metrics.

The simulators: :mod:`flatrack.simulation.continuous` (one ODE, DOP853),
:mod:`flatrack.simulation.sampled` (controller at ``rate_hz``, zero-order
hold, a plant), :mod:`flatrack.simulation.backend_c` (the sampled loop in C)
and :mod:`flatrack.simulation.sensing` (the sensor-in-the-loop multi-rate
loop). :func:`flatrack.simulate` picks one for a scenario.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatrack.core.closed_form import closed_form_error, initial_error
from flatrack.core.metrics import tracking_metrics
from flatrack.safe_files import atomic_output
from flatrack.simulation.scenario import Scenario
from flatrack.strict_json import write_json

__all__ = ["SimulationResult", "build_result", "CSV_COLUMNS"]

#: Columns of ``trajectory.csv``, in order (SI units; wheel speeds in rad/s).
CSV_COLUMNS = ("t", "x", "y", "theta", "u", "x_ref", "y_ref", "vx_ref", "vy_ref", "ax_ref", "ay_ref",
               "e_x", "e_y", "e_x_closed_form", "e_y_closed_form", "v", "omega", "wheel_left",
               "wheel_right", "a_t", "a_x", "a_y", "saturated", "near_singular")


@dataclass
class SimulationResult:
    """Time series and metrics of one run.

    Attributes
    ----------
    t : ndarray (N,)
        Time, s.
    state : ndarray (N, 4)
        ``x`` (m), ``y`` (m), ``theta`` (rad, CCW, unwrapped), ``u`` (m/s).
    reference : ndarray (N, 3, 2)
        ``p_d``, ``p_d'``, ``p_d''`` (m, m/s, m/s^2).
    error : ndarray (N, 2)
        ``p - p_d``, m.
    commands : dict of ndarray (N,)
        ``v`` (m/s), ``omega`` (rad/s), ``wheel_left``, ``wheel_right`` (rad/s),
        ``a_t``, ``a_x``, ``a_y`` (m/s^2), ``saturated``, ``near_singular`` (bool).
    closed_form : ndarray (N, 2) or None
        Closed-form error where it applies, m.
    metrics : dict
        See :func:`flatrack.core.metrics.tracking_metrics`.
    scenario : Scenario
    info : dict
        Run details: mode, backend, integrator statistics, notes.
    extra_columns : dict of ndarray (N,)
        Further time series appended to ``trajectory.csv`` after :data:`CSV_COLUMNS`
        (a physics plant's diagnostics).
    """

    t: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    commands: dict
    closed_form: np.ndarray | None
    metrics: dict
    scenario: Scenario
    info: dict = field(default_factory=dict)
    extra_columns: dict = field(default_factory=dict)

    @property
    def x(self) -> np.ndarray:
        """x of the axle midpoint, m (N,)."""
        return self.state[:, 0]

    @property
    def y(self) -> np.ndarray:
        """y of the axle midpoint, m (N,)."""
        return self.state[:, 1]

    @property
    def theta(self) -> np.ndarray:
        """Heading, rad (N,)."""
        return self.state[:, 2]

    @property
    def u(self) -> np.ndarray:
        """Speed state, m/s (N,)."""
        return self.state[:, 3]

    @property
    def error_norm(self) -> np.ndarray:
        """``|p - p_d|`` in m, shape (N,)."""
        return np.hypot(self.error[:, 0], self.error[:, 1])

    def columns(self) -> dict[str, np.ndarray]:
        """All time series by :data:`CSV_COLUMNS` name."""
        ref, cf = self.reference, self.closed_form
        nan = np.full(len(self.t), np.nan)
        cols = {
            "t": self.t, "x": self.x, "y": self.y, "theta": self.theta, "u": self.u,
            "x_ref": ref[:, 0, 0], "y_ref": ref[:, 0, 1], "vx_ref": ref[:, 1, 0], "vy_ref": ref[:, 1, 1],
            "ax_ref": ref[:, 2, 0], "ay_ref": ref[:, 2, 1], "e_x": self.error[:, 0], "e_y": self.error[:, 1],
            "e_x_closed_form": cf[:, 0] if cf is not None else nan,
            "e_y_closed_form": cf[:, 1] if cf is not None else nan,
        }
        for name in ("v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y"):
            cols[name] = self.commands[name]
        cols["saturated"] = self.commands["saturated"].astype(int)
        cols["near_singular"] = self.commands["near_singular"].astype(int)
        for name, values in self.extra_columns.items():
            cols[name] = np.asarray(values, float)
        return cols

    def write_csv(self, path: str | Path) -> None:
        """Write ``trajectory.csv`` (header row, :data:`CSV_COLUMNS`, SI units)."""
        cols = self.columns()
        names = list(cols)
        data = np.column_stack([np.asarray(cols[n], float) for n in names])
        with atomic_output(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            for row in data:
                writer.writerow(["" if math.isnan(v) else repr(float(v)) for v in row])

    def write_metrics(self, path: str | Path) -> None:
        """Write ``metrics.json``: the metrics plus the scenario name and run info (strict JSON, NaN -> null)."""
        payload = dict(self.metrics)
        payload["scenario"] = self.scenario.name
        payload["info"] = self.info
        write_json(path, payload)


def build_result(scenario: Scenario, t, state, ref, cmds, info, *, error=None, metrics=None) -> SimulationResult:
    """Assemble a :class:`SimulationResult` from a run's time series.

    Parameters
    ----------
    scenario : Scenario
    t : ndarray (N,)
        Time, s.
    state : ndarray (N, 4)
        ``x``, ``y`` (m), ``theta`` (rad), ``u`` (m/s).
    ref : ndarray (N, 3, 2)
        Reference position, velocity, acceleration.
    cmds : dict of ndarray (N,)
        ``v``, ``omega``, ``a_t``, ``a_x``, ``a_y``, ``saturated``, ``near_singular``
        (and any per-limit flags).
    info : dict
        Run details; ``mode`` decides whether the closed-form match is measured.
    error : ndarray (N, 2), optional
        ``p - p_d`` (m) if the simulator has it (the C core does); wheel speeds in ``cmds``
        are taken as given likewise.
    metrics : dict, optional
        The :func:`~flatrack.core.metrics.tracking_metrics` of the run if the simulator computed
        them (the C core does; not for continuous mode, whose closed-form match is measured here).
    """
    cfg = scenario.controller
    if error is None:
        error = state[:, :2] - ref[:, 0, :]
    if "wheel_left" in cmds and "wheel_right" in cmds:
        wl, wr = cmds["wheel_left"], cmds["wheel_right"]
    else:
        wl, wr = cfg.robot.wheel_speeds(cmds["v"], cmds["omega"])
    commands = {"v": cmds["v"], "omega": cmds["omega"], "wheel_left": np.asarray(wl, float),
                "wheel_right": np.asarray(wr, float), "a_t": cmds["a_t"], "a_x": cmds["a_x"],
                "a_y": cmds["a_y"], "saturated": cmds["saturated"], "near_singular": cmds["near_singular"]}
    commands.update({k: v for k, v in cmds.items() if k not in commands})
    closed = None
    cf_diff = None
    notes = []
    ini = scenario.initial
    lo, hi = cfg.u_bounds
    u0 = min(max(ini.u, lo), hi)
    e0, de0 = initial_error((ini.x, ini.y), ini.theta, u0, ref[0])
    closed = closed_form_error(cfg.gains, e0, de0, t - t[0])
    applies = not cmds["saturated"].any() and not cmds["near_singular"].any()
    if info.get("mode") == "continuous" and applies:
        cf_diff = float(np.max(np.abs(error - closed)))
    elif info.get("mode") != "continuous":
        notes.append("closed form shown for reference; sampled mode matches it only to O(1/rate_hz)")
    else:
        notes.append("closed form does not apply: a limit or the singular speed |u| < eps was active")
    info["closed_form_applies"] = cf_diff is not None
    if notes:
        info["notes"] = notes
    if metrics is not None and cf_diff is None:
        met = metrics
    else:
        met = tracking_metrics(t, error, commands["v"], commands["omega"], commands["a_x"], commands["a_y"],
                               commands["saturated"], commands["near_singular"],
                               settling_band=scenario.metrics.settling_band,
                               steady_state_window=scenario.metrics.steady_state_window,
                               closed_form_diff=cf_diff)
    return SimulationResult(t=t, state=state, reference=ref, error=error, commands=commands,
                            closed_form=closed, metrics=met, scenario=scenario, info=info)
