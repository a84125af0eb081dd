"""voroflock_env: safe multi-vehicle flocking by Voronoi partitions and a navigation function.

The reference implementation of Lindhé, Ögren and Johansson, "Flocking with obstacle avoidance:
a new distributed coordination algorithm based on Voronoi partitions" (ICRA 2005).

The algorithm is a library of pure functions on arrays:

* :class:`NavigationFunction` — the grid navigation function f (Section II.A);
* :func:`flock_step` / :class:`VoronoiController` — one synchronous update of the whole flock
  (Section III), with :class:`ControllerParams`;
* :func:`simulate` — the paper's integrator loop p(k+1) = p(k) + u(k).

The environment: :func:`parallel_env` (PettingZoo ParallelEnv, registered as ``voroflock_v0``)
and :func:`env` (its AEC form), over scenario files (:mod:`voroflock_env.scenario`).
"""

from .environment import VoroflockEnv, env, parallel_env, raw_env, register_with_pettingzoo
from .controller import ControllerParams, FlockStep, SafeSets, VoronoiController, compute_safe_sets, flock_step
from .errors import ConfigError, ConfigurationError, GoalError, VoroflockError
from .navigation import NavigationFunction
from .safety import SafetyFilter
from .simulate import Rollout, simulate

__version__ = "0.1.0"

register_with_pettingzoo()

__all__ = [
    "ConfigError",
    "ConfigurationError",
    "ControllerParams",
    "FlockStep",
    "GoalError",
    "NavigationFunction",
    "Rollout",
    "SafeSets",
    "VoronoiController",
    "VoroflockError",
    "compute_safe_sets",
    "flock_step",
    "simulate",
    "SafetyFilter",
    "VoroflockEnv",
    "env",
    "parallel_env",
    "raw_env",
]
