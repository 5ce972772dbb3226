"""``flatrack compare --backend c``: the C-capable runs in C give the Python runs' figures; the rest fall back."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

import flatrack
from flatrack.apps.cli import main
from flatrack.control.kanayama import KanayamaController
from flatrack.apps.compare import c_capable, load_compare, run_one
from flatrack.simulation import backend_c

pytestmark = pytest.mark.skipif(not backend_c.available(), reason="the C core is not built")

C_PEERS = ("kanayama", "ramsete", "feedforward", "pure_pursuit", "ltv_lqr")
METRICS = ("rms_error_m", "max_deviation_m", "iae_m_s", "final_error_m", "steady_state_mean_error_m",
           "effort_m2_s3", "correction_effort_m2_s3", "peak_accel_m_s2", "share_accel_limited",
           "share_turn_rate_limited", "share_speed_limited", "share_wheel_limited")


class _Kanayama(KanayamaController):
    """A user's subclass of a peer: its step may differ from the C twin's, so it runs in Python."""


def wrapped(scenario, dt, seed):
    return _Kanayama(scenario.controller, scenario.trajectory, dt=dt)


def _paper_scenarios(n=2):
    plan = load_compare("paper")
    return [s.path for s in plan.scenarios[:n]]


def _close(a, b) -> bool:
    # The C peers equal the Python ones to ~1e-14 per step (tests/test_peers_c.py, 1e-12 on shared vectors) and
    # the plant's RK4 is the same arithmetic; the metrics are sums and maxima over ~1000 such samples, so 1e-9
    # relative (1e-12 absolute for figures that are 0, e.g. a limit never hit) leaves three orders of margin on
    # these two cases at the default gains. (A loop that saturates hard amplifies the 1e-14: case 6 at 4x gains
    # agrees only to ~1e-3 in effort; that is the loop's sensitivity, not the backend, so it is not tested here.)
    if a is None or b is None:
        return a is b
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


def test_c_rows_equal_python_rows(tmp_path):
    controllers = list(C_PEERS) + ["flatness", {"name": "flatness", "label": "flatness a=2", "a": 2.0}, wrapped]
    out = {b: flatrack.compare(_paper_scenarios(), controllers, out=tmp_path / b, backend=b, processes=False,
                               workers=1, plots=False).table.set_index(["scenario", "controller"]).sort_index()
           for b in ("python", "c")}
    py, c = out["python"], out["c"]
    assert list(py.index) == list(c.index) and len(py) == 2 * len(controllers)
    assert (py["backend"] == "python").all()
    for (scen, ctl), row in c[c["controller_name"] != ""].iterrows():
        assert row["backend"] == "c", (scen, ctl)
        for key in METRICS:
            assert _close(row[key], py.loc[(scen, ctl), key]), (scen, ctl, key, row[key], py.loc[(scen, ctl), key])
        assert row["failure"] == py.loc[(scen, ctl), "failure"]
    # One step's figure for a C run is its wall time / steps: the same at every percentile.
    crow = c[c["backend"] == "c"].iloc[0]
    assert crow["compute_p50_us"] == crow["compute_p99_us"] == crow["compute_max_us"] > 0
    report = (tmp_path / "c" / "comparison.md").read_text()
    assert (c.loc[c["controller_name"] == "", "backend"] == "python").all()     # a user's controller: Python
    assert f"Backend c: {2 * (len(controllers) - 1)} of {2 * len(controllers)} runs ran in C" in report
    assert "Backend c" not in (tmp_path / "python" / "comparison.md").read_text()


def test_sensing_plant_and_wrapped_runs_fall_back():
    plan = load_compare("stress")
    plan.backend = "c"
    entry = next(c for c in plan.controllers if c.name == "kanayama")
    for label in ("actuator delay 100 ms",):
        scen = next(s for s in plan.scenarios if s.label == label)
        scenario, dt = plan.loop_settings(scen.load())
        assert scenario.sensing is not None        # the delay is a disturbance of the sensing loop
        assert not c_capable(scenario, entry.build(scenario, dt, 0))
        row, _ = run_one(plan, scenario, dt, entry, 0)
        assert row["backend"] == "python"
    sensed = [s for s in plan.scenarios if s.load().sensing is not None]
    assert len(sensed) >= 2                        # the delay and the sensor-set scenarios
    for scen in sensed:
        scenario, dt = plan.loop_settings(scen.load())
        assert not c_capable(scenario, entry.build(scenario, dt, 0)), scen.label
    paper = load_compare("paper")
    scenario, dt = paper.loop_settings(paper.scenarios[0].load())
    ctl = next(c for c in paper.controllers if c.name == "kanayama").build(scenario, dt, 0)
    assert c_capable(scenario, ctl)
    assert not c_capable(scenario, type("Sub", (type(ctl),), {})(scenario.controller, scenario.trajectory, dt=dt))
    flat = next(c for c in paper.controllers if c.name == "flatness").build(scenario, dt, 0)
    assert c_capable(scenario, flat)
    mppi = next(c for c in paper.controllers if c.name == "mppi").build(scenario, dt, 0)
    assert not c_capable(scenario, mppi)
    assert not c_capable(replace(scenario, plant=object()), ctl)      # any plant runs in Python


def test_backend_default_is_python_and_bad_values_are_one_line(tmp_path, capsys):
    assert flatrack.compare.__kwdefaults__["backend"] == "python"
    with pytest.raises(flatrack.FlatrackError, match="backend must be one of python, c"):
        flatrack.compare(_paper_scenarios(1), ["kanayama"], out=tmp_path / "o", backend="fortran")
    with pytest.raises(SystemExit) as exc:
        main(["compare", "paper", "--out", str(tmp_path / "o"), "--backend", "fortran"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--backend" in err[0] and "fortran" in err[0]


def test_a_files_backend_key_is_read_and_checked_and_the_shipped_suites_set_c():
    from flatrack.apps.compare import SUITES, compare_from_dict  # noqa: PLC0415
    from flatrack.errors import ScenarioError  # noqa: PLC0415

    base = {"scenarios": ["paper"], "controllers": ["kanayama"]}
    assert compare_from_dict(dict(base)).backend == "python"
    assert compare_from_dict({**base, "backend": "c"}).backend == "c"
    with pytest.raises(ScenarioError, match="backend"):
        compare_from_dict({**base, "backend": "fortran"})
    for suite in SUITES:
        assert load_compare(suite).backend == "c", suite
