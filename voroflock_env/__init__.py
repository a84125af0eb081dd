"""voroflock_env: safe multi-vehicle flocking by Voronoi partitions and a navigation function.

The reference implementation of Lindhé, Ögren and Johansson, "Flocking with obstacle avoidance:
a new distributed coordination algorithm based on Voronoi partitions" (ICRA 2005).

The algorithm is a library of pure functions on arrays:

* :class:`NavigationFunction` — the grid navigation function f (Section II.A);
* :func:`flock_step` / :class:`VoronoiController` — one synchronous update of the whole flock
  (Section III), with :class:`ControllerParams`;
* :func:`simulate` — the paper's integrator loop p(k+1) = p(k) + u(k).

The environment: :func:`parallel_env` (PettingZoo ParallelEnv, registered as
``voroflock/VoronoiFlock-v1``; the old ``voroflock_v0`` still works, with a DeprecationWarning)
and :func:`env` (its AEC form), over scenario files (:mod:`voroflock_env.scenario`);
:func:`vector_env` steps E copies as one array program (:mod:`voroflock_env.vector`).

The names below are imported on first use, so ``import voroflock_env.geometry`` (or
navigation, controller) loads numpy, scipy and shapely only: no PettingZoo, pymunk, YAML or
matplotlib.
"""

from __future__ import annotations

import functools
import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.2.0"

# public name -> the submodule that defines it
_EXPORTS = {
    "VoroflockEnv": "environment",
    "env": "environment",
    "parallel_env": "environment",
    "raw_env": "environment",
    "ControllerParams": "controller",
    "FlockStep": "controller",
    "SafeSets": "controller",
    "VoronoiController": "controller",
    "compute_safe_sets": "controller",
    "flock_step": "controller",
    "ConfigError": "errors",
    "ConfigurationError": "errors",
    "GoalError": "errors",
    "VoroflockError": "errors",
    "NavigationFunction": "navigation",
    "SafetyFilter": "safety",
    "Rollout": "simulate",
    "simulate": "simulate",
    "NavigationStack": "navigation",
    "VectorEnv": "vector",
    "LoopVectorEnv": "vector",
    "vector_env": "vector",
    "VoronoiOptions": "voronoi",
    "PRESETS": "voronoi",
    "voronoi_step": "voronoi",
}

__all__ = sorted(_EXPORTS) + ["register_with_pettingzoo", "ENV_ID", "LEGACY_ENV_ID"]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'voroflock_env' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


#: The env's id in PettingZoo's registry (``namespace/Name-vN``), and the id of earlier releases
#: (the same env, with a DeprecationWarning).  Here, so that registering does not import the env.
ENV_ID = "voroflock/VoronoiFlock-v1"
LEGACY_ENV_ID = "voroflock_v0"


@functools.lru_cache(maxsize=None)
def register_with_pettingzoo() -> bool:
    """Register ``voroflock/VoronoiFlock-v1`` (parallel and AEC) in PettingZoo's registry
    (PettingZoo >= 1.26), and the deprecated ``voroflock_v0``.

    Done for you when PettingZoo is imported; the entry points are strings, so this does not
    import the env.
    """
    try:
        from pettingzoo import register
    except ImportError:  # older PettingZoo without a registry
        return False
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        register("parallel", ENV_ID, entry_point="voroflock_env.environment:parallel_env")
        register("aec", ENV_ID, entry_point="voroflock_env.environment:env")
        register("parallel", LEGACY_ENV_ID, entry_point="voroflock_env.environment:legacy_parallel_env")
        register("aec", LEGACY_ENV_ID, entry_point="voroflock_env.environment:legacy_env")
    return True


class _RegisterWhenPettingZooLoads(importlib.abc.MetaPathFinder):
    """Registers the env's ids with PettingZoo as soon as PettingZoo itself is imported.

    Why a hook: ``pettingzoo.make("parallel", "voroflock/VoronoiFlock-v1")`` after a plain
    ``import voroflock_env`` must work, yet importing PettingZoo here would load it for users of
    the pure core too.  The hook only wraps the loading of the top-level ``pettingzoo`` module
    and removes itself after.
    """

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "pettingzoo":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            register_with_pettingzoo()

        spec.loader.exec_module = exec_then_register
        return spec


if "pettingzoo" in sys.modules:
    register_with_pettingzoo()
elif not any(isinstance(f, _RegisterWhenPettingZooLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenPettingZooLoads())
