"""Sensor-based operation: sensor models, estimation, the staged multi-rate loop, disturbances.

- :mod:`.config` -- the configuration values (sensors, estimator, loops, disturbances);
- :mod:`.sensors`, :mod:`.estimators` -- noise streams, faults, heading fusion and
  position estimation, vectorised over a batch of robots;
- :mod:`.loop` -- the simulator (:func:`simulate_batch` for many seeds at once), built
  from the stages sensors -> estimator -> controller -> plant -> recorder.

The TOML sections ``[sensors]``, ``[estimator]``, ``[loops]`` and ``[disturbances]``
are read by :mod:`flatrack.io.sensing_sections`. See ``docs/sensors.md``.
"""

from flatrack.simulation.sensing.config import SensingConfig

__all__ = ["SensingConfig", "BatchResult", "SensingResult", "simulate_batch", "simulate_sensing"]


def __getattr__(name):
    # The loop imports the result and scenario modules, which import this package's config:
    # load it on first use so that importing the config alone stays acyclic and light.
    if name in ("BatchResult", "SensingResult", "simulate_batch", "simulate_sensing"):
        from flatrack.simulation.sensing import loop  # noqa: PLC0415

        return getattr(loop, name)
    raise AttributeError(name)
