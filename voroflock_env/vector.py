"""The vector env: E copies of a scenario stepped as one array program.

voroflock_vector_v0
===================

``vector_env(scenario, num_envs=E)`` makes E independent copies of the
:class:`~voroflock_env.VoroflockEnv` task (each its own random generator, its own map for a
procedural scenario, its own episode clock) and steps them together: integrator motion, contact
resolution, observations (neighbours, range rays), rewards and counters for all E·N vehicles are
single numpy calls over ``(E·N, 2)`` arrays, with no Python loop over copies or vehicles.  The
Voronoi policy (:meth:`VectorEnv.voronoi_actions`) and the safety filter are batched the same
way: one :func:`~voroflock_env.controller.flock_step` call for every vehicle of every copy, with
neighbours that never cross copies and each copy on its own map
(:class:`~voroflock_env.navigation.NavigationStack`).

Equivalence
-----------
Copy ``e`` of ``vector_env(s, E).reset(seed=k)`` is ``parallel_env(s).reset(seed=k + e)``
followed by plain ``reset()`` calls at each episode end: the same observations, rewards,
terminations, infos and positions, bit for bit (``tests/test_vector_env.py`` checks it on
several scenarios, procedural and with non-convex obstacles, with and without the filter).

Arrays
------
``reset(seed=None)`` -> ``obs (E, N, D) float32, infos``;
``step(actions (E, N, 2))`` -> ``obs, rewards (E, N) float64, terminations (E, N) bool,
truncations (E, N) bool, infos``.  ``infos`` is a dict of (E, N) arrays with the ParallelEnv's
keys (:data:`~voroflock_env.environment.INFO_KEYS`, plus ``filter_changed`` and
``filter_correction`` with a filter) and the auto-reset entries below.

Auto-reset (same step)
----------------------
A copy whose episode ended in this step (``terminations | truncations`` true for its vehicles:
the flock gathered, or ``episode.max_steps`` was reached) is reset at once, in the same
``step`` call, from its own generator (a procedural scenario draws a new map).  That step
returns, for it:

* ``obs[e]``: the first observation of the new episode;
* ``infos["final_obs"][e]``: the last observation of the episode that ended
  (``infos["_final_obs"][e]`` True; the other rows are zero);
* ``infos["final_positions"][e]``: its vehicles' last positions, (N, 2) float64 m (zero where
  ``_final_obs`` is False), what ``positions`` showed before the reset replaced them;
* ``rewards[e]``, ``terminations[e]``, ``truncations[e]`` and the per-vehicle info columns: the
  final step's;
* ``infos["episode_return"][e]`` (mean over vehicles of the summed reward) and
  ``infos["episode_length"][e]`` (steps), valid where ``_final_obs`` is True.

This is Gymnasium's and Stable-Baselines3's same-step convention; the next ``step`` acts in the
new episode.  A procedural copy's next map can be drawn ahead, when the caller has idle time
(:meth:`VectorEnv.prepare_next_map`): the reset then uses it, and nothing else changes.

Cars
----
pymunk spaces are per env, so car scenarios are served by :class:`LoopVectorEnv`: the same API
over E ParallelEnvs stepped in a Python loop (``voronoi_actions`` loops too); crashed cars get
zero observations, zero rewards and ``terminations`` True until their copy resets.
"""

from __future__ import annotations

import warnings

import numpy as np
from gymnasium import spaces

from .actions import ActionError, clip_to_unit_disc
from .controller import Terrain, compute_safe_sets, nearest_safe_points
from .dynamics.integrator import WallStack, resolve_moves
from .environment import REWARD_TERMS, VoroflockEnv, _flatten_overrides, _World
from .errors import ConfigError, EnvStateError
from .geometry import SegmentStack
from .navigation import NavigationStack
from .safety import FILTER_MODES, SafetyFilter
from .scenario import Scenario, load_scenario
from .sensing import formation_terms, nearest_neighbours, neighbour_pairs, observation_fields, reward_terms
from .voronoi import VoronoiOptions, env_step, resolve_options, voronoi_step

__all__ = ["vector_env", "VectorEnv", "LoopVectorEnv", "FILTER_INFO_KEYS"]

#: Info keys added by a filter (``filter="safe" | "safe+progress"``).
FILTER_INFO_KEYS = {"filter_changed": bool, "filter_correction": float}


def _voronoi_options(preset, progress, step_gain, dynamics: str) -> VoronoiOptions:
    """The options of ``voronoi_actions(preset)``; the deprecated keywords make a VoronoiOptions."""
    if progress is not None or step_gain is not None:
        if preset is not None:
            raise ConfigError("voronoi_actions: give a preset, or the deprecated progress/step_gain, not both")
        warnings.warn("voronoi_actions(progress=..., step_gain=...) is deprecated: pass a preset "
                      "(e.g. 'progress') or a VoronoiOptions", DeprecationWarning, stacklevel=3)
        return VoronoiOptions(progress=progress, step_gain=step_gain)
    return resolve_options(preset, dynamics)[1]


def vector_env(scenario="paper-fig3", num_envs: int = 8, filter: str | None = None, **overrides):
    """E copies of a scenario as one vector env (see the module docstring).

    Parameters
    ----------
    scenario : str, path or Scenario
        As for :func:`~voroflock_env.parallel_env`.
    num_envs : int
        E >= 1.
    filter : {None, "safe", "safe+progress"}
        Apply the safety filter (:class:`~voroflock_env.SafetyFilter`) to every action, inside
        the step.
    **overrides
        Scenario overrides as for :func:`~voroflock_env.parallel_env` (``max_cycles`` too).

    Returns
    -------
    VectorEnv (integrators) or LoopVectorEnv (cars)
    """
    template = _template(scenario, overrides)
    if template.dynamics.model == "car":
        return LoopVectorEnv(template, num_envs, filter)
    return VectorEnv(template, num_envs, filter)


def _template(scenario, overrides) -> Scenario:
    template = load_scenario(scenario)
    overrides = dict(overrides)
    max_cycles = overrides.pop("max_cycles", None)
    flat = _flatten_overrides(overrides)
    if max_cycles is not None:
        flat["episode.max_steps"] = max_cycles
    return template.with_overrides(flat) if flat else template


def _check_common(num_envs, filter):
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ConfigError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
    if filter is not None and filter not in FILTER_MODES:
        raise ConfigError(f"filter: expected None or one of {', '.join(FILTER_MODES)}, got {filter!r}")


class _Spaces:
    """Spaces and names shared by both vector envs (built once, from a template ParallelEnv)."""

    def _init_spaces(self, probe: VoroflockEnv, num_envs: int, filter) -> None:
        self.num_envs = int(num_envs)
        self.possible_agents = list(probe.possible_agents)
        self.num_agents = len(self.possible_agents)
        self.layout = probe.layout
        self.filter = filter
        self.single_observation_space = probe.observation_spaces[self.possible_agents[0]]
        self.single_action_space = probe.action_spaces[self.possible_agents[0]]
        e, n, dim = self.num_envs, self.num_agents, self.layout.size
        self.observation_space = spaces.Box(
            np.broadcast_to(self.layout.low, (e, n, dim)), np.broadcast_to(self.layout.high, (e, n, dim)),
            dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (e, n, 2), dtype=np.float32)
        self.info_keys = dict(probe._info_keys)
        if filter is not None:
            self.info_keys.update(FILTER_INFO_KEYS)

    def _check_actions(self, actions) -> np.ndarray:
        """(E·N, 2) float64 actions, checked: shape, float dtype, finite (naming copy and vehicle)."""
        a = np.asarray(actions)
        want = (self.num_envs, self.num_agents, 2)
        if a.shape != want:
            raise ActionError(f"step(): actions must have shape {want} (copies, vehicles, 2), got {a.shape}")
        if a.dtype.kind != "f":
            raise ActionError(f"step(): actions must be floats, got dtype {a.dtype}")
        bad = ~np.isfinite(a).all(axis=-1)
        if bad.any():
            e, i = (int(v) for v in np.argwhere(bad)[0])
            raise ActionError(f"step(): copy {e}, {self.possible_agents[i]}: action {a[e, i].tolist()} is not "
                              f"finite ({int(bad.sum())} non-finite actions)")
        return a.reshape(-1, 2).astype(np.float64)


class VectorEnv(_Spaces):
    """E copies of an integrator scenario stepped as one array program (module docstring).

    Build with :func:`vector_env`.  Attributes: ``num_envs`` (E), ``num_agents`` (N),
    ``possible_agents``, ``layout`` (the observation layout), ``single_observation_space``,
    ``single_action_space`` (one vehicle's), ``observation_space`` (E, N, D) and
    ``action_space`` (E, N, 2), ``filter``.
    """

    metadata = {"name": "voroflock_vector_v0", "autoreset_mode": "same-step"}
    render_mode = None  # no rendering: render one copy through its ParallelEnv

    def __init__(self, template: Scenario, num_envs: int, filter: str | None = None) -> None:
        _check_common(num_envs, filter)
        if template.dynamics.model != "integrator":
            raise ConfigError("VectorEnv: integrator dynamics only; vector_env() serves cars with LoopVectorEnv")
        self._template = template
        probe = VoroflockEnv(template)
        self._init_spaces(probe, num_envs, filter)
        e, n = self.num_envs, self.num_agents
        self.params = template.controller_params()
        self._radius = float(template.vehicles.radius)
        self._goal_radius = float(template.episode.goal_radius)
        self._max_steps = int(template.episode.max_steps)
        self._reward = template.reward
        self._groups = np.repeat(np.arange(e), n)
        self._fixed = template.procedural is None
        ang = np.arange(self.layout.rays) * (2 * np.pi / max(self.layout.rays, 1))
        self._ray_dirs = np.stack([np.cos(ang), np.sin(ang)], 1)
        self._rngs = None
        self._prepared: dict[int, _World] = {}  # copy -> its next map, drawn ahead (prepare_next_map)
        self._nav = self._caster = None
        self._closed = False
        self._positions = None
        if self._fixed:
            self._set_fixed_world(probe._world)

    # ---------------------------------------------------------------- maps
    def _set_fixed_world(self, world: _World) -> None:
        e = self.num_envs
        self._nav, self._maps = world.nav, None
        self._walls = world.walls
        self._caster = world.range_sensor
        self._goal = np.broadcast_to(world.goal, (e, 2)).copy()
        self._f_max = np.full(e, world.f_max)
        self._diagonal = np.full(e, world.diagonal)
        self._scenarios = [world.scenario] * e

    def _draw_maps(self, copies) -> None:
        """``copies`` get freshly realised maps from their own generators (procedural
        scenarios), one at a time: each map's tables go into its stack slot and the map object
        is dropped, so a first reset of E copies holds one NavigationFunction at a time, not E.
        The first call (every copy) builds the stacks."""
        casters, walls = [], []
        for k in copies:
            world = self._prepared.pop(k, None)
            if world is None:
                world = _World(self._template.realize(self._rngs[k]))
            if world.params != self.params:
                raise ConfigError(f"VectorEnv: a realised map changed the controller parameters "
                                  f"({world.params} != {self.params})")
            if self._nav is None:
                self._nav = NavigationStack([world.nav] * self.num_envs, slack=1)
                self._maps = self._groups.copy()
                self._goal = np.zeros((self.num_envs, 2))
                self._f_max = np.ones(self.num_envs)
                self._diagonal = np.ones(self.num_envs)
                self._scenarios = [None] * self.num_envs
            else:
                self._nav.set(k, world.nav)
            casters.append(world.range_sensor)
            walls.append(world.walls.caster)
            self._goal[k] = world.goal
            self._f_max[k] = world.f_max
            self._diagonal[k] = world.diagonal
            self._scenarios[k] = world.scenario
        if self._caster is None:
            reach = max(self.params.R, self.params.u_max)
            self._caster = SegmentStack(casters, reach=reach)  # range rays: merged outlines
            self._walls = WallStack(SegmentStack(walls, reach=reach), self._nav)
        else:
            self._caster.replace(list(zip(copies, casters)))
            self._walls.caster.replace(list(zip(copies, walls)))

    def prepare_next_map(self) -> bool:
        """Draw one copy's next map now, from its own generator, for its next reset to use
        (a procedural scenario; the copy with the lowest index that has none drawn yet).

        A copy's generator draws nothing between its reset's start positions and its next reset,
        whose first draw is the map, so drawing the map earlier leaves every map, start, step and
        generator state the same, bit for bit (tested); the cost moves to where the caller has
        idle time (:class:`baselines.training.sb3_vector.SplitVectorVecEnv`'s workers during
        PPO's update).  ``reset(seed=...)`` drops the drawn maps (new generators); ``reset()``
        without a seed uses them (the generators continue).  Holds up to one extra map per copy
        (its navigation grids and outlines, ~2–3 MB for a 24 m map at h = 0.1).

        Returns False, drawing nothing, when every copy has its next map, for a fixed-map
        scenario, and before the first ``reset``.
        """
        if self._fixed or self._rngs is None or self._closed:
            return False
        for k in range(self.num_envs):
            if k not in self._prepared:
                self._prepared[k] = _World(self._template.realize(self._rngs[k]))
                return True
        return False

    # ---------------------------------------------------------------- accessors
    def _require_reset(self):
        if self._positions is None:
            raise EnvStateError("call reset() before reading the vector env's state")

    @property
    def positions(self) -> np.ndarray:
        """(E, N, 2) float64 copy of every vehicle's position (m)."""
        self._require_reset()
        return self._positions.reshape(self.num_envs, self.num_agents, 2).copy()

    @property
    def velocities(self) -> np.ndarray:
        """(E, N, 2) float64 copy of the last displacements (m per step)."""
        self._require_reset()
        return self._velocity.reshape(self.num_envs, self.num_agents, 2).copy()

    @property
    def step_counts(self) -> np.ndarray:
        """(E,) steps taken in each copy's current episode."""
        self._require_reset()
        return self._steps.copy()

    @property
    def goals(self) -> np.ndarray:
        """(E, 2) each copy's goal (m)."""
        self._require_reset()
        return self._goal.copy()

    @property
    def scenarios(self) -> list:
        """Each copy's scenario of the current episode (procedural ones realised)."""
        self._require_reset()
        return list(self._scenarios)

    @property
    def controller_params(self):
        return self.params

    @property
    def template(self) -> Scenario:
        """The scenario every copy is made from (a procedural one unrealised)."""
        return self._template

    @property
    def terrain(self) -> Terrain:
        """The maps as the controller reads them (one NavigationFunction, or a stack with each
        vehicle's slot)."""
        self._require_reset()
        return Terrain(self._nav, self._maps)

    # ---------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Reset every copy; copy e is seeded with ``seed + e`` (None: fresh entropy, or the
        generators continue).  Returns ``(obs (E, N, D), infos)``."""
        if self._closed:
            raise EnvStateError("reset() after close(): the vector env was closed; make a new one")
        e, n = self.num_envs, self.num_agents
        if seed is not None:
            self._rngs = [np.random.default_rng(int(seed) + k) for k in range(e)]
            self._prepared.clear()  # drawn from the old generators
        elif self._rngs is None:
            self._rngs = [np.random.default_rng() for _ in range(e)]
        self._positions = np.zeros((e * n, 2))
        self._velocity = np.zeros((e * n, 2))
        self._collisions_total = np.zeros(e * n, dtype=np.intp)
        self._reached = np.zeros(e * n, dtype=bool)
        self._steps = np.zeros(e, dtype=np.intp)
        self._return = np.zeros(e * n)
        if not self._fixed:
            self._nav = self._caster = self._walls = None  # rebuilt from the new maps
        self._reset_copies(range(e))
        self._f, grad = Terrain(self._nav, self._maps).value_and_gradient(self._positions)
        pairs = neighbour_pairs(self._positions, self.params.R, self._groups)
        count, _ = formation_terms(e * n, pairs[0], pairs[2], self.params.d)
        obs = self._observe(np.arange(e * n), pairs, grad)
        zero_i = np.zeros(e * n, dtype=np.intp)
        columns = {"collisions": zero_i, "collisions_obstacle": zero_i, "collisions_vehicle": zero_i,
                   "collisions_total": zero_i, "f": self._f, "neighbours": count,
                   "gathered": np.zeros(e * n, dtype=bool), **{f"reward_{t}": np.zeros(e * n) for t in REWARD_TERMS}}
        if self.filter is not None:
            columns.update(filter_changed=np.zeros(e * n, dtype=bool), filter_correction=np.zeros(e * n))
        return obs.reshape(e, n, -1), self._infos(columns)

    def _reset_copies(self, copies) -> None:
        """These copies start a new episode, each from its own generator (a new map first if
        procedural, as the ParallelEnv's reset draws it)."""
        copies = [int(k) for k in copies]
        if not self._fixed:
            self._draw_maps(copies)
        for k in copies:
            rows = slice(k * self.num_agents, (k + 1) * self.num_agents)
            self._positions[rows] = np.asarray(self._scenarios[k].sample_start(self._rngs[k]), dtype=float)
            self._velocity[rows] = 0.0
            self._collisions_total[rows] = 0
            self._reached[rows] = False
            self._return[rows] = 0.0
            self._steps[k] = 0

    def step(self, actions):
        """Step every copy; see the module docstring for the auto-reset rule."""
        if self._closed:
            raise EnvStateError("step() after close(): the vector env was closed; make a new one")
        if self._positions is None:
            raise EnvStateError("step() before reset(): call reset(seed=...) first")
        e, n = self.num_envs, self.num_agents
        params = self.params
        u_max = params.u_max
        a = self._check_actions(actions)
        old = self._positions
        terrain = Terrain(self._nav, self._maps)
        filter_columns = {}
        if self.filter is not None:
            proposals = old + u_max * clip_to_unit_disc(a)
            safe = compute_safe_sets(old, self._nav, params, maps=self._maps, groups=self._groups)
            q, changed, _ = nearest_safe_points(safe, proposals, self._nav, params,
                                                descent=self.filter == "safe+progress")
            correction = np.where(changed, np.linalg.norm(q - proposals, axis=1), 0.0)
            # the SafetyFilter's exact hand-over: a changed action is (q - p) / u_max in float64
            a = np.where(changed[:, None], (q - old) / u_max, a)
            filter_columns = {"filter_changed": changed, "filter_correction": correction}
        a = clip_to_unit_disc(a)
        moves, hit_obstacle, hit_vehicle = resolve_moves(old, u_max * a, self._radius, self._walls,
                                                         maps=self._maps, groups=self._groups)
        self._positions = old + moves
        collided = hit_obstacle + hit_vehicle
        old_f = self._f
        self._velocity = moves
        self._collisions_total = self._collisions_total + collided
        self._steps += 1
        f, grad = terrain.value_and_gradient(self._positions)  # f for rewards and infos, both for obs
        self._f = f
        goal = np.repeat(self._goal, n, axis=0)
        inside = np.linalg.norm(self._positions - goal, axis=1) <= self._goal_radius
        entered = inside & ~self._reached
        self._reached |= inside
        gathered = inside.reshape(e, n).all(axis=1)
        pairs = neighbour_pairs(self._positions, params.R, self._groups)
        count, formation = formation_terms(e * n, pairs[0], pairs[2], params.d)
        terms, reward = reward_terms(self._reward, old_f, f, formation, collided, entered, moves, u_max)
        self._return += reward
        truncated = (self._steps >= self._max_steps) & ~gathered
        obs = self._observe(np.arange(e * n), pairs, grad)
        columns = {"collisions": collided, "collisions_obstacle": hit_obstacle, "collisions_vehicle": hit_vehicle,
                   "collisions_total": self._collisions_total, "f": f, "neighbours": count,
                   "gathered": np.repeat(gathered, n), **{f"reward_{t}": terms[t] for t in REWARD_TERMS},
                   **filter_columns}
        infos = self._infos(columns)
        done = gathered | truncated
        infos["_final_obs"] = done
        infos["final_obs"] = np.zeros((e, n, self.layout.size), dtype=np.float32)
        infos["final_positions"] = np.zeros((e, n, 2))
        infos["episode_return"] = self._return.reshape(e, n).mean(axis=1)
        infos["episode_length"] = self._steps.copy()
        obs = obs.reshape(e, n, -1)
        if done.any():
            finished = np.flatnonzero(done)
            infos["final_obs"][finished] = obs[finished]
            infos["final_positions"][finished] = self._positions.reshape(e, n, 2)[finished]
            self._reset_copies(finished)
            rows = (finished[:, None] * n + np.arange(n)).ravel()
            self._f[rows], grad_rows = Terrain(self._nav, self._maps).value_and_gradient(self._positions[rows], rows)
            sub = neighbour_pairs(self._positions[rows], params.R, self._groups[rows])
            obs[finished] = self._observe(rows, sub, grad_rows).reshape(len(finished), n, -1)
        term = np.repeat(gathered, n).reshape(e, n)
        trunc = np.repeat(truncated, n).reshape(e, n)
        return obs, reward.reshape(e, n), term, trunc, infos

    def _infos(self, columns: dict) -> dict:
        e, n = self.num_envs, self.num_agents
        return {key: np.asarray(columns[key]).astype(kind).reshape(e, n) for key, kind in self.info_keys.items()}

    def _observe(self, rows: np.ndarray, pairs, grad) -> np.ndarray:
        """(len(rows), D) float32 observations of vehicles ``rows`` (whole copies); ``pairs``:
        :func:`~voroflock_env.sensing.neighbour_pairs` of those rows (indices into them), ``grad``
        ∇f at them (f: ``self._f[rows]``)."""
        params = self.params
        p = self._positions[rows]
        env = self._groups[rows]
        lay = self.layout
        fields = observation_fields(p, self._velocity[rows], self._f[rows], grad, self._goal[env], self._f_max[env],
                                    self._diagonal[env], params.u_max)
        rel, mask = nearest_neighbours(p, pairs[0], pairs[1], lay.neighbours, params.R)
        m = lay.rays
        ranges = np.ones((len(rows), m))
        if m > 0:
            # vehicles farther than R from every wall (by the grid's clearance) read 1 on every ray
            near = np.flatnonzero(~(self._walls.clearance(p, None if self._maps is None else self._maps[rows])
                                    > params.R))
            if near.size and self._maps is None:
                ranges[near] = self._caster.cast(p[near], self._ray_dirs, params.R) / params.R
            elif near.size:
                ranges[near] = self._caster.cast(p[near], self._ray_dirs, params.R, self._maps[rows][near]) / params.R
        return lay.pack(len(rows), **fields, neighbours=np.clip(rel, -1, 1), neighbour_mask=mask, ranges=ranges)

    # ---------------------------------------------------------------- the analytic policy, batched
    def voronoi_actions(self, preset=None, copies=None, *, progress: str | None = None,
                        step_gain: float | None = None) -> np.ndarray:
        """(E, N, 2) float64: the Voronoi policy's action of every vehicle of every copy, from
        one :func:`~voroflock_env.voronoi.voronoi_step` call over all copies.

        ``preset``: a :data:`~voroflock_env.voronoi.PRESETS` name or a
        :class:`~voroflock_env.voronoi.VoronoiOptions`; None adapts to the vehicles (as the
        bare ``voronoi`` policy: integrators ``progress``).  ``progress`` / ``step_gain``:
        deprecated, a ``VoronoiOptions(progress=..., step_gain=...)``.  float64 on purpose: a
        float32 action rounds the step by more than ε.

        ``copies``: compute only these copies' actions (the others are zero), e.g. the copies
        an evaluation still records; each copy's actions are the same either way (a vehicle's
        step depends only on its own copy).  ``last_flock_step`` holds the computed rows.
        """
        self._require_reset()
        options = _voronoi_options(preset, progress, step_gain, self._template.dynamics.model)
        e, n = self.num_envs, self.num_agents
        if copies is None:
            step = voronoi_step(self._positions, self._nav, self.params, options, maps=self._maps,
                                groups=self._groups)
            self.last_flock_step = step.flock
            return step.actions.reshape(e, n, 2)
        copies = np.unique(np.asarray(copies, dtype=np.intp))
        if copies.size and (copies[0] < 0 or copies[-1] >= e):
            raise ConfigError(f"voronoi_actions: copies must lie in 0..{e - 1}, got {copies.tolist()}")
        rows = (copies[:, None] * n + np.arange(n)).ravel()
        out = np.zeros((e * n, 2))
        if rows.size:
            step = voronoi_step(self._positions[rows], self._nav, self.params, options,
                                maps=None if self._maps is None else self._maps[rows], groups=self._groups[rows])
            self.last_flock_step = step.flock
            out[rows] = step.actions
        return out.reshape(e, n, 2)

    def close(self) -> None:
        self._closed = True
        self._nav = self._caster = self._walls = None
        self._prepared.clear()


class LoopVectorEnv(_Spaces):
    """The vector-env API over E ParallelEnvs stepped in a Python loop (car scenarios: pymunk
    spaces are per env).  Same arrays, seeding and auto-reset rule as :class:`VectorEnv`."""

    metadata = {"name": "voroflock_vector_v0", "autoreset_mode": "same-step"}

    def __init__(self, template: Scenario, num_envs: int, filter: str | None = None) -> None:
        _check_common(num_envs, filter)
        self._template = template
        self._copies = []
        for _ in range(int(num_envs)):
            env = VoroflockEnv(template)
            self._copies.append(SafetyFilter(env, filter) if filter is not None else env)
        probe = self._copies[0].unwrapped
        self._init_spaces(probe, num_envs, filter)
        self.params = template.controller_params()
        self._started = False
        self._return = np.zeros((self.num_envs, self.num_agents))

    def _gather(self, k, obs, infos, out_obs, columns):
        base = self._copies[k].unwrapped
        for agent, o in obs.items():
            out_obs[k, base._index[agent]] = o
        for agent, info in infos.items():
            i = base._index[agent]
            for key in self.info_keys:
                columns[key][k, i] = info[key]

    def _blank(self):
        e, n = self.num_envs, self.num_agents
        return (np.zeros((e, n, self.layout.size), dtype=np.float32),
                {key: np.zeros((e, n), dtype=kind) for key, kind in self.info_keys.items()})

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, columns = self._blank()
        for k, env in enumerate(self._copies):
            o, i = env.reset(seed=None if seed is None else int(seed) + k, options=options)
            self._gather(k, o, i, obs, columns)
        self._started = True
        self._return[:] = 0.0
        self._steps = np.zeros(self.num_envs, dtype=np.intp)
        return obs, columns

    @property
    def positions(self) -> np.ndarray:
        if not self._started:
            raise EnvStateError("call reset() before reading the vector env's state")
        return np.stack([env.unwrapped.positions for env in self._copies])

    def step(self, actions):
        if not self._started:
            raise EnvStateError("step() before reset(): call reset(seed=...) first")
        a = self._check_actions(actions).reshape(self.num_envs, self.num_agents, 2)
        e, n = self.num_envs, self.num_agents
        obs, columns = self._blank()
        rewards = np.zeros((e, n))
        term = np.ones((e, n), dtype=bool)
        trunc = np.zeros((e, n), dtype=bool)
        final = np.zeros((e, n, self.layout.size), dtype=np.float32)
        final_positions = np.zeros((e, n, 2))
        done = np.zeros(e, dtype=bool)
        for k, env in enumerate(self._copies):
            base = env.unwrapped
            live = list(base.agents)
            o, r, te, tr, info = env.step({agent: a[k, base._index[agent]] for agent in live})
            self._gather(k, o, info, obs, columns)
            for agent in live:
                i = base._index[agent]
                rewards[k, i], term[k, i], trunc[k, i] = r[agent], te[agent], tr[agent]
            self._return[k] += rewards[k]
            self._steps[k] += 1
            if not base.agents:
                done[k] = True
                final[k] = obs[k]
                final_positions[k] = base.positions
                o, _ = env.reset()
                obs[k] = 0.0
                for agent, ob in o.items():
                    obs[k, base._index[agent]] = ob
        columns["_final_obs"] = done
        columns["final_obs"] = final
        columns["final_positions"] = final_positions
        columns["episode_return"] = self._return.mean(axis=1)
        columns["episode_length"] = self._steps.copy()
        self._return[done] = 0.0
        self._steps[done] = 0
        return obs, rewards, term, trunc, columns

    @property
    def template(self) -> Scenario:
        """The scenario every copy is made from."""
        return self._template

    def voronoi_actions(self, preset=None, copies=None, *, progress: str | None = None,
                        step_gain: float | None = None) -> np.ndarray:
        """(E, N, 2): the Voronoi policy's actions, one :func:`~voroflock_env.voronoi.env_step`
        per copy (the car-aware step for the car presets; None adapts: cars ``car-queue``);
        ``preset``, ``copies`` and the deprecated keywords as for :meth:`VectorEnv.voronoi_actions`."""
        options = _voronoi_options(preset, progress, step_gain, self._template.dynamics.model)
        out = np.zeros((self.num_envs, self.num_agents, 2))
        wanted = range(self.num_envs) if copies is None else {int(k) for k in np.asarray(copies).ravel()}
        for k, env in enumerate(self._copies):
            if k in wanted:
                out[k] = env_step(env, options).actions
        return out

    def close(self) -> None:
        for env in self._copies:
            env.close()
