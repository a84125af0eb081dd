"""Procedural maps: seeded non-convex obstacles, and random scenarios built from them.

Obstacles
---------
The shapes (:func:`star_polygon`, :func:`u_shape`, :func:`l_shape`, :func:`random_obstacle`,
:func:`random_obstacles`, ...) live in :mod:`~voroflock_env.scenario.obstacles` and are
re-exported here; the map families in :mod:`~voroflock_env.scenario.families`.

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
from .families import family_obstacles, square_symmetry
from .obstacles import l_shape, random_obstacle, random_obstacles, spiky_star, star_polygon, u_shape
from .parse import parse_scenario

__all__ = ["OBSTACLE_KINDS", "star_polygon", "spiky_star", "u_shape", "l_shape", "random_obstacle",
           "random_obstacles", "generate_random_scenario"]  # the shapes live in .obstacles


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
    families=None,
    layout: str = "corner",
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
    families : sequence of :class:`~voroflock_env.scenario.families.MapFamily`, optional
        A weighted mix of map families (:mod:`voroflock_env.scenario.families`): every try draws
        one by weight and builds its map (start at one side, goal at the other, one of the
        square's 8 symmetries).  None (default): the original generator, draw for draw.
    layout : {"corner", "across"}
        Without ``families``: the start in a random corner and the goal near the opposite one
        (``"corner"``, the original maps), or the start at the middle of the left side and the
        whole goal disc of ``episode.goal_radius`` inside the map at the right (``"across"``).
    spacing : float, optional
        Start lattice pitch (m); default ``max(0.6 d, 2.5 radius)``.
    controller, dynamics, episode, reward, observation : optional
        Sections of the result (defaults: d 1, R 3, k 1, u_max 0.3; integrator;
        ``max_steps = 40·size``, ``goal_radius = 3 d``; default reward and observation).
    limits : ScenarioLimits, optional
        The input caps the result is validated with (a
        :class:`~voroflock_env.scenario.limits.ScenarioLimits`; default: the defaults with
        ``VOROFLOCK_LIMITS`` applied).

    Raises
    ------
    ConfigError
        If the parameters cannot give a valid scenario.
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
        what = description
        if families:
            family, region, goal, polys = _family_map(rng, families, float(size), side, margin, radius, n_obstacles,
                                                      obstacle_size, shapes)
            what = f"{description} (map family: {family})".strip()
        elif layout == "across":
            region, goal, polys = _across_map(rng, float(size), side, margin, radius, n_obstacles, obstacle_size,
                                              shapes, episode.goal_radius)
        else:
            region, goal, polys = _corner_map(rng, float(size), side, margin, radius, n_obstacles, obstacle_size,
                                              shapes)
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
                      description=what, source=source)
        try:
            return parse_scenario(sc.to_dict(), source, limits=limits)
        except ConfigError as e:
            last = e
    raise ConfigError(f"{source}: procedural: no valid random map in {max_tries} tries ({last})")


def _corner_map(rng, size, side, margin, radius, n_obstacles, obstacle_size, shapes):
    """The original ``random`` map: start region in a random corner, goal near the opposite one,
    obstacles anywhere clear of both.  (start region, goal, obstacles)."""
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
    return region, goal, polys


def _across_map(rng, size, side, margin, radius, n_obstacles, obstacle_size, shapes, goal_radius):
    """The ``across`` layout: the start region at the middle of the left side (jittered), the
    goal at the right with its whole disc of ``goal_radius`` inside the map, obstacles anywhere
    clear of the start region and of the goal disc's inner half.  (start region, goal, obstacles)."""
    y0 = 0.5 * (size - side) + rng.uniform(-0.1, 0.1) * (size - side - 2.0 * margin)
    region = (margin, float(y0), margin + side, float(y0 + side))
    reach = min(goal_radius + 1.0, 0.5 * size - margin)
    gx = size - reach - rng.uniform(0.0, 0.5)
    gy = 0.5 * size + rng.uniform(-0.1, 0.1) * max(size - 2.0 * reach, 0.0)
    goal = (round(float(gx), 3), round(float(gy), 3))
    # many obstacles: enough tries that the count asked for fits when there is room for it
    polys = random_obstacles(rng, (0.0, 0.0, size, size), n_obstacles, size_range=tuple(obstacle_size),
                             keep_clear=[shapely.Point(goal).buffer(0.5 * goal_radius), box(*region)],
                             clear_radius=1.0, min_gap=max(0.8, 4.0 * radius + 0.4), shapes=shapes,
                             max_tries=max(200, 40 * n_obstacles))
    return region, goal, polys


def _family_map(rng, families, size, side, margin, radius, n_obstacles, obstacle_size, shapes):
    """A map of a family drawn by weight from ``families``: built with the start region at the
    left and the goal at the right, then turned by one of the square's 8 symmetries.
    (family name, start region, goal, obstacles)."""
    w = np.array([f.weight for f in families], dtype=float)
    family = families[int(rng.choice(len(families), p=w / w.sum()))]
    y0 = rng.uniform(margin, size - margin - side)
    region = (margin, float(y0), margin + side, float(y0 + side))
    goal = (size - 2.0 - rng.uniform(0.0, 1.0), rng.uniform(2.0, size - 2.0))
    polys = family_obstacles(rng, family, size, region, goal, radius=radius, n_obstacles=n_obstacles,
                             obstacle_size=obstacle_size, shapes=shapes)
    f = square_symmetry(int(rng.integers(0, 4)), bool(rng.integers(0, 2)), size)
    corners = f(np.array([region[:2], region[2:]]))
    region = (float(corners[:, 0].min()), float(corners[:, 1].min()), float(corners[:, 0].max()),
              float(corners[:, 1].max()))
    gx, gy = f(np.array([goal]))[0]
    frame = box(0.0, 0.0, size, size)
    out = []
    for poly in polys:
        # make_valid: a template's extreme ranges (a gap wider than the map, a cup thinner than its
        # wall) may bend a shape into itself; the validation then judges what is left
        turned = shapely.make_valid(Polygon(f(np.asarray(poly.exterior.coords)[:-1]),
                                            [f(np.asarray(h.coords)[:-1]) for h in poly.interiors]))
        turned = turned.intersection(frame)
        out.extend(g for g in getattr(turned, "geoms", [turned]) if g.geom_type == "Polygon" and g.area > 0.05)
    return family.name, region, (round(float(gx), 3), round(float(gy), 3)), out
