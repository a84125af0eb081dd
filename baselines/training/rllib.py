"""Train one PPO policy shared by all vehicles with RLlib, on a local Ray or an existing cluster.

    voroflock train configs/train/rllib_ppo.yaml [--out DIR] [--seed S]

Needs the ``distributed`` extra (``pip install -c constraints.txt -e ".[distributed,train]"``).

How it maps onto RLlib (2.60, the new API stack)
------------------------------------------------
* The env: :class:`VoroflockMultiAgentEnv`, RLlib's PettingZoo wrapper
  (``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``) around the voroflock
  ParallelEnv wrapped for the training mode (:func:`baselines.training.modes.wrap_for_training`,
  the same wrappers as the SB3 path): the same observations, rewards and filter modes.
* One policy shared by all vehicles: one RLModule ``"shared"`` and a mapping of every agent to
  it (``multi_agent(policies={"shared"}, ...)``); steps are counted by agent
  (``count_steps_by="agent_steps"``), so ``total_timesteps``, ``ppo.train_batch_size_per_learner``,
  ``eval_every`` and ``checkpoint_every`` are agent-transitions, as in the SB3 path.
* Sampling: ``env_runners`` env runners, each a Ray worker (actor) with ``envs_per_env_runner``
  env copies; the learner runs in this process (``torch_threads`` threads).
* Ray: ``address: null`` starts a local Ray with ``num_cpus`` CPUs (default all cores);
  ``address: "HOST:PORT"`` (or ``"auto"``) joins a running cluster, shipping this checkout's
  ``voroflock_env`` and ``baselines`` packages to its workers (``runtime_env`` ``py_modules``);
  the cluster's nodes need the third-party dependencies (numpy, shapely, pymunk, torch, ...).

Seeds: ``config.debugging(seed=seed)`` seeds torch and numpy in every worker.  Env copy
``c = (worker_index - 1) · envs_per_env_runner + vector_index`` starts from env seed ``seed + c``
(RLlib's own env seeding would give overlapping seeds when a runner has several envs) and then
continues its own generator, so training env seeds stay below 1 000 000 (the benchmark's
offset).  Sampling runs in parallel workers, so a run is reproducible in its seeds, not bit for
bit (the order in which fragments arrive varies).

Outputs in DIR: ``config.yaml`` (the resolved config, written first), ``progress.csv`` (one row
per training iteration, evaluations included), TensorBoard events, ``checkpoints/step_<t>/``
every ``checkpoint_every`` agent-transitions, ``checkpoint/`` (the final algorithm checkpoint;
its RLModule is what ``rllib:DIR`` loads), ``learning_curve.png`` and ``train_summary.json``.
Checkpoints are written to a temporary folder and renamed, so a crash never leaves half of one.
Ctrl-C saves the checkpoint so far (exit status 130).
"""

from __future__ import annotations

import csv
import io
import itertools
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from voroflock_env.environment import parallel_env
from voroflock_env.errors import ConfigError
from voroflock_env.io import write_text_atomic

from ..distributed import init_ray as start_or_join
from ..policies.learned import RLLIB_MODULE_ID, RLlibPolicy, quiet_rllib
from .config import CommonTrainConfig, check_int, check_known, check_number
from .modes import wrap_for_training
from .run import TrainingInterrupted, eval_envs, evaluate_policy, finish_run, prepare_run

__all__ = ["RLlibTrainConfig", "VoroflockMultiAgentEnv", "build_algorithm", "train", "MODULE_ID",
           "RLLIB_PPO_DEFAULTS", "MODEL_DEFAULTS"]

#: The id of the RLModule shared by all vehicles.
MODULE_ID = RLLIB_MODULE_ID

#: RLlib ``PPOConfig.training`` arguments a config may set (``ppo:``), and their defaults.
RLLIB_PPO_DEFAULTS = {
    "lr": 3e-4,
    "gamma": 0.99,
    "lambda_": 0.95,
    "clip_param": 0.2,
    "vf_clip_param": 10.0,
    "vf_loss_coeff": 0.5,
    "entropy_coeff": 0.0,
    "use_kl_loss": False,
    "kl_coeff": 0.2,
    "kl_target": 0.01,
    "grad_clip": 0.5,
    "train_batch_size_per_learner": 4000,
    "minibatch_size": 256,
    "num_epochs": 5,
}
#: RLModule model settings a config may set (``model:``; RLlib's ``DefaultModelConfig``).
MODEL_DEFAULTS = {
    "fcnet_hiddens": [64, 64],
    "fcnet_activation": "tanh",
    "vf_share_layers": False,
    "free_log_std": False,
    "log_std_init": None,
}
_ACTIVATIONS = ("tanh", "relu", "linear", "silu", "swish", "elu")


@dataclass(frozen=True)
class RLlibTrainConfig(CommonTrainConfig):
    """An RLlib training run: the keys of :class:`~baselines.training.config.CommonTrainConfig` with
    ``backend: rllib``, and these (all optional)."""

    backend: str = "rllib"
    env_runners: int = 1
    """Env runners (Ray workers sampling in parallel); 0 samples in this process."""
    envs_per_env_runner: int = 1
    """Env copies per env runner."""
    num_cpus: int | None = None
    """CPUs of the local Ray this run starts (null: all cores); ignored with ``address``."""
    address: str | None = None
    """Ray cluster to join (``HOST:PORT`` or ``auto``); null: start a local Ray."""
    ppo: dict = field(default_factory=dict)
    """RLlib PPO arguments (``RLLIB_PPO_DEFAULTS`` lists them); batch sizes are agent-transitions."""
    model: dict = field(default_factory=dict)
    """RLModule settings (``MODEL_DEFAULTS``): RLlib's fcnet_hiddens, fcnet_activation, vf_share_layers,
    free_log_std, and ``log_std_init`` (ours: the initial log standard deviation of the action
    noise; needs ``free_log_std: true``; null: RLlib's 0)."""

    BACKEND = "rllib"

    @property
    def env_copies(self) -> int:
        return max(self.env_runners, 1) * self.envs_per_env_runner

    def validate(self, source: str = "config") -> None:
        check_int(source, "env_runners", self.env_runners, 0)
        check_int(source, "envs_per_env_runner", self.envs_per_env_runner, 1)
        super().validate(source)
        if self.num_cpus is not None:
            check_int(source, "num_cpus", self.num_cpus, 1)
        if self.address is not None and (not isinstance(self.address, str) or not self.address.strip()):
            raise ConfigError(f"{source}: address: expected HOST:PORT, 'auto' or null, got {self.address!r}")
        check_known(source, "ppo", self.ppo, list(RLLIB_PPO_DEFAULTS))
        for key in ("train_batch_size_per_learner", "minibatch_size", "num_epochs"):
            if key in self.ppo:
                check_int(source, f"ppo.{key}", self.ppo[key], 1)
        for key, value in self.ppo.items():
            if key not in ("train_batch_size_per_learner", "minibatch_size", "num_epochs", "use_kl_loss"):
                check_number(source, f"ppo.{key}", value)
        if not isinstance(self.ppo.get("use_kl_loss", False), bool):
            raise ConfigError(f"{source}: ppo.use_kl_loss: expected true or false, got {self.ppo['use_kl_loss']!r}")
        args = self.ppo_args
        if args["minibatch_size"] > args["train_batch_size_per_learner"]:
            raise ConfigError(f"{source}: ppo.minibatch_size: expected <= train_batch_size_per_learner "
                              f"({args['train_batch_size_per_learner']}), got {args['minibatch_size']}")
        check_known(source, "model", self.model, list(MODEL_DEFAULTS))
        hidden = self.model_args["fcnet_hiddens"]
        if not isinstance(hidden, list) or not hidden or not all(
                isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ConfigError(f"{source}: model.fcnet_hiddens: expected a list of positive layer sizes, got {hidden!r}")
        if self.model_args["fcnet_activation"] not in _ACTIVATIONS:
            raise ConfigError(f"{source}: model.fcnet_activation: expected one of {', '.join(_ACTIVATIONS)}, "
                              f"got {self.model_args['fcnet_activation']!r}")
        for key in ("vf_share_layers", "free_log_std"):
            if not isinstance(self.model_args[key], bool):
                raise ConfigError(f"{source}: model.{key}: expected true or false, got {self.model_args[key]!r}")
        log_std = self.model_args["log_std_init"]
        if log_std is not None:
            if isinstance(log_std, bool) or not isinstance(log_std, (int, float)) or not -20 <= log_std <= 2:
                raise ConfigError(f"{source}: model.log_std_init: expected a number in [-20, 2] or null, got {log_std!r}")
            if not self.model_args["free_log_std"]:
                raise ConfigError(f"{source}: model.log_std_init: expected null unless model.free_log_std is true "
                                  f"(RLlib's state-dependent noise has no initial value to set), got {log_std!r}")

    @property
    def ppo_args(self) -> dict:
        return {**RLLIB_PPO_DEFAULTS, **self.ppo}

    @property
    def model_args(self) -> dict:
        return {**MODEL_DEFAULTS, **self.model}

    def resolved(self) -> dict:
        d = super().resolved()
        d["ppo"] = self.ppo_args
        d["model"] = self.model_args
        return d


# ====================================================================================== the env

try:
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv as _RLlibParallelWrapper
except ImportError:  # the module stays importable (config checks, docs) without the extra
    _RLlibParallelWrapper = object

#: per-process count of env copies made (the vector index inside an env runner)
_copies_made = itertools.count()


class VoroflockMultiAgentEnv(_RLlibParallelWrapper):
    """A voroflock ParallelEnv, wrapped for a training mode, as an RLlib ``MultiAgentEnv``.

    ``config`` (RLlib's ``env_config``, an ``EnvContext`` with ``worker_index`` on env runners):
    ``scenario`` (name or path), ``overrides``, ``mode`` (:data:`baselines.training.modes.ENV_MODES`),
    ``filter_penalty``, ``filter_mode``, ``residual_base``, ``residual_guard``, ``seed`` (base env
    seed) and ``envs_per_env_runner``.  The first reset
    uses env seed ``seed + c`` (module docstring), later ones continue the env's generator.
    """

    def __init__(self, config=None) -> None:
        worker = int(getattr(config, "worker_index", 0) or 0)  # EnvContext on env runners; 0 in the driver
        config = dict(config or {})
        env = parallel_env(config.get("scenario", "random"), **dict(config.get("overrides") or {}))
        env = wrap_for_training(env, config.get("mode", "none"), float(config.get("filter_penalty", 1.0)),
                                filter_mode=config.get("filter_mode", "safe"),
                                residual_base=config.get("residual_base", "voronoi:paper"),
                                residual_guard=bool(config.get("residual_guard", False)))
        super().__init__(env)
        per_runner = int(config.get("envs_per_env_runner", 1))
        base_seed = config.get("seed")
        copy_index = max(worker - 1, 0) * per_runner + next(_copies_made) % per_runner
        self._first_seed = None if base_seed is None else int(base_seed) + copy_index
        self._seeded = False

    def reset(self, *, seed=None, options=None):
        if not self._seeded:
            # our own per-copy seed instead of RLlib's (see the class docstring)
            seed = self._first_seed if self._first_seed is not None else seed
            self._seeded = True
        else:
            seed = None
        return super().reset(seed=seed, options=options)


def _env_config(cfg: RLlibTrainConfig) -> dict:
    return {"scenario": cfg.scenario, "overrides": dict(cfg.overrides), "mode": cfg.env_mode,
            "filter_penalty": cfg.filter_penalty, "filter_mode": cfg.filter_mode,
            "residual_base": cfg.residual_base, "residual_guard": cfg.residual_guard, "seed": cfg.seed,
            "envs_per_env_runner": cfg.envs_per_env_runner}


# ====================================================================================== the algorithm


def build_algorithm(cfg: RLlibTrainConfig):
    """The RLlib PPO ``Algorithm`` of ``cfg`` (Ray must be initialised)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    config = (
        PPOConfig()
        .framework("torch", torch_compile_learner=False)
        .environment(VoroflockMultiAgentEnv, env_config=_env_config(cfg), disable_env_checking=True)
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_to_shared, count_steps_by="agent_steps")
        .rl_module(rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={MODULE_ID: RLModuleSpec(model_config=_rllib_model_config(cfg))}))
        .env_runners(num_env_runners=cfg.env_runners, num_envs_per_env_runner=cfg.envs_per_env_runner,
                     num_cpus_per_env_runner=1, rollout_fragment_length="auto")
        .learners(num_learners=0)
        .training(**cfg.ppo_args)
        .debugging(seed=cfg.seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=20)
    )
    algo = config.build_algo()
    if cfg.model_args["log_std_init"] is not None:
        weights = algo.learner_group.get_weights([MODULE_ID])
        if "pi.log_std" not in weights[MODULE_ID]:
            raise ConfigError("model.log_std_init: this RLlib version's PPO module has no free 'pi.log_std'")
        weights[MODULE_ID]["pi.log_std"][...] = float(cfg.model_args["log_std_init"])
        algo.learner_group.set_weights(weights)
        algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group, inference_only=True)
    return algo


def _rllib_model_config(cfg: RLlibTrainConfig) -> dict:
    return {k: v for k, v in cfg.model_args.items() if k != "log_std_init"}


def learner_module(algo):
    """The shared RLModule with the learner's current weights, in this process.

    ``algo.get_module`` is the local env runner's copy, which is synced only before sampling
    (one update behind the learner); evaluation and checkpoints must see the learner's weights.
    """
    module = algo.get_module(MODULE_ID)
    module.set_state(algo.learner_group.get_weights([MODULE_ID])[MODULE_ID])
    return module


def _to_shared(agent_id, episode=None, **kwargs):
    return MODULE_ID


def _save_checkpoint(algo, path: Path) -> Path:
    """``algo.save_to_path`` into a temporary sibling, then renamed over ``path`` (never half a checkpoint)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    old = path.with_name(f".{path.name}.old-{os.getpid()}")
    if path.exists():
        os.replace(path, old)
    os.replace(tmp, path)
    shutil.rmtree(old, ignore_errors=True)
    return path


def _agent_steps(result: dict) -> int:
    runners = result.get("env_runners", {})
    for key in ("num_agent_steps_sampled_lifetime", "num_module_steps_sampled_lifetime"):
        v = runners.get(key)
        if isinstance(v, dict) and v:
            return int(sum(float(x) for x in v.values()))
        if isinstance(v, (int, float)):
            return int(v)
    return int(result.get("num_agent_steps_sampled_lifetime", 0) or 0)


def _versions() -> dict:
    import numpy as np
    import ray
    import torch

    return {"ray": ray.__version__, "torch": torch.__version__, "numpy": np.__version__}


def init_ray(cfg: RLlibTrainConfig) -> bool:
    """Start or join Ray as ``cfg`` says (:func:`baselines.distributed.init_ray`: a cluster gets
    this checkout's code); True if this call did it (and must shut it down)."""
    return start_or_join(address=cfg.address, num_cpus=cfg.num_cpus)


# ====================================================================================== train

_CSV_FIELDS = ("iteration", "timesteps", "env_steps", "time_s", "flock_return_mean", "episode_len_mean",
               "episodes", "eval_success", "eval_return_mean", "eval_collisions", "eval_goal_fraction")


def train(config: RLlibTrainConfig, out_dir) -> Path:
    """Train with RLlib as ``config`` says; every output goes to ``out_dir`` (returned)."""

    cfg = config
    out_dir = prepare_run(cfg, out_dir)
    probe = parallel_env(cfg.scenario, **cfg.overrides)  # the training env's layout and flock size
    evaluation_envs = eval_envs(cfg, probe.layout) if cfg.eval_episodes > 0 else []  # bad scenarios fail before Ray

    started = init_ray(cfg)
    algo = None
    rows: list = []
    history: list = []
    timing = {"eval_s": 0.0}
    interrupted = False
    t0 = time.perf_counter()
    try:
        with quiet_rllib():
            algo = build_algorithm(cfg)
        build_s = time.perf_counter() - t0
        writer = _tensorboard(out_dir)
        bar = _progress(cfg)
        steps, it = 0, 0
        next_eval = cfg.eval_every if cfg.eval_every > 0 else None
        next_ckpt = cfg.checkpoint_every if cfg.checkpoint_every > 0 else None

        def run_eval() -> dict:
            e0 = time.perf_counter()
            policy = RLlibPolicy(learner_module(algo), residual=cfg.mode == "residual",
                                 residual_base=cfg.residual_base, residual_guard=cfg.residual_guard,
                                 torch_threads=cfg.torch_threads)
            m = evaluate_policy(policy, cfg, evaluation_envs)
            timing["eval_s"] += time.perf_counter() - e0
            history.append({"timesteps": steps, **m})
            bar.set_postfix(success=f"{m['success']:.2f}", ret=f"{m['return_mean']:.1f}")
            return m

        try:
            while steps < cfg.total_timesteps:
                result = algo.train()
                it += 1
                bar.update(_agent_steps(result) - steps)
                steps = _agent_steps(result)
                runners = result.get("env_runners", {})
                row = {"iteration": it, "timesteps": steps,
                       "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0) or 0),
                       "time_s": round(time.perf_counter() - t0, 3),
                       # RLlib's episode return is the sum over the flock's vehicles
                       "flock_return_mean": runners.get("episode_return_mean"),
                       "episode_len_mean": runners.get("episode_len_mean"),
                       "episodes": runners.get("num_episodes_lifetime")}
                final = steps >= cfg.total_timesteps
                if evaluation_envs and (final or (next_eval is not None and steps >= next_eval)):
                    m = run_eval()
                    row.update(eval_success=m["success"], eval_return_mean=m["return_mean"],
                               eval_collisions=m["collisions"], eval_goal_fraction=m["goal_fraction"])
                    while next_eval is not None and next_eval <= steps:
                        next_eval += cfg.eval_every
                rows.append(row)
                _write_progress(out_dir / "progress.csv", rows)
                _log_tensorboard(writer, row)
                if next_ckpt is not None and steps >= next_ckpt and not final:
                    _save_checkpoint(algo, out_dir / "checkpoints" / f"step_{steps}")
                    while next_ckpt <= steps:
                        next_ckpt += cfg.checkpoint_every
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            if writer is not None:
                writer.close()
        _save_checkpoint(algo, out_dir / "checkpoint")
        learn_s = time.perf_counter() - t0 - build_s
        summary = {
            "backend": "rllib",
            "scenario": cfg.scenario,
            "mode": cfg.mode,
            "seed": cfg.seed,
            "env_runners": cfg.env_runners,
            "envs_per_env_runner": cfg.envs_per_env_runner,
            "vehicles": len(probe.possible_agents),
            "iterations": it,
            "timesteps": steps,
            "wall_time_s": time.perf_counter() - t0,
            "build_time_s": build_s,
            "learn_time_s": learn_s,
            "eval_time_s": timing["eval_s"],
            "agent_transitions_per_s": steps / max(learn_s, 1e-9),
            "agent_transitions_per_s_excluding_eval": steps / max(learn_s - timing["eval_s"], 1e-9),
            "torch_threads": cfg.torch_threads,
            "ray_address": cfg.address,
            "final_eval": history[-1] if history else None,
            "eval_history": history,
            "interrupted": interrupted,
            "versions": _versions(),
        }
        finish_run(out_dir, summary, f"RLlib PPO ({cfg.mode}) on {cfg.scenario}",
                   f"trained {steps} agent-transitions in {it} iterations, {summary['wall_time_s']:.1f} s "
                   f"(build {build_s:.1f} s): {summary['agent_transitions_per_s']:.0f} agent-transitions/s")
        print(f"outputs: {out_dir} (policy: rllib:{out_dir})")
    finally:
        if algo is not None:
            algo.stop()
        if started:
            import ray

            ray.shutdown()
    if interrupted:
        raise TrainingInterrupted(out_dir)
    return out_dir


def _progress(cfg):
    from tqdm import tqdm

    return tqdm(total=cfg.total_timesteps, desc=f"rllib ppo {cfg.mode}", unit="step", unit_scale=True,
                file=sys.stderr, leave=False, dynamic_ncols=True)


def _write_progress(path: Path, rows: list) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=_CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def _tensorboard(out_dir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is in the train extra; the CSV is always written
        return None
    return SummaryWriter(str(out_dir))


def _log_tensorboard(writer, row: dict) -> None:
    if writer is None:
        return
    for key, value in row.items():
        if key not in ("iteration", "timesteps") and isinstance(value, (int, float)):
            prefix = "eval/" if key.startswith("eval_") else "rollout/"
            writer.add_scalar(prefix + key.removeprefix("eval_"), value, row["timesteps"])
    writer.flush()
