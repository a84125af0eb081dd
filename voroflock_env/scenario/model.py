"""The scenario model: frozen dataclasses, one per file section, and :class:`Scenario`.

Every spec is immutable and already validated when built by the parser
(:func:`~voroflock_env.scenario.parse.parse_scenario`); constructing one directly does not
validate.  :class:`Scenario` converts back to the file format (:meth:`Scenario.to_dict`,
:meth:`Scenario.to_yaml`, :meth:`Scenario.save`), applies dotted-key overrides, builds the
map's navigation function, samples start positions and realizes procedural templates.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from ..controller import ControllerParams
from ..dynamics.car_params import CarParams
from ..errors import ConfigError
from ..io import write_text_atomic
from ..navigation import NavigationFunction
from .dialect import Point, _Dumper, _show, _yaml_load
from .lattice import _JITTER, _MAX_ROTATION, _START_TRIES, _default_spacing, _lattice_candidates

__all__ = [
    "DYNAMICS_MODELS",
    "OBSTACLE_KINDS",
    "DYNAMICS_KEYS",
    "ObstacleSpec",
    "MapSpec",
    "StartSpec",
    "VehicleSpec",
    "ControllerSpec",
    "DynamicsSpec",
    "EpisodeSpec",
    "RewardSpec",
    "ObservationSpec",
    "ProceduralSpec",
    "Scenario",
]

#: Vehicle dynamics models a scenario may name in ``dynamics.model``.
DYNAMICS_MODELS: tuple[str, ...] = ("integrator", "car")

#: Obstacle kinds of a procedural template's ``shapes`` mix (see
#: :func:`~voroflock_env.scenario.procedural.random_obstacle`).
OBSTACLE_KINDS: tuple[str, ...] = ("star", "spiky_star", "u", "l")
#: Extra ``dynamics`` keys each model accepts (besides ``model``); extend with new models.
DYNAMICS_KEYS: dict[str, tuple[str, ...]] = {
    "integrator": (),
    "car": ("action", "motion") + tuple(f.name for f in dataclasses.fields(CarParams)),
}

#: Functions that build Scenarios but live in modules that import this one, by name:
#: ``parse_scenario`` (:mod:`.parse`) and ``generate_random_scenario`` (:mod:`.procedural`).
#: :meth:`Scenario.validate`, :meth:`Scenario.with_overrides` and :meth:`Scenario.realize` call
#: them through this table, which their modules fill with :func:`_builder` when imported
#: (importing them here would make an import cycle).  The package ``__init__`` imports both
#: modules, and Python runs it before any submodule, so the table is full before a Scenario
#: exists.
_BUILDERS: dict[str, Callable[..., Scenario]] = {}


def _builder(fn):
    """Decorator: register ``fn`` in :data:`_BUILDERS` under its name; returns ``fn``."""
    _BUILDERS[fn.__name__] = fn
    return fn


# ============================================================================ specs


@dataclass(frozen=True)
class ObstacleSpec:
    """One known obstacle: a simple polygon, possibly non-convex and with holes.

    Attributes
    ----------
    shell : tuple of (x, y)
        Outer ring vertices in m (not repeated at the end), either winding.
    holes : tuple of tuple of (x, y)
        Inner rings in m (free space inside the obstacle), each inside the shell.
    """

    shell: tuple[Point, ...]
    holes: tuple[tuple[Point, ...], ...] = ()

    def polygon(self) -> Polygon:
        """The obstacle as a shapely Polygon, oriented (shell counter-clockwise, holes clockwise)."""
        return orient(Polygon(self.shell, self.holes), sign=1.0)


@dataclass(frozen=True)
class MapSpec:
    """The workspace.

    Attributes
    ----------
    bounds : (xmin, ymin, xmax, ymax)
        Map rectangle in m; its boundary is a wall.
    goal : (x, y)
        Goal point ``p*`` of the navigation function, in m.
    obstacles : tuple of ObstacleSpec
        Known obstacles (m), inside the bounds.
    """

    bounds: tuple[float, float, float, float]
    goal: Point
    obstacles: tuple[ObstacleSpec, ...] = ()

    def polygons(self) -> list[Polygon]:
        """The obstacles as oriented shapely Polygons (m)."""
        return [o.polygon() for o in self.obstacles]


@dataclass(frozen=True)
class StartSpec:
    """Where the vehicles start: explicit ``positions``, or a ``region`` filled at ``spacing``.

    Attributes
    ----------
    positions : tuple of (x, y), optional
        Exactly ``count`` start points in m.
    region : (xmin, ymin, xmax, ymax), optional
        Rectangle (m) sampled at reset: a hexagonal lattice of pitch ``spacing`` with a random
        offset and rotation, the ``count`` points nearest a random point, plus a small jitter.
    spacing : float, optional
        Lattice pitch in m (with ``region``; alone in procedural templates).
    """

    positions: tuple[Point, ...] | None = None
    region: tuple[float, float, float, float] | None = None
    spacing: float | None = None


@dataclass(frozen=True)
class VehicleSpec:
    """The flock.

    Attributes
    ----------
    count : int
        Number of vehicles N (>= 1).
    radius : float
        Vehicle radius r in m (>= 0); collisions are judged with it, obstacles are inflated by it.
    start : StartSpec
        Start positions.
    """

    count: int
    radius: float
    start: StartSpec


@dataclass(frozen=True)
class ControllerSpec:
    """Parameters of the coordination algorithm (see :class:`~voroflock_env.controller.ControllerParams`).

    Attributes
    ----------
    d : float
        Desired spacing (m), > 2 radius.
    R : float
        Sensing radius (m), > 2 radius.
    k : float
        Density gain (1/m), >= 0.
    u_max : float
        Largest step per update (m), > 0.
    epsilon : float
        Required decrease of f per step (m), >= 0.
    grid_resolution : float
        Navigation-function grid spacing h (m), > 0.
    n_rays : int
        Rays of the polar safe sets (>= 8).
    connectivity : {4, 8}
        Navigation grid neighbourhood (4 is the paper's and has the guarantees).
    progress : {"paper", "descent"}
        Problem (3) as in the paper, or with the stall-free progress rule
        (:attr:`~voroflock_env.controller.ControllerParams.progress`).
    step_gain : float
        Over-relaxation g in [1, 2] of problem (3)'s target (1: the paper;
        :attr:`~voroflock_env.controller.ControllerParams.step_gain`).
    centroid_cell : {"point", "safe"} or None
        :attr:`~voroflock_env.controller.ControllerParams.centroid_cell`; None (default): by the
        dynamics, ``"safe"`` for cars, ``"point"`` otherwise (see :meth:`params`).
    """

    d: float
    R: float
    k: float
    u_max: float
    # the controller's own defaults are ControllerParams'; the grid's are the scenario's
    epsilon: float = ControllerParams.epsilon
    grid_resolution: float = 0.1
    n_rays: int = ControllerParams.n_rays
    connectivity: int = 4
    progress: str = ControllerParams.progress
    step_gain: float = ControllerParams.step_gain
    centroid_cell: str | None = None

    def params(self, radius: float, dynamics: str = "integrator") -> ControllerParams:
        """The :class:`ControllerParams` for vehicles of ``radius`` (m) with ``dynamics`` (a
        :data:`DYNAMICS_MODELS` name: it picks the centroid cell when the file does not)."""
        cell = self.centroid_cell or ("safe" if dynamics == "car" else "point")
        return ControllerParams(d=self.d, R=self.R, k=self.k, epsilon=self.epsilon, u_max=self.u_max,
                                radius=radius, n_rays=self.n_rays, progress=self.progress,
                                step_gain=self.step_gain, centroid_cell=cell)


@dataclass(frozen=True)
class DynamicsSpec:
    """Vehicle dynamics.

    Attributes
    ----------
    model : str
        One of :data:`DYNAMICS_MODELS`; ``"integrator"`` is the paper's ``p(k+1) = p(k) + u(k)``,
        ``"car"`` the pymunk car-like vehicles of its Section V.B.
    action : str
        Car action mode, one of ``CAR_ACTIONS``: ``"waypoint"`` (a target relative to the car in
        units of u_max, reached over one control period by the low-level controller) or
        ``"actuator"`` (throttle and steering in [-1, 1]).  Ignored for integrators.
    motion : str
        Waypoint-mode cars, one of ``CAR_MOTIONS``: ``"stop"`` (default, the paper's hierarchy:
        every period ends at a standstill) or ``"flow"`` (a plan may end the period moving where
        its braking path stays inside the safe sets of this period and the next).
    car : CarParams or None
        Car parameters (every field of :class:`~voroflock_env.dynamics.car_params.CarParams`
        may appear in the ``dynamics`` section); None for integrators.
    """

    model: str = "integrator"
    action: str = "waypoint"
    car: CarParams | None = None
    motion: str = "stop"

    def __getattr__(self, name):
        # car fields read as dynamics.<field> (to_dict and overrides use the flat file layout)
        car = self.__dict__.get("car")
        if car is not None and name in CarParams.__dataclass_fields__:
            return getattr(car, name)
        raise AttributeError(name)


@dataclass(frozen=True)
class EpisodeSpec:
    """Episode termination.

    Attributes
    ----------
    max_steps : int
        Truncation after this many synchronous updates (>= 1).
    goal_radius : float
        The flock has *gathered* when every vehicle is within this distance (m) of the goal.
    """

    max_steps: int
    goal_radius: float


@dataclass(frozen=True)
class RewardSpec:
    """Weights (>= 0) of the reward terms; the environment defines the exact terms.

    Attributes
    ----------
    progress : float
        Weight of the progress term: the decrease of the navigation function f per step (m).
    formation : float
        Weight of the formation penalty: mean ``|dist - d| / d`` over neighbours within R
        (dimensionless).
    collision : float
        Penalty per collision event (vehicle-vehicle closer than 2 radius, or vehicle-obstacle/
        wall closer than radius).
    goal : float
        Bonus per step while within ``episode.goal_radius`` of the goal.
    effort : float
        Weight of the control-effort penalty (step length in m, squared or not: the env decides).
    """

    progress: float = 1.0
    formation: float = 0.1
    collision: float = 1.0
    goal: float = 10.0
    effort: float = 0.01


@dataclass(frozen=True)
class ObservationSpec:
    """Per-agent observation sizes.

    Attributes
    ----------
    neighbours : int
        K nearest neighbours observed (>= 0).
    rays : int
        Range rays towards obstacles and walls (>= 0).
    """

    neighbours: int = 6
    rays: int = 16


@dataclass(frozen=True)
class ProceduralSpec:
    """Parameters of the ``random`` map generator (:mod:`voroflock_env.scenario.procedural`).

    Attributes
    ----------
    size : float
        Side of the square map (m).
    obstacles : int
        Obstacles attempted (fewer may fit).
    obstacle_size : (float, float)
        Range of obstacle sizes (m), ``0 < lo <= hi``.
    shapes : tuple of (str, float) pairs, optional
        Weighted mix of obstacle kinds (:data:`OBSTACLE_KINDS`:
        ``star``, ``spiky_star``, ``u``, ``l``), e.g. ``{spiky_star: 1}`` for concave pockets
        everywhere.  None (default): star, U and L with equal odds (the original ``random`` maps,
        draw for draw).
    families : tuple of MapFamily, optional
        A weighted mix of map families (:mod:`voroflock_env.scenario.families`: ``scatter``,
        ``gaps``, ``corridor``, ``trap``, ``forest``, ``mixed``), each with its own parameter
        ranges; every map draws one family by weight.  ``obstacles``, ``obstacle_size`` and
        ``shapes`` are the ``scatter`` family's.  None (default): the original generator.
    layout : {"corner", "across"}
        Where the start and the goal go (:data:`LAYOUTS`): ``"corner"`` (default, the original
        ``random`` maps) the start region in a random corner and the goal near the opposite one;
        ``"across"`` the start region at the middle of the left side and the goal disc (all of
        ``episode.goal_radius``) inside the map at the right, for flocks whose goal region must
        be large (the ``scale`` family).  Not with ``families`` (each family has its own).
    """

    size: float = 20.0
    obstacles: int = 5
    obstacle_size: tuple[float, float] = (1.0, 2.5)
    shapes: tuple[tuple[str, float], ...] | None = None
    families: tuple | None = None
    layout: str = "corner"


#: Values of :attr:`ProceduralSpec.layout`.
LAYOUTS = ("corner", "across")


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (the file format is in the docstring of :mod:`voroflock_env.scenario`).

    Build one with :func:`~voroflock_env.scenario.parse.load_scenario` /
    :func:`~voroflock_env.scenario.parse.parse_scenario`: constructing it directly does
    not validate (call :meth:`validate`).  ``map`` is ``None`` only for procedural templates.
    """

    name: str
    map: MapSpec | None
    vehicles: VehicleSpec
    controller: ControllerSpec
    dynamics: DynamicsSpec
    episode: EpisodeSpec
    reward: RewardSpec = field(default_factory=RewardSpec)
    observation: ObservationSpec = field(default_factory=ObservationSpec)
    description: str = ""
    procedural: ProceduralSpec | None = None
    source: str = field(default="<object>", compare=False)

    # ------------------------------------------------------------------ pickling / caches
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_nav_cache", None)
        return state

    def _nav(self) -> NavigationFunction:
        """A cached navigation function for internal queries (handed out only as copies: it is
        mutable).  Validation builds it (scenario/checks.py)."""
        nav = self.__dict__.get("_nav_cache")
        if nav is None:
            m = self._require_concrete("navigation_function")
            nav = NavigationFunction(m.bounds, m.goal, m.polygons(),
                                     resolution=self.controller.grid_resolution,
                                     inflation=self.vehicles.radius,
                                     connectivity=self.controller.connectivity)
            object.__setattr__(self, "_nav_cache", nav)
        return nav

    # ------------------------------------------------------------------ conversions
    def to_dict(self) -> dict:
        """The scenario as plain YAML-able data in the file format (floats, ints, lists, dicts)."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        if self.procedural is not None:
            p = self.procedural
            out["procedural"] = {"size": float(p.size), "obstacles": int(p.obstacles),
                                 "obstacle_size": [float(v) for v in p.obstacle_size]}
            if p.shapes is not None:
                out["procedural"]["shapes"] = {k: float(w) for k, w in p.shapes}
            if p.families is not None:
                out["procedural"]["families"] = {
                    f.name: {"weight": float(f.weight), **{k: [_plain(v) for v in r] for k, r in f.params}}
                    for f in p.families}
            if p.layout != "corner":
                out["procedural"]["layout"] = p.layout
        if self.map is not None:
            obstacles = []
            for o in self.map.obstacles:
                shell = [[float(x), float(y)] for x, y in o.shell]
                if o.holes:
                    obstacles.append({"shell": shell,
                                      "holes": [[[float(x), float(y)] for x, y in h] for h in o.holes]})
                else:
                    obstacles.append(shell)
            out["map"] = {"bounds": [float(v) for v in self.map.bounds],
                          "goal": [float(v) for v in self.map.goal], "obstacles": obstacles}
        s = self.vehicles.start
        start: dict[str, Any] = {}
        if s.positions is not None:
            start["positions"] = [[float(x), float(y)] for x, y in s.positions]
        if s.region is not None:
            start["region"] = [float(v) for v in s.region]
        if s.spacing is not None:
            start["spacing"] = float(s.spacing)
        out["vehicles"] = {"count": int(self.vehicles.count), "radius": float(self.vehicles.radius),
                           "start": start}
        c = self.controller
        out["controller"] = {"d": float(c.d), "R": float(c.R), "k": float(c.k), "u_max": float(c.u_max),
                             "epsilon": float(c.epsilon), "grid_resolution": float(c.grid_resolution),
                             "n_rays": int(c.n_rays), "connectivity": int(c.connectivity)}
        if c.progress != "paper":  # the default is left out: existing files round-trip unchanged
            out["controller"]["progress"] = c.progress
        if c.step_gain != 1.0:
            out["controller"]["step_gain"] = float(c.step_gain)
        if c.centroid_cell is not None:
            out["controller"]["centroid_cell"] = c.centroid_cell
        dyn: dict[str, Any] = {"model": self.dynamics.model}
        for key in DYNAMICS_KEYS.get(self.dynamics.model, ()):
            dyn[key] = _plain(getattr(self.dynamics, key))
        out["dynamics"] = dyn
        out["episode"] = {"max_steps": int(self.episode.max_steps),
                          "goal_radius": float(self.episode.goal_radius)}
        out["reward"] = {f.name: float(getattr(self.reward, f.name)) for f in dataclasses.fields(RewardSpec)}
        out["observation"] = {"neighbours": int(self.observation.neighbours),
                              "rays": int(self.observation.rays)}
        return out

    def to_yaml(self) -> str:
        """The scenario as YAML text (points in flow style)."""
        return yaml.dump(self.to_dict(), Dumper=_Dumper, sort_keys=False, default_flow_style=None,
                         width=100, allow_unicode=True)

    def save(self, path) -> Path:
        """Write the scenario as YAML to ``path`` atomically (temporary file + ``os.replace``).

        Returns
        -------
        Path
            The path written.
        """
        return write_text_atomic(path, self.to_yaml())

    def validate(self) -> "Scenario":
        """Run the full validation (as when loading); returns the validated scenario."""
        return _BUILDERS["parse_scenario"](self.to_dict(), self.source, limits=self._limits())

    def with_overrides(self, mapping: Mapping[str, Any]) -> "Scenario":
        """A new, re-validated scenario with dotted-key overrides.

        Parameters
        ----------
        mapping : mapping of str to value
            ``{"episode.max_steps": 100, "controller.d": 2.0, ...}``.  String values (from a CLI
            ``--set KEY=VALUE``) are parsed as YAML (``"50"`` is 50, ``"[1, 2]"`` a list,
            ``"null"`` deletes the key, e.g. ``vehicles.start.positions=null`` before setting a
            ``region``).

        Raises
        ------
        ConfigError
            Naming the dotted key, when the result does not validate.
        """
        data = self.to_dict()
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"{self.source}: overrides: expected a mapping of dotted keys, "
                              f"got {_show(mapping)}")
        shown = []
        for key, value in mapping.items():
            if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
                raise ConfigError(f"{self.source}: overrides: expected dotted keys like "
                                  f"'episode.max_steps', got {_show(key)}")
            if isinstance(value, str):
                value = _yaml_load(value, f"{self.source}: {key}", self._limits()) if value.strip() else value
            parts = key.split(".")
            node = data
            for i, part in enumerate(parts[:-1]):
                nxt = node.get(part)
                if nxt is None:
                    nxt = node[part] = {}
                if not isinstance(nxt, dict):
                    raise ConfigError(f"{self.source}: {key}: {'.'.join(parts[:i + 1])} is not a "
                                      f"section, cannot set {parts[i + 1]!r} in it")
                node = nxt
            if value is None:
                node.pop(parts[-1], None)
            else:
                node[parts[-1]] = value
            shown.append(key)
        source = f"{self.source} (with --set {', '.join(shown)})" if shown else self.source
        return _BUILDERS["parse_scenario"](data, source, limits=self._limits())

    def _limits(self):
        """The explicit :class:`~.limits.ScenarioLimits` this scenario was parsed with, or None
        (the defaults with ``VOROFLOCK_LIMITS`` applied, read at each parse)."""
        return self.__dict__.get("_input_limits")

    # ------------------------------------------------------------------ geometry
    def _require_concrete(self, what: str) -> MapSpec:
        if self.map is None:
            raise ConfigError(f"{self.source}: {what}: the scenario is procedural; call "
                              f"realize(rng) first to generate a concrete map")
        return self.map

    def controller_params(self) -> ControllerParams:
        """``controller.params(vehicles.radius, dynamics.model)``."""
        return self.controller.params(self.vehicles.radius, self.dynamics.model)

    def navigation_function(self) -> NavigationFunction:
        """A fresh :class:`NavigationFunction` of the map (inflated by the vehicle radius): an
        independent object (:meth:`NavigationFunction.copy`) of the one validation built, so a
        realised map's grid is built once, not once more per env (measured on `families`: 34 ms
        of the 99 ms a map cost the vector env's auto-reset)."""
        return self._nav().copy()

    def sample_start(self, rng: np.random.Generator, nav: NavigationFunction | None = None) -> np.ndarray:
        """Start positions, shape (count, 2), float64, m.

        Explicit positions are returned as they are.  A region is filled with a hexagonal
        lattice of pitch ``spacing`` with a random offset and a random rotation (within
        ±10°), keeping admissible, reachable points at least ``2 radius + spacing/2`` from
        obstacles and walls; the ``count`` points nearest a random point of the region are kept
        and jittered (uniform in a disc of radius ``0.05 spacing``).  Deterministic given the
        state of ``rng``.

        Parameters
        ----------
        rng : numpy.random.Generator
        nav : NavigationFunction, optional
            The map's navigation function, if the caller already has it.

        Raises
        ------
        ConfigError
            If the vehicles cannot be placed.
        """
        m = self._require_concrete("sample_start")
        s = self.vehicles.start
        n = self.vehicles.count
        if s.positions is not None:
            return np.array(s.positions, dtype=np.float64).reshape(-1, 2)
        nav = self._nav() if nav is None else nav
        assert s.region is not None and s.spacing is not None
        region = s.region
        for _ in range(_START_TRIES):
            offset = rng.uniform(0.0, 1.0, 2)
            angle = rng.uniform(-_MAX_ROTATION, _MAX_ROTATION)
            pts = _lattice_candidates(m, nav, region, s.spacing, self.vehicles.radius, offset, angle)
            if len(pts) >= n:
                break
        else:
            pts = _lattice_candidates(m, nav, region, s.spacing, self.vehicles.radius, (0.0, 0.0), 0.0)
            if len(pts) < n:
                raise ConfigError(
                    f"{self.source}: vehicles.start.region: only {len(pts)} of {n} vehicles fit at "
                    f"spacing {s.spacing:g} m")
        centre = rng.uniform(region[:2], region[2:])
        order = np.argsort(np.linalg.norm(pts - centre, axis=1), kind="stable")
        chosen = pts[order[:n]]
        rho = _JITTER * s.spacing * np.sqrt(rng.uniform(0.0, 1.0, n))
        phi = rng.uniform(0.0, 2.0 * math.pi, n)
        return chosen + np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=1)

    def realize(self, rng: np.random.Generator) -> "Scenario":
        """A concrete scenario: ``self`` unless procedural, else a freshly generated map.

        The generated scenario keeps the template's name, description, vehicle count, radius,
        start spacing, controller, dynamics, episode, reward and observation.
        """
        if self.procedural is None:
            return self
        p = self.procedural
        spacing = self.vehicles.start.spacing
        return _BUILDERS["generate_random_scenario"](
            rng, count=self.vehicles.count, size=p.size, n_obstacles=p.obstacles,
            radius=self.vehicles.radius, obstacle_size=p.obstacle_size, shapes=p.shapes, families=p.families,
            layout=p.layout,
            spacing=spacing if spacing is not None else _default_spacing(self.controller, self.vehicles.radius),
            controller=self.controller, dynamics=self.dynamics, episode=self.episode,
            reward=self.reward, observation=self.observation, name=self.name,
            description=self.description, source=f"{self.source} (realized)", limits=self._limits())


def _plain(value):
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)) and not isinstance(value, bool):
        return float(value)
    return value
