"""Deferred imports for heavy dependencies (SymPy, SciPy submodules) that not every run needs."""

from __future__ import annotations

import importlib

__all__ = ["LazyModule"]


class LazyModule:
    """A module imported on first attribute access (keeps ``import flatrack`` fast)."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        module = importlib.import_module(self._name)
        return getattr(module, attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name}>"
