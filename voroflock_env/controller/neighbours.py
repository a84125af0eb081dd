"""Steps 1–2 and the half-planes of step 3: neighbours within R, mirror neighbours, and the
bisectors bounding every vehicle's Voronoi cell V_i."""

from __future__ import annotations

import math

import numpy as np

from .._lazy import cell_kernels as _cells
from ..geometry import neighbour_lists, neighbour_order
from .params import ControllerParams

__all__ = ["find_neighbours", "needs_mirrors", "cell_halfplanes"]

_TWO_PI = 2.0 * math.pi
_GAP_TOL = 1e-9  # rad; an angular gap within this of π counts as "not inside the hull"


def find_neighbours(positions: np.ndarray, R: float, groups=None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours within the open disc of radius R (a dense table for small flocks, else a cell
    grid, or a cKDTree for several flocks: :func:`~voroflock_env.geometry.neighbour_lists`).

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
    # the paper's disc is open (the searches' are closed): neighbour_lists keeps |p_j - p_i| < R
    return _cells.neighbour_table(*neighbour_lists(positions, R, groups)[:2])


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
    offsets, the point-vehicle offsets, neighbours, count, mirrored).

    The numpy formulation, which the compiled lists (:class:`HalfplaneLists`) reproduce bit for
    bit (arctan2 stays numpy's)::

        mask = nbr >= 0
        rel = where(mask, positions[nbr] - positions[:, None], 0.0)
        mirrored = needs_mirrors(rel, mask) & mirror_neighbours
        dist = norm(rel, axis=2); unit = where(mask, rel / dist, 0.0)
        half = 0.5 dist - r
        safe_real = where(half >= 0, maximum(half - margin, 0), half - margin)
        mirror_off = where(mask & mirrored, d / 2, inf)
        normals = [unit, -unit]
        safe_off = [where(mask, safe_real, inf), mirror_off]
        point_off = [where(mask, dist / 2, inf), mirror_off]
    """
    lists = HalfplaneLists(positions, params, groups)
    normals, safe_off = lists.table("safe")
    _, point_off = lists.table("point", normals=False)
    return normals, safe_off, point_off, lists.neighbours, lists.count, lists.mirrored


class HalfplaneLists:
    """The half-planes of every V_i (:func:`_halfplanes`) held per neighbour pair, with each
    row's order by offset, for both offset sets (``"safe"``: W_i's, ``"point"``: the
    point-vehicle cell's): the padded (N, 2M) tables, and their rows sorted by offset (what
    ``cell._prune_constraints`` cuts), are built from them only as far as they are read.

    Attributes: ``neighbours`` (N, M), ``count`` (N,), ``mirrored`` (N,); ``ordered``: whether
    every row's order came out of the distances (else :meth:`source` is None and callers sort
    the tables themselves, as before: a NaN offset, say).
    """

    def __init__(self, positions, params, groups=None) -> None:
        positions = np.ascontiguousarray(positions, dtype=float)
        start, dst, dist = neighbour_lists(positions, params.R, groups)
        rel = _cells.neighbour_offsets(positions, start, dst)
        ang = np.arctan2(rel[:, 1], rel[:, 0])
        # Moved by r + the safety margin: safe sets stay 2 (r + margin) apart, so moves ending
        # anywhere inside them (not only a margin inside along their ray) never touch.  Closer
        # than that but not in contact: b = 0, the vehicle may move away or along, never
        # closer; in contact (< 2r, cars): b < 0, no safe set at all.
        (self.neighbours, self.count, self.mirrored, self._unit, safe_b, point_b, safe_rank, point_rank,
         safe_split, point_split, self.ordered) = _cells.halfplane_lists(
            start, dst, dist, rel, ang, neighbour_order(start, dist), float(params.radius),
            float(params.safety_margin), float(params.d), bool(params.mirror_neighbours), _TWO_PI,
            math.pi - _GAP_TOL)
        self._start = start
        self._half_d = 0.5 * float(params.d)
        self._sets = {"safe": (safe_b, safe_rank, safe_split), "point": (point_b, point_rank, point_split)}

    @property
    def width(self) -> int:
        """2M, the tables' columns."""
        return 2 * self.neighbours.shape[1]

    def table(self, which: str, normals: bool = True):
        """(normals (N, 2M, 2) or None, offsets (N, 2M)): :func:`_halfplanes`' tables."""
        b = self._sets[which][0]
        nrm, off = _cells.halfplane_table(self._start, self._unit, b, self.mirrored, self.neighbours.shape[1],
                                            self._half_d)
        return (nrm if normals else None), off

    def source(self, which: str):
        """The sorted columns of one offset set for ``cell._prune_constraints``, or None."""
        return _SortedColumns(self, which) if self.ordered else None


class _SortedColumns:
    """One offset set of a :class:`HalfplaneLists`, its rows sorted by offset (stably)."""

    __slots__ = ("lists", "which")

    def __init__(self, lists: HalfplaneLists, which: str) -> None:
        self.lists, self.which = lists, which

    @property
    def width(self) -> int:
        return self.lists.width

    def columns(self, width: int):
        """The first ``width`` columns of the sorted tables: (normals (N, width, 2), offsets (N, width))."""
        lists = self.lists
        b, rank, split = lists._sets[self.which]
        return _cells.sorted_halfplanes(lists._start, lists._unit, b, rank, split, lists.mirrored,
                                          lists.neighbours.shape[1], lists._half_d, int(width))

    def count_below(self, bound):
        """(N,) how many of each row's offsets are below ``bound`` (N,)."""
        lists = self.lists
        return _cells.count_below(lists._start, lists._sets[self.which][0], lists.mirrored, lists._half_d,
                                    np.ascontiguousarray(bound, dtype=float))
