"""The scripted policies: the paper's Voronoi controller, a greedy descent and random actions."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from voroflock_env.controller import ControllerParams, flock_step

from .base import Policy

__all__ = ["VoronoiPolicy", "GreedyPolicy", "RandomPolicy"]


class VoronoiPolicy(Policy):
    """The paper's coordination algorithm as a scripted baseline.

    Reads the positions, the navigation function and the controller parameters through the
    env's read-only accessors; the controller is decentralized (each vehicle's target depends
    only on its neighbours within R, the obstacles and f).  ``progress`` (``"descent"``: the
    ``voronoi-progress`` policy) forces that
    :attr:`~voroflock_env.controller.ControllerParams.progress` rule on whatever scenario; None
    keeps the scenario's (``"paper"`` unless it sets ``controller.progress``).  The action is
    the controller's step in units of u_max (its norm is <= 1 by construction).  ``last_step``
    keeps the last :class:`~voroflock_env.controller.FlockStep` (its ``stall_cause`` is what the
    evaluation loop records for the ``stalls_by_cause`` metric).
    """

    name = "voronoi"

    def __init__(self, params=None, progress: str | None = None) -> None:
        self.params = params
        self.progress = progress
        self.last_step = None
        self.compute_seconds = 0.0
        if progress is not None:
            ControllerParams(progress=progress)  # an unknown rule fails here, not at the first step
            self.name = "voronoi-progress" if progress == "descent" else "voronoi"

    def predict(self, observations: dict) -> dict:
        env = self.env
        params = self.params or env.controller_params
        if self.progress is not None and params.progress != self.progress:
            # ``progress`` overrides the scenario's controller.progress (the voronoi-progress policy)
            params = dataclasses.replace(params, progress=self.progress)
        t0 = time.perf_counter()
        # no validation: with car dynamics two touching cars can be closer than 2r, or a car's
        # centre can stray out of the admissible region; such a car gets an empty safe set and
        # stands still (compute_safe_sets), instead of the whole run stopping with an error
        out = flock_step(env.positions, env.navigation_function, params, validate=False)
        self.compute_seconds += time.perf_counter() - t0
        self.last_step = out
        # float64 on purpose: the env executes u_max * a, and a float32 action would round the
        # step by ~1e-8 m, more than epsilon, so f could rise by a hair (breaking Prop. 4.2)
        actions = out.steps / params.u_max
        index = {a: i for i, a in enumerate(env.possible_agents)}
        return {a: actions[index[a]] for a in observations}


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
