"""Parameter sweeps and Monte Carlo studies on a Dask ``distributed`` cluster.

- :mod:`.spec` -- sweep files (grid or random draws over dotted scenario keys, seeds per point);
- :mod:`.runner` -- execution on a local or remote Dask cluster with streaming results;
- :mod:`.store` -- the resumable Parquet results store (one file per run, then one table);
- :mod:`.summary` -- error statistics against each swept parameter (PNG, Markdown);
- :mod:`.cli` -- ``flatrack sweep SWEEP.toml --out DIR``.

See ``docs/sweeps.md``.
"""

from flatrack.apps.sweep.runner import SweepOutcome, run_sweep
from flatrack.apps.sweep.spec import SweepSpec, load_sweep, run_id, sweep_from_dict
from flatrack.apps.sweep.store import ResultStore

__all__ = ["SweepOutcome", "run_sweep", "SweepSpec", "load_sweep", "run_id", "sweep_from_dict", "ResultStore"]
