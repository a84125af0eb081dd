"""The vector env (:func:`voroflock_env.vector.vector_env`) as one stable-baselines3 ``VecEnv``.

:class:`VectorVecEnv` is :class:`~baselines.training.sb3_vec_env.VoroflockVecEnv`'s fast path
for integrator scenarios: the same sub-env layout (sub-env ``i`` is vehicle ``i % N`` of copy
``i // N``), the same seeding (``seed(s)``: copy ``c`` resets with ``s + c`` next, then continues
its own generator), the same modes and the same observations, rewards and dones, bit for bit
(``tests/test_vector_env.py`` trains both and compares the weights), but every copy steps in
one array program, with the Voronoi action (``residual``) and the safety filter (``filter``)
batched across copies.

Infos: SB3 reads only ``terminal_observation``, ``TimeLimit.truncated`` and ``episode``; the
per-sub-env info dicts carry just those, where a copy's episode ended (empty dicts elsewhere),
so the step does not build E·N dicts of per-vehicle numbers.  Those numbers are in
:attr:`VectorVecEnv.last_infos`, the vector env's (E, N) arrays.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from voroflock_env.actions import clip_to_unit_disc
from voroflock_env.errors import ConfigError
from voroflock_env.vector import VectorEnv, vector_env

from .modes import ENV_MODES

__all__ = ["VectorVecEnv", "make_vector_vec_env"]


class VectorVecEnv(VecEnv):
    """A :class:`~voroflock_env.vector.VectorEnv` as an SB3 ``VecEnv`` of E·N sub-envs.

    Parameters
    ----------
    venv : VectorEnv
        Integrator scenarios (built with the filter for ``mode="filter"``, see
        :func:`make_vector_vec_env`).
    mode : {"none", "filter", "residual"}
        As in :mod:`baselines.training.modes`.
    filter_penalty : float
        ``"filter"`` mode: reward penalty per unit of ``filter_correction / u_max``.
    """

    def __init__(self, venv: VectorEnv, mode: str = "none", filter_penalty: float = 1.0) -> None:
        if mode not in ENV_MODES:
            raise ConfigError(f"VectorVecEnv mode: expected one of {', '.join(ENV_MODES)}, got {mode!r}")
        if not isinstance(venv, VectorEnv):
            raise ConfigError("VectorVecEnv: expected an integrator VectorEnv (cars: VoroflockVecEnv)")
        if mode == "filter" and venv.filter is None:
            raise ConfigError("VectorVecEnv: mode 'filter' needs a vector env built with filter=")
        self.venv = venv
        self.mode = mode
        self.filter_penalty = float(filter_penalty)
        self.copies, self.vehicles = venv.num_envs, venv.num_agents
        self._dim = venv.layout.size
        self._pending_seed: int | None = None
        self._actions = None
        self._t0 = time.time()
        self._ep_return = np.zeros(self.copies * self.vehicles)
        self._ep_length = np.zeros(self.copies * self.vehicles, dtype=np.int64)
        self.last_infos: dict = {}
        self.render_mode = None
        super().__init__(self.copies * self.vehicles, venv.single_observation_space, venv.single_action_space)

    def reset(self) -> np.ndarray:
        seed, self._pending_seed = self._pending_seed, None
        obs, infos = self.venv.reset(seed=seed)
        self.last_infos = infos
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        self._reset_seeds()
        self._reset_options()
        return obs.reshape(self.num_envs, self._dim)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy ``c`` resets with env seed ``seed + c`` next; returns the seed of every sub-env."""
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - 1 - self.copies))
        self._pending_seed = int(seed)
        self._seeds = [int(seed) + i // self.vehicles for i in range(self.num_envs)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.copies, self.vehicles, 2)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        a, self._actions = self._actions, None
        if self.mode == "residual":
            a = clip_to_unit_disc(a + self.venv.voronoi_actions())
        obs, rew, term, trunc, infos = self.venv.step(a)
        self.last_infos = infos
        if self.mode == "filter":
            rew = rew - self.filter_penalty * infos["filter_correction"] / self.venv.params.u_max
        rewards = rew.astype(np.float32).reshape(-1)
        self._ep_return += rew.reshape(-1)
        self._ep_length += 1
        done_copies = infos["_final_obs"]
        dones = np.repeat(done_copies, self.vehicles)
        out = [{} for _ in range(self.num_envs)]
        if done_copies.any():
            final = infos["final_obs"].reshape(self.num_envs, self._dim)
            truncated = (trunc & ~term).reshape(-1)
            now = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones):
                out[i] = {"terminal_observation": final[i].copy(), "TimeLimit.truncated": bool(truncated[i]),
                          "episode": {"r": float(self._ep_return[i]), "l": int(self._ep_length[i]), "t": now}}
            self._ep_return[dones] = 0.0
            self._ep_length[dones] = 0
        return obs.reshape(self.num_envs, self._dim), rewards, dones, out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.copies


def make_vector_vec_env(scenario="random", copies: int = 1, overrides: dict | None = None, mode: str = "none",
                        filter_penalty: float = 1.0, filter_mode: str = "safe") -> VectorVecEnv:
    """``copies`` copies of an integrator scenario as one :class:`VectorVecEnv`."""
    if isinstance(copies, bool) or int(copies) != copies or copies < 1:
        raise ConfigError(f"copies: expected a positive integer, got {copies!r}")
    venv = vector_env(scenario, int(copies), filter=filter_mode if mode == "filter" else None, **dict(overrides or {}))
    if not isinstance(venv, VectorEnv):
        venv.close()
        raise ConfigError("the vector env's SB3 adapter takes integrator scenarios; cars train through "
                          "VoroflockVecEnv (set vector_env: false)")
    return VectorVecEnv(venv, mode=mode, filter_penalty=filter_penalty)
