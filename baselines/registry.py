"""Policies by name, so that the CLI and the benchmark never list them by hand.

``make_policy("voronoi")``; later issues register more (``register_policy(name, factory)``).
A factory takes ``seed`` and returns a :class:`baselines.policies.Policy`.
"""

from __future__ import annotations

from voroflock_env.errors import ConfigError

from .policies import GreedyPolicy, RandomPolicy, VoronoiPolicy

__all__ = ["register_policy", "make_policy", "policy_names"]

_FACTORIES: dict = {}


def register_policy(name: str, factory) -> None:
    """Make ``factory(seed=...)`` available as ``name``."""
    _FACTORIES[name] = factory


def policy_names() -> list[str]:
    return sorted(_FACTORIES)


def make_policy(name: str, seed: int | None = None):
    """The policy called ``name`` (see :func:`policy_names`)."""
    if name not in _FACTORIES:
        raise ConfigError(f"policy: expected one of {', '.join(policy_names())}, got {name!r}")
    return _FACTORIES[name](seed=seed)


register_policy("voronoi", lambda seed=None: VoronoiPolicy())
register_policy("greedy", lambda seed=None: GreedyPolicy())
register_policy("random", lambda seed=None: RandomPolicy(seed))
