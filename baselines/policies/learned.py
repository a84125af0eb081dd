"""Learned policies behind the common policy interface (``reset(env, seed)``, ``predict(obs)``).

:class:`PPOPolicy` (stable-baselines3, ``ppo`` / ``ppo:PATH``) and :class:`RLlibPolicy` (an RLlib
checkpoint, ``rllib:PATH``) share :class:`LearnedPolicy`: one network for all vehicles, the
residual and filter options, the observation-size check.

:class:`PPOPolicy` wraps a stable-baselines3 PPO model trained by :mod:`baselines.training.sb3`:
one network shared by all vehicles, so one ``model.predict`` call acts for the whole flock (all
agents' observations batched).  Models trained in ``residual`` mode (their saved
``config.yaml`` says so) add the Voronoi policy's action, as in training.  ``use_filter=True``
passes the actions through :class:`voroflock_env.SafetyFilter`'s ``filter_actions`` before
returning them; to have the filter's interventions counted in the metrics wrap the *env* instead
(the benchmark's ``ppo:PATH+filter``).

:func:`make_ppo_policy` is the registry factory (``factory(seed=..., arg=...)``): ``arg`` is a
shipped model's name (:data:`SHIPPED_PPO`: ``integrator``, ``car``), a model zip or the folder
holding ``model.zip``; without it :class:`AdaptivePPOPolicy` picks the shipped model for the
env's vehicles at every reset.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import numpy as np

from voroflock_env.actions import clip_to_unit_disc
from voroflock_env.errors import ConfigError

from ..distributed import RayUnavailableError
from .base import Policy
from .scripted import residual_actions, residual_base_name, residual_base_policy

__all__ = ["LearnedPolicy", "PPOPolicy", "AdaptivePPOPolicy", "RLlibPolicy", "make_ppo_policy", "make_rllib_policy",
           "torch_threads", "SHIPPED_MODEL", "SHIPPED_CAR_MODEL", "SHIPPED_PPO",
           "SHIPPED_RLLIB", "RLLIB_MODULE_ID", "module_checkpoint_path", "resolve_model_path", "saved_config"]

#: The shipped model (trained with ``configs/train/ppo_families.yaml``: the map-family mix).
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "models" / "ppo_integrator" / "model.zip"
#: The shipped car policy (trained with ``configs/train/ppo_car.yaml``; ``ppo:car``): a guarded
#: residual on ``voronoi:car-queue``.
SHIPPED_CAR_MODEL = Path(__file__).resolve().parents[1] / "models" / "ppo_car" / "model.zip"
#: The shipped PPO models by the vehicles they drive (``ppo:integrator``, ``ppo:car``; bare ``ppo``
#: picks by the scenario's ``dynamics.model``), with the command that retrains each.
SHIPPED_PPO = {
    "integrator": (SHIPPED_MODEL, "voroflock train configs/train/ppo_families.yaml --out baselines/models/ppo_integrator"),
    "car": (SHIPPED_CAR_MODEL, "voroflock train configs/train/ppo_car.yaml --out baselines/models/ppo_car"),
}
#: The shipped RLlib run (trained with ``configs/train/rllib_ppo.yaml``).
SHIPPED_RLLIB = Path(__file__).resolve().parents[1] / "models" / "rllib_integrator"
TRAIN_HINT = ("train it with `voroflock train configs/train/ppo_families.yaml "
              "--out baselines/models/ppo_integrator`")
#: The RLModule every vehicle shares in an RLlib run (:mod:`baselines.training.rllib`).
RLLIB_MODULE_ID = "shared"


def resolve_model_path(path) -> Path:
    """``path`` itself if it is a file, else ``path/model.zip``; a clear error when missing."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.zip"
    if not p.is_file() and p.suffix != ".zip" and p.with_suffix(".zip").is_file():
        p = p.with_suffix(".zip")
    if not p.is_file():
        raise ConfigError(f"PPO model: no such file {p}")
    return p


def saved_config(model_path, folders=None) -> dict:
    """The ``config.yaml`` saved by the training script beside the model (or one folder up, for
    ``checkpoints/model_<steps>.zip``); ``{}`` if there is none.  ``folders``: where to look
    instead (first match wins)."""
    import yaml

    p = Path(model_path)
    for folder in folders if folders is not None else (p.parent, p.parent.parent):
        cfg = folder / "config.yaml"
        if cfg.is_file():
            with open(cfg, encoding="utf-8") as fh:
                data = yaml.safe_load(fh)
            return data if isinstance(data, dict) else {}
    return {}


@contextlib.contextmanager
def torch_threads(n: int):
    """torch's intra-op thread count set to ``n`` inside the block, restored after.  A network's
    outputs depend on it (the matrix kernels split their sums by thread), so a policy that acts
    with a fixed count acts the same on every machine with the same instruction set, whatever its
    core count or the caller's setting.  ~0.15 µs per switch."""
    import torch

    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


class LearnedPolicy(Policy):
    """A network shared by all vehicles as a policy: one batched call acts for the whole flock.

    Subclasses set ``self.obs_shape`` (what the network takes) and implement ``_act(batch)``
    ((n, obs) float32 -> (n, 2) actions).  ``residual`` adds the Voronoi action (norm clipped to
    1; ``residual_base="voronoi-car"``: the car-aware step's action); ``use_filter`` projects the
    actions into the safe sets (:class:`voroflock_env.SafetyFilter`).  The network runs with
    ``torch_threads`` torch threads (default: the saved config's ``torch_threads``, the count its
    training evaluations used, else 1), set around each call and restored after.
    """

    name = "learned"

    def __init__(self, deterministic: bool = True, use_filter: bool = False, residual: bool = False,
                 config: dict | None = None, label: str = "", residual_base: str = "voronoi:paper",
                 torch_threads: int | None = None, residual_guard: bool = False) -> None:
        self.config = dict(config or {})
        threads = self.config.get("torch_threads", 1) if torch_threads is None else torch_threads
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ConfigError(f"{label or 'learned policy'}: torch_threads: expected an integer >= 1, got {threads!r}")
        self.torch_threads = threads
        self.residual = bool(residual)
        self.residual_base = residual_base_name(residual_base, f"{label or 'learned policy'}: residual_base")
        self.residual_guard = bool(residual_guard) and self.residual
        self.deterministic = bool(deterministic)
        self.use_filter = bool(use_filter)
        self.label = label
        self._voronoi = residual_base_policy(self.residual_base) if self.residual else None
        self._filter = None
        self.interventions = 0

    def _act(self, batch: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _forward(self, batch: np.ndarray) -> np.ndarray:
        with torch_threads(self.torch_threads):
            return self._act(batch)

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        base = self.env
        obs_shape = base.observation_space(base.possible_agents[0]).shape
        if tuple(self.obs_shape) != tuple(obs_shape):
            raise ConfigError(
                f"{self.label}: observation size {self.obs_shape[0]} does not match the env's {obs_shape[0]} "
                "(other observation.neighbours / rays or dynamics model)"
            )
        if self._voronoi is not None:
            self._voronoi.reset(env, seed)
        if self.use_filter:
            from voroflock_env.safety import SafetyFilter

            self._filter = SafetyFilter(base)
        if seed is not None and not self.deterministic:
            import torch

            torch.manual_seed(int(seed))  # both libraries sample actions with torch's global generator

    def predict(self, observations: dict) -> dict:
        agents = list(observations)
        if not agents:
            return {}
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        act = np.clip(np.asarray(self._forward(batch), dtype=np.float64).reshape(len(agents), 2), -1.0, 1.0)
        if self._voronoi is not None:
            base = self._voronoi.predict(observations)
            base = np.stack([np.asarray(base[a], dtype=np.float64) for a in agents])
            if self.residual_guard:
                act = residual_actions(self.env, act, base, agents, guard=True, base_policy=self._voronoi)
            else:
                act = clip_to_unit_disc(act + base)
        actions = {a: act[k] for k, a in enumerate(agents)}
        if self._filter is not None:
            actions, changed, _ = self._filter.filter_actions(actions)
            self.interventions += int(np.sum(changed))
        return actions


    def reset_vector(self, venv, seed: int | None = None) -> None:
        """Start episodes in every copy of a vector env (:func:`voroflock_env.vector_env`):
        the observation-size check and torch's seed, as :meth:`reset` does for one env."""
        if tuple(self.obs_shape) != tuple(venv.single_observation_space.shape):
            raise ConfigError(
                f"{self.label}: observation size {self.obs_shape[0]} does not match the vector env's "
                f"{venv.single_observation_space.shape[0]}")
        # a residual's base: venv.voronoi_actions(preset) of the base's preset (on the vector
        # env's integrators the car presets are the Voronoi action of their controller knobs)
        if self.use_filter:
            raise ConfigError(f"{self.label}: use_filter with a vector env: make it with filter='safe' instead")
        if self.residual_guard:
            raise ConfigError(f"{self.label}: residual_guard with a vector env: the guard runs per env "
                              "(evaluate it in ParallelEnvs)")
        if seed is not None and not self.deterministic:
            import torch

            torch.manual_seed(int(seed))

    def predict_vector(self, observations: np.ndarray, venv, copies=None) -> np.ndarray:
        """(E, N, 2) float64 actions for a vector env's (E, N, D) observations: copy ``e`` gets
        what :meth:`predict` returns in a ParallelEnv in copy ``e``'s state.  ``copies``: act
        only for these (the others get zeros).  One network call per copy on purpose: a batch
        of E·N rows may round differently from N rows (the matrix kernels block by batch size),
        and an evaluation must not depend on how many episodes run beside it; the residual's
        Voronoi actions are one batched call."""
        obs = np.asarray(observations, dtype=np.float32)
        e, n = obs.shape[:2]
        act = np.zeros((e, n, 2))
        for k in range(e) if copies is None else copies:
            act[k] = np.clip(np.asarray(self._forward(obs[k]), dtype=np.float64).reshape(n, 2), -1.0, 1.0)
        if self.residual:
            act = clip_to_unit_disc(act + venv.voronoi_actions(self.residual_base.partition(":")[2], copies=copies))
        return act


class PPOPolicy(LearnedPolicy):
    """A trained SB3 PPO model as a policy for every vehicle of a voroflock env.

    Parameters
    ----------
    path : str, Path or a stable_baselines3 model
        A model zip, the folder holding ``model.zip``, or an in-memory model (training-time
        evaluation).
    deterministic : bool
        Act with the mean action (default) or sample from the policy's distribution.
    use_filter : bool
        Project the actions into the safe sets with :class:`voroflock_env.SafetyFilter`.
    residual : bool, optional
        Add the Voronoi action (norm clipped to 1).  Default: what the saved config says.
    residual_base : str, optional
        Which scripted action a residual is added to, a Voronoi preset ``voronoi:PRESET``
        (:data:`baselines.policies.scripted.RESIDUAL_BASES`).  Default: the saved config's
        ``residual_base`` (``voronoi:paper`` for models saved before the key existed; the names
        of earlier releases, :data:`~baselines.policies.scripted.LEGACY_BASES`, are read with a
        DeprecationWarning).
    residual_guard : bool, optional
        Execute the sum only where it descends and the car reaches it, else the base's action
        (:func:`baselines.policies.scripted.residual_actions`).  Default: the saved config's
        ``residual_guard`` (false for models saved before the key existed).
    torch_threads : int, optional
        torch threads for the network (set around each call, restored after).  Default: the
        saved config's ``torch_threads`` (its training evaluations'), else 1 — so a benchmark
        row does not depend on the machine's core count.
    """

    name = "ppo"

    def __init__(self, path, deterministic: bool = True, use_filter: bool = False, residual: bool | None = None,
                 residual_base: str | None = None, torch_threads: int | None = None,
                 residual_guard: bool | None = None) -> None:
        if hasattr(path, "predict") and hasattr(path, "policy"):
            self.model = path
            self.path = None
            cfg = {}
        else:
            from stable_baselines3 import PPO

            self.path = resolve_model_path(path)
            try:
                self.model = PPO.load(str(self.path), device="cpu")
            except Exception as exc:  # a zip that is not an SB3 model
                raise ConfigError(f"PPO model {self.path}: cannot load ({type(exc).__name__}: {exc})") from exc
            cfg = saved_config(self.path)
        residual = bool(cfg.get("mode") == "residual") if residual is None else bool(residual)
        residual_base = str(cfg.get("residual_base", "voronoi:paper")) if residual_base is None else residual_base
        guard = bool(cfg.get("residual_guard", False)) if residual_guard is None else bool(residual_guard)
        super().__init__(deterministic, use_filter, residual, cfg,
                         "PPO model" + ("" if self.path is None else f" {self.path}"), residual_base, torch_threads,
                         guard)
        self.obs_shape = tuple(self.model.observation_space.shape)

    def _act(self, batch: np.ndarray) -> np.ndarray:
        act, _ = self.model.predict(batch, deterministic=self.deterministic)
        return act


class RLlibPolicy(LearnedPolicy):
    """The shared RLModule of an RLlib training run (:mod:`baselines.training.rllib`) as a policy.

    Parameters
    ----------
    path : str, Path or an RLModule
        A training output folder, an algorithm checkpoint (``checkpoint/``,
        ``checkpoints/step_<t>/``), the RLModule folder inside one, or an in-memory module
        (training-time evaluation).  Loading needs ray[rllib] and torch, not a running Ray.
    deterministic, use_filter, residual, residual_base, torch_threads, residual_guard : as for
        :class:`PPOPolicy` (residual, residual_base and residual_guard default to the ``mode`` /
        ``residual_base`` / ``residual_guard`` of the ``config.yaml`` saved by the training run).
    """

    name = "rllib"

    def __init__(self, path, deterministic: bool = True, use_filter: bool = False, residual: bool | None = None,
                 residual_base: str | None = None, torch_threads: int | None = None,
                 residual_guard: bool | None = None) -> None:
        if hasattr(path, "forward_inference"):
            self.module, self.path, cfg = path, None, {}
        else:
            try:
                from ray.rllib.core.rl_module.rl_module import RLModule
            except ImportError:
                raise RayUnavailableError("policy rllib:PATH needs ray[rllib]: install the distributed extra "
                                          "(pip install -c constraints.txt -e .[distributed])") from None
            given = Path(path)
            self.path = module_checkpoint_path(given)
            try:
                with quiet_rllib():
                    self.module = RLModule.from_checkpoint(str(self.path.resolve()))
            except Exception as exc:  # noqa: BLE001  (a folder that is not an RLModule checkpoint)
                raise ConfigError(f"RLlib checkpoint {self.path}: cannot load ({type(exc).__name__}: {exc})") from exc
            cfg = saved_config(given, folders=(given, given.parent, given.parent.parent))
        residual = bool(cfg.get("mode") == "residual") if residual is None else bool(residual)
        residual_base = str(cfg.get("residual_base", "voronoi:paper")) if residual_base is None else residual_base
        guard = bool(cfg.get("residual_guard", False)) if residual_guard is None else bool(residual_guard)
        super().__init__(deterministic, use_filter, residual, cfg,
                         "RLlib module" + ("" if self.path is None else f" {self.path}"), residual_base, torch_threads,
                         guard)
        self.obs_shape = tuple(self.module.observation_space.shape)
        self._dist = self.module.get_inference_action_dist_cls()

    def _act(self, batch: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(batch)})
            dist = self._dist.from_logits(out["action_dist_inputs"])
            if self.deterministic:
                dist = dist.to_deterministic()
            return dist.sample().cpu().numpy()


def module_checkpoint_path(path) -> Path:
    """The folder of the shared RLModule inside an algorithm checkpoint, a training output folder
    (its ``checkpoint/``) or the module folder itself; ConfigError when there is none."""
    p = Path(path)
    for candidate in (p, p / "checkpoint"):
        for sub in (Path("learner_group") / "learner" / "rl_module" / RLLIB_MODULE_ID, Path(".")):
            folder = candidate / sub
            if (folder / "module_state.pkl").is_file() or (folder / "module_state.pt").is_file():
                return folder
    raise ConfigError(f"RLlib checkpoint: no RLModule {RLLIB_MODULE_ID!r} under {p} (expected a training output "
                      "folder, an algorithm checkpoint or an RLModule folder)")


@contextlib.contextmanager
def quiet_rllib():
    """RLlib's warnings about its own internals (deprecations it triggers itself), silenced
    while a module loads or an algorithm is built."""
    loggers = [logging.getLogger(name) for name in ("ray.rllib", "ray._common.deprecation")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _shipped_ppo(name: str) -> PPOPolicy:
    """The shipped PPO model ``name`` (:data:`SHIPPED_PPO`), or a how-to-train error."""
    path, command = SHIPPED_PPO[name]
    if not path.is_file():
        raise ConfigError(f"policy ppo:{name}: no shipped model at {path}; train it with `{command}`, "
                          "or pass a model as ppo:PATH")
    policy = PPOPolicy(path)
    policy.name = f"ppo:{name}"
    return policy


class AdaptivePPOPolicy(Policy):
    """The bare ``ppo`` policy: the shipped model for the env's vehicles (:data:`SHIPPED_PPO`, by
    the scenario's ``dynamics.model``), chosen at every :meth:`reset` and loaded once each."""

    name = "ppo"

    def __init__(self) -> None:
        self._loaded: dict = {}
        self.active = None

    def _pick(self, dynamics: str) -> PPOPolicy:
        if dynamics not in SHIPPED_PPO:
            raise ConfigError(f"policy ppo: no shipped model for dynamics {dynamics!r}; "
                              f"expected one of {', '.join(SHIPPED_PPO)}, or pass ppo:PATH")
        if dynamics not in self._loaded:
            self._loaded[dynamics] = _shipped_ppo(dynamics)
        self.active = self._loaded[dynamics]
        self.name = self.active.name
        return self.active

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        self._pick(self.env.scenario.dynamics.model).reset(env, seed)

    def predict(self, observations: dict) -> dict:
        if self.active is None:
            raise ConfigError("policy ppo: call reset(env) first (the shipped model is chosen by the env)")
        return self.active.predict(observations)

    def reset_vector(self, venv, seed: int | None = None) -> None:
        self._pick(venv.scenario.dynamics.model).reset_vector(venv, seed)

    def predict_vector(self, observations, venv, copies=None):
        return self.active.predict_vector(observations, venv, copies=copies)

    def __getattr__(self, name):  # interventions, last_step, ...: the active model's
        active = self.__dict__.get("active")
        if active is None:
            raise AttributeError(name)
        return getattr(active, name)


def make_ppo_policy(seed: int | None = None, arg: str | None = None):
    """Registry factory of ``ppo``: ``arg`` a shipped model's name (:data:`SHIPPED_PPO`), a model
    zip or its folder; None: :class:`AdaptivePPOPolicy`."""
    if arg is None or str(arg).strip() == "":
        return AdaptivePPOPolicy()
    if arg in SHIPPED_PPO:
        return _shipped_ppo(arg)
    return PPOPolicy(arg)


def make_rllib_policy(seed: int | None = None, arg: str | None = None) -> RLlibPolicy:
    """Registry factory: ``arg`` an RLlib training folder or checkpoint (``rllib:PATH``); default
    the shipped one."""
    if arg is None or str(arg).strip() == "":
        if not SHIPPED_RLLIB.is_dir():
            raise ConfigError(f"policy rllib: no shipped checkpoint at {SHIPPED_RLLIB}; train one with "
                              "`voroflock train configs/train/rllib_ppo.yaml --out DIR` and pass it as rllib:DIR")
        return RLlibPolicy(SHIPPED_RLLIB)
    return RLlibPolicy(arg)
