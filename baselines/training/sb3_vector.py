"""The vector env (:func:`voroflock_env.vector.vector_env`) as one stable-baselines3 ``VecEnv``.

:class:`VectorVecEnv` is :class:`~baselines.training.sb3_vec_env.VoroflockVecEnv`'s fast path
for integrator scenarios: the same sub-env layout (sub-env ``i`` is vehicle ``i % N`` of copy
``i // N``), the same seeding (``seed(s)``: copy ``c`` resets with ``s + c`` next, then continues
its own generator), the same modes and the same observations, rewards and dones, bit for bit
(``tests/test_vector_env.py`` trains both and compares the weights), but every copy steps in
one array program, with the Voronoi action (``residual``) and the safety filter (``filter``)
batched across copies.

:class:`SplitVectorVecEnv` is the same ``VecEnv`` with its copies in contiguous blocks, one
vector env per worker process (``vector_workers`` in the training config): the same
transitions, bit for bit, in the same order.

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

from voroflock_env.actions import ActionError, clip_to_unit_disc
from voroflock_env.errors import ConfigError, EnvStateError
from voroflock_env.vector import VectorEnv, vector_env

from ..policies.scripted import residual_base_name
from .modes import ENV_MODES
from .workers import Background, WorkerHandle, serve

__all__ = ["SplitVectorVecEnv", "VectorVecEnv", "make_vector_vec_env"]


class VectorVecEnv(VecEnv):
    """A :class:`~voroflock_env.vector.VectorEnv` as an SB3 ``VecEnv`` of E·N sub-envs.

    Parameters
    ----------
    venv : VectorEnv
        Integrator scenarios (built with the filter for ``mode="filter"``, see
        :func:`make_vector_vec_env`).
    mode : {"none", "filter", "residual", "residual+filter"}
        As in :mod:`baselines.training.modes`.
    filter_penalty : float
        ``"filter"`` mode: reward penalty per unit of ``filter_correction / u_max``.
    """

    def __init__(self, venv: VectorEnv, mode: str = "none", filter_penalty: float = 1.0,
                 residual_base: str = "voronoi:paper") -> None:
        if mode not in ENV_MODES:
            raise ConfigError(f"VectorVecEnv mode: expected one of {', '.join(ENV_MODES)}, got {mode!r}")
        if not isinstance(venv, VectorEnv):
            raise ConfigError("VectorVecEnv: expected an integrator VectorEnv (cars: VoroflockVecEnv)")
        if mode in ("filter", "residual+filter") and venv.filter is None:
            raise ConfigError(f"VectorVecEnv: mode {mode!r} needs a vector env built with filter=")
        self.venv = venv
        self.mode = mode
        # the residual's base preset (voronoi:PRESET; on integrators the car presets are their
        # controller knobs' Voronoi action)
        self.residual_preset = residual_base_name(residual_base).partition(":")[2]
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
        if self.mode in ("residual", "residual+filter"):
            a = clip_to_unit_disc(a + self.venv.voronoi_actions(self.residual_preset))
        obs, rew, term, trunc, infos = self.venv.step(a)
        self.last_infos = infos
        if self.mode in ("filter", "residual+filter"):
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
                        filter_penalty: float = 1.0, filter_mode: str = "safe",
                        residual_base: str = "voronoi:paper") -> VectorVecEnv:
    """``copies`` copies of an integrator scenario as one :class:`VectorVecEnv`."""
    if isinstance(copies, bool) or int(copies) != copies or copies < 1:
        raise ConfigError(f"copies: expected a positive integer, got {copies!r}")
    venv = vector_env(scenario, int(copies), filter=filter_mode if mode in ("filter", "residual+filter") else None,
                      **dict(overrides or {}))
    if not isinstance(venv, VectorEnv):
        venv.close()
        raise ConfigError("the vector env's SB3 adapter takes integrator scenarios; cars train through "
                          "VoroflockVecEnv (set vector_env: false)")
    return VectorVecEnv(venv, mode=mode, filter_penalty=filter_penalty, residual_base=residual_base)


# ====================================================================== copies in worker processes


def _build_block(payload):
    venv = make_vector_vec_env(**payload)
    return venv, (venv.observation_space, venv.action_space)


def _handle_block(venv, cmd, data):
    if cmd == "step":
        venv.step_async(data)
        return (*venv.step_wait(), venv.last_infos)
    if cmd == "reset":
        return venv.reset(), venv.last_infos
    if cmd == "seed":
        return venv.seed(data)
    if cmd == "get_attr":
        return getattr(venv.venv, data)
    if cmd == "set_attr":
        return setattr(venv.venv, *data)
    if cmd == "call":
        name, args, kwargs = data
        return getattr(venv.venv, name)(*args, **kwargs)
    if cmd == "prepare":
        return Background(None, venv.venv.prepare_next_map)
    raise RuntimeError(f"unknown command {cmd!r}")


def _split_worker(remote, parent_remote, payload) -> None:
    """Serve one block of copies (a :class:`VectorVecEnv`) over a pipe."""
    serve(remote, parent_remote, lambda: _build_block(payload), _handle_block)


class _Block(WorkerHandle):
    """One worker process and the copies [start, start + copies) it steps."""

    def __init__(self, ctx, start: int, payload: dict) -> None:
        self.start, self.copies = start, payload["copies"]
        super().__init__(ctx, _split_worker, (payload,), "SplitVectorVecEnv")
        self.spaces = self.hello


class SplitVectorVecEnv(VecEnv):
    """:class:`VectorVecEnv`'s copies split into contiguous blocks, each block one vector env in
    its own worker process; the blocks step concurrently.

    Copy ``c`` is the same copy as in one :class:`VectorVecEnv` of all the copies (the same seed
    ``s + c``, its own generator, its own map; a copy's results never depend on the others'),
    so the sub-envs, observations, rewards, dones and infos are the same, bit for bit, in the
    same order (tested: the same trained weights).  :attr:`last_infos` joins the blocks' arrays
    along the copy axis; ``get_attr`` / ``env_method`` for sub-env ``i`` read or call the vector
    env of the block that holds it (so an (E, N) attribute is that block's rows), ``set_attr``
    sets it in every block.  Actions are checked here (size, finite: :class:`ActionError` naming
    the copy and vehicle) before any block steps; a worker's error comes back as the worker's
    exception once every block has answered, and after a failed step the blocks may stand at
    different steps, so stepping again before ``reset()`` is an :class:`EnvStateError`.

    Pays where a core is free during the rollout: each block's Voronoi action and filter run on
    their own core (the shipped recipe on 2 cores: +17 % without evaluation, +10 % beside a
    background evaluation; blocks of fewer copies amortise the batched controller's fixed cost
    over fewer vehicles, and a block waits for the other's auto-reset maps).

    Parameters
    ----------
    workers : int
        Number of worker processes (at most ``copies``); blocks as ``numpy.array_split``.
    Others as :func:`make_vector_vec_env`.
    """

    def __init__(self, scenario="random", copies: int = 2, workers: int = 2, overrides: dict | None = None,
                 mode: str = "none", filter_penalty: float = 1.0, filter_mode: str = "safe",
                 residual_base: str = "voronoi:paper") -> None:
        import multiprocessing as mp

        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= copies:
            raise ConfigError(f"workers: expected an integer from 1 to copies = {copies}, got {workers!r}")
        if mode not in ENV_MODES:
            raise ConfigError(f"SplitVectorVecEnv mode: expected one of {', '.join(ENV_MODES)}, got {mode!r}")
        sizes = [len(b) for b in np.array_split(np.arange(int(copies)), int(workers))]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        methods = mp.get_all_start_methods()
        # forkserver/spawn as SB3's SubprocVecEnv: no forked copy of the learner's torch threads
        ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
        self.blocks: list[_Block] = []
        try:
            for start, size in zip(starts, sizes):
                self.blocks.append(_Block(ctx, int(start), dict(
                    scenario=scenario, copies=int(size), overrides=dict(overrides or {}), mode=mode,
                    filter_penalty=filter_penalty, filter_mode=filter_mode, residual_base=residual_base)))
        except BaseException:
            self.close()
            raise
        self.copies = int(copies)
        self._needs_reset = False
        self.vehicles = self.blocks[0].request("get_attr", "num_agents")
        self.mode = mode
        self.last_infos: dict = {}
        self.render_mode = None
        obs_space, act_space = self.blocks[0].spaces
        super().__init__(self.copies * self.vehicles, obs_space, act_space)

    def _gather(self) -> list:
        """Every block's answer to the command just sent; the first error is raised only once all
        have answered (so no block's answer is left in its pipe for the next command)."""
        answers = [b.recv_status() for b in self.blocks]
        for status, out in answers:
            if status == "error":
                raise out
        return [out for _, out in answers]

    @staticmethod
    def _join_infos(parts: list[dict]) -> dict:
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}

    def reset(self) -> np.ndarray:
        for b in self.blocks:
            b.send("reset")
        out = self._gather()
        self._needs_reset = False
        self.last_infos = self._join_infos([o[1] for o in out])
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return np.concatenate([o[0] for o in out])

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy ``c`` resets with env seed ``seed + c`` next (block by block); returns every sub-env's seed."""
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - 1 - self.copies))
        out: list = []
        for b in self.blocks:
            out += b.request("seed", int(seed) + b.start)
        return out

    def step_async(self, actions: np.ndarray) -> None:
        if self._needs_reset:
            raise EnvStateError("SplitVectorVecEnv: a worker's step failed, so the blocks are at different "
                                "steps: call reset() first")
        a = np.asarray(actions, dtype=np.float64)
        if a.size != self.num_envs * 2:
            raise ActionError(f"step(): expected {self.num_envs} actions of 2 numbers, got shape {a.shape}")
        a = a.reshape(self.copies, self.vehicles, 2)
        # checked here, not in the workers: a block refusing its rows would leave the others a step ahead
        bad = ~np.isfinite(a).all(axis=-1)
        if bad.any():
            e, i = (int(v) for v in np.argwhere(bad)[0])
            raise ActionError(f"step(): copy {e}, vehicle {i}: action {a[e, i].tolist()} is not finite "
                              f"({int(bad.sum())} non-finite actions)")
        for b in self.blocks:
            b.send("step", a[b.start: b.start + b.copies])

    def step_wait(self):
        try:
            out = self._gather()
        except BaseException:
            self._needs_reset = True
            raise
        self.last_infos = self._join_infos([o[4] for o in out])
        infos: list = []
        for o in out:
            infos += o[3]
        return (np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]),
                np.concatenate([o[2] for o in out]), infos)

    def prepare_maps(self) -> None:
        """Let every block draw its copies' next maps until the next command
        (:meth:`voroflock_env.vector.VectorEnv.prepare_next_map`: the same maps, starts and
        transitions, bit for bit); returns at once.  ``voroflock train`` calls it at the end of
        each rollout, so the maps are drawn on the core PPO's update leaves free instead of at
        the auto-resets, where the other blocks wait."""
        if self._needs_reset:
            return
        for b in self.blocks:
            b.send("prepare")
        self._gather()

    def close(self) -> None:
        for b in getattr(self, "blocks", []):
            b.close()
        self.blocks = []

    def _block_of(self, i: int) -> _Block:
        copy = i // self.vehicles
        return next(b for b in self.blocks if b.start <= copy < b.start + b.copies)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [self._block_of(i).request("get_attr", attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for b in self.blocks:
            b.request("set_attr", (attr_name, value))

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [self._block_of(i).request("call", (method_name, method_args, method_kwargs))
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.copies
