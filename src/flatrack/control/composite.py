"""Several batch controllers side by side in one batch: robots ``[0, n_1)`` run the first, and so on.

A comparison of outer loops under the same sensors, seeds and disturbances can
then be one batch of the sensor-in-the-loop simulator (one pass over the
sensors, estimator and plant) instead of one per controller.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from flatrack.control.interface import Command, Measurement

__all__ = ["SideBySide"]

_MEASUREMENT = tuple(f.name for f in fields(Measurement))
_COMMAND = tuple(f.name for f in fields(Command))


class SideBySide:
    """A batch controller made of batch controllers, each driving a contiguous block of robots.

    Parameters
    ----------
    blocks : sequence of (controller, int)
        Each controller and its number of robots, in robot order.
    """

    def __init__(self, blocks):
        self.blocks = [(ctl, int(n)) for ctl, n in blocks]
        if not self.blocks or any(n < 1 for _, n in self.blocks):
            raise ValueError("SideBySide needs at least one block of at least one robot")
        self.name = " | ".join(getattr(ctl, "name", type(ctl).__name__) for ctl, _ in self.blocks)
        self._bounds = np.cumsum([0] + [n for _, n in self.blocks])
        self._parts = [slice(int(a), int(b)) for a, b in zip(self._bounds[:-1], self._bounds[1:])]

    @property
    def robots(self) -> int:
        """Total number of robots of the batch (a count)."""
        return int(self._bounds[-1])

    @property
    def parts(self) -> list[slice]:
        """The robots of each block, in block order (slices of the batch's robot index)."""
        return list(self._parts)

    def reset(self, t0: float = 0.0, u0=0.0, *, robots: int | None = None) -> None:
        """Reset every block; ``robots`` must be the total (a batch only)."""
        if robots != self.robots:
            raise ValueError(f"SideBySide runs exactly {self.robots} robots (a batch), got robots={robots}")
        u0 = np.broadcast_to(np.asarray(u0, float), (self.robots,))
        for (ctl, n), part in zip(self.blocks, self._parts):
            ctl.reset(t0, u0[part].copy(), robots=n)

    def step(self, t: float, measurement: Measurement, *, outer_update: bool = True) -> Command:
        """Step every block on its robots' part of the measurement; the commands joined."""
        parts = []
        for (ctl, _), part in zip(self.blocks, self._parts):
            values = {}
            for name in _MEASUREMENT:
                value = getattr(measurement, name)
                # The stamp is one time for the whole batch; the other fields have one value per robot.
                values[name] = None if value is None else value[part] if np.ndim(value) else value
            parts.append(ctl.step(t, Measurement(**values), outer_update=outer_update))
        return Command(**{name: np.concatenate([np.asarray(getattr(c, name)) for c in parts]) for name in _COMMAND})

    @property
    def speed_state(self):
        """The blocks' speed states joined, m/s (R,)."""
        return np.concatenate([np.asarray(ctl.speed_state, float) for ctl, _ in self.blocks])
