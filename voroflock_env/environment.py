"""The voroflock ParallelEnv.

voroflock/VoronoiFlock-v1
=========================

``pettingzoo.make("parallel", "voroflock/VoronoiFlock-v1", scenario="forest")`` (and ``"aec"``),
or :func:`parallel_env` / :func:`env` directly.  The id of earlier releases, ``voroflock_v0``,
still makes this env, with a DeprecationWarning.

N vehicles flock to a goal among general (non-convex) polygon obstacles.  The scenario (map,
vehicles, goal, parameters) is data: a built-in name, a YAML file or a
:class:`~voroflock_env.scenario.Scenario`.  Agents ``vehicle_0 … vehicle_{N-1}``, a fixed set
for the whole episode.

Action
------
``Box(-1, 1, (2,), float32)``: the displacement as a fraction of ``controller.u_max`` (its norm
is clipped to 1, overflow-safe).  Integrator dynamics: ``p <- p + u_max * a``.  ``step(actions)``
takes a dict with an action for every agent in ``env.agents``; an unknown agent name, a live
agent without an action (or ``None``), an action that is not 2 floats (ints, bools, complex,
strings) or that is NaN/inf raise :class:`~voroflock_env.actions.ActionError` naming the agent
(rules: :mod:`voroflock_env.actions`); actions of agents no longer live are ignored.  In the AEC
form a done agent's last step takes ``None``.  ``step()`` before ``reset()``, after the episode
ended or after ``close()`` raises :class:`~voroflock_env.errors.EnvStateError`.  The env never lets a vehicle
overlap another vehicle or an obstacle: a move into an obstacle or wall is cut at first
contact, a move into another vehicle is cancelled; either is a *collision event* (counted and
penalised).  The walls a vehicle's centre meets are those of the navigation grid's admissible
region: the obstacles inflated by the vehicle radius plus the grid margin (h/2 to 1.5·√2·h),
so f is finite and the controller valid wherever a vehicle can be.

Observation
-----------
A float32 vector with finite bounds, centred on the vehicle and aligned with the world axes;
the named layout :class:`~voroflock_env.observation.ObservationLayout` (``env.layout``) gives
every field's slice:

=================  =====  ============================================================
field              size   meaning
=================  =====  ============================================================
velocity           2      last displacement / u_max
nav_value          1      f(p) / f_max (navigation function, normalised)
nav_descent        2      unit vector along -∇f
goal_direction     2      unit vector towards the goal
goal_distance      1      distance to the goal / map diagonal
neighbours         2K     relative positions / R of the K nearest vehicles within R
neighbour_mask     K      1 where a neighbour slot is filled
ranges             M      distance / R to the motion obstacle on M evenly spaced rays
=================  =====  ============================================================

K and M come from the scenario's ``observation`` section (defaults 6 and 16).

Reward
------
Per vehicle, the weighted sum of named terms (weights from the scenario's ``reward``
section); the raw terms are in the infos as ``reward_<term>``:

* ``progress``  : f(p_before) − f(p_after) (m): motion towards the goal along the free path;
* ``formation`` : −mean over neighbours within R of ``|distance − d| / d`` (0 without neighbours);
* ``collision`` : −(collision events of the vehicle this step);
* ``goal``      : +1 on the step the vehicle first enters the goal region;
* ``effort``    : −|u|² / u_max².

Episode end
-----------
All vehicles terminate when the flock has gathered (every vehicle within
``episode.goal_radius`` of the goal); all are truncated at ``episode.max_steps``.

Info
----
Per live vehicle, flat numbers with the same keys at ``reset()`` (zeros) and at every step, so
that libraries that build specs from the reset infos (TorchRL) read every step:

====================  =====  ================================================================
key                   type   meaning
====================  =====  ================================================================
collisions            int    collision events this step (= obstacle + vehicle)
collisions_obstacle   int    the move was cut at an obstacle or wall
collisions_vehicle    int    the move was cancelled because of another vehicle
collisions_total      int    events so far this episode
f                     float  navigation function at the vehicle (m)
neighbours            int    vehicles within R
gathered              bool   the whole flock is in the goal region
reward_<term>         float  the raw reward terms: progress, formation, collision, goal, effort
crashed               bool   cars: the car hit an obstacle or wall (it is frozen, and done)
car_contacts          int    cars: car-car contacts this step
manoeuvre             int    cars, waypoint mode: the planned manoeuvre, a code of
                             ``dynamics.car_planner.KIND_NAMES``: 0 none, 1 stay, 2 arc,
                             3 turn-straight, 4 straight-turn, 5 reverse
braked                bool   cars, waypoint mode: no manoeuvre fitted W_i, the car braked
left_safe_set         bool   cars, waypoint mode: the car left its W_i during the period
excursion             float  cars, waypoint mode: how far outside W_i (m)
target_error          float  cars, waypoint mode: final distance to the waypoint (m)
end_speed             float  cars, waypoint mode: the plan's speed at the period's end (m/s):
                             0 unless ``dynamics.motion: flow`` let it end moving
shielded              bool   cars, waypoint mode: the tracker's safety shield stopped the car
                             short of its plan (its stopping arc was about to leave W_i)
====================  =====  ================================================================

:class:`~voroflock_env.SafetyFilter` adds ``filter_changed`` (bool) and ``filter_correction``
(float, m), at reset too.  The key sets are :data:`INFO_KEYS`, :data:`CAR_INFO_KEYS`,
:data:`WAYPOINT_INFO_KEYS`.

State
-----
``state()`` is the whole flock for centralised critics (MAPPO, QMIX-style), a float32 vector in
``state_space`` (fixed size ``2 + N·F``): the goal, then per vehicle (``possible_agents`` order)
``state_fields``: position (map-normalised to [-1, 1]), velocity / u_max, f / f_max, alive;
cars add heading (sin, cos), speed and steering (normalised).

Read-only accessors
-------------------
``positions`` (N, 2) float64 copy in metres, ``velocities``, ``headings``, ``speeds`` and
``steering`` (cars; None for integrators), ``dt``, ``navigation_function``,
``controller_params``, ``scenario`` (the realised scenario of this episode), ``goal``,
``obstacles`` (shapely union), ``step_count``, ``layout``.

Seeding
-------
One ``numpy.random.Generator`` per env, created by ``reset(seed=...)``; the same seed gives the
same rollout bit for bit.  Procedural scenarios (``random``) draw a new map at every reset.
Every agent has its own space objects (seeding one agent's action space leaves the others').
The env pickles and deep-copies at any point; a copy continues the episode like the original.

Vector env
----------
``voroflock_env.vector_env(scenario, num_envs=E)`` steps E copies of this env as one array
program (observations (E, N, D), actions (E, N, 2)); copy e equals this env reset with seed
``seed + e``, bit for bit, auto-resets included (:mod:`voroflock_env.vector`).

Version history
---------------
* v1: the namespaced id ``voroflock/VoronoiFlock-v1``.  Car rollouts differ from the first
  v0 release: the car variants (``car-NAME``) build an 8-connected f (4-connected before; the
  4-connected staircase makes every turn on a bending geodesic climb), and the tracker's safety
  shield (the ``shielded`` info key) stops a car whose stopping arc would leave W_i (a rollout
  changes from the first car-step it fires in: only where cars jam or crowd a gap).
  Integrator rollouts are unchanged.  Added during v0 and part of v1: flat infos
  (``reward_<term>``, ``manoeuvre`` as an int code), ``state()``, action validation, cars'
  ``dynamics.motion: flow`` with the ``end_speed`` info key (default ``stop``).
* v0: first release (``voroflock_v0``; deprecated alias of v1).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseWrapper

from . import ENV_ID, LEGACY_ENV_ID  # the ids (defined where registering needs no env import)
from .actions import ActionError, actions_to_array, clip_to_unit_disc
from .controller import ControllerParams
from .dynamics.integrator import Walls, resolve_moves
from .errors import ConfigError, EnvStateError
from .geometry import SegmentRayCaster
from .observation import ObservationLayout
from .scenario import Scenario, load_scenario
from .sensing import neighbour_terms, observation_fields, reward_terms

__all__ = ["VoroflockEnv", "parallel_env", "env", "raw_env", "ENV_ID", "LEGACY_ENV_ID", "ActionError", "INFO_KEYS",
           "CAR_INFO_KEYS",
           "WAYPOINT_INFO_KEYS", "REWARD_TERMS", "STATE_FIELDS", "CAR_STATE_FIELDS"]

#: The reward terms; each is in the infos as ``reward_<term>``.
REWARD_TERMS = ("progress", "formation", "collision", "goal", "effort")
#: Info keys of every scenario, with their types (the same keys at reset and at every step).
INFO_KEYS = {
    "collisions": int, "collisions_obstacle": int, "collisions_vehicle": int, "collisions_total": int,
    "f": float, "neighbours": int, "gathered": bool, **{f"reward_{t}": float for t in REWARD_TERMS},
}
#: Info keys added by car dynamics (both action modes).
CAR_INFO_KEYS = {"crashed": bool, "car_contacts": int}
#: Info keys added by cars in waypoint mode (``manoeuvre``: a code of
#: :data:`voroflock_env.dynamics.car_planner.KIND_NAMES`).
WAYPOINT_INFO_KEYS = {"manoeuvre": int, "braked": bool, "left_safe_set": bool, "excursion": float,
                      "target_error": float, "end_speed": float, "shielded": bool}
#: Per-vehicle fields of ``state()``, in order (name, size); cars add :data:`CAR_STATE_FIELDS`.
STATE_FIELDS = (("position", 2), ("velocity", 2), ("nav_value", 1), ("alive", 1))
CAR_STATE_FIELDS = (("heading", 2), ("speed", 1), ("steering", 1))


class VoroflockEnv(ParallelEnv):
    """PettingZoo ParallelEnv of the voroflock task; see the module docstring (the env card)."""

    metadata = {
        "name": ENV_ID,
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario="paper-fig3",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        render_overlays: tuple = (),
        **overrides,
    ):
        template = load_scenario(scenario)
        flat = _flatten_overrides(overrides)
        if max_cycles is not None:
            flat["episode.max_steps"] = max_cycles
        if flat:
            template = template.with_overrides(flat)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode: expected one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self._template: Scenario = template
        self.render_mode = render_mode
        self.render_overlays = tuple(render_overlays)
        n = int(template.vehicles.count)
        self.possible_agents = [f"vehicle_{i}" for i in range(n)]
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        car_fields = (("heading", 2, -1.0, 1.0), ("speed", 1, -1.0, 1.0), ("steering", 1, -1.0, 1.0))
        self.layout = ObservationLayout(
            neighbours=int(template.observation.neighbours),
            rays=int(template.observation.rays),
            extra_fields=car_fields if template.dynamics.model == "car" else (),
        )
        # one space object per agent: seeding one agent's space must not re-seed the others'
        self.observation_spaces = {a: spaces.Box(self.layout.low, self.layout.high, dtype=np.float32)
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (2,), dtype=np.float32) for a in self.possible_agents}
        car = template.dynamics.model == "car"
        self.state_fields = STATE_FIELDS + (CAR_STATE_FIELDS if car else ())
        per = sum(size for _, size in self.state_fields)
        low = np.tile(np.concatenate([np.full(size, 0.0 if name in ("nav_value", "alive") else -1.0)
                                      for name, size in self.state_fields]), n)
        self.state_space = spaces.Box(np.concatenate([[-1.0, -1.0], low]).astype(np.float32),
                                      np.ones(2 + per * n, dtype=np.float32), dtype=np.float32)
        self._info_keys = dict(INFO_KEYS)
        if car:
            self._info_keys.update(CAR_INFO_KEYS)
            if template.dynamics.action == "waypoint":
                self._info_keys.update(WAYPOINT_INFO_KEYS)
        self._closed = False
        self._rng: np.random.Generator | None = None
        self._world = None  # built on the first reset
        if template.procedural is None:
            self._world = _World(template)
        self._renderer = None
        self._positions = None
        self._cars = None
        self._step = 0

    # ---------------------------------------------------------------- spaces
    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    # ---------------------------------------------------------------- read-only accessors
    @property
    def positions(self) -> np.ndarray:
        """(N, 2) float64 copy of the vehicles' positions (m)."""
        self._require_reset()
        return self._positions.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(N, 2) float64 copy of the last displacements (m per step)."""
        self._require_reset()
        return self._velocity.copy()

    @property
    def headings(self):
        """(N,) car headings (rad), or None for integrator vehicles (they have none)."""
        self._require_reset()
        return None if self._cars is None else self._cars.headings

    @property
    def speeds(self):
        """(N,) car speeds along the heading (m/s, signed), or None for integrator vehicles."""
        self._require_reset()
        return None if self._cars is None else self._cars.speeds

    @property
    def steering(self):
        """(N,) car front-wheel angles (rad), or None for integrator vehicles."""
        self._require_reset()
        return None if self._cars is None else self._cars.steering

    @property
    def dt(self) -> float:
        """Duration of one env step: the car control period or action hold (s); 1.0 for
        integrators (one update of the paper's discrete-time model)."""
        car = self._template.dynamics.car
        if car is None:
            return 1.0
        return car.control_period if self._template.dynamics.action == "waypoint" else car.action_repeat * car.physics_dt

    @property
    def navigation_function(self):
        """The NavigationFunction of the current map (shared: do not modify)."""
        self._require_reset()
        return self._world.nav

    @property
    def controller_params(self) -> ControllerParams:
        return self._template.controller_params()

    @property
    def scenario(self) -> Scenario:
        """The scenario of the current episode (procedural ones realised)."""
        return self._world.scenario if self._world is not None else self._template

    @property
    def goal(self) -> np.ndarray:
        return np.asarray(self.scenario.map.goal, dtype=float)

    @property
    def obstacles(self):
        """Shapely union of the map's (un-inflated) obstacles."""
        self._require_reset()
        return self._world.obstacle_union

    @property
    def step_count(self) -> int:
        return self._step

    def _require_reset(self):
        if self._positions is None:
            raise EnvStateError("call reset() before reading the env's state")

    def _require_open(self, what: str):
        if self._closed:
            raise EnvStateError(f"{what} after close(): the env was closed; make a new one")

    # ---------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
        self._require_open("reset()")
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        if self._template.procedural is not None:
            self._world = _World(self._template.realize(self._rng))
        w = self._world
        self._positions = np.asarray(w.scenario.sample_start(self._rng), dtype=float).copy()
        n = len(self._positions)
        self._cars = None
        if w.car is not None:
            from .dynamics.fleet import CarFleet  # pymunk only for car scenarios

            # cars start facing the goal (a fresh pymunk Space per reset: same seed, same rollout)
            to_goal = w.goal - self._positions
            headings = np.arctan2(to_goal[:, 1], to_goal[:, 0])
            self._cars = CarFleet(w, self._positions, headings)
        self._velocity = np.zeros((n, 2))
        self._collisions_total = np.zeros(n, dtype=np.intp)
        self._reached = np.zeros(n, dtype=bool)
        self._step = 0
        self.agents = list(self.possible_agents)
        f, grad = w.nav.value_and_gradient(self._positions)  # f for the infos, both for the observation
        self._f = f
        nbr_count, _, rel, mask = neighbour_terms(self._positions, w.params.R, w.params.d, self.layout.neighbours)
        obs = self._observe(rel, mask, grad)
        zero_i = np.zeros(n, dtype=np.intp)
        columns = {"collisions": zero_i, "collisions_obstacle": zero_i, "collisions_vehicle": zero_i,
                   "collisions_total": zero_i, "f": f, "neighbours": nbr_count,
                   "gathered": np.zeros(n, dtype=bool), **{f"reward_{t}": np.zeros(n) for t in REWARD_TERMS}}
        if w.car is not None:
            columns.update(crashed=np.zeros(n, dtype=bool), car_contacts=zero_i)
            if "manoeuvre" in self._info_keys:
                columns.update(manoeuvre=zero_i, braked=np.zeros(n, dtype=bool), left_safe_set=np.zeros(n, dtype=bool),
                               excursion=np.zeros(n), target_error=np.zeros(n), end_speed=np.zeros(n),
                               shielded=np.zeros(n, dtype=bool))
        infos = self._infos(columns)
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict):
        self._require_open("step()")
        if self._positions is None:
            raise EnvStateError("step() before reset(): call reset(seed=...) first")
        if not self.agents:
            raise EnvStateError("step() called on a finished episode: call reset()")
        w = self._world
        n = len(self._positions)
        a, live = actions_to_array(actions, self.possible_agents, self._index, self.agents)
        u_max = w.params.u_max
        old_positions = self._positions
        if w.car is None:
            a = clip_to_unit_disc(a)
            moves, hit_obstacle, hit_vehicle = resolve_moves(old_positions, u_max * a, w.radius, w.walls)
            self._positions = old_positions + moves
            car_info = None
        else:
            car_info = self._cars.step(a, live)
            self._positions = self._cars.positions
            moves = self._positions - old_positions
            hit_obstacle = car_info["crashed_now"].astype(np.intp)
            hit_vehicle = car_info["contacts"]
        collided = hit_obstacle + hit_vehicle
        old_f = self._f
        self._velocity = moves
        self._collisions_total += collided
        self._step += 1
        f, grad = w.nav.value_and_gradient(self._positions)
        self._f = f

        dist_goal = np.linalg.norm(self._positions - w.goal, axis=1)
        inside = dist_goal <= w.goal_radius
        entered = inside & ~self._reached
        self._reached |= inside
        crashed = self._cars.crashed if car_info is not None else np.zeros(n, dtype=bool)
        survivors = ~crashed
        gathered = bool(survivors.any() and inside[survivors].all())  # crashed cars cannot gather
        # the neighbour pairs within R: the formation term's and the observation's
        nbr_count, formation, rel, mask = neighbour_terms(self._positions, w.params.R, w.params.d,
                                                          self.layout.neighbours)
        terms, reward = reward_terms(w.scenario.reward, old_f, f, formation, collided, entered, moves, u_max)
        truncated = self._step >= w.max_steps and not gathered
        obs = self._observe(rel, mask, grad)
        columns = {"collisions": collided, "collisions_obstacle": hit_obstacle, "collisions_vehicle": hit_vehicle,
                   "collisions_total": self._collisions_total, "f": f, "neighbours": nbr_count,
                   "gathered": np.full(n, gathered), **{f"reward_{t}": terms[t] for t in REWARD_TERMS}}
        if car_info is not None:
            columns.update(crashed=crashed, car_contacts=hit_vehicle)
            if "manoeuvre" in car_info:
                from .dynamics.car_planner import KIND_CODES

                columns["manoeuvre"] = np.array([KIND_CODES[k] for k in car_info["manoeuvre"]], dtype=np.intp)
                for key in ("braked", "left_safe_set", "excursion", "target_error", "end_speed", "shielded"):
                    columns[key] = car_info[key]
        infos = self._infos(columns)
        rewards = dict(zip(self.agents, reward[self._live_rows()].tolist()))
        terms_out = {agent: gathered or bool(crashed[self._index[agent]]) for agent in self.agents}
        truncs = {agent: truncated for agent in self.agents}
        if gathered or truncated:
            self.agents = []
        else:
            self.agents = [a for a in self.agents if not crashed[self._index[a]]]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms_out, truncs, infos

    def _live_rows(self):
        """The rows of ``self.agents``: a slice of all of them when every agent is live (the rows
        as they are), else their indices."""
        if self.agents == self.possible_agents:
            return slice(None)
        return [self._index[a] for a in self.agents]

    def _infos(self, columns: dict) -> dict:
        """Per live agent, the flat info dict of ``self._info_keys`` from (N,) columns."""
        rows = self._live_rows()
        keys = tuple(self._info_keys)
        values = [np.asarray(columns[key])[rows].astype(kind).tolist() for key, kind in self._info_keys.items()]
        return {agent: dict(zip(keys, row)) for agent, row in zip(self.agents, zip(*values))}

    def state(self) -> np.ndarray:
        """The whole flock as one float32 vector in ``state_space`` (for centralised critics).

        ``[goal_x, goal_y]`` then, per vehicle in ``possible_agents`` order, the fields of
        ``state_fields``: position, goal and heading normalised to the map (centre 0, edges ±1),
        velocity / u_max, f / f_max, alive (1 live, 0 crashed); cars add heading (sin, cos),
        speed / max_speed and steering / max_steer.  Fixed size for the whole episode.
        """
        self._require_reset()
        w = self._world
        xmin, ymin, xmax, ymax = w.scenario.map.bounds
        centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
        half = np.array([(xmax - xmin) / 2, (ymax - ymin) / 2])
        f = self._f
        alive = np.ones(len(self._positions)) if self._cars is None else (~self._cars.crashed).astype(float)
        cols = [np.clip((self._positions - centre) / half, -1, 1), np.clip(self._velocity / w.params.u_max, -1, 1),
                np.clip(np.where(np.isfinite(f), f, w.f_max) / w.f_max, 0, 1)[:, None], alive[:, None]]
        if self._cars is not None:
            c = self._cars
            cols += [np.stack([np.sin(c.headings), np.cos(c.headings)], axis=1),
                     np.clip(c.speeds / w.car.max_speed, -1, 1)[:, None],
                     np.clip(c.steering / w.car.max_steer, -1, 1)[:, None]]
        goal = np.clip((w.goal - centre) / half, -1, 1)
        return np.concatenate([goal, np.concatenate(cols, axis=1).ravel()]).astype(np.float32)

    # ---------------------------------------------------------------- observation & reward
    def _observe(self, rel, mask, grad) -> dict:
        """Observations from the K nearest neighbours (``sensing.nearest_neighbours``' relative
        positions and mask) and ∇f at the current positions (f: ``self._f``)."""
        w = self._world
        p = self._positions
        n = len(p)
        lay = self.layout
        fields = observation_fields(p, self._velocity, self._f, grad, w.goal, w.f_max, w.diagonal, w.params.u_max)
        m = lay.rays
        ranges = np.ones((n, m))
        if m > 0:
            # vehicles farther than R from every wall (by the grid's clearance) read 1 on every ray
            near = np.flatnonzero(~(w.walls.clearance(p) > w.params.R))
            if near.size:
                ranges[near] = w.range_sensor.cast(p[near], w.ray_directions(m), w.params.R) / w.params.R
        extra = {}
        if self._cars is not None:
            c = self._cars
            extra = {
                "heading": np.stack([np.sin(c.headings), np.cos(c.headings)], axis=1),
                "speed": np.clip(c.speeds / w.car.max_speed, -1, 1),
                "steering": np.clip(c.steering / w.car.max_steer, -1, 1),
            }
        obs = lay.pack(
            n,
            **extra,
            **fields,
            neighbours=np.clip(rel, -1, 1),
            neighbour_mask=mask,
            ranges=ranges,
        )
        if self.agents == self.possible_agents:  # every agent, in row order: the rows as they come
            return dict(zip(self.agents, obs))
        return {agent: obs[self._index[agent]] for agent in self.agents}

    # ---------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode is None:
            import warnings

            warnings.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._positions is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from .render import Renderer  # lazily: matplotlib only when rendering

            self._renderer = Renderer(
                mode=self.render_mode, fps=self.metadata["render_fps"], overlays=self.render_overlays
            )
        return self._renderer.draw(self.world_view())

    def world_view(self) -> dict:
        """A snapshot of the world for views (rendering, plots): plain data, no env internals."""
        self._require_reset()
        w = self._world
        return {
            "bounds": w.scenario.map.bounds,
            "goal": w.goal.copy(),
            "goal_radius": w.goal_radius,
            "obstacles": w.polygons,
            "positions": self._positions.copy(),
            "radius": w.radius,
            "params": w.params,
            "nav": w.nav,
            "step": self._step,
            "headings": None if self._cars is None else self._cars.headings,
            "footprint": None if w.car is None else (w.car.length, w.car.width),
            "crashed": None if self._cars is None else self._cars.crashed,
        }

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._closed = True

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


class _World:
    """What an episode's map needs, built once per map (once per env for fixed scenarios)."""

    def __init__(self, scenario: Scenario) -> None:
        import shapely

        self.scenario = scenario
        self.radius = float(scenario.vehicles.radius)
        self.params = scenario.controller_params()
        self.nav = scenario.navigation_function()
        self.polygons = scenario.map.polygons()
        self.obstacle_union = shapely.union_all(self.polygons) if self.polygons else shapely.Polygon()
        self.walls = Walls(self.nav)
        # The range rays are cast against the same outline with its collinear grid edges merged
        # (2.5x-30x fewer segments on the built-ins, the same point set): the rays only read
        # distances, so the rounding of a longer segment's arithmetic (1e-16 m) is all that
        # changes.  Contacts keep the per-edge outline (`Walls`).
        self.range_sensor = SegmentRayCaster.from_geometry(shapely.simplify(self.nav.motion_obstacle(), 0.0))
        self._ray_dirs = {}
        self.goal = np.asarray(scenario.map.goal, dtype=float)
        self.goal_radius = float(scenario.episode.goal_radius)
        self.car = scenario.dynamics.car  # CarParams, or None for integrators
        self.max_steps = int(scenario.episode.max_steps)
        finite = self.nav.node_values[np.isfinite(self.nav.node_values)]
        self.f_max = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
        xmin, ymin, xmax, ymax = scenario.map.bounds
        self.diagonal = math.hypot(xmax - xmin, ymax - ymin)

    def ray_directions(self, m: int) -> np.ndarray:
        """(m, 2) unit vectors of the range rays, from angle 0 counter-clockwise."""
        if m not in self._ray_dirs:
            ang = np.arange(m) * (2 * math.pi / m)
            self._ray_dirs[m] = np.stack([np.cos(ang), np.sin(ang)], 1)
        return self._ray_dirs[m]


def _flatten_overrides(overrides: dict, prefix: str = "") -> dict:
    """``controller={"d": 2}`` and ``**{"controller.d": 2}`` both become ``{"controller.d": 2}``."""
    flat = {}
    for key, value in overrides.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten_overrides(value, name + "."))
        else:
            flat[name] = value
    return flat


def parallel_env(scenario="paper-fig3", render_mode=None, **overrides) -> VoroflockEnv:
    """The ParallelEnv (see :class:`VoroflockEnv`).

    Parameters
    ----------
    scenario : str, path or Scenario
        A built-in name (``voroflock scenarios`` lists them), a YAML file, or a loaded scenario.
    render_mode : {None, "rgb_array", "human"}
    **overrides
        ``max_cycles`` (= ``episode.max_steps``), ``render_overlays`` (any of ``"safe_sets"``,
        ``"links"``, ``"levels"``), and scenario fields either nested
        (``episode={"max_steps": 100}``) or dotted (``**{"controller.d": 2.0}``).
    """
    return VoroflockEnv(scenario=scenario, render_mode=render_mode, **overrides)


def raw_env(scenario="paper-fig3", render_mode=None, **overrides):
    """The AEC form, without PettingZoo's order-enforcing wrapper: PettingZoo's parallel-to-AEC
    conversion, with every action checked when it is given (:class:`_CheckedAEC`)."""
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    return _CheckedAEC(parallel_to_aec_wrapper(parallel_env(scenario, render_mode, **overrides)))


def env(scenario="paper-fig3", render_mode=None, **overrides):
    """The AEC form of the env, with PettingZoo's order-enforcing wrapper (once)."""
    from pettingzoo.utils import wrappers

    return wrappers.OrderEnforcingWrapper(raw_env(scenario, render_mode, **overrides))


def _warn_legacy_id() -> None:
    import warnings

    warnings.warn(f"the env id {LEGACY_ENV_ID!r} is deprecated: use {ENV_ID!r}", DeprecationWarning, stacklevel=4)


def legacy_parallel_env(scenario="paper-fig3", render_mode=None, **overrides) -> VoroflockEnv:
    """:func:`parallel_env` under the deprecated id ``voroflock_v0`` (warns)."""
    _warn_legacy_id()
    return parallel_env(scenario, render_mode, **overrides)


def legacy_env(scenario="paper-fig3", render_mode=None, **overrides):
    """:func:`env` under the deprecated id ``voroflock_v0`` (warns)."""
    _warn_legacy_id()
    return env(scenario, render_mode, **overrides)


class _CheckedAEC(BaseWrapper):
    """Checks each AEC action as it is given, naming the agent: a live agent's action by the
    rules of :func:`voroflock_env.actions.actions_to_array`; a done agent's must be ``None``
    (its last, vacuous step), instead of PettingZoo's bare ``AssertionError``."""

    def step(self, action):
        agent = self.agent_selection
        if self.terminations.get(agent) or self.truncations.get(agent):
            if action is not None:
                raise ActionError(f"step(): {agent} is done (terminated or truncated): its last step takes "
                                  f"None, got {action!r:.60}")
        else:
            base = self.unwrapped
            actions_to_array({agent: action}, base.possible_agents, base._index, [agent])
        super().step(action)


