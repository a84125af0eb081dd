"""From data to a validated :class:`~voroflock_env.scenario.model.Scenario`: the parser and the loaders.

:func:`parse_scenario` validates a parsed YAML mapping section by section (the ``_parse_*``
functions: required and allowed keys, types and ranges, obstacles as valid simple polygons
inside the bounds), builds the specs, then runs the geometric checks of :mod:`.checks`.
:func:`load_scenario` accepts a :class:`Scenario`, a mapping, a built-in name
(:func:`builtin_names`: the ``voroflock_env/scenarios/*.yaml`` package data) or a path to a
``.yaml``/``.yml`` file, read in the dialect of :mod:`.dialect`.

Required sections: ``name``, ``map``, ``vehicles``, ``controller``, ``dynamics``, ``episode``
(``map`` is replaced by ``procedural`` in templates); unknown keys are errors.  Every problem
raises :class:`~voroflock_env.errors.ConfigError` with one line ``SOURCE: FIELD: what was
expected, got what``, e.g. ``configs/x.yaml: vehicles.count: expected a positive integer, got -3``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

import shapely
from shapely.geometry import Polygon, box

from ..dynamics.car_params import CAR_ACTIONS, CarParams
from ..errors import ConfigError
from .checks import _check_geometry, _check_procedural
from .dialect import Point, _Ctx, _fmt, _fmt_box, _show, _yaml_load
from .lattice import _JITTER
from .model import (
    DYNAMICS_KEYS,
    DYNAMICS_MODELS,
    ControllerSpec,
    DynamicsSpec,
    EpisodeSpec,
    MapSpec,
    ObservationSpec,
    ObstacleSpec,
    ProceduralSpec,
    RewardSpec,
    Scenario,
    StartSpec,
    VehicleSpec,
    _builder,
)

__all__ = ["parse_scenario", "load_scenario", "builtin_names", "builtin_path"]


# ============================================================================ parsing

_TOP_REQUIRED = ("name", "map", "vehicles", "controller", "dynamics", "episode")
_TOP_OPTIONAL = ("description", "reward", "observation", "procedural")


@_builder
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
