"""Optional libraries: which extra brings each one, and the one check a feature makes before using it.

``pip install flatrack`` brings the tracker, the trajectories, the C core binding and the
kinematic simulators (NumPy, SciPy, cffi). Every other library comes with an extra of
``pyproject.toml`` (the README's "Install" table says which feature needs which).
:data:`OPTIONAL` maps each library to its extra; a feature calls :func:`require` where it
imports its library, or before it starts work, and a missing library is one
:class:`MissingExtraError` line naming the extra to install, e.g.
``[plant] kind = "mujoco" needs MuJoCo: pip install 'flatrack[physics]'``, which the command
line prints without a traceback. ``tests/test_extras.py`` checks :data:`OPTIONAL` against
``pyproject.toml`` and the README's table.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import NamedTuple

from flatrack.errors import FlatrackError

__all__ = ["OPTIONAL", "MissingExtraError", "OptionalLibrary", "require"]


class OptionalLibrary(NamedTuple):
    """An optional library: the distribution that brings it, its extra and its name in messages."""

    distribution: str
    extra: str
    label: str


#: Top-level import name -> the optional library (the extras' own list is pyproject.toml's).
OPTIONAL: dict[str, OptionalLibrary] = {
    "mujoco": OptionalLibrary("mujoco", "physics", "MuJoCo"),
    "matplotlib": OptionalLibrary("matplotlib", "plots", "matplotlib"),
    "sympy": OptionalLibrary("sympy", "synth", "SymPy"),
    "dask": OptionalLibrary("dask", "sweep", "Dask"),
    "distributed": OptionalLibrary("distributed", "sweep", "Dask distributed"),
    "pandas": OptionalLibrary("pandas", "sweep", "pandas"),
    "pyarrow": OptionalLibrary("pyarrow", "sweep", "pyarrow"),
    "tqdm": OptionalLibrary("tqdm", "sweep", "tqdm"),
    "casadi": OptionalLibrary("casadi", "compare", "CasADi"),
    "osqp": OptionalLibrary("osqp", "compare", "OSQP"),
    "control": OptionalLibrary("control", "compare", "python-control"),
    "toppra": OptionalLibrary("toppra", "path", "TOPP-RA"),
    "cyclonedds": OptionalLibrary("cyclonedds", "ros2", "Cyclone DDS"),
    "rosbags": OptionalLibrary("rosbags", "ros2", "rosbags"),
}


class MissingExtraError(FlatrackError, ImportError):
    """A feature needs an optional library that is not installed (or does not import).

    Attributes
    ----------
    feature : str
        What was asked for, e.g. ``'[plant] kind = "mujoco"'`` or ``"flatrack sweep"``.
    modules : tuple of str
        The import names that failed.
    extra : str
        The extra that brings them (``"physics"``, ``"sweep,plots"``, ...).
    """

    def __init__(self, feature: str, modules: tuple[str, ...], extra: str, reason: str | None = None):
        self.feature = feature
        self.modules = tuple(modules)
        self.extra = extra
        names = [_label(m) for m in self.modules]
        labels = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
        install = f"pip install 'flatrack[{extra}]'"
        text = (f"{feature} needs {labels}: {install}" if reason is None
                else f"{feature} needs {labels}, which is installed but does not import ({reason}): "
                     f"reinstall it with {install}")
        super().__init__(text, name=self.modules[0])


def _top(module: str) -> str:
    return module.partition(".")[0]


def _label(module: str) -> str:
    known = OPTIONAL.get(_top(module))
    return known.label if known is not None else module


def _extra_of(modules, extra: str | None) -> str:
    if extra is not None:
        return extra
    extras = []
    for m in modules:
        known = OPTIONAL.get(_top(m))
        if known is None:
            raise ValueError(f"require: {m!r} is not an optional library of flatrack.extras.OPTIONAL; give extra=")
        if known.extra not in extras:
            extras.append(known.extra)
    return ",".join(extras)


def _absent(exc: ImportError, name: str) -> str | None:
    """The top-level name of the optional library whose absence made importing ``name`` fail, or None.

    The library itself, one of its parts, or another optional library it imports in turn (as
    ``dask.distributed`` imports ``distributed``, re-raising a plain ImportError) counts; a missing
    dependency of the library's own is a broken install.
    """
    seen = exc
    while seen is not None:
        if isinstance(seen, ModuleNotFoundError) and seen.name is not None:
            top = _top(seen.name)
            if top == _top(name) or top in OPTIONAL:
                return top
        seen = seen.__cause__ or seen.__context__
    return None


def require(module: str, *more: str, feature: str, extra: str | None = None) -> ModuleType | tuple[ModuleType, ...]:
    """Import optional libraries for ``feature``, or raise one :class:`MissingExtraError` line.

    Parameters
    ----------
    module, *more : str
        Import names (``"mujoco"``, ``"pyarrow.parquet"``); each top-level name should be a key of
        :data:`OPTIONAL`, which says which extra brings it.
    feature : str
        What needs them, as the user asked for it (a scenario key, a command), e.g.
        ``'[plant] kind = "mujoco"'``; the message starts with it.
    extra : str, optional
        The extra to advise instead of the libraries' own (e.g. ``"all"`` for a feature that
        needs several extras).

    Returns
    -------
    module or tuple of modules
        The imported module when one name is given, else a tuple in the order given.

    Raises
    ------
    MissingExtraError
        Naming every one of the names that is not installed and the extra to install; or,
        for an installed library whose import fails (a missing system library, say), the
        import's own message.
    """
    names = (module,) + more
    loaded: list[ModuleType] = []
    missing: list[str] = []
    for name in names:
        try:
            loaded.append(importlib.import_module(name))
        except ImportError as exc:
            absent = _absent(exc, name)
            if absent is None:
                # Installed but broken (a missing system library, say): the import's own words.
                raise MissingExtraError(feature, (name,), _extra_of((name,), extra),
                                        " ".join(str(exc).split())[:200]) from None
            if absent not in missing:
                missing.append(absent)
    if missing:
        raise MissingExtraError(feature, tuple(missing), _extra_of(missing, extra))
    return loaded[0] if len(loaded) == 1 else tuple(loaded)
