"""Tracking metrics on synthetic signals with known values.

The grid is t = 0..10 s at dt = 1e-3 s. Integrals use the trapezoid rule,
whose error for these smooth signals is about ``T dt^2 / 12 max|f''|`` < 1e-6,
hence the 1e-6 tolerances; grid-quantised quantities (settling time, time
flags) are exact to one sample, dt.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatrack.core.metrics import METRIC_KEYS, settling_time, tracking_metrics

DT = 1e-3
T = np.linspace(0.0, 10.0, 10001)
DECAY = np.exp(-T)
ZEROS = np.zeros_like(T)
FALSE = np.zeros_like(T, dtype=bool)

#: Keys the issue promises in metrics.json.
INTERFACE_KEYS = ("max_deviation_m", "settling_time_s", "settling_band_m", "steady_state_mean_error_m",
                  "rms_error_m", "iae_m_s", "final_error_m", "closed_form_max_abs_diff_m",
                  "peak_radial_accel_m_s2", "mean_radial_accel_m_s2", "time_saturated_s",
                  "time_near_singular_s")


def metrics_for(error_norm=DECAY, v=ZEROS, omega=ZEROS, a_x=ZEROS, a_y=ZEROS, saturated=FALSE,
                near_singular=FALSE, direction=(0.6, 0.8), **kwargs):
    # Spread the norm over both axes: the metrics must use |e|, not one component.
    error = np.column_stack([direction[0] * error_norm, direction[1] * error_norm])
    return tracking_metrics(T, error, v, omega, a_x, a_y, saturated, near_singular, **kwargs)


def test_all_keys_present():
    m = metrics_for()
    assert set(METRIC_KEYS) <= set(m)
    assert set(INTERFACE_KEYS) <= set(METRIC_KEYS)


def test_error_integrals_of_a_decaying_exponential():
    m = metrics_for()
    assert m["max_deviation_m"] == pytest.approx(1.0, abs=1e-15)
    assert m["final_error_m"] == pytest.approx(math.exp(-10), rel=1e-12)
    assert m["iae_m_s"] == pytest.approx(1 - math.exp(-10), abs=1e-6)
    ise = (1 - math.exp(-20)) / 2
    assert m["ise_m2_s"] == pytest.approx(ise, abs=1e-6)
    assert m["rms_error_m"] == pytest.approx(math.sqrt(ise / 10.0), abs=1e-6)
    assert m["duration_s"] == 10.0


@pytest.mark.parametrize("band", [0.01, 0.1, 0.5])
def test_settling_time_of_a_decaying_exponential(band):
    m = metrics_for(settling_band=band)
    # |e| = exp(-t) leaves the band for good at t = ln(1 / band).
    assert m["settling_time_s"] == pytest.approx(math.log(1 / band), abs=DT)
    assert m["settling_band_m"] == band


def test_settling_time_uses_the_last_exit_not_the_first_entry():
    # Inside the band early (t < 1), outside again at t = 5, then inside.
    err = np.where(T < 1.0, 0.001, np.where(np.abs(T - 5.0) < 0.5, 0.5, 0.001))
    assert settling_time(T, err, 0.01) == pytest.approx(5.5, abs=DT)
    # Never settles: outside at the last sample.
    assert settling_time(T, np.where(T > 9.0, 1.0, 0.0), 0.01) is None
    # Always inside.
    assert settling_time(T, ZEROS, 0.01) == 0.0


@pytest.mark.parametrize("window, start", [(None, 7.5), (2.0, 8.0), (50.0, 0.0)])
def test_steady_state_mean_over_the_stated_window(window, start):
    m = metrics_for(error_norm=0.1 * T, steady_state_window=window)
    # Mean of a linear ramp over [start, 10] is its midpoint value; default window: last quarter.
    assert m["steady_state_mean_error_m"] == pytest.approx(0.1 * (start + 10) / 2, rel=1e-9)
    assert m["steady_state_window_s"] == pytest.approx(10.0 - start)


def test_radial_acceleration_and_effort():
    v = np.full_like(T, 2.0)
    omega = T / 10.0
    m = metrics_for(v=v, omega=-omega, a_x=np.ones_like(T), a_y=np.full_like(T, -2.0))
    # |v omega| = 0.2 t: peak 2 at t = 10, mean 1 (uniform grid).
    assert m["peak_radial_accel_m_s2"] == pytest.approx(2.0, rel=1e-12)
    assert m["mean_radial_accel_m_s2"] == pytest.approx(1.0, rel=1e-12)
    # Effort: integral of |a|^2 = 5 (m/s^2)^2 over 10 s.
    assert m["control_effort_m2_s3"] == pytest.approx(50.0, rel=1e-12)


def test_time_in_saturation_and_near_singular():
    m = metrics_for(saturated=T < 3.0, near_singular=(T >= 5.0) & (T < 6.0))
    assert m["time_saturated_s"] == pytest.approx(3.0, abs=DT)
    assert m["time_near_singular_s"] == pytest.approx(1.0, abs=DT)
    assert metrics_for()["time_saturated_s"] == 0.0


@pytest.mark.parametrize("value, expected", [(None, None), (math.nan, None), (math.inf, None), (3e-10, 3e-10)])
def test_closed_form_difference_is_null_where_it_does_not_apply(value, expected):
    assert metrics_for(closed_form_diff=value)["closed_form_max_abs_diff_m"] == expected


def test_settling_time_is_the_first_sample_inside_for_good():
    t = np.arange(6) * 0.5
    err = np.array([0.5, 0.2, 0.001, 0.02, 0.001, 0.0])
    # Last sample outside 0.01 m is at t = 1.5 s; from t = 2.0 s on it stays inside.
    assert settling_time(t, err, 0.01) == 2.0
    assert settling_time(t, err, 0.3) == 0.5
