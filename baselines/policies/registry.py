"""Policies by name, so that the CLI, its ``--help`` and the benchmark never list them by hand.

A policy spec is ``NAME[:ARG][+filter[:MODE]]`` (:func:`parse_policy`):

* ``NAME`` is one of :data:`POLICIES` (``voroflock policies`` prints the table);
* ``:ARG`` is handed to its factory: a preset of ``voronoi`` (``voronoi:paper``), a shipped model
  or a path for the learned ones (``ppo:car``, ``ppo:runs/ppo/model.zip``);
* ``+filter`` wraps the env in :class:`voroflock_env.SafetyFilter` with the mode that suits the
  vehicles (integrators ``safe``, waypoint cars ``safe+reachable``: the nearest point of W_i the
  car can drive to this period); ``+filter:safe``, ``+filter:reach``, ``+filter:progress``
  choose (:data:`FILTER_MODES`).

The names of earlier releases (:data:`DEPRECATED`: ``voronoi-progress``, ``voronoi-car*``,
``ppo-car``, the ``+reach`` suffix) still work for one release: each runs the same code as its
new form and warns once with a DeprecationWarning naming it.

``register_policy(name, factory, use_when=..., dynamics=...)`` adds a policy; a factory takes
``seed`` (and ``arg`` if it accepts ``NAME:ARG``) and returns a :class:`baselines.policies.Policy`.
"""

from __future__ import annotations

import inspect
import warnings
from dataclasses import dataclass

from voroflock_env.errors import ConfigError
from voroflock_env.voronoi import ADAPTIVE, PRESETS, get_preset

from .learned import SHIPPED_PPO, make_ppo_policy, make_rllib_policy
from .olfati_saber import OlfatiSaberPolicy
from .scripted import GreedyPolicy, RandomPolicy, VoronoiPolicy

__all__ = ["PolicyEntry", "POLICIES", "DEPRECATED", "FILTER_SUFFIX", "FILTER_MODES", "ADAPTIVE_FILTER",
           "register_policy", "make_policy", "policy_names", "takes_argument", "PolicySpec", "parse_policy",
           "FilterUnavailableError", "safety_filter", "policy_table", "spec_help"]

FILTER_SUFFIX = "+filter"
#: ``+filter:MODE`` and the SafetyFilter mode each asks for.
FILTER_MODES = {"safe": "safe", "reach": "safe+reachable", "progress": "safe+progress"}
#: What a bare ``+filter`` asks for, by the vehicles: the filter that suits them.
ADAPTIVE_FILTER = {"integrator": "safe", "car": "safe+reachable"}


@dataclass(frozen=True)
class PolicyEntry:
    """A registered policy: its factory, one line on when to use it, the dynamics it suits
    (``"integrator"``, ``"car"``), what its ``:ARG`` is (None: it takes none), and
    ``check_arg(arg)``, which raises ConfigError for a bad ``:ARG`` when the spec is parsed
    (before any run starts; None: the factory alone judges it)."""

    name: str
    factory: object
    use_when: str
    dynamics: tuple = ("integrator", "car")
    arg: str | None = None
    check_arg: object = None


#: The registered policies by name.
POLICIES: dict = {}

#: Deprecated names (kept one release) -> their new form; ``+reach`` is the old ``+filter:reach``.
DEPRECATED = {
    "voronoi-progress": "voronoi:progress",
    "voronoi-car": "voronoi:car",
    "voronoi-car-yield": "voronoi:car-yield",
    "voronoi-car-queue": "voronoi:car-queue",
    "ppo-car": "ppo:car",
}
_DEPRECATED_SUFFIX = ("+reach", "+filter:reach")


def register_policy(name: str, factory, use_when: str = "", dynamics=("integrator", "car"),
                    arg: str | None = None, check_arg=None) -> None:
    """Make ``factory(seed=...)`` (``factory(seed=..., arg=...)`` for ``NAME:ARG``) available as ``name``."""
    POLICIES[name] = PolicyEntry(name, factory, use_when, tuple(dynamics), arg, check_arg)


def takes_argument(name: str) -> bool:
    """Whether the factory of ``name`` accepts ``NAME:ARG`` (an ``arg`` keyword)."""
    params = inspect.signature(POLICIES[name].factory).parameters
    return "arg" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def policy_names() -> list[str]:
    """The registered base names, in registration order (deprecated names excluded)."""
    return list(POLICIES)


def _unknown(label: str) -> ConfigError:
    return ConfigError(f"policy: expected one of {', '.join(policy_names())} "
                       f"(NAME[:ARG][{FILTER_SUFFIX}[:MODE]]; `voroflock policies` lists them), got {label!r}")


def make_policy(name: str, seed: int | None = None, arg: str | None = None):
    """The policy ``name`` (a :func:`policy_names` entry, or a whole ``NAME:ARG`` spec such as
    ``voronoi:paper``); ``arg`` is the part after a colon in ``NAME:ARG`` (a preset, a model),
    for factories that take one."""
    if arg is None and (":" in str(name) or name in DEPRECATED or FILTER_SUFFIX in str(name)):
        spec = parse_policy(name)
        if spec.filtered:
            raise ConfigError(f"make_policy({name!r}): a filter wraps the env, not the policy: "
                              "parse_policy(spec).wrap_env(env) and .make()")
        name, arg = spec.name, spec.arg
    if name not in POLICIES:
        raise _unknown(name)
    if arg is None:
        return POLICIES[name].factory(seed=seed)
    if not takes_argument(name):
        raise ConfigError(f"policy {name!r} takes no argument (got {name}:{arg})")
    return POLICIES[name].factory(seed=seed, arg=arg)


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
    """A parsed ``NAME[:ARG][+filter[:MODE]]``.

    ``filter_mode`` is the SafetyFilter mode asked for; None with ``filtered``: the mode that
    suits the env's vehicles (:data:`ADAPTIVE_FILTER`, see :meth:`filter_mode_for`).
    """

    label: str
    name: str
    arg: str | None = None
    filtered: bool = False
    filter_mode: str | None = None

    def make(self, seed: int | None = None):
        """A fresh policy from the registry."""
        return make_policy(self.name, seed=seed, arg=self.arg)

    def filter_mode_for(self, scenario) -> str | None:
        """The SafetyFilter mode this spec runs on ``scenario`` (None: not filtered)."""
        if not self.filtered:
            return None
        return self.filter_mode or ADAPTIVE_FILTER.get(scenario.dynamics.model, "safe")

    def wrap_env(self, env):
        """``env`` in the safety filter (:meth:`filter_mode_for`) for a filtered spec, else ``env``."""
        if not self.filtered:
            return env
        return safety_filter()(env, mode=self.filter_mode_for(env.unwrapped.scenario))


def _split_filter(label: str, body: str):
    """``(body without the suffix, filtered, mode)``; the deprecated ``+reach`` warns."""
    old, new = _DEPRECATED_SUFFIX
    if body.endswith(old):
        _deprecated(f"the {old!r} suffix", new)
        return body[: -len(old)], True, FILTER_MODES["reach"]
    head, sep, tail = body.rpartition(FILTER_SUFFIX)
    if not sep or not (tail == "" or tail.startswith(":")):
        return body, False, None  # no suffix ("+filter" inside a model path, say)
    if tail == "":
        return head, True, None
    if tail[1:] not in FILTER_MODES:
        raise ConfigError(f"policy {label!r}: expected {FILTER_SUFFIX} or {FILTER_SUFFIX}:MODE with MODE one of "
                          f"{', '.join(FILTER_MODES)}, got {FILTER_SUFFIX}{tail}")
    return head, True, FILTER_MODES[tail[1:]]


def _deprecated(what: str, new: str) -> None:
    warnings.warn(f"{what} is deprecated: use {new!r}", DeprecationWarning, stacklevel=4)


def parse_policy(spec: str) -> PolicySpec:
    """``"voronoi:paper+filter"`` -> PolicySpec("voronoi:paper+filter", "voronoi", "paper", True).

    Raises ConfigError for an unknown name or filter mode, or an argument given to a factory
    without ``arg``; a deprecated name (:data:`DEPRECATED`) warns and parses as its new form.
    """
    label = str(spec).strip()
    body, filtered, mode = _split_filter(label, label)
    name, sep, arg = body.partition(":")
    name = name.strip()
    if not name:
        raise ConfigError(f"policy {label!r}: empty name; expected NAME[:ARG][{FILTER_SUFFIX}[:MODE]]")
    if name in DEPRECATED:
        if sep:
            raise ConfigError(f"policy {label!r}: {name!r} is deprecated and takes no argument; "
                              f"use {DEPRECATED[name]!r}")
        _deprecated(f"policy {name!r}", DEPRECATED[name])
        name, sep, arg = DEPRECATED[name].partition(":")
    if name not in POLICIES:
        raise _unknown(label)
    if sep:
        if not arg:
            raise ConfigError(f"policy {label!r}: empty argument after ':'")
        if not takes_argument(name):
            raise ConfigError(f"policy {label!r}: {name!r} takes no argument (NAME:ARG)")
        if POLICIES[name].check_arg is not None:
            try:
                POLICIES[name].check_arg(arg)
            except ConfigError as exc:
                raise ConfigError(f"policy {label!r}: {exc}") from None
    return PolicySpec(label=label, name=name, arg=arg if sep else None, filtered=filtered, filter_mode=mode)


# ---------------------------------------------------------------------------- the table


def policy_table() -> list[tuple[str, str, str]]:
    """``(spec, dynamics, use it when)`` rows: every policy and preset, then the deprecated names."""
    rows = []
    for entry in POLICIES.values():
        dyn = ", ".join("cars" if d == "car" else "integrators" for d in entry.dynamics)
        if entry.name == "voronoi":
            adapt = ", ".join(f"{'cars' if d == 'car' else 'integrators'}: {p}" for d, p in ADAPTIVE.items())
            rows.append(("voronoi", dyn, f"{entry.use_when} ({adapt})"))
            for p in PRESETS.values():
                rows.append((f"voronoi:{p.name}",
                             ", ".join("cars" if d == "car" else "integrators" for d in p.dynamics), p.use_when))
            continue
        rows.append((entry.name if entry.arg is None else f"{entry.name}[:{entry.arg}]", dyn, entry.use_when))
    rows.append((f"...{FILTER_SUFFIX}", "integrators, cars",
                 "any policy through the safety filter (integrators: safe, cars: reach); "
                 f"{FILTER_SUFFIX}:{'|'.join(FILTER_MODES)} to choose"))
    for old, new in DEPRECATED.items():
        rows.append((old, "deprecated", f"use {new}"))
    rows.append(("...+reach", "deprecated", "use ...+filter:reach"))
    return rows


def spec_help(default: str | None = None) -> str:
    """The ``--policy`` help of the CLI, from the registry (so the two never disagree)."""
    names = ", ".join(e.name if e.arg is None else f"{e.name}[:{e.arg}]" for e in POLICIES.values())
    text = (f"NAME[:ARG][{FILTER_SUFFIX}[:MODE]] with NAME one of {names}; voronoi presets: "
            f"{', '.join(PRESETS)}; filter modes: {', '.join(FILTER_MODES)} (`voroflock policies` explains each)")
    return text + (f" (default {default})" if default else "")


register_policy("voronoi", lambda seed=None, arg=None: VoronoiPolicy(arg),
                "the paper's algorithm; bare, it picks the preset for the vehicles", arg="PRESET",
                check_arg=get_preset)
register_policy("greedy", lambda seed=None: GreedyPolicy(),
                "a baseline: full speed down -grad f, no formation or safe set (try it +filter)")
register_policy("random", lambda seed=None: RandomPolicy(seed),
                "a baseline: uniform actions in the unit disc (try it +filter)")
register_policy("olfati-saber", lambda seed=None: OlfatiSaberPolicy(),
                "the classical flocking baseline (Olfati-Saber 2006), integrators", dynamics=("integrator",))
# learned: stable-baselines3 / ray are imported only when one is made
register_policy("ppo", make_ppo_policy,
                f"the shipped PPO model for the vehicles ({', '.join(SHIPPED_PPO)}), or ppo:PATH for yours",
                arg="MODEL|PATH")
register_policy("rllib", make_rllib_policy,
                "the shipped RLlib PPO module (integrators), or rllib:PATH for a checkpoint of yours",
                dynamics=("integrator",), arg="PATH")
