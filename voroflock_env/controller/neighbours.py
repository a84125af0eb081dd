"""Steps 1–2 and the half-planes of step 3: neighbours within R, mirror neighbours, and the
bisectors bounding every vehicle's Voronoi cell V_i."""

from __future__ import annotations

import math

import numpy as np

from ..geometry import candidate_pairs
from .params import ControllerParams

__all__ = ["find_neighbours", "needs_mirrors", "cell_halfplanes"]

_TWO_PI = 2.0 * math.pi
_GAP_TOL = 1e-9  # rad; an angular gap within this of π counts as "not inside the hull"


def find_neighbours(positions: np.ndarray, R: float, groups=None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours within the open disc of radius R (a dense table for small flocks, else a cKDTree).

    Parameters
    ----------
    positions : (N, 2) float array
    R : float
        Sensing radius (m).
    groups : (N,) int array, optional
        Flock of each vehicle (a vector env's copies): neighbours never cross groups.

    Returns
    -------
    neighbours : (N, M) int array
        Neighbour indices in increasing order, padded with -1 (M = largest count, >= 0).
    count : (N,) int array
    """
    n = len(positions)
    if n < 2:
        return np.full((n, 0), -1, dtype=np.intp), np.zeros(n, dtype=np.intp)
    pairs = candidate_pairs(positions, R, groups)
    if len(pairs):
        dist = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
        pairs = pairs[dist < R]  # the paper's disc is open; cKDTree's is closed
    if len(pairs) == 0:
        return np.full((n, 0), -1, dtype=np.intp), np.zeros(n, dtype=np.intp)
    src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    count = np.bincount(src, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    col = np.arange(len(src)) - start[src]
    out = np.full((n, int(count.max())), -1, dtype=np.intp)
    out[src, col] = dst
    return out, count


def needs_mirrors(relative: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The mirror rule of step 2: True where p_i is *not* in the interior of conv(P_i).

    Parameters
    ----------
    relative : (N, M, 2) float array
        Neighbour positions relative to p_i (padding ignored).
    mask : (N, M) bool array
        True for real neighbours.

    Returns
    -------
    (N,) bool array
        True when the largest angular gap between neighbour directions is >= π − 1e-9, i.e.
        when the neighbours fit in a closed half-plane through p_i (0, 1 or 2 neighbours,
        collinear neighbours, p_i on the hull boundary).  With no neighbours there is nothing
        to mirror and the result is False.
    """
    n, m = mask.shape
    if m == 0:
        return np.zeros(n, dtype=bool)
    ang = np.where(mask, np.arctan2(relative[..., 1], relative[..., 0]), np.inf)
    ang = np.sort(ang, axis=1)
    count = mask.sum(axis=1)
    with np.errstate(invalid="ignore"):
        gaps = np.diff(ang, axis=1)
    valid_gap = np.arange(m - 1)[None, :] < (count[:, None] - 1)
    inner = np.where(valid_gap, gaps, -np.inf).max(axis=1, initial=-np.inf)
    last = np.take_along_axis(ang, np.maximum(count - 1, 0)[:, None], axis=1)[:, 0]
    with np.errstate(invalid="ignore"):
        wrap = np.where(count > 0, ang[:, 0] + _TWO_PI - last, np.inf)
    largest = np.maximum(inner, wrap)
    return (count > 0) & (largest >= math.pi - _GAP_TOL)


def cell_halfplanes(positions: np.ndarray, params: ControllerParams, *, point_vehicles: bool = False):
    """The half-planes bounding every vehicle's Voronoi cell V_i (steps 1–3).

    Parameters
    ----------
    positions : (N, 2) float array
    params : ControllerParams
    point_vehicles : bool
        Return the paper's cell of point vehicles instead: the real bisectors not moved by the
        radius nor the safety margin (the coverage cell of :func:`coverage_cells`).

    Returns
    -------
    normals : (N, C, 2) float array
        Unit normals n of ``n·(q - p_i) <= b``: the real neighbours' bisectors, then the mirror
        neighbours' (``C = 2M``).
    offsets : (N, C) float array
        ``b`` (m).  Real neighbours: half the distance minus the vehicle radius and the safety
        margin (0 when that is negative but the vehicles are not in contact, negative in
        contact).  Mirror neighbours: ``d/2``, never moved (nothing can collide with a virtual
        neighbour, and moving them would shrink the lattice).  ``inf`` for padding and for
        mirrors that are not created.
    neighbours : (N, M) int array
    count : (N,) int array
    mirrored : (N,) bool array
    """
    normals, safe_off, point_off, nbr, count, mirrored = _halfplanes(positions, params)
    return normals, (point_off if point_vehicles else safe_off), nbr, count, mirrored


def _halfplanes(positions, params, groups=None):
    """Both offset sets of :func:`cell_halfplanes` from one neighbour query: (normals, W_i's
    offsets, the point-vehicle offsets, neighbours, count, mirrored)."""
    nbr, count = find_neighbours(positions, params.R, groups)
    mask = nbr >= 0
    rel = positions[np.where(mask, nbr, 0)] - positions[:, None, :]
    rel = np.where(mask[..., None], rel, 0.0)
    mirrored = needs_mirrors(rel, mask) & bool(params.mirror_neighbours)
    dist = np.linalg.norm(rel, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(mask[..., None], rel / dist[..., None], 0.0)
    # Moved by r + the safety margin: safe sets stay 2 (r + margin) apart, so moves ending
    # anywhere inside them (not only a margin inside along their ray) never touch.  Closer than
    # that but not in contact: b = 0, the vehicle may move away or along, never closer; in
    # contact (< 2r, cars): b < 0, no safe set at all.
    half = 0.5 * dist - params.radius
    safe_real = np.where(half >= 0.0, np.maximum(half - params.safety_margin, 0.0), half - params.safety_margin)
    mirror_off = np.where(mask & mirrored[:, None], 0.5 * params.d, np.inf)
    normals = np.concatenate([unit, -unit], axis=1)
    safe_off = np.concatenate([np.where(mask, safe_real, np.inf), mirror_off], axis=1)
    point_off = np.concatenate([np.where(mask, 0.5 * dist, np.inf), mirror_off], axis=1)
    return normals, safe_off, point_off, nbr, count, mirrored
