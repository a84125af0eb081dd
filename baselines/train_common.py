"""What the two training backends share: the config keys, evaluation, the learning curve, the CLI.

``voroflock train CONFIG`` (and ``python baselines/train_common.py CONFIG``) reads the config's
``backend`` key and hands the run to the backend:

* ``backend: sb3`` (the default): stable-baselines3 in this process, :mod:`baselines.train_ppo`;
* ``backend: rllib``: RLlib's PPO on a local Ray or an existing cluster, :mod:`baselines.train_rllib`
  (needs the ``distributed`` extra).

Both use the same training modes (:mod:`baselines.training_modes`), the same seeds (training env
seeds below :data:`TRAIN_SEED_LIMIT`, evaluation episode ``e`` from env seed
``EVAL_SEED_OFFSET + e``), the same evaluation (:func:`evaluate_policy` over the one evaluation
loop of :mod:`baselines.evaluation`) and the same outputs: ``config.yaml`` (the resolved config,
written first), ``progress.csv``, ``learning_curve.png`` and ``train_summary.json``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from voroflock_env.errors import ConfigError, VoroflockError
from voroflock_env.io import atomic_write

__all__ = ["BACKENDS", "TRAIN_MODES", "TRAIN_SEED_LIMIT", "EVAL_SEED_OFFSET", "CommonTrainConfig",
           "read_config_file", "load_train_config", "eval_envs", "evaluate_policy", "learning_curve", "prepare_run", "finish_run",
           "TrainingInterrupted", "main"]

BACKENDS = ("sb3", "rllib")
TRAIN_MODES = ("none", "filter_eval", "filter", "residual")
#: Training env seeds are below this (the benchmark adds it to its seeds).
TRAIN_SEED_LIMIT = 1_000_000
#: Evaluation episode ``e`` is played from env seed ``EVAL_SEED_OFFSET + e``.
EVAL_SEED_OFFSET = 2_000_000


def _fail(source, key, expected, value):
    raise ConfigError(f"{source}: {key}: expected {expected}, got {value!r}")


def check_int(source, key, value, lo):
    """ConfigError unless ``value`` is an integer (not a bool) >= ``lo``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        _fail(source, key, f"an integer >= {lo}", value)


def check_number(source, key, value, lo=0.0):
    """ConfigError unless ``value`` is a finite number >= ``lo``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < lo:
        _fail(source, key, f"a finite number >= {lo:g}", value)


def check_known(source, key, mapping, known):
    """ConfigError naming the keys of ``mapping`` that are not in ``known``."""
    if not isinstance(mapping, dict):
        _fail(source, key, "a mapping", mapping)
    unknown = sorted(set(mapping) - set(known))
    if unknown:
        raise ConfigError(f"{source}: {key}: unknown key(s) {', '.join(map(str, unknown))} "
                          f"(known: {', '.join(known)})")


@dataclass(frozen=True)
class CommonTrainConfig:
    """The keys every training config has (both backends); all optional."""

    backend: str = "sb3"
    """``sb3`` (stable-baselines3, this process) or ``rllib`` (RLlib on Ray)."""
    scenario: str = "random"
    """Training scenario: a built-in name or a YAML path."""
    overrides: dict = field(default_factory=dict)
    """Scenario overrides, nested (``{episode: {max_steps: 200}}``) or dotted keys."""
    total_timesteps: int = 1_000_000
    """Training length in agent-transitions (vehicle-steps)."""
    seed: int = 0
    """Seed of the learner (torch, numpy) and of the env copies (copy c: env seed seed + c)."""
    mode: str = "none"
    """``none`` | ``filter_eval`` | ``filter`` | ``residual`` (see :mod:`baselines.train_ppo`)."""
    filter_penalty: float = 1.0
    """``filter`` mode: reward penalty per unit of filter correction / u_max (per step)."""
    eval_every: int = 100_000
    """Evaluate every this many agent-transitions (and at the end); 0: only at the end."""
    eval_episodes: int = 5
    """Episodes per evaluation scenario (env seeds 2 000 000 + e)."""
    eval_scenarios: list | None = None
    """Evaluation scenarios (same observation layout); null: the training scenario with its overrides."""
    eval_max_steps: int | None = None
    """Step limit of evaluation episodes; null: the scenario's ``episode.max_steps``."""
    torch_threads: int = 1
    """``torch.set_num_threads`` of the learner (one thread was faster than two on the 2-core machine)."""
    checkpoint_every: int = 0
    """Save a checkpoint every this many agent-transitions; 0: never (the final model is always saved)."""

    #: the value of ``backend`` this class accepts (subclasses set it)
    BACKEND = "sb3"

    # ---------------------------------------------------------------- loading
    @classmethod
    def from_dict(cls, data: dict, source: str = "config"):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a mapping of config keys, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(map(str, unknown))} "
                              f"(known: {', '.join(sorted(known))})")
        cfg = cls(**data)
        cfg.validate(source)
        return cfg

    @property
    def env_copies(self) -> int:
        """How many env copies (training env seeds ``seed .. seed + env_copies - 1``)."""
        return 1

    def validate(self, source: str = "config") -> None:
        if self.backend != self.BACKEND:
            _fail(source, "backend", repr(self.BACKEND), self.backend)
        if not isinstance(self.scenario, str) or not self.scenario:
            _fail(source, "scenario", "a scenario name or YAML path", self.scenario)
        if not isinstance(self.overrides, dict):
            _fail(source, "overrides", "a mapping of scenario fields", self.overrides)
        for key, lo in (("total_timesteps", 1), ("seed", 0), ("eval_every", 0), ("eval_episodes", 0),
                        ("torch_threads", 1), ("checkpoint_every", 0)):
            check_int(source, key, getattr(self, key), lo)
        if self.eval_max_steps is not None:
            check_int(source, "eval_max_steps", self.eval_max_steps, 1)
        if self.mode not in TRAIN_MODES:
            _fail(source, "mode", f"one of {', '.join(TRAIN_MODES)}", self.mode)
        check_number(source, "filter_penalty", self.filter_penalty)
        if self.eval_scenarios is not None and (
            not isinstance(self.eval_scenarios, list) or not all(isinstance(s, str) for s in self.eval_scenarios)
        ):
            _fail(source, "eval_scenarios", "a list of scenario names or paths, or null", self.eval_scenarios)
        if self.seed + self.env_copies > TRAIN_SEED_LIMIT:
            _fail(source, "seed", f"seed + env copies <= {TRAIN_SEED_LIMIT} (training env seeds stay below the "
                  "benchmark's)", self.seed)

    # ---------------------------------------------------------------- derived
    @property
    def env_mode(self) -> str:
        """The training-env mode (:data:`baselines.training_modes.ENV_MODES`)."""
        return {"none": "none", "filter_eval": "none", "filter": "filter", "residual": "residual"}[self.mode]

    @property
    def eval_filter(self) -> bool:
        """Whether evaluation episodes run through the safety filter."""
        return self.mode in ("filter", "filter_eval")

    def resolved(self) -> dict:
        """The config with every default filled in (what ``config.yaml`` holds)."""
        d = dataclasses.asdict(self)
        d["eval_scenarios"] = list(self.eval_scenarios) if self.eval_scenarios is not None else [self.scenario]
        return d

    def replace(self, **changes):
        cfg = dataclasses.replace(self, **changes)
        cfg.validate("config")
        return cfg


def read_config_file(path) -> dict:
    """The YAML mapping of a config file (``yaml.safe_load``); ConfigError naming the file."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: malformed YAML ({str(exc).splitlines()[0]})") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of config keys, got {type(data).__name__}")
    return data


def _backend_of(data: dict, source) -> str:
    backend = data.get("backend", "sb3")
    if backend not in BACKENDS:
        _fail(source, "backend", f"one of {', '.join(BACKENDS)}", backend)
    return backend


def load_train_config(path):
    """The config of a training YAML file, as the class its ``backend`` key names
    (:class:`baselines.train_ppo.TrainConfig` or :class:`baselines.train_rllib.RLlibTrainConfig`)."""
    data = read_config_file(path)
    if _backend_of(data, path) == "rllib":
        from baselines.train_rllib import RLlibTrainConfig as cls
    else:
        from baselines.train_ppo import TrainConfig as cls
    return cls.from_dict(data, source=str(path))


# ====================================================================================== evaluation


def eval_envs(cfg: CommonTrainConfig, layout) -> list:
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


def evaluate_policy(policy, cfg: CommonTrainConfig, envs) -> dict:
    """Mean metrics of ``cfg.eval_episodes`` episodes of ``policy`` per evaluation scenario
    (episode ``e`` from env seed ``EVAL_SEED_OFFSET + e``, the same at every evaluation)."""
    from baselines.evaluation import run_episode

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


def learning_curve(path: Path, history: list, title: str) -> None:
    """Evaluation return and success rate against agent-transitions, as a PNG (atomic)."""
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


def prepare_run(cfg: CommonTrainConfig, out_dir) -> Path:
    """Start of a training run: validate ``cfg``, create ``out_dir`` and write the resolved
    ``config.yaml`` into it first (so every output sits beside its config), set torch's threads."""
    import torch
    import yaml

    from voroflock_env.io import write_text_atomic

    cfg.validate("config")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "config.yaml", yaml.safe_dump(cfg.resolved(), sort_keys=False))
    torch.set_num_threads(cfg.torch_threads)
    return out_dir


def finish_run(out_dir: Path, summary: dict, title: str, headline: str) -> None:
    """End of a training run: ``train_summary.json`` (atomic), the learning curve of
    ``summary["eval_history"]``, and the summary lines on stdout."""
    from voroflock_env.io import write_json_atomic

    history = summary.get("eval_history") or []
    write_json_atomic(Path(out_dir) / "train_summary.json", summary)
    if history:
        learning_curve(Path(out_dir) / "learning_curve.png", history, title)
    print(headline)
    if history:
        h = history[-1]
        print(f"final eval: success {h['success']:.2f}  return {h['return_mean']:.2f}  "
              f"collisions {h['collisions']:.1f}  goal fraction {h['goal_fraction']:.2f}")


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training; the model so far and the summary were saved in ``out_dir``."""

    def __init__(self, out_dir) -> None:
        super().__init__(str(out_dir))
        self.out_dir = out_dir


# ====================================================================================== CLI


def main(argv=None, prog: str = "voroflock train", backend: str | None = None) -> int:
    """``voroflock train CONFIG [--out DIR] [--seed S]``: train with the backend the config names
    (``backend``: the one a backend's own script insists on; another in the file is an error)."""
    from voroflock_env.cli import UsageError, _Parser

    p = _Parser(prog=prog, description="Train one PPO policy shared by all vehicles (sb3 or rllib backend).")
    p.add_argument("config", help="training config YAML (configs/train/*.yaml)")
    p.add_argument("--out", default=None, help="output folder (default runs/BACKEND/CONFIG-seedS)")
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    try:
        args = p.parse_args(argv)
        cfg = load_train_config(args.config)
        if backend is not None and cfg.backend != backend:
            raise UsageError(f"{args.config}: backend: this script trains with {backend!r}, the config says "
                             f"{cfg.backend!r} (use `voroflock train`)")
        if args.seed is not None:
            if args.seed < 0:
                raise UsageError(f"--seed: expected a non-negative integer, got {args.seed}")
            cfg = cfg.replace(seed=args.seed)
        folder = "ppo" if cfg.backend == "sb3" else "rllib"
        out = Path(args.out) if args.out else Path("runs") / folder / f"{Path(args.config).stem}-seed{cfg.seed}"
        if cfg.backend == "rllib":
            from baselines.train_rllib import train
        else:
            from baselines.train_ppo import train
        train(cfg, out)
    except TrainingInterrupted as exc:
        print(f"interrupted: saved the model so far in {exc.out_dir}", file=sys.stderr)
        return 130
    except VoroflockError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="train_common"))
