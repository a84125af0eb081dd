"""Policies by name, so that the CLI and the benchmark never list them by hand.

``make_policy("voronoi")``; later issues register more (``register_policy(name, factory)``).
A factory takes ``seed`` and returns a :class:`baselines.policies.Policy`.
"""

from __future__ import annotations

import inspect

from voroflock_env.errors import ConfigError

from .learned import make_ppo_policy, make_rllib_policy
from .olfati_saber import OlfatiSaberPolicy
from .policies import GreedyPolicy, RandomPolicy, VoronoiPolicy

__all__ = ["register_policy", "make_policy", "policy_names", "takes_argument"]

_FACTORIES: dict = {}


def register_policy(name: str, factory) -> None:
    """Make ``factory(seed=...)`` available as ``name``."""
    _FACTORIES[name] = factory


def takes_argument(name: str) -> bool:
    """Whether the factory of ``name`` accepts ``NAME:ARG`` (an ``arg`` keyword)."""
    params = inspect.signature(_FACTORIES[name]).parameters
    return "arg" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def policy_names() -> list[str]:
    return sorted(_FACTORIES)


def make_policy(name: str, seed: int | None = None, arg: str | None = None):
    """The policy called ``name`` (see :func:`policy_names`); ``arg`` is the part after a colon
    in ``NAME:ARG`` (e.g. a model path), for factories that take one."""
    if name not in _FACTORIES:
        raise ConfigError(f"policy: expected one of {', '.join(policy_names())}, got {name!r}")
    if arg is None:
        return _FACTORIES[name](seed=seed)
    try:
        return _FACTORIES[name](seed=seed, arg=arg)
    except TypeError as exc:
        if "arg" in str(exc):
            raise ConfigError(f"policy {name!r} takes no argument (got {name}:{arg})") from None
        raise


register_policy("voronoi", lambda seed=None: VoronoiPolicy())
register_policy("greedy", lambda seed=None: GreedyPolicy())
register_policy("random", lambda seed=None: RandomPolicy(seed))
register_policy("olfati-saber", lambda seed=None: OlfatiSaberPolicy())
# learned: the shipped model, or ppo:PATH (stable-baselines3 is imported only when one is made)
register_policy("ppo", make_ppo_policy)
# an RLlib checkpoint, rllib:PATH (ray[rllib] is imported only when one is made)
register_policy("rllib", make_rllib_policy)
