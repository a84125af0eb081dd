"""The Voronoi policy on arrays: its one step (options and presets: :mod:`voroflock_env.controller.presets`).

:func:`voronoi_step` is the one implementation of the Voronoi policy's step, for one env (E = 1)
and for a batch of copies (``maps``/``groups``, the vector env): the controller's
:func:`~voroflock_env.controller.flock_step` with the options' progress rule and gain, then, for
car-aware options, :func:`voroflock_env.dynamics.car_step.car_aware_targets`, which reuses the
step's W_i, centroids and f.  It sits above both the controller and the dynamics (the car part
is car dynamics), so neither imports upward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controller import ControllerParams, flock_step
from .errors import ConfigError
from .controller.presets import (ADAPTIVE, PRESETS, PROGRESS_STEP_GAIN, YIELD_GAP, Preset, VoronoiOptions,
                                 get_preset, preset_for, resolve_options)

__all__ = ["VoronoiOptions", "Preset", "PRESETS", "ADAPTIVE", "PROGRESS_STEP_GAIN", "YIELD_GAP", "get_preset",
           "preset_for", "resolve_options", "CarState", "VoronoiStep", "voronoi_step", "car_state", "env_step"]


# --------------------------------------------------------------------------- the step


@dataclass(frozen=True)
class CarState:
    """What the car-aware step reads of N cars in waypoint mode.

    Attributes
    ----------
    poses : (N, 3) float array
        Centre x, y (m) and heading (rad).
    speeds, steering : (N,) float arrays
        Signed speed (m/s) and front-wheel angle (rad).
    car : CarParams
        The cars' parameters.
    flowing : bool
        Whether the cars flow (``dynamics.motion: flow``): reachability is then judged by the
        flowing planner.
    """

    poses: np.ndarray
    speeds: np.ndarray
    steering: np.ndarray
    car: object
    flowing: bool = False


@dataclass(frozen=True)
class VoronoiStep:
    """One step of the Voronoi policy for N vehicles.

    Attributes
    ----------
    targets : (N, 2) float array
        p_i(k+1) (m).
    flock : FlockStep
        The controller's step (W_i, centroids, f, stall causes).
    car : CarTargets or None
        The car-aware step's result (cars with ``car_aware`` only).
    params : ControllerParams
        The parameters used (the scenario's with the options' forced fields).
    """

    targets: np.ndarray
    flock: object
    car: object
    params: ControllerParams

    @property
    def actions(self) -> np.ndarray:
        """(N, 2) float64 actions in units of u_max: ``(targets − p) / u_max``.  float64 on
        purpose: the env executes u_max · a, and a float32 action would round the step by ~1e-8
        m, more than ε, so f could rise by a hair (breaking Prop. 4.2)."""
        return (self.targets - self.flock.safe_sets.positions) / self.params.u_max


def voronoi_step(positions, nav, params: ControllerParams, options: VoronoiOptions, *, cars: CarState | None = None,
                 maps=None, groups=None) -> VoronoiStep:
    """The Voronoi policy's step for every vehicle at once.

    Parameters
    ----------
    positions : (N, 2) float array
        Vehicle positions (m).
    nav : NavigationFunction or NavigationStack
        The map's f (a stack with ``maps``: the vector env's E copies).
    params : ControllerParams
        The scenario's controller parameters; ``options`` force their fields on it.
    options : VoronoiOptions
    cars : CarState, optional
        Cars in waypoint mode; with ``options.car_aware`` their targets are the car-aware step's.
    maps, groups : (N,) int arrays, optional
        Each vehicle's map slot and copy (the batched form: vehicles of different copies never
        see each other); None: one env (E = 1).
    """
    params = options.controller_params(params)
    # no validation: with car dynamics two touching cars can be closer than 2r, or a car's centre
    # can stray out of the admissible region; such a car gets an empty safe set and stands still
    # (compute_safe_sets), instead of the whole run stopping with an error
    out = flock_step(positions, nav, params, validate=False, maps=maps, groups=groups)
    if cars is None or not options.car_aware:
        return VoronoiStep(out.next_positions, out, None, params)
    if maps is not None:
        raise ConfigError("voronoi_step: the car-aware step runs one env at a time (maps=None)")
    from .dynamics.car_step import car_aware_targets
    from .dynamics.fleet import braking_room_oracle, safe_set_oracle

    targets = car_aware_targets(out, cars.poses, cars.speeds, cars.steering,
                                safe_set_oracle(out.safe_sets, nav, params), nav, params, cars.car,
                                braking_room=braking_room_oracle(out.safe_sets, params) if cars.flowing else None,
                                yield_gap=options.yield_gap, hold=options.hold, turn=options.turn)
    return VoronoiStep(targets.targets, out, targets, params)


def car_state(env) -> CarState | None:
    """The :class:`CarState` of a voroflock ParallelEnv's cars in waypoint mode; None for
    integrators and actuator-mode cars (the car-aware step needs a position target)."""
    dyn = env.scenario.dynamics
    if dyn.car is None or dyn.action != "waypoint":
        return None
    poses = np.concatenate([env.positions, env.headings[:, None]], axis=1)
    return CarState(poses, env.speeds, env.steering, dyn.car, dyn.motion == "flow")


def env_step(env, options: VoronoiOptions, params: ControllerParams | None = None) -> VoronoiStep:
    """:func:`voronoi_step` in a voroflock ParallelEnv's current state (read through its
    accessors); ``params``: instead of the env's controller parameters."""
    env = getattr(env, "unwrapped", env)
    return voronoi_step(env.positions, env.navigation_function, params or env.controller_params, options,
                        cars=car_state(env) if options.car_aware else None)
