"""What the vehicles sense and are scored on, as pure functions on (n, 2) arrays.

Shared by :class:`~voroflock_env.VoroflockEnv` (one flock) and
:class:`~voroflock_env.vector.VectorEnv` (E flocks in one call, told apart by ``groups``): the
same arithmetic on the same rows, so a vector env's copy observes, bit for bit, what its own
ParallelEnv observes.  Neighbour pairs come from one query for all flocks
(:func:`~voroflock_env.geometry.neighbour_lists`: a cell grid for one flock, a cKDTree for
several), with exact distances from the unmoved positions and a deterministic order (nearest
first, then by index), so ties never depend on the search or on the other flocks.
"""

from __future__ import annotations

import numpy as np

from ._lazy import geometry_kernels
from .geometry import DENSE_PAIRS_MAX, _block_size, neighbour_lists, neighbour_order

__all__ = ["neighbour_pairs", "formation_terms", "nearest_neighbours", "neighbour_terms", "observation_fields",
           "reward_terms"]


def neighbour_pairs(positions: np.ndarray, R: float, groups=None):
    """Every ordered pair of vehicles closer than R (the open disc), in one array program.

    Parameters
    ----------
    positions : (n, 2) float array
    R : float
        Sensing radius (m).
    groups : (n,) int array, optional
        Flock of each vehicle: pairs never cross flocks.

    Returns
    -------
    src, dst : (P,) int arrays
        Sorted by ``src``, then by distance, then by ``dst``.
    dist : (P,) float array
        ``|p_dst - p_src|`` (m).
    """
    n = len(positions)
    if n < 2:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros(0)
    size = _block_size(n, groups)
    if size is not None and size <= DENSE_PAIRS_MAX:
        # small flocks: one (G, S, S) distance table, each row sorted by distance (a stable sort:
        # ties by index), the same numbers and order as the sparse path below
        p = positions.reshape(-1, size, 2)
        dist = np.linalg.norm(p[:, None, :, :] - p[:, :, None, :], axis=-1).reshape(n, size)
        within = dist < R
        within[np.arange(n), np.arange(n) % size] = False
        order = np.argsort(np.where(within, dist, np.inf), axis=1, kind="stable")
        keep = np.take_along_axis(within, order, axis=1)
        src = np.repeat(np.arange(n), keep.sum(axis=1))
        dst = (np.arange(n) // size * size)[:, None] + order
        return src, dst[keep], np.take_along_axis(dist, order, axis=1)[keep]
    # the pairs both ways with their exact distances (np.linalg.norm's arithmetic), in
    # np.lexsort((dst, dist, src))'s order: per-vehicle lists, each sorted by distance (compiled)
    start, dst, dist = neighbour_lists(positions, R, groups)
    return geometry_kernels.pairs_in_order(start, dst, dist, neighbour_order(start, dist))


def formation_terms(n: int, src, dist, d: float):
    """(count (n,) int, mean |distance − d| / d over the neighbours (n,), 0 without any)."""
    count = np.bincount(src, minlength=n).astype(np.intp)
    err = np.bincount(src, weights=np.abs(dist - d) / d, minlength=n)
    return count, np.where(count > 0, err / np.maximum(count, 1), 0.0)


def nearest_neighbours(positions: np.ndarray, src, dst, k: int, R: float):
    """The K nearest neighbours of each vehicle, from :func:`neighbour_pairs`' output.

    Returns
    -------
    relative : (n, K, 2) float array
        ``(p_j - p_i) / R``, nearest first; zero where a slot is empty.
    mask : (n, K) float array
        1 where a slot is filled.
    """
    n = len(positions)
    rel = np.zeros((n, k, 2))
    mask = np.zeros((n, k))
    if k == 0 or len(src) == 0:
        return rel, mask
    start = np.searchsorted(src, np.arange(n))
    slot = np.arange(len(src)) - start[src]
    take = slot < k
    s, t, c = src[take], dst[take], slot[take]
    rel[s, c] = (positions[t] - positions[s]) / R
    mask[s, c] = 1.0
    return rel, mask


def neighbour_terms(positions: np.ndarray, R: float, d: float, k: int):
    """:func:`formation_terms` and :func:`nearest_neighbours` of :func:`neighbour_pairs` (one
    flock), bit for bit: (count (n,), formation (n,), relative (n, K, 2), mask (n, K)).  Beyond
    the dense table's flocks, one compiled pass over the neighbour lists in their order by
    distance (the same pairs, sums and order), without the pair arrays."""
    n = len(positions)
    if n < 2 or n <= DENSE_PAIRS_MAX:
        src, dst, dist = neighbour_pairs(positions, R)
        count, formation = formation_terms(n, src, dist, d)
        return (count, formation) + nearest_neighbours(positions, src, dst, k, R)
    positions = np.ascontiguousarray(positions, dtype=float)
    start, dst, dist = neighbour_lists(positions, R)
    return geometry_kernels.pair_terms(positions, start, dst, dist, neighbour_order(start, dist), int(k), float(R),
                                       float(d))


def observation_fields(positions, velocity, f, grad, goal, f_max, diagonal, u_max):
    """The map- and motion-derived observation fields of every vehicle (rows broadcast with the
    per-vehicle ``goal`` (n, 2) or (2,), ``f_max`` and ``diagonal``): a dict of
    :class:`~voroflock_env.observation.ObservationLayout` field name -> array."""
    to_goal = goal - positions
    gdist = np.sqrt(np.einsum("ij,ij->i", to_goal, to_goal))[:, None]
    grad = np.where(np.isfinite(grad), grad, 0.0)
    gnorm = np.sqrt(np.einsum("ij,ij->i", grad, grad))[:, None]
    away = (gnorm > 0) & (gdist > 0)  # -∇f is zero at the goal itself
    descent = np.where(away, grad * (-1.0 / np.where(away, gnorm, 1.0)), 0.0)
    gdir = np.where(gdist > 0, to_goal / np.where(gdist > 0, gdist, 1.0), 0.0)
    f_max = np.asarray(f_max, dtype=float)
    diagonal = np.asarray(diagonal, dtype=float)
    return {
        "velocity": np.clip(velocity / u_max, -1, 1),
        "nav_value": np.clip(np.where(np.isfinite(f), f, f_max) / f_max, 0, 1),
        "nav_descent": descent,
        "goal_direction": gdir,
        "goal_distance": np.clip(gdist / (diagonal[:, None] if diagonal.ndim else diagonal), 0, 1),
    }


def reward_terms(weights, old_f, f, formation, collided, entered, moves, u_max: float):
    """The env card's reward terms of every vehicle and their weighted sum.

    Parameters
    ----------
    weights : RewardSpec
        The scenario's ``reward`` section (a weight per term name).
    old_f, f : (n,) float arrays
        f before and after the step (m); a non-finite one gives no progress term.
    formation : (n,) float array
        Mean |distance − d| / d over the neighbours (:func:`formation_terms`).
    collided : (n,) int array
        Collision events this step.
    entered : (n,) bool array
        The vehicle entered the goal region for the first time.
    moves : (n, 2) float array
        Executed displacements (m).

    Returns
    -------
    terms : dict of name -> (n,) float array
    reward : (n,) float array
    """
    with np.errstate(invalid="ignore"):
        progress = np.where(np.isfinite(old_f) & np.isfinite(f), old_f - f, 0.0)
    terms = {
        "progress": progress,
        "formation": -formation,
        "collision": -collided.astype(float),
        "goal": entered.astype(float),
        "effort": -np.sum((moves / u_max) ** 2, axis=1),
    }
    return terms, sum(getattr(weights, name) * value for name, value in terms.items())
