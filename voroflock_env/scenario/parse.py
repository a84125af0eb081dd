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
import math
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from ..controller import CENTROID_CELLS, NUMBER_RANGES, PROGRESS_RULES, expected_range, in_range
from ..dynamics.car_params import CAR_ACTIONS, CAR_MOTIONS, CarParams
from ..errors import ConfigError
from .checks import _check_geometry, _check_grid, _check_procedural
from .dialect import Point, _Ctx, _fmt, _fmt_box, _num, _show, _yaml_load
from .lattice import _JITTER, _lattice_size
from .limits import ScenarioLimits, current_limits
from .scale import parse_scale_name, scale_spec
from .model import (
    DYNAMICS_KEYS,
    DYNAMICS_MODELS,
    LAYOUTS,
    OBSTACLE_KINDS,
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

__all__ = ["parse_scenario", "load_scenario", "builtin_names", "builtin_path", "CAR_PREFIX", "CAR_CONNECTIVITY",
           "car_radius", "car_variant", "car_variant_names"]


# ============================================================================ parsing

_TOP_REQUIRED = ("name", "map", "vehicles", "controller", "dynamics", "episode")
_TOP_OPTIONAL = ("description", "reward", "observation", "procedural")


@_builder
def parse_scenario(data: Mapping, source: str = "<dict>", *,
                   limits: ScenarioLimits | None = None) -> Scenario:
    """Validate scenario data (the parsed YAML mapping) and build a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        The file's content.
    source : str
        What to name in error messages (a file path, or ``"<dict>"``).
    limits : ScenarioLimits, optional
        Input caps (default: :class:`~.limits.ScenarioLimits` with ``VOROFLOCK_LIMITS``
        applied); every cap is checked before anything it sizes is allocated.  Explicit limits
        are kept by the scenario for ``validate``, ``with_overrides`` and ``realize``.

    Raises
    ------
    ConfigError
        One line naming ``source``, the dotted field and what was expected (for a cap: the
        value, the cap and how to raise it).
    """
    # extreme coordinates (1e300) are rejected with a message, not with numpy/shapely warnings
    with np.errstate(all="ignore"):
        return _parse(data, source, limits)


def _parse(data: Mapping, source: str, limits: ScenarioLimits | None) -> Scenario:
    cx = _Ctx(source, current_limits(limits))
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
    if map_ is not None:
        _check_grid(cx, map_.bounds, map_.goal, controller.grid_resolution)
    else:
        _check_grid(cx, (0.0, 0.0, procedural.size, procedural.size), None, controller.grid_resolution)
    dynamics = _parse_dynamics(cx, data["dynamics"])
    b = map_.bounds if map_ is not None else (0.0, 0.0, procedural.size, procedural.size)
    episode = _parse_episode(cx, data["episode"], math.hypot(b[2] - b[0], b[3] - b[1]),
                             "map" if map_ is not None else "procedural map")
    reward = _parse_reward(cx, data.get("reward", {}))
    observation = _parse_observation(cx, data.get("observation", {}))
    sc = Scenario(name=name, map=map_, vehicles=vehicles, controller=controller, dynamics=dynamics,
                  episode=episode, reward=reward, observation=observation, description=description,
                  procedural=procedural, source=source)
    if limits is not None:
        object.__setattr__(sc, "_input_limits", limits)
    if procedural is None:
        _check_geometry(cx, sc)
    else:
        _check_procedural(cx, sc)
    return sc


def _parse_procedural(cx: _Ctx, value) -> ProceduralSpec:
    v = cx.mapping(value, "procedural")
    cx.keys(v, "procedural", (), ("size", "obstacles", "obstacle_size", "shapes", "families", "layout"))
    d = ProceduralSpec()
    size = cx.number(v.get("size", d.size), "procedural.size", minimum=0.0, strict=True)
    n = cx.integer(v.get("obstacles", d.obstacles), "procedural.obstacles", cap=cx.limits.obstacles,
                   limit="obstacles", unit=" obstacles")
    os_ = cx.seq(v.get("obstacle_size", list(d.obstacle_size)), "procedural.obstacle_size",
                 "[min, max] obstacle size")
    if len(os_) != 2:
        cx.fail("procedural.obstacle_size", f"expected [min, max] (2 numbers), got {_show(os_)}")
    lo = cx.number(os_[0], "procedural.obstacle_size[0]", minimum=0.0, strict=True)
    hi = cx.number(os_[1], "procedural.obstacle_size[1]", minimum=0.0, strict=True)
    if lo > hi:
        cx.fail("procedural.obstacle_size", f"expected min <= max, got {_show(os_)}")
    shapes = None
    if "shapes" in v:
        raw = cx.mapping(v["shapes"], "procedural.shapes")
        if not raw:
            cx.fail("procedural.shapes", f"expected a mapping of obstacle kinds ({', '.join(OBSTACLE_KINDS)}) "
                                         "to weights, got an empty one")
        cx.keys(raw, "procedural.shapes", (), OBSTACLE_KINDS)
        shapes = tuple((str(kind), cx.number(w, f"procedural.shapes.{kind}", minimum=0.0))
                       for kind, w in raw.items())
        if not any(w > 0 for _, w in shapes):
            cx.fail("procedural.shapes", f"expected at least one positive weight, got {_show(dict(raw))}")
    families = _parse_families(cx, v["families"]) if "families" in v else None
    layout = v.get("layout", d.layout)
    if not isinstance(layout, str) or layout not in LAYOUTS:
        cx.fail("procedural.layout", f"expected one of {', '.join(LAYOUTS)}, got {_show(layout)}")
    if families is not None and layout != d.layout:
        cx.fail("procedural.layout", f"expected {d.layout} (or no layout) with procedural.families: each "
                                     f"family places its own start and goal, got {_show(layout)}")
    return ProceduralSpec(size=size, obstacles=n, obstacle_size=(lo, hi), shapes=shapes, families=families,
                          layout=layout)


def _parse_families(cx: _Ctx, value) -> tuple:
    """``procedural.families``: ``{family: weight}`` or ``{family: {weight: w, param: [lo, hi], ...}}``."""
    from .families import FAMILY_PARAMS, INTEGER_PARAMS, MAP_FAMILIES, SHARE_PARAMS, SIGNED_PARAMS, MapFamily

    raw = cx.mapping(value, "procedural.families")
    if not raw:
        cx.fail("procedural.families", f"expected a mapping of map families ({', '.join(MAP_FAMILIES)}), got {{}}")
    cx.keys(raw, "procedural.families", (), MAP_FAMILIES)
    out = []
    for name in raw:  # file order: the draw order of the mix
        path = f"procedural.families.{name}"
        spec = raw[name]
        if not isinstance(spec, dict):
            out.append(MapFamily(str(name), cx.number(spec, path, minimum=0.0)))
            continue
        spec = cx.mapping(spec, path)
        cx.keys(spec, path, (), ("weight",) + tuple(FAMILY_PARAMS[name]))
        weight = cx.number(spec.get("weight", 1.0), f"{path}.weight", minimum=0.0)
        params = []
        for key in FAMILY_PARAMS[name]:
            if key not in spec:
                continue
            kp = f"{path}.{key}"
            item = spec[key]
            pair = cx.seq(item, kp, "[min, max]") if isinstance(item, (list, tuple)) else [item, item]
            if len(pair) != 2:
                cx.fail(kp, f"expected [min, max] (2 numbers) or one number, got {_show(item)}")
            if key in INTEGER_PARAMS:
                lo, hi = (cx.integer(x, f"{kp}[{i}]", minimum=1 if key == "gaps" else 0, cap=cx.limits.obstacles,
                                     limit="obstacles") for i, x in enumerate(pair))
            elif key in SIGNED_PARAMS:
                lo, hi = (cx.number(x, f"{kp}[{i}]") for i, x in enumerate(pair))
            else:
                lo, hi = (cx.number(x, f"{kp}[{i}]", minimum=0.0, strict=key not in SHARE_PARAMS and key != "taper")
                          for i, x in enumerate(pair))
            if key in SHARE_PARAMS and hi > 1.0:
                cx.fail(kp, f"expected a share in [0, 1], got {_show(item)}")
            if lo > hi:
                cx.fail(kp, f"expected min <= max, got {_show(item)}")
            params.append((key, (lo, hi)))
        out.append(MapFamily(str(name), weight, tuple(params)))
    if not any(f.weight > 0 for f in out):
        cx.fail("procedural.families", f"expected at least one positive weight, got {_show(dict(raw))}")
    return tuple(out)


def _parse_ring(cx: _Ctx, value, path: str, budget: list) -> tuple[Point, ...]:
    """One ring; ``budget`` is ``[vertices left for this obstacle, vertices left in all]``."""
    raw = cx.seq(value, path, "a list of [x, y] vertices")
    lim = cx.limits
    if len(raw) > budget[0]:
        used = lim.polygon_vertices - budget[0]
        cx.over(path, f"{len(raw) + used:,} vertices in one obstacle", lim.polygon_vertices,
                "polygon_vertices")
    if len(raw) > budget[1]:
        cx.over(path, f"{len(raw) + lim.total_vertices - budget[1]:,} obstacle vertices in all",
                lim.total_vertices, "total_vertices")
    budget[0] -= len(raw)
    budget[1] -= len(raw)
    pts = [cx.point(p, f"{path}[{i}]") for i, p in enumerate(raw)]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]                                   # closing vertex written out
    distinct = {p for p in pts}
    if len(distinct) < 3:
        cx.fail(path, f"expected a polygon with at least 3 distinct vertices, got {len(distinct)}")
    return tuple(pts)


def _parse_obstacle(cx: _Ctx, value, path: str, bounds, total_left: list) -> ObstacleSpec:
    """One obstacle; ``total_left`` is ``[vertices left for all obstacles]``, updated."""
    budget = [cx.limits.polygon_vertices, total_left[0]]
    if isinstance(value, Mapping):
        cx.mapping(value, path)
        cx.keys(value, path, ("shell",), ("holes",))
        shell = _parse_ring(cx, value["shell"], f"{path}.shell", budget)
        holes_raw = cx.seq(value.get("holes", []), f"{path}.holes", "a list of rings")
        holes = tuple(_parse_ring(cx, h, f"{path}.holes[{j}]", budget) for j, h in enumerate(holes_raw))
    else:
        shell = _parse_ring(cx, value, path, budget)
        holes = ()
    total_left[0] = budget[1]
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
    obs = cx.seq(obs_raw, "map.obstacles", "a list of polygons", cap=cx.limits.obstacles,
                 limit="obstacles", items="obstacles")
    left = [cx.limits.total_vertices]
    obstacles = tuple(_parse_obstacle(cx, o, f"map.obstacles[{i}]", bounds, left) for i, o in enumerate(obs))
    return MapSpec(bounds=bounds, goal=goal, obstacles=obstacles)


def _parse_vehicles(cx: _Ctx, value, procedural: bool) -> VehicleSpec:
    v = cx.mapping(value, "vehicles")
    cx.keys(v, "vehicles", ("count", "radius", "start"))
    count = cx.integer(v["count"], "vehicles.count", minimum=1, cap=cx.limits.vehicles,
                       limit="vehicles", unit=" vehicles")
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
        raw = cx.seq(s["positions"], f"{path}.positions", "a list of [x, y] points",
                     cap=cx.limits.vehicles, limit="vehicles", items="points")
        pos = tuple(cx.point(p, f"{path}.positions[{i}]") for i, p in enumerate(raw))
        if len(pos) != count:
            cx.fail(f"{path}.positions", f"expected exactly vehicles.count = {count} points, got {len(pos)}")
        return VehicleSpec(count, radius, StartSpec(positions=pos))
    if "spacing" not in s:
        cx.fail(f"{path}.spacing", "missing required key (a start region needs a lattice spacing)")
    region = cx.box(s["region"], f"{path}.region")
    spacing = _parse_spacing(cx, s["spacing"], radius)
    points = _lattice_size(region, spacing)
    if points > cx.limits.start_lattice:
        cx.over(f"{path}.spacing", f"the start lattice of region {_fmt_box(region)} at spacing "
                f"{spacing:g} m would have {_count(points)} points", cx.limits.start_lattice,
                "start_lattice")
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
    cx.keys(v, p, ("d", "R", "k", "u_max"), ("epsilon", "grid_resolution", "n_rays", "connectivity",
                                                   "progress", "step_gain", "centroid_cell"))
    default = {f.name: f.default for f in dataclasses.fields(ControllerSpec)}

    def number(name):  # in ControllerParams' range (NUMBER_RANGES), named by this file and field
        value = cx.number(v.get(name, default[name]), f"controller.{name}")
        if not in_range(name, value):
            cx.fail(f"controller.{name}", f"expected {expected_range(name)}, got {_show(v[name])}")
        return value

    d, R, k, u_max, eps, gain = (number(name) for name in ("d", "R", "k", "u_max", "epsilon", "step_gain"))
    h = cx.number(v.get("grid_resolution", default["grid_resolution"]), "controller.grid_resolution",
                  minimum=0.0, strict=True)
    n_rays = cx.integer(v.get("n_rays", default["n_rays"]), "controller.n_rays",
                        minimum=int(NUMBER_RANGES["n_rays"][0]), cap=cx.limits.rays, limit="rays", unit=" rays")
    conn = v.get("connectivity", default["connectivity"])
    if isinstance(conn, bool) or conn not in (4, 8):
        cx.fail("controller.connectivity", f"expected 4 or 8, got {_show(conn)}")
    progress = v.get("progress", default["progress"])
    if not isinstance(progress, str) or progress not in PROGRESS_RULES:
        cx.fail("controller.progress", f"expected one of {', '.join(PROGRESS_RULES)}, got {_show(progress)}")
    cell = v.get("centroid_cell")
    if cell is not None and (not isinstance(cell, str) or cell not in CENTROID_CELLS):
        cx.fail("controller.centroid_cell", f"expected one of {', '.join(CENTROID_CELLS)}, got {_show(cell)}")
    spec = ControllerSpec(d=d, R=R, k=k, u_max=u_max, epsilon=eps, grid_resolution=h,
                          n_rays=n_rays, connectivity=int(conn), progress=progress, step_gain=gain,
                          centroid_cell=cell)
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
    motion = v.get("motion", "stop")
    if not isinstance(motion, str) or motion not in CAR_MOTIONS:
        cx.fail("dynamics.motion", f"expected one of {', '.join(CAR_MOTIONS)}, got {_show(motion)}")
    kwargs = {}
    for f in dataclasses.fields(CarParams):
        if f.name in v:
            if f.type in ("int", int):
                kwargs[f.name] = cx.integer(v[f.name], f"dynamics.{f.name}", minimum=1)
            else:
                kwargs[f.name] = cx.number(v[f.name], f"dynamics.{f.name}", minimum=0.0, strict=True)
    defaults = CarParams()
    _check_physics_steps(cx, {f.name: kwargs.get(f.name, getattr(defaults, f.name))
                              for f in dataclasses.fields(CarParams)})
    try:
        car = CarParams(**kwargs)
    except ConfigError as exc:
        cx.fail("", str(exc))
    return DynamicsSpec(model="car", action=action, car=car, motion=motion)


def _check_physics_steps(cx: _Ctx, car: dict) -> None:
    """pymunk steps per env step: substeps x control_period / physics_dt (waypoint actions) and
    substeps x action_repeat (actuator actions), both capped by ``physics_steps``.  ``car``:
    the CarParams fields (validated numbers), checked before CarParams is built."""
    cap = cx.limits.physics_steps
    sub = float(car["substeps"])
    with np.errstate(over="ignore"):
        per_control = float(np.float64(car["control_period"]) / np.float64(car["physics_dt"]))
    for other, factor, default, text in (
            ("control_period", per_control, 200.0,
             f"{_count(per_control)} physics steps per control period (control_period "
             f"{_num(car['control_period'])} s / physics_dt {_num(car['physics_dt'])} s)"),
            ("action_repeat", float(car["action_repeat"]), 10.0,
             f"{_count(car['action_repeat'])} physics steps per action (action_repeat)")):
        total = sub * factor
        if not total <= cap:
            # name the factor furthest above its default (substeps: 2)
            field = "substeps" if sub / 2.0 >= factor / default else other
            cx.over(f"dynamics.{field}", f"{_count(sub)} substeps x {text} = {_count(total)} pymunk "
                    f"steps per env step", cap, "physics_steps")


def _count(n) -> str:
    """A count for messages: ``1,234,567``, or ``1.2e+20`` when astronomical."""
    n = float(n)
    if not math.isfinite(n):
        return "infinitely many"
    return f"{int(round(n)):,}" if n < 1e15 else f"{n:.3g}"


def _parse_episode(cx: _Ctx, value, diagonal: float, what: str = "map") -> EpisodeSpec:
    v = cx.mapping(value, "episode")
    cx.keys(v, "episode", ("max_steps", "goal_radius"))
    max_steps = cx.integer(v["max_steps"], "episode.max_steps", minimum=1, cap=cx.limits.max_steps,
                           limit="max_steps", unit=" steps")
    goal_radius = cx.number(v["goal_radius"], "episode.goal_radius", minimum=0.0, strict=True)
    if goal_radius > diagonal:
        # the goal is in the map, so every point of the map is within the diagonal of it: a
        # larger radius means nothing
        cx.fail("episode.goal_radius", f"expected at most the {what} diagonal {diagonal:.4g} m (every "
                f"point of the map is that close to the goal), got {_num(goal_radius)}")
    return EpisodeSpec(max_steps=max_steps, goal_radius=goal_radius)


def _parse_reward(cx: _Ctx, value) -> RewardSpec:
    v = cx.mapping(value, "reward")
    names = tuple(f.name for f in dataclasses.fields(RewardSpec))
    cx.keys(v, "reward", (), names)
    return RewardSpec(**{k: cx.number(x, f"reward.{k}", minimum=0.0) for k, x in v.items()})


def _parse_observation(cx: _Ctx, value) -> ObservationSpec:
    v = cx.mapping(value, "observation")
    cx.keys(v, "observation", (), ("neighbours", "rays"))
    caps = {"neighbours": (cx.limits.neighbours, "neighbours", " neighbours"),
            "rays": (cx.limits.observation_rays, "observation_rays", " rays")}
    return ObservationSpec(**{k: cx.integer(x, f"observation.{k}", cap=caps[k][0], limit=caps[k][1],
                                            unit=caps[k][2]) for k, x in v.items()})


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
        raise ConfigError(f"unknown scenario {_show(name)}: expected one of {', '.join(names)} or a path "
                          f"to a .yaml/.yml file")
    return resources.files("voroflock_env") / "scenarios" / f"{name}.yaml"


def _load_file(path: Path, source: str, limits: ScenarioLimits | None) -> Scenario:
    lim = current_limits(limits)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(lim.yaml_bytes + 1)      # never more than the cap (also for devices)
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such scenario file") from None
    except OSError as e:
        raise ConfigError(f"{source}: cannot read the scenario file ({_cut_error(e)})") from None
    if len(raw) > lim.yaml_bytes:
        raise ConfigError(f"{source}: the file is larger than the cap of {lim.yaml_bytes:,} bytes "
                          f"({lim.hint('yaml_bytes')})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{source}: cannot read the scenario file ({_cut_error(e)})") from None
    data = _yaml_load(text, source, lim)
    if data is None:
        raise ConfigError(f"{source}: expected a mapping at the top level, got an empty file")
    return parse_scenario(data, source, limits=limits)


def _cut_error(e: Exception) -> str:
    text = str(e).replace("\n", " ")
    return text if len(text) <= 200 else text[:197] + "..."


#: Prefix of the car variants of the integrator built-ins: ``car-random`` is :func:`car_variant`
#: of ``random``.
CAR_PREFIX = "car-"
#: Step budget of a car variant, in units of the integrator scenario's (the cars' steps-to-gather
#: target is 1.5x the integrators').
CAR_STEP_BUDGET = 1.5
#: Radius of a car variant's vehicles beyond the footprint's circumradius (m), and the start
#: spacing beyond two radii (m).
CAR_RADIUS_SLACK = 0.005
CAR_SPACING_SLACK = 0.1
#: The navigation grid's connectivity in a car variant: 8 (Dijkstra with diagonal moves), not the
#: paper's 4.  The 4-connected f is an L1 (staircase) distance: where the geodesic bends, a car on
#: it sees every turn of its 0.5 m radius as uphill (a quarter turn gains as much along one axis
#: as it climbs along the other), and with no reachable descent it stands for ever (car-u-trap,
#: car-two-gaps; docs/decisions/2026-12-25-cars-8-connected-f.md).  Integrators turn on the spot and keep the paper's choice.
CAR_CONNECTIVITY = 8


def car_radius(scenario: Scenario) -> float:
    """The vehicle radius of ``scenario`` on the default car: at least the footprint's
    circumradius + :data:`CAR_RADIUS_SLACK` (m), so that "centre in W_i" keeps the body free."""
    return max(float(scenario.vehicles.radius), round(CarParams().footprint_radius + CAR_RADIUS_SLACK, 3))


def car_variant(scenario: Scenario) -> Scenario:
    """The car version of an integrator scenario, re-validated (same map, goal and controller).

    Waypoint-mode cars with the default :class:`~voroflock_env.dynamics.car_params.CarParams`; the
    vehicle radius at least the car's footprint circumradius + :data:`CAR_RADIUS_SLACK` (so that
    "centre in W_i" keeps the body in the free set); a lattice start (region or procedural) with
    spacing at least ``2 r +`` :data:`CAR_SPACING_SLACK`; explicit start positions are kept (the
    validation rejects them if they no longer fit); ``episode.max_steps`` times
    :data:`CAR_STEP_BUDGET`; the 8-connected navigation function (:data:`CAR_CONNECTIVITY`);
    named ``car-NAME``.  A car scenario is returned as is.
    """
    if scenario.dynamics.model == "car":
        return scenario
    radius = car_radius(scenario)
    over = {"name": CAR_PREFIX + scenario.name, "dynamics": {"model": "car", "action": "waypoint"},
            "vehicles.radius": radius, "controller.connectivity": CAR_CONNECTIVITY,
            "episode.max_steps": int(math.ceil(CAR_STEP_BUDGET * scenario.episode.max_steps))}
    spacing = scenario.vehicles.start.spacing
    if spacing is not None and spacing < 2.0 * radius + CAR_SPACING_SLACK:
        over["vehicles.start.spacing"] = round(2.0 * radius + CAR_SPACING_SLACK, 3)
    return scenario.with_overrides(over)


def car_variant_names() -> list[str]:
    """``car-NAME`` for every integrator built-in, sorted."""
    out = []
    for name in builtin_names():
        res = builtin_path(name)
        data = _yaml_load(res.read_text(encoding="utf-8"), str(res), current_limits())
        if (data.get("dynamics") or {}).get("model") != "car":  # the YAML only: no map is built
            out.append(CAR_PREFIX + name)
    return sorted(out)


def load_scenario(spec, *, limits: ScenarioLimits | None = None) -> Scenario:
    """Load a scenario.

    Parameters
    ----------
    spec : Scenario, mapping, str or os.PathLike
        A :class:`Scenario` (returned as is), a mapping (validated with source ``"<dict>"``),
        a built-in name (:func:`builtin_names`), the car variant of an integrator built-in
        (``car-NAME``, :func:`car_variant`), a member of the scale family (``scale-N-O``, and its
        car variant ``car-scale-N-O``: :mod:`voroflock_env.scenario.scale`) or a path to a
        ``.yaml``/``.yml`` file.
    limits : ScenarioLimits, optional
        Input caps (see :func:`parse_scenario`); default: the defaults with ``VOROFLOCK_LIMITS``
        applied.

    Raises
    ------
    ConfigError
        Unknown name, missing file, malformed YAML, an input over a cap or an invalid scenario.
    """
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, Mapping):
        return parse_scenario(spec, "<dict>", limits=limits)
    if isinstance(spec, str) and spec in builtin_names() and not Path(spec).suffix:
        res = builtin_path(spec)
        data = _yaml_load(res.read_text(encoding="utf-8"), str(res), limits)
        return parse_scenario(data, str(res), limits=limits)
    if isinstance(spec, str) and parse_scale_name(spec) is not None:
        return parse_scenario(scale_spec(*parse_scale_name(spec)), spec, limits=limits)
    if isinstance(spec, str) and spec.startswith(CAR_PREFIX) and not Path(spec).suffix \
            and (spec[len(CAR_PREFIX):] in builtin_names() or parse_scale_name(spec[len(CAR_PREFIX):])):
        base = load_scenario(spec[len(CAR_PREFIX):], limits=limits)
        if base.dynamics.model == "car":
            raise ConfigError(f"unknown scenario {_show(spec)}: {base.name} already has car dynamics "
                              f"(car variants: {', '.join(car_variant_names())})")
        return car_variant(base)
    if isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
        if path.suffix.lower() not in (".yaml", ".yml"):
            raise ConfigError(f"unknown scenario {str(spec)[:300]!r}: expected one of "
                              f"{', '.join(builtin_names())}, {CAR_PREFIX}NAME for an integrator one, "
                              f"scale-N-O (N vehicles, O obstacles) or a path to a .yaml/.yml file")
        return _load_file(path, str(spec), limits)
    raise ConfigError(f"scenario: expected a built-in name, a path, a mapping or a Scenario, got "
                      f"{type(spec).__name__}")
