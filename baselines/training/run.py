"""What every training run does at its start and end, and how it evaluates.

:func:`prepare_run` (the resolved ``config.yaml`` first), :func:`eval_envs` and
:func:`evaluate_policy` (episode ``e`` from env seed ``TRAIN_EVAL_OFFSET + e``, the same at every
evaluation, through the one evaluation loop :func:`baselines.evaluation.episode.run_episode`),
:func:`learning_curve` and :func:`finish_run` (``train_summary.json``, the curve, the summary lines).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from voroflock_env.environment import parallel_env
from voroflock_env.errors import ConfigError
from voroflock_env.io import atomic_write, write_json_atomic, write_text_atomic
from voroflock_env.safety import SafetyFilter
from voroflock_env.vector import VectorEnv, vector_env
from voroflock_env.scenario import load_scenario

from ..evaluation.episode import run_episode, vector_metrics
from ..seeds import TRAIN_EVAL_OFFSET
from .config import CommonTrainConfig

__all__ = ["eval_envs", "evaluate_policy", "learning_curve", "prepare_run", "finish_run", "TrainingInterrupted"]


def eval_envs(cfg: CommonTrainConfig, layout, vector: bool = False) -> list:
    """(name, env) per evaluation scenario, wrapped in the filter where the mode says so.

    ``vector``: integrator scenarios get one vector env of ``cfg.eval_episodes`` copies instead
    (:func:`voroflock_env.vector_env`, filter inside), whose episodes :func:`evaluate_policy`
    plays together — the same episodes and metrics as one ParallelEnv at a time
    (tests/test_sb3.py checks it), in a batched step; car scenarios stay ParallelEnvs.
    """
    specs = cfg.eval_scenarios if cfg.eval_scenarios is not None else [cfg.scenario]
    out = []
    for spec in specs:
        overrides = cfg.overrides if spec == cfg.scenario else {}
        sc = load_scenario(spec)
        if vector and sc.dynamics.model == "integrator":
            env = vector_env(sc, num_envs=cfg.eval_episodes, filter=cfg.filter_mode if cfg.eval_filter else None,
                             **overrides)
            name = env.template.name
        else:
            env = parallel_env(sc, **overrides)
            name = env.unwrapped.scenario.name
        if env.layout != layout:
            raise ConfigError(f"eval_scenarios: {spec!r} has another observation layout than the training "
                              "scenario (neighbours, rays or dynamics differ)")
        if cfg.eval_filter and not isinstance(env, VectorEnv):
            env = SafetyFilter(env, mode=cfg.filter_mode)
        out.append((name, env))
    return out


def evaluate_policy(policy, cfg: CommonTrainConfig, envs) -> dict:
    """Mean metrics of ``cfg.eval_episodes`` episodes of ``policy`` per evaluation scenario
    (episode ``e`` from env seed ``TRAIN_EVAL_OFFSET + e``, the same at every evaluation)."""
    per = {}
    allm = []
    for name, env in envs:
        ms = []
        if isinstance(env, VectorEnv):
            ms = vector_metrics(env, policy, TRAIN_EVAL_OFFSET, max_steps=cfg.eval_max_steps)
        for e in range(0 if isinstance(env, VectorEnv) else cfg.eval_episodes):
            res = run_episode(env, policy, TRAIN_EVAL_OFFSET + e, max_steps=cfg.eval_max_steps)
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

    cfg.validate("config")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "config.yaml", yaml.safe_dump(cfg.resolved(), sort_keys=False))
    torch.set_num_threads(cfg.torch_threads)
    return out_dir


def finish_run(out_dir: Path, summary: dict, title: str, headline: str) -> None:
    """End of a training run: ``train_summary.json`` (atomic), the learning curve of
    ``summary["eval_history"]``, and the summary lines on stdout."""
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
