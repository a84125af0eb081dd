"""Scenario files: the map, the flock, the controller and the episode, as validated YAML.

A scenario is a YAML mapping with these sections (lengths in metres)::

    name: paper-fig3
    description: "..."                 # optional
    map:
      bounds: [0.0, 0.0, 30.0, 30.0]    # xmin, ymin, xmax, ymax; the boundary is a wall
      goal: [27.0, 27.0]
      obstacles:                        # simple polygons, non-convex allowed, either winding
        - [[6, 4], [10, 3], [12, 6], [9, 7], [10, 10], [7, 11], [5, 8]]
        - {shell: [[14, 14], [20, 14], [20, 20], [14, 20]],
           holes: [[[15, 15], [19, 15], [19, 19], [15, 19]]]}
    vehicles:
      count: 20
      radius: 0.1                       # collisions are judged with it
      start:
        positions: [[1.0, 1.0], ...]    # exactly `count` points, or instead
        # region: [xmin, ymin, xmax, ymax]
        # spacing: 0.5                  # hexagonal lattice, sampled at reset
    controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3,          # required
                 epsilon: 1.0e-9, grid_resolution: 0.1,       # optional, these defaults
                 n_rays: 64, connectivity: 4}
    dynamics: {model: integrator}       # one of DYNAMICS_MODELS
    episode: {max_steps: 600, goal_radius: 3.0}
    reward: {progress: 1.0, formation: 0.1, collision: 1.0, goal: 10.0, effort: 0.01}  # optional
    observation: {neighbours: 6, rays: 16}                    # optional

Required: ``name``, ``map``, ``vehicles``, ``controller``, ``dynamics``, ``episode``; unknown
keys are errors.  Every problem raises :class:`~voroflock_env.errors.ConfigError` with one line
``SOURCE: FIELD: what was expected, got what``, e.g.
``configs/x.yaml: vehicles.count: expected a positive integer, got -3``.

Validation is geometric as well as syntactic: obstacles must be valid simple polygons inside the
bounds, the navigation function is built (so a goal inside an inflated obstacle is reported on
``map.goal``), explicit start positions must be separated, clear of obstacles, admissible for the
navigation function and reachable, and a start region must actually hold ``count`` vehicles at
the given spacing.

Procedural scenarios
--------------------
A scenario with a ``procedural`` section (``{size: 20, obstacles: 5, obstacle_size: [1.0, 2.5]}``)
is a *template*: it has no ``map`` section and its ``vehicles.start`` is ``{spacing: S}`` only
(the generator picks the start region).  :meth:`Scenario.realize` turns it into a concrete
scenario with :func:`generate_random_scenario`, from the caller's ``numpy.random.Generator``;
the environment calls it at every reset.  For a concrete scenario ``realize`` returns ``self``.

YAML dialect
------------
Files are read with ``yaml.safe_load`` semantics plus two changes: duplicate keys are errors,
and ``1e-9`` (no dot, YAML 1.2 style) is a float, not a string.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import yaml
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from .controller import ControllerParams
from .dynamics.car_params import CAR_ACTIONS, CarParams
from .errors import ConfigError, GoalError
from .io import write_text_atomic
from .navigation import NavigationFunction

__all__ = [
    "DYNAMICS_MODELS",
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
    "load_scenario",
    "parse_scenario",
    "builtin_names",
    "builtin_path",
    "generate_random_scenario",
]

#: Vehicle dynamics models a scenario may name in ``dynamics.model``.
DYNAMICS_MODELS: tuple[str, ...] = ("integrator", "car")
#: Extra ``dynamics`` keys each model accepts (besides ``model``); extend with new models.
DYNAMICS_KEYS: dict[str, tuple[str, ...]] = {
    "integrator": (),
    "car": ("action",) + tuple(f.name for f in dataclasses.fields(CarParams)),
}

#: Largest start jitter, as a fraction of the lattice spacing (uniform in a disc).
_JITTER = 0.05
#: Largest random rotation (rad) of the start lattice.
_MAX_ROTATION = math.pi / 18
#: Random lattice draws tried before falling back to the unrotated, unshifted lattice.
_START_TRIES = 8

Point = tuple[float, float]


# ============================================================================ YAML dialect


class _Loader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and reads ``1e-9`` as a float."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    out = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, "found an unhashable key",
                key_node.start_mark) from None
        if key in out:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, f"found duplicate key {key!r}",
                key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _yaml_load(text: str, source: str):
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        context = getattr(e, "context", None)
        ctx = f" ({context})" if context else ""
        raise ConfigError(f"{source}: malformed YAML: {problem}{ctx}{where}") from None


class _Dumper(yaml.SafeDumper):
    pass


# ============================================================================ field checks


class _Ctx:
    """Error reporting for one source: every message is ``SOURCE: FIELD: text``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, msg: str):
        raise ConfigError(f"{self.source}: {path}: {msg}" if path else f"{self.source}: {msg}")

    # -- structure
    def mapping(self, value, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {_show(value)}")
        for key in value:
            if not isinstance(key, str):
                self.fail(path, f"keys must be strings, got {key!r}")
        return value

    def keys(self, value: Mapping, path: str, required: tuple = (), optional: tuple = ()) -> None:
        allowed = tuple(required) + tuple(optional)
        for key in value:
            if key not in allowed:
                self.fail(_join(path, key), f"unknown key {key!r} (allowed in "
                          f"{path or 'the top level'}: {', '.join(allowed)})")
        for key in required:
            if key not in value:
                self.fail(_join(path, key), "missing required key")

    # -- scalars
    def number(self, value, path: str, *, minimum: float | None = None, strict: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            self.fail(path, f"expected a number, got {_show(value)}")
        v = float(value)
        if not math.isfinite(v):
            self.fail(path, f"expected a finite number, got {value!r}")
        if minimum is not None and (v <= minimum if strict else v < minimum):
            self.fail(path, f"expected a number {'>' if strict else '>='} {minimum:g}, got {value!r}")
        return v

    def integer(self, value, path: str, *, minimum: int = 0, what: str | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            if what is None:
                what = {0: "a non-negative integer", 1: "a positive integer"}.get(
                    minimum, f"an integer >= {minimum}")
            self.fail(path, f"expected {what}, got {_show(value)}")
        return int(value)

    def string(self, value, path: str, *, nonempty: bool = False) -> str:
        if not isinstance(value, str) or (nonempty and not value.strip()):
            self.fail(path, f"expected a {'non-empty ' if nonempty else ''}string, got {_show(value)}")
        return value

    def seq(self, value, path: str, what: str) -> list:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            self.fail(path, f"expected {what}, got {_show(value)}")
        return list(value)

    def point(self, value, path: str) -> Point:
        v = self.seq(value, path, "a point [x, y]")
        if len(v) != 2:
            self.fail(path, f"expected a point [x, y], got {_show(value)}")
        return (self.number(v[0], f"{path}[0]"), self.number(v[1], f"{path}[1]"))

    def box(self, value, path: str) -> tuple[float, float, float, float]:
        v = self.seq(value, path, "[xmin, ymin, xmax, ymax]")
        if len(v) != 4:
            self.fail(path, f"expected [xmin, ymin, xmax, ymax] (4 numbers), got {_show(value)}")
        b = tuple(self.number(x, f"{path}[{i}]") for i, x in enumerate(v))
        if not (b[0] < b[2] and b[1] < b[3]):
            self.fail(path, f"expected xmin < xmax and ymin < ymax, got {_show(value)}")
        return b  # type: ignore[return-value]


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _fmt(p) -> str:
    return f"({float(p[0]):g}, {float(p[1]):g})"


def _fmt_box(b) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in b) + "]"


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
    """

    d: float
    R: float
    k: float
    u_max: float
    epsilon: float = 1e-9
    grid_resolution: float = 0.1
    n_rays: int = 64
    connectivity: int = 4

    def params(self, radius: float) -> ControllerParams:
        """The :class:`ControllerParams` for vehicles of ``radius`` (m)."""
        return ControllerParams(d=self.d, R=self.R, k=self.k, epsilon=self.epsilon, u_max=self.u_max,
                                radius=radius, n_rays=self.n_rays)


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
    car : CarParams or None
        Car parameters (every field of :class:`~voroflock_env.dynamics.car_params.CarParams`
        may appear in the ``dynamics`` section); None for integrators.
    """

    model: str = "integrator"
    action: str = "waypoint"
    car: CarParams | None = None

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
    """Parameters of the ``random`` map generator (:func:`generate_random_scenario`).

    Attributes
    ----------
    size : float
        Side of the square map (m).
    obstacles : int
        Obstacles attempted (fewer may fit).
    obstacle_size : (float, float)
        Range of obstacle sizes (m), ``0 < lo <= hi``.
    """

    size: float = 20.0
    obstacles: int = 5
    obstacle_size: tuple[float, float] = (1.0, 2.5)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the file format).

    Build one with :func:`load_scenario` / :func:`parse_scenario`: constructing it directly does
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
        """A cached navigation function for internal queries (never handed out: it is mutable)."""
        nav = self.__dict__.get("_nav_cache")
        if nav is None:
            nav = self.navigation_function()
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
        return parse_scenario(self.to_dict(), self.source)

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
                                  f"'episode.max_steps', got {key!r}")
            if isinstance(value, str):
                value = _yaml_load(value, f"{self.source}: {key}") if value.strip() else value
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
        return parse_scenario(data, f"{self.source} (with --set {', '.join(shown)})" if shown
                              else self.source)

    # ------------------------------------------------------------------ geometry
    def _require_concrete(self, what: str) -> MapSpec:
        if self.map is None:
            raise ConfigError(f"{self.source}: {what}: the scenario is procedural; call "
                              f"realize(rng) first to generate a concrete map")
        return self.map

    def controller_params(self) -> ControllerParams:
        """``controller.params(vehicles.radius)``."""
        return self.controller.params(self.vehicles.radius)

    def navigation_function(self) -> NavigationFunction:
        """A fresh :class:`NavigationFunction` of the map (inflated by the vehicle radius)."""
        m = self._require_concrete("navigation_function")
        return NavigationFunction(m.bounds, m.goal, m.polygons(),
                                  resolution=self.controller.grid_resolution,
                                  inflation=self.vehicles.radius,
                                  connectivity=self.controller.connectivity)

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
        return generate_random_scenario(
            rng, count=self.vehicles.count, size=p.size, n_obstacles=p.obstacles,
            radius=self.vehicles.radius, obstacle_size=p.obstacle_size,
            spacing=spacing if spacing is not None else _default_spacing(self.controller, self.vehicles.radius),
            controller=self.controller, dynamics=self.dynamics, episode=self.episode,
            reward=self.reward, observation=self.observation, name=self.name,
            description=self.description, source=f"{self.source} (realized)")


def _plain(value):
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)) and not isinstance(value, bool):
        return float(value)
    return value


# ============================================================================ lattice


def _hex_lattice(region, spacing: float, offset, angle: float) -> np.ndarray:
    """Points of a hexagonal lattice (pitch ``spacing``) inside the closed ``region``."""
    xmin, ymin, xmax, ymax = region
    c = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    half = 0.5 * math.hypot(xmax - xmin, ymax - ymin) + 2 * spacing
    row = spacing * math.sqrt(3.0) / 2
    nb = int(math.ceil(half / row)) + 1
    na = int(math.ceil(half / spacing)) + 1
    b = np.arange(-nb, nb + 1)
    a = np.arange(-na, na + 1)
    A, B = np.meshgrid(a, b)
    x = (A + 0.5 * (B % 2) + offset[0]) * spacing
    y = (B + offset[1]) * row
    ca, sa = math.cos(angle), math.sin(angle)
    P = np.stack([ca * x - sa * y, sa * x + ca * y], axis=-1).reshape(-1, 2) + c
    inside = (P[:, 0] >= xmin) & (P[:, 0] <= xmax) & (P[:, 1] >= ymin) & (P[:, 1] <= ymax)
    return P[inside]


def _clearance(m: MapSpec, points: np.ndarray) -> np.ndarray:
    """Distance (m) from each point to the nearest wall or obstacle (0 inside an obstacle)."""
    xmin, ymin, xmax, ymax = m.bounds
    d = np.minimum.reduce([points[:, 0] - xmin, xmax - points[:, 0], points[:, 1] - ymin,
                           ymax - points[:, 1]])
    d = np.maximum(d, 0.0)
    if m.obstacles and len(points):
        union = shapely.union_all(m.polygons())
        d = np.minimum(d, shapely.distance(union, shapely.points(points)))
    return d


def _lattice_candidates(m: MapSpec, nav: NavigationFunction, region, spacing: float, radius: float,
                        offset, angle: float) -> np.ndarray:
    pts = _hex_lattice(region, spacing, offset, angle)
    if len(pts) == 0:
        return pts
    keep = _clearance(m, pts) >= 2.0 * radius + 0.5 * spacing
    keep &= nav.is_admissible(pts)
    keep &= np.isfinite(nav.value(pts))
    return pts[keep]


def _default_spacing(controller: ControllerSpec, radius: float) -> float:
    return max(0.6 * controller.d, 2.5 * radius)


# ============================================================================ parsing

_TOP_REQUIRED = ("name", "map", "vehicles", "controller", "dynamics", "episode")
_TOP_OPTIONAL = ("description", "reward", "observation", "procedural")


def parse_scenario(data: Mapping, source: str = "<dict>") -> Scenario:
    """Validate scenario data (the parsed YAML mapping) and build a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        The file's content.
    source : str
        What to name in error messages (a file path, or ``"<dict>"``).

    Raises
    ------
    ConfigError
        One line naming ``source``, the dotted field and what was expected.
    """
    cx = _Ctx(source)
    if not isinstance(data, Mapping):
        cx.fail("", f"expected a mapping at the top level (name, map, vehicles, ...), got {_show(data)}")
    cx.mapping(data, "")
    procedural = None
    if "procedural" in data:
        procedural = _parse_procedural(cx, data["procedural"])
        if "map" in data:
            cx.fail("map", "not allowed together with 'procedural' (the generator makes the map)")
        cx.keys(data, "", tuple(k for k in _TOP_REQUIRED if k != "map"),
                _TOP_OPTIONAL + ("map",))
    else:
        cx.keys(data, "", _TOP_REQUIRED, _TOP_OPTIONAL)
    name = cx.string(data["name"], "name", nonempty=True)
    description = cx.string(data.get("description", ""), "description")
    map_ = _parse_map(cx, data["map"]) if procedural is None else None
    vehicles = _parse_vehicles(cx, data["vehicles"], procedural is not None)
    controller = _parse_controller(cx, data["controller"], vehicles.radius)
    dynamics = _parse_dynamics(cx, data["dynamics"])
    episode = _parse_episode(cx, data["episode"])
    reward = _parse_reward(cx, data.get("reward", {}))
    observation = _parse_observation(cx, data.get("observation", {}))
    sc = Scenario(name=name, map=map_, vehicles=vehicles, controller=controller, dynamics=dynamics,
                  episode=episode, reward=reward, observation=observation, description=description,
                  procedural=procedural, source=source)
    if procedural is None:
        _check_geometry(cx, sc)
    else:
        _check_procedural(cx, sc)
    return sc


def _parse_procedural(cx: _Ctx, value) -> ProceduralSpec:
    v = cx.mapping(value, "procedural")
    cx.keys(v, "procedural", (), ("size", "obstacles", "obstacle_size"))
    d = ProceduralSpec()
    size = cx.number(v.get("size", d.size), "procedural.size", minimum=0.0, strict=True)
    n = cx.integer(v.get("obstacles", d.obstacles), "procedural.obstacles")
    os_ = cx.seq(v.get("obstacle_size", list(d.obstacle_size)), "procedural.obstacle_size",
                 "[min, max] obstacle size")
    if len(os_) != 2:
        cx.fail("procedural.obstacle_size", f"expected [min, max] (2 numbers), got {_show(os_)}")
    lo = cx.number(os_[0], "procedural.obstacle_size[0]", minimum=0.0, strict=True)
    hi = cx.number(os_[1], "procedural.obstacle_size[1]", minimum=0.0, strict=True)
    if lo > hi:
        cx.fail("procedural.obstacle_size", f"expected min <= max, got {_show(os_)}")
    return ProceduralSpec(size=size, obstacles=n, obstacle_size=(lo, hi))


def _parse_ring(cx: _Ctx, value, path: str) -> tuple[Point, ...]:
    pts = [cx.point(p, f"{path}[{i}]") for i, p in enumerate(cx.seq(value, path, "a list of [x, y] vertices"))]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]                                   # closing vertex written out
    distinct = {p for p in pts}
    if len(distinct) < 3:
        cx.fail(path, f"expected a polygon with at least 3 distinct vertices, got {len(distinct)}")
    return tuple(pts)


def _parse_obstacle(cx: _Ctx, value, path: str, bounds) -> ObstacleSpec:
    if isinstance(value, Mapping):
        cx.mapping(value, path)
        cx.keys(value, path, ("shell",), ("holes",))
        shell = _parse_ring(cx, value["shell"], f"{path}.shell")
        holes_raw = cx.seq(value.get("holes", []), f"{path}.holes", "a list of rings")
        holes = tuple(_parse_ring(cx, h, f"{path}.holes[{j}]") for j, h in enumerate(holes_raw))
    else:
        shell = _parse_ring(cx, value, path)
        holes = ()
    shell_poly = Polygon(shell)
    if not shell_poly.is_valid:
        cx.fail(f"{path}{'.shell' if holes else ''}",
                f"expected a simple polygon, got an invalid one ({shapely.is_valid_reason(shell_poly)})")
    if shell_poly.area <= 1e-12:
        cx.fail(path, "expected a polygon with non-zero area, got a degenerate (zero-area) one")
    for j, h in enumerate(holes):
        hp = Polygon(h)
        hpath = f"{path}.holes[{j}]"
        if not hp.is_valid or hp.area <= 1e-12:
            cx.fail(hpath, f"expected a simple ring with non-zero area ({shapely.is_valid_reason(hp)})")
        if not shell_poly.contains(hp):
            cx.fail(hpath, "expected a hole inside the shell, but it is not strictly inside")
    spec = ObstacleSpec(shell=shell, holes=holes)
    poly = spec.polygon()
    if not poly.is_valid:
        cx.fail(path, f"expected a valid polygon with holes, got {shapely.is_valid_reason(poly)}")
    if not box(*bounds).covers(poly):
        cx.fail(path, f"must lie inside map.bounds {_fmt_box(bounds)}; its extent is "
                      f"{_fmt_box(poly.bounds)}")
    return spec


def _parse_map(cx: _Ctx, value) -> MapSpec:
    v = cx.mapping(value, "map")
    cx.keys(v, "map", ("bounds", "goal", "obstacles"))
    bounds = cx.box(v["bounds"], "map.bounds")
    goal = cx.point(v["goal"], "map.goal")
    if not (bounds[0] <= goal[0] <= bounds[2] and bounds[1] <= goal[1] <= bounds[3]):
        cx.fail("map.goal", f"expected a point inside map.bounds {_fmt_box(bounds)}, got {_fmt(goal)}")
    obs_raw = v["obstacles"]
    if obs_raw is None:
        obs_raw = []
    obs = cx.seq(obs_raw, "map.obstacles", "a list of polygons")
    obstacles = tuple(_parse_obstacle(cx, o, f"map.obstacles[{i}]", bounds) for i, o in enumerate(obs))
    return MapSpec(bounds=bounds, goal=goal, obstacles=obstacles)


def _parse_vehicles(cx: _Ctx, value, procedural: bool) -> VehicleSpec:
    v = cx.mapping(value, "vehicles")
    cx.keys(v, "vehicles", ("count", "radius", "start"))
    count = cx.integer(v["count"], "vehicles.count", minimum=1)
    radius = cx.number(v["radius"], "vehicles.radius", minimum=0.0)
    s = cx.mapping(v["start"], "vehicles.start")
    path = "vehicles.start"
    if procedural:
        cx.keys(s, path, (), ("spacing",))
        spacing = None
        if "spacing" in s:
            spacing = _parse_spacing(cx, s["spacing"], radius)
        return VehicleSpec(count, radius, StartSpec(spacing=spacing))
    cx.keys(s, path, (), ("positions", "region", "spacing"))
    has_pos, has_region = "positions" in s, "region" in s
    if has_pos and (has_region or "spacing" in s):
        cx.fail(path, "expected either 'positions' or 'region' with 'spacing', got both")
    if not has_pos and not has_region:
        cx.fail(path, "expected either 'positions' (a list of [x, y]) or 'region' and 'spacing', "
                      "got neither")
    if has_pos:
        raw = cx.seq(s["positions"], f"{path}.positions", "a list of [x, y] points")
        pos = tuple(cx.point(p, f"{path}.positions[{i}]") for i, p in enumerate(raw))
        if len(pos) != count:
            cx.fail(f"{path}.positions", f"expected exactly vehicles.count = {count} points, got {len(pos)}")
        return VehicleSpec(count, radius, StartSpec(positions=pos))
    if "spacing" not in s:
        cx.fail(f"{path}.spacing", "missing required key (a start region needs a lattice spacing)")
    region = cx.box(s["region"], f"{path}.region")
    spacing = _parse_spacing(cx, s["spacing"], radius)
    return VehicleSpec(count, radius, StartSpec(region=region, spacing=spacing))


def _parse_spacing(cx: _Ctx, value, radius: float) -> float:
    spacing = cx.number(value, "vehicles.start.spacing", minimum=0.0, strict=True)
    need = 2.0 * radius / (1.0 - 2.0 * _JITTER)
    if spacing <= need:
        cx.fail("vehicles.start.spacing",
                f"expected > 2·radius/{1 - 2 * _JITTER:g} = {need:g} m (the start jitter is up to "
                f"{_JITTER:g}·spacing per vehicle), got {spacing:g}")
    return spacing


def _parse_controller(cx: _Ctx, value, radius: float) -> ControllerSpec:
    v = cx.mapping(value, "controller")
    p = "controller"
    cx.keys(v, p, ("d", "R", "k", "u_max"), ("epsilon", "grid_resolution", "n_rays", "connectivity"))
    d = cx.number(v["d"], "controller.d", minimum=0.0, strict=True)
    R = cx.number(v["R"], "controller.R", minimum=0.0, strict=True)
    k = cx.number(v["k"], "controller.k", minimum=0.0)
    u_max = cx.number(v["u_max"], "controller.u_max", minimum=0.0, strict=True)
    eps = cx.number(v.get("epsilon", 1e-9), "controller.epsilon", minimum=0.0)
    h = cx.number(v.get("grid_resolution", 0.1), "controller.grid_resolution", minimum=0.0, strict=True)
    n_rays = cx.integer(v.get("n_rays", 64), "controller.n_rays", minimum=8)
    conn = v.get("connectivity", 4)
    if isinstance(conn, bool) or conn not in (4, 8):
        cx.fail("controller.connectivity", f"expected 4 or 8, got {_show(conn)}")
    spec = ControllerSpec(d=d, R=R, k=k, u_max=u_max, epsilon=eps, grid_resolution=h,
                          n_rays=n_rays, connectivity=int(conn))
    try:
        spec.params(radius)
    except ConfigError as e:
        msg = str(e)
        if msg.startswith("controller.") and ": " in msg and "radius" in msg:
            msg = msg.replace("radius", "vehicles.radius", 1)
        raise ConfigError(f"{cx.source}: {msg}") from None
    return spec


def _parse_dynamics(cx: _Ctx, value) -> DynamicsSpec:
    v = cx.mapping(value, "dynamics")
    if "model" not in v:
        cx.fail("dynamics.model", f"missing required key (one of {', '.join(DYNAMICS_MODELS)})")
    model = v["model"]
    if not isinstance(model, str) or model not in DYNAMICS_MODELS:
        cx.fail("dynamics.model", f"expected one of {', '.join(DYNAMICS_MODELS)}, got {_show(model)}")
    cx.keys(v, "dynamics", ("model",), DYNAMICS_KEYS.get(model, ()))
    if model != "car":
        return DynamicsSpec(model=model)
    action = v.get("action", "waypoint")
    if action not in CAR_ACTIONS:
        cx.fail("dynamics.action", f"expected one of {', '.join(CAR_ACTIONS)}, got {_show(action)}")
    kwargs = {}
    for f in dataclasses.fields(CarParams):
        if f.name in v:
            if f.type in ("int", int):
                kwargs[f.name] = cx.integer(v[f.name], f"dynamics.{f.name}", minimum=1)
            else:
                kwargs[f.name] = cx.number(v[f.name], f"dynamics.{f.name}", minimum=0.0, strict=True)
    try:
        car = CarParams(**kwargs)
    except ConfigError as exc:
        cx.fail("", str(exc))
    return DynamicsSpec(model="car", action=action, car=car)


def _parse_episode(cx: _Ctx, value) -> EpisodeSpec:
    v = cx.mapping(value, "episode")
    cx.keys(v, "episode", ("max_steps", "goal_radius"))
    return EpisodeSpec(max_steps=cx.integer(v["max_steps"], "episode.max_steps", minimum=1),
                       goal_radius=cx.number(v["goal_radius"], "episode.goal_radius", minimum=0.0,
                                             strict=True))


def _parse_reward(cx: _Ctx, value) -> RewardSpec:
    v = cx.mapping(value, "reward")
    names = tuple(f.name for f in dataclasses.fields(RewardSpec))
    cx.keys(v, "reward", (), names)
    return RewardSpec(**{k: cx.number(x, f"reward.{k}", minimum=0.0) for k, x in v.items()})


def _parse_observation(cx: _Ctx, value) -> ObservationSpec:
    v = cx.mapping(value, "observation")
    cx.keys(v, "observation", (), ("neighbours", "rays"))
    return ObservationSpec(**{k: cx.integer(x, f"observation.{k}") for k, x in v.items()})


# ============================================================================ geometric checks


def _check_geometry(cx: _Ctx, sc: Scenario) -> None:
    m = sc.map
    assert m is not None
    r = sc.vehicles.radius
    if sc.dynamics.car is not None and r < sc.dynamics.car.footprint_radius - 1e-12:
        cx.fail("vehicles.radius", f"expected at least the car's footprint circumradius "
                f"hypot(length, width)/2 = {sc.dynamics.car.footprint_radius:.4g} m, got {r:g}")
    polys = m.polygons()
    for i, poly in enumerate(polys):
        if poly.covers(shapely.Point(m.goal)):
            cx.fail("map.goal", f"{_fmt(m.goal)} lies inside map.obstacles[{i}]")
    try:
        nav = NavigationFunction(m.bounds, m.goal, polys, resolution=sc.controller.grid_resolution,
                                 inflation=r, connectivity=sc.controller.connectivity)
    except GoalError as e:
        cx.fail("map.goal", f"{e}; move the goal further from obstacles and walls")
    except ConfigError as e:
        cx.fail("controller.grid_resolution", str(e))
    object.__setattr__(sc, "_nav_cache", nav)
    s = sc.vehicles.start
    if s.positions is not None:
        _check_positions(cx, sc, nav, np.array(s.positions, dtype=float).reshape(-1, 2))
    else:
        region = s.region
        b = m.bounds
        if not (b[0] <= region[0] and b[1] <= region[1] and region[2] <= b[2] and region[3] <= b[3]):
            cx.fail("vehicles.start.region", f"expected a rectangle inside map.bounds {_fmt_box(b)}, "
                                             f"got {_fmt_box(region)}")
        pts = _lattice_candidates(m, nav, region, s.spacing, r, (0.0, 0.0), 0.0)
        if len(pts) < sc.vehicles.count:
            cx.fail("vehicles.start.region",
                    f"only {len(pts)} of vehicles.count = {sc.vehicles.count} vehicles fit in "
                    f"{_fmt_box(region)} at spacing {s.spacing:g} m (hexagonal lattice; points kept "
                    f"{2 * r + 0.5 * s.spacing:g} m = 2·radius + spacing/2 from obstacles and walls, "
                    f"admissible and reachable); enlarge the region or reduce the spacing or count")


def _check_positions(cx: _Ctx, sc: Scenario, nav: NavigationFunction, P: np.ndarray) -> None:
    m = sc.map
    r = sc.vehicles.radius
    path = "vehicles.start.positions"
    xmin, ymin, xmax, ymax = m.bounds
    polys = m.polygons()
    for i, p in enumerate(P):
        if not (xmin < p[0] < xmax and ymin < p[1] < ymax):
            cx.fail(f"{path}[{i}]", f"{_fmt(p)} is outside map.bounds {_fmt_box(m.bounds)}")
    pts = shapely.points(P)
    for j, poly in enumerate(polys):
        inside = shapely.covers(poly, pts)
        if inside.any():
            i = int(np.flatnonzero(inside)[0])
            cx.fail(f"{path}[{i}]", f"{_fmt(P[i])} lies inside map.obstacles[{j}]")
    wall = np.minimum.reduce([P[:, 0] - xmin, xmax - P[:, 0], P[:, 1] - ymin, ymax - P[:, 1]])
    for j, poly in enumerate(polys):
        dist = shapely.distance(poly, pts)
        close = dist < r
        if close.any():
            i = int(np.flatnonzero(close)[0])
            cx.fail(f"{path}[{i}]", f"{_fmt(P[i])} is {dist[i]:.3g} m from map.obstacles[{j}]: expected "
                                    f"at least vehicles.radius = {r:g} m")
    close = wall < r
    if close.any():
        i = int(np.flatnonzero(close)[0])
        cx.fail(f"{path}[{i}]", f"{_fmt(P[i])} is {wall[i]:.3g} m from the map boundary: expected at "
                                f"least vehicles.radius = {r:g} m")
    if len(P) > 1:
        D = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
        D[np.tril_indices(len(P))] = np.inf
        bad = np.argwhere(D <= 2.0 * r)
        if len(bad):
            i, j = (int(x) for x in bad[0])
            cx.fail(path, f"positions[{i}] {_fmt(P[i])} and positions[{j}] {_fmt(P[j])} are "
                          f"{D[i, j]:.3g} m apart: expected more than 2·vehicles.radius = {2 * r:g} m")
    ok = nav.is_admissible(P)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        ci, cj = nav.cell_index(P[i])
        blk = nav.blocked
        if not (blk[ci, cj] or blk[ci + 1, cj] or blk[ci, cj + 1] or blk[ci + 1, cj + 1]):
            cx.fail(f"{path}[{i}]", f"{_fmt(P[i])} is unreachable from map.goal {_fmt(m.goal)} (its "
                                    f"free region is cut off from the goal)")
        clear = float(_clearance(m, P[i:i + 1])[0])
        h = sc.controller.grid_resolution
        cx.fail(f"{path}[{i}]",
                f"{_fmt(P[i])} is not admissible for the navigation function: it must lie in a grid "
                f"cell whose 4 corner nodes are free, i.e. about vehicles.radius + 1.5·grid_resolution "
                f"= {r + 1.5 * h:.3g} m or more from obstacles and walls (here {clear:.3g} m)")
    f = nav.value(P)
    bad = ~np.isfinite(f)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        cx.fail(f"{path}[{i}]", f"{_fmt(P[i])} is unreachable from map.goal {_fmt(m.goal)} (its free "
                                f"region is cut off from the goal)")


def _start_region_side(count: int, spacing: float, radius: float) -> float:
    """Side (m) of a square start region that holds ``count`` vehicles with room to spare."""
    clear = 2.0 * radius + 0.5 * spacing
    area = 1.6 * count * spacing * spacing * math.sqrt(3.0) / 2.0
    return 2.0 * clear + math.sqrt(area) + spacing


def _check_procedural(cx: _Ctx, sc: Scenario) -> None:
    p = sc.procedural
    spacing = sc.vehicles.start.spacing
    if spacing is None:
        spacing = _default_spacing(sc.controller, sc.vehicles.radius)
    side = _start_region_side(sc.vehicles.count, spacing, sc.vehicles.radius)
    if side > 0.45 * p.size - 1.0:
        cx.fail("procedural.size", f"expected a map large enough for {sc.vehicles.count} vehicles at "
                                   f"spacing {spacing:g} m (start region side {side:.3g} m must be at most "
                                   f"0.45·size − 1 m), got {p.size:g}")


# ============================================================================ random scenarios


def generate_random_scenario(
    rng: np.random.Generator,
    *,
    count: int = 10,
    size: float = 20.0,
    n_obstacles: int = 5,
    radius: float = 0.1,
    obstacle_size: tuple[float, float] = (1.0, 2.5),
    spacing: float | None = None,
    controller: ControllerSpec | None = None,
    dynamics: DynamicsSpec | None = None,
    episode: EpisodeSpec | None = None,
    reward: RewardSpec | None = None,
    observation: ObservationSpec | None = None,
    name: str = "random",
    description: str = "",
    source: str = "<random>",
    max_tries: int = 20,
) -> Scenario:
    """A concrete random scenario on a ``size`` x ``size`` m map.

    The start region is a square in a random corner, the goal near the opposite corner;
    ``n_obstacles`` non-overlapping non-convex obstacles (:func:`voroflock_env.mapgen.random_obstacles`)
    keep clear of both.  The result is fully validated (goal reachable, start region holds the
    flock); maps that fail are redrawn (up to ``max_tries``).  Deterministic given ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
    count : int
        Vehicles.
    size : float
        Map side (m).
    n_obstacles : int
        Obstacles attempted.
    radius : float
        Vehicle radius (m).
    obstacle_size : (float, float)
        Obstacle size range (m).
    spacing : float, optional
        Start lattice pitch (m); default ``max(0.6 d, 2.5 radius)``.
    controller, dynamics, episode, reward, observation : optional
        Sections of the result (defaults: d 1, R 3, k 1, u_max 0.3; integrator;
        ``max_steps = 40·size``, ``goal_radius = 3 d``; default reward and observation).

    Raises
    ------
    ConfigError
        If the parameters cannot give a valid scenario.
    """
    from .mapgen import random_obstacles

    controller = controller or ControllerSpec(d=1.0, R=3.0, k=1.0, u_max=0.3)
    dynamics = dynamics or DynamicsSpec()
    episode = episode or EpisodeSpec(max_steps=int(40 * size), goal_radius=3.0 * controller.d)
    spacing = float(spacing) if spacing is not None else _default_spacing(controller, radius)
    side = _start_region_side(count, spacing, radius)
    if side > 0.45 * size - 1.0:
        raise ConfigError(f"{source}: procedural.size: map of {size:g} m too small for {count} vehicles "
                          f"at spacing {spacing:g} m")
    margin = 1.0
    last: Exception | None = None
    for _ in range(max_tries):
        corner = int(rng.integers(0, 4))
        sx, sy = (corner & 1), (corner >> 1) & 1          # 0: low side, 1: high side
        lo = np.array([margin, margin])
        hi = np.array([size - margin - side, size - margin - side])
        region_lo = np.where([sx, sy], hi, lo)
        region = (float(region_lo[0]), float(region_lo[1]),
                  float(region_lo[0] + side), float(region_lo[1] + side))
        gx = size - 2.0 - rng.uniform(0, 1.0) if sx == 0 else 2.0 + rng.uniform(0, 1.0)
        gy = size - 2.0 - rng.uniform(0, 1.0) if sy == 0 else 2.0 + rng.uniform(0, 1.0)
        goal = (round(float(gx), 3), round(float(gy), 3))
        polys = random_obstacles(rng, (0.0, 0.0, size, size), n_obstacles,
                                 size_range=tuple(obstacle_size),
                                 keep_clear=[shapely.Point(goal), box(*region)], clear_radius=1.0,
                                 min_gap=max(0.8, 4.0 * radius + 0.4))
        obstacles = []
        for poly in polys:
            poly = orient(shapely.set_precision(poly, 1e-6), 1.0)
            if poly.geom_type != "Polygon" or not poly.is_valid:
                continue
            obstacles.append(ObstacleSpec(
                shell=tuple((float(x), float(y)) for x, y in np.asarray(poly.exterior.coords)[:-1]),
                holes=tuple(tuple((float(x), float(y)) for x, y in np.asarray(h.coords)[:-1])
                            for h in poly.interiors)))
        sc = Scenario(name=name, map=MapSpec((0.0, 0.0, float(size), float(size)), goal, tuple(obstacles)),
                      vehicles=VehicleSpec(int(count), float(radius), StartSpec(region=region, spacing=spacing)),
                      controller=controller, dynamics=dynamics, episode=episode,
                      reward=reward or RewardSpec(), observation=observation or ObservationSpec(),
                      description=description, source=source)
        try:
            return parse_scenario(sc.to_dict(), source)
        except ConfigError as e:
            last = e
    raise ConfigError(f"{source}: procedural: no valid random map in {max_tries} tries ({last})")


# ============================================================================ loading


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (the ``scenarios/*.yaml`` package data), sorted."""
    root = resources.files("voroflock_env") / "scenarios"
    return sorted(p.name.rsplit(".", 1)[0] for p in root.iterdir()
                  if p.is_file() and p.name.endswith(".yaml"))


def builtin_path(name: str):
    """The package resource of built-in scenario ``name`` (a Traversable; a Path when installed
    as files).

    Raises
    ------
    ConfigError
        Unknown name (the message lists the built-ins).
    """
    names = builtin_names()
    if name not in names:
        raise ConfigError(f"unknown scenario {name!r}: expected one of {', '.join(names)} or a path "
                          f"to a .yaml/.yml file")
    return resources.files("voroflock_env") / "scenarios" / f"{name}.yaml"


def _load_file(path: Path, source: str) -> Scenario:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{source}: cannot read the scenario file ({e})") from None
    data = _yaml_load(text, source)
    if data is None:
        raise ConfigError(f"{source}: expected a mapping at the top level, got an empty file")
    return parse_scenario(data, source)


def load_scenario(spec) -> Scenario:
    """Load a scenario.

    Parameters
    ----------
    spec : Scenario, mapping, str or os.PathLike
        A :class:`Scenario` (returned as is), a mapping (validated with source ``"<dict>"``),
        a built-in name (:func:`builtin_names`) or a path to a ``.yaml``/``.yml`` file.

    Raises
    ------
    ConfigError
        Unknown name, missing file, malformed YAML or an invalid scenario.
    """
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, Mapping):
        return parse_scenario(spec, "<dict>")
    if isinstance(spec, str) and spec in builtin_names() and not Path(spec).suffix:
        res = builtin_path(spec)
        data = _yaml_load(res.read_text(encoding="utf-8"), str(res))
        return parse_scenario(data, str(res))
    if isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
        if path.suffix.lower() not in (".yaml", ".yml"):
            raise ConfigError(f"unknown scenario {str(spec)!r}: expected one of "
                              f"{', '.join(builtin_names())} or a path to a .yaml/.yml file")
        return _load_file(path, str(spec))
    raise ConfigError(f"scenario: expected a built-in name, a path, a mapping or a Scenario, got "
                      f"{type(spec).__name__}")
