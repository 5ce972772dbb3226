"""Parameter sweeps and Monte Carlo studies on a Dask ``distributed`` cluster.

- :mod:`.spec` -- sweep files (grid or random draws over dotted scenario keys, seeds per point);
- :mod:`.runner` -- execution on a local or remote Dask cluster with streaming results;
- :mod:`.store` -- the resumable Parquet results store (one file per run, then one table);
- :mod:`.summary` -- error statistics against each swept parameter (PNG, Markdown);
- :mod:`.cli` -- ``flatrack sweep SWEEP.toml --out DIR``.

See ``docs/sweeps.md``.
"""

import importlib

_EXPORTS = {"SweepOutcome": "runner", "run_sweep": "runner", "SweepSpec": "spec", "load_sweep": "spec",
            "run_id": "spec", "sweep_from_dict": "spec", "ResultStore": "store"}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    # Loaded on first use: `flatrack --help` must not import Dask, pandas and pyarrow.
    if name not in _EXPORTS:
        raise AttributeError(name)
    return getattr(importlib.import_module(f"flatrack.apps.sweep.{_EXPORTS[name]}"), name)
