"""Policies by name, so that the CLI and the benchmark never list them by hand.

``make_policy("voronoi")``; ``register_policy(name, factory)`` adds one.  A factory takes
``seed`` (and ``arg`` if it accepts ``NAME:ARG``) and returns a :class:`baselines.policies.Policy`.

A policy spec is ``NAME[:ARG][+filter|+reach]`` (:func:`parse_policy`): ``NAME`` is looked up
here, ``:ARG`` is handed to the factory (e.g. a model path, ``ppo:runs/ppo/model.zip``),
``+filter`` asks for the env to be wrapped in ``voroflock_env.SafetyFilter(env, mode="safe")``
and ``+reach`` in ``SafetyFilter(env, mode="safe+reachable")`` (cars: the nearest point of W_i
the car can drive to this period; on integrators the same as ``+filter``)
(:meth:`PolicySpec.wrap_env`).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

from voroflock_env.errors import ConfigError

from .learned import make_ppo_car_policy, make_ppo_policy, make_rllib_policy
from .olfati_saber import OlfatiSaberPolicy
from .scripted import PROGRESS_STEP_GAIN, YIELD_GAP, GreedyPolicy, RandomPolicy, VoronoiCarPolicy, VoronoiPolicy

__all__ = ["register_policy", "make_policy", "policy_names", "takes_argument", "FILTER_SUFFIX", "FILTER_SUFFIXES",
           "PolicySpec",
           "parse_policy", "FilterUnavailableError", "safety_filter"]

FILTER_SUFFIX = "+filter"
#: Policy suffixes and the SafetyFilter mode each asks for.
FILTER_SUFFIXES = {FILTER_SUFFIX: "safe", "+reach": "safe+reachable"}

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


class FilterUnavailableError(ConfigError):
    """A ``+filter`` policy was asked for but ``voroflock_env.safety`` is missing."""


def safety_filter():
    """The ``SafetyFilter`` class; FilterUnavailableError if ``voroflock_env.safety`` is missing."""
    try:
        from voroflock_env.safety import SafetyFilter
    except ModuleNotFoundError as exc:
        if exc.name in ("voroflock_env.safety",):
            raise FilterUnavailableError(
                "the safety filter is not available (voroflock_env.safety is missing): "
                "drop the +filter policies") from None
        raise
    return SafetyFilter


@dataclass(frozen=True)
class PolicySpec:
    """A parsed ``NAME[:ARG][+filter|+reach]``; ``filter_mode`` the SafetyFilter mode (None: none)."""

    label: str
    name: str
    arg: str | None = None
    filtered: bool = False
    filter_mode: str | None = None

    def __post_init__(self) -> None:
        if self.filtered and self.filter_mode is None:
            object.__setattr__(self, "filter_mode", "safe")

    def make(self, seed: int | None = None):
        """A fresh policy from the registry."""
        return make_policy(self.name, seed=seed, arg=self.arg)

    def wrap_env(self, env):
        """``env`` in the safety filter (``filter_mode``) for a filtered spec, else ``env``."""
        return safety_filter()(env, mode=self.filter_mode) if self.filtered else env


def parse_policy(spec: str) -> PolicySpec:
    """``"voronoi+filter"`` -> PolicySpec("voronoi+filter", "voronoi", None, True).

    Raises ConfigError for an unknown name, or an argument given to a factory without ``arg``.
    """
    label = str(spec).strip()
    body = label
    mode = None
    for suffix, filter_mode in FILTER_SUFFIXES.items():
        if body.endswith(suffix):
            body, mode = body[: -len(suffix)], filter_mode
            break
    name, sep, arg = body.partition(":")
    name = name.strip()
    if not name:
        raise ConfigError(f"policy {label!r}: empty name; expected NAME[:ARG][+filter|+reach]")
    if name not in _FACTORIES:
        raise ConfigError(f"policy: expected one of {', '.join(policy_names())} "
                          f"(optionally NAME{FILTER_SUFFIX} or NAME+reach), got {label!r}")
    if sep:
        if not arg:
            raise ConfigError(f"policy {label!r}: empty argument after ':'")
        if not takes_argument(name):
            raise ConfigError(f"policy {label!r}: {name!r} takes no argument (NAME:ARG)")
    return PolicySpec(label=label, name=name, arg=arg if sep else None, filtered=mode is not None, filter_mode=mode)


register_policy("voronoi", lambda seed=None: VoronoiPolicy())
# the paper's controller with the stall-free progress rule (ControllerParams.progress="descent")
# and over-relaxation (step_gain)
register_policy("voronoi-progress",
                lambda seed=None: VoronoiPolicy(progress="descent", step_gain=PROGRESS_STEP_GAIN))
register_policy("voronoi-car", lambda seed=None: VoronoiCarPolicy())
# the car-aware step with yielding (car_step's step 5): stuck cars make room for downhill ones
register_policy("voronoi-car-yield", lambda seed=None: VoronoiCarPolicy(yield_gap=YIELD_GAP))
# ... and holding (step 4b: no car closes in on a stuck downhill neighbour, so the room made stays)
# and turning (step 6: a car that reaches no descent turns towards one): the car policy
register_policy("voronoi-car-queue", lambda seed=None: VoronoiCarPolicy(yield_gap=YIELD_GAP, hold=True, turn=True))
register_policy("greedy", lambda seed=None: GreedyPolicy())
register_policy("random", lambda seed=None: RandomPolicy(seed))
register_policy("olfati-saber", lambda seed=None: OlfatiSaberPolicy())
# learned: the shipped model, or ppo:PATH (stable-baselines3 is imported only when one is made)
register_policy("ppo", make_ppo_policy)
# the shipped car policy (waypoint mode, a guarded residual on voronoi-car-queue), or ppo-car:PATH
register_policy("ppo-car", make_ppo_car_policy)
# an RLlib checkpoint, rllib:PATH (ray[rllib] is imported only when one is made)
register_policy("rllib", make_rllib_policy)
