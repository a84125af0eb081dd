"""The scripted policies: the paper's Voronoi controller, a greedy descent and random actions."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from voroflock_env.actions import clip_to_unit_disc
from voroflock_env.controller import ControllerParams, flock_step
from voroflock_env.errors import ConfigError

from .base import Policy

__all__ = ["VoronoiPolicy", "VoronoiCarPolicy", "GreedyPolicy", "RandomPolicy", "PROGRESS_STEP_GAIN", "YIELD_GAP",
           "RESIDUAL_BASES", "residual_base_policy", "residual_actions"]

#: The ``voronoi-progress`` policy's over-relaxation (``ControllerParams.step_gain``): measured
#: on forest, random and the stars maps (benchmarks/progress_rule.py), 1.5 takes 0.65-0.7x the
#: paper's steps with no loss of success; 2 is faster still but at the edge of the coverage
#: iteration's convergence (Lloyd over-relaxed by g converges for g < 2).
PROGRESS_STEP_GAIN = 1.5


class VoronoiPolicy(Policy):
    """The paper's coordination algorithm as a scripted baseline.

    Reads the positions, the navigation function and the controller parameters through the
    env's read-only accessors; the controller is decentralized (each vehicle's target depends
    only on its neighbours within R, the obstacles and f).  ``progress`` and ``step_gain`` (the
    ``voronoi-progress`` policy: ``"descent"`` and :data:`PROGRESS_STEP_GAIN`) force that
    :attr:`~voroflock_env.controller.ControllerParams.progress` rule and
    :attr:`~voroflock_env.controller.ControllerParams.step_gain` on whatever scenario; None
    keeps the scenario's (the paper's unless it sets them).  The action is
    the controller's step in units of u_max (its norm is <= 1 by construction).  ``last_step``
    keeps the last :class:`~voroflock_env.controller.FlockStep` (its ``stall_cause`` is what the
    evaluation loop records for the ``stalls_by_cause`` metric).
    """

    name = "voronoi"

    def __init__(self, params=None, progress: str | None = None, step_gain: float | None = None) -> None:
        self.params = params
        self.overrides = {k: v for k, v in (("progress", progress), ("step_gain", step_gain)) if v is not None}
        self.last_step = None
        self.compute_seconds = 0.0
        ControllerParams(**self.overrides)  # a bad override fails here, not at the first step
        if progress == "descent":
            self.name = "voronoi-progress"

    def _controller_params(self) -> ControllerParams:
        params = self.params or self.env.controller_params
        if any(getattr(params, k) != v for k, v in self.overrides.items()):
            # the overrides win over the scenario's controller section (the voronoi-progress policy)
            params = dataclasses.replace(params, **self.overrides)
        return params

    def _per_agent(self, actions: np.ndarray, observations: dict) -> dict:
        index = {a: i for i, a in enumerate(self.env.possible_agents)}
        return {a: actions[index[a]] for a in observations}

    def predict(self, observations: dict) -> dict:
        env = self.env
        params = self._controller_params()
        t0 = time.perf_counter()
        # no validation: with car dynamics two touching cars can be closer than 2r, or a car's
        # centre can stray out of the admissible region; such a car gets an empty safe set and
        # stands still (compute_safe_sets), instead of the whole run stopping with an error
        out = flock_step(env.positions, env.navigation_function, params, validate=False)
        self.compute_seconds += time.perf_counter() - t0
        self.last_step = out
        # float64 on purpose: the env executes u_max * a, and a float32 action would round the
        # step by ~1e-8 m, more than epsilon, so f could rise by a hair (breaking Prop. 4.2)
        return self._per_agent(out.steps / params.u_max, observations)


class VoronoiCarPolicy(VoronoiPolicy):
    """The car-aware Voronoi policy (``voronoi-car``): the paper's objective and constraints, with
    p_i(k+1) chosen among the points each car can reach inside W_i within one control period,
    and f's decrease required at the point the car will stop
    (:func:`voroflock_env.dynamics.car_step.car_aware_targets`); a car with no such point brakes
    inside W_i.  On integrator vehicles every point of W_i is reachable: it is the Voronoi policy.
    ``last_targets`` keeps the last :class:`~voroflock_env.dynamics.car_step.CarTargets`.
    ``yield_gap`` > 0 (the ``voronoi-car-yield`` policy, :data:`YIELD_GAP`): a car with no such
    point makes room for its downhill neighbours instead (step 5 of the car-aware step);
    with ``hold`` as well no car closes in on a stuck downhill neighbour in that range (step 4b),
    so the room made stays made; with ``turn`` a car that reaches no descent turns towards one
    (step 6).  The ``voronoi-car-queue`` policy is all three.
    """

    name = "voronoi-car"

    def __init__(self, params=None, progress: str | None = None, step_gain: float | None = None,
                 yield_gap: float = 0.0, hold: bool = False, turn: bool = False) -> None:
        super().__init__(params, progress, step_gain)
        self.name = ("voronoi-car-queue" if hold or turn else "voronoi-car-yield") if yield_gap > 0 else "voronoi-car"
        self.yield_gap = float(yield_gap)
        self.hold = bool(hold)
        self.turn = bool(turn)
        self.last_targets = None

    def predict(self, observations: dict) -> dict:
        env = self.env
        car = env.scenario.dynamics.car
        if car is None or env.scenario.dynamics.action != "waypoint":
            return super().predict(observations)
        from voroflock_env.dynamics.car_step import car_aware_targets
        from voroflock_env.dynamics.fleet import braking_room_oracle, safe_set_oracle

        params = self._controller_params()
        t0 = time.perf_counter()
        nav = env.navigation_function
        out = flock_step(env.positions, nav, params, validate=False)
        poses = np.concatenate([env.positions, env.headings[:, None]], axis=1)
        flowing = env.scenario.dynamics.motion == "flow"
        self.last_targets = car_aware_targets(out, poses, env.speeds, env.steering,
                                              safe_set_oracle(out.safe_sets, nav, params), nav, params, car,
                                              braking_room=braking_room_oracle(out.safe_sets, params) if flowing
                                              else None, yield_gap=self.yield_gap, hold=self.hold,
                                              turn=self.turn)
        self.compute_seconds += time.perf_counter() - t0
        self.last_step = out
        return self._per_agent((self.last_targets.targets - out.safe_sets.positions) / params.u_max, observations)


#: Step 5's gap (m) of the ``voronoi-car-yield`` policy: a car with no reachable descent yields
#: to downhill neighbours closer than 2r + 2·YIELD_GAP (a tenth of a metre: about the room a car
#: needs to move at all, its 3 cm tracking margin on both sides of a few centimetres of path).
YIELD_GAP = 0.1

#: The scripted policies a learned residual can be added to (training key ``residual_base``):
#: the paper's step, or the car-aware step, with or without yielding, holding and turning (the
#: same action on integrator vehicles).
RESIDUAL_BASES = {"voronoi": VoronoiPolicy, "voronoi-car": VoronoiCarPolicy,
                  "voronoi-car-yield": lambda: VoronoiCarPolicy(yield_gap=YIELD_GAP),
                  "voronoi-car-queue": lambda: VoronoiCarPolicy(yield_gap=YIELD_GAP, hold=True, turn=True)}


def residual_base_policy(base: str = "voronoi", label: str = "residual_base"):
    """A fresh scripted policy of :data:`RESIDUAL_BASES`; ConfigError naming ``label`` otherwise."""
    if base not in RESIDUAL_BASES:
        raise ConfigError(f"{label}: expected one of {', '.join(RESIDUAL_BASES)}, got {base!r}")
    return RESIDUAL_BASES[base]()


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
