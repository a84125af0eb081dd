"""``voroflock train CONFIG``: the config's ``backend`` key picks the trainer.

* ``backend: sb3`` (the default): stable-baselines3 in this process, :mod:`baselines.training.sb3`;
* ``backend: rllib``: RLlib's PPO on a local Ray or an existing cluster,
  :mod:`baselines.training.rllib` (needs the ``distributed`` extra).

Both use the same training modes (:mod:`baselines.training.modes`), the same seeds
(:mod:`baselines.seeds`), the same evaluation (:func:`baselines.training.run.evaluate_policy`
over the one evaluation loop of :mod:`baselines.evaluation.episode`) and the same outputs:
``config.yaml`` (the resolved config, written first), ``progress.csv``, ``learning_curve.png``
and ``train_summary.json``.
"""

from __future__ import annotations

from pathlib import Path

from .config import BACKENDS, _fail, read_config_file

__all__ = ["load_train_config", "train", "default_out_dir"]


def _backend_of(data: dict, source) -> str:
    backend = data.get("backend", "sb3")
    if backend not in BACKENDS:
        _fail(source, "backend", f"one of {', '.join(BACKENDS)}", backend)
    return backend


def load_train_config(path):
    """The config of a training YAML file, as the class its ``backend`` key names
    (:class:`baselines.training.sb3.TrainConfig` or :class:`baselines.training.rllib.RLlibTrainConfig`);
    the RLlib module is imported only for an rllib config."""
    data = read_config_file(path)
    if _backend_of(data, path) == "rllib":
        from .rllib import RLlibTrainConfig as cls
    else:
        from .sb3 import TrainConfig as cls
    return cls.from_dict(data, source=str(path))


def default_out_dir(config_path, cfg) -> Path:
    """``runs/ppo/CONFIG-seedS`` (sb3) or ``runs/rllib/CONFIG-seedS``."""
    folder = "ppo" if cfg.backend == "sb3" else "rllib"
    return Path("runs") / folder / f"{Path(config_path).stem}-seed{cfg.seed}"


def train(cfg, out_dir) -> Path:
    """Train ``cfg`` (from :func:`load_train_config`) with its backend; the outputs go to ``out_dir``.

    Raises :class:`baselines.training.run.TrainingInterrupted` on Ctrl-C (the model so far saved).
    """
    if cfg.backend == "rllib":
        from .rllib import train as backend_train
    else:
        from .sb3 import train as backend_train
    return backend_train(cfg, out_dir)
