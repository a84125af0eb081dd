"""voroflock ParallelEnvs as one stable-baselines3 ``VecEnv``: every vehicle is a sub-env.

:class:`VoroflockVecEnv` turns ``C`` copies of a voroflock ParallelEnv with ``N`` vehicles each
into a ``VecEnv`` with ``num_envs = C·N`` sub-envs.  Sub-env ``i`` is vehicle ``i % N`` of copy
``i // N``; one ``VecEnv.step`` is one ``env.step`` of every copy with all its vehicles' actions.
A single SB3 policy acting on all sub-envs is a policy shared by all vehicles (parameter
sharing), and SB3's ``num_timesteps`` counts agent-transitions.

Conventions (SB3's, see ``stable_baselines3.common.vec_env.DummyVecEnv``)
-----------------------------------------------------------------------
* Spaces: the env's per-agent spaces (float32 ``Box`` observations with finite bounds,
  ``Box(-1, 1, (2,))`` actions); every copy must have the same ones.
* Rewards: per vehicle, the env's reward (plus the filter penalty, below).
* Episode end of a copy (every remaining vehicle terminated or truncated): each live vehicle's
  sub-env returns ``done=True`` with ``info["terminal_observation"]`` (its last observation) and
  ``info["TimeLimit.truncated"] = truncated and not terminated``; the copy is then reset at once
  and the returned observation is the first of the next episode (auto-reset).  ``info["episode"]``
  (``r`` return, ``l`` length, ``t`` seconds since the VecEnv was built) is added at every real
  vehicle-episode end, so SB3's ``rollout/ep_rew_mean`` works without ``VecMonitor``.
* **Black death** for a vehicle that terminates before the others (a crashed car): on that step
  its sub-env returns ``done=True`` with its terminal observation, then, until the copy resets,
  an all-zero observation, reward 0 and ``done=False``; its actions are ignored (it is no longer
  in ``env.agents``).  When the copy resets, that sub-env returns ``done=True`` once more (the
  zero "afterlife" ends as a termination: value 0, no bootstrap into the next episode;
  ``terminal_observation`` zeros, no ``episode`` entry), so GAE never links two episodes.
* Seeding: ``seed(s)`` makes copy ``c`` reset with env seed ``s + c`` at its next reset (the next
  ``reset()`` or auto-reset, whichever comes first); every later reset passes no seed, so the
  copy's own ``numpy.random.Generator`` continues (a new map and start per episode for
  ``random``), and the whole stream is reproducible from ``s``.  Without ``seed`` the envs seed
  themselves from OS entropy.  Training code should keep ``s + C <= 1_000_000`` (training env
  seeds stay below the benchmark's, :data:`baselines.seeds.BENCHMARK_OFFSET`).

Modes (the wrappers of :mod:`baselines.training.modes`, shared with the RLlib path)
-----------------------------------------------------------------------------------
* ``"none"``: the env as it is.
* ``"filter"``: each copy is wrapped in :class:`voroflock_env.SafetyFilter` (``filter_mode``),
  and ``-filter_penalty · info["filter_correction"] / u_max`` is added to each vehicle's reward
  (filter in the loop).  ``info`` keeps ``filter_changed`` / ``filter_correction``.
* ``"residual"``: the executed action is the sub-env's action plus the action of
  :class:`baselines.policies.VoronoiPolicy` with the preset ``residual_base`` (``"voronoi:paper"``,
  or a car-aware ``"voronoi:car*"``) on the copy, its norm clipped to 1; the
  observation is the env's.  (A policy trained this way must add the same action when it acts:
  :class:`baselines.policies.learned.PPOPolicy` does it for models whose saved config says
  ``residual``, with the saved ``residual_base``.)
* ``"residual+filter"``: ``"residual"``, then the filter and penalty of ``"filter"`` on the sum.

Processes
---------
By default all copies step in this process.  ``subprocess=True`` runs each copy in a worker
process (``multiprocessing`` with pipes, the ``forkserver`` start method where available, as
SB3's ``SubprocVecEnv``); the copies then step concurrently.  On the 2-core development machine
this was slower or no faster than one process in every mode (table in :mod:`baselines.training.sb3`),
so it is off by default.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from voroflock_env.errors import ConfigError

from voroflock_env.environment import parallel_env

from .modes import ENV_MODES, wrap_for_training
from .workers import WorkerHandle, serve

__all__ = ["VoroflockVecEnv", "make_vec_env", "VEC_MODES"]

VEC_MODES = ENV_MODES


class _Copy:
    """One env copy seen as N sub-envs: the per-vehicle bookkeeping (auto-reset, black death,
    the mode's wrapper).  Runs in the main process or in a worker."""

    def __init__(self, env, mode: str, filter_penalty: float, filter_mode: str, t0: float,
                 residual_base: str = "voronoi:paper", residual_guard: bool = False) -> None:
        if callable(env) and not hasattr(env, "possible_agents"):
            env = env()
        env = wrap_for_training(env, mode, filter_penalty, filter_mode, residual_base, residual_guard)
        self.env = env
        self.base = env.unwrapped
        self.mode = mode
        self.agents = list(self.base.possible_agents)
        self.n = len(self.agents)
        self.obs_space = self.base.observation_space(self.agents[0])
        self.act_space = self.base.action_space(self.agents[0])
        self.dim = int(np.prod(self.obs_space.shape))
        self.pending_seed: int | None = None
        self.t0 = t0
        self.alive = np.zeros(self.n, dtype=bool)
        self.ep_return = np.zeros(self.n)
        self.ep_length = np.zeros(self.n, dtype=np.int64)
        self.last_obs = None

    def spaces(self):
        return self.obs_space, self.act_space, self.n, getattr(self.env, "render_mode", None)

    def set_seed(self, seed: int | None) -> None:
        self.pending_seed = seed

    def _obs_array(self, obs: dict) -> np.ndarray:
        out = np.zeros((self.n, self.dim), dtype=np.float32)
        for i, a in enumerate(self.agents):
            if a in obs:
                out[i] = obs[a]
        return out

    def reset(self):
        seed, self.pending_seed = self.pending_seed, None
        obs, infos = self.env.reset(seed=seed)
        self.alive[:] = True
        self.ep_return[:] = 0.0
        self.ep_length[:] = 0
        self.last_obs = obs
        return self._obs_array(obs), [dict(infos.get(a, {})) for a in self.agents]

    def step(self, actions: np.ndarray):
        env = self.env
        live = list(env.agents)
        acts = np.asarray(actions, dtype=np.float64).reshape(self.n, 2)
        act_dict = {a: acts[i] for i, a in enumerate(self.agents) if a in live}
        obs, rew, term, trunc, infos = env.step(act_dict)
        self.last_obs = obs
        obs_arr = self._obs_array(obs)
        rewards = np.zeros(self.n, dtype=np.float32)
        dones = np.zeros(self.n, dtype=bool)
        out_infos: list[dict] = [{} for _ in range(self.n)]
        episode_over = not env.agents
        for i, a in enumerate(self.agents):
            if not self.alive[i]:
                continue  # black death: zero obs, zero reward, not done (until the copy resets)
            info = dict(infos.get(a, {}))
            r = float(rew.get(a, 0.0))  # the filter penalty is in it already (FilterPenalty)
            rewards[i] = r
            self.ep_return[i] += r
            self.ep_length[i] += 1
            te, tr = bool(term.get(a, False)), bool(trunc.get(a, False))
            if te or tr or episode_over:
                dones[i] = True
                info["terminal_observation"] = obs_arr[i].copy()
                info["TimeLimit.truncated"] = (tr or episode_over) and not te
                info["episode"] = {"r": float(self.ep_return[i]), "l": int(self.ep_length[i]),
                                   "t": round(time.time() - self.t0, 6)}
                self.alive[i] = False
                obs_arr[i] = 0.0
            out_infos[i] = info
        if episode_over:
            dead_before = [i for i in range(self.n) if not dones[i]]
            obs_arr, _ = self.reset()
            for i in dead_before:  # end the zero afterlife of vehicles that died earlier
                dones[i] = True
                out_infos[i] = {"terminal_observation": np.zeros(self.dim, dtype=np.float32),
                                "TimeLimit.truncated": False, "black_death": True}
        return obs_arr, rewards, dones, out_infos

    def get_attr(self, name):
        return getattr(self.env, name)

    def set_attr(self, name, value):
        setattr(self.env, name, value)

    def call(self, name, args, kwargs):
        return getattr(self.env, name)(*args, **kwargs)

    def is_wrapped(self, wrapper_class) -> bool:
        e = self.env
        while e is not None:
            if isinstance(e, wrapper_class):
                return True
            e = getattr(e, "env", None)
        return False

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()


def _build_copy(payload):
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    copy = _Copy(*payload)
    return copy, copy.spaces()


def _handle_copy(copy, cmd, data):
    if cmd == "step":
        return copy.step(data)
    if cmd == "reset":
        return copy.reset()
    if cmd == "seed":
        return copy.set_seed(data)
    if cmd == "get_attr":
        return copy.get_attr(data)
    if cmd == "set_attr":
        return copy.set_attr(*data)
    if cmd == "call":
        return copy.call(*data)
    if cmd == "is_wrapped":
        return copy.is_wrapped(data)
    if cmd == "render":
        return copy.render()
    raise RuntimeError(f"unknown command {cmd!r}")


def _worker(remote, parent_remote, payload) -> None:
    serve(remote, parent_remote, lambda: _build_copy(payload), _handle_copy)


class _RemoteCopy(WorkerHandle):
    """A :class:`_Copy` in a worker process, behind a pipe."""

    def __init__(self, ctx, payload) -> None:
        super().__init__(ctx, _worker, (payload,), "VoroflockVecEnv")

    def spaces(self):
        return self.hello

    def send_step(self, actions):
        self.send("step", actions)

    def recv_step(self):
        return self.recv()


class VoroflockVecEnv(VecEnv):
    """Copies of a voroflock ParallelEnv as an SB3 ``VecEnv`` (see the module docstring).

    Parameters
    ----------
    envs : ParallelEnv, or a sequence of ParallelEnvs or zero-argument callables returning one
        The copies (each a fresh env: the VecEnv owns, resets and closes them).  With
        ``subprocess=True`` each is pickled to its worker (a callable is called there).
    mode : {"none", "filter", "residual", "residual+filter"}
    filter_penalty : float
        ``"filter"`` / ``"residual+filter"``: reward penalty per unit of ``filter_correction / u_max``.
    filter_mode : {"safe", "safe+progress", "safe+reachable"}
        The :class:`~voroflock_env.SafetyFilter` mode in those modes.
    residual_base : str (a Voronoi preset, voronoi:PRESET: see baselines.policies.scripted.RESIDUAL_BASES)
        ``"residual"`` / ``"residual+filter"``: the scripted policy the action is added to.
    residual_guard : bool
        Those modes: the sum only where it descends and the car reaches it, else the base's
        action (:func:`baselines.training.modes.residual_actions`).
    subprocess : bool
        Step each copy in its own worker process.
    """

    def __init__(
        self,
        envs,
        mode: str = "none",
        filter_penalty: float = 1.0,
        filter_mode: str = "safe",
        subprocess: bool = False,
        residual_base: str = "voronoi:paper",
        residual_guard: bool = False,
    ) -> None:
        if mode not in VEC_MODES:
            raise ConfigError(f"VoroflockVecEnv mode: expected one of {', '.join(VEC_MODES)}, got {mode!r}")
        if hasattr(envs, "possible_agents") or callable(envs) and not isinstance(envs, (list, tuple)):
            envs = [envs]
        envs = list(envs)
        if not envs:
            raise ConfigError("VoroflockVecEnv: expected at least one env")
        self.mode = mode
        self.subprocess = bool(subprocess)
        self._t0 = time.time()
        payloads = [(e, mode, filter_penalty, filter_mode, self._t0, residual_base, residual_guard) for e in envs]
        if self.subprocess:
            methods = mp.get_all_start_methods()
            ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
            self._copies: list = [_RemoteCopy(ctx, p) for p in payloads]
        else:
            self._copies = [_Copy(*p) for p in payloads]
        info = [c.spaces() for c in self._copies]
        obs_space, act_space, n, _ = info[0]
        for k, (o, a, m, _) in enumerate(info[1:], start=1):
            if o != obs_space or a != act_space or m != n:
                self.close()
                raise ConfigError(f"VoroflockVecEnv: copy {k} has other spaces or vehicle count than copy 0")
        if not (isinstance(obs_space, spaces.Box) and obs_space.dtype == np.float32):
            raise ConfigError(f"VoroflockVecEnv: expected a float32 Box observation space, got {obs_space}")
        self.copies = len(self._copies)
        self.vehicles = n
        self._actions = None
        super().__init__(self.copies * n, obs_space, act_space)

    # ---------------------------------------------------------------- helpers
    def _copy_of(self, i: int) -> int:
        return int(i) // self.vehicles

    def _copy_indices(self, indices) -> list[int]:
        return [self._copy_of(i) for i in self._get_indices(indices)]

    def _request(self, c: int, cmd: str, *data):
        copy = self._copies[c]
        if self.subprocess:
            return copy.request(cmd, data[0] if len(data) == 1 else data)
        if cmd == "reset":
            return copy.reset()
        if cmd == "seed":
            return copy.set_seed(data[0])
        if cmd == "get_attr":
            return copy.get_attr(data[0])
        if cmd == "set_attr":
            return copy.set_attr(*data)
        if cmd == "call":
            return copy.call(*data)
        if cmd == "is_wrapped":
            return copy.is_wrapped(data[0])
        if cmd == "render":
            return copy.render()
        raise RuntimeError(cmd)

    # ---------------------------------------------------------------- VecEnv API
    def reset(self) -> np.ndarray:
        obs, self.reset_infos = [], []
        for c in range(self.copies):
            o, infos = self._request(c, "reset")
            obs.append(o)
            self.reset_infos.extend(infos)
        self._reset_seeds()
        self._reset_options()
        return np.concatenate(obs, axis=0)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy ``c`` resets with env seed ``seed + c`` next; returns the seed of every sub-env."""
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - 1 - self.copies))
        for c in range(self.copies):
            self._request(c, "seed", int(seed) + c)
        self._seeds = [int(seed) + self._copy_of(i) for i in range(self.num_envs)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float64).reshape(self.copies, self.vehicles, -1)
        self._actions = actions
        if self.subprocess:
            for c, copy in enumerate(self._copies):
                copy.send_step(actions[c])

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        if self.subprocess:
            results = [copy.recv_step() for copy in self._copies]
        else:
            results = [copy.step(self._actions[c]) for c, copy in enumerate(self._copies)]
        self._actions = None
        obs = np.concatenate([r[0] for r in results], axis=0)
        rewards = np.concatenate([r[1] for r in results], axis=0)
        dones = np.concatenate([r[2] for r in results], axis=0)
        infos = [info for r in results for info in r[3]]
        return obs, rewards, dones, infos

    def close(self) -> None:
        for copy in getattr(self, "_copies", []):
            copy.close()
        self._copies = []

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [self._request(c, "get_attr", attr_name) for c in self._copy_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for c in sorted(set(self._copy_indices(indices))):
            self._request(c, "set_attr", attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Calls the method on the copy of every listed sub-env (once per listed index)."""
        return [self._request(c, "call", method_name, method_args, method_kwargs) for c in self._copy_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [self._request(c, "is_wrapped", wrapper_class) for c in self._copy_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per copy (not per sub-env: a copy's vehicles share one picture)."""
        return [self._request(c, "render") for c in range(self.copies)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The frame of copy 0 (its env must have ``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array" or mode not in (None, "rgb_array"):
            return super().render(mode)
        return self._request(0, "render")

    @property
    def copy_envs(self) -> list:
        """The copies' envs (in-process mode only)."""
        if self.subprocess:
            raise RuntimeError("the envs live in worker processes (subprocess=True)")
        return [c.env for c in self._copies]


def make_vec_env(
    scenario="random",
    copies: int = 1,
    overrides: dict | None = None,
    mode: str = "none",
    filter_penalty: float = 1.0,
    subprocess: bool = False,
    render_mode: str | None = None,
    residual_base: str = "voronoi:paper",
    filter_mode: str = "safe",
    residual_guard: bool = False,
) -> VoroflockVecEnv:
    """``copies`` fresh ``voroflock_env.parallel_env(scenario, **overrides)`` as one VecEnv."""

    if isinstance(copies, bool) or int(copies) != copies or copies < 1:
        raise ConfigError(f"copies: expected a positive integer, got {copies!r}")
    overrides = dict(overrides or {})
    envs = [parallel_env(scenario, render_mode=render_mode, **overrides) for _ in range(int(copies))]
    return VoroflockVecEnv(envs, mode=mode, filter_penalty=filter_penalty, filter_mode=filter_mode,
                           subprocess=subprocess, residual_base=residual_base, residual_guard=residual_guard)
