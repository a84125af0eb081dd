"""Procedural map families: seeded generators of the map kinds a flock must get through.

A template's ``procedural.families`` draws each map from a weighted mix of families (the
``random`` template has none and keeps its maps draw for draw):

===========  =====================================================================================
family       the map (start region on one side, goal on the other)
===========  =====================================================================================
scatter      the ``random`` generator: ``procedural.obstacles`` stars, U's and L's anywhere
gaps         a wall across the map, slanted up to ``slant`` rad, with ``gaps`` openings of
             ``gap_width`` m (distant gaps split the flock)
corridor     a barrier ``length`` m deep across the map with one channel of ``width`` m whose mouths
             widen by ``taper`` (a funnel, then the squeeze)
trap         a U or C (share ``c_share`` of C's) of ``width`` x ``depth`` m (a C: a ring of outer
             diameter ``width``) and wall ``thickness`` on the line from the start to the goal, open
             towards the start: the local-minimum trap
forest       ``count`` irregular (star) and spiky-star polygons of ``size`` m (share ``spiky``)
mixed        a ``gaps``, ``corridor`` or ``trap`` barrier (their default parameters) and a forest of
             ``count`` obstacles
===========  =====================================================================================

Parameters are ``[lo, hi]`` ranges drawn uniformly per map (integers for counts); a template
overrides any of them per family, e.g. ``families: {gaps: {weight: 2, gap_width: [1.2, 2.0]},
trap: 1}``.  Held-out evaluation maps are families with parameter ranges (and seeds) training
never saw: the built-ins ``heldout-<family>``.

Every map is built in a canonical frame (start at the left, goal at the right), then turned by a
random symmetry of the square (one of 8), and validated like every scenario (goal reachable,
start region clear); a map that fails is redrawn.  Deterministic given the Generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from .obstacles import random_obstacles, u_shape

__all__ = ["MAP_FAMILIES", "FAMILY_PARAMS", "INTEGER_PARAMS", "MapFamily", "family_obstacles"]

#: Default parameter ranges of every family (m, rad or counts).
FAMILY_PARAMS: dict[str, dict[str, tuple[float, float]]] = {
    "scatter": {},
    "gaps": {"gaps": (1, 3), "gap_width": (1.5, 3.0), "thickness": (0.5, 1.2), "slant": (-0.3, 0.3)},
    "corridor": {"width": (1.2, 2.5), "length": (2.0, 6.0), "taper": (0.0, 1.0)},
    "trap": {"width": (4.0, 7.0), "depth": (2.5, 5.0), "thickness": (0.4, 0.8), "c_share": (0.5, 0.5)},
    "forest": {"count": (8, 20), "size": (0.6, 1.6), "spiky": (0.5, 0.5)},
    "mixed": {"count": (3, 8)},
}
#: The families, in documentation order.
MAP_FAMILIES: tuple[str, ...] = tuple(FAMILY_PARAMS)
#: Parameters drawn as integers.
INTEGER_PARAMS = frozenset({"gaps", "count"})
#: Parameters that must lie in [0, 1] (shares).
SHARE_PARAMS = frozenset({"c_share", "spiky"})
#: Parameters that may be negative.
SIGNED_PARAMS = frozenset({"slant"})


@dataclass(frozen=True)
class MapFamily:
    """One family of a template's mix: its name, weight and parameter ranges (overrides of
    :data:`FAMILY_PARAMS`, as ``((key, (lo, hi)), ...)``)."""

    name: str
    weight: float = 1.0
    params: tuple[tuple[str, tuple[float, float]], ...] = ()

    def ranges(self) -> dict[str, tuple[float, float]]:
        """All parameter ranges: the defaults with this family's overrides."""
        out = dict(FAMILY_PARAMS[self.name])
        out.update(dict(self.params))
        return out


def _draw(rng: np.random.Generator, rng_range, integer: bool):
    lo, hi = rng_range
    if integer:
        return int(rng.integers(int(round(lo)), int(round(hi)) + 1))
    return float(lo if hi <= lo else rng.uniform(lo, hi))


def _between(rng, lo: float, hi: float) -> float:
    """Uniform in [lo, hi]; the middle where a template's extreme ranges leave no room (the
    validation then decides whether the map is usable)."""
    return float(rng.uniform(lo, hi)) if hi > lo else 0.5 * (lo + hi)


def _params(rng, family: MapFamily) -> dict:
    return {k: _draw(rng, r, k in INTEGER_PARAMS) for k, r in sorted(family.ranges().items())}


# ------------------------------------------------------------------------------ the barriers
# All in the canonical frame: the map [0, S]², start region at the left, goal at the right;
# ``x_lo, x_hi`` bound the band a barrier may occupy.


def _band_wall(centre_x: float, size: float, thickness: float, slant: float, pieces) -> list[Polygon]:
    """Pieces ``[(t0, t1), ...]`` (m along the wall's axis from its lower end) of a wall of
    ``thickness`` through (centre_x, size/2), turned by ``slant`` from the vertical, clipped to the map."""
    half = 0.5 * size / max(math.cos(slant), 0.5) + thickness
    axis = np.array([math.sin(slant), math.cos(slant)])  # from the lower end upwards
    mid = np.array([centre_x, 0.5 * size])
    start = mid - half * axis
    bounds = box(0.0, 0.0, size, size)
    out = []
    for t0, t1 in pieces:
        seg = LineString([start + t0 * axis, start + t1 * axis]).buffer(0.5 * thickness, cap_style="flat")
        part = seg.intersection(bounds)
        if part.geom_type == "Polygon" and part.area > 0.05:
            out.append(part)
    return out


def _gaps(rng, size, x_lo, x_hi, p, width_range) -> list[Polygon]:
    slant = p["slant"]
    t = p["thickness"]
    length = size / max(math.cos(slant), 0.5) + 2 * t  # the axis length of _band_wall
    n = max(1, p["gaps"])
    widths = np.array([_draw(rng, width_range, False) for _ in range(n)])  # each gap its own width
    # gap centres along the axis, inside the map, pieces of wall ≥ 1 m between them
    inner_lo, inner_hi = t + 1.0, length - t - 1.0
    for _ in range(100):
        centres = np.sort([_between(rng, inner_lo, inner_hi) for _ in range(n)])
        edges = np.concatenate([[0.0], np.ravel(np.stack([centres - widths / 2, centres + widths / 2], 1)), [length]])
        if np.all(np.diff(edges)[::2] >= 1.0):
            break
    else:
        centres = np.linspace(inner_lo, inner_hi, n + 2)[1:-1]
        edges = np.concatenate([[0.0], np.ravel(np.stack([centres - widths / 2, centres + widths / 2], 1)), [length]])
    pieces = list(zip(edges[0::2], edges[1::2]))
    return _band_wall(_between(rng, x_lo + t, x_hi - t), size, t, slant, pieces)


def _corridor(rng, size, x_lo, x_hi, p) -> list[Polygon]:
    L = min(p["length"], max(x_hi - x_lo - 0.5, 0.5))
    hw = 0.5 * p["width"]
    mouth = hw * (1.0 + p["taper"])
    x0 = _between(rng, x_lo, x_hi - L)
    x1, xm = x0 + L, x0 + 0.5 * L
    c = _between(rng, 1.5 + mouth, size - 1.5 - mouth)
    upper = Polygon([(x0, size), (x0, c + mouth), (xm, c + hw), (x1, c + mouth), (x1, size)])
    lower = Polygon([(x0, 0.0), (x1, 0.0), (x1, c - mouth), (xm, c - hw), (x0, c - mouth)])
    return [upper, lower]


def _trap(rng, size, start_centre, goal, p) -> list[Polygon]:
    start_centre, goal = np.asarray(start_centre, float), np.asarray(goal, float)
    centre = start_centre + rng.uniform(0.45, 0.6) * (goal - start_centre)
    towards_start = math.atan2(*(start_centre - centre)[::-1])
    w, depth, t = p["width"], p["depth"], p["thickness"]
    t = min(t, 0.3 * w, 0.5 * depth)  # any ranges a template allows still give a cup, not a knot
    if rng.uniform() < p["c_share"]:
        # a C: a ring sector of outer radius w/2 open by 100–140° towards the start
        r_out = 0.5 * w
        r_in = r_out - t
        opening = rng.uniform(math.radians(100), math.radians(140))
        ang = towards_start + np.linspace(0.5 * opening, 2 * math.pi - 0.5 * opening, 48)
        outer = np.stack([np.cos(ang), np.sin(ang)], 1) * r_out
        inner = np.stack([np.cos(ang[::-1]), np.sin(ang[::-1])], 1) * r_in
        return [Polygon(centre + np.concatenate([outer, inner]))]
    return [u_shape(tuple(centre), w, depth, t, towards_start)]


def family_obstacles(rng: np.random.Generator, family: MapFamily, size: float, region, goal, *, radius: float,
                     n_obstacles: int, obstacle_size, shapes) -> list[Polygon]:
    """The obstacles of one map of ``family`` in the canonical frame (start ``region`` at the
    left, ``goal`` at the right), before the symmetry and the validation."""
    p = _params(rng, family)
    ranges = family.ranges()
    min_gap = max(0.8, 4.0 * radius + 0.4)
    x_lo, x_hi = region[2] + 2.0, goal[0] - 2.0
    start_centre = (0.5 * (region[0] + region[2]), 0.5 * (region[1] + region[3]))
    clear = [shapely.Point(goal), box(*region)]
    bounds = (0.0, 0.0, size, size)

    def barrier(kind):
        # its own family: the template's ranges; inside ``mixed``: the family's defaults
        own = MapFamily(kind) if family.name == "mixed" else family
        q = p if own is family else _params(rng, own)
        if kind == "gaps":
            return _gaps(rng, size, x_lo, x_hi, q, own.ranges()["gap_width"])
        if kind == "corridor":
            return _corridor(rng, size, x_lo, x_hi, q)
        return _trap(rng, size, start_centre, goal, q)

    if family.name == "scatter":
        return random_obstacles(rng, bounds, n_obstacles, size_range=tuple(obstacle_size), keep_clear=clear,
                                clear_radius=1.0, min_gap=min_gap, shapes=shapes)
    if family.name in ("gaps", "corridor", "trap"):
        return barrier(family.name)
    if family.name == "forest":
        spiky = p["spiky"]
        mix = tuple((k, w) for k, w in (("star", 1.0 - spiky), ("spiky_star", spiky)) if w > 0)
        return random_obstacles(rng, bounds, p["count"], size_range=tuple(ranges["size"]), keep_clear=clear,
                                clear_radius=1.0, min_gap=min_gap, shapes=mix, max_tries=40 * max(p["count"], 1))
    # mixed: a barrier, then a sparse forest clear of it
    kind = ("gaps", "corridor", "trap")[int(rng.integers(0, 3))]
    walls = barrier(kind)
    trees = random_obstacles(rng, bounds, p["count"], size_range=FAMILY_PARAMS["forest"]["size"],
                             keep_clear=clear + walls, clear_radius=max(1.0, min_gap), min_gap=min_gap,
                             shapes=(("star", 1.0), ("spiky_star", 1.0)), max_tries=40 * max(p["count"], 1))
    return walls + trees


def square_symmetry(k: int, flip: bool, size: float):
    """The map of one of the 8 symmetries of the square [0, size]²: ``f(points (n, 2)) -> (n, 2)``
    (optional reflection x → size − x, then k quarter turns about the centre)."""

    def f(pts):
        q = np.array(pts, dtype=float).reshape(-1, 2)
        if flip:
            q[:, 0] = size - q[:, 0]
        for _ in range(k % 4):
            q = np.stack([size - q[:, 1], q[:, 0]], axis=1)
        return q

    return f
