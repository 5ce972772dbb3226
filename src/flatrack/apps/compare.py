"""``flatrack compare COMPARE.toml --out DIR``: tracking controllers side by side on the same scenarios.

A comparison file (TOML) names scenarios, built-in controllers and seeds::

    name = "circle and figure eight"
    scenarios = ["circle.toml", "paper"]     # scenario files (relative to this file) or shipped suites
    seeds = 3                                # or a list, [0, 1, 2]
    rate_hz = 50.0                           # loop rate (see below)
    substeps = 10                            # RK4 plant steps per loop period (scenarios without sensors)
    lost_m = 0.5                             # failure threshold, m (see below)
    backend = "python"                       # or "c" (see below; --backend overrides it)
    controllers = ["flatness", "kanayama", { name = "nmpc", solver = "sqp" },
                   { name = "flatness", label = "flatness a=2", a = 2.0 }]

(the controllers may also be ``[[controllers]]`` tables). A ``[pareto]`` table (``points``,
``min_scale``, ``max_scale``, ``controllers``; or ``--pareto`` on the command line) adds each
controller's gain family: :class:`ParetoSpec`, :func:`scaled_options`, and the fronts of
:mod:`flatrack.apps.compare_report`. A file names only the
built-in controllers of :data:`flatrack.control.registry.CONTROLLERS` with
overrides of their published defaults; it never imports code: a controller of
your own is passed in Python, ``flatrack.compare(..., controllers=[...])``.

Every controller runs in discrete time on the scenario's plant, sensors,
limits and reference. Scenarios without sensor sections run through
:func:`flatrack.simulation.sampled.simulate_sampled` at ``rate_hz`` (default
50 Hz; a ``sampled`` scenario keeps its own rate unless the file gives
``rate_hz``), scenarios with them through
:func:`flatrack.simulation.sensing.loop.simulate_batch` at their own loop rates
(ideal-sensor scenarios without an inner rate at ``rate_hz``). With ``backend = "c"`` (the
shipped suites set it), ``--backend c`` or ``compare(..., backend="c")`` a run the C core covers (:func:`c_capable`: no sensing, no plant, a
native reference, a plain flatness tracker or closed-form peer) runs in C instead; every other run
in Python, and each row's ``backend`` says which. A C step equals the Python one to ~1e-14, and the
figures agree to 1e-9 relative where the closed loop does not amplify that; a loop that saturates
hard does (the paper's case 6 at 4x gains: RMS error to 6e-5, effort to 0.2 %, the position
difference growing steadily from 1e-13 over a few hundred steps). A run fails when
its outputs are not finite, when its final error exceeds both its initial
error and ``lost_m`` ("diverged"), or when its mean error over the
steady-state window (the scenario's ``[metrics]``, default the last quarter)
exceeds ``lost_m`` ("lost": it did not come back to the reference). Transient
excursions are the ``max_deviation_m`` column, not a failure.

More than one run goes through the sweep machinery
(:func:`flatrack.apps.sweep.runner.run_sweep` on a Dask cluster; the store of
:mod:`flatrack.apps.sweep.store`: one file per finished run, resumable).
Outputs in ``DIR``: ``comparison.md`` (per scenario a table and a paragraph on
who wins where and why, computed from the numbers; see
:mod:`flatrack.apps.compare_report`), ``comparison.parquet`` (one row per run),
a figure per scenario (paths, error norm against time, commands),
``summary.png``, and ``runs/`` and ``series/`` (the stored runs).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field, replace
from functools import partial
from importlib.resources import files
from pathlib import Path
from typing import Any

from flatrack.errors import FlatrackError, ScenarioError

__all__ = ["SUITES", "ComparePlan", "ScenarioEntry", "ControllerEntry", "CompareOutcome", "TimedController",
           "ParetoSpec", "scaled_options", "load_compare", "compare_from_dict", "compare", "run_plan", "run_one", "run_metrics", "register"]

#: Shipped suites (``src/flatrack/scenarios/compare/<name>.toml``).
SUITES = ("paper", "stress", "turtlebot3")
#: Keys that would make a file name code to import: refused with a pointer to the Python interface.
_IMPORT_KEYS = ("module", "class", "import", "factory", "callable", "object", "path", "package")
DEFAULT_RATE_HZ = 50.0
#: Highest comparison loop rate, Hz (``rate_hz``, in a file and in :func:`compare`).
_MAX_RATE_HZ = 1e5
DEFAULT_SUBSTEPS = 10
DEFAULT_LOST_M = 0.5
#: The limit flags of a command whose share of the run's time the report shows (flatrack.core.law.LIMIT_FLAGS
#: without "held", which is the end-of-reference stop, not a limit).
LIMIT_SHARES = ("accel_limited", "turn_rate_limited", "speed_limited", "wheel_limited")


def suite_path(name: str) -> Path:
    """The comparison file of a shipped suite."""
    return Path(str(files("flatrack") / "scenarios" / "compare" / f"{name}.toml"))


# --------------------------------------------------------------------------- what is compared


@dataclass(frozen=True)
class ScenarioEntry:
    """One scenario of a comparison: a file, or a :class:`~flatrack.simulation.scenario.Scenario` object."""

    label: str
    path: str | None = None
    scenario: Any = None
    digest: str = ""

    def load(self):
        if self.scenario is not None:
            return self.scenario
        from flatrack.api import load_scenario  # noqa: PLC0415

        return load_scenario(self.path)


@dataclass(frozen=True)
class ControllerEntry:
    """One controller of a comparison: a built-in ``name`` with ``options``, or a user's object or factory."""

    label: str
    name: str | None = None
    options: dict = field(default_factory=dict)
    obj: Any = None
    family: str = ""        #: the default-gain entry's label this is a gain scaling of ("" for a default entry)
    scale: float = 1.0      #: the bandwidth scaling of the defaults (see :func:`scaled_options`)

    def build(self, scenario, dt: float, seed: int):
        """A controller for one run."""
        if self.name is not None:
            from flatrack.control.registry import build  # noqa: PLC0415

            options = self.options if self.scale == 1.0 else scaled_options(self.name, self.options,
                                                                             scenario.controller, self.scale)
            return build(self.name, scenario.controller, scenario.trajectory, dt=dt, seed=seed, options=options)
        if hasattr(self.obj, "step") and hasattr(self.obj, "reset"):
            return self.obj
        return self.obj(scenario, dt, seed)


@dataclass
class ComparePlan:
    """A validated comparison: scenarios x controllers x seeds and the loop settings."""

    name: str
    source: str
    scenarios: list
    controllers: list
    seeds: list
    rate_hz: float | None = None
    substeps: int = DEFAULT_SUBSTEPS
    lost_m: float = DEFAULT_LOST_M
    plots: bool = True
    description: str = ""
    pareto: Any = None      #: a :class:`ParetoSpec`, or None: the default gains only
    backend: str = "python"  #: "c": runs whose controller has a C twin run in C (see :func:`c_capable`)

    @property
    def family_entries(self) -> list:
        """The gain-scaled variants of the Pareto mode (none without it)."""
        return [] if self.pareto is None else self.pareto.entries(self.controllers)

    @property
    def all_controllers(self) -> list:
        """The default-gain entries and the Pareto mode's variants: every controller that runs."""
        return list(self.controllers) + self.family_entries

    def spec(self):
        """The sweep the comparison runs: one point per (scenario, controller), costly controllers first."""
        from flatrack.apps.sweep.spec import SweepSpec  # noqa: PLC0415

        pairs = [(s, c) for s in self.scenarios for c in self.all_controllers]
        pairs.sort(key=lambda sc: 0 if sc[1].name in COSTLY_CONTROLLERS else 1)
        points = [{"scenario": s.label, "controller": c.label,
                   "options": json.dumps(c.options, sort_keys=True, default=str)} for s, c in pairs]
        base = {"compare": {"rate_hz": self.rate_hz, "substeps": self.substeps, "lost_m": self.lost_m,
                            "scenarios": {s.label: s.digest for s in self.scenarios}}}
        if self.pareto is not None:
            base["compare"]["pareto"] = self.pareto.scales().tolist()
        if self.backend != "python":      # a Python store keeps the spec (and resumability) it always had
            base["compare"]["backend"] = self.backend
        return SweepSpec(name=self.name, source=self.source, scenario_path=Path(self.source), base=base,
                         parameters=["scenario", "controller"], points=points, seeds=list(self.seeds))

    def loop_settings(self, scenario):
        """``scenario`` prepared for the comparison's discrete loop, and its loop period (s).

        Raises :class:`~flatrack.errors.ScenarioError` (key ``rate_hz``) when the loop would take
        more samples than :data:`~flatrack.core.limits.MAX_SAMPLES_PER_RUN` on this scenario.
        """
        from flatrack.core.limits import MAX_SAMPLES_PER_RUN, count_text  # noqa: PLC0415

        sim = scenario.simulation
        if self.rate_hz is not None or sim.mode == "continuous":
            rate = self.rate_hz or DEFAULT_RATE_HZ
            try:
                scenario = scenario.replace(simulation=replace(sim, mode="sampled", rate_hz=rate,
                                                               substeps=self.substeps))
            except ValueError as exc:
                raise ScenarioError(self.source, "rate_hz", f"on scenario {scenario.name!r}: {exc}") from None
        if scenario.sensing is not None:
            from flatrack.simulation.sensing.loop import loop_rates  # noqa: PLC0415

            rate = loop_rates(scenario)[0]
        else:
            rate = scenario.simulation.rate_hz
        samples = scenario.simulation.duration * rate
        if samples > MAX_SAMPLES_PER_RUN:
            raise ScenarioError(self.source, "rate_hz", f"on scenario {scenario.name!r}: {count_text(round(samples))} "
                                f"loop steps ({scenario.simulation.duration:g} s at {rate:g} Hz), over the cap of "
                                f"{count_text(MAX_SAMPLES_PER_RUN)} per run")
        return scenario, 1.0 / rate


# --------------------------------------------------------------------------- the Pareto mode

#: Pareto mode defaults: 17 bandwidth scalings from 1/4 to 4 of each controller's defaults
#: (geometric, so 1 is one of them: the default gains, 16 others around them).
PARETO_POINTS = 17
PARETO_SCALES = (0.25, 4.0)
#: The built-in controllers whose runs cost far more than a closed-form law's (an optimisation or
#: 1000 sampled rollouts per step, 10-50x a closed-form run): they run first, and in the Pareto mode
#: their fronts are coarser, :data:`COARSE_POINTS` of the scalings (see :meth:`ParetoSpec.scales_of`).
COSTLY_CONTROLLERS = ("nmpc", "mppi")
#: Gain points of a costly controller's front: 5 of the default 17 scalings (every 4th: 1/4, 1/2, 1, 2, 4).
COARSE_POINTS = 5


def _scale_tuple(value, factor: float):
    return tuple(float(x) * factor for x in value) if isinstance(value, (list, tuple)) else float(value) * factor


def scaled_options(name: str, options: dict, config, scale: float) -> dict:
    """The options of built-in controller ``name`` with its feedback made ``scale`` times faster.

    The family of a Pareto front: ``scale`` multiplies each law's error bandwidth (1/s) as far as
    the law's own parameters say it, from the entry's options or else the published defaults
    (:func:`flatrack.control.registry.defaults`); ``scale = 1`` keeps them.

    - ``flatness``, ``feedforward``: the poles times ``scale``: ``a`` -> ``scale a``, or
      ``kd -> scale kd``, ``kp -> scale^2 kp``, ``ki -> scale^3 ki`` (from the scenario's gains).
    - ``kanayama``: ``k_x``, ``k_th`` (1/s, rad/m) times ``scale``, ``k_y`` (1/m^2) times ``scale^2``:
      the linearised lateral error ``e'' + k_th v_r e' + k_y v_r^2 e = 0`` then has its poles times
      ``scale``.
    - ``ramsete``: ``b`` times ``scale^2`` (its gain ``2 zeta sqrt(w_r^2 + b v_r^2)`` grows as
      ``scale sqrt(b) v_r``), ``zeta`` kept.
    - ``ltv_lqr``: the state tolerances divided by ``scale`` (Bryson weights ``1/tol^2``; the
      closed-loop bandwidth grows as ``sqrt(Q/R)``).
    - ``pure_pursuit``: look-ahead distances and time divided by ``scale``, ``k_along`` times it.
    - ``nmpc``, ``mppi``: the state weights ``q`` times ``scale^2`` (against ``r``).

    Parameters
    ----------
    name : str
        A built-in controller name.
    options : dict
        The entry's overrides of the defaults.
    config : flatrack.core.law.ControllerConfig
        The scenario's controller configuration (the flatness gains).
    scale : float
        Bandwidth factor, > 0.

    Returns
    -------
    dict
        New options (``direction`` and other options kept).
    """
    from flatrack.control.registry import defaults  # noqa: PLC0415

    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    out = dict(options)
    if scale == 1.0:
        return out
    base = {**defaults(name), **options}
    if name in ("flatness", "feedforward"):
        if base.get("a") is not None:
            out["a"] = float(base["a"]) * scale
            return out
        g = config.gains
        kp = g.kp if base.get("kp") is None else base["kp"]
        kd = g.kd if base.get("kd") is None else base["kd"]
        out["kp"], out["kd"] = float(kp) * scale ** 2, float(kd) * scale
        if name == "flatness":
            ki = g.ki if base.get("ki") is None else base["ki"]
            if ki:
                out["ki"] = float(ki) * scale ** 3
        return out
    rules = {"kanayama": {"k_x": scale, "k_y": scale ** 2, "k_th": scale},
             "ramsete": {"b": scale ** 2},
             "ltv_lqr": {"q_tolerances": 1.0 / scale},
             "pure_pursuit": {"lookahead_time": 1.0 / scale, "min_lookahead": 1.0 / scale,
                              "max_lookahead": 1.0 / scale, "k_along": scale},
             "nmpc": {"q": scale ** 2}, "mppi": {"q": scale ** 2}}
    if name not in rules:
        raise ValueError(f"no gain family for controller {name!r}")
    for key, factor in rules[name].items():
        out[key] = _scale_tuple(base[key], factor)
    return out


@dataclass(frozen=True)
class ParetoSpec:
    """The Pareto mode of a comparison: each named controller over a family of gain scalings.

    ``points`` bandwidth scalings, geometric from ``min_scale`` to ``max_scale`` (with an odd
    count and a symmetric span, 1, the defaults, is one of them; the costly controllers, NMPC and
    MPPI, get :data:`COARSE_POINTS` of them, :meth:`scales_of`); ``controllers``: the labels of
    the default-gain entries that get a family (empty: every built-in one).
    """

    points: int = PARETO_POINTS
    min_scale: float = PARETO_SCALES[0]
    max_scale: float = PARETO_SCALES[1]
    controllers: tuple = ()

    def scales(self):
        """The scalings, ascending (numpy array)."""
        import numpy as np  # noqa: PLC0415

        if self.points == 1:
            return np.array([self.min_scale])
        return np.geomspace(self.min_scale, self.max_scale, self.points)

    def scales_of(self, name: str):
        """The scalings of built-in controller ``name``'s family: all of :meth:`scales`, or for one of
        :data:`COSTLY_CONTROLLERS` :data:`COARSE_POINTS` of them evenly spread over their indices
        (the ends kept; with the default 17, every 4th, so 1, the defaults, is one of them)."""
        import numpy as np  # noqa: PLC0415

        scales = self.scales()
        if name not in COSTLY_CONTROLLERS or len(scales) <= COARSE_POINTS:
            return scales
        return scales[np.unique(np.round(np.linspace(0, len(scales) - 1, COARSE_POINTS)).astype(int))]

    def entries(self, controllers) -> list:
        """The gain-scaled variants of ``controllers`` (the scale-1 point is the default entry itself)."""
        out = []
        for c in controllers:
            if c.name is None or (self.controllers and c.label not in self.controllers):
                continue
            for s in self.scales_of(c.name):
                s = float(s)
                if math.isclose(s, 1.0, rel_tol=1e-12):
                    continue
                out.append(ControllerEntry(label=f"{c.label} @x{s:.3g}", name=c.name, options=c.options,
                                           family=c.label, scale=s))
        return out

    def variants(self, controllers) -> int:
        """How many entries :meth:`entries` makes for ``controllers``, counted without making them."""
        def scaled(name: str) -> int:
            return sum(1 for s in self.scales_of(name) if not math.isclose(float(s), 1.0, rel_tol=1e-12))

        return sum(scaled(c.name) for c in controllers if c.name is not None and
                   (not self.controllers or c.label in self.controllers))

    def runs(self, plan) -> int:
        """Runs of the whole comparison with this Pareto mode."""
        return len(plan.scenarios) * (len(plan.controllers) + self.variants(plan.controllers)) * len(plan.seeds)


def _pareto_spec(raw, source: str, base_dir: Path, labels) -> ParetoSpec | None:
    """The ``[pareto]`` table (or ``True``): a :class:`ParetoSpec`; every problem a :class:`ScenarioError`."""
    from flatrack.io.tables import Section  # noqa: PLC0415

    if raw is None or raw is False:
        return None
    if raw is True:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(source, "pareto", "must be a table (points, min_scale, max_scale, controllers) or true")
    sec = Section(source, "pareto", raw, base_dir)
    points = sec.number("points", PARETO_POINTS, lo=1, hi=1000, integer=True)
    lo = sec.number("min_scale", PARETO_SCALES[0], positive=True, hi=1e3)
    hi = sec.number("max_scale", PARETO_SCALES[1], positive=True, hi=1e3)
    if hi < lo:
        raise ScenarioError(source, "pareto.max_scale", f"must be >= min_scale ({lo:g}), got {hi:g}")
    names = sec.raw("controllers", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ScenarioError(source, "pareto.controllers", "must be a list of controller labels")
    for n in names:
        if n not in labels:
            raise ScenarioError(source, "pareto.controllers", f"unknown controller label {n!r}; the comparison "
                                f"has {', '.join(labels)}")
    sec.finish()
    return ParetoSpec(points=int(points), min_scale=float(lo), max_scale=float(hi), controllers=tuple(names))


def _check_runs(plan: ComparePlan, source: str) -> None:
    """Refuse a comparison over the sweep cap before any work (:data:`flatrack.core.limits.MAX_SWEEP_RUNS`)."""
    variants = plan.pareto.variants(plan.controllers) if plan.pareto is not None else None
    _check_counts(source, len(plan.scenarios), len(plan.controllers), len(plan.seeds), variants)


def _check_counts(source: str, scenarios: int, controllers: int, seeds: int, variants: int | None) -> None:
    """Scenarios x (controllers + gain-point variants) x seeds against the sweep cap, from the counts alone.

    Called before any scenario is loaded or controller built (and before any list of that size
    exists); ``variants`` is None without the Pareto mode.
    """
    from flatrack.core.limits import MAX_SWEEP_RUNS, count_text  # noqa: PLC0415

    n = scenarios * (controllers + (variants or 0)) * seeds
    if n > MAX_SWEEP_RUNS:
        key = "pareto.points" if variants is not None else "seeds"
        raise ScenarioError(source, key, f"the comparison would make {count_text(n)} runs, over the cap of "
                            f"{count_text(MAX_SWEEP_RUNS)} per sweep ({scenarios} scenarios x "
                            f"{controllers + (variants or 0)} controllers and gain points x {seeds} seeds)")


# --------------------------------------------------------------------------- reading a file


def _digest(path: Path) -> str:
    from flatrack.core.limits import TOML_MAX_BYTES  # noqa: PLC0415
    from flatrack.safe_files import read_bytes  # noqa: PLC0415

    return hashlib.sha256(read_bytes(path, TOML_MAX_BYTES)).hexdigest()[:16]


def _scenario_entries(items, source: str, base_dir: Path, depth: int = 0) -> list[tuple[str, Path]]:
    """(key, path) of every scenario file named, shipped suites expanded."""
    out = []
    for i, item in enumerate(items):
        key = f"scenarios[{i}]"
        if not isinstance(item, str) or not item.strip():
            raise ScenarioError(source, key, "must be a scenario file path or a shipped suite name")
        if item in SUITES and not (base_dir / item).exists():
            if depth > 2:
                raise ScenarioError(source, key, f"suite {item!r} includes itself")
            suite = suite_path(item)
            data = _read(suite)
            out += _scenario_entries(data.get("scenarios", []), str(suite), suite.parent, depth + 1)
            continue
        path = Path(item) if Path(item).is_absolute() else base_dir / item
        if not path.is_file():
            raise ScenarioError(source, key, f"file not found: {path} (shipped suites: {', '.join(SUITES)})")
        out.append((key, path))
    return out


def _read(path: Path) -> dict:
    from flatrack.io.tables import read_toml  # noqa: PLC0415

    return read_toml(path)


def _controller_entry(item, key: str, source: str) -> tuple[str, str | None, dict]:
    """(name, label, options) of one controller item of a file."""
    from flatrack.control.registry import CONTROLLERS  # noqa: PLC0415

    hint = ("a comparison file names only built-in controllers (" + ", ".join(CONTROLLERS) +
            "); pass a controller of your own in Python: flatrack.compare(..., controllers=[...])")
    if isinstance(item, str):
        item = {"name": item}
    if not isinstance(item, dict):
        raise ScenarioError(source, key, "must be a controller name or a table with a name")
    for bad in _IMPORT_KEYS:
        if bad in item:
            raise ScenarioError(source, f"{key}.{bad}", hint)
    name = item.get("name")
    if not isinstance(name, str):
        raise ScenarioError(source, f"{key}.name", "is required (a built-in controller name)")
    if any(c in name for c in ".:/\\") or name not in CONTROLLERS:
        raise ScenarioError(source, f"{key}.name", f"unknown controller {name!r}; {hint}")
    label = item.get("label", name)
    if not isinstance(label, str) or not label.strip():
        raise ScenarioError(source, f"{key}.label", "must be text")
    options = {k: v for k, v in item.items() if k not in ("name", "label")}
    return name, label, options


def _check_controller(entry: ControllerEntry, key: str, source: str, scenario, dt: float) -> None:
    """Build the controller once on the first scenario: option errors name the file and key."""
    from flatrack.control.common import OptionError  # noqa: PLC0415

    try:
        entry.build(scenario, dt, 0)
    except OptionError as exc:
        raise ScenarioError(source, f"{key}.{exc.key}", str(exc).partition(": ")[2]) from None
    except (TypeError, ValueError) as exc:
        raise ScenarioError(source, key, str(exc)) from None


def _seeds(top) -> list[int]:
    raw = top.raw("seeds", 1)
    if isinstance(raw, list):
        if not raw or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
            raise top.error("seeds", "must be a whole number >= 1 or a non-empty list of whole numbers >= 0")
        if len(set(raw)) != len(raw):
            raise top.error("seeds", "lists a seed twice")
        return [int(s) for s in raw]
    if isinstance(raw, bool) or not isinstance(raw, int) or not 1 <= raw <= 10000:
        raise top.error("seeds", f"must be a whole number in [1, 10000] or a list, got {raw!r}")
    return list(range(raw))


def compare_from_dict(data: dict, source: str = "<dict>", base_dir: Path | None = None) -> ComparePlan:
    """Validate a comparison table (as loaded from TOML); every problem a :class:`ScenarioError`."""
    from flatrack.io.tables import Section  # noqa: PLC0415
    from flatrack.simulation.scenario import MAX_SUBSTEPS  # noqa: PLC0415

    base_dir = Path(base_dir or ".")
    top = Section(source, "", data, base_dir)
    name = top.string("name", Path(source).stem if source != "<dict>" else "comparison")
    description = top.string("description", "")
    raw_scenarios = top.raw("scenarios")
    if not isinstance(raw_scenarios, list) or not raw_scenarios:
        raise top.error("scenarios", "must be a non-empty list of scenario files or suite names")
    seeds = _seeds(top)
    rate_hz = top.number("rate_hz", None, positive=True, hi=_MAX_RATE_HZ)
    substeps = top.number("substeps", DEFAULT_SUBSTEPS, lo=1, hi=MAX_SUBSTEPS, integer=True)
    lost_m = top.number("lost_m", DEFAULT_LOST_M, positive=True)
    plots = top.boolean("plots", True)
    backend = top.string("backend", "python", choices=BACKENDS)
    raw_pareto = top.raw("pareto", None)
    raw_controllers = top.raw("controllers")
    if not isinstance(raw_controllers, list) or not raw_controllers:
        raise top.error("controllers", "must be a non-empty list of controller names or tables")
    top.finish()
    found = _scenario_entries(raw_scenarios, source, base_dir)
    entries, labels = [], set()
    for i, item in enumerate(raw_controllers):
        cname, label, options = _controller_entry(item, f"controllers[{i}]", source)
        if label in labels:
            raise ScenarioError(source, f"controllers[{i}].label", f"{label!r} twice: give each variant a label")
        labels.add(label)
        entries.append(ControllerEntry(label=label, name=cname, options=options))
    pareto = _pareto_spec(raw_pareto, source, base_dir, [c.label for c in entries])
    variants = pareto.variants(entries) if pareto is not None else None
    _check_counts(source, len(found), len(entries), len(seeds), variants)   # before anything is loaded or built
    scenarios = _load_scenarios(found, source)
    plan = ComparePlan(name=name, source=source, scenarios=scenarios, controllers=[], seeds=seeds,
                       rate_hz=rate_hz, substeps=substeps, lost_m=lost_m, plots=plots, description=description,
                       backend=backend)
    _check_loops(plan)
    first, dt = plan.loop_settings(scenarios[0].load())
    for i, entry in enumerate(entries):
        _check_controller(entry, f"controllers[{i}]", source, first, dt)
        plan.controllers.append(entry)
    plan.pareto = pareto
    for entry in plan.family_entries:          # every scaled option set is valid before any run
        _check_controller(entry, "pareto", source, first, dt)
    return plan


def _check_loops(plan: ComparePlan) -> None:
    """Every scenario's loop under the comparison's rate within the sample cap (one line, before any run)."""
    for entry in plan.scenarios:
        plan.loop_settings(entry.load())


def _load_scenarios(found: list[tuple[str, Path]], source: str) -> list[ScenarioEntry]:
    from flatrack.api import load_scenario  # noqa: PLC0415

    entries, labels = [], set()
    for _key, path in found:
        scenario = load_scenario(path)       # errors name the scenario file and key
        label = _unique(scenario.name, labels)
        entries.append(ScenarioEntry(label=label, path=str(path), digest=_digest(path)))
    return entries


def _unique(label: str, taken: set) -> str:
    out, k = label, 2
    while out in taken:
        out, k = f"{label} ({k})", k + 1
    taken.add(out)
    return out


def load_compare(path_or_suite: str | Path) -> ComparePlan:
    """Load and validate a comparison file, or a shipped suite by name (``"paper"``, ``"stress"``)."""
    path = Path(path_or_suite)
    if not path.exists() and str(path_or_suite) in SUITES:
        path = suite_path(str(path_or_suite))
    return compare_from_dict(_read(path), source=str(path), base_dir=path.parent)


# --------------------------------------------------------------------------- one run


#: The fields of a command that move the plant.
_COMMAND_FIELDS = ("v", "omega", "wheel_left", "wheel_right")


def _finite_command(command) -> bool:
    """Whether every field of ``command`` that moves the plant is finite (floats, or arrays of a batch)."""
    try:
        return all(math.isfinite(getattr(command, k)) for k in _COMMAND_FIELDS)
    except TypeError:                       # a batch: arrays (R,)
        import numpy as np  # noqa: PLC0415

        return all(bool(np.all(np.isfinite(getattr(command, k)))) for k in _COMMAND_FIELDS)


class NonFiniteCommand(ArithmeticError):
    """A controller's command is not finite: its run stops there, as that controller's ``non-finite`` failure."""

    def __init__(self, message: str, t: float):
        super().__init__(message)
        self.t = t


class TimedController:
    """A controller whose every :meth:`step` is timed (``time.perf_counter_ns``); the interface passes through.

    A command whose speed, turn rate or wheel speeds are not finite raises :class:`NonFiniteCommand`
    before the plant moves: the controller failed, not the plant or the sensors (whose next
    measurement would otherwise be the first thing to refuse the NaN).
    """

    def __init__(self, inner):
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self.step_ns: list[int] = []

    def reset(self, *args, **kwargs):
        self.step_ns = []
        return self.inner.reset(*args, **kwargs)

    def step(self, t, measurement, *, outer_update=True):
        started = time.perf_counter_ns()
        command = self.inner.step(t, measurement, outer_update=outer_update)
        self.step_ns.append(time.perf_counter_ns() - started)
        if not _finite_command(command):
            import numpy as np  # noqa: PLC0415

            values = {k: np.ravel(getattr(command, k)) for k in _COMMAND_FIELDS}
            shown = ", ".join(f"{k} = {v[~np.isfinite(v)][0]}" for k, v in values.items() if not np.all(np.isfinite(v)))
            raise NonFiniteCommand(f"{self.name}: non-finite command at t = {float(t):g} s ({shown})", float(t))
        return command

    @property
    def speed_state(self):
        return self.inner.speed_state


#: The compare backends (``--backend``).
BACKENDS = ("python", "c")


def check_backend(backend) -> str:
    """``backend`` if it is one of :data:`BACKENDS`; otherwise a one-line :class:`FlatrackError`."""
    if backend not in BACKENDS:
        raise FlatrackError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


def c_capable(scenario, controller) -> bool:
    """Whether a run of ``controller`` on ``scenario`` can run in C with the series of the Python run.

    It can when the C core is built, the scenario has no sensing (sensors, estimator, loop rates,
    disturbances such as an actuator delay: those run through the Python sensing loop) and no
    ``plant`` (the C loop's plant is the kinematic unicycle), its reference has a native C evaluator
    that reproduces the Python one, and ``controller`` is a plain instance (not a subclass, nothing
    wrapping it) of a peer with a C twin (:data:`flatrack.simulation.peers_c.PEERS`) or of the flatness
    tracker (the C core's own law, ``ftk_step``, with the controller's configuration).
    """
    from flatrack.simulation import backend_c  # noqa: PLC0415

    if scenario.sensing is not None or scenario.plant is not None or not backend_c.available():
        return False
    if scenario.simulation.mode != "sampled":
        return False
    from flatrack.simulation.peers_c import PEERS  # noqa: PLC0415

    from flatrack.control.flatness import FlatnessController  # noqa: PLC0415

    if type(controller) not in PEERS and not (type(controller) is FlatnessController
                                              and controller.trajectory is scenario.trajectory):
        return False
    try:
        ref = backend_c.prepare_reference(scenario, "auto", scenario.simulation.duration)
    except FlatrackError:
        return False
    return ref.source == "native"


def _simulate_c(scenario, controller):
    """The C run of a :func:`c_capable` controller: the sampled series of ``simulate_sampled``."""
    from flatrack.control.flatness import FlatnessController  # noqa: PLC0415

    if type(controller) is FlatnessController:
        from flatrack.simulation.backend_c import simulate_c  # noqa: PLC0415

        # the registry's gain overrides live in the controller's configuration; the C law reads it from the scenario
        return simulate_c(scenario.replace(controller=controller.config), reference="native")
    from flatrack.simulation.peers_c import simulate_peer_c  # noqa: PLC0415

    return simulate_peer_c(scenario, controller)


def _sampled_series(r):
    """The comparison's series and metrics of a sampled :class:`~flatrack.simulation.result.SimulationResult`."""
    s = {"t": r.t, "x": r.x, "y": r.y, "theta": r.theta, "x_ref": r.reference[:, 0, 0],
         "y_ref": r.reference[:, 0, 1], "ax_ref": r.reference[:, 2, 0], "ay_ref": r.reference[:, 2, 1],
         "v": r.commands["v"], "omega": r.commands["omega"]}
    s.update({k: r.commands[k] for k in LIMIT_SHARES})
    return s, r.metrics


def _series(scenario, controller):
    """Simulate one run: (time series dict, tracking metrics)."""
    if scenario.sensing is not None:
        from flatrack.simulation.sensing.loop import simulate_batch  # noqa: PLC0415

        seed = scenario.sensing.sensors.seed
        b = simulate_batch(scenario, [seed], controller=controller)
        s = {"t": b.t, "x": b.truth["x"][:, 0], "y": b.truth["y"][:, 0], "theta": b.truth["theta"][:, 0],
             "x_ref": b.reference[:, 0, 0], "y_ref": b.reference[:, 0, 1], "ax_ref": b.reference[:, 2, 0],
             "ay_ref": b.reference[:, 2, 1], "v": b.commands["v"][:, 0], "omega": b.commands["omega"][:, 0]}
        s.update({k: b.commands[k][:, 0] for k in LIMIT_SHARES})
        return s, b.metrics[0]
    from flatrack.simulation.sampled import simulate_sampled  # noqa: PLC0415

    return _sampled_series(simulate_sampled(scenario, controller=controller))


def run_metrics(series: dict, base: dict, step_ns, lost_m: float) -> dict:
    """The comparison's figures of one run from its time series and tracking metrics."""
    import numpy as np  # noqa: PLC0415 (the command line starts without numpy)

    from flatrack.core.metrics import correction_effort  # noqa: PLC0415

    t, v, omega = series["t"], series["v"], series["omega"]
    err = np.hypot(series["x"] - series["x_ref"], series["y"] - series["y_ref"])
    finite = bool(np.all(np.isfinite(err)) and np.all(np.isfinite(v)) and np.all(np.isfinite(omega)))
    dt = np.diff(t)
    a_t = np.diff(v) / dt
    # Effort of the robot's own acceleration (tangential dv/dt and normal v omega), the same for every law.
    effort = float(np.sum((a_t ** 2 + (v[:-1] * omega[:-1]) ** 2) * dt)) if finite else math.nan
    # The part of it the feedback adds beyond the reference's own acceleration (separates the laws).
    correction = (correction_effort(t, v, omega, series["theta"], np.stack([series["ax_ref"], series["ay_ref"]], 1))
                  if finite and "theta" in series else math.nan)
    peak_accel = float(np.max(np.hypot(a_t, v[:-1] * omega[:-1]))) if finite and len(dt) else math.nan
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    # Share of the run's time at each limit, each sample standing for the interval after it
    # (as time_saturated_s in flatrack.core.metrics).
    shares = {f"share_{k}": (float(np.sum(dt[np.asarray(series[k], bool)[:-1]])) / span if span > 0 else 0.0)
              if k in series else math.nan for k in LIMIT_SHARES}
    e0 = float(err[0])
    reasons = []
    if not finite:
        reasons.append("non-finite")
    else:
        if float(err[-1]) > max(e0, lost_m):
            reasons.append("diverged")
        if base.get("steady_state_mean_error_m", 0.0) > lost_m:
            reasons.append("lost")
    us = np.asarray(step_ns, float) / 1e3
    keys = ("max_deviation_m", "settling_time_s", "settling_band_m", "steady_state_mean_error_m", "rms_error_m",
            "iae_m_s", "final_error_m", "peak_radial_accel_m_s2", "time_saturated_s", "time_near_singular_s",
            "duration_s")
    out = {k: base.get(k) for k in keys}
    out.update(shares)
    out.update({"initial_error_m": e0, "effort_m2_s3": effort, "correction_effort_m2_s3": correction,
                "peak_accel_m_s2": peak_accel, "failure": ",".join(reasons),
                "failed": bool(reasons), "steps": int(len(us)),
                "compute_p50_us": float(np.percentile(us, 50)) if len(us) else math.nan,
                "compute_p99_us": float(np.percentile(us, 99)) if len(us) else math.nan,
                "compute_max_us": float(us.max()) if len(us) else math.nan})
    return out


def run_one(plan: ComparePlan, scenario, dt: float, entry: ControllerEntry, seed: int) -> tuple[dict, dict]:
    """One run in this process: its figures (:func:`run_metrics` plus the controller's diagnostics) and series.

    ``scenario`` and ``dt`` as :meth:`ComparePlan.loop_settings` gives them.
    """
    if scenario.sensing is not None:
        sensors = replace(scenario.sensing.sensors, seed=int(seed))
        scenario = scenario.replace(sensing=replace(scenario.sensing, sensors=sensors))
    controller = entry.build(scenario, dt, int(seed))
    if plan.backend == "c" and c_capable(scenario, controller):
        started = time.perf_counter_ns()
        result = _simulate_c(scenario, controller)
        wall = time.perf_counter_ns() - started
        series, base = _sampled_series(result)
        steps = len(series["t"])
        # The C loop is not timed per step: each step gets the whole run's wall time (Python set-up included) / steps.
        row = run_metrics(series, base, [wall / steps] * steps, plan.lost_m)
        row["backend"] = "c"
        return row, series
    timed = TimedController(controller)
    try:
        series, base = _series(scenario, timed)
    except NonFiniteCommand as exc:
        import numpy as np  # noqa: PLC0415

        # The run ends at the controller's first non-finite command: its figures are those of a
        # non-finite series (NaN), its failure "non-finite", and no series is stored.
        stop = {k: np.array([0.0, exc.t]) if k == "t" else np.full(2, math.nan)
                for k in ("t", "x", "y", "theta", "x_ref", "y_ref", "ax_ref", "ay_ref", "v", "omega")}
        row = run_metrics(stop, {}, timed.step_ns, plan.lost_m)
        row.update(backend="python", failure_detail=str(exc)[:500])
        return row, None
    row = run_metrics(series, base, timed.step_ns, plan.lost_m)
    row["backend"] = "python"
    diagnostics = getattr(timed.inner, "diagnostics", None)
    if callable(diagnostics):
        row.update(diagnostics())
    return row, series


def run_points(plan: ComparePlan, out_dir: str, params: dict, runs: list[tuple]) -> list[dict]:
    """The sweep task of a comparison: the runs of one (scenario, controller) point; never raises for a run."""
    scen = next(s for s in plan.scenarios if s.label == params["scenario"])
    ctl = next(c for c in plan.all_controllers if c.label == params["controller"])
    head = {"scenario": scen.label, "controller": ctl.label, "controller_name": ctl.name or "",
            "family": ctl.family or ctl.label, "scale": float(ctl.scale),
            "options_json": params["options"], "params_json": json.dumps(params, sort_keys=True)}
    try:
        scenario, dt = plan.loop_settings(scen.load())
    except Exception as exc:  # noqa: BLE001 - every failure becomes a stored row
        return [_error_row(r, head, exc, 0.0) for r in runs]
    rows = []
    for run in runs:
        index, rid, point, seed = run
        started = time.perf_counter()
        try:
            metrics, series = run_one(plan, scenario, dt, ctl, seed)
        except Exception as exc:  # noqa: BLE001
            rows.append(_error_row(run, head, exc, time.perf_counter() - started))
            continue
        if seed == plan.seeds[0] and series is not None:
            _store_series(Path(out_dir) / "series", rid, series)
        rows.append({"run_index": index, "run_id": rid, "point": point, "seed": seed, "status": "ok", "error": "",
                     "elapsed_s": time.perf_counter() - started, "loop_period_s": dt, **head, **metrics})
    return rows


def _error_row(run, head: dict, exc: BaseException, elapsed: float) -> dict:
    index, rid, point, seed = run
    text = f"{type(exc).__name__}: {exc}"
    return {"run_index": index, "run_id": rid, "point": point, "seed": seed, "status": "error",
            "error": text[:2000], "elapsed_s": elapsed, **head}


def _store_series(directory: Path, run_id: str, series: dict) -> None:
    """The run's time series as ``series/<run_id>.npz``, written atomically."""
    import numpy as np  # noqa: PLC0415

    from flatrack.safe_files import atomic_output, output_folder  # noqa: PLC0415

    output_folder(directory)
    with atomic_output(directory / f"{run_id}.npz") as fh:
        np.savez(fh, **{k: np.asarray(v, float) for k, v in series.items()})


# --------------------------------------------------------------------------- running


@dataclass
class CompareOutcome:
    """What a comparison did and wrote."""

    total: int
    skipped: int
    done: int
    failed: int
    wall_time_s: float
    table: Any
    report: Path
    results: Path


def run_plan(plan: ComparePlan, out_dir: str | Path, *, scheduler: str | None = None, workers: int | None = None,
             processes: bool = True, progress: bool = False, retry_failed: bool = False, inline: bool | None = None,
             say=None) -> CompareOutcome:
    """Run (or resume) a comparison and write its report; see the module docstring."""
    from flatrack.extras import require  # noqa: PLC0415

    started = time.perf_counter()
    spec = plan.spec()
    out = Path(out_dir)
    if inline is None:
        inline = len(spec.runs) == 1 and scheduler is None
    # Before any run: the store and its table, the progress bar and the cluster, the figures.
    require("pandas", "pyarrow", "tqdm", *(("dask", "distributed") if not inline and (processes or scheduler) else ()),
            *(("matplotlib",) if plan.plots else ()), feature="a comparison", extra="compare")
    from flatrack.apps.compare_report import write_report  # noqa: PLC0415
    from flatrack.apps.sweep.runner import run_sweep  # noqa: PLC0415
    outcome = run_sweep(spec, out, scheduler=scheduler, workers=workers, processes=processes, progress=progress,
                        summary=False, retry_failed=retry_failed, say=say, task=partial(run_points, plan, str(out)),
                        inline=inline, results_name="comparison.parquet")
    import pandas as pd  # noqa: PLC0415

    from flatrack.core.limits import STORE_FILE_MAX_BYTES  # noqa: PLC0415
    from flatrack.safe_files import open_checked  # noqa: PLC0415

    with open_checked(outcome.results, STORE_FILE_MAX_BYTES, follow_symlinks=False) as fh:
        table = pd.read_parquet(fh)
    report = write_report(plan, table, out)
    return CompareOutcome(total=outcome.total, skipped=outcome.skipped, done=outcome.done, failed=outcome.failed,
                          wall_time_s=time.perf_counter() - started, table=table, report=report,
                          results=outcome.results)


# --------------------------------------------------------------------------- Python and command line


def _python_scenarios(scenarios) -> list[ScenarioEntry]:
    from flatrack.simulation.scenario import Scenario  # noqa: PLC0415

    items = scenarios if isinstance(scenarios, (list, tuple)) else [scenarios]
    found, objects = [], []
    for i, item in enumerate(items):
        if isinstance(item, Scenario):
            objects.append(item)
        elif isinstance(item, (str, Path)):
            found += _scenario_entries([str(item)], "<python>", Path("."))
        else:
            raise FlatrackError(f"scenarios[{i}]: give a scenario file, a suite name or a Scenario, "
                                f"got {type(item).__name__}")
    entries = _load_scenarios(found, "<python>")
    labels = {e.label for e in entries}
    for scenario in objects:
        digest = hashlib.sha256(repr((scenario, getattr(scenario.trajectory, "spec", None))).encode()).hexdigest()
        entries.append(ScenarioEntry(label=_unique(scenario.name, labels), scenario=scenario, digest=digest[:16]))
    if not entries:
        raise FlatrackError("compare: give at least one scenario")
    return entries


def _python_controllers(controllers, plan: ComparePlan) -> list[ControllerEntry]:
    from flatrack.control.registry import CONTROLLERS  # noqa: PLC0415

    items = list(CONTROLLERS) if controllers is None else list(controllers)
    first, dt = plan.loop_settings(plan.scenarios[0].load())
    entries, labels = [], set()
    for i, item in enumerate(items):
        key = f"controllers[{i}]"
        if isinstance(item, (str, dict)):
            cname, label, options = _controller_entry(item, key, "<python>")
            entry = ControllerEntry(label=label, name=cname, options=options)
            _check_controller(entry, key, "<python>", first, dt)
        elif callable(item) or (hasattr(item, "step") and hasattr(item, "reset")):
            is_object = hasattr(item, "step") and hasattr(item, "reset")
            if is_object and len(plan.scenarios) > 1:
                raise FlatrackError(f"{key}: a controller object tracks the reference it was built with; for several "
                                    "scenarios give a factory f(scenario, dt, seed) -> controller")
            label = getattr(item, "name", None) or getattr(item, "__name__", type(item).__name__)
            entry = ControllerEntry(label=str(label), obj=item)
        else:
            raise FlatrackError(f"{key}: give a built-in name, a table, a controller or a factory")
        if entry.label in labels:
            entry = replace(entry, label=_unique(entry.label, labels))
        labels.add(entry.label)
        entries.append(entry)
    return entries


def compare(scenarios, controllers=None, *, out, seeds=1, rate_hz: float | None = None,
            substeps: int = DEFAULT_SUBSTEPS, lost_m: float = DEFAULT_LOST_M, name: str = "comparison",
            workers: int | None = None, scheduler: str | None = None, processes: bool = True,
            progress: bool = False, plots: bool = True, pareto=None, backend: str = "python") -> CompareOutcome:
    """Compare tracking controllers on the same scenarios (the Python form of ``flatrack compare``).

    Parameters
    ----------
    scenarios : scenario file, suite name (``"paper"``, ``"stress"``), Scenario, or a list of them
    controllers : list, optional
        Built-in names (``"kanayama"``), tables (``{"name": "nmpc", "solver": "sqp", "label": ...}``),
        your own controller objects (one scenario only: a controller tracks the reference it was
        built with) or factories ``f(scenario, dt, seed) -> Controller`` (``dt`` the loop period,
        s). Default: every built-in controller with its defaults.
    out : path
        Output directory (resumable store, ``comparison.md``, ``comparison.parquet``, figures).
    seeds : int or list of int
    rate_hz, substeps, lost_m : see :mod:`flatrack.apps.compare`.
    workers, scheduler, processes, progress
        The Dask cluster (as for sweeps); user objects must be picklable (cloudpickle) for
        worker processes, or pass ``processes=False``.
    pareto : bool, dict or ParetoSpec, optional
        The Pareto mode: ``True`` (17 scalings of each built-in controller's gains from 1/4 to 4),
        a dict with the keys of a file's ``[pareto]`` table (``points``, ``min_scale``,
        ``max_scale``, ``controllers``), or a :class:`ParetoSpec`. See docs/compare.md.
    backend : {"python", "c"}
        ``"c"``: each run whose controller has a C twin, on a scenario the C loop covers
        (:func:`c_capable`), runs in C (the same series to rounding, which a hard-saturated loop
        amplifies: see above; compute = the C run's wall time / steps); every other run in
        Python. The rows' ``backend`` column says which ran.

    Returns
    -------
    CompareOutcome
    """
    from flatrack.control.registry import CONTROLLERS  # noqa: PLC0415
    from flatrack.core.limits import MAX_SEEDS  # noqa: PLC0415

    check_backend(backend)
    if isinstance(seeds, int) and not isinstance(seeds, bool) and not 1 <= seeds <= MAX_SEEDS:
        raise FlatrackError(f"seeds: give a count from 1 to {MAX_SEEDS} or distinct whole numbers >= 0, got {seeds}")
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seed_list or min(seed_list) < 0 or len(set(seed_list)) != len(seed_list):
        raise FlatrackError("seeds: give a count >= 1 or distinct whole numbers >= 0")
    plan = ComparePlan(name=name, source="<python>", scenarios=_python_scenarios(scenarios), controllers=[],
                       seeds=seed_list, rate_hz=_python_rate(rate_hz), substeps=int(substeps), lost_m=float(lost_m),
                       plots=plots, backend=backend)
    items = list(CONTROLLERS) if controllers is None else list(controllers)
    _check_counts("<python>", len(plan.scenarios), len(items), len(seed_list), None)
    _check_loops(plan)
    plan.controllers = _python_controllers(items, plan)
    if pareto is not None and pareto is not False:
        _set_pareto(plan, pareto if isinstance(pareto, ParetoSpec)
                    else _pareto_spec(pareto, "<python>", Path("."), [c.label for c in plan.controllers]), "<python>")
    return run_plan(plan, out, scheduler=scheduler, workers=workers, processes=processes, progress=progress)


def _python_rate(rate_hz):
    """``rate_hz`` of :func:`compare` under the rule of the file's key (``(0, 1e5]`` Hz), or None."""
    if rate_hz is None:
        return None
    from flatrack.core.numbers import number_problem  # noqa: PLC0415

    problem, rate = number_problem(rate_hz, positive=True, hi=_MAX_RATE_HZ)
    if problem is not None:
        raise ScenarioError("<python>", "rate_hz", problem)
    return rate


def _set_pareto(plan: ComparePlan, spec: ParetoSpec, source: str) -> None:
    """Give ``plan`` the Pareto mode ``spec``: checked against the sweep cap and every option set built once."""
    plan.pareto = spec
    _check_runs(plan, source)
    first, dt = plan.loop_settings(plan.scenarios[0].load())
    for entry in plan.family_entries:
        _check_controller(entry, "pareto", source, first, dt)


def _handler(args) -> int:
    from flatrack.apps.cli_common import check_scheduler, check_workers, no_run_finished  # noqa: PLC0415
    from flatrack.apps.tasks import TaskError  # noqa: PLC0415

    check_workers(args.workers)
    check_scheduler(args.scheduler)
    plan = load_compare(args.compare)
    if args.no_plots:
        plan.plots = False
    if args.pareto and plan.pareto is None:
        _set_pareto(plan, ParetoSpec(), plan.source)
    if args.backend is not None:
        plan.backend = check_backend(args.backend)

    def say(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    runs = len(plan.scenarios) * len(plan.all_controllers) * len(plan.seeds)
    family = (f" (Pareto mode: {plan.pareto.points} gain scalings from {plan.pareto.min_scale:g} to "
              f"{plan.pareto.max_scale:g})" if plan.pareto is not None else "")
    say(f"{plan.name}: {len(plan.scenarios)} scenarios x {len(plan.all_controllers)} controllers{family} x "
        f"{len(plan.seeds)} seeds = {runs} runs -> {args.out}")
    outcome = run_plan(plan, args.out, scheduler=args.scheduler, workers=args.workers,
                       progress=not (args.quiet or args.no_progress), retry_failed=args.retry_failed, say=say)
    if outcome.skipped:
        say(f"skipped {outcome.skipped} runs already stored")
    say(f"{outcome.done} runs ok, {outcome.failed} failed this time; {outcome.total} in the comparison; "
        f"{outcome.wall_time_s:.1f} s wall")
    if plan.backend == "c":
        from flatrack.apps.compare_report import c_runs  # noqa: PLC0415

        say(f"backend c: {c_runs(outcome.table)} of {len(outcome.table)} runs ran in C, the rest in Python")
    say(f"report: {outcome.report}; table: {outcome.results}")
    nothing = no_run_finished(plan.source, outcome.table, "comparison", outcome.report)
    if nothing:
        raise TaskError(nothing)
    return 0


def register(subparsers) -> None:
    """Add the ``compare`` subcommand to the ``flatrack`` argument parser."""
    p = subparsers.add_parser(
        "compare", help="compare tracking controllers side by side on the same scenarios",
        description="Run scenarios x built-in controllers (flatness, feedforward, kanayama, ramsete, ltv_lqr, "
                    "pure_pursuit, nmpc, mppi; gain overrides from the file) x seeds on the same plants, sensors, "
                    "limits and references, through the resumable sweep store (a Dask cluster for more than one "
                    "run). Writes DIR/comparison.md (a table per scenario and who wins where, and why), "
                    "DIR/comparison.parquet (a row per run) and overlay figures. COMPARE is a comparison file "
                    "or a shipped suite (" + ", ".join(SUITES) + "). See docs/compare.md.")
    p.add_argument("compare", metavar="COMPARE", help="comparison file (.toml), or a shipped suite: " + ", ".join(SUITES))
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="address of an existing Dask scheduler")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster")
    p.add_argument("--retry-failed", action="store_true", help="rerun the runs stored as failed")
    p.add_argument("--pareto", action="store_true",
                   help="Pareto mode: each controller over 17 scalings of its gains (1/4 to 4; a [pareto] table in "
                        "the file sets them; nmpc and mppi over 5 of them), error against effort and peak acceleration, "
                        "the fronts and who wins where")
    p.add_argument("--backend", default=None, choices=BACKENDS,
                   help="c: runs whose controller has a C twin (flatness, kanayama, ramsete, feedforward, "
                        "pure_pursuit, ltv_lqr) on scenarios without sensors or plant run in C; the rest in Python "
                        "(default: the file's backend key, else python)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=_handler)
