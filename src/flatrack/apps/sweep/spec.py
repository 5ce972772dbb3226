"""Sweep files: which scenario, which parameters, which values, how many seeds.

A sweep file (TOML) names a base scenario and the parameters to vary, by
dotted key into the scenario's table::

    [sweep]
    name = "circle: wheel-radius mismatch x positioning noise"
    scenario = "circle_sensors.toml"     # relative to this file
    mode = "grid"                         # grid (all combinations) or random (draws)
    seeds = 10                            # seeds per point: seed_start .. seed_start + 9
    seed_start = 0
    summary_metrics = ["steady_state_mean_error_m", "max_deviation_m"]

    [parameters]
    "disturbances.wheel_radius_scale" = [0.95, 1.0, 1.05]
    "sensors.lps.noise_std" = { linspace = [0.0, 0.05, 6] }

In ``random`` mode, ``points`` parameter points are drawn with
``random_seed``; each parameter is ``{ uniform = [lo, hi] }``,
``{ loguniform = [lo, hi] }``, ``{ normal = [mean, std] }``, or a list (a
uniform choice among its items). Every run is identified by a stable run id,
a hash of its parameter values and seed (:func:`run_id`).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatrack.errors import FlatrackError, ScenarioError
from flatrack.api import scenario_from_dict
from flatrack.core import limits
from flatrack.core.limits import count_text
from flatrack.io.tables import Section, read_toml, show_value
from flatrack.simulation.scenario import Scenario

__all__ = ["SweepSpec", "Run", "load_sweep", "sweep_from_dict", "run_id", "apply_parameters", "DEFAULT_METRICS"]

DEFAULT_METRICS = ("steady_state_mean_error_m", "max_deviation_m", "rms_error_m")
MODES = ("grid", "random")


def run_id(params: dict, seed: int) -> str:
    """Stable identifier of a run: the first 16 hex digits of SHA-256 of its parameters and seed."""
    text = json.dumps({"params": params, "seed": int(seed)}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Run:
    """One run of a sweep: a parameter point and a seed."""

    index: int
    run_id: str
    point: int
    params: dict
    seed: int


@dataclass
class SweepSpec:
    """A validated sweep.

    Attributes
    ----------
    name : str
    source : str
        The sweep file.
    scenario_path : Path
        The base scenario file.
    base : dict
        The base scenario table as loaded from TOML.
    parameters : list of str
        Dotted keys, in file order.
    points : list of dict
        Parameter values of each point.
    seeds : list of int
        Seeds run at every point.
    summary_metrics : tuple of str
    """

    name: str
    source: str
    scenario_path: Path
    base: dict
    parameters: list
    points: list
    seeds: list
    mode: str = "grid"
    summary_metrics: tuple = DEFAULT_METRICS
    runs: list = field(default_factory=list)

    def __post_init__(self):
        if not self.runs:
            index = 0
            for p, params in enumerate(self.points):
                for seed in self.seeds:
                    self.runs.append(Run(index, run_id(params, seed), p, params, int(seed)))
                    index += 1

    @property
    def base_hash(self) -> str:
        """Hash of the base scenario's content (results of another base must not be mixed in)."""
        text = json.dumps(self.base, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def scenario(self, params: dict) -> Scenario:
        """The scenario of one parameter point (validated)."""
        return build_scenario(self.base, params, str(self.scenario_path), self.scenario_path.parent)


def apply_parameters(base: dict, params: dict) -> dict:
    """A deep copy of ``base`` with each dotted key set (missing tables are created)."""
    data = copy.deepcopy(base)
    for key, value in params.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise FlatrackError(f"parameter {key!r}: {part!r} is not a table in the scenario")
            node = child
        node[parts[-1]] = value
    return data


def build_scenario(base: dict, params: dict, source: str, base_dir: Path) -> Scenario:
    """Validate the scenario of one parameter point."""
    return scenario_from_dict(apply_parameters(base, params), source=source, base_dir=base_dir)


#: The kind of each sweep value; all values of one parameter must be of one kind, so that
#: every run file stores the parameter in a column of one type.
_KINDS = ((bool, "booleans"), ((int, float), "numbers"), (str, "text"), (list, "lists"), (dict, "tables"))


def _kind(value: Any) -> str | None:
    for types, kind in _KINDS:
        if isinstance(value, types):
            return kind
    return None


def _check_values(sec: Section, key: str, values: list) -> None:
    """One kind of value per parameter: all numbers, or all text, or all booleans (or all lists/tables)."""
    kinds = []
    for i, value in enumerate(values):
        kind = _kind(value)
        if kind is None:
            raise sec.error(f"{key}[{i}]", f"{show_value(value)} cannot be swept (give numbers, text, "
                                          "booleans, lists or tables)")
        if kind not in kinds:
            kinds.append(kind)
    if len(kinds) > 1:
        raise sec.error(key, f"mixes {' and '.join(kinds)}; all values of a parameter must be numbers, "
                             "or all text, or all booleans")


def _check_count(sec: Section, key: str, count: int) -> None:
    if count > limits.MAX_VALUES_PER_PARAMETER:
        raise sec.error(key, f"{count_text(count)} values is more than the cap of "
                             f"{count_text(limits.MAX_VALUES_PER_PARAMETER)} per parameter")


def _axis(sec: Section, key: str) -> tuple[int, Callable[[], list]]:
    """Validate one grid axis; return its length and a function that builds its values.

    The length is known (and checked) before any value is built: a ``linspace``
    count is only a number until every size check has passed.
    """
    raw = sec.raw(key)
    if isinstance(raw, list):
        if not raw:
            raise sec.error(key, "needs at least one value")
        _check_count(sec, key, len(raw))
        _check_values(sec, key, raw)
        return len(raw), lambda: [_plain(v) for v in raw]
    if isinstance(raw, dict) and set(raw) == {"linspace"}:
        spec = raw["linspace"]
        if (not isinstance(spec, list) or len(spec) != 3 or
                not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in spec)
                or spec[2] != int(spec[2]) or spec[2] < 1):
            raise sec.error(key, "linspace must be [start, stop, count] with finite numbers and a whole count >= 1")
        count = int(spec[2])
        _check_count(sec, key, count)
        start, stop = float(spec[0]), float(spec[1])
        return count, lambda: [float(v) for v in np.linspace(start, stop, count)]
    raise sec.error(key, "in grid mode give a list of values or { linspace = [start, stop, count] }")


def _plain(value: Any) -> Any:
    """TOML values are plain JSON-like values already; lists are copied."""
    return [_plain(v) for v in value] if isinstance(value, list) else value


def _check_draw(sec: Section, key: str) -> None:
    """Validate a random-mode parameter before anything is drawn."""
    raw = sec.raw(key)
    if isinstance(raw, list):
        if not raw:
            raise sec.error(key, "needs at least one value")
        _check_count(sec, key, len(raw))
        _check_values(sec, key, raw)
        return
    if not isinstance(raw, dict) or len(raw) != 1:
        raise sec.error(key, "give one of uniform, loguniform, normal = [a, b], or a list of choices")
    (kind, args), = raw.items()
    if (not isinstance(args, list) or len(args) != 2 or
            not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in args)):
        raise sec.error(f"{key}.{kind}", "must be two finite numbers")
    a, b = float(args[0]), float(args[1])
    if kind == "uniform":
        if not b > a:
            raise sec.error(f"{key}.uniform", "needs lo < hi")
    elif kind == "loguniform":
        if not (b > a > 0):
            raise sec.error(f"{key}.loguniform", "needs 0 < lo < hi")
    elif kind == "normal":
        if b < 0:
            raise sec.error(f"{key}.normal", "needs std >= 0")
    else:
        raise sec.error(key, f"unknown distribution {kind!r} (uniform, loguniform, normal, or a list)")


def _draws(sec: Section, key: str, count: int, rng: np.random.Generator) -> list:
    """``count`` draws of a parameter checked by :func:`_check_draw`."""
    raw = sec.raw(key)
    if isinstance(raw, list):
        return [_plain(raw[i]) for i in rng.integers(0, len(raw), count)]
    (kind, args), = raw.items()
    a, b = float(args[0]), float(args[1])
    if kind == "uniform":
        values = rng.uniform(a, b, count)
    elif kind == "loguniform":
        values = np.exp(rng.uniform(math.log(a), math.log(b), count))
    else:
        values = rng.normal(a, b, count)
    return [float(v) for v in values]


def _seeds(sw: Section) -> list[int]:
    """``[sweep] seeds``: a count (from ``seed_start``) or a list of distinct whole numbers >= 0."""
    seeds_raw = sw.raw("seeds", 1)
    if isinstance(seeds_raw, list):
        if not seeds_raw or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_raw):
            raise sw.error("seeds", "must be a count or a non-empty list of whole numbers >= 0")
        if len(set(seeds_raw)) != len(seeds_raw):
            raise sw.error("seeds", "lists a seed twice")
        sw.raw("seed_start", 0)
        return [int(s) for s in seeds_raw]
    count = sw.number("seeds", 1, lo=1, hi=limits.MAX_SEEDS, integer=True)
    start = sw.number("seed_start", 0, lo=0, hi=2 ** 62, integer=True)
    return list(range(start, start + count))


def _swept_keys(params: Section, source: str) -> list[str]:
    """The dotted keys of ``[parameters]``: at least one, each into the scenario and sweepable."""
    keys = list(params.data)
    if not keys:
        raise ScenarioError(source, "parameters", "name at least one parameter to vary")
    for key in keys:
        if not all(part.strip() for part in key.split(".")):
            raise params.error(key, "must be a dotted key into the scenario, e.g. controller.a")
        if key.split(".")[0] in ("name", "description") or key == "trajectory.kind":
            raise params.error(key, "cannot be swept")
    return keys


def sweep_from_dict(data: dict, source: str = "<dict>", base_dir: Path | None = None) -> SweepSpec:
    """Validate a sweep table (as loaded from TOML)."""
    top = Section(source, "", data, base_dir)
    sw = top.table("sweep")
    name = sw.string("name", Path(source).stem if source != "<dict>" else "sweep")
    scenario_path = sw.path("scenario")
    mode = sw.string("mode", "grid", choices=MODES)
    seeds = _seeds(sw)
    points_n = sw.number("points", None, lo=1, hi=limits.MAX_SWEEP_RUNS, integer=True)
    random_seed = sw.number("random_seed", 0, lo=0, hi=2 ** 62, integer=True)
    metrics_raw = sw.raw("summary_metrics", list(DEFAULT_METRICS))
    if not isinstance(metrics_raw, list) or not metrics_raw or not all(isinstance(m, str) for m in metrics_raw):
        raise sw.error("summary_metrics", "must be a non-empty list of metric names")
    sw.finish()

    params = top.table("parameters")
    keys = _swept_keys(params, source)
    # Every size is computed from the counts (exact integers) and checked against the caps
    # of flatrack.core.limits before any point, value or draw is built.
    if mode == "grid":
        if points_n is not None:
            raise ScenarioError(source, "sweep.points", "is for random mode; grid mode uses all combinations")
        axes = [_axis(params, k) for k in keys]
        n_points = math.prod(count for count, _ in axes)
    else:
        if points_n is None:
            raise ScenarioError(source, "sweep.points", "is required in random mode")
        for k in keys:
            _check_draw(params, k)
        n_points = points_n
        if n_points * len(keys) > limits.MAX_DRAWS:
            raise ScenarioError(source, "sweep.points", f"{count_text(n_points)} points x {len(keys)} parameters is "
                                f"{count_text(n_points * len(keys))} draws, more than the cap of "
                                f"{count_text(limits.MAX_DRAWS)}")
    params.finish()
    top.finish()
    n_runs = n_points * len(seeds)
    if n_runs > limits.MAX_SWEEP_RUNS:
        raise ScenarioError(source, "parameters", f"{count_text(n_points)} points x {len(seeds)} seeds is "
                            f"{count_text(n_runs)} runs, more than the cap of "
                            f"{count_text(limits.MAX_SWEEP_RUNS)} per sweep")
    if mode == "grid":
        columns = [build() for _, build in axes]
        points = [dict(zip(keys, combo)) for combo in itertools.product(*columns)]
    else:
        rng = np.random.default_rng(random_seed)
        columns = [_draws(params, k, points_n, rng) for k in keys]
        points = [dict(zip(keys, vals)) for vals in zip(*columns)]

    if not scenario_path.exists():
        raise ScenarioError(source, "sweep.scenario", f"file not found: {scenario_path}")
    base = read_toml(scenario_path)
    spec = SweepSpec(name=name, source=source, scenario_path=scenario_path, base=base, parameters=keys,
                     points=points, seeds=seeds, mode=mode, summary_metrics=tuple(metrics_raw))
    # Fail early on typos: the first point must be a valid scenario (later points that are
    # invalid are recorded as failed runs).
    try:
        spec.scenario(points[0])
    except FlatrackError as exc:
        raise FlatrackError(f"{source}: the first parameter point {points[0]} gives an invalid scenario: {exc}") from None
    if len({r.run_id for r in spec.runs}) != len(spec.runs):
        raise ScenarioError(source, "parameters", "two runs have the same parameters and seed (repeated values?)")
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and validate a sweep file."""
    path = Path(path)
    return sweep_from_dict(read_toml(path), source=str(path), base_dir=path.parent)
