"""Obstacle shapes of the procedural maps: seeded non-convex polygons and their placement.

:func:`star_polygon`, :func:`spiky_star`, :func:`u_shape`, :func:`l_shape` and
:func:`random_obstacle` make single simple polygons; :func:`random_obstacles` places up to
``count`` of them without overlaps, clear of given regions.  Used by the random generator
(:mod:`~voroflock_env.scenario.procedural`), the map families
(:mod:`~voroflock_env.scenario.families`) and the property tests.  Every function takes a
``numpy.random.Generator`` (or none) and returns shapely geometries; nothing here touches global
state.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon

__all__ = ["star_polygon", "spiky_star", "u_shape", "l_shape", "random_obstacle", "random_obstacles"]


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
        # one vectorised distance call (the same distances as one call per placed obstacle)
        if placed and bool(np.any(shapely.distance(np.asarray(placed, dtype=object), poly) < min_gap)):
            continue
        placed.append(poly)
    return placed
