"""`flatrack.compare` in Python: your own controller objects and factories beside the built-ins."""

from __future__ import annotations

import math

import pytest

import flatrack
from flatrack.control.kanayama import KanayamaController
from flatrack.core import trajectories as tr
from flatrack.core.gains import Gains
from flatrack.core.law import ControllerConfig
from flatrack.core.robot import DifferentialDrive
from flatrack.simulation.scenario import InitialState, Scenario, SimulationSettings


def scenario(name="api circle"):
    traj = tr.circle((0.0, 0.0), 2.0, 1.0, -math.pi / 2)
    cfg = ControllerConfig(Gains.double_root(1.5), DifferentialDrive(0.05, 0.26))
    return Scenario(name, traj, InitialState(0.05, -2.05, 0.0, 1.0), cfg, SimulationSettings(duration=2.0))


class SoftKanayama(KanayamaController):
    """A user's controller: Kanayama's law with a quarter of the lateral gain."""

    name = "soft kanayama"


def test_user_objects_and_factories_run_beside_builtins(tmp_path):
    sc = scenario()
    mine = SoftKanayama(sc.controller, sc.trajectory, dt=0.02, k_y=16.0)

    def factory(s, dt, seed):
        return KanayamaController(s.controller, s.trajectory, dt=dt, k_x=5.0)

    out = flatrack.compare(sc, [mine, factory, "flatness"], out=tmp_path / "out", processes=False, workers=1)
    assert out.done == 3 and out.failed == 0
    assert set(out.table["controller"]) == {"soft kanayama", "factory", "flatness"}
    assert (out.table["status"] == "ok").all()
    assert "soft kanayama" in out.report.read_text()


def test_a_controller_object_is_refused_for_several_scenarios(tmp_path):
    sc = scenario()
    mine = SoftKanayama(sc.controller, sc.trajectory, dt=0.02)
    with pytest.raises(flatrack.FlatrackError, match="factory"):
        flatrack.compare([sc, scenario("other")], [mine], out=tmp_path / "out")


def test_unknown_builtin_option_names_the_key(tmp_path):
    with pytest.raises(flatrack.ScenarioError, match=r"controllers\[0\]\.b_factor"):
        flatrack.compare(scenario(), [{"name": "ramsete", "b_factor": 2.0}], out=tmp_path / "out")
