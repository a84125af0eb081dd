"""Train one PPO policy shared by all vehicles (stable-baselines3), CleanRL-style in one file.

    voroflock train configs/train/ppo_families.yaml [--out DIR] [--seed S]

Every vehicle of every env copy is one sub-env of :class:`baselines.training.sb3_vec_env.VoroflockVecEnv`,
so SB3's single ``MlpPolicy`` is shared by all vehicles and ``timesteps`` are agent-transitions.

Modes (``mode`` in the config)
------------------------------
* ``none``: plain PPO on the env; evaluated as it is.
* ``filter_eval``: trained as ``none``, evaluated through :class:`voroflock_env.SafetyFilter`.
* ``filter``: the filter in the loop (each copy wrapped in the filter, reward penalty
  ``filter_penalty · filter_correction / u_max``); evaluated with the filter.
* ``residual``: the policy's action is added to that of the Voronoi preset ``residual_base``
  (``voronoi:paper`` by default; ``voronoi:car``, ``voronoi:car-yield``, ``voronoi:car-queue`` are
  the car-aware steps of waypoint-mode cars), its norm clipped to 1; evaluated the same way
  (:class:`baselines.policies.learned.PPOPolicy` reads the saved config).  With
  ``residual_filtered: true`` the sum then goes through the safety filter (``filter_mode``) in
  the loop, with the ``filter_penalty``, and evaluations run through it.

Seeds: SB3 ``seed=`` (torch, numpy, random, the action space) and env copy ``c`` starts from env
seed ``seed + c`` and then continues its own generator: training env seeds stay below 1 000 000
(the benchmark's offset).  Evaluation episode ``e`` uses env seed ``2 000 000 + e`` at every
evaluation, so the learning curve compares the same episodes.  Deterministic given the seed
(one process, ``torch_threads`` threads).

Outputs in DIR: ``config.yaml`` (the resolved config, written first), ``progress.csv`` and a
TensorBoard event file (SB3's logger; ``eval/*`` rows included), ``checkpoints/model_<steps>.zip``,
``model.zip`` (with ``keep_best: true`` the best evaluation's model, and ``final_model.zip`` the
last), ``learning_curve.png`` (evaluation return and success vs timesteps) and
``train_summary.json`` (wall time, timesteps, agent-transitions per second, evaluations,
``best_eval``).  ``eval_with_filter: true`` evaluates through the safety filter whatever the mode.
Evaluation of integrator scenarios steps its episodes together in one vector env
(:func:`baselines.evaluation.episode.run_episodes_vector`: the per-env metrics, exactly);
``eval_in_background: true`` runs it in a worker process on policy snapshots while training
goes on (the same history and best model).
Exit status 2 and one line for a bad config or flag; Ctrl-C saves the model so far (status 130).

Env stepping: for integrator scenarios the copies are one vector env
(:mod:`baselines.training.sb3_vector`, ``vector_env: null`` or ``true``): the same transitions as
the per-copy adapter, bit for bit, with the Voronoi action (residual) and the filter batched
across copies; cars keep the per-copy adapter (:mod:`baselines.training.sb3_vec_env`).
Throughput per mode is measured by ``python benchmarks/vector_speed.py`` (section 3; table in the
docs/vector-env.md).  ``vector_workers: W`` splits the vector env's copies into W
blocks stepped in W worker processes (:class:`baselines.training.sb3_vector.SplitVectorVecEnv`:
the same transitions and model, bit for bit); it pays where cores are free during the rollout
(this 2-core machine, the shipped recipe: +17 % without evaluation, +10 % beside a background
evaluation, which wants the second core too); at each rollout's end the blocks are told to draw
their copies' next maps while PPO updates (``SplitVectorVecEnv.prepare_maps``: the same maps and
transitions, drawn where a core is free instead of at the auto-resets).  Per-copy worker
processes (``subprocess: true``, the per-copy adapter) did not pay on 2 cores: the update keeps
one core busy and the pipes cost more than the overlap.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from voroflock_env.environment import parallel_env
from voroflock_env.errors import ConfigError
from voroflock_env.io import atomic_write

from ..policies.learned import PPOPolicy
from .config import TRAIN_MODES, CommonTrainConfig, check_int, check_known, check_number, read_config_file
from .run import TrainingInterrupted, eval_envs, evaluate_policy, finish_run, prepare_run
from .sb3_vec_env import make_vec_env
from .sb3_vector import SplitVectorVecEnv, make_vector_vec_env

__all__ = ["TrainConfig", "load_config", "train", "TRAIN_MODES"]

#: SB3 PPO arguments a config may set, and their defaults.
PPO_DEFAULTS = {
    "learning_rate": 3e-4,
    "n_steps": 256,
    "batch_size": 256,
    "n_epochs": 5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "clip_range": 0.2,
    "max_grad_norm": 0.5,
    "target_kl": None,
    "policy_kwargs": {"net_arch": [64, 64]},
}
POLICY_KWARGS = ("net_arch", "log_std_init", "ortho_init", "activation_fn")
ACTIVATIONS = ("tanh", "relu")


# ====================================================================================== config


@dataclass(frozen=True)
class TrainConfig(CommonTrainConfig):
    """A stable-baselines3 training run: the keys of :class:`~baselines.training.config.CommonTrainConfig`
    (``backend: sb3``, the default) and these (the YAML file's keys, all optional)."""

    copies: int = 2
    """Env copies stepped together; sub-envs = copies × vehicles."""
    subprocess: bool = False
    """Step each copy in a worker process (see :mod:`baselines.training.sb3_vec_env`)."""
    vector_env: bool | None = None
    """Step the copies as one vector env (:mod:`baselines.training.sb3_vector`: the same
    transitions bit for bit, the Voronoi action and the filter batched across copies); null:
    yes for integrator scenarios, no for cars (per-copy envs, which cars need)."""
    vector_workers: int = 1
    """Split the vector env's copies into this many contiguous blocks, each stepped in its own
    worker process (:class:`baselines.training.sb3_vector.SplitVectorVecEnv`): the same
    transitions, bit for bit, and so the same model; the blocks' Voronoi actions and filters run
    on separate cores, and the blocks draw their next maps during PPO's update.  1: all copies in
    this process."""
    bc_demos: str | None = None
    """Path of a ``voroflock demos`` npz: behaviour-cloning warm start of the policy mean; null: none."""
    bc_epochs: int = 10
    """Passes over the demonstrations (MSE of the mean action, Adam, minibatches of ``batch_size``)."""
    bc_learning_rate: float = 1e-3
    """Adam step size of the behaviour-cloning warm start."""
    eval_in_background: bool = False
    """Run the periodic evaluations in a worker process on a snapshot of the policy, while
    training goes on (RLlib's ``evaluation_parallel_to_training``): the same episodes, metrics
    and ``keep_best`` model as in-line evaluation, bit for bit (the worker uses
    ``torch_threads`` too), off the training loop's clock; results are logged when they arrive.
    Pays where a core is free beside the learner (one-threaded here on two cores)."""
    keep_best: bool = False
    """``model.zip`` is the model of the best evaluation (highest success rate, then highest
    return; the final evaluation included; the earliest on a tie) and ``final_model.zip`` the
    last; false: ``model.zip`` is the last."""
    ppo: dict = field(default_factory=dict)
    """SB3 PPO arguments (``PPO_DEFAULTS`` lists them; ``policy_kwargs``: net_arch, log_std_init,
    ortho_init, activation_fn 'tanh' | 'relu'); ``n_steps`` is per sub-env."""

    BACKEND = "sb3"

    @property
    def env_copies(self) -> int:
        return self.copies

    def validate(self, source: str = "config") -> None:
        check_int(source, "copies", self.copies, 1)
        super().validate(source)
        check_int(source, "bc_epochs", self.bc_epochs, 0)
        if not isinstance(self.subprocess, bool):
            raise ConfigError(f"{source}: subprocess: expected true or false, got {self.subprocess!r}")
        if self.vector_env is not None and not isinstance(self.vector_env, bool):
            raise ConfigError(f"{source}: vector_env: expected true, false or null, got {self.vector_env!r}")
        if self.vector_env and self.subprocess:
            raise ConfigError(f"{source}: vector_env and subprocess: expected at most one of them true "
                              "(the vector env steps every copy in one array program)")
        check_int(source, "vector_workers", self.vector_workers, 1)
        if self.vector_workers > 1 and (self.vector_env is False or self.subprocess):
            raise ConfigError(f"{source}: vector_workers: expected 1 unless the copies step as a vector env "
                              f"(vector_env: true or null, subprocess: false), got {self.vector_workers}")
        if self.vector_workers > self.copies:
            raise ConfigError(f"{source}: vector_workers: expected at most copies = {self.copies}, "
                              f"got {self.vector_workers}")
        check_number(source, "bc_learning_rate", self.bc_learning_rate)
        if not isinstance(self.eval_in_background, bool):
            raise ConfigError(f"{source}: eval_in_background: expected true or false, got {self.eval_in_background!r}")
        if not isinstance(self.keep_best, bool):
            raise ConfigError(f"{source}: keep_best: expected true or false, got {self.keep_best!r}")
        if self.keep_best and (self.eval_episodes == 0 or self.eval_every == 0):
            raise ConfigError(f"{source}: keep_best: expected false without periodic evaluations "
                              f"(eval_every and eval_episodes > 0), got true")
        if self.bc_demos is not None:
            if not isinstance(self.bc_demos, str):
                raise ConfigError(f"{source}: bc_demos: expected a path to a demos .npz or null, got {self.bc_demos!r}")
            if self.mode == "residual":
                raise ConfigError(f"{source}: bc_demos: expected null in residual mode (the demos are Voronoi "
                                  f"actions: the residual target is 0), got {self.bc_demos!r}")
        check_known(source, "ppo", self.ppo, list(PPO_DEFAULTS))
        for key in ("n_steps", "batch_size", "n_epochs"):
            if key in self.ppo:
                check_int(source, f"ppo.{key}", self.ppo[key], 1)
        pk = self.ppo.get("policy_kwargs", {})
        check_known(source, "ppo.policy_kwargs", pk, POLICY_KWARGS)
        if "activation_fn" in pk and pk["activation_fn"] not in ACTIVATIONS:
            raise ConfigError(f"{source}: ppo.policy_kwargs.activation_fn: expected one of {', '.join(ACTIVATIONS)}, "
                              f"got {pk['activation_fn']!r}")

    @property
    def ppo_args(self) -> dict:
        """``PPO_DEFAULTS`` updated with the config's ``ppo`` (policy_kwargs merged too)."""
        out = {**PPO_DEFAULTS, **self.ppo}
        out["policy_kwargs"] = {**PPO_DEFAULTS["policy_kwargs"], **self.ppo.get("policy_kwargs", {})}
        return out

    def resolved(self) -> dict:
        d = super().resolved()
        d["ppo"] = self.ppo_args
        return d


def load_config(path) -> TrainConfig:
    """A :class:`TrainConfig` from a YAML file; unknown keys are errors naming them."""
    return TrainConfig.from_dict(read_config_file(path), source=str(path))


# ====================================================================================== pieces


def _sb3_ppo_kwargs(cfg: TrainConfig) -> dict:
    import torch

    args = cfg.ppo_args
    pk = dict(args.pop("policy_kwargs"))
    if "activation_fn" in pk:
        pk["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pk["activation_fn"]]
    if isinstance(pk.get("net_arch"), dict):
        pk["net_arch"] = {k: list(v) for k, v in pk["net_arch"].items()}
    return {**args, "policy_kwargs": pk}


def evaluate(model, cfg: TrainConfig, envs) -> dict:
    """Mean metrics of ``eval_episodes`` deterministic episodes per evaluation scenario."""
    return evaluate_policy(PPOPolicy(model, deterministic=True, residual=cfg.mode == "residual",
                                     residual_base=cfg.residual_base, residual_guard=cfg.residual_guard,
                                     torch_threads=cfg.torch_threads), cfg, envs)


def behaviour_clone(model, cfg: TrainConfig) -> dict:
    """Fit the policy's mean action to the demonstrations' actions (MSE), before PPO."""
    import torch

    path = Path(cfg.bc_demos)
    if not path.is_file():
        raise ConfigError(f"bc_demos: no such file {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            obs = np.asarray(data["observations"], dtype=np.float32)
            act = np.clip(np.asarray(data["actions"], dtype=np.float32), -1.0, 1.0)
    except (KeyError, ValueError, OSError) as exc:
        raise ConfigError(f"bc_demos: {path}: not a demos npz with observations and actions ({exc})") from exc
    d = model.observation_space.shape[0]
    if obs.ndim != 2 or obs.shape[1] != d or act.shape != (len(obs), 2):
        raise ConfigError(f"bc_demos: {path}: observations of size {obs.shape[1:]} and actions {act.shape[1:]}; "
                          f"the env has observation size {d} and action size 2")
    policy = model.policy
    policy.set_training_mode(True)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.bc_learning_rate)
    rng = np.random.default_rng([cfg.seed, 4242])
    batch = int(cfg.ppo_args["batch_size"])
    obs_t, act_t = torch.as_tensor(obs), torch.as_tensor(act)
    losses = []
    for _ in range(cfg.bc_epochs):
        order = rng.permutation(len(obs))
        total = 0.0
        for k in range(0, len(order), batch):
            idx = torch.as_tensor(order[k:k + batch])
            mean = policy.get_distribution(obs_t[idx]).distribution.mean
            loss = torch.nn.functional.mse_loss(mean, act_t[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / len(obs))
    policy.set_training_mode(False)
    return {"demos": str(path), "transitions": int(len(obs)), "epochs": cfg.bc_epochs, "mse": losses}


def _save_model(model, path: Path) -> Path:
    return atomic_write(path, lambda tmp: model.save(tmp))


def _better(m: dict, than: dict | None) -> bool:
    """Whether evaluation ``m`` beats ``than`` (success rate first, then mean return)."""
    if than is None:
        return True
    return (m["success"], m["return_mean"]) > (than["success"], than["return_mean"])


def _model_bytes(model) -> bytes:
    import io

    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


_WORKER: dict = {}


def _eval_worker_init(cfg: TrainConfig, vector: bool) -> None:
    """Worker of ``eval_in_background``: the evaluation envs, built once per worker."""
    import torch

    torch.set_num_threads(cfg.torch_threads)   # the learner's threads: the same actions, bit for bit
    layout = parallel_env(cfg.scenario, **cfg.overrides).layout
    _WORKER.update(cfg=cfg, envs=eval_envs(cfg, layout, vector=vector))


def _eval_worker_run(snapshot: bytes) -> tuple:
    """(metrics, seconds) of :func:`evaluate` on a model snapshot (``model.save`` bytes)."""
    import io

    from stable_baselines3 import PPO

    t0 = time.perf_counter()
    model = PPO.load(io.BytesIO(snapshot), device="cpu")
    m = evaluate(model, _WORKER["cfg"], _WORKER["envs"])
    return m, time.perf_counter() - t0


class _Evaluations:
    """Periodic evaluations, in line or in a worker process (``eval_in_background``), and what
    follows each: the history, ``eval/*`` log rows, the progress bar, the best model."""

    def __init__(self, cfg: TrainConfig, out_dir: Path, envs, history: list, timing: dict, best: dict,
                 vector: bool) -> None:
        self.cfg, self.out_dir, self.envs = cfg, out_dir, envs
        self.history, self.timing, self.best = history, timing, best
        self.pending: list = []       # (timesteps, snapshot bytes, future), oldest first
        self.pool = None
        if cfg.eval_in_background and cfg.eval_episodes > 0:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            # spawn: a fresh interpreter (torch and numba do not survive a fork reliably)
            self.pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=_eval_worker_init,
                                            initargs=(cfg, vector))

    def submit(self, model, logger, bar) -> None:
        if self.cfg.eval_episodes == 0:
            return
        t = int(model.num_timesteps)
        t0 = time.perf_counter()
        if self.pool is None:
            m = evaluate(model, self.cfg, self.envs)
            self.timing["eval_s"] += time.perf_counter() - t0
            self._record(t, m, lambda: _save_model(model, self.out_dir / "model.zip"), logger, bar)
            return
        snapshot = _model_bytes(model)
        self.pending.append((t, snapshot, self.pool.submit(_eval_worker_run, snapshot)))
        self.timing["eval_s"] += time.perf_counter() - t0
        self.collect(logger, bar, wait=False)

    def collect(self, logger, bar, wait: bool) -> None:
        """Record the finished background evaluations in order (all of them with ``wait``)."""
        t0 = time.perf_counter()
        while self.pending and (wait or self.pending[0][2].done()):
            t, snapshot, fut = self.pending.pop(0)
            m, seconds = fut.result()
            self.timing["eval_worker_s"] = self.timing.get("eval_worker_s", 0.0) + seconds
            self._record(t, m, lambda: atomic_write(self.out_dir / "model.zip",
                                                    lambda tmp: Path(tmp).write_bytes(snapshot)), logger, bar)
        self.timing["eval_s"] += time.perf_counter() - t0

    def _record(self, t: int, m: dict, save_best, logger, bar) -> None:
        self.history.append({"timesteps": t, **m})
        for key, value in m.items():
            if key != "scenarios":
                logger.record(f"eval/{key}", value)
        for name, sm in m.get("scenarios", {}).items():
            for key in ("success", "return_mean", "collisions"):
                logger.record(f"eval/{name}/{key}", sm[key])
        bar.set_postfix(success=f"{m['success']:.2f}", ret=f"{m['return_mean']:.1f}")
        if self.cfg.keep_best and _better(m, self.best.get("eval")):
            self.best["eval"] = {"timesteps": t, **m}
            save_best()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def _make_callback(cfg: TrainConfig, out_dir: Path, evaluations: _Evaluations):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class TrainCallback(BaseCallback):
        """tqdm progress, periodic evaluation (logged as eval/*) and checkpoints."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=cfg.total_timesteps, desc=f"ppo {cfg.mode}", unit="step", unit_scale=True,
                            file=sys.stderr, leave=False, dynamic_ncols=True)
            self.next_eval = cfg.eval_every if cfg.eval_every > 0 else None
            self.next_ckpt = cfg.checkpoint_every if cfg.checkpoint_every > 0 else None

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            t = self.num_timesteps
            if self.next_eval is not None and t >= self.next_eval and t < cfg.total_timesteps:
                self.run_eval()
                while self.next_eval <= t:
                    self.next_eval += cfg.eval_every
            if self.next_ckpt is not None and t >= self.next_ckpt:
                _save_model(self.model, out_dir / "checkpoints" / f"model_{t}.zip")
                while self.next_ckpt <= t:
                    self.next_ckpt += cfg.checkpoint_every
            return True

        def run_eval(self) -> None:
            evaluations.submit(self.model, self.logger, self.bar)

        def finish_evals(self) -> None:
            """Wait for the background evaluations still running and record them."""
            evaluations.collect(self.logger, self.bar, wait=True)

        def _on_rollout_end(self) -> None:
            evaluations.collect(self.logger, self.bar, wait=False)
            # the update leaves a core free: the worker blocks draw their next maps there
            prepare = getattr(self.training_env, "prepare_maps", None)
            if prepare is not None:
                prepare()

        def _on_training_end(self) -> None:
            self.bar.close()

    return TrainCallback()


# ====================================================================================== train


def train(config: TrainConfig, out_dir) -> Path:
    """Train PPO as ``config`` says; every output goes to ``out_dir`` (returned)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    cfg = config
    out_dir = prepare_run(cfg, out_dir)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    probe = parallel_env(cfg.scenario, **cfg.overrides)
    layout, car = probe.layout, probe.scenario.dynamics.model == "car"
    use_vector = (not car and not cfg.subprocess) if cfg.vector_env is None else cfg.vector_env
    if use_vector and car:
        raise ConfigError(f"config: vector_env: true, but {cfg.scenario!r} has car dynamics (pymunk spaces are "
                          "per env): set vector_env: false or null")
    if use_vector and cfg.residual_guard:
        raise ConfigError(f"config: residual_guard: true, but {cfg.scenario!r} would step as a vector env: "
                          "set vector_env: false (the guard runs per copy)")
    if not use_vector and cfg.vector_workers > 1:
        raise ConfigError(f"config: vector_workers: {cfg.vector_workers}, but {cfg.scenario!r} steps per copy "
                          "(car dynamics): expected 1")
    if use_vector and cfg.vector_workers > 1:
        venv = SplitVectorVecEnv(cfg.scenario, copies=cfg.copies, workers=cfg.vector_workers, overrides=cfg.overrides,
                                 mode=cfg.env_mode, filter_penalty=cfg.filter_penalty, filter_mode=cfg.filter_mode,
                                 residual_base=cfg.residual_base)
    elif use_vector:
        venv = make_vector_vec_env(cfg.scenario, copies=cfg.copies, overrides=cfg.overrides, mode=cfg.env_mode,
                                   filter_penalty=cfg.filter_penalty, filter_mode=cfg.filter_mode,
                                   residual_base=cfg.residual_base)
    else:
        venv = make_vec_env(cfg.scenario, copies=cfg.copies, overrides=cfg.overrides, mode=cfg.env_mode,
                            filter_penalty=cfg.filter_penalty, filter_mode=cfg.filter_mode,
                            subprocess=cfg.subprocess, residual_base=cfg.residual_base,
                            residual_guard=cfg.residual_guard)
    evaluations = None
    try:
        evaluation_envs = eval_envs(cfg, layout, vector=use_vector) if cfg.eval_episodes > 0 else []
        model = PPO("MlpPolicy", venv, seed=cfg.seed, device="cpu", verbose=0, **_sb3_ppo_kwargs(cfg))
        model.set_logger(configure(str(out_dir), ["csv", "tensorboard"]))
        bc = behaviour_clone(model, cfg) if cfg.bc_demos else None
        history: list = []
        timing = {"eval_s": 0.0}
        best: dict = {}
        evaluations = _Evaluations(cfg, out_dir, evaluation_envs, history, timing, best, vector=use_vector)
        callback = _make_callback(cfg, out_dir, evaluations)
        interrupted = False
        t0 = time.perf_counter()
        try:
            model.learn(total_timesteps=cfg.total_timesteps, callback=callback, progress_bar=False)
        except KeyboardInterrupt:
            interrupted = True
        learn_s = time.perf_counter() - t0
        eval_in_learn_s = timing["eval_s"]  # the evaluations' share of learn_s (not the final one's)
        if not interrupted and cfg.eval_episodes > 0:
            callback.run_eval()
        callback.finish_evals()   # every evaluation submitted is recorded, also after Ctrl-C
        evaluations.close()
        if not interrupted and cfg.eval_episodes > 0:
            model.logger.record("time/total_timesteps", model.num_timesteps)
            model.logger.dump(model.num_timesteps)
        if cfg.keep_best:
            # model.zip holds the best evaluation's model (saved when it was made); an interrupted
            # run before its first evaluation has none: its model so far
            _save_model(model, out_dir / "final_model.zip")
            if "eval" not in best:
                _save_model(model, out_dir / "model.zip")
        else:
            _save_model(model, out_dir / "model.zip")
        wall = time.perf_counter() - t0
        steps = int(model.num_timesteps)
        train_s = max(learn_s - eval_in_learn_s, 1e-9)
        summary = {
            "scenario": cfg.scenario,
            "mode": cfg.mode,
            "seed": cfg.seed,
            "copies": cfg.copies,
            "vehicles": venv.vehicles,
            "num_envs": venv.num_envs,
            "timesteps": steps,
            "wall_time_s": wall,
            "learn_time_s": learn_s,
            "eval_time_s": timing["eval_s"],     # in background: the learner's share (snapshots, the final wait)
            "eval_in_background": cfg.eval_in_background,
            "eval_worker_time_s": timing.get("eval_worker_s"),
            "agent_transitions_per_s": steps / max(learn_s, 1e-9),
            "agent_transitions_per_s_excluding_eval": steps / train_s,
            "torch_threads": cfg.torch_threads,
            "subprocess": cfg.subprocess,
            "vector_env": bool(use_vector),
            "vector_workers": cfg.vector_workers if use_vector else 1,
            "behaviour_cloning": bc,
            "final_eval": history[-1] if history else None,
            "best_eval": best.get("eval"),  # keep_best: the evaluation whose model is model.zip
            "eval_history": history,
            "interrupted": interrupted,
            "versions": _versions(),
        }
        finish_run(out_dir, summary, f"PPO ({cfg.mode}) on {cfg.scenario}",
                   f"trained {steps} agent-transitions in {wall:.1f} s: "
                   f"{summary['agent_transitions_per_s']:.0f} agent-transitions/s "
                   f"({summary['agent_transitions_per_s_excluding_eval']:.0f}/s without evaluation)")
        if best.get("eval"):
            b = best["eval"]
            print(f"model.zip: the best evaluation, at {b['timesteps']} agent-transitions (success "
                  f"{b['success']:.2f}, return {b['return_mean']:.2f}); final_model.zip: the last")
        print(f"outputs: {out_dir}")
        if interrupted:
            raise TrainingInterrupted(out_dir)
    finally:
        if evaluations is not None:
            evaluations.close()
        venv.close()
    return out_dir


def _versions() -> dict:
    import stable_baselines3
    import torch

    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__, "numpy": np.__version__}
