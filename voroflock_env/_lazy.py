"""``kernels``: the compiled kernels of :mod:`voroflock_env._kernels`, imported on first use.

Importing numba costs ~0.4 s (and pulls in YAML, LLVM); the pure core (geometry, navigation,
controller) stays light to import, and a kernel is compiled (or loaded from numba's cache) the
first time it runs.
"""

from __future__ import annotations


class _Kernels:
    def __getattr__(self, name: str):
        from . import _kernels

        value = getattr(_kernels, name)
        setattr(self, name, value)  # later lookups are plain attribute reads
        return value


kernels = _Kernels()
