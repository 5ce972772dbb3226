"""Smoke test: the package imports and the cubic polynomial case matches its closed form."""

import flatrack


def test_polynomial_case_matches_closed_form():
    scenario = flatrack.scenario_from_dict({
        "name": "smoke",
        "trajectory": {"kind": "polynomial", "x": [0.0, 0.15, -1.125e-2, 3.75e-4], "y": [0.0, 0.0, 9e-3, -3e-4]},
        "robot": {"initial": {"x": 0.1, "y": 0.1, "theta": 0.5, "u": 0.5}, "wheel_radius": 0.05,
                  "track_width": 0.26},
        "controller": {"a": 1.2},
        "simulation": {"duration": 5.0},
    })
    result = flatrack.simulate(scenario)
    assert result.metrics["closed_form_max_abs_diff_m"] < 1e-8
