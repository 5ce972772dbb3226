"""The compiled C core (``flatrack._ftk``, built from ``c/``) as the controllers use it.

The controllers whose inner loops run in C when the extension is built (today the rollouts of
:class:`flatrack.control.mppi.MPPIController`) import it from here; :mod:`flatrack.simulation.backend_c`
adds the version check and the simulators. :func:`fill_config` is the one translation of a
:class:`~flatrack.core.law.ControllerConfig` into the C ``ftk_config``.
"""

from __future__ import annotations

from flatrack.core.law import ControllerConfig

__all__ = ["ffi", "lib", "available", "fill_config", "status_text"]

try:  # the compiled extension; absent only if the package was not installed with pip
    from flatrack._ftk import ffi, lib
except ImportError:  # pragma: no cover - exercised only on broken installs
    ffi = lib = None


def available(*functions: str) -> bool:
    """Whether the C core is built and has each of ``functions`` (an extension of an older C core may not)."""
    return lib is not None and all(hasattr(lib, f) for f in functions)


def status_text(status: int) -> str:
    """The C core's one-line description of ``ftk_status`` ``status``."""
    return ffi.string(lib.ftk_status_string(status)).decode()


def fill_config(c, cfg: ControllerConfig, kp: float | None = None, kd: float | None = None,
                ki: float | None = None) -> None:
    """Write ``cfg`` (gains, direction, limits, geometry, end-of-reference rule) into the C ``ftk_config *`` ``c``;
    ``kp``, ``kd``, ``ki`` replace the configuration's gains when given."""
    g, lim = cfg.gains, cfg.limits
    c.kp = g.kp if kp is None else kp
    c.kd = g.kd if kd is None else kd
    c.ki = g.ki if ki is None else ki
    c.direction = lib.FTK_FORWARD if cfg.direction == "forward" else lib.FTK_BIDIRECTIONAL
    c.eps = cfg.eps
    c.limits.v_max = lim.v_max
    c.limits.omega_max = lim.omega_max
    c.limits.a_max = lim.a_max
    c.limits.wheel_speed_max = lim.wheel_speed_max
    c.limits.integral_max = lim.integral_max
    c.wheel_radius = cfg.robot.wheel_radius
    c.track_width = cfg.robot.track_width
    c.at_end = lib.FTK_AT_END_STOP if cfg.at_end == "stop" else lib.FTK_AT_END_HOLD
