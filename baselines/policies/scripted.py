"""The scripted policies: the paper's Voronoi controller, a greedy descent and random actions."""

from __future__ import annotations

import time
import warnings

import numpy as np

from voroflock_env.actions import clip_to_unit_disc
from voroflock_env.errors import ConfigError
from voroflock_env.voronoi import PRESETS, VoronoiOptions, env_step, get_preset, resolve_options

from .base import Policy

__all__ = ["VoronoiPolicy", "VoronoiCarPolicy", "GreedyPolicy", "RandomPolicy", "RESIDUAL_BASES",
           "LEGACY_BASES", "residual_base_name", "residual_base_policy", "residual_actions"]


class VoronoiPolicy(Policy):
    """The paper's coordination algorithm as a scripted baseline (the ``voronoi`` policy).

    ``preset``: a name of :data:`voroflock_env.voronoi.PRESETS` (``"paper"``, ``"progress"``,
    ``"car"``, ``"car-yield"``, ``"car-queue"``), or None to adapt to the env's vehicles at
    :meth:`reset` (:data:`voroflock_env.voronoi.ADAPTIVE`: integrators ``progress``, cars
    ``car-queue``); ``options``: a :class:`~voroflock_env.voronoi.VoronoiOptions` instead of a
    preset; ``params``: ControllerParams instead of the env's.

    Reads the positions, the navigation function and the controller parameters through the
    env's read-only accessors; the controller is decentralized (each vehicle's target depends
    only on its neighbours within R, the obstacles and f).  The action is the step in units of
    u_max (its norm is <= 1 by construction), float64 (see
    :attr:`voroflock_env.voronoi.VoronoiStep.actions`).  ``last_step`` keeps the last
    :class:`~voroflock_env.controller.FlockStep` (its ``stall_cause`` is what the evaluation loop
    records for the ``stalls_by_cause`` metric), ``last_targets`` the car-aware step's
    :class:`~voroflock_env.dynamics.car_step.CarTargets` (None elsewhere).
    """

    name = "voronoi"

    def __init__(self, preset: str | None = None, *, options: VoronoiOptions | None = None, params=None) -> None:
        if preset is not None and options is not None:
            raise ConfigError("VoronoiPolicy: give a preset or options, not both")
        if options is not None and not isinstance(options, VoronoiOptions):
            raise ConfigError(f"VoronoiPolicy: options: expected a VoronoiOptions, got {options!r}")
        if preset is not None:
            get_preset(preset)  # an unknown preset fails here, not at the first step
        self.preset = preset
        self._adaptive = preset is None and options is None
        self.params = params
        self.options = options
        self.name = "voronoi" if options is None and preset is None else (
            f"voronoi:{preset}" if preset is not None else "voronoi:custom")
        self.last_step = None
        self.last_targets = None
        self.compute_seconds = 0.0
        if options is None and preset is not None:
            self.options = PRESETS[preset].options

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        self._index = {a: i for i, a in enumerate(self.env.possible_agents)}
        if self._adaptive:  # the bare name: the preset of this env's vehicles (reset by reset)
            name, self.options = resolve_options(None, self.env.scenario.dynamics.model)
            self.name = f"voronoi:{name}"

    def _controller_params(self):
        """The ControllerParams the step runs with: the env's (or ``params``) with the options'."""
        if self.options is None:
            raise ConfigError("VoronoiPolicy: call reset(env) first (the bare preset adapts to the env)")
        return self.options.controller_params(self.params or self.env.controller_params)

    def predict(self, observations: dict) -> dict:
        if self.options is None:
            raise ConfigError("VoronoiPolicy: call reset(env) first (the bare preset adapts to the env)")
        t0 = time.perf_counter()
        step = env_step(self.env, self.options, self.params)
        self.compute_seconds += time.perf_counter() - t0
        self.last_step, self.last_targets = step.flock, step.car
        actions = step.actions
        return {a: actions[self._index[a]] for a in observations}


def VoronoiCarPolicy(yield_gap: float = 0.0, hold: bool = False, turn: bool = False, params=None):
    """Deprecated: ``VoronoiPolicy("car")`` (``"car-yield"``, ``"car-queue"``) or
    ``VoronoiPolicy(options=VoronoiOptions(car_aware=True, ...))``."""
    warnings.warn("VoronoiCarPolicy is deprecated: use VoronoiPolicy('car'), VoronoiPolicy('car-yield'), "
                  "VoronoiPolicy('car-queue') or VoronoiPolicy(options=VoronoiOptions(car_aware=True, ...))",
                  DeprecationWarning, stacklevel=2)
    return VoronoiPolicy(options=VoronoiOptions(car_aware=True, yield_gap=yield_gap, hold=hold, turn=turn),
                         params=params)


#: The scripted bases a learned residual can be added to (training key ``residual_base``): the
#: Voronoi presets, written ``voronoi:PRESET`` (the same action on integrator vehicles for the
#: car presets).
RESIDUAL_BASES = tuple(f"voronoi:{name}" for name in PRESETS)
#: ``residual_base`` values of configs saved before the presets, and the preset each meant.
LEGACY_BASES = {"voronoi": "voronoi:paper", "voronoi-progress": "voronoi:progress", "voronoi-car": "voronoi:car",
                "voronoi-car-yield": "voronoi:car-yield", "voronoi-car-queue": "voronoi:car-queue"}


def residual_base_name(base: str = "voronoi:paper", label: str = "residual_base") -> str:
    """``base`` as a :data:`RESIDUAL_BASES` name (``voronoi:PRESET``); the values of configs saved
    before the presets (:data:`LEGACY_BASES`: ``voronoi`` meant the paper's step there) give a
    DeprecationWarning; ConfigError naming ``label`` otherwise."""
    if base in LEGACY_BASES:
        new = LEGACY_BASES[base]
        warnings.warn(f"{label} {base!r} is deprecated: write {new!r}", DeprecationWarning, stacklevel=3)
        return new
    if base not in RESIDUAL_BASES:
        raise ConfigError(f"{label}: expected one of {', '.join(RESIDUAL_BASES)}, got {base!r}")
    return base


def residual_base_policy(base: str = "voronoi:paper", label: str = "residual_base") -> VoronoiPolicy:
    """A fresh Voronoi policy of the residual base ``base`` (:func:`residual_base_name`)."""
    return VoronoiPolicy(residual_base_name(base, label).partition(":")[2])


class GreedyPolicy(Policy):
    """Full speed along −∇f from the observation: no formation, no safe set.

    Shows what the safe set buys: the env stops the resulting collisions, and counts them.
    """

    name = "greedy"

    def predict(self, observations: dict) -> dict:
        layout = self.env.layout
        return {a: layout.get(o, "nav_descent").astype(np.float32) for a, o in observations.items()}


class RandomPolicy(Policy):
    """Uniform actions in the unit disc, from its own seeded Generator."""

    name = "random"

    def __init__(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        if seed is not None:
            self.rng = np.random.default_rng([seed, 7919])

    def predict(self, observations: dict) -> dict:
        out = {}
        for a in observations:
            r = np.sqrt(self.rng.uniform())
            t = self.rng.uniform(0, 2 * np.pi)
            out[a] = np.array([r * np.cos(t), r * np.sin(t)], dtype=np.float32)
        return out


def residual_actions(env, residual, base, agents, guard: bool = False, base_policy=None) -> np.ndarray:
    """(K, 2) executed actions of ``agents`` (live agents of ``env``, in that order) for their
    (K, 2) ``residual`` and ``base`` actions: ``clip_to_unit_disc(residual + base)``; with
    ``guard`` that sum only where its target descends and the car reaches it
    (:func:`voroflock_env.safety.descent_guard`), the base action elsewhere.  ``base_policy``:
    the Voronoi policy that gave ``base`` this step; the guard reuses its W_i where they are the
    env's (same positions and parameters) instead of computing them again."""
    act = clip_to_unit_disc(np.asarray(residual, dtype=np.float64) + np.asarray(base, dtype=np.float64))
    if not guard or not len(agents):
        return act
    from voroflock_env.safety import descent_guard

    unwrapped = env.unwrapped
    rows = np.array([unwrapped._index[a] for a in agents], dtype=np.intp)
    proposals = np.zeros_like(unwrapped.positions)  # agents not acting propose to stand: never kept
    fallback = np.zeros_like(proposals)
    proposals[rows] = act
    fallback[rows] = base
    guarded, _ = descent_guard(unwrapped, proposals, fallback, safe=_current_safe_sets(base_policy, unwrapped))
    return guarded[rows]


def _current_safe_sets(policy, env):
    """``policy``'s last W_i if they are ``env``'s now (same positions, same parameters), else None."""
    step = getattr(policy, "last_step", None)
    if step is None or not isinstance(policy, VoronoiPolicy) or policy._controller_params() != env.controller_params:
        return None
    safe = step.safe_sets
    return safe if np.array_equal(safe.positions, env.positions) else None
