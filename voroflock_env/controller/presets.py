"""The Voronoi policy's options (:class:`VoronoiOptions`) and its named presets (:data:`PRESETS`).

Data only: one table, read by the ``voronoi`` policy of :mod:`baselines`, the learned policies'
residual bases, the vector envs' ``voronoi_actions()`` and the training configs; the step that
runs an option set is :func:`voroflock_env.voronoi.voronoi_step` (above the controller: its car
part lives with the car dynamics).

============  ==========================================================================
preset        options
============  ==========================================================================
paper         problem (3) exactly as in the paper (``progress="paper"``, ``step_gain=1``);
              on cars the heading-blind target (Figs. 3, 4 and 6 are made with it)
progress      the stall-free progress rule with over-relaxation (``progress="descent"``,
              ``step_gain=`` :data:`PROGRESS_STEP_GAIN`): the recommended integrator step
car           the car-aware step: p_i(k+1) among the points the car reaches inside W_i
car-yield     ... and stuck cars yield to downhill neighbours (``yield_gap``)
car-queue     ... and hold (no car closes in on a stuck downhill one) and turn: the
              recommended car step
============  ==========================================================================

The bare name adapts to the vehicles (:data:`ADAPTIVE`): integrators get ``progress``, cars
``car-queue``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import ConfigError
from .params import ControllerParams

__all__ = ["VoronoiOptions", "Preset", "PRESETS", "ADAPTIVE", "PROGRESS_STEP_GAIN", "YIELD_GAP", "get_preset",
           "preset_for", "resolve_options"]

#: The ``progress`` preset's over-relaxation (``ControllerParams.step_gain``): measured on forest,
#: random and the stars maps (benchmarks/progress_rule.py), 1.5 takes 0.65-0.7x the paper's
#: steps with no loss of success; 2 is faster still but at the edge of the coverage iteration's
#: convergence (Lloyd over-relaxed by g converges for g < 2).
PROGRESS_STEP_GAIN = 1.5

#: Step 5's gap (m) of the yielding car presets: a car with no reachable descent yields to
#: downhill neighbours closer than 2r + 2·YIELD_GAP (a tenth of a metre: about the room a car
#: needs to move at all, its 3 cm tracking margin on both sides of a few centimetres of path).
YIELD_GAP = 0.1

_CONTROLLER_KNOBS = ("progress", "step_gain")
#: ControllerParams' own defaults of the knobs a preset may set: the paper's rule.
_PAPER_RULE = {f.name: f.default for f in fields(ControllerParams) if f.name in _CONTROLLER_KNOBS}


@dataclass(frozen=True)
class VoronoiOptions:
    """The options of the Voronoi policy.

    Attributes
    ----------
    progress : {"paper", "descent"} or None
        :attr:`ControllerParams.progress <voroflock_env.controller.ControllerParams.progress>`
        forced on whatever scenario; None keeps the scenario's ``controller.progress``.
    step_gain : float or None
        :attr:`ControllerParams.step_gain <voroflock_env.controller.ControllerParams.step_gain>`
        (its range is ControllerParams'); None keeps the scenario's.
    car_aware : bool
        Cars in waypoint mode: choose p_i(k+1) among the points the car can reach inside W_i
        this period (:func:`~voroflock_env.dynamics.car_step.car_aware_targets`); no effect on
        integrators, where every point of W_i is reachable.
    yield_gap : float
        >= 0 (m); > 0: a car with no reachable descent makes room for downhill neighbours closer
        than ``2r + 2·yield_gap`` (step 5 of the car-aware step).  Needs ``car_aware``.
    hold : bool
        No car closes in on a stuck downhill neighbour within ``2r + 2·yield_gap`` (step 4b).
        Needs ``car_aware`` and ``yield_gap > 0``.
    turn : bool
        A car that reaches no descent turns towards one (step 6).  Needs ``car_aware``.
    """

    progress: str | None = None
    step_gain: float | None = None
    car_aware: bool = False
    yield_gap: float = 0.0
    hold: bool = False
    turn: bool = False

    def __post_init__(self) -> None:
        over = self.controller_overrides()
        if over:
            try:  # the ranges are ControllerParams' (written once, there)
                ControllerParams(**over)
            except ConfigError as exc:
                raise ConfigError(str(exc).replace("controller.", "VoronoiOptions.", 1)) from None
        for name in ("car_aware", "hold", "turn"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ConfigError(f"VoronoiOptions.{name}: expected true or false, got {getattr(self, name)!r}")
        gap = self.yield_gap
        if isinstance(gap, bool) or not isinstance(gap, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(gap)) or gap < 0:
            raise ConfigError(f"VoronoiOptions.yield_gap: expected a finite number >= 0, got {gap!r}")
        if not self.car_aware and (gap > 0 or self.hold or self.turn):
            raise ConfigError("VoronoiOptions: yield_gap, hold and turn are steps of the car-aware step: "
                              "set car_aware=True")
        if self.hold and not gap > 0:
            raise ConfigError("VoronoiOptions.hold: needs yield_gap > 0 (the range it holds within)")

    def controller_overrides(self) -> dict:
        """The ControllerParams fields these options force (``progress``, ``step_gain``)."""
        return {k: getattr(self, k) for k in _CONTROLLER_KNOBS if getattr(self, k) is not None}

    def controller_params(self, params: ControllerParams) -> ControllerParams:
        """``params`` (a scenario's) with the forced fields; ``params`` itself when they agree."""
        over = {k: v for k, v in self.controller_overrides().items() if getattr(params, k) != v}
        return replace(params, **over) if over else params


@dataclass(frozen=True)
class Preset:
    """A named :class:`VoronoiOptions`: ``dynamics`` it suits, and one line on when to use it."""

    name: str
    options: VoronoiOptions
    dynamics: tuple
    use_when: str


#: The presets by name (``voronoi:NAME``).
PRESETS: dict = {p.name: p for p in (
    Preset("paper", VoronoiOptions(**_PAPER_RULE), ("integrator", "car"),
           "reproducing the paper: its problem (3) exactly (Figs. 3, 4, 6); heading-blind on cars"),
    Preset("progress", VoronoiOptions(progress="descent", step_gain=PROGRESS_STEP_GAIN), ("integrator",),
           "integrators (the default there): the stall-free progress rule, about 0.65-0.7x the paper's steps"),
    Preset("car", VoronoiOptions(car_aware=True), ("car",),
           "cars, to study the car-aware target alone (targets each car can reach inside W_i)"),
    Preset("car-yield", VoronoiOptions(car_aware=True, yield_gap=YIELD_GAP), ("car",),
           "cars, to study yielding alone: stuck cars make room for downhill ones"),
    Preset("car-queue", VoronoiOptions(car_aware=True, yield_gap=YIELD_GAP, hold=True, turn=True), ("car",),
           "cars (the default there): car-aware targets, yielding, holding and turning; gathers at narrow mouths"),
)}

#: What the bare ``voronoi`` policy runs, by the scenario's ``dynamics.model``.
ADAPTIVE = {"integrator": "progress", "car": "car-queue"}


def get_preset(name: str, label: str = "voronoi") -> Preset:
    """The preset called ``name``; ConfigError naming ``label`` and the valid presets otherwise."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"{label}: unknown preset {name!r}; expected one of {', '.join(PRESETS)}") from None


def preset_for(dynamics: str) -> Preset:
    """The preset the bare ``voronoi`` policy runs on vehicles of ``dynamics`` (``"integrator"``
    or ``"car"``)."""
    if dynamics not in ADAPTIVE:
        raise ConfigError(f"voronoi: no preset for dynamics {dynamics!r}; expected one of {', '.join(ADAPTIVE)}")
    return PRESETS[ADAPTIVE[dynamics]]


def resolve_options(preset, dynamics: str) -> tuple:
    """``(name, VoronoiOptions)`` for ``preset``: a :data:`PRESETS` name, a :class:`Preset`, a
    :class:`VoronoiOptions` (named ``"custom"``) or None (adapt to ``dynamics``)."""
    if preset is None:
        p = preset_for(dynamics)
        return p.name, p.options
    if isinstance(preset, VoronoiOptions):
        return "custom", preset
    if isinstance(preset, Preset):
        return preset.name, preset.options
    p = get_preset(preset)
    return p.name, p.options
