"""The training modes shared by both training backends (stable-baselines3 and RLlib).

A mode is a ParallelEnv wrapper around a voroflock env, so the SB3 ``VecEnv``
(:mod:`baselines.training.sb3_vec_env`) and RLlib's PettingZoo wrapper (:mod:`baselines.training.rllib`)
see exactly the same environment for the same mode:

* ``"none"``: the env as it is.
* ``"filter"``: :class:`voroflock_env.SafetyFilter` (``filter_mode``) in the loop, and
  ``-filter_penalty · info["filter_correction"] / u_max`` added to each vehicle's reward
  (:class:`FilterPenalty`); ``info`` keeps ``filter_changed`` / ``filter_correction``.
* ``"residual"``: the executed action is the policy's plus the action of
  :class:`baselines.policies.VoronoiPolicy` with the preset ``residual_base`` (default
  ``"voronoi:paper"``; ``"voronoi:car"`` etc.: the car-aware step, the same action on
  integrators), its norm clipped to 1 (:class:`ResidualOnVoronoi`, with the env's own
  clipping, :func:`voroflock_env.actions.clip_to_unit_disc`); observations and rewards are the
  env's.
* ``"residual+filter"``: ``"residual"`` whose combined action then goes through the filter of
  ``"filter"`` (``filter_mode``, the same reward penalty on its correction): the policy learns
  what the filter makes of its residual (e.g. ``safe+reachable`` on cars: only waypoints a car
  reaches inside W_i).

``residual_guard``: the sum is kept only where it descends and the car reaches it
(:func:`voroflock_env.safety.descent_guard`), else the base's action is executed.
"""

from __future__ import annotations

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from voroflock_env.errors import ConfigError
from voroflock_env.safety import SafetyFilter

from ..policies.scripted import residual_actions, residual_base_policy

__all__ = ["ENV_MODES", "FilterPenalty", "ResidualOnVoronoi", "wrap_for_training"]

ENV_MODES = ("none", "filter", "residual", "residual+filter")


class FilterPenalty(BaseParallelWrapper):
    """Reward ``r - penalty · filter_correction / u_max`` per vehicle; ``env`` must be (or wrap)
    a :class:`voroflock_env.SafetyFilter`, which puts ``filter_correction`` (m) in the infos."""

    def __init__(self, env, penalty: float) -> None:
        super().__init__(env)
        self.penalty = float(penalty)

    def step(self, actions: dict):
        obs, rew, term, trunc, infos = self.env.step(actions)
        u_max = self.env.unwrapped.controller_params.u_max
        rew = {a: float(r) - self.penalty * float(infos.get(a, {}).get("filter_correction", 0.0)) / u_max
               for a, r in rew.items()}
        return obs, rew, term, trunc, infos


class ResidualOnVoronoi(BaseParallelWrapper):
    """Actions are residuals on the Voronoi policy: ``clip_to_unit_disc(a + a_voronoi)``.

    The Voronoi action of each live vehicle is computed from the observations of the previous
    reset/step (the policy reads the world through the env's accessors; the observations only
    say which agents act).  ``guard``: the sum only where it descends and the car reaches it,
    else the Voronoi action
    (:func:`baselines.policies.scripted.residual_actions`).
    """

    def __init__(self, env, base: str = "voronoi:paper", guard: bool = False) -> None:
        super().__init__(env)
        self.voronoi = residual_base_policy(base)
        self.guard = bool(guard)
        self._last_obs: dict = {}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.voronoi.reset(self.env, seed=seed)
        self._last_obs = obs
        return obs, infos

    def step(self, actions: dict):
        live = [a for a in self.env.agents if a in actions]
        base = self.voronoi.predict({a: self._last_obs[a] for a in self.env.agents})
        combined = {}
        if live:
            act = residual_actions(self.env, np.stack([np.asarray(actions[a], dtype=np.float64) for a in live]),
                                   np.stack([np.asarray(base[a], dtype=np.float64) for a in live]), live, self.guard,
                                   base_policy=self.voronoi)
            combined = {a: act[k] for k, a in enumerate(live)}
        obs, rew, term, trunc, infos = self.env.step(combined)
        self._last_obs = obs
        return obs, rew, term, trunc, infos


def wrap_for_training(env, mode: str, filter_penalty: float = 1.0, filter_mode: str = "safe",
                      residual_base: str = "voronoi:paper", residual_guard: bool = False):
    """``env`` wrapped for training ``mode`` (one of :data:`ENV_MODES`)."""
    if mode not in ENV_MODES:
        raise ConfigError(f"training env mode: expected one of {', '.join(ENV_MODES)}, got {mode!r}")
    if mode == "filter":
        return FilterPenalty(SafetyFilter(env, mode=filter_mode), filter_penalty)
    if mode == "residual":
        return ResidualOnVoronoi(env, residual_base, residual_guard)
    if mode == "residual+filter":
        return ResidualOnVoronoi(FilterPenalty(SafetyFilter(env, mode=filter_mode), filter_penalty), residual_base,
                                 residual_guard)
    return env
