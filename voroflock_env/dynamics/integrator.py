"""Integrator vehicles p(k+1) = p(k) + u(k) with contact handling.

The environment never lets a vehicle overlap another vehicle or an obstacle, whatever the
policy asks.  :func:`resolve_moves` takes the proposed displacements of all vehicles and
returns the executed ones:

* against obstacles and walls, a move is cut at first contact with the *motion obstacle*: the
  complement of the navigation function's admissible region (the obstacles inflated by the
  vehicle radius, plus the grid margin of h/2 to 1.5·√2·h).  Using that boundary rather than
  the bare inflated obstacles keeps every reachable position inside the region where f is
  finite and keeps its guarantees, so rewards, observations and the controller are defined
  wherever a vehicle can be;
* between vehicles, moves are checked as continuous motions (two discs moving linearly over
  the step must stay ≥ 2r apart at every instant); both vehicles of a conflicting pair are
  stopped, and the check repeats until no conflict is left (stopping everybody is always
  conflict-free, so this ends).

Every cut or cancelled move is a collision event for that vehicle.
"""

from __future__ import annotations

import numpy as np

from ..geometry import SegmentRayCaster, near_pairs

__all__ = ["resolve_moves", "Walls", "WallStack"]


class Walls:
    """Contact with the motion obstacle of a navigation function (its exact staircase outline).

    Moves are cast against the outline's segments (:class:`~voroflock_env.geometry.SegmentRayCaster`,
    entering crossings only); this agrees with the controller's grid ray cast to 1e-14 m and is
    faster for a handful of short moves.
    """

    def __init__(self, nav) -> None:
        self.caster = SegmentRayCaster.from_geometry(nav.motion_obstacle())
        self.nav = nav

    def clearance(self, p: np.ndarray, maps=None) -> np.ndarray:
        """(n,) a lower bound (m) of each point's distance to the outline (the grid's clearance)."""
        i, j = self.nav.cell_index(p)
        return self.nav.clearance_grid[i, j]

    def cut(self, p: np.ndarray, u: np.ndarray, maps=None) -> np.ndarray:
        """Largest fraction t in [0, 1] of each move (n, 2) that stays admissible."""
        return _cut(p, u, self.clearance(p), lambda idx, *ray: self.caster.cast_each(*ray))


class WallStack:
    """:class:`Walls` of several maps (a vector env): ``cut`` takes each vehicle's map slot.

    Parameters
    ----------
    stack : voroflock_env.geometry.SegmentStack
        The maps' motion-obstacle outlines.
    navs : voroflock_env.navigation.NavigationStack
        The same maps' navigation functions (their clearance grids).
    """

    def __init__(self, stack, navs) -> None:
        self.caster = stack
        self.navs = navs

    def clearance(self, p: np.ndarray, maps=None) -> np.ndarray:
        return self.navs.clearance(p, maps)

    def cut(self, p: np.ndarray, u: np.ndarray, maps=None) -> np.ndarray:
        return _cut(p, u, self.clearance(p, maps), lambda idx, *ray: self.caster.cast_each(*ray, maps[idx]))


def _cut(p, u, clearance, cast_each):
    """Largest fraction t in [0, 1] of each move (n, 2) that stays admissible, by
    ``cast_each(rows, origins, unit directions, lengths)`` -> first crossing or inf.  A move
    shorter than the start's clearance (a lower bound of its distance to the outline) meets no
    segment: it is not cast (the cast would find nothing, so t is the same)."""
    length = np.linalg.norm(u, axis=1)
    t = np.ones(len(p))
    idx = np.flatnonzero((length > 0) & ~(clearance > length))
    if idx.size == 0:
        return t
    dirs = u[idx] / length[idx, None]
    hit = cast_each(idx, p[idx], dirs, length[idx])
    blocked = np.isfinite(hit)
    stop_at = np.maximum(hit * (1.0 - 1e-12) - 1e-9, 0.0)
    t[idx] = np.where(blocked, np.minimum(stop_at / length[idx], 1.0), 1.0)
    return t


def _conflicts(p, u, radius, groups=None):
    """Pairs (i, j) whose discs come closer than 2r during the simultaneous linear moves."""
    n = len(p)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    reach = 2 * radius + 2 * float(np.max(np.linalg.norm(u, axis=1), initial=0.0)) + 1e-12
    pairs = near_pairs(p, reach, groups)  # a set: the conflicts are the same whatever their order
    if len(pairs) == 0:
        return pairs
    dp = p[pairs[:, 0]] - p[pairs[:, 1]]
    du = u[pairs[:, 0]] - u[pairs[:, 1]]
    a = np.sum(du * du, axis=1)
    b = np.sum(dp * du, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(a > 0, np.clip(-b / a, 0.0, 1.0), 0.0)
    closest = dp + s[:, None] * du
    dmin = np.linalg.norm(closest, axis=1)
    return pairs[dmin < 2 * radius]


def resolve_moves(positions: np.ndarray, moves: np.ndarray, radius: float, walls: Walls, *, maps=None,
                  groups=None):
    """Execute proposed moves without any overlap.

    Parameters
    ----------
    positions : (N, 2) float array
        Current positions (m); assumed overlap-free.
    moves : (N, 2) float array
        Proposed displacements (m).
    radius : float
        Vehicle radius (m).
    walls : Walls or WallStack
        The map's motion obstacle (a WallStack with ``maps``: each vehicle's map slot).
    groups : (N,) int array, optional
        Each vehicle's flock (a vector env's copies): vehicles of different groups never meet.
        Each group's result is the one it gets alone, bit for bit.

    Returns
    -------
    executed : (N, 2) float array
        Displacements actually made (m).
    hit_obstacle : (N,) int array
        1 where the move was cut at an obstacle or wall.
    hit_vehicle : (N,) int array
        1 where the move was cancelled because of another vehicle.
    """
    p = np.asarray(positions, float)
    u = np.asarray(moves, float).copy()
    groups = None if groups is None else np.asarray(groups)
    hit_obstacle = np.zeros(len(p), dtype=np.intp)
    collided = np.zeros(len(p), dtype=np.intp)
    t = walls.cut(p, u, maps)
    cut = t < 1.0
    u[cut] *= t[cut, None]
    hit_obstacle[cut] = 1
    rows = None  # the rows still to check: all, then the flocks where a move was cancelled
    while True:
        if rows is None:
            pairs = _conflicts(p, u, radius, groups)
        else:
            # a pair whose two moves are unchanged was checked already: only flocks where a move
            # was just cancelled can hold a new conflict (the same pairs, found in less work)
            sub_groups = np.unique(groups[rows], return_inverse=True)[1]
            pairs = rows[_conflicts(p[rows], u[rows], radius, sub_groups)]
        if len(pairs) == 0:
            break
        stop = np.unique(pairs.ravel())
        moving = np.any(u[stop] != 0.0, axis=1)
        if not moving.any():  # only standing vehicles conflict: cannot happen from a valid state
            break
        collided[stop[moving]] = 1  # the vehicles whose move was cancelled
        u[stop] = 0.0
        if groups is not None:
            touched = np.isin(groups, np.unique(groups[stop[moving]]))
            rows = np.flatnonzero(touched)
    return u, hit_obstacle, collided
