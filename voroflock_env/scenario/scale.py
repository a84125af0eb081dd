"""The ``scale`` scenario family: N vehicles among O random non-convex obstacles, the map and
the goal region growing with N at a fixed density.

``scale-N-O`` (``load_scenario("scale-1024-128")``) is a procedural template (a new map at every
reset, from the env's Generator) of the ``across`` layout: the start lattice at the middle of the
left side, the goal disc at the right, O random star, U and L obstacles of 1–2.5 m anywhere clear
of the start region and of the goal disc's inner half.  ``car-scale-N-O`` is its car variant
(:func:`~voroflock_env.scenario.parse.car_variant`).

The sizes, written once here:

* start: the hexagonal lattice of the ``random`` scenarios (pitch 0.6 m for r = 0.1 m), every
  start at least ``r`` from every obstacle and ``2r`` from every other vehicle (the validation
  of every scenario);
* goal radius ``max(3, GOAL_RADIUS_PER_ROOT_N · √N) · d``: the disc holds the flock at spacing d
  with the same room to spare (about 2×) for every N;
* map side: the start region, the goal disc and :data:`TRAVEL` metres between them, and at
  least :data:`SIDE_PER_ROOT_OBSTACLE` · √O so that O obstacles fit at the same density for
  every N;
* step budget ``40 ·`` side, like the ``random`` scenarios.

:data:`SCALE_COUNTS` × :data:`SCALE_OBSTACLES` is the family the benchmark runs
(``voroflock benchmark --family scale``); any other N and O work too, within the scenario limits.
"""

from __future__ import annotations

import math
import re

from ..errors import ConfigError
from .lattice import _start_region_side

__all__ = ["SCALE_COUNTS", "SCALE_OBSTACLES", "SCALE_PREFIX", "scale_name", "scale_names", "scale_spec",
           "parse_scale_name"]

#: Vehicle counts of the family.
SCALE_COUNTS = (16, 64, 256, 1024, 4096)
#: Obstacle counts of the family.
SCALE_OBSTACLES = (0, 32, 128)
#: Name prefix: ``scale-N-O``.
SCALE_PREFIX = "scale-"
#: Goal radius per √N, in units of d.
GOAL_RADIUS_PER_ROOT_N = 0.75
#: Metres between the start region and the goal disc.
TRAVEL = 12.0
#: Smallest map side per √O (m): the obstacles' density is the same for every N.
SIDE_PER_ROOT_OBSTACLE = 4.5

_RADIUS, _SPACING, _D = 0.1, 0.6, 1.0
_NAME = re.compile(r"^scale-(\d{1,7})-(\d{1,7})$")


def scale_name(count: int, obstacles: int) -> str:
    """``scale-COUNT-OBSTACLES``."""
    return f"{SCALE_PREFIX}{int(count)}-{int(obstacles)}"


def scale_names(max_count: int | None = None) -> list[str]:
    """The family's names, by vehicles then obstacles (vehicle counts up to ``max_count``)."""
    return [scale_name(n, o) for n in SCALE_COUNTS if max_count is None or n <= max_count
            for o in SCALE_OBSTACLES]


def parse_scale_name(name: str) -> tuple[int, int] | None:
    """``(count, obstacles)`` of a ``scale-N-O`` name, None for any other string."""
    m = _NAME.match(name) if isinstance(name, str) else None
    return (int(m.group(1)), int(m.group(2))) if m else None


def scale_spec(count: int, obstacles: int) -> dict:
    """The scenario mapping of ``scale-COUNT-OBSTACLES`` (validated by the scenario parser, which
    applies the limits: vehicles, obstacles, grid nodes)."""
    if count < 1:
        raise ConfigError(f"{scale_name(count, obstacles)}: expected at least 1 vehicle, got {count}")
    goal_radius = max(3.0, GOAL_RADIUS_PER_ROOT_N * math.sqrt(count)) * _D
    side = _start_region_side(count, _SPACING, _RADIUS)
    size = math.ceil(max(side + 2.0 * goal_radius + TRAVEL + 4.0, SIDE_PER_ROOT_OBSTACLE * math.sqrt(obstacles),
                         # the generator's own bound: the start region is at most 0.45·size − 1
                         (side + 1.0) / 0.45 + 1.0))
    return {
        "name": scale_name(count, obstacles),
        "description": (f"Scale family: {count} vehicles, {obstacles} random non-convex obstacles on "
                        f"{size} m x {size} m, goal radius {goal_radius:.3g} m; new map at every reset"),
        "procedural": {"size": float(size), "obstacles": int(obstacles), "obstacle_size": [1.0, 2.5],
                       "layout": "across"},
        "vehicles": {"count": int(count), "radius": _RADIUS, "start": {"spacing": _SPACING}},
        "controller": {"d": _D, "R": 3.0, "k": 1.0, "u_max": 0.3},
        "dynamics": {"model": "integrator"},
        "episode": {"max_steps": int(40 * size), "goal_radius": round(goal_radius, 6)},
    }
