"""Lazy re-exports for package ``__init__`` modules (PEP 562).

A package that re-exports names from its heavy submodules (numpy, scipy, OpenCV) would make
every ``import viscal.<package>.cli`` pay for them; with ``__getattr__ = lazy(__name__,
{...})`` the submodule is imported the first time one of its names is used.
"""

from __future__ import annotations

import importlib


def lazy(package: str, names: dict[str, str]):
    """``__getattr__`` for ``package`` that imports ``names[attr]`` (a submodule, relative
    to the package) on first access of ``attr``."""

    def __getattr__(attr: str):
        if attr not in names:
            raise AttributeError(f"module {package!r} has no attribute {attr!r}")
        value = getattr(importlib.import_module(f"{package}.{names[attr]}"), attr)
        globals_ = importlib.import_module(package).__dict__
        globals_[attr] = value  # later look-ups skip __getattr__
        return value

    return __getattr__
