"""The outer-loop analysis against transfer functions computed by hand, and ``flatrack analyze``."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatrack.control.analysis import (FREQUENCIES, OuterLoop, analyse_loop, frequency_response, outer_loop_system,
                                       standard_loops)
from flatrack.control.observer import ObserverConfig
from flatrack.core.gains import Gains

ROOT = Path(__file__).resolve().parents[1]
S = 1j * np.array([0.0, 0.03, 0.4, 1.0, 2.7, 11.0, 140.0])


def response(loop, column):
    return np.asarray(outer_loop_system(loop)(S))[0, column]


def test_pd_and_pid_transfer_functions():
    kp, kd, ki = 1.44, 2.4, 0.5
    pd, pid = Gains(kp=kp, kd=kd), Gains(kp=kp, kd=kd, ki=ki)
    den = S ** 2 + kd * S + kp
    np.testing.assert_allclose(response(OuterLoop("pd", pd), 0), 1 / den, rtol=1e-10)
    np.testing.assert_allclose(response(OuterLoop("pd", pd), 1), -kp / den, rtol=1e-10)
    s = S[1:]                                 # PID: E/D has a zero at s = 0
    den3 = s ** 3 + kd * s ** 2 + kp * s + ki
    np.testing.assert_allclose(np.asarray(outer_loop_system(OuterLoop("pid", pid))(s))[0, 0], s / den3, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(outer_loop_system(OuterLoop("pid", pid))(s))[0, 1],
                               -(kp * s + ki) / den3, rtol=1e-10)


def test_observer_transfer_functions_by_hand():
    """Order 1, gains (3w, 3w^2, w^3); derivation in docs/robust.md."""
    kp, kd, w = 1.44, 2.4, 5.0
    l1, l2, l3 = 3 * w, 3 * w ** 2, w ** 3
    s = S
    loop = OuterLoop("obs", Gains(kp=kp, kd=kd), ObserverConfig(w, 1))
    delta = (s + w) ** 3
    closed = s ** 2 + kd * s + kp
    quad = s ** 2 + (l1 + kd) * s + kd * l1 + l2
    np.testing.assert_allclose(response(loop, 0), s * quad / (delta * closed), atol=1e-14, rtol=1e-9)
    eps_p = -(l1 * s ** 2 + l2 * s + l3) / delta
    noise = (quad * eps_p + (l1 * s + kd * l1 + l2) - kp) / closed
    np.testing.assert_allclose(response(loop, 1), noise, rtol=1e-9)


def test_criteria_and_norms():
    g = Gains.double_root(1.2)
    pd = analyse_loop(OuterLoop("pd", g))
    assert pd.hurwitz and pd.criterion2
    np.testing.assert_allclose(sorted(pd.poles.real), [-1.2, -1.2], atol=1e-6)
    assert pd.disturbance_margin == pytest.approx(g.disturbance_margin(), rel=1e-5)
    assert pd.dc_disturbance == pytest.approx(1 / g.kp)
    # ||b0 / (s^2 + a1 s + a0)||_2^2 = b0^2 / (2 a1 a0)
    assert pd.noise_h2 == pytest.approx(math.sqrt(g.kp / (2 * g.kd)), rel=1e-9)
    obs = analyse_loop(OuterLoop("obs", g, ObserverConfig(6.0, 2)))
    assert obs.hurwitz and obs.dc_disturbance == pytest.approx(0.0, abs=1e-12)
    assert np.sum(np.abs(obs.poles + 6.0) < 0.05) == 4 and np.sum(np.abs(obs.poles + 1.2) < 1e-3) == 2
    # A slow observer on a fast loop amplifies disturbances near its bandwidth: Criterion 2 fails.
    slow = analyse_loop(OuterLoop("slow", g, ObserverConfig(0.1, 1)))
    assert slow.hurwitz and not slow.criterion2
    unstable = analyse_loop(OuterLoop("bad", Gains.unchecked(kp=1.0, kd=-0.5)))
    assert not unstable.hurwitz and unstable.noise_h2 == math.inf


def test_wheel_radius_error_prediction():
    g = Gains.double_root(1.2)
    delta, speed = 0.05, 5.0
    line = analyse_loop(OuterLoop("pd", g), delta=delta, speed=speed, path_rate=0.0)
    assert line.mismatch_error_m == pytest.approx(g.kd * speed * delta / ((1 + delta) * g.kp), rel=1e-9)
    assert analyse_loop(OuterLoop("obs", g, ObserverConfig(4.0)), delta=delta, speed=speed,
                        path_rate=0.0).mismatch_error_m == pytest.approx(0.0, abs=1e-12)
    omega = 1.0
    circle = analyse_loop(OuterLoop("pd", g), delta=delta, speed=speed, path_rate=omega)
    w = speed * delta / (1 + delta)
    d_n = speed * omega * (1 - 1 / (1 + delta) ** 2)
    expected = abs(g.kd * w + 1j * d_n) / abs(g.kp - omega ** 2 + 1j * g.kd * omega)
    assert circle.mismatch_error_m == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("loop", [OuterLoop("pd", Gains.double_root(1.2)), OuterLoop("pid", Gains.triple_root(0.8)),
                                  OuterLoop("obs1", Gains.double_root(1.2), ObserverConfig(6.0, 1)),
                                  OuterLoop("obs2", Gains.triple_root(2.0), ObserverConfig(3.0, 2)),
                                  OuterLoop("unstable", Gains.unchecked(kp=1.0, kd=-0.5))], ids=lambda lp: lp.name)
def test_numpy_figures_equal_python_control(loop):
    """The analysis evaluates the loop's exact transfer functions; python-control's StateSpace (an
    independent implementation, in floating point) gives the same response and DC gain to rounding
    (1e-10 relative) and the same characteristic polynomial to 1e-9 relative. The poles themselves
    are compared through the polynomial: a root repeated m times is conditioned as eps^(1/m), and
    python-control's eigenvalues split the observer's quadruple root by 3e-3 |p| where the analysis's
    (from the exact square-free factors) are exact."""
    sys = outer_loop_system(loop)
    s = 1j * FREQUENCIES[::50]
    np.testing.assert_allclose(frequency_response(loop, s), np.asarray(sys(s))[0].T, rtol=1e-10, atol=1e-14)
    a = analyse_loop(loop, transfer_functions=False)
    np.testing.assert_allclose(np.real(np.poly(a.poles)), np.real(np.poly(np.asarray(sys.poles()))), rtol=1e-9,
                               atol=1e-12)
    if a.hurwitz:
        assert a.dc_disturbance == pytest.approx(float(np.real(np.asarray(sys.dcgain())[0, 0])), rel=1e-10, abs=1e-14)
    assert "transfer_functions" not in a.extra and "transfer_functions" in analyse_loop(loop).extra


def test_report_analysis_does_not_import_python_control():
    code = ("import sys\nfrom flatrack.apps.robust_report import observer_analysis\nobserver_analysis()\n"
            "print('control' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert out.stdout.strip() == "False"


def test_standard_loops():
    loops = standard_loops(Gains.double_root(2.0))
    assert [lp.name.split(" ")[0] for lp in loops] == ["PD", "PID", "PD", "PID"]
    assert loops[1].gains == Gains.triple_root(2.0) and loops[2].observer == ObserverConfig(10.0, 1)


def _cli(*args, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run([sys.executable, "-m", "flatrack.apps.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300)


def test_cli_analyze(tmp_path):
    scenario = ROOT / "src/flatrack/scenarios/robust/circle_observer.toml"
    proc = _cli("analyze", str(scenario), "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "Criterion 1 (Hurwitz): holds" in proc.stdout and "E/D = " in proc.stdout
    data = json.loads((tmp_path / "analysis.json").read_text())
    assert [lp["name"].split(" ")[0] for lp in data["loops"]] == ["PD", "PID", "PD", "PID"]
    assert data["loops"][2]["observer"] == {"bandwidth": 6.0, "order": 2}
    assert data["reference_speed_m_s"] == pytest.approx(5.0) and data["reference_path_rate_rad_s"] == pytest.approx(1.0)
    assert (tmp_path / "bode_disturbance.png").stat().st_size > 0 and (tmp_path / "bode_noise.png").exists()
    bad = _cli("analyze", str(scenario), "--out", str(tmp_path), "--delta", "3")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--delta" in bad.stderr
