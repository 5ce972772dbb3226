"""The compiled C core (``c/``) as a simulation backend.

:func:`simulate_c` runs a scenario's sampled closed loop in C and returns a
:class:`~flatrack.simulation.result.SimulationResult` laid out exactly like
:func:`~flatrack.simulation.sampled.simulate_sampled`'s; the two agree to 1e-9 m (the
C code mirrors the Python arithmetic operation for operation).

References: the kinds with a native C evaluator (sinusoid, figure_eight,
superellipse, polynomial, circle, and the piecewise cubics of waypoints and
csv) run entirely in C; any other reference (expression, or a trajectory
object of another type) is evaluated by calling back into its Python
``derivatives`` from C. ``result.info["reference"]`` says which was used.

A scenario in ``continuous`` mode is run in sampled mode at its ``rate_hz``
(and ``substeps``); ``result.info["notes"]`` says so.

:func:`simulate_batch` simulates many robots (own gains and initial states)
that track the scenario's reference, on several threads, and returns only
their summaries.

The extension module :mod:`flatrack._ftk` is built by cffi during
``pip install`` (see ``setup.py`` and :mod:`flatrack._cffi_build`).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flatrack.control.c_core import fill_config as _fill_config
from flatrack.core import limits
from flatrack.core.law import LIMIT_FLAGS, ControllerConfig
from flatrack.core.numbers import MAX_MAGNITUDE
from flatrack.core.parameters import check_value, param
from flatrack.cpus import cpu_count
from flatrack.errors import FlatrackError
from flatrack.simulation.result import SimulationResult, build_result
from flatrack.simulation.scenario import Scenario
from flatrack.core.trajectories import PiecewisePolynomialTrajectory, PolynomialTrajectory, Trajectory

__all__ = ["simulate_c", "simulate_batch", "available", "BatchResult", "native_reference", "prepare_reference", "check_status", "c_config", "limit_flags",
           "tracking_metrics_dict"]

try:  # the compiled extension; absent only if the package was not installed with pip
    from flatrack._ftk import ffi, lib
except ImportError as _exc:  # pragma: no cover - exercised only on broken installs
    ffi = lib = None
    _IMPORT_ERROR = _exc
else:
    _IMPORT_ERROR = None

#: The C API this module is written for (FTK_VERSION of c/include/flatrack.h: major * 10000 + minor * 100 + patch).
_C_API_VERSION = 50000


def _check_library() -> None:
    """Raise FlatrackError unless the compiled C core is the one this module expects.

    The library's ``ftk_version()`` must be the FTK_VERSION it was compiled
    with, and ``ftk_abi_check`` must accept :data:`_C_API_VERSION` and this
    binding's ``ftk_real`` (double): a stale or differently built extension
    (another C API version, ``FTK_USE_FLOAT``) is refused here rather than
    misread later.
    """
    try:
        header = int(lib.FTK_VERSION)
        library = ffi.string(lib.ftk_version()).decode()
        status = lib.ftk_abi_check(_C_API_VERSION, ffi.sizeof("ftk_real"))
    except AttributeError as exc:  # an extension built from an older C core
        raise FlatrackError(f"the compiled C core (flatrack._ftk) is out of date ({exc}); "
                            "rebuild it with `pip install -e .`") from exc
    expected = f"{header // 10000}.{header // 100 % 100}.{header % 100}"
    if library != expected or status < 0:
        raise FlatrackError(
            f"the compiled C core (flatrack._ftk) does not match this flatrack: library version {library}, "
            f"header version {expected}, expected C API {_C_API_VERSION} with a {ffi.sizeof('ftk_real')}-byte "
            f"ftk_real ({ffi.string(lib.ftk_status_string(status)).decode()}); rebuild it with `pip install -e .`")


if lib is not None:
    _check_library()

#: The C bit of each per-limit flag, in the order of LIMIT_FLAGS.
_LIMIT_MASKS = ("FTK_LIMIT_ACCEL", "FTK_LIMIT_TURN_RATE", "FTK_LIMIT_SPEED", "FTK_LIMIT_WHEEL", "FTK_LIMIT_HELD")

#: Time points (fractions of the horizon) where a native evaluator is checked against Python.
_CHECK_FRACTIONS = (0.0, 0.37, 1.0)
#: Agreement required between the native evaluator and the Python reference, relative to 1 + |value|.
_NATIVE_TOLERANCE = 1e-9
#: Horizons (s) over which each reference's native evaluator was found to agree (runs of the same
#: trajectory object, e.g. a parameter study, check it once).
_NATIVE_CHECKED: "weakref.WeakKeyDictionary[Trajectory, set]" = weakref.WeakKeyDictionary()


def available() -> bool:
    """Whether the compiled C core can be used."""
    return lib is not None


def _require() -> None:
    if lib is None:
        raise FlatrackError(f"the C backend is not built ({_IMPORT_ERROR}); reinstall with `pip install -e .`")


def default_threads() -> int:
    """Worker threads of a C batch: the CPUs this process may use (at most :data:`~flatrack.core.limits.MAX_THREADS`)."""
    return max(1, min(cpu_count(), limits.MAX_THREADS))


def check_status(status: int, what: str) -> None:
    """Raise FlatrackError for an error status (< 0), with the C core's message; FTK_OK and FTK_FALLBACK (>= 0) are success.

    Every status a C call returns goes through here (``tests/test_hostile_caps.py`` checks the
    calls of this package), so that no error of the C core is taken for success.
    """
    if status < 0:
        raise FlatrackError(f"C core: {what}: {ffi.string(lib.ftk_status_string(status)).decode()} (status {status})")


def c_config(cfg: ControllerConfig):
    """The C ``ftk_config`` (a cffi ``ftk_config *``) of a controller configuration."""
    _require()
    c = ffi.new("ftk_config *")
    _fill_config(c, cfg)
    check_status(lib.ftk_config_check(c), "controller configuration")
    return c


@dataclass
class _Reference:
    """A C trajectory plus everything that must stay alive while C uses it."""

    traj: Any
    source: str  # "native" or "python callback"
    keep: list = field(default_factory=list)
    error: list = field(default_factory=list)  # exception raised inside the callback, if any


if lib is not None:
    @ffi.def_extern()
    def ftk_python_reference(user, t, ref):  # pragma: no cover - called from C
        holder = ffi.from_handle(user)
        try:
            d = np.asarray(holder.trajectory.derivatives(float(t), 2), float).reshape(6)
            for i in range(6):
                ref[i] = d[i]
        except Exception as exc:  # noqa: BLE001 - reported to the caller after C returns
            holder.error.append(exc)
            return 1
        return 0


@dataclass
class _CallbackHolder:
    trajectory: Trajectory
    error: list


def native_reference(trajectory: Trajectory):
    """The native C trajectory for a reference, or ``None`` if there is none.

    Parameters
    ----------
    trajectory : Trajectory
        The Python reference; the closed-form kinds (sinusoid, figure_eight,
        superellipse, circle) are read from ``trajectory.spec``, which their
        factories fill in with every parameter.

    Returns
    -------
    tuple (cdata ``ftk_trajectory *``, list of objects to keep alive) or None
    """
    _require()
    spec = trajectory.spec or {}
    kind = spec.get("kind")
    traj = ffi.new("ftk_trajectory *")
    keep: list = [traj]
    p = traj.params
    if isinstance(trajectory, PolynomialTrajectory):
        cx, cy = (np.ascontiguousarray(c, dtype=np.float64) for c in trajectory.coeffs)
        if len(cx) == 0 or len(cy) == 0:
            return None
        traj.kind = lib.FTK_TRAJ_POLYNOMIAL
        bx, by = ffi.from_buffer("double[]", cx), ffi.from_buffer("double[]", cy)
        p.polynomial.x, p.polynomial.nx, p.polynomial.y, p.polynomial.ny = bx, len(cx), by, len(cy)
        keep += [cx, cy, bx, by]
    elif isinstance(trajectory, PiecewisePolynomialTrajectory):
        breaks = np.ascontiguousarray(trajectory.breaks, dtype=np.float64)
        coeffs = np.asarray(trajectory.coeffs, dtype=np.float64)
        if coeffs.shape[0] != 4 or coeffs.ndim != 3:
            return None
        coeffs = np.ascontiguousarray(np.transpose(coeffs, (1, 0, 2)))  # (K, 4, 2): segment, power, axis
        traj.kind = lib.FTK_TRAJ_PIECEWISE
        bb, bc = ffi.from_buffer("double[]", breaks), ffi.from_buffer("double[]", coeffs)
        p.piecewise.breaks, p.piecewise.n_segments, p.piecewise.coeffs = bb, len(breaks) - 1, bc
        keep += [breaks, coeffs, bb, bc]
    elif kind == "sinusoid":
        traj.kind = lib.FTK_TRAJ_SINUSOID
        s = p.sinusoid
        s.speed, s.amplitude, s.omega, s.phase = spec["speed"], spec["amplitude"], spec["omega"], spec["phase"]
        s.x0, s.y0 = spec["offset"]
    elif kind == "figure_eight":
        traj.kind = lib.FTK_TRAJ_FIGURE_EIGHT
        f = p.figure_eight
        f.x_amplitude, f.y_amplitude, f.period = spec["x_amplitude"], spec["y_amplitude"], spec["period"]
        f.cx, f.cy = spec["center"]
    elif kind == "superellipse":
        traj.kind = lib.FTK_TRAJ_SUPERELLIPSE
        e = p.superellipse
        e.radius, e.period, e.exponent = spec["radius"], spec["period"], spec["exponent"]
        e.cx, e.cy = spec["center"]
    elif kind == "circle":
        traj.kind = lib.FTK_TRAJ_CIRCLE
        q = p.circle
        q.radius, q.speed, q.phase = spec["radius"], spec["speed"], spec["phase"]
        q.cx, q.cy = spec["center"]
    else:
        return None
    if lib.ftk_trajectory_check(traj) != lib.FTK_OK:
        return None
    return traj, keep


def _agrees(ref: _Reference, trajectory: Trajectory, duration: float) -> bool:
    """Whether the native evaluator reproduces the Python reference at a few times."""
    point = ffi.new("ftk_reference_point *")
    for frac in _CHECK_FRACTIONS:
        t = frac * duration
        if lib.ftk_reference_eval(ref.traj, t, point) != lib.FTK_OK:
            return False
        expected = np.asarray(trajectory.derivatives(t, 2), float).reshape(6)
        got = np.frombuffer(ffi.buffer(point.ref), dtype=np.float64)
        if np.any(np.abs(got - expected) > _NATIVE_TOLERANCE * (1.0 + np.abs(expected))):
            return False
    return True


def prepare_reference(scenario: Scenario, reference: str, duration: float) -> _Reference:
    """The scenario's reference for the C core over ``[0, duration]`` s: ``"native"`` (a C evaluator,
    checked against the Python one), ``"callback"`` (the Python reference called from C) or ``"auto"``
    (native where it reproduces the Python reference, else callback); ``.traj`` is the ``ftk_trajectory *``
    and ``.source`` says which."""
    if reference not in ("auto", "native", "callback"):
        raise FlatrackError(f"reference must be auto, native or callback, got {reference!r}")
    if reference != "callback":
        native = native_reference(scenario.trajectory)
        if native is not None:
            ref = _Reference(native[0], "native", native[1])
            checked = _NATIVE_CHECKED.setdefault(scenario.trajectory, set())
            if duration in checked or _agrees(ref, scenario.trajectory, duration):
                checked.add(duration)
                return ref
        if reference == "native":
            raise FlatrackError(f"{scenario.name}: no native C evaluator reproduces this reference")
    holder = _CallbackHolder(scenario.trajectory, [])
    handle = ffi.new_handle(holder)
    traj = ffi.new("ftk_trajectory *")
    traj.kind = lib.FTK_TRAJ_CALLBACK
    traj.params.callback.fn = lib.ftk_python_reference
    traj.params.callback.user = handle
    return _Reference(traj, "python callback", [holder, handle], holder.error)


def tracking_metrics_dict(m, band: float, window: float, closed_form_diff: float | None = None) -> dict:
    """The metrics dict of :func:`flatrack.core.metrics.tracking_metrics` from a C ``ftk_tracking_metrics``."""
    settling = float(m.settling_time_s)
    return {"max_deviation_m": float(m.max_deviation_m), "settling_time_s": None if settling < 0 else settling,
            "settling_band_m": float(band), "steady_state_mean_error_m": float(m.steady_state_mean_error_m),
            "steady_state_window_s": float(window), "rms_error_m": float(m.rms_error_m), "iae_m_s": float(m.iae_m_s),
            "ise_m2_s": float(m.ise_m2_s), "final_error_m": float(m.final_error_m),
            "closed_form_max_abs_diff_m": closed_form_diff,
            "peak_radial_accel_m_s2": float(m.peak_radial_accel_m_s2),
            "mean_radial_accel_m_s2": float(m.mean_radial_accel_m_s2),
            "control_effort_m2_s3": float(m.control_effort_m2_s3), "time_saturated_s": float(m.time_saturated_s),
            "time_near_singular_s": float(m.time_near_singular_s), "duration_s": float(m.duration_s)}


def limit_flags(bits) -> dict[str, np.ndarray]:
    """The per-limit flags (:data:`flatrack.core.law.LIMIT_FLAGS`) of an array of ``FTK_LIMIT_*`` bit sets."""
    bits = np.asarray(bits, dtype=np.uint8)
    return {name: (bits & getattr(lib, mask)) != 0 for name, mask in zip(LIMIT_FLAGS, _LIMIT_MASKS)}


def _settings(scenario: Scenario):
    sim = ffi.new("ftk_sim_settings *")
    s = scenario.simulation
    sim.duration, sim.rate_hz, sim.substeps = s.duration, s.rate_hz, s.substeps
    return sim


def simulate_c(scenario: Scenario, *, reference: str = "auto", **options) -> SimulationResult:
    """Run the scenario's sampled closed loop in the C core.

    Parameters
    ----------
    scenario : Scenario
        Any scenario; ``continuous`` mode is run as ``sampled`` at
        ``simulation.rate_hz`` (noted in ``result.info["notes"]``).
    reference : {"auto", "native", "callback"}
        ``auto``: the native evaluator when one reproduces the Python
        reference, else a callback into Python; ``native``: fail if there is
        none; ``callback``: always call back into Python.

    Returns
    -------
    SimulationResult
        The layout of :func:`flatrack.simulation.sampled.simulate_sampled`; ``info``
        has ``backend = "c"`` and ``reference`` (``"native"`` or ``"python callback"``).

    Raises
    ------
    FlatrackError
        Unknown options, the C core rejecting an input, or a reference that
        cannot be evaluated.
    """
    _require()
    if options:
        raise FlatrackError(f"backend c: unknown option(s) {', '.join(sorted(options))}")
    notes = []
    if scenario.simulation.mode == "continuous":
        notes.append(f"continuous scenario run in sampled mode at {scenario.simulation.rate_hz:g} Hz "
                     f"({scenario.simulation.substeps} RK4 substep(s)) by the C backend")
    cfg = c_config(scenario.controller)
    sim = _settings(scenario)
    n_rows = int(lib.ftk_sim_sample_count(sim))
    if n_rows == 0:
        raise FlatrackError(f"{scenario.name}: invalid simulation settings for the C core")
    ref = prepare_reference(scenario, reference, scenario.simulation.duration)
    ini = ffi.new("ftk_initial *")
    i0 = scenario.initial
    ini.x, ini.y, ini.theta, ini.u = i0.x, i0.y, i0.theta, i0.u
    window = scenario.metrics.steady_state_window
    duration = (n_rows - 1) * (1.0 / scenario.simulation.rate_hz)  # t[-1] - t[0] of the grid below
    window = duration / 4.0 if window is None else float(min(window, duration))
    band = scenario.metrics.settling_band
    rows = np.empty((n_rows, lib.FTK_SAMPLE_WIDTH), dtype=np.float64)
    flags = np.empty(n_rows, dtype=np.uint8)  # the flags again, one byte a row: cheap to unpack
    met = ffi.new("ftk_tracking_metrics *")
    status = lib.ftk_simulate_metrics(cfg, ref.traj, sim, ini, ffi.from_buffer("double[]", rows), n_rows, band,
                                      window, ffi.from_buffer("unsigned char[]", flags), met)
    if ref.error:
        err = ref.error[0]
        if isinstance(err, FlatrackError):
            raise err
        raise FlatrackError(f"{scenario.name}: the reference failed during the C run ({err})") from err
    check_status(status, scenario.name)
    # The series are views of the rows (no copies); the time grid is the C one, k / rate_hz.
    t = np.arange(n_rows, dtype=np.float64)
    t *= 1.0 / scenario.simulation.rate_hz  # k * dt, in place
    cmds = {name: rows[:, col] for name, col in (
        ("v", lib.FTK_COL_V), ("omega", lib.FTK_COL_OMEGA), ("wheel_left", lib.FTK_COL_WHEEL_LEFT),
        ("wheel_right", lib.FTK_COL_WHEEL_RIGHT), ("a_t", lib.FTK_COL_A_T), ("a_x", lib.FTK_COL_A_X),
        ("a_y", lib.FTK_COL_A_Y))}
    cmds["saturated"] = (flags & ~np.uint8(lib.FTK_FLAG_NEAR_SINGULAR)) != 0  # some limit bit set
    cmds["near_singular"] = (flags & lib.FTK_FLAG_NEAR_SINGULAR) != 0
    cmds.update(limit_flags(flags))
    info = {"mode": "sampled", "backend": "c", "rate_hz": scenario.simulation.rate_hz,
            "substeps": scenario.simulation.substeps, "integrator": "RK4 (fixed step, zero-order hold)",
            "reference": ref.source}
    # info["mode"] (sampled, also for a continuous scenario) decides the closed-form handling.
    result = build_result(scenario, t, rows[:, lib.FTK_COL_X:lib.FTK_COL_U + 1],
                          rows[:, lib.FTK_COL_REF:lib.FTK_COL_REF + 6].reshape(n_rows, 3, 2), cmds, info,
                          error=rows[:, lib.FTK_COL_E_X:lib.FTK_COL_E_Y + 1],
                          metrics=tracking_metrics_dict(met, band, window))
    result.scenario = scenario
    if notes:
        result.info["notes"] = notes + list(result.info.get("notes", []))
    return result


def _refused_rows(initial: np.ndarray, gains: np.ndarray | None) -> np.ndarray:
    """Per robot 0, or the C status of a row that a scenario file's number rule refuses.

    ``robot.initial.x``, ``y``, ``theta``, ``u`` within their registry range (no declared range:
    the policy cap :data:`~flatrack.core.numbers.MAX_MAGNITUDE`), the gains ``kp``, ``kd``, ``ki``
    within the policy cap: a NaN or infinity is ``FTK_ERR_NONFINITE``, a number beyond the range
    ``FTK_ERR_RANGE``, as the C core marks a row it refuses itself.
    """
    bounds = [param(f"robot.initial.{k}") for k in ("x", "y", "theta", "u")]
    lo = [-MAX_MAGNITUDE if p.lo is None else p.lo for p in bounds]
    hi = [MAX_MAGNITUDE if p.hi is None else p.hi for p in bounds]
    rows = initial
    if gains is not None:
        rows = np.hstack([initial, gains])
        lo, hi = lo + [-MAX_MAGNITUDE] * 3, hi + [MAX_MAGNITUDE] * 3
    finite = np.isfinite(rows).all(axis=1)
    within = ((rows >= np.array(lo)) & (rows <= np.array(hi))).all(axis=1)
    return np.where(~finite, int(lib.FTK_ERR_NONFINITE), np.where(within, 0, int(lib.FTK_ERR_RANGE))).astype(int)


def _check_batch_size(scenario: Scenario, duration: float) -> None:
    """Samples per robot of a C batch (``duration x rate_hz``) against the per-run cap, as a scenario file's."""
    steps = duration * scenario.simulation.rate_hz
    if steps > limits.MAX_SAMPLES_PER_RUN:
        raise FlatrackError(f"duration: duration * rate_hz is {limits.count_text(round(steps))} samples, over the "
                            f"cap of {limits.count_text(limits.MAX_SAMPLES_PER_RUN)} per run")


@dataclass
class BatchResult:
    """Summaries of a batch run (one entry per robot).

    Attributes
    ----------
    final_state : ndarray (N, 4)
        ``x`` (m), ``y`` (m), ``theta`` (rad), ``u`` (m/s) at the end of the horizon.
    max_error : ndarray (N,)
        Largest ``|p - p_d|`` over the samples, m.
    final_error : ndarray (N,)
        ``|p - p_d|`` at the last sample, m.
    status : ndarray (N,) of int
        C status per robot (0 ok, negative an error; see ``ftk_status`` in ``c/include/flatrack.h``).
    samples : int
        Samples per robot (controller steps).
    reference : str
        ``"native"`` or ``"python callback"``.
    """

    final_state: np.ndarray
    max_error: np.ndarray
    final_error: np.ndarray
    status: np.ndarray
    samples: int
    reference: str


def simulate_batch(scenario: Scenario, initial_states, gains=None, *, threads: int | None = None,
                   duration: float | None = None, reference: str = "auto") -> BatchResult:
    """Simulate N robots tracking the scenario's reference in one multi-threaded C call.

    Parameters
    ----------
    scenario : Scenario
        Reference, controller (direction, eps, limits, robot) and sampling
        settings (``rate_hz``, ``substeps``, ``duration``).
    initial_states : array_like, shape (N, 4)
        ``x`` (m), ``y`` (m), ``theta`` (rad), ``u`` (m/s) per robot.
    gains : array_like, shape (N, 3), optional
        ``kp`` (1/s^2), ``kd`` (1/s), ``ki`` (1/s^3) per robot; default the
        scenario's gains for all.
    threads : int, optional
        Worker threads, 1 to :data:`~flatrack.core.limits.MAX_THREADS` (default: the CPUs available).
    duration : float, optional
        Horizon in s instead of the scenario's.
    reference : {"auto", "native", "callback"}
        See :func:`simulate_c`. With a Python callback (expression references)
        the worker threads take turns holding the interpreter lock, so the
        batch then runs at about single-thread speed.

    Returns
    -------
    BatchResult
        Robots whose own inputs are invalid get a nonzero ``status`` and zero
        results; the others are unaffected.

    Raises
    ------
    FlatrackError
        Inputs shared by all robots out of range: ``threads`` outside 1 to
        :data:`~flatrack.core.limits.MAX_THREADS`, a ``duration`` a scenario file would
        refuse (its range, or more than :data:`~flatrack.core.limits.MAX_SAMPLES_PER_RUN`
        samples), or any error status of the C core that is not one robot's own.
    """
    _require()
    threads = default_threads() if threads is None else limits.check_threads(threads)
    ini, g = _batch_inputs(initial_states, gains)
    sim = _settings(scenario)
    if duration is not None:
        sim.duration = check_value("simulation.duration", duration, source="simulate_batch", key="duration")
    _check_batch_size(scenario, float(sim.duration))
    ref = prepare_reference(scenario, reference, float(sim.duration))
    refused = _refused_rows(ini, g)
    run = np.flatnonzero(refused == 0)        # the robots the C core simulates
    m = len(run)
    configs = _batch_configs(scenario.controller, run, g)
    ini_run = np.ascontiguousarray(ini[run])
    initials = ffi.cast("ftk_initial *", ffi.from_buffer("double[]", ini_run)) if m else ffi.NULL
    summaries = ffi.new("ftk_run_summary[]", max(m, 1))
    if lib.ftk_sim_sample_count(sim) == 0:
        raise FlatrackError(f"{scenario.name}: invalid simulation settings for the C core")
    check_status(lib.ftk_trajectory_check(ref.traj), f"{scenario.name}: reference")
    # With the shared inputs valid, any remaining error is per robot (in summaries[i].status).
    status = lib.ftk_simulate_batch(ref.traj, sim, m, configs, initials, summaries, int(threads))
    if ref.error:
        raise FlatrackError(f"{scenario.name}: the reference failed during the C batch ({ref.error[0]})")
    final, max_err, final_err, codes = _batch_summaries(summaries, run, refused)
    # The C call returns the first robot's own error, if any: that is the robot's row, not the batch's.
    # Any other error status (threads, settings, a thread that did not start) fails the whole call.
    if status == lib.FTK_ERR_THREAD or not np.any(codes[run] == status):
        check_status(status, f"{scenario.name}: C batch")
    return BatchResult(final, max_err, final_err, codes, int(lib.ftk_sim_sample_count(sim)), ref.source)


def _batch_inputs(initial_states, gains) -> tuple[np.ndarray, np.ndarray | None]:
    """Initial states as a contiguous (N, 4) float array and gains as (N, 3) or None, shapes checked."""
    ini = np.ascontiguousarray(initial_states, dtype=np.float64)
    if ini.ndim != 2 or ini.shape[1] != 4:
        raise FlatrackError(f"initial_states must have shape (N, 4), got {ini.shape}")
    if gains is None:
        return ini, None
    n = ini.shape[0]
    g = np.asarray(gains, dtype=np.float64)
    if g.shape != (n, 3):
        raise FlatrackError(f"gains must have shape ({n}, 3) (kp, kd, ki), got {g.shape}")
    return ini, g


def _batch_configs(base, run: np.ndarray, gains: np.ndarray | None):
    """One ``ftk_config`` per simulated robot (rows ``run``): the base controller, with its row's gains if given."""
    configs = ffi.new("ftk_config[]", max(len(run), 1))
    for j, i in enumerate(run):
        if gains is None:
            _fill_config(configs[j], base)
        else:
            _fill_config(configs[j], base, kp=gains[i, 0], kd=gains[i, 1], ki=gains[i, 2])
    return configs


def _batch_summaries(summaries, run: np.ndarray, refused: np.ndarray):
    """Per-robot arrays from the C summaries: final state (N, 4), max and final error (m), status codes.

    Rows not in ``run`` keep zero results and their refusal code from ``refused``.
    """
    n = len(refused)
    final = np.zeros((n, 4))
    max_err = np.zeros(n)
    final_err = np.zeros(n)
    codes = refused.copy()
    for j, i in enumerate(run):
        s = summaries[j]
        final[i] = (s.final.x, s.final.y, s.final.theta, s.final.u)
        max_err[i], final_err[i], codes[i] = s.max_error, s.final_error, s.status
    return final, max_err, final_err, codes
