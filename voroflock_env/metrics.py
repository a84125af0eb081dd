"""Metrics of flock configurations and trajectories: pure functions of arrays.

One module used by the figure scripts, the CLI, the benchmark and the tests, so that a number
means the same everywhere.  Positions are (N, 2) arrays in metres; trajectories (T+1, N, 2).
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .controller import STALL_CAUSES, STALL_FRACTION

__all__ = [
    "min_separation",
    "nearest_neighbour_distances",
    "min_clearance",
    "connected_groups",
    "goal_fraction",
    "steps_lower_bound",
    "spacing_error",
    "travelling_window",
    "stall_mask",
    "stall_breakdown",
    "summarize_episode",
]


def min_separation(positions: np.ndarray) -> float:
    """Smallest distance (m) between two vehicle centres; ``inf`` for fewer than two."""
    p = np.asarray(positions, float)
    if len(p) < 2:
        return float("inf")
    d, _ = cKDTree(p).query(p, k=2)
    return float(d[:, 1].min())


def nearest_neighbour_distances(positions: np.ndarray) -> np.ndarray:
    """(N,) distance (m) from each vehicle to its nearest other vehicle (``inf`` if alone)."""
    p = np.asarray(positions, float)
    if len(p) < 2:
        return np.full(len(p), np.inf)
    d, _ = cKDTree(p).query(p, k=2)
    return d[:, 1]


def min_clearance(positions: np.ndarray, obstacles, bounds=None) -> np.ndarray:
    """(N,) distance (m) from each vehicle centre to the nearest obstacle or wall.

    Parameters
    ----------
    obstacles : shapely geometry or None
        Union of the (un-inflated) obstacles.
    bounds : (xmin, ymin, xmax, ymax), optional
        Map bounds; the walls count as obstacles.
    """
    p = np.asarray(positions, float)
    out = np.full(len(p), np.inf)
    if obstacles is not None and not obstacles.is_empty:
        out = shapely.distance(obstacles, shapely.points(p))
        out = np.where(shapely.contains_xy(obstacles, p[:, 0], p[:, 1]), 0.0, out)
    if bounds is not None:
        xmin, ymin, xmax, ymax = bounds
        walls = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - ymin, ymax - p[:, 1]])
        out = np.minimum(out, walls)
    return out


def connected_groups(positions: np.ndarray, R: float) -> int:
    """Number of connected components of the graph linking vehicles closer than R (m)."""
    p = np.asarray(positions, float)
    n = len(p)
    if n == 0:
        return 0
    pairs = cKDTree(p).query_pairs(R, output_type="ndarray")
    if len(pairs):
        pairs = pairs[np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1) < R]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else coo_matrix((n, n))
    return int(connected_components(graph, directed=False)[0])


def goal_fraction(positions: np.ndarray, goal, radius: float) -> float:
    """Fraction of vehicles within ``radius`` (m) of the goal."""
    p = np.asarray(positions, float)
    if len(p) == 0:
        return 1.0
    return float(np.mean(np.linalg.norm(p - np.asarray(goal, float), axis=1) <= radius))


def steps_lower_bound(positions: np.ndarray, goal, radius: float, u_max: float) -> int:
    """The fewest control steps after which every vehicle can be within ``radius`` (m) of the goal.

    Each step moves a vehicle at most ``u_max`` (m), so vehicle i needs at least
    ``ceil((|p_i - goal| - radius) / u_max)`` steps even on a straight line; obstacles only
    lengthen its way.  No policy, learned or analytic, gathers a flock in fewer steps than the
    maximum over its vehicles: a target of "steps ≤ x · reference" below this bound cannot be met.

    Parameters
    ----------
    positions : (N, 2) float array
        Start positions (m).
    goal : (2,) float
    radius, u_max : float
        The goal radius and the largest step per control period (m), ``u_max > 0``.
    """
    if not u_max > 0:
        raise ValueError(f"steps_lower_bound: u_max: expected > 0, got {u_max!r}")
    p = np.asarray(positions, float).reshape(-1, 2)
    if len(p) == 0:
        return 0
    gap = np.linalg.norm(p - np.asarray(goal, float), axis=1).max() - float(radius)
    # the tolerance keeps a gap of exactly k steps (up to rounding) at k, not k + 1
    return max(0, int(np.ceil(gap / float(u_max) - 1e-9)))


def spacing_error(positions: np.ndarray, d: float) -> np.ndarray:
    """(N,) relative nearest-neighbour spacing error |nn - d| / d."""
    return np.abs(nearest_neighbour_distances(positions) - d) / d


def travelling_window(trajectory: np.ndarray, goal, d: float, transient: int = 30) -> list[int]:
    """Steps "while travelling": after ``transient`` steps and while no vehicle is within 3d of
    the goal (the figure scripts and the metrics use the same window)."""
    dist = np.linalg.norm(np.asarray(trajectory) - np.asarray(goal, float), axis=2)
    return [k for k in range(len(trajectory)) if k >= transient and dist[k].min() > 3 * d]


def stall_mask(trajectory: np.ndarray, goal, goal_radius: float, u_max: float) -> np.ndarray:
    """(T, N) bool: the stalled vehicle-steps of a (T+1, N, 2) trajectory, a move below
    ``STALL_FRACTION · u_max`` (1e-3 u_max) ending outside the goal region (the ``stalls``
    metric counts them)."""
    traj = np.asarray(trajectory, float)
    if len(traj) < 2:
        return np.zeros((0, traj.shape[1] if traj.ndim == 3 else 0), dtype=bool)
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=2)
    outside = np.linalg.norm(traj[1:] - np.asarray(goal, float), axis=2) > goal_radius
    return (moves < STALL_FRACTION * u_max) & outside


def stall_breakdown(stalled: np.ndarray, causes: np.ndarray) -> dict:
    """Stalled vehicle-steps per cause: ``{name: count}`` over every name of
    :data:`voroflock_env.controller.STALL_CAUSES` but ``moving``.

    Parameters
    ----------
    stalled : (T, N) bool array
        From :func:`stall_mask`.
    causes : (T, N) int array
        The controller's ``FlockStep.stall_cause`` of each step.  A stalled vehicle-step whose
        controller step was a move (cause 0) counts as ``env_blocked``: the env (a collision, car
        dynamics) or a filter did not execute it.  The counts sum to ``stalled.sum()``.
    """
    stalled = np.asarray(stalled, bool)
    codes = np.asarray(causes, dtype=np.int64).reshape(stalled.shape)[stalled]
    codes = np.where(codes == STALL_CAUSES.index("moving"), STALL_CAUSES.index("env_blocked"), codes)
    counts = np.bincount(codes, minlength=len(STALL_CAUSES))
    return {name: int(counts[k]) for k, name in enumerate(STALL_CAUSES) if name != "moving"}


def summarize_episode(
    positions: np.ndarray,
    *,
    goal,
    goal_radius: float,
    d: float,
    R: float,
    radius: float,
    u_max: float,
    obstacles=None,
    bounds=None,
    f: np.ndarray | None = None,
    collisions_vehicle: np.ndarray | None = None,
    collisions_obstacle: np.ndarray | None = None,
    compute_seconds: np.ndarray | None = None,
    stall_causes: np.ndarray | None = None,
) -> dict:
    """The metrics of one episode, as a JSON-able dict.

    Parameters
    ----------
    positions : (T+1, N, 2) float array
        Trajectory (m), the start included.
    f : (T+1, N) float array, optional
        Navigation function along the trajectory (m).
    collisions_vehicle, collisions_obstacle : (T, N) int arrays, optional
        Collision events per step and vehicle (moves cancelled / cut by the env).
    compute_seconds : (T,) float array, optional
        Wall time of the policy per step (s).
    stall_causes : (T, N) int array, optional
        The controller's stall cause per step and vehicle (``FlockStep.stall_cause``, codes of
        :data:`~voroflock_env.controller.STALL_CAUSES`); adds the stall breakdown.

    Returns
    -------
    dict
        ``steps``; ``collisions`` (total events) with ``collisions_vehicle`` and
        ``collisions_obstacle``; ``min_separation`` (m, centre to centre); ``min_clearance``
        (m, centre to the nearest obstacle or wall); ``goal_fraction`` (final fraction within
        goal_radius); ``gathered`` (all within goal_radius at some step); ``steps_to_gather``
        (first such step, or None); ``spacing_error`` (median over the travelling window of the
        mean relative nearest-neighbour error |nn − d|/d; None without a window);
        ``groups_max``, ``groups_final``, ``splits``, ``rejoins`` (changes of the number of
        connected groups of the R-disc graph); ``nav_increases`` (vehicle-steps where f rose);
        ``stalls`` (vehicle-steps with a move below 1e-3 u_max while outside the goal region);
        ``compute_ms_per_step`` (mean policy time); per vehicle, as in the multi-agent safety
        literature (GCBF+): ``safe_fraction`` (the share of vehicles with no collision event in the
        episode), ``reach_fraction`` (the share within goal_radius at the end) and
        ``success_fraction`` (the share that is both).  With ``stall_causes``, also
        ``stalls_by_cause`` (``{cause: count}``, see :func:`stall_breakdown`) and the same counts
        as flat keys ``stalls_<cause>`` (numbers, so that episode aggregates average them); the
        counts sum to ``stalls``.
    """
    traj = np.asarray(positions, float)
    steps = len(traj) - 1
    goal = np.asarray(goal, float)
    dist_goal = np.linalg.norm(traj - goal, axis=2)
    inside_all = np.flatnonzero((dist_goal <= goal_radius).all(axis=1))
    seps = [min_separation(x) for x in traj]
    if obstacles is not None or bounds is not None:
        clear = [float(min_clearance(x, obstacles, bounds).min()) for x in traj]
    else:
        clear = [float("inf")]
    groups = np.array([connected_groups(x, R) for x in traj])
    changes = np.diff(groups)
    window = travelling_window(traj, goal, d)
    spacing = [float(np.mean(spacing_error(traj[k], d))) for k in window]
    stalled = stall_mask(traj, goal, goal_radius, u_max)
    stalls = int(np.sum(stalled))
    cv = int(np.sum(collisions_vehicle)) if collisions_vehicle is not None else 0
    co = int(np.sum(collisions_obstacle)) if collisions_obstacle is not None else 0
    n = traj.shape[1]
    touched = np.zeros(n, dtype=bool)
    for events in (collisions_vehicle, collisions_obstacle):
        if events is not None and np.size(events):
            touched |= np.asarray(events).reshape(-1, n).sum(axis=0) > 0
    reached = dist_goal[-1] <= goal_radius
    out = {
        "steps": int(steps),
        "collisions": cv + co,
        "collisions_vehicle": cv,
        "collisions_obstacle": co,
        "min_separation": float(np.min(seps)),
        "min_clearance": float(np.min(clear)),
        "goal_fraction": goal_fraction(traj[-1], goal, goal_radius),
        "gathered": bool(inside_all.size > 0),
        "steps_to_gather": int(inside_all[0]) if inside_all.size else None,
        "spacing_error": float(np.median(spacing)) if spacing else None,
        "groups_max": int(groups.max()),
        "groups_final": int(groups[-1]),
        "splits": int(np.sum(changes > 0)),
        "rejoins": int(np.sum(changes < 0)),
        "nav_increases": int(np.sum(np.diff(np.asarray(f), axis=0) > 0)) if f is not None else 0,
        "stalls": stalls,
        "compute_ms_per_step": float(np.mean(compute_seconds) * 1e3) if compute_seconds is not None and len(compute_seconds) else None,
        "safe_fraction": float(np.mean(~touched)) if n else 1.0,
        "reach_fraction": float(np.mean(reached)) if n else 1.0,
        "success_fraction": float(np.mean(~touched & reached)) if n else 1.0,
    }
    if stall_causes is not None:
        by_cause = stall_breakdown(stalled, stall_causes)
        out["stalls_by_cause"] = by_cause
        out.update({f"stalls_{name}": count for name, count in by_cause.items()})
    return out
