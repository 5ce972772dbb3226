"""The checked-number rule: what a number given by a user must be, wherever it is given.

One rule for every number a user hands flatrack: a key of a scenario, model or sweep file
(:meth:`flatrack.io.tables.Section.number`), a parameter given to an API entry point
(:func:`flatrack.core.parameters.check_value`: ``FlatnessController.reset``, the batch
functions, the sensing specs). A number must be finite (``inf`` only where it means "no
limit"), whole where a count is meant, within the range given, and where a side of the range
is open, within the policy caps below (``docs/limits.md``, "Numbers").
"""

from __future__ import annotations

import math
import numbers

__all__ = ["MAX_MAGNITUDE", "MIN_POSITIVE", "number_problem"]

#: Default cap on the magnitude of a number (SI units): |x| <= 1e9 (m, s, m/s, 1/s^k, Hz, ...).
#: A caller with a wider or narrower range says so.
MAX_MAGNITUDE = 1e9
#: Default smallest value of a quantity that must be positive (lengths, times, rates, gains):
#: x >= 1e-9, so that 1/x and x**-k stay far from overflow.
MIN_POSITIVE = 1e-9


def number_problem(value, *, lo: float | None = None, hi: float | None = None, positive: bool = False,
                   allow_inf: bool = False, integer: bool = False, max_abs: float | None = MAX_MAGNITUDE,
                   min_positive: float | None = MIN_POSITIVE) -> tuple[str | None, object]:
    """``(what is wrong or None, the value as float or int)`` of a number under the rule.

    The range is ``[lo, hi]`` where given; a side left open is capped by ``|x| <= max_abs``,
    and with ``positive`` by ``x >= min_positive`` (None lifts a cap). ``inf`` passes only
    with ``allow_inf``. Integers stay exact (seeds); Python and NumPy numbers are accepted,
    booleans are not.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return f"must be a number, got {type(value).__name__}", value
    exact = int(value) if isinstance(value, numbers.Integral) else None
    try:
        value = float(value)
    except OverflowError:
        return f"must be a finite number, got an integer of {len(str(abs(exact)))} digits", value
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        return f"must be finite, got {value}", value
    if integer and value != int(value):
        return f"must be a whole number, got {value:g}", value
    if positive and not value > 0:
        return f"must be > 0, got {value:g}", value
    if math.isinf(value):
        if lo is not None and value < lo:
            return f"must be >= {lo:g}, got {value:g}", value
        return None, value
    cmp = exact if integer and exact is not None else value
    if lo is not None and cmp < lo:
        return f"must be >= {lo:g}, got {value:g}", value
    if hi is not None and cmp > hi:
        return f"must be <= {hi:g}, got {value:g}", value
    no_limit = " (inf means no limit)" if allow_inf else ""
    if max_abs is not None and ((hi is None and value > max_abs) or (lo is None and value < -max_abs)):
        return f"must be at most {max_abs:g} in magnitude{no_limit}, got {value:g}", value
    if positive and lo is None and min_positive is not None and value < min_positive:
        return f"must be at least {min_positive:g} (smallest positive value accepted), got {value:g}", value
    if integer:
        return None, exact if exact is not None else int(value)
    return None, value
