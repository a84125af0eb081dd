"""Step 3: the safe sets W_i = V_i ∩ S_i ∩ B(p_i) in polar form (:class:`SafeSets`), the
coverage cells the centroid is taken over, and W_i's extent along rays and over sectors."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .._lazy import cell_kernels as _cells
from .._lazy import controller_kernels as _kernels
from ..geometry import halfplane_extent, star_polygon_area
from .neighbours import _halfplanes
from .params import ControllerParams
from .terrain import Terrain

__all__ = ["SafeSets", "compute_safe_sets", "coverage_cells", "ray_extent", "sector_extent"]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class SafeSets:
    """The safe sets W_i of a flock in polar form, with what produced them.

    Attributes
    ----------
    positions : (N, 2) float array
        Vehicle positions p_i (m).
    angles : (N, K) float array
        Ray angles (rad), increasing along each row in [0, 2π]; padding repeats the last.
    directions : (N, K, 2) float array
        Unit vectors of ``angles``.
    extent : (N, K) float array
        Ray lengths ρ (m): ``p_i + t u`` is in W_i for every ``0 <= t < ρ``.
    neighbours : (N, M) int array
        Indices of the neighbours within R, ``-1`` padded.
    neighbour_count : (N,) int array
    mirrored : (N,) bool array
        Whether mirror neighbours were created.
    normals, offsets : (N, C, 2), (N, C) float arrays
        The half-planes ``n·(q - p_i) <= b`` of V_i (real and mirror bisectors, moved by r);
        padding has ``b = inf``.
    visible_limited : (N,) bool array
        Whether obstacles were within reach (visibility rays were cast).
    maps : (N,) int array or None
        Each vehicle's map slot in a :class:`~voroflock_env.navigation.NavigationStack` (the
        batched controller of a vector env); None for one navigation function.
    columns : (N,) int array or None
        How many of its half-planes each row needs for extents up to the disc (the rest are
        redundant there, see ``_prune_constraints``); None: all of them.
    """

    positions: np.ndarray
    angles: np.ndarray
    directions: np.ndarray
    extent: np.ndarray
    neighbours: np.ndarray
    neighbour_count: np.ndarray
    mirrored: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    visible_limited: np.ndarray
    maps: np.ndarray | None = None
    columns: np.ndarray | None = None

    @property
    def vertices(self) -> np.ndarray:
        """(N, K, 2) polygon vertices relative to p_i (the ray end points)."""
        return self.directions * self.extent[:, :, None]

    @property
    def area(self) -> np.ndarray:
        """(N,) area (m²) of the star polygon through the ray end points
        (``star_polygon_area(self.vertices)``, compiled without the vertices)."""
        if self.extent.shape[1] == 0:
            return star_polygon_area(self.vertices)
        return _cells.star_area(np.ascontiguousarray(self.directions, dtype=float),
                                np.ascontiguousarray(self.extent, dtype=float))

    def polygon(self, i: int):
        """W_i's star polygon (absolute coordinates) as a shapely Polygon, for plots and tests."""
        import shapely

        pts = self.positions[i] + self.vertices[i]
        _, keep = np.unique(self.angles[i], return_index=True)
        return shapely.Polygon(pts[np.sort(keep)])



def _crossings(which, normals, offsets, disc):
    """Boundary points where the binding constraint changes between consecutive rays.

    Between ray k and ray k+1 the two binding lines (or a line and the disc) cross; only the
    few (row, k) where the constraint changes are computed.

    Returns
    -------
    rows, cols : (m,) int arrays
        Where the constraint changes (between ray ``cols`` and the next one).
    theta, radius : (m,) float arrays
        Angle (rad, in [0, 2π)) and distance (m) of the crossing; NaN for parallel lines.
    """
    rows, cols, px, py = _kernels.line_crossings(which, normals, offsets, float(disc))
    return rows, cols, np.mod(np.arctan2(py, px), _TWO_PI), np.hypot(px, py)


def _in_sector(theta, rows, cols, angles):
    """Whether ``theta`` lies between ray ``cols`` and the next ray of row ``rows``."""
    k = angles.shape[1]
    lo = angles[rows, cols]
    hi = angles[rows, (cols + 1) % k] + np.where(cols == k - 1, _TWO_PI, 0.0)
    with np.errstate(invalid="ignore"):
        return np.mod(theta - lo, _TWO_PI) < (hi - lo)


def _prune_constraints(directions, angles, normals, offsets, disc, order=None):
    """Drop half-planes that cannot cut the cell, keeping the cell exact.

    The cell of the 8 nearest half-planes contains the true cell.  Its farthest point from p_i
    is a ray end point or a crossing of two boundary lines between rays; a half-plane whose line
    is farther than that is redundant.  In a lattice this removes all but the nearest shell.

    Returns (normals, offsets, columns): every row sorted by offset and cut to the widest row's
    need; ``columns`` (N,) how many of its own a row needs (at least 8), or None when nothing was
    pruned.  The columns past a row's need lie beyond its bound, so along any ray they cross
    either farther than a needed line (never binding; ties go to the lower column anyway) or
    beyond the disc, where every extent is cut to the disc and no binding line is recorded:
    reading only a row's own columns gives the same extents, bit for bit, at the cost of the
    row's need instead of the flock's widest (one vehicle on the edge of a 20-vehicle flock
    needs 36 where the others need 8).  ``order``: the rows' stable argsort of ``offsets``
    when the caller has it, or the sorted columns themselves (``HalfplaneLists.source``, with
    normals and offsets None).
    """
    first = 8
    # Sorting every row (even when nothing is pruned) makes the column order, and so the
    # argmax tie-breaks between coinciding lines, a function of the row alone: a stable sort
    # keeps real neighbours before mirrors and both in neighbour order, whatever the padding.
    # Compiled: np.take_along_axis(., np.argsort(offsets, axis=1, kind="stable")) of the
    # columns kept only, or those columns built sorted from the neighbour lists (``order``: a
    # ``neighbours.HalfplaneLists`` source, normals and offsets None): the same order and numbers.
    if order is not None and hasattr(order, "columns"):
        columns_of, count_below, c = order.columns, order.count_below, order.width
    else:
        normals = np.ascontiguousarray(normals, dtype=float)
        offsets = np.ascontiguousarray(offsets, dtype=float)
        c = offsets.shape[1]
        order = _cells.column_order(offsets) if order is None else order

        def columns_of(width):
            return _cells.take_columns(normals, offsets, order, width)

        def count_below(bound):
            return (offsets < bound[:, None]).sum(axis=1)  # the sorted row's count: the same
    if c <= first:
        return columns_of(c) + (None,)
    head_n, head_b = columns_of(first)
    ext, which = halfplane_extent(directions, head_n, head_b, with_index=True)
    which = np.where(ext < disc, which, -1)
    # _crossings, then: trusted = isfinite(radius) & _in_sector(theta, rows, cols, angles);
    # bound = minimum(ext, disc).max(axis=1); np.maximum.at(bound, rows, where(trusted,
    # minimum(radius, disc), inf)) -- compiled after numpy's arctan2 (the same arithmetic)
    rows, cols, px, py = _kernels.line_crossings(which, head_n, head_b, float(disc))
    bound = _cells.crossing_bound(ext, float(disc), rows, cols, np.arctan2(py, px), px, py, angles, _TWO_PI)
    needed = count_below(bound)
    keep = max(first, int(needed.max()))
    return columns_of(keep) + (np.maximum(needed, first),)


def _obstacle_extent(positions, directions, limit, nav, rows=None, owners=None):
    """Visibility ray lengths among the motion obstacle, (n, K); inf where clear to ``limit``.
    ``owners``: the vehicle of each of ``rows`` (for its map), when rows index a sub-batch."""
    n, k = directions.shape[:2]
    if rows is None:
        rows = np.arange(n)
    origins = np.repeat(positions[rows], k, axis=0)
    dirs = directions[rows].reshape(-1, 2)
    t_max = np.full(len(origins), limit)
    hit = nav.ray_cast(origins, dirs, t_max, np.repeat(rows if owners is None else owners, k))
    return hit.reshape(len(rows), k)


def _near_obstacles(positions, nav, reach):
    """(N,) bool: whether the motion obstacle may be within ``reach`` of each vehicle."""
    return nav.clearance(positions) <= reach + 2.0 * nav.resolution


_NO_COLUMNS = np.zeros(0, dtype=np.intp)  # halfplane_rows_extent: every row reads every half-plane


@functools.lru_cache(maxsize=8)
def _base_dirs(k: int) -> np.ndarray:
    """(K, 2) unit vectors of the polar cells' K uniform rays (read-only)."""
    base = (np.arange(k) + 0.5) * (_TWO_PI / k)
    dirs = np.ascontiguousarray(np.stack([np.cos(base), np.sin(base)], axis=1))
    dirs.flags.writeable = False
    return dirs


def _polar_cells(positions, normals, offsets, disc, nav, n_rays, order=None):
    """Polar form of ``{n·(q - p_i) <= b} ∩ S_i ∩ B_disc(p_i)`` for every row: ``n_rays``
    uniform rays plus one ray through every vertex of the polygonal part.

    Returns (angles, directions, extent, normals, offsets, near): the pruned half-planes and
    whether visibility rays were cast, see :class:`SafeSets`."""
    n = len(positions)
    k = int(n_rays)
    base = (np.arange(k) + 0.5) * (_TWO_PI / k)  # half-step offset keeps rays off the axes
    base_dirs = np.broadcast_to(_base_dirs(k), (n, k, 2))
    base_angles = np.broadcast_to(base, (n, k))
    normals, offsets, columns = _prune_constraints(base_dirs, base_angles, normals, offsets, disc,
                                                   *(() if order is None else (order,)))
    base_ext, which = halfplane_extent(base_dirs, normals, offsets, with_index=True, columns=columns)
    which = np.where(base_ext < disc, which, -1)
    # Rays through the cell's vertices make the polar polygon exact for polygonal cells; a
    # crossing that is not a vertex (several edges between two rays) only adds a harmless ray.
    # (_crossings' theta where finite and _in_sector, compiled after numpy's arctan2)
    rows, cols, px, py = _kernels.line_crossings(which, normals, offsets, float(disc))
    rows, cols, theta = _cells.vertex_rays(rows, cols, np.arctan2(py, px), base_angles, _TWO_PI)
    vdir = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    # halfplane_extent(vdir[:, None], normals[rows], offsets[rows], columns=columns[rows])[:, 0]
    vext = _cells.halfplane_rows_extent(vdir, rows, normals, offsets,
                                          _NO_COLUMNS if columns is None else columns)
    # in angle order; padding repeats the last ray (zero-area triangles); each ray's unit vector
    # is numpy's cos and sin of its angle, computed once (base_dirs, vdir) and gathered
    # (and extent = np.minimum(cell_ext, disc) in the same pass)
    angles, directions, extent = _cells.merge_vertex_rays_dirs(base, _base_dirs(k), base_ext, rows, cols,
                                                               theta, vdir, vext, float(disc))
    near = _near_obstacles(positions, nav, disc)
    rows = np.flatnonzero(near)
    if rows.size:
        vis = _obstacle_extent(positions, directions, disc, nav, rows)
        extent[rows] = np.minimum(extent[rows], vis)
    return angles, directions, extent, normals, offsets, near, columns


def compute_safe_sets(positions, nav, params: ControllerParams, *, halfplanes=None, maps=None,
                      groups=None) -> SafeSets:
    """W_i = V_i ∩ S_i ∩ B_{R/2 - r}(p_i) for every vehicle, in polar form.

    Parameters
    ----------
    positions : (N, 2) float array
        Vehicle positions (m), already validated.
    nav : NavigationFunction
        Supplies the motion obstacle (its grid of valid cells) for S_i.
    params : ControllerParams
    halfplanes : optional
        :func:`cell_halfplanes`' result at these positions, when the caller already has it.
    maps, groups : optional
        As in :func:`flock_step` (a vector env's flocks in one call).

    Returns
    -------
    SafeSets
    """
    nav = Terrain(nav, maps)
    if halfplanes is None:
        halfplanes = _halfplanes(positions, params, groups)
        halfplanes = halfplanes[:2] + halfplanes[3:]
    normals, offsets, nbr, count, mirrored, *order = halfplanes  # (the offsets' row order, internally)
    angles, directions, extent, normals, offsets, near, columns = _polar_cells(
        positions, normals, offsets, params.disc_radius, nav, params.n_rays, *order
    )
    # A vehicle closer than 2r to a neighbour (cars in contact) has no safe set: it stands still
    # until the others make room.
    extent = np.where(_in_contact(offsets)[:, None], 0.0, np.maximum(extent, 0.0))
    return SafeSets(
        positions=positions,
        angles=angles,
        directions=directions,
        extent=extent,
        neighbours=nbr,
        neighbour_count=count,
        mirrored=mirrored,
        normals=normals,
        offsets=offsets,
        visible_limited=near,
        maps=nav.maps,
        columns=columns,
    )


def coverage_cells(positions, nav, params: ControllerParams, *, halfplanes=None, maps=None,
                   groups=None) -> np.ndarray:
    """The cells the weighted centroid is taken over: the paper's ``V_i ∩ S_i ∩ B_{R/2}(p_i)``
    of *point* vehicles (bisectors not moved by the radius nor the safety margin, disc R/2).

    The vehicle radius is our extension (the paper's vehicles are points).  It moves the
    bisectors of W_i, which bounds the step (safety, Prop. 4.1); taking the centroid over W_i
    as well would make every cell of a lattice shrink by r and the formation contract to
    spacing d - r (and with mirrors, vehicles on the flock's edge lean inwards).  Taken over
    this cell, the centroid is the paper's, and the lattice spacing is d for every radius.
    (:func:`flock_step` falls back to W_i's centroid where this one lies outside W_i.)

    Parameters
    ----------
    positions : (N, 2) float array
    nav : NavigationFunction
    params : ControllerParams
    halfplanes : optional
        ``cell_halfplanes(positions, params, point_vehicles=True)``, when the caller has it.

    Returns
    -------
    (N, K, 2) float array
        Star-polygon vertices relative to p_i (as :attr:`SafeSets.vertices`).
    """
    nav = Terrain(nav, maps)
    if halfplanes is None:
        normals, _, point_off, nbr, count, mirrored = _halfplanes(positions, params, groups)
        halfplanes = (normals, point_off, nbr, count, mirrored)
    normals, offsets, _, _, _, *order = halfplanes  # (the offsets' row order, internally)
    _, directions, extent, *_ = _polar_cells(positions, normals, offsets, 0.5 * params.R, nav, params.n_rays, *order)
    return directions * np.maximum(extent, 0.0)[:, :, None]


def _in_contact(offsets: np.ndarray) -> np.ndarray:
    """(N,) whether a vehicle is closer than 2r to a neighbour (a negative half-plane offset)."""
    return (offsets < 0.0).any(axis=1)


def ray_extent(safe: SafeSets, rows: np.ndarray, directions: np.ndarray, nav, params) -> np.ndarray:
    """Exact length of W_i along arbitrary rays.

    Parameters
    ----------
    rows : (n,) int array
        Vehicle index of each batch row.
    directions : (n, J, 2) float array
        Unit directions, J per row.

    Returns
    -------
    (n, J) float array of ray lengths (m).
    """
    nav = Terrain(nav, safe.maps)
    n = len(safe.positions)
    every = len(rows) == n and np.array_equal(rows, np.arange(n))  # the rows as they are: no gather
    normals, offsets, columns = safe.normals, safe.offsets, safe.columns
    if not every:
        normals, offsets = normals[rows], offsets[rows]
        columns = None if columns is None else columns[rows]
    ext = halfplane_extent(directions, normals, offsets, columns=columns)
    ext = np.minimum(ext, params.disc_radius)
    near = safe.visible_limited[rows]
    if near.any():
        sub = np.flatnonzero(near)
        vis = _obstacle_extent(safe.positions[rows], directions, params.disc_radius, nav, sub, owners=rows[sub])
        ext[sub] = np.minimum(ext[sub], vis)
    ext = np.where(_in_contact(offsets)[:, None], 0.0, ext)
    return np.maximum(ext, 0.0)


@functools.lru_cache(maxsize=8)
def _sector_directions(m: int, sub_rays: int):
    """Unit vectors of the M sector edges (M, 2) and of the M·sub_rays rays across them."""
    ang = (_TWO_PI / m) * np.arange(m)
    edges = np.ascontiguousarray(np.stack([np.cos(ang), np.sin(ang)], axis=1))
    a = (_TWO_PI / (m * sub_rays)) * np.arange(m * sub_rays)
    rays = np.ascontiguousarray(np.stack([np.cos(a), np.sin(a)], axis=1))
    edges.flags.writeable = False
    rays.flags.writeable = False
    return edges, rays


def _least_over_sectors(lengths: np.ndarray) -> np.ndarray:
    """(n, M) least of (n, M, S) ray lengths per sector (the S rays of :func:`_sector_directions`
    from its first edge), the next sector's first ray (its far edge) included."""
    return np.minimum(lengths.min(axis=2), np.roll(lengths[:, :, 0], -1, axis=1))


def sector_extent(safe: SafeSets, nav, params, n_sectors: int, sub_rays: int = 4) -> np.ndarray:
    """Lower bounds of W_i's ray lengths (:func:`ray_extent`) over angular sectors.

    Sector j holds the directions from angle 2πj/M to 2π(j+1)/M (M = ``n_sectors``).  Returns
    (N, M) ``bound`` with ``bound[i, j] <= ray_extent(i, u)`` for every direction u of sector j:
    exact for the half-planes (the Voronoi cell's and mirror neighbours' lines: a line's ray
    length is least at the sector's direction nearest its normal) and the disc; for the obstacle
    part (vehicles whose W_i the obstacles cut) the least of ``sub_rays + 1`` visibility rays
    across the sector, edges included — where an obstacle corner points into W_i between two of
    them it over-reaches by the corner's depth over their gap.  The safety shield of the car
    tracker tests points against it every physics step (a table look-up instead of a ray cast).
    """
    m = int(n_sectors)
    edges, rays = _sector_directions(m, int(sub_rays))
    columns = np.zeros(0, dtype=np.intp) if safe.columns is None else np.asarray(safe.columns, dtype=np.intp)
    bound = _kernels.halfplane_sector_bound(np.asarray(safe.normals, dtype=float),
                                            np.asarray(safe.offsets, dtype=float), columns, edges)
    bound = np.minimum(bound, params.disc_radius)
    near = np.flatnonzero(safe.visible_limited)
    if len(near):
        dirs = np.broadcast_to(rays, (len(near),) + rays.shape)
        vis = _obstacle_extent(safe.positions[near], dirs, params.disc_radius, Terrain(nav, safe.maps),
                               owners=near).reshape(len(near), m, int(sub_rays))
        bound[near] = np.minimum(bound[near], _least_over_sectors(vis))
    bound = np.where(_in_contact(safe.offsets)[:, None], 0.0, bound)
    return np.maximum(bound, 0.0)
