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

__all__ = [
    "min_separation",
    "nearest_neighbour_distances",
    "min_clearance",
    "connected_groups",
    "goal_fraction",
    "spacing_error",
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


def spacing_error(positions: np.ndarray, d: float) -> np.ndarray:
    """(N,) relative nearest-neighbour spacing error |nn - d| / d."""
    return np.abs(nearest_neighbour_distances(positions) - d) / d
