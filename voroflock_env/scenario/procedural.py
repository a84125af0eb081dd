"""Procedural maps: seeded non-convex obstacles, and random scenarios built from them.

Obstacles
---------
:func:`star_polygon`, :func:`u_shape`, :func:`l_shape` and :func:`random_obstacle` make single
simple polygons; :func:`random_obstacles` places up to ``count`` of them without overlaps,
clear of given regions.  Used by :func:`generate_random_scenario` and by the property tests.
Every function takes a ``numpy.random.Generator`` (or none) and returns shapely geometries;
nothing here touches global state.

Random scenarios
----------------
A scenario with a ``procedural`` section (``{size: 20, obstacles: 5, obstacle_size: [1.0, 2.5]}``)
is a *template*: it has no ``map`` section and its ``vehicles.start`` is ``{spacing: S}`` only
(the generator picks the start region).  :meth:`Scenario.realize
<voroflock_env.scenario.model.Scenario.realize>` turns it into a concrete scenario with
:func:`generate_random_scenario`, from the caller's ``numpy.random.Generator``; the environment
calls it at every reset.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from ..errors import ConfigError
from .lattice import _default_spacing, _start_region_side
from .model import (
    OBSTACLE_KINDS,
    ControllerSpec,
    DynamicsSpec,
    EpisodeSpec,
    MapSpec,
    ObservationSpec,
    ObstacleSpec,
    RewardSpec,
    Scenario,
    StartSpec,
    VehicleSpec,
    _builder,
)
from .parse import parse_scenario

__all__ = ["OBSTACLE_KINDS", "star_polygon", "spiky_star", "u_shape", "l_shape", "random_obstacle",
           "random_obstacles", "generate_random_scenario"]


# ============================================================================ obstacles

def star_polygon(rng: np.random.Generator, centre, size: float, n_vertices: int | None = None) -> Polygon:
    """A random star-shaped (usually non-convex) polygon.

    Parameters
    ----------
    centre : (2,) array_like
        Centre (m).
    size : float
        Largest radius (m); radii are drawn in [0.35, 1] · size.
    n_vertices : int, optional
        Vertex count (default: 6 to 13).
    """
    n = int(n_vertices if n_vertices is not None else rng.integers(6, 14))
    # keep neighbouring vertices apart so the polygon is not needle-thin
    angles = np.linspace(0, 2 * math.pi, n, endpoint=False) + rng.uniform(-0.3, 0.3, n) * (math.pi / n)
    radii = size * rng.uniform(0.35, 1.0, n)
    pts = np.asarray(centre, float) + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    return Polygon(pts)


def spiky_star(rng: np.random.Generator, centre, size: float) -> Polygon:
    """A star with 9–13 spikes and deep notches between them (concave pockets a vehicle fits in).

    Alternating outer radii in [0.85, 1] · size and inner radii in [0.3, 0.5] · size; the
    notches are the pockets where vehicles with an uphill centroid used to stall (issue 13).
    """
    spikes = int(rng.integers(9, 14))
    n = 2 * spikes
    angles = np.linspace(0, 2 * math.pi, n, endpoint=False) + rng.uniform(0, 2 * math.pi / n)
    outer = size * rng.uniform(0.85, 1.0, spikes)
    inner = size * rng.uniform(0.3, 0.5, spikes)
    radii = np.empty(n)
    radii[0::2], radii[1::2] = outer, inner
    pts = np.asarray(centre, float) + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    return Polygon(pts)


def _rotate(poly: Polygon, angle: float, centre) -> Polygon:
    c, s = math.cos(angle), math.sin(angle)
    pts = np.asarray(poly.exterior.coords)[:-1] - centre
    pts = pts @ np.array([[c, s], [-s, c]]) + centre
    return Polygon(pts)


def u_shape(centre, width: float, depth: float, thickness: float, angle: float = 0.0) -> Polygon:
    """A U (cup) whose opening faces ``angle`` (rad; 0 = +x), centred at ``centre`` (m)."""
    cx, cy = centre
    w, t = width / 2, thickness
    # opening towards +x before rotation
    pts = [
        (cx + depth / 2, cy + w),
        (cx - depth / 2, cy + w),
        (cx - depth / 2, cy - w),
        (cx + depth / 2, cy - w),
        (cx + depth / 2, cy - w + t),
        (cx - depth / 2 + t, cy - w + t),
        (cx - depth / 2 + t, cy + w - t),
        (cx + depth / 2, cy + w - t),
    ]
    return _rotate(Polygon(pts), angle, np.array(centre, float))


def l_shape(centre, length: float, thickness: float, angle: float = 0.0) -> Polygon:
    """An L-shaped wall with arms of ``length`` (m), corner at ``centre``."""
    cx, cy = centre
    t = thickness
    pts = [(cx, cy), (cx + length, cy), (cx + length, cy + t), (cx + t, cy + t), (cx + t, cy + length), (cx, cy + length)]
    return _rotate(Polygon(pts), angle, np.array(centre, float))


def random_obstacle(rng: np.random.Generator, centre, size: float, shapes=None) -> Polygon:
    """One random non-convex obstacle of about ``size`` (m) around ``centre``.

    ``shapes``: None for a star, a U or an L with equal odds; else ``((kind, weight), ...)`` of
    :data:`OBSTACLE_KINDS`, drawn by weight.
    """
    if shapes is not None:
        kinds = [k for k, _ in shapes]
        w = np.array([float(x) for _, x in shapes])
        name = kinds[int(rng.choice(len(kinds), p=w / w.sum()))]
        kind = {"star": 0, "u": 1, "l": 2}.get(name)
        if name == "spiky_star":
            return spiky_star(rng, centre, size)
    else:
        kind = rng.integers(0, 3)
    angle = rng.uniform(0, 2 * math.pi)
    if kind == 0:
        return star_polygon(rng, centre, size)
    if kind == 1:
        width = size * rng.uniform(1.2, 2.0)
        return u_shape(centre, width, width * rng.uniform(0.5, 0.9), size * rng.uniform(0.15, 0.3), angle)
    return l_shape(centre, size * rng.uniform(1.0, 1.8), size * rng.uniform(0.2, 0.35), angle)


def random_obstacles(
    rng: np.random.Generator,
    bounds,
    count: int,
    size_range=(1.0, 3.0),
    keep_clear=(),
    clear_radius: float = 0.0,
    min_gap: float = 1.0,
    max_tries: int = 200,
    shapes=None,
) -> list[Polygon]:
    """Up to ``count`` random obstacles inside ``bounds`` that do not overlap each other.

    Parameters
    ----------
    bounds : (xmin, ymin, xmax, ymax)
        Map bounds (m); obstacles keep ``min_gap`` from the walls.
    size_range : (float, float)
        Range of obstacle sizes (m).
    keep_clear : sequence of (2,) points or shapely geometries
        Regions (e.g. the goal and the start area) that obstacles keep ``clear_radius`` from.
    min_gap : float
        Smallest gap (m) between two obstacles and between an obstacle and a wall.
    shapes : optional
        Weighted obstacle kinds (see :func:`random_obstacle`).
    """
    xmin, ymin, xmax, ymax = bounds
    clear = [shapely.Point(c) if not hasattr(c, "geom_type") else c for c in keep_clear]
    clear_zone = shapely.union_all([g.buffer(clear_radius) for g in clear]) if clear else None
    inner = shapely.box(xmin + min_gap, ymin + min_gap, xmax - min_gap, ymax - min_gap)
    placed: list[Polygon] = []
    tries = 0
    while len(placed) < count and tries < max_tries:
        tries += 1
        size = rng.uniform(*size_range)
        centre = (rng.uniform(xmin, xmax), rng.uniform(ymin, ymax))
        poly = shapely.make_valid(random_obstacle(rng, centre, size, shapes))
        if poly.geom_type != "Polygon" or not poly.is_valid or poly.area < 0.05 * size * size:
            continue
        if not inner.contains(poly):
            continue
        if clear_zone is not None and poly.intersects(clear_zone):
            continue
        if any(poly.distance(q) < min_gap for q in placed):
            continue
        placed.append(poly)
    return placed


# ============================================================================ random scenarios


@_builder
def generate_random_scenario(
    rng: np.random.Generator,
    *,
    count: int = 10,
    size: float = 20.0,
    n_obstacles: int = 5,
    radius: float = 0.1,
    obstacle_size: tuple[float, float] = (1.0, 2.5),
    shapes=None,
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
    limits=None,
) -> Scenario:
    """A concrete random scenario on a ``size`` x ``size`` m map.

    The start region is a square in a random corner, the goal near the opposite corner;
    ``n_obstacles`` non-overlapping non-convex obstacles (:func:`random_obstacles`)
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
    shapes : optional
        Weighted obstacle kinds, ``((kind, weight), ...)`` (see :func:`random_obstacle`).
    spacing : float, optional
        Start lattice pitch (m); default ``max(0.6 d, 2.5 radius)``.
    controller, dynamics, episode, reward, observation : optional
        Sections of the result (defaults: d 1, R 3, k 1, u_max 0.3; integrator;
        ``max_steps = 40·size``, ``goal_radius = 3 d``; default reward and observation).

    Raises
    ------
    ConfigError
        If the parameters cannot give a valid scenario.

    ``limits`` (a :class:`~voroflock_env.scenario.limits.ScenarioLimits`) are the input caps the
    result is validated with (default: the defaults with ``VOROFLOCK_LIMITS`` applied).
    """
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
                                 min_gap=max(0.8, 4.0 * radius + 0.4), shapes=shapes)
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
            return parse_scenario(sc.to_dict(), source, limits=limits)
        except ConfigError as e:
            last = e
    raise ConfigError(f"{source}: procedural: no valid random map in {max_tries} tries ({last})")
