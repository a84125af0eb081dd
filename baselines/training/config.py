"""The config keys every training backend has, and their checks.

:class:`CommonTrainConfig` is a frozen dataclass loaded from YAML (``yaml.safe_load``,
:func:`read_config_file`); unknown keys are errors naming them.  The backends subclass it:
:class:`baselines.training.sb3.TrainConfig` and :class:`baselines.training.rllib.RLlibTrainConfig`.
Training env seeds stay below :data:`baselines.seeds.BENCHMARK_OFFSET`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from voroflock_env.errors import ConfigError
from voroflock_env.safety import FILTER_MODES

from ..policies.scripted import LEGACY_BASES, residual_base_name
from ..policies.scripted import RESIDUAL_BASES as SCRIPTED_BASES
from ..seeds import check_below_benchmark

__all__ = ["BACKENDS", "TRAIN_MODES", "RESIDUAL_BASES", "CommonTrainConfig", "read_config_file", "check_int",
           "check_number", "check_known"]

BACKENDS = ("sb3", "rllib")
TRAIN_MODES = ("none", "filter_eval", "filter", "residual")
#: What a ``residual`` policy's action is added to (:data:`baselines.policies.scripted.RESIDUAL_BASES`).
RESIDUAL_BASES = tuple(SCRIPTED_BASES)


#: Built-ins whose maps are held out for evaluation (``heldout-<family>``, their car variants too).
HELDOUT_PREFIX = "heldout-"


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
    """``none`` | ``filter_eval`` | ``filter`` | ``residual`` (see :mod:`baselines.training.sb3`)."""
    residual_base: str = "voronoi:paper"
    """``residual`` mode: the scripted policy the action is added to, a Voronoi preset
    ``voronoi:PRESET`` (:data:`RESIDUAL_BASES`; on integrators the car presets are the same as
    ``voronoi:paper``, on cars in waypoint mode the car-aware step, without or with yielding,
    and with holding and turning too).  The names of earlier releases (``voronoi``: the paper's
    step, ``voronoi-car-queue``, ...) are read with a DeprecationWarning."""
    residual_guard: bool = False
    """``residual`` mode: execute the sum only where it descends (f < f(p_i) − ε inside
    W_i ∩ B_{u_max}) and the car reaches it this period, the base's action elsewhere
    (:func:`voroflock_env.safety.descent_guard`); saved with the model and applied when it acts.
    Per-copy envs only (``vector_env: false``)."""
    filter_penalty: float = 1.0
    """``filter`` mode (and ``residual`` with ``residual_filtered``): reward penalty per unit of
    filter correction / u_max (per step)."""
    filter_mode: str = "safe"
    """The safety filter's mode wherever this run uses it (:data:`voroflock_env.safety.FILTER_MODES`):
    in the loop and at evaluation.  ``safe+reachable`` is for cars in waypoint mode (on
    integrators it is ``safe``)."""
    residual_filtered: bool = False
    """``residual`` mode: the combined action (policy's + base's) goes through the safety filter
    (``filter_mode``, with ``filter_penalty``) in the loop too, and evaluations run through it."""
    eval_every: int = 100_000
    """Evaluate every this many agent-transitions (and at the end); 0: only at the end."""
    eval_episodes: int = 5
    """Episodes per evaluation scenario (env seeds 2 000 000 + e)."""
    eval_scenarios: list | None = None
    """Evaluation scenarios (same observation layout); null: the training scenario with its overrides."""
    eval_max_steps: int | None = None
    """Step limit of evaluation episodes; null: the scenario's ``episode.max_steps``."""
    eval_with_filter: bool | None = None
    """Evaluate through the safety filter (``filter_mode``); null: as the mode says (``filter``,
    ``filter_eval`` and a ``residual_filtered`` residual: yes; ``none`` and ``residual``: no).
    A residual meant to run filtered (``ppo+filter``) is best judged through the filter."""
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
        if isinstance(data.get("residual_base"), str) and data["residual_base"] in LEGACY_BASES:
            data = {**data, "residual_base": residual_base_name(data["residual_base"], f"{source}: residual_base")}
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
        if self.scenario.removeprefix("car-").startswith(HELDOUT_PREFIX):
            # the held-out map families are evaluation maps: a policy trained on them has no held-out test
            _fail(source, "scenario", f"a training scenario (the {HELDOUT_PREFIX}* built-ins are for evaluation only)",
                  self.scenario)
        if not isinstance(self.overrides, dict):
            _fail(source, "overrides", "a mapping of scenario fields", self.overrides)
        for key, lo in (("total_timesteps", 1), ("seed", 0), ("eval_every", 0), ("eval_episodes", 0),
                        ("torch_threads", 1), ("checkpoint_every", 0)):
            check_int(source, key, getattr(self, key), lo)
        if self.eval_max_steps is not None:
            check_int(source, "eval_max_steps", self.eval_max_steps, 1)
        if self.eval_with_filter is not None and not isinstance(self.eval_with_filter, bool):
            _fail(source, "eval_with_filter", "true, false or null", self.eval_with_filter)
        if self.mode not in TRAIN_MODES:
            _fail(source, "mode", f"one of {', '.join(TRAIN_MODES)}", self.mode)
        if self.residual_base not in RESIDUAL_BASES:
            _fail(source, "residual_base", f"one of {', '.join(RESIDUAL_BASES)}", self.residual_base)
        check_number(source, "filter_penalty", self.filter_penalty)
        if self.filter_mode not in FILTER_MODES:
            _fail(source, "filter_mode", f"one of {', '.join(FILTER_MODES)}", self.filter_mode)
        if not isinstance(self.residual_filtered, bool):
            _fail(source, "residual_filtered", "true or false", self.residual_filtered)
        if not isinstance(self.residual_guard, bool):
            _fail(source, "residual_guard", "true or false", self.residual_guard)
        if self.residual_guard and self.mode != "residual":
            _fail(source, "residual_guard", "false unless mode is residual", self.residual_guard)
        if self.residual_filtered and self.mode != "residual":
            _fail(source, "residual_filtered", "false unless mode is residual (mode filter already "
                  "trains through the filter)", self.residual_filtered)
        if self.eval_scenarios is not None and (
            not isinstance(self.eval_scenarios, list) or not all(isinstance(s, str) for s in self.eval_scenarios)
        ):
            _fail(source, "eval_scenarios", "a list of scenario names or paths, or null", self.eval_scenarios)
        check_below_benchmark(f"{source}: seed (training env copies seed .. seed + copies - 1)", self.seed,
                              self.env_copies)

    # ---------------------------------------------------------------- derived
    @property
    def env_mode(self) -> str:
        """The training-env mode (:data:`baselines.training.modes.ENV_MODES`)."""
        if self.residual_filtered:
            return "residual+filter"
        return {"none": "none", "filter_eval": "none", "filter": "filter", "residual": "residual"}[self.mode]

    @property
    def eval_filter(self) -> bool:
        """Whether evaluation episodes run through the safety filter."""
        if self.eval_with_filter is not None:
            return self.eval_with_filter
        return self.mode in ("filter", "filter_eval") or self.residual_filtered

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
