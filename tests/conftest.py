"""Shared helpers for the core test suite.

Every helper here is deterministic; random draws elsewhere use seeded
``numpy.random.default_rng`` generators.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

import flatrack
from flatrack.core import trajectories as tr

DATA_DIR = Path(__file__).parent / "data"

#: The cubic polynomial reference of paper case 4 (ascending powers of t, m).
CUBIC_X = [0.0, 0.15, -1.125e-2, 3.75e-4]
CUBIC_Y = [0.0, 0.0, 9e-3, -3e-4]

#: One trajectory table per analytic kind, as a scenario would give it.
TRAJECTORY_TABLES = {
    "polynomial": {"kind": "polynomial", "x": CUBIC_X, "y": CUBIC_Y},
    "circle": {"kind": "circle", "center": [1.0, 4.0], "radius": 5.0, "speed": 5.0, "phase": -np.pi / 2},
    "sinusoid": {"kind": "sinusoid", "speed": 1.0, "amplitude": 1.0, "omega": 0.5},
    "figure_eight": {"kind": "figure_eight", "x_amplitude": 2.0, "y_amplitude": 1.0, "period": 20.0},
    "superellipse": {"kind": "superellipse", "radius": 2.0, "period": 10.0, "exponent": 16.0},
}


def scenario_dict(trajectory: dict | str = "polynomial", initial: dict | None = None,
                  controller: dict | None = None, simulation: dict | None = None,
                  robot: dict | None = None, **top) -> dict:
    """A scenario table; ``trajectory`` is a table or a key of :data:`TRAJECTORY_TABLES`."""
    traj = copy.deepcopy(TRAJECTORY_TABLES[trajectory]) if isinstance(trajectory, str) else trajectory
    rob = {"wheel_radius": 0.05, "track_width": 0.26, **(robot or {})}
    rob["initial"] = dict(initial or {"x": 0.1, "y": 0.1, "theta": 0.5, "u": 0.5})
    data = {"name": "test", "trajectory": traj, "robot": rob,
            "controller": dict(controller or {"a": 1.2}),
            "simulation": dict(simulation or {"duration": 10.0})}
    data.update(top)
    return data


def make_scenario(*args, **kwargs) -> flatrack.Scenario:
    """:func:`scenario_dict` validated into a :class:`flatrack.Scenario`."""
    return flatrack.scenario_from_dict(scenario_dict(*args, **kwargs))


def trajectory_of_kind(kind: str) -> tr.Trajectory:
    """The reference built from :data:`TRAJECTORY_TABLES` through the scenario loader."""
    return make_scenario(kind).trajectory


@pytest.fixture
def cubic():
    """The paper's cubic polynomial reference (case 4)."""
    return tr.polynomial(CUBIC_X, CUBIC_Y)


def runs_of(path: Path) -> list[str]:
    """Run ids stored in one run file of a sweep's results store."""
    import pyarrow.parquet as pq

    return pq.read_table(path, columns=["run_id"]).column("run_id").to_pylist()


def stored_ids(out: Path) -> list[str]:
    """Every run id in the run files of the results store ``out`` (a sweep's ``--out``), sorted; a run
    stored twice appears twice. Private temporary files (``.tmp-...``) are not run files."""
    return sorted(rid for p in (out / "runs").glob("*.parquet") if not p.name.startswith(".") for rid in runs_of(p))


def netns_unavailable() -> str | None:
    """Why a private network namespace (``unshare -n``, loopback up) cannot be had here, or None.

    The ROS 2 tests run their DDS participants inside one, so that no packet leaves it.
    """
    import shutil  # noqa: PLC0415
    import subprocess  # noqa: PLC0415

    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare and ip (util-linux, iproute2)"
    probe = subprocess.run(["unshare", "-n", "ip", "link", "set", "lo", "up"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"unshare -n is not permitted here ({probe.stderr.strip()[:80]}); CI runs as root"
    return None


def run_in_netns(shell: str, env: dict, timeout: float = 60.0):
    """Run the shell command line ``shell`` in a new private network namespace with its loopback up."""
    import subprocess  # noqa: PLC0415

    return subprocess.run(["unshare", "-n", "sh", "-c", f"ip link set lo up && {shell}"], capture_output=True,
                          text=True, env=env, timeout=timeout)
