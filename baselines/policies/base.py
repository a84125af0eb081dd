"""Policies with one interface: ``predict(observations) -> actions``.

In the manner of stable-baselines3's ``predict``, every policy maps the dict of per-agent
observations that the ParallelEnv returns to a dict of per-agent actions in the env's action
space, so one evaluation loop over one list of seeds compares them all::

    obs, _ = env.reset(seed=s)
    policy.reset(env, seed=s)
    while env.agents:
        obs, rew, term, trunc, info = env.step(policy.predict(obs))

``reset(env, seed)`` is called at the start of every episode; scripted policies that read the
world bind to the env there, through its documented read-only accessors only.
"""

from __future__ import annotations

__all__ = ["Policy"]


class Policy:
    """Base class: a policy for every vehicle of a voroflock env."""

    name = "policy"

    def reset(self, env, seed: int | None = None) -> None:
        """Start of an episode (bind to ``env``; reseed internal randomness)."""
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env

    def predict(self, observations: dict) -> dict:
        raise NotImplementedError

    def __call__(self, observations: dict) -> dict:
        return self.predict(observations)
