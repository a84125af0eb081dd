"""Geometric validation of a parsed scenario (the parser's last step).

Validation is geometric as well as syntactic: the navigation function is built (so a goal
inside an inflated obstacle is reported on ``map.goal``; the parsed scenario caches the result),
explicit start positions must be inside the bounds, separated, clear of obstacles,
admissible for the navigation function and reachable, and a start region must actually hold
``count`` vehicles at the given spacing.  A procedural template is checked for a map large
enough for its start region.  Every problem raises
:class:`~voroflock_env.errors.ConfigError` through the parser's :class:`~.dialect._Ctx`.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from ..errors import ConfigError, GoalError
from ..navigation import NavigationFunction
from .dialect import _Ctx, _fmt, _fmt_box
from .lattice import _clearance, _default_spacing, _lattice_candidates, _start_region_side
from .model import Scenario


def _grid_nodes(bounds, goal, h: float) -> tuple[float, float]:
    """``(nx, ny)`` of the navigation grid of ``bounds`` at spacing ``h`` aligned to ``goal``
    (NavigationFunction's formula), as floats and without allocating anything; ``goal=None``
    (a procedural map, goal unknown) gives the largest grid any goal can give."""
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    with np.errstate(over="ignore", invalid="ignore"):
        wx = np.float64(xmax) - np.float64(xmin)
        wy = np.float64(ymax) - np.float64(ymin)
        rough = (float(wx / h) + 2.0, float(wy / h) + 2.0)
    if goal is None or not all(np.isfinite(rough)) or rough[0] * rough[1] > 1e15:
        return rough
    gx, gy = float(goal[0]), float(goal[1])
    eps = 1e-9
    nx = math.ceil((xmax - gx) / h - eps) - math.floor((xmin - gx) / h + eps) + 1
    ny = math.ceil((ymax - gy) / h - eps) - math.floor((ymin - gy) / h + eps) + 1
    return float(nx), float(ny)


def _check_grid(cx: _Ctx, bounds, goal, h: float) -> None:
    """The navigation grid must have at most ``limits.grid_nodes`` nodes (checked before it exists)."""
    nx, ny = _grid_nodes(bounds, goal, h)
    cap = cx.limits.grid_nodes
    nodes = nx * ny
    if not nodes <= cap:
        shape = f" ({int(nx):,} x {int(ny):,})" if nodes < 1e15 else ""
        count = f"{int(nodes):,}" if nodes < 1e15 else (f"{nodes:.3g}" if math.isfinite(nodes)
                                                         else "infinitely many")
        what = "map.bounds" if goal is not None else "procedural.size"
        cx.over("controller.grid_resolution", f"the navigation grid of {what} {_fmt_box(bounds)} at "
                f"{h:g} m would have {count} nodes{shape}", cap, "grid_nodes")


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
