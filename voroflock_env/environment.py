"""The voroflock ParallelEnv.

voroflock_v0
============

N vehicles flock to a goal among general (non-convex) polygon obstacles.  The scenario (map,
vehicles, goal, parameters) is data: a built-in name, a YAML file or a
:class:`~voroflock_env.scenario.Scenario`.  Agents ``vehicle_0 … vehicle_{N-1}``, a fixed set
for the whole episode.

Action
------
``Box(-1, 1, (2,), float32)``: the displacement as a fraction of ``controller.u_max`` (its norm
is clipped to 1).  Integrator dynamics: ``p <- p + u_max * a``.  The env never lets a vehicle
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
section); the raw terms are in ``info["reward_terms"]``:

* ``progress``  : f(p_before) − f(p_after) (m): motion towards the goal along the free path;
* ``formation`` : −mean over neighbours within R of |distance − d| / d (0 without neighbours);
* ``collision`` : −(collision events of the vehicle this step);
* ``goal``      : +1 on the step the vehicle first enters the goal region;
* ``effort``    : −|u|² / u_max².

Episode end
-----------
All vehicles terminate when the flock has gathered (every vehicle within
``episode.goal_radius`` of the goal); all are truncated at ``episode.max_steps``.

Info
----
Per vehicle: ``collisions`` (events this step; split into ``collisions_obstacle`` and
``collisions_vehicle``), ``collisions_total``, ``f`` (m),
``neighbours`` (count within R), ``reward_terms`` (dict), ``gathered`` (flock flag).

Read-only accessors
-------------------
``positions`` (N, 2) float64 copy in metres, ``velocities``, ``headings`` (cars), ``dt``,
``navigation_function``,
``controller_params``, ``scenario`` (the realised scenario of this episode), ``goal``,
``obstacles`` (shapely union), ``step_count``, ``layout``.

Seeding
-------
One ``numpy.random.Generator`` per env, created by ``reset(seed=...)``; the same seed gives the
same rollout bit for bit.  Procedural scenarios (``random``) draw a new map at every reset.

Version history
---------------
* v0: first release (integrator dynamics).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from scipy.spatial import cKDTree

from .actions import clip_to_unit_disc
from .controller import ControllerParams
from .dynamics.integrator import Walls, resolve_moves
from .errors import ConfigError
from .observation import ObservationLayout
from .scenario import Scenario, load_scenario

__all__ = ["VoroflockEnv", "parallel_env", "env", "raw_env"]


class VoroflockEnv(ParallelEnv):
    """PettingZoo ParallelEnv of the voroflock task; see the module docstring (the env card)."""

    metadata = {
        "name": "voroflock_v0",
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
        obs_space = spaces.Box(self.layout.low, self.layout.high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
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
        return self._template.controller.params(self._template.vehicles.radius)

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
            raise RuntimeError("call reset() before reading the env's state")

    # ---------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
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
        f = w.nav.value(self._positions)
        self._f = f
        obs = self._observe()
        infos = {a: {"f": float(f[self._index[a]]), "collisions": 0, "collisions_total": 0} for a in self.agents}
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset()")
        w = self._world
        n = len(self._positions)
        live = np.zeros(n, dtype=bool)
        a = np.zeros((n, 2))
        for i, agent in enumerate(self.possible_agents):
            if agent in self.agents:
                live[i] = True
                if agent in actions and actions[agent] is not None:
                    a[i] = np.asarray(actions[agent], dtype=float).reshape(2)
        a = np.where(np.isfinite(a), a, 0.0)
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
        f = w.nav.value(self._positions)
        self._f = f

        dist_goal = np.linalg.norm(self._positions - w.goal, axis=1)
        inside = dist_goal <= w.goal_radius
        entered = inside & ~self._reached
        self._reached |= inside
        crashed = self._cars.crashed if car_info is not None else np.zeros(n, dtype=bool)
        survivors = ~crashed
        gathered = bool(survivors.any() and inside[survivors].all())  # crashed cars cannot gather
        tree = cKDTree(self._positions)  # shared by the formation term and the observation
        nbr_count, formation = self._formation_terms(tree)
        with np.errstate(invalid="ignore"):
            progress = np.where(np.isfinite(old_f) & np.isfinite(f), old_f - f, 0.0)
        terms = {
            "progress": progress,
            "formation": -formation,
            "collision": -collided.astype(float),
            "goal": entered.astype(float),
            "effort": -np.sum((moves / u_max) ** 2, axis=1),
        }
        rw = w.scenario.reward
        reward = sum(getattr(rw, name) * value for name, value in terms.items())
        truncated = self._step >= w.max_steps and not gathered
        obs = self._observe(tree)
        rewards, terms_out, truncs, infos = {}, {}, {}, {}
        for agent in self.agents:
            i = self._index[agent]
            rewards[agent] = float(reward[i])
            terms_out[agent] = gathered or bool(crashed[i])
            truncs[agent] = truncated
            info = {
                "collisions": int(collided[i]),
                "collisions_obstacle": int(hit_obstacle[i]),
                "collisions_vehicle": int(hit_vehicle[i]),
                "collisions_total": int(self._collisions_total[i]),
                "f": float(f[i]),
                "neighbours": int(nbr_count[i]),
                "reward_terms": {name: float(v[i]) for name, v in terms.items()},
                "gathered": gathered,
            }
            if car_info is not None:
                info["crashed"] = bool(crashed[i])
                info["car_contacts"] = int(hit_vehicle[i])
                for key in ("manoeuvre", "braked", "left_safe_set", "excursion", "target_error"):
                    if key in car_info:
                        value = car_info[key][i]
                        info[key] = value.item() if hasattr(value, "item") else value
            infos[agent] = info
        if gathered or truncated:
            self.agents = []
        else:
            self.agents = [a for a in self.agents if not crashed[self._index[a]]]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms_out, truncs, infos

    # ---------------------------------------------------------------- observation & reward
    def _formation_terms(self, tree):
        w = self._world
        p = self._positions
        n = len(p)
        count = np.zeros(n, dtype=np.intp)
        err = np.zeros(n)
        if n > 1:
            pairs = tree.query_pairs(w.params.R, output_type="ndarray")
            if len(pairs):
                dist = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
                keep = dist < w.params.R
                pairs, dist = pairs[keep], dist[keep]
                e = np.abs(dist - w.params.d) / w.params.d
                for col in (0, 1):
                    np.add.at(err, pairs[:, col], e)
                    np.add.at(count, pairs[:, col], 1)
        return count, np.where(count > 0, err / np.maximum(count, 1), 0.0)

    def _observe(self, tree=None) -> dict:
        w = self._world
        p = self._positions
        n = len(p)
        lay = self.layout
        f, grad = w.nav.value_and_gradient(p)
        to_goal = w.goal - p
        gdist = np.sqrt(np.einsum("ij,ij->i", to_goal, to_goal))[:, None]
        grad = np.where(np.isfinite(grad), grad, 0.0)
        gnorm = np.sqrt(np.einsum("ij,ij->i", grad, grad))[:, None]
        away = (gnorm > 0) & (gdist > 0)  # -∇f is zero at the goal itself
        descent = np.where(away, grad * (-1.0 / np.where(away, gnorm, 1.0)), 0.0)
        gdir = np.where(gdist > 0, to_goal / np.where(gdist > 0, gdist, 1.0), 0.0)
        k = lay.neighbours
        rel = np.zeros((n, k, 2))
        mask = np.zeros((n, k))
        if n > 1 and k > 0:
            kk = min(k + 1, n)
            d, idx = (tree if tree is not None else cKDTree(p)).query(p, k=kk)
            d, idx = d[:, 1:], idx[:, 1:]  # drop self
            valid = d < w.params.R
            cols = d.shape[1]
            r = (p[np.where(valid, idx, 0)] - p[:, None, :]) / w.params.R
            rel[:, :cols] = np.where(valid[..., None], r, 0.0)
            mask[:, :cols] = valid
        m = lay.rays
        ranges = np.ones((n, m))
        if m > 0:
            ranges = w.range_sensor.cast(p, w.ray_directions(m), w.params.R) / w.params.R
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
            velocity=np.clip(self._velocity / w.params.u_max, -1, 1),
            nav_value=np.clip(np.where(np.isfinite(f), f, w.f_max) / w.f_max, 0, 1),
            nav_descent=descent,
            goal_direction=gdir,
            goal_distance=np.clip(gdist / w.diagonal, 0, 1),
            neighbours=np.clip(rel, -1, 1),
            neighbour_mask=mask,
            ranges=ranges,
        )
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

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        if state.get("_cars") is not None:
            raise TypeError("a car env cannot be pickled mid-episode (pymunk spaces are rebuilt at reset)")
        return state


class _World:
    """What an episode's map needs, built once per map (once per env for fixed scenarios)."""

    def __init__(self, scenario: Scenario) -> None:
        import shapely

        self.scenario = scenario
        self.radius = float(scenario.vehicles.radius)
        self.params = scenario.controller.params(self.radius)
        self.nav = scenario.navigation_function()
        self.polygons = scenario.map.polygons()
        self.obstacle_union = shapely.union_all(self.polygons) if self.polygons else shapely.Polygon()
        self.walls = Walls(self.nav)
        self.range_sensor = self.walls.caster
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
    """The AEC form, without PettingZoo's default wrappers."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, render_mode, **overrides))


def env(scenario="paper-fig3", render_mode=None, **overrides):
    """The AEC form of the env, with PettingZoo's order-enforcing wrapper."""
    from pettingzoo.utils import wrappers

    return wrappers.OrderEnforcingWrapper(raw_env(scenario, render_mode, **overrides))
