"""``kernels`` and ``car_kernels``: the compiled kernels of :mod:`voroflock_env._kernels` and
:mod:`voroflock_env.dynamics._car_kernels`, imported on first use.

Importing numba costs ~0.4 s (and pulls in YAML, LLVM); the pure core (geometry, navigation,
controller) stays light to import, and a kernel is compiled (or loaded from numba's cache) the
first time it runs.
"""

from __future__ import annotations

import importlib


class _Kernels:
    def __init__(self, module: str) -> None:
        self._module = module

    def __getattr__(self, name: str):
        value = getattr(importlib.import_module(self._module), name)
        setattr(self, name, value)  # later lookups are plain attribute reads
        return value


kernels = _Kernels("voroflock_env._kernels")
car_kernels = _Kernels("voroflock_env.dynamics._car_kernels")
