"""One lazy handle per module of compiled kernels (numba), imported on first attribute access:

=====================  ==================================================  =========================
handle                 module                                              its users
=====================  ==================================================  =========================
geometry_kernels       :mod:`voroflock_env._geometry_kernels`              geometry.py
navigation_kernels     :mod:`voroflock_env.navigation._kernels`            navigation/
controller_kernels     :mod:`voroflock_env.controller._kernels`            controller/
cell_kernels           :mod:`voroflock_env.controller._cell_kernels`       controller/
car_kernels            :mod:`voroflock_env.dynamics._car_kernels`          dynamics/car.py
car_tracker_kernels    :mod:`voroflock_env.dynamics._car_tracker_kernels`  dynamics/car_tracker.py
car_planner_kernels    :mod:`voroflock_env.dynamics._car_planner_kernels`  dynamics/car_planner.py
=====================  ==================================================  =========================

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


geometry_kernels = _Kernels("voroflock_env._geometry_kernels")
navigation_kernels = _Kernels("voroflock_env.navigation._kernels")
controller_kernels = _Kernels("voroflock_env.controller._kernels")
cell_kernels = _Kernels("voroflock_env.controller._cell_kernels")
car_kernels = _Kernels("voroflock_env.dynamics._car_kernels")
car_tracker_kernels = _Kernels("voroflock_env.dynamics._car_tracker_kernels")
car_planner_kernels = _Kernels("voroflock_env.dynamics._car_planner_kernels")
