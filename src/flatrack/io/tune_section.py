"""The ``[tune]`` table of a scenario: what ``flatrack tune`` assumes beyond the scenario itself.

::

    [tune.initial_error]           # how far off the scenario's initial state the robot may start
    distribution = "box"           # or "normal"
    x = 0.1                        # m: half-width (box) or std (normal)
    y = 0.1                        # m
    theta = 0.3                    # rad
    u = 0.0                        # m/s
    # confidence = 0.95            # normal: cover the box holding every component with this probability
    samples = 16                   # seeded draws checked besides the box's extreme states
    seed = 0

Each key's default and range are its declaration in :mod:`flatrack.core.parameters`; a problem
is one :class:`~flatrack.errors.ScenarioError` naming the key. Other runs ignore the table.
"""

from __future__ import annotations

from collections.abc import Mapping

from flatrack.core.initial_error import InitialErrorSpread, TuneSettings
from flatrack.core.parameters import read_table
from flatrack.errors import ScenarioError
from flatrack.io.tables import Section

__all__ = ["parse_tune", "parse_initial_error"]


def parse_initial_error(sec: Section) -> InitialErrorSpread:
    """An :class:`InitialErrorSpread` from a ``[tune.initial_error]`` section (finished)."""
    values = read_table(sec, "tune.initial_error")
    sec.finish()
    try:
        return InitialErrorSpread(**values)
    except ValueError as exc:
        key, _, message = str(exc).partition(": ")
        raise ScenarioError(sec.source, key, message) from None


def parse_tune(top: Section) -> TuneSettings | None:
    """The ``[tune]`` table, or None when the scenario has none."""
    if not top.has("tune"):
        return None
    sec = top.table("tune")
    raw = sec.raw("initial_error", None)
    spread = None
    if raw is not None:
        if not isinstance(raw, Mapping):
            raise sec.error("initial_error", f"must be a table, got {type(raw).__name__}")
        spread = parse_initial_error(Section(sec.source, sec.key("initial_error"), raw, sec.base_dir))
    sec.finish()
    return TuneSettings(initial_error=spread)
