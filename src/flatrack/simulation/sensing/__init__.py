"""Sensor-based operation: sensor models, estimation, multi-rate loops, disturbances and faults.

- :mod:`.config` -- the configuration values (sensors, estimator, loops, disturbances);
- :mod:`.scenario` -- the scenario sections ``[sensors]``, ``[estimator]``, ``[loops]``,
  ``[disturbances]`` and the routing of such scenarios to :func:`simulate_sensing`;
- :mod:`.sensors`, :mod:`.estimators` -- noise streams, faults, heading fusion and
  position estimation, vectorised over a batch of robots;
- :mod:`.loop` -- the simulator (:func:`simulate_batch` for many seeds at once);
- :mod:`.report` -- the sensor-based section of ``flatrack paper``.

See ``docs/sensors.md``.
"""

from flatrack.simulation.sensing.config import SensingConfig
from flatrack.simulation.sensing.loop import BatchResult, SensingResult, simulate_batch, simulate_sensing

__all__ = ["SensingConfig", "BatchResult", "SensingResult", "simulate_batch", "simulate_sensing"]
