"""Train one PPO policy shared by all vehicles (stable-baselines3), CleanRL-style in one file.

    python baselines/train_ppo.py configs/train/ppo_integrator.yaml [--out DIR] [--seed S]

Every vehicle of every env copy is one sub-env of :class:`baselines.sb3_vec_env.VoroflockVecEnv`,
so SB3's single ``MlpPolicy`` is shared by all vehicles and ``timesteps`` are agent-transitions.

Modes (``mode`` in the config)
------------------------------
* ``none``: plain PPO on the env; evaluated as it is.
* ``filter_eval``: trained as ``none``, evaluated through :class:`voroflock_env.SafetyFilter`.
* ``filter``: the filter in the loop (each copy wrapped in the filter, reward penalty
  ``filter_penalty · filter_correction / u_max``); evaluated with the filter.
* ``residual``: the policy's action is added to the Voronoi policy's (norm clipped to 1);
  evaluated the same way (:class:`baselines.learned.PPOPolicy` reads the saved config).

Seeds: SB3 ``seed=`` (torch, numpy, random, the action space) and env copy ``c`` starts from env
seed ``seed + c`` and then continues its own generator: training env seeds stay below 1 000 000
(the benchmark's offset).  Evaluation episode ``e`` uses env seed ``2 000 000 + e`` at every
evaluation, so the learning curve compares the same episodes.  Deterministic given the seed
(one process, ``torch_threads`` threads).

Outputs in DIR: ``config.yaml`` (the resolved config, written first), ``progress.csv`` and a
TensorBoard event file (SB3's logger; ``eval/*`` rows included), ``checkpoints/model_<steps>.zip``,
``model.zip``, ``learning_curve.png`` (evaluation return and success vs timesteps) and
``train_summary.json`` (wall time, timesteps, agent-transitions per second, evaluations).
Exit status 2 and one line for a bad config or flag; Ctrl-C saves the model so far (status 130).

Throughput (agent-transitions/s, whole ``learn`` loop, ``random`` scenario with 10 vehicles,
n_steps 256, batch 256, 5 epochs, one torch thread; the 2-core development machine while other
jobs ran, so ±20 %):

=========  ========  ========  ==========================
mode       copies 1  copies 2  copies 2, subprocess=True
=========  ========  ========  ==========================
none       4900      5800      4400
filter     1100      1350      1170
residual   725-940   770-830   600 (loaded machine)
=========  ========  ========  ==========================

The PPO update costs about the same per transition in every mode; the filter (safe sets of the
whole flock) and the Voronoi controller dominate their steps.  Worker processes did not pay on
2 cores: the update keeps one core busy and the pipes cost more than the overlap gains.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from voroflock_env.errors import ConfigError, VoroflockError
from voroflock_env.io import atomic_write, write_json_atomic, write_text_atomic

__all__ = ["TrainConfig", "load_config", "train", "main", "TRAIN_MODES", "EVAL_SEED_OFFSET", "TRAIN_SEED_LIMIT"]

TRAIN_MODES = ("none", "filter_eval", "filter", "residual")
#: Training env seeds are below this (the benchmark adds it to its seeds).
TRAIN_SEED_LIMIT = 1_000_000
#: Evaluation episode ``e`` is played from env seed ``EVAL_SEED_OFFSET + e``.
EVAL_SEED_OFFSET = 2_000_000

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
class TrainConfig:
    """Everything a training run depends on (the YAML file's keys, all optional)."""

    scenario: str = "random"
    """Training scenario: a built-in name or a YAML path."""
    overrides: dict = field(default_factory=dict)
    """Scenario overrides, nested (``{episode: {max_steps: 200}}``) or dotted keys."""
    copies: int = 2
    """Env copies stepped together; sub-envs = copies × vehicles."""
    subprocess: bool = False
    """Step each copy in a worker process (see the module docstring of sb3_vec_env)."""
    total_timesteps: int = 1_000_000
    """Training length in agent-transitions (vehicle-steps, SB3's ``num_timesteps``)."""
    seed: int = 0
    """Seed of SB3 (torch, numpy) and of the env copies (copy c: env seed seed + c)."""
    mode: str = "none"
    """``none`` | ``filter_eval`` | ``filter`` | ``residual`` (module docstring)."""
    filter_penalty: float = 1.0
    """``filter`` mode: reward penalty per unit of filter correction / u_max (per step)."""
    bc_demos: str | None = None
    """Path of a ``voroflock demos`` npz: behaviour-cloning warm start of the policy mean; null: none."""
    bc_epochs: int = 10
    """Passes over the demonstrations (MSE of the mean action, Adam, minibatches of ``batch_size``)."""
    bc_learning_rate: float = 1e-3
    """Adam step size of the behaviour-cloning warm start."""
    ppo: dict = field(default_factory=dict)
    """SB3 PPO arguments (``PPO_DEFAULTS`` lists them; ``policy_kwargs``: net_arch, log_std_init,
    ortho_init, activation_fn 'tanh' | 'relu'); ``n_steps`` is per sub-env."""
    eval_every: int = 100_000
    """Evaluate every this many agent-transitions (and at the end); 0: only at the end."""
    eval_episodes: int = 5
    """Episodes per evaluation scenario (env seeds 2 000 000 + e)."""
    eval_scenarios: list | None = None
    """Evaluation scenarios (same observation layout); null: the training scenario with its overrides."""
    eval_max_steps: int | None = None
    """Step limit of evaluation episodes; null: the scenario's ``episode.max_steps``."""
    torch_threads: int = 1
    """``torch.set_num_threads`` (one thread was faster than two on the 2-core machine)."""
    checkpoint_every: int = 0
    """Save ``checkpoints/model_<steps>.zip`` every this many agent-transitions; 0: never."""

    # ---------------------------------------------------------------- loading
    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> "TrainConfig":
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a mapping of config keys, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        cfg = cls(**data)
        cfg.validate(source)
        return cfg

    def validate(self, source: str = "config") -> None:
        def fail(key, expected, value):
            raise ConfigError(f"{source}: {key}: expected {expected}, got {value!r}")

        def integer(key, lo, value=None):
            v = getattr(self, key) if value is None else value
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                fail(key, f"an integer >= {lo}", v)

        if not isinstance(self.scenario, str) or not self.scenario:
            fail("scenario", "a scenario name or YAML path", self.scenario)
        if not isinstance(self.overrides, dict):
            fail("overrides", "a mapping of scenario fields", self.overrides)
        integer("copies", 1)
        integer("total_timesteps", 1)
        integer("seed", 0)
        integer("bc_epochs", 0)
        integer("eval_every", 0)
        integer("eval_episodes", 0)
        integer("torch_threads", 1)
        integer("checkpoint_every", 0)
        if self.eval_max_steps is not None:
            integer("eval_max_steps", 1)
        if not isinstance(self.subprocess, bool):
            fail("subprocess", "true or false", self.subprocess)
        if self.seed + self.copies > TRAIN_SEED_LIMIT:
            fail("seed", f"seed + copies <= {TRAIN_SEED_LIMIT} (training env seeds stay below the benchmark's)", self.seed)
        if self.mode not in TRAIN_MODES:
            fail("mode", f"one of {', '.join(TRAIN_MODES)}", self.mode)
        for key in ("filter_penalty", "bc_learning_rate"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                fail(key, "a finite number >= 0", v)
        if self.bc_demos is not None:
            if not isinstance(self.bc_demos, str):
                fail("bc_demos", "a path to a demos .npz or null", self.bc_demos)
            if self.mode == "residual":
                fail("bc_demos", "null in residual mode (the demos are Voronoi actions: the residual target is 0)",
                     self.bc_demos)
        if self.eval_scenarios is not None and (
            not isinstance(self.eval_scenarios, list) or not all(isinstance(s, str) for s in self.eval_scenarios)
        ):
            fail("eval_scenarios", "a list of scenario names or paths, or null", self.eval_scenarios)
        if not isinstance(self.ppo, dict):
            fail("ppo", "a mapping of SB3 PPO arguments", self.ppo)
        unknown = sorted(set(self.ppo) - set(PPO_DEFAULTS))
        if unknown:
            raise ConfigError(f"{source}: ppo: unknown key(s) {', '.join(unknown)} (known: {', '.join(PPO_DEFAULTS)})")
        for key in ("n_steps", "batch_size", "n_epochs"):
            if key in self.ppo:
                integer(f"ppo.{key}", 1, self.ppo[key])
        pk = self.ppo.get("policy_kwargs", {})
        if not isinstance(pk, dict):
            fail("ppo.policy_kwargs", "a mapping", pk)
        unknown = sorted(set(pk) - set(POLICY_KWARGS))
        if unknown:
            raise ConfigError(f"{source}: ppo.policy_kwargs: unknown key(s) {', '.join(unknown)} "
                              f"(known: {', '.join(POLICY_KWARGS)})")
        if "activation_fn" in pk and pk["activation_fn"] not in ACTIVATIONS:
            fail("ppo.policy_kwargs.activation_fn", f"one of {', '.join(ACTIVATIONS)}", pk["activation_fn"])

    # ---------------------------------------------------------------- derived
    @property
    def ppo_args(self) -> dict:
        """``PPO_DEFAULTS`` updated with the config's ``ppo`` (policy_kwargs merged too)."""
        out = {**PPO_DEFAULTS, **self.ppo}
        out["policy_kwargs"] = {**PPO_DEFAULTS["policy_kwargs"], **self.ppo.get("policy_kwargs", {})}
        return out

    @property
    def env_mode(self) -> str:
        """The VecEnv mode used in training."""
        return {"none": "none", "filter_eval": "none", "filter": "filter", "residual": "residual"}[self.mode]

    @property
    def eval_filter(self) -> bool:
        return self.mode in ("filter", "filter_eval")

    def resolved(self) -> dict:
        """The config with every default filled in (what ``config.yaml`` holds)."""
        d = dataclasses.asdict(self)
        d["ppo"] = self.ppo_args
        d["eval_scenarios"] = list(self.eval_scenarios) if self.eval_scenarios is not None else [self.scenario]
        return d

    def replace(self, **changes) -> "TrainConfig":
        cfg = dataclasses.replace(self, **changes)
        cfg.validate("config")
        return cfg


def load_config(path) -> TrainConfig:
    """A :class:`TrainConfig` from a YAML file; unknown keys are errors naming them."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: malformed YAML ({str(exc).splitlines()[0]})") from exc
    return TrainConfig.from_dict(data, source=str(path))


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


def _eval_envs(cfg: TrainConfig, layout):
    """(name, env) per evaluation scenario, wrapped in the filter where the mode says so."""
    import voroflock_env
    from voroflock_env.scenario import load_scenario

    specs = cfg.eval_scenarios if cfg.eval_scenarios is not None else [cfg.scenario]
    out = []
    for spec in specs:
        if spec == cfg.scenario:
            env = voroflock_env.parallel_env(spec, **cfg.overrides)
        else:
            env = voroflock_env.parallel_env(load_scenario(spec))
        if env.layout != layout:
            raise ConfigError(f"eval_scenarios: {spec!r} has another observation layout than the training "
                              "scenario (neighbours, rays or dynamics differ)")
        if cfg.eval_filter:
            env = voroflock_env.SafetyFilter(env, mode="safe")
        out.append((env.unwrapped.scenario.name, env))
    return out


def evaluate(model, cfg: TrainConfig, envs) -> dict:
    """Mean metrics of ``eval_episodes`` deterministic episodes per evaluation scenario."""
    from baselines.evaluation import run_episode
    from baselines.learned import PPOPolicy

    policy = PPOPolicy(model, deterministic=True, residual=cfg.mode == "residual")
    per = {}
    allm = []
    for name, env in envs:
        ms = []
        for e in range(cfg.eval_episodes):
            res = run_episode(env, policy, EVAL_SEED_OFFSET + e, max_steps=cfg.eval_max_steps)
            ms.append(res.metrics(env))
        per[name] = _means(ms)
        allm.extend(ms)
    out = _means(allm)
    if len(envs) > 1:
        out["scenarios"] = per
    return out


def _means(ms: list) -> dict:
    keys = {"success": "gathered", "return_mean": "return_mean", "collisions": "collisions",
            "goal_fraction": "goal_fraction", "steps": "steps", "interventions": "interventions"}
    if not ms:
        return {k: float("nan") for k in keys}
    return {k: float(np.mean([float(m[src]) for m in ms])) for k, src in keys.items()}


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


def _make_callback(cfg: TrainConfig, out_dir: Path, eval_envs, history: list, timing: dict):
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

        def run_eval(self) -> dict:
            if cfg.eval_episodes == 0:
                return {}
            t0 = time.perf_counter()
            m = evaluate(self.model, cfg, eval_envs)
            timing["eval_s"] += time.perf_counter() - t0
            history.append({"timesteps": int(self.num_timesteps), **m})
            for key, value in m.items():
                if key != "scenarios":
                    self.logger.record(f"eval/{key}", value)
            for name, sm in m.get("scenarios", {}).items():
                for key in ("success", "return_mean", "collisions"):
                    self.logger.record(f"eval/{name}/{key}", sm[key])
            self.bar.set_postfix(success=f"{m['success']:.2f}", ret=f"{m['return_mean']:.1f}")
            return m

        def _on_training_end(self) -> None:
            self.bar.close()

    return TrainCallback()


def _learning_curve(path: Path, history: list, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.4))
    t = [h["timesteps"] for h in history]
    ax1.plot(t, [h["return_mean"] for h in history], marker="o")
    ax1.set_xlabel("agent-transitions")
    ax1.set_ylabel("eval mean return per vehicle")
    ax2.plot(t, [h["success"] for h in history], marker="o", color="tab:green")
    ax2.set_xlabel("agent-transitions")
    ax2.set_ylabel("eval success rate (gathered)")
    ax2.set_ylim(-0.05, 1.05)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)


# ====================================================================================== train


def train(config: TrainConfig, out_dir) -> Path:
    """Train PPO as ``config`` says; every output goes to ``out_dir`` (returned)."""
    import torch
    import yaml
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    from baselines.sb3_vec_env import make_vec_env

    cfg = config
    cfg.validate("config")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "config.yaml", yaml.safe_dump(cfg.resolved(), sort_keys=False))
    torch.set_num_threads(cfg.torch_threads)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)

    venv = make_vec_env(cfg.scenario, copies=cfg.copies, overrides=cfg.overrides, mode=cfg.env_mode,
                        filter_penalty=cfg.filter_penalty, subprocess=cfg.subprocess)
    try:
        if cfg.subprocess:
            from voroflock_env.environment import parallel_env

            layout = parallel_env(cfg.scenario, **cfg.overrides).layout
        else:
            layout = venv.copy_envs[0].unwrapped.layout
        eval_envs = _eval_envs(cfg, layout) if cfg.eval_episodes > 0 else []
        model = PPO("MlpPolicy", venv, seed=cfg.seed, device="cpu", verbose=0, **_sb3_ppo_kwargs(cfg))
        model.set_logger(configure(str(out_dir), ["csv", "tensorboard"]))
        bc = behaviour_clone(model, cfg) if cfg.bc_demos else None
        history: list = []
        timing = {"eval_s": 0.0}
        callback = _make_callback(cfg, out_dir, eval_envs, history, timing)
        interrupted = False
        t0 = time.perf_counter()
        try:
            model.learn(total_timesteps=cfg.total_timesteps, callback=callback, progress_bar=False)
        except KeyboardInterrupt:
            interrupted = True
        learn_s = time.perf_counter() - t0
        if not interrupted and cfg.eval_episodes > 0:
            callback.run_eval()
            model.logger.record("time/total_timesteps", model.num_timesteps)
            model.logger.dump(model.num_timesteps)
        _save_model(model, out_dir / "model.zip")
        wall = time.perf_counter() - t0
        steps = int(model.num_timesteps)
        train_s = max(learn_s - timing["eval_s"], 1e-9)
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
            "eval_time_s": timing["eval_s"],
            "agent_transitions_per_s": steps / max(learn_s, 1e-9),
            "agent_transitions_per_s_excluding_eval": steps / train_s,
            "torch_threads": cfg.torch_threads,
            "subprocess": cfg.subprocess,
            "behaviour_cloning": bc,
            "final_eval": history[-1] if history else None,
            "eval_history": history,
            "interrupted": interrupted,
            "versions": _versions(),
        }
        write_json_atomic(out_dir / "train_summary.json", summary)
        if history:
            _learning_curve(out_dir / "learning_curve.png", history, f"PPO ({cfg.mode}) on {cfg.scenario}")
        print(f"trained {steps} agent-transitions in {wall:.1f} s: "
              f"{summary['agent_transitions_per_s']:.0f} agent-transitions/s "
              f"({summary['agent_transitions_per_s_excluding_eval']:.0f}/s without evaluation)")
        if history:
            h = history[-1]
            print(f"final eval: success {h['success']:.2f}  return {h['return_mean']:.2f}  "
                  f"collisions {h['collisions']:.1f}  goal fraction {h['goal_fraction']:.2f}")
        print(f"outputs: {out_dir}")
        if interrupted:
            raise TrainingInterrupted(out_dir)
    finally:
        venv.close()
    return out_dir


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training; the model so far and the summary were saved in ``out_dir``."""

    def __init__(self, out_dir) -> None:
        super().__init__(str(out_dir))
        self.out_dir = out_dir


def _versions() -> dict:
    import stable_baselines3
    import torch

    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__, "numpy": np.__version__}


# ====================================================================================== CLI


def main(argv=None) -> int:
    from voroflock_env.cli import UsageError, _Parser

    p = _Parser(prog="train_ppo", description="Train one PPO policy shared by all vehicles.")
    p.add_argument("config", help="training config YAML (configs/train/*.yaml)")
    p.add_argument("--out", default=None, help="output folder (default runs/ppo/CONFIG-seedS)")
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    try:
        args = p.parse_args(argv)
        cfg = load_config(args.config)
        if args.seed is not None:
            if args.seed < 0:
                raise UsageError(f"--seed: expected a non-negative integer, got {args.seed}")
            cfg = cfg.replace(seed=args.seed)
        out = Path(args.out) if args.out else Path("runs") / "ppo" / f"{Path(args.config).stem}-seed{cfg.seed}"
        train(cfg, out)
    except TrainingInterrupted as exc:
        print(f"interrupted: saved the model so far in {exc.out_dir}", file=sys.stderr)
        return 130
    except VoroflockError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
