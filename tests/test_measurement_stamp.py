"""Measurement.stamp: optional, finite, and ignored by the controllers' arithmetic (it is for the loop)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatrack import ControllerConfig, DifferentialDrive, FlatnessController, Gains, Measurement
from flatrack.control.composite import SideBySide
from flatrack.core import trajectories

CONFIG = ControllerConfig(Gains.double_root(1.0), DifferentialDrive.preset("turtlebot3_burger"))
REFERENCE = trajectories.circle(radius=1.0, speed=0.1)


def test_the_stamp_is_optional_and_must_be_finite():
    assert Measurement(0.0, 0.0, 0.0).stamp is None
    assert Measurement(0.0, 0.0, 0.0, stamp=12.5).stamp == 12.5
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="measurement stamp must be finite"):
            Measurement(0.0, 0.0, 0.0, stamp=bad)


def test_a_stamped_measurement_gives_the_same_command():
    commands = []
    for stamp in (None, 1234.5):
        ctl = FlatnessController(CONFIG, REFERENCE)
        ctl.reset(0.0, 0.0)
        commands.append([ctl.step(k * 0.02, Measurement(1.1, 0.05 * k, 1.6, stamp=stamp)) for k in range(20)])
    assert commands[0] == commands[1]


def test_a_batch_keeps_one_stamp_for_all_robots():
    seen = []

    class Recorder(FlatnessController):
        def step(self, t, measurement, *, outer_update=True):
            seen.append(measurement.stamp)
            return super().step(t, measurement, outer_update=outer_update)

    ctl = SideBySide([(Recorder(CONFIG, REFERENCE), 2), (Recorder(CONFIG, REFERENCE), 1)])
    ctl.reset(0.0, 0.0, robots=3)
    ones = np.ones(3)
    ctl.step(0.0, Measurement(1.0 * ones, 0.0 * ones, 1.6 * ones, stamp=7.0))
    assert seen == [7.0, 7.0]
