"""Pure geometry on numpy arrays: star-shaped safe sets in polar form, grid ray casting and
triangle quadrature.

Why polar form
--------------
The safe set W_i = V_i ∩ S_i ∩ B(p_i) of the paper (eq. 2) is *star-shaped with respect to p_i*:
V_i ∩ B is convex and contains p_i, and the visible set S_i is star-shaped from p_i by
definition.  A star-shaped set is described exactly by its radial function
``rho(theta) = sup{t : p_i + s*u(theta) ∈ W_i for all s < t}``, and ``rho`` of an intersection is
the minimum of the ``rho`` of the parts.  Each part has a cheap closed form on a batch of rays:

* the disc: a constant;
* a half-plane ``n·q <= b`` (``|n| = 1``, ``b > 0``): ``b / (n·u)`` where ``n·u > 0``;
* the visible set: the distance to the first blocked grid cell along the ray (grid DDA).

So the safe sets of a whole flock are (N, K) arrays of ray lengths, computed with array
operations instead of one shapely call chain per vehicle (1 to 2 ms per vehicle).  Every point
``p_i + t*u`` with ``t < rho`` lies in the exact W_i, which is what the safety guarantee needs;
the polygon through the ray end points is only used for the centroid quadrature and plots.

All lengths are in metres; "relative" coordinates are relative to the vehicle's position.
"""

from __future__ import annotations

import numpy as np

from ._lazy import geometry_kernels as _kernels

__all__ = [
    "TRIANGLE_RULES",
    "halfplane_extent",
    "grid_ray_cast",
    "fan_centroid",
    "star_polygon_area",
    "drop_collinear_vertices",
    "sequential_sum",
    "near_pairs",
    "neighbour_lists",
    "neighbour_order",
]

# Symmetric triangle quadrature rules: (barycentric coordinates (Q, 3), weights (Q,) summing to 1).
# Degree 5 is the 7-point Radon rule; checked exact on all monomials up to degree 5 in the tests.
_A5, _B5 = 0.059715871789770, 0.470142064105115
_C5, _D5 = 0.797426985353087, 0.101286507323456
TRIANGLE_RULES: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "deg1": (np.array([[1 / 3, 1 / 3, 1 / 3]]), np.array([1.0])),
    "deg2": (
        np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]]),
        np.full(3, 1 / 3),
    ),
    "deg5": (
        np.array(
            [
                [1 / 3, 1 / 3, 1 / 3],
                [_A5, _B5, _B5],
                [_B5, _A5, _B5],
                [_B5, _B5, _A5],
                [_C5, _D5, _D5],
                [_D5, _C5, _D5],
                [_D5, _D5, _C5],
            ]
        ),
        np.array([0.225] + [0.132394152788506] * 3 + [0.125939180544827] * 3),
    ),
}


def sequential_sum(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Sum along ``axis`` strictly left to right.

    ``np.sum`` uses pairwise summation whose grouping depends on the array length, so padding a
    row with zeros (because another vehicle has more rays) could change its last bits.  A
    sequential sum is unchanged by trailing zeros, which keeps each vehicle's result
    bit-identical whatever the rest of the flock does (the decentralization test).
    """
    return np.cumsum(values, axis=axis).take(-1, axis=axis)


def halfplane_extent(
    directions: np.ndarray, normals: np.ndarray, offsets: np.ndarray, *, with_index: bool = False,
    columns: np.ndarray | None = None,
):
    """Ray lengths to the boundary of an intersection of half-planes, for a batch of vehicles.

    Parameters
    ----------
    directions : (N, K, 2) float array
        Unit ray directions per vehicle.
    normals : (N, M, 2) float array
        Unit outward normals ``n`` of the half-planes ``n·q <= b`` (q relative to the vehicle).
    offsets : (N, M) float array
        Distances ``b`` (m) from the vehicle to each boundary line; ``inf`` for padding.  A line
        with ``b <= 0`` (the vehicle on or beyond it) blocks every ray with ``n·u > 0`` at once.
    with_index : bool
        Also return which constraint binds.
    columns : (N,) int array, optional
        Read only the first ``columns[i]`` half-planes of row i (>= 1; the rest are known not to
        cut the cell where it matters, see ``controller._prune_constraints``).

    Returns
    -------
    extent : (N, K) float array
        Distance (m) along each ray to the first boundary line; ``inf`` if none is hit.
    which : (N, K) int array, only if ``with_index``
        Column of the binding constraint (``-1`` where none).
    """
    n, k = directions.shape[:2]
    if normals.shape[1] == 0:
        ext = np.full((n, k), np.inf)
        return (ext, np.full((n, k), -1, dtype=np.intp)) if with_index else ext
    # Ray k meets line m at t = b_m / (n_m·u_k) when n_m·u_k > 0: the nearest line has the
    # largest (n_m·u_k) / b_m, which needs no division per element and no masking (padding has
    # 1/b = 0, lines behind the ray give ratios <= 0; b <= 0 gets an inverse so large that any
    # ray with n·u > 0 stops at once).  Compiled: one pass instead of an (N, K, M) temporary.
    ext, which = _kernels.halfplane_bound(
        np.asarray(directions, dtype=float), np.asarray(normals, dtype=float), np.asarray(offsets, dtype=float),
        with_index, _ALL_COLUMNS if columns is None else np.asarray(columns, dtype=np.intp))
    return (ext, which) if with_index else ext


def grid_ray_cast(
    origins: np.ndarray,
    directions: np.ndarray,
    t_max: np.ndarray,
    free_cells: np.ndarray,
    grid_origin: tuple[float, float],
    h: float,
    padded=None,
) -> np.ndarray:
    """Distance along rays to the first non-free cell of a uniform grid (vectorized DDA).

    Cell ``(i, j)`` is the closed square ``[x0 + i h, x0 + (i+1) h] × [y0 + j h, y0 + (j+1) h]``.
    The ray walks cell to cell (Amanatides–Woo); where it passes exactly through a cell corner
    it visits both side cells, so it never slips diagonally between two blocked cells.

    Parameters
    ----------
    origins : (n, 2) float array
        Ray origins (m); each should lie in a free cell.
    directions : (n, 2) float array
        Unit directions.
    t_max : (n,) float array
        Length (m) beyond which the caller does not care; rays that reach it return ``inf``.
    free_cells : (nx, ny) bool array
        True for cells the ray may cross; outside the grid counts as blocked.
    grid_origin : (x0, y0)
        Position (m) of the lower-left corner of cell (0, 0).
    h : float
        Cell size (m).
    padded : optional (table, base, nx, ny)
        The grid as a flat table with a blocked border, ``table[base + (i + 1) (ny + 2) + j + 1]``
        = cell (i, j) (:attr:`NavigationFunction._valid_padded`, raveled), so the walk needs no
        bounds checks; ``base``, ``nx``, ``ny`` may be (n,) arrays, one grid per ray (a
        :class:`~voroflock_env.navigation.NavigationStack`, then ``grid_origin`` is (n, 2) and
        ``free_cells`` is ignored).  The same walk and arithmetic, so a ray gives the same
        distance on its own grid.

    Returns
    -------
    (n,) float array
        Distance (m) to the entry point of the first blocked cell (0 if the origin's cell is
        blocked), or ``inf`` if the ray stays free up to ``t_max``.
    """
    n = origins.shape[0]
    if n == 0:
        return np.full(0, np.inf)
    if padded is None:
        nx, ny = free_cells.shape
        table = np.pad(free_cells, 1).reshape(-1)
        base = 0
    else:
        table, base, nx, ny = padded
    if np.ndim(grid_origin) == 2 or np.ndim(base) or np.ndim(nx) or np.ndim(ny):
        # a grid per ray
        origin = np.broadcast_to(np.asarray(grid_origin, dtype=float), (n, 2))
        shape = np.empty((n, 2), dtype=np.intp)
        shape[:, 0] = nx
        shape[:, 1] = ny
        base = np.broadcast_to(np.asarray(base, dtype=np.intp), (n,))
        slots, per = np.arange(n, dtype=np.intp), 1
    else:
        origin = np.asarray(grid_origin, dtype=float).reshape(1, 2)
        shape = np.array([[nx, ny]], dtype=np.intp)
        base = np.array([base], dtype=np.intp)
        slots, per = _ZERO_SLOT, n
    return grid_walk(origins, directions, t_max, table, base, origin, shape, slots, per, h)


def grid_walk(origins, directions, t_max, table, base, origin, shape, slots, per, h) -> np.ndarray:
    """The walk of :func:`grid_ray_cast` on grids given as tables: ray ``t`` on grid
    ``m = slots[t // per]``, whose padded flat table starts at ``table[base[m]]``, lower-left
    corner ``origin[m]`` (m), ``shape[m]`` cells ((M,) and (M, 2) arrays).  Returns (n,)."""
    return _kernels.grid_walk(np.ascontiguousarray(origins, dtype=float),
                              np.ascontiguousarray(directions, dtype=float),
                              np.ascontiguousarray(t_max, dtype=float), table, base, origin, shape,
                              slots, per, float(h))


_ZERO_SLOT = np.zeros(1, dtype=np.intp)  # the one grid of every ray (per = n)
_ALL_COLUMNS = np.zeros(0, dtype=np.intp)  # halfplane_bound: every row reads every half-plane


def drop_collinear_vertices(vertices: np.ndarray) -> np.ndarray:
    """Remove repeated vertices and vertices on the segment between their neighbours.

    The polar form samples a straight cell edge with many rays; their end points add nothing to
    the polygon but fan triangles.  Dropping them leaves the same polygon with far fewer
    triangles (a hexagonal cell: 6 instead of ~70), which is where the centroid's cost goes.
    Neighbours are taken cyclically among a row's own distinct vertices, so the result of a row
    does not depend on how much padding the batch gave it.

    Parameters
    ----------
    vertices : (N, K, 2) float array
        Star polygons relative to their centres, counter-clockwise (padding repeats a vertex).

    Returns
    -------
    (N, K', 2) float array
        The same polygons, kept vertices first in their order, padded by repeating the last
        kept vertex (zero-area fan triangles).
    """
    if vertices.shape[1] == 0:
        return vertices
    return _kernels.collinear_compact(np.ascontiguousarray(vertices, dtype=float))


def star_polygon_area(vertices: np.ndarray) -> np.ndarray:
    """Area (m²) of star polygons given by their vertices relative to the star centre.

    Parameters
    ----------
    vertices : (N, K, 2) float array
        Vertices in angular order (counter-clockwise); the polygon closes from the last to the
        first vertex.  Repeated vertices (padding) contribute nothing.
    """
    nxt = np.roll(vertices, -1, axis=1)
    cross = vertices[:, :, 0] * nxt[:, :, 1] - vertices[:, :, 1] * nxt[:, :, 0]
    return 0.5 * sequential_sum(cross, axis=1)


def _subdivision_barycentrics(levels: int) -> np.ndarray:
    """Barycentric vertices (4**levels, 3, 3) of a triangle's midpoint subdivision."""
    tris = np.eye(3)[None]
    for _ in range(levels):
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.concatenate(
            [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
        )
    return tris


_REFINE_LEVELS = 3
_STEEP = 1.5  # range of the exponent over a triangle above which it is refined
_REFINE_BARY = None  # built lazily: (S*Q, 3) node barycentrics and (S*Q,) weights


def _refined_rule(rule: str):
    global _REFINE_BARY
    if _REFINE_BARY is None or _REFINE_BARY[0] != rule:
        bary, weights = TRIANGLE_RULES[rule]
        subs = _subdivision_barycentrics(_REFINE_LEVELS)  # (S, 3, 3), each of area 1/S
        nodes = np.einsum("qk,skc->sqc", bary, subs).reshape(-1, 3)
        w = np.tile(weights, len(subs)) / len(subs)
        _REFINE_BARY = (rule, nodes, w)
    return _REFINE_BARY[1], _REFINE_BARY[2]


def fan_centroid(
    centres: np.ndarray,
    vertices: np.ndarray,
    density_exponent,
    rule: str = "deg5",
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted centroid of star polygons with density ``exp(-g(q))``, by fan triangulation.

    Each polygon is split into the triangles (centre, v_k, v_k+1), which cover a star polygon
    exactly, and each triangle is integrated with a symmetric rule of ``TRIANGLE_RULES``.
    ``g`` is the navigation function up to an affine map, so it is piecewise linear: on a
    triangle where it is linear the rule is very accurate (only ``exp`` of a linear function is
    approximated), but a kink of f inside a triangle (a ridge behind an obstacle, the axes
    through the goal) costs accuracy.  Triangles whose nodes deviate from the linear
    interpolant of the corner values are therefore integrated again on a ``4**3`` midpoint
    subdivision, and so are triangles over which the exponent varies by more than 1.5 (large
    k).  The measured error against a fine reference is tested (``test_centroid_quadrature_error_below_1e_3_d``).

    Parameters
    ----------
    centres : (N, 2) float array
        Star centres (m), absolute coordinates.
    vertices : (N, K, 2) float array
        Polygon vertices relative to the centres, counter-clockwise, closing implicitly.
    density_exponent : callable
        ``g(points (n, 2), owner (n,)) -> (n,)``: the exponent of the density at absolute
        points; ``owner`` is the row (vehicle) each point belongs to.  The caller shifts it
        (``k (f - f_ref)``) so that ``exp(-g)`` neither underflows nor overflows; the centroid
        does not depend on the shift (the paper's Lemma 4.6).  An object that also has
        ``on_fan(centres, vertices, bary) -> (g (N, K·Q + K + 1), area (N, K))`` and
        ``on_sub_triangles(centres, vertices, rows, cols, sub_bary) -> (m, S)`` (its values at
        the points of :func:`voroflock_env._kernels.fan_nodes` / ``fan_sub_nodes``) is asked
        for those instead (``controller.GridExponent``: compiled, the points never stored).
    rule : {"deg1", "deg2", "deg5"}
        Quadrature rule per triangle.

    Returns
    -------
    centroid : (N, 2) float array
        Absolute centroid (m).  For an empty polygon, the centre itself.
    mass : (N,) float array
        Integral of ``exp(-g)`` over the polygon (m², in the shifted units).
    """
    bary, weights = TRIANGLE_RULES[rule]
    centres = np.ascontiguousarray(centres, dtype=float)
    vertices = np.ascontiguousarray(vertices, dtype=float)
    n_vehicles, k_tri = vertices.shape[:2]
    q_nodes = len(weights)
    # Compiled (voroflock_env._kernels): the rule's nodes, the triangle sums and the
    # refinement test in single passes; exp is numpy's.  One density call for the nodes, the
    # polygon vertices and the centre, grouped by vehicle.
    # A density that can evaluate itself on the fan (controller's grid exponent, compiled) gets
    # the same numbers without the points being stored.
    fused = getattr(density_exponent, "on_fan", None)
    if fused is not None:
        g_all, area = fused(centres, vertices, bary)
    else:
        points, area = _kernels.fan_nodes(centres, vertices, bary)
        owner = np.repeat(np.arange(n_vehicles), points.shape[1])
        g_all = np.asarray(density_exponent(points.reshape(-1, 2), owner), dtype=float).reshape(n_vehicles, -1)
    dens = np.exp(-g_all[:, : k_tri * q_nodes])
    tri_mass, tri_mx, tri_my, refine = _kernels.fan_sums(vertices, area, g_all, dens, bary, weights, _STEEP)
    if refine.any():
        # a kink of f inside the triangle, or a steep density (large k): the 4**3 subdivision
        rows, cols = np.nonzero(refine)
        rb, rw = _refined_rule(rule)
        if fused is not None:
            g_sub = density_exponent.on_sub_triangles(centres, vertices, rows, cols, rb)
        else:
            sub_points = _kernels.fan_sub_nodes(centres, vertices, rows, cols, rb)
            g_sub = np.asarray(
                density_exponent(sub_points.reshape(-1, 2), np.repeat(rows, sub_points.shape[1])), dtype=float,
            ).reshape(len(rows), -1)
        _kernels.fan_sub_sums(vertices, area, rows, cols, np.exp(-g_sub), rb, rw, tri_mass, tri_mx, tri_my)
    return _kernels.fan_total(centres, area, tri_mass, tri_mx, tri_my)


def _entering_hits(segments, origins, directions):
    """Entering-crossing distances (P, M) of rays from origins (P, 2) along directions
    (P or 1, M, 2) with segments (P, 2, 2) (blocked side on the left of a -> b), inf where none."""
    a = segments[:, 0]
    e = segments[:, 1] - a
    w = a - origins
    ux, uy = directions[..., 0], directions[..., 1]
    denom = ux * e[:, 1:2] - uy * e[:, 0:1]  # cross(u, e) < 0: moving into the left side
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0:1] * e[:, 1:2] - w[:, 1:2] * e[:, 0:1]) / denom
        s = (w[:, 0:1] * uy - w[:, 1:2] * ux) / denom
    ok = (denom < 0) & (s >= 0) & (s <= 1) & (t >= 0)
    return np.where(ok, t, np.inf)


#: Angular slack (rad) of the fan cast's culling, far above the rounding of the angles.
_FAN_SLACK = 1e-7


def _fan_cast(out, origins, directions, max_range, pts, segments):
    """Fill ``out`` (n, M) with the first entering crossing along M shared directions, from
    candidate (origin ``pts``, ``segments`` (P, 2, 2)) pairs.

    A ray can only meet a segment inside the angle the segment subtends from the origin, so each
    pair is tested only against the directions in that angle (plus a slack), usually one or two
    of the M (measured: 16 rays, 3x less work than testing all of them); the tests are
    :func:`_entering_hits`' arithmetic on the same numbers, so the distances are the same bits.
    """
    m = len(directions)
    a = segments[:, 0] - origins[pts]
    b = segments[:, 1] - origins[pts]
    th_a = np.arctan2(a[:, 1], a[:, 0])
    th_b = np.arctan2(b[:, 1], b[:, 0])
    lo = np.minimum(th_a, th_b)
    width = np.abs(th_a - th_b)
    wrap = width > np.pi  # the short arc crosses ±π: it runs from the larger angle up
    lo = np.where(wrap, np.maximum(th_a, th_b), lo)
    width = np.where(wrap, 2.0 * np.pi - width, width)
    # Test every direction where the angle says nothing: the origin on the segment or its line
    # (a ray may then enter the blocked side at t = 0, at any angle), near-π arcs, anything odd.
    la = np.hypot(a[:, 0], a[:, 1])
    lb = np.hypot(b[:, 0], b[:, 1])
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    full = ~((width < np.pi - 1e-6) & (np.abs(cross) > 1e-9 * la * lb) & (np.minimum(la, lb) > 1e-12))
    phi = np.mod(np.arctan2(directions[:, 1], directions[:, 0]), 2.0 * np.pi)
    order = np.argsort(phi, kind="stable")
    phi_sorted = np.concatenate([phi[order], phi[order] + 2.0 * np.pi])
    start_angle = np.mod(lo - _FAN_SLACK, 2.0 * np.pi)
    first = np.searchsorted(phi_sorted, start_angle, side="left")
    last = np.searchsorted(phi_sorted, start_angle + width + 2.0 * _FAN_SLACK, side="right")
    count = np.where(full, m, np.minimum(last - first, m))
    first = np.where(full, 0, first)
    pair = np.repeat(np.arange(len(pts)), count)
    offset = np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    k = order[(first[pair] + offset) % m]
    t = _entering_hits(segments[pair], origins[pts[pair]], directions[k][:, None, :])[:, 0]
    flat = out.reshape(-1)
    np.minimum.at(flat, pts[pair] * m + k, t)
    return np.minimum(out, max_range, out=out)


#: Side (m) of the cells of a segment set's candidate grid: a range query of 3 m reads 7 × 7
#: cells, a move of a few centimetres 1–4.  Larger maps get larger cells (:data:`_MAX_CELLS`).
SEGMENT_CELL = 1.0
_MAX_CELLS = 512


class _SegmentGrid:
    """One segment set's cell lists for :func:`voroflock_env._kernels.segment_candidates`."""

    __slots__ = ("origin", "cell", "dims", "start", "items")

    def __init__(self, segments: np.ndarray, cell: float = SEGMENT_CELL) -> None:
        if len(segments) == 0:
            self.origin, self.cell, self.dims = (0.0, 0.0), 1.0, (0, 0)
            self.start, self.items = np.zeros(1, dtype=np.intp), np.zeros(0, dtype=np.intp)
            return
        pts = segments.reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        cell = max(float(cell), float((hi - lo).max()) / _MAX_CELLS, 1e-6)
        nx, ny = (int(np.floor((hi[k] - lo[k]) / cell)) + 1 for k in range(2))
        self.origin, self.cell, self.dims = (float(lo[0]), float(lo[1])), cell, (nx, ny)
        self.start, self.items = _kernels.bucket_segments(segments, lo[0], lo[1], cell, nx, ny)


class _SegmentPool:
    """Every slot's segments and cell lists in growable arrays, for
    :func:`voroflock_env._kernels.segment_candidates`: replacing a slot appends the new data
    (its cost is the new map's, not the stack's) and the pool is compacted once dead data
    outweighs the live."""

    def __init__(self, casters) -> None:
        self._casters = list(casters)
        e = len(self._casters)
        self.grid = np.zeros((e, 3))
        self.dims = np.zeros((e, 2), dtype=np.intp)
        self.cell0 = np.zeros(e, dtype=np.intp)
        self._compact()

    def _live(self):
        return (sum(len(c.segments) for c in self._casters), sum(len(c._grid.start) for c in self._casters),
                sum(len(c._grid.items) for c in self._casters))

    def _compact(self) -> None:
        ns, nc, ni = self._live()
        self.segments = np.zeros((max(2 * ns, 16), 2, 2))
        self.starts = np.zeros(max(2 * nc, 16), dtype=np.intp)
        self.items = np.zeros(max(2 * ni, 16), dtype=np.intp)
        self._fill = [0, 0, 0]
        for slot, caster in enumerate(self._casters):
            self._put(slot, caster)

    def _put(self, slot: int, caster) -> None:
        g = caster._grid
        ns, nc, ni = self._fill
        k, c, i = len(caster.segments), len(g.start), len(g.items)
        self.segments[ns: ns + k] = caster.segments
        self.starts[nc: nc + c] = g.start + ni
        self.items[ni: ni + i] = g.items + ns
        self.grid[slot] = (*g.origin, g.cell)
        self.dims[slot] = g.dims
        self.cell0[slot] = nc
        self._fill = [ns + k, nc + c, ni + i]

    def replace(self, slot: int, caster) -> None:
        self._casters[slot] = caster
        g = caster._grid
        need = (len(caster.segments), len(g.start), len(g.items))
        room = (len(self.segments), len(self.starts), len(self.items))
        if any(f + n > r for f, n, r in zip(self._fill, need, room)):
            self._compact()  # live data at most half of the new pool: appends are amortised O(new)
        else:
            self._put(slot, caster)

    def tables(self):
        return self.segments, self.grid, self.dims, self.cell0, self.starts, self.items


class SegmentRayCaster:
    """Exact ray casting against a fixed set of segments, for range sensors.

    The segments (for the env: the boundary of the navigation function's motion obstacle) sit
    in a uniform grid of cells (:data:`SEGMENT_CELL`); one compiled pass finds the segments
    within reach of every origin (:func:`voroflock_env._kernels.segment_candidates`: those its
    distance square reads, within the reach by their exact distance plus a slack), and the
    ray–segment intersections are then a single array computation.  Any superset of the
    segments within reach gives the same distances, bit for bit (each distance is a minimum
    over candidates, and a farther segment cannot lower it), so the candidate search is free to
    be fast: it replaced a shapely STRtree (``dwithin`` queries), same-run A/B in docs/decisions/2026-12-25-compiled-kernels-equal-numpy.md.
    The grid walk before it was 2.5× slower for 16 rays of 3 m at h = 0.1.

    Only *entering* crossings count: each segment is oriented with the blocked side on its left
    (shapely's counter-clockwise exteriors and clockwise holes), and a ray hits it only when it
    moves into that side.  So a vehicle resting on the boundary can move away from it, and can
    never move through it.

    Parameters
    ----------
    segments : (S, 2, 2) float array
        Segment end points (m), blocked side on the left of a -> b.
    """

    def __init__(self, segments: np.ndarray) -> None:
        self.segments = np.ascontiguousarray(np.asarray(segments, dtype=float).reshape(-1, 2, 2))
        self._grid = _SegmentGrid(self.segments)
        self._pool = None  # made at the first query

    def __getstate__(self) -> dict:
        return {"segments": self.segments}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["segments"])  # the grid is rebuilt (cheap), not pickled

    @classmethod
    def from_geometry(cls, geometry) -> "SegmentRayCaster":
        """All boundary segments of a shapely (Multi)Polygon."""
        import shapely

        polys = [shapely.orient_polygons(g) for g in shapely.get_parts(geometry) if g.geom_type == "Polygon"]
        rings = shapely.get_parts(shapely.get_rings(polys)) if polys else []
        segs = []
        for ring in rings:
            c = shapely.get_coordinates(ring)
            if len(c) >= 2:
                segs.append(np.stack([c[:-1], c[1:]], axis=1))
        return cls(np.concatenate(segs) if segs else np.zeros((0, 2, 2)))

    def candidates(self, origins: np.ndarray, distance: float):
        """``(pts (P,), segs (P,))``: every segment within ``distance`` of each origin (and a
        few just beyond), as indices into ``origins`` and :attr:`segments`."""
        origins = np.ascontiguousarray(origins, dtype=float)
        if self._pool is None:
            self._pool = _SegmentPool([self])
        return _kernels.segment_candidates(origins, np.zeros(len(origins), dtype=np.intp), float(distance),
                                           *self._pool.tables())

    def cast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        """Distance to the first segment along each ray, capped at ``max_range``.

        Parameters
        ----------
        origins : (n, 2) float array
        directions : (M, 2) float array
            Unit directions, the same for every origin.
        max_range : float
            m.

        Returns
        -------
        (n, M) float array of distances (m), ``max_range`` where nothing is hit.
        """
        origins = np.asarray(origins, dtype=float)
        out = np.full((len(origins), len(directions)), float(max_range))
        if len(self.segments) == 0 or len(origins) == 0:
            return out
        pts, segs = self.candidates(origins, max_range)
        if len(pts) == 0:
            return out
        return _fan_cast(out, origins, directions, max_range, pts, self.segments[segs])

    def cast_each(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Distance to the first entering crossing along one ray per origin.

        Parameters
        ----------
        origins, directions : (n, 2) float arrays
        lengths : (n,) float array
            How far (m) each ray matters.

        Returns
        -------
        (n,) float array: the distance, or ``inf`` if no crossing within ``lengths``.
        """
        origins = np.asarray(origins, dtype=float)
        out = np.full(len(origins), np.inf)
        if len(self.segments) == 0 or len(origins) == 0:
            return out
        pts, segs = self.candidates(origins, float(np.max(lengths, initial=0.0)))
        return _cast_each_pairs(out, origins, directions, lengths, pts, self.segments[segs])


def _cast_each_pairs(out, origins, directions, lengths, pts, segments):
    """``out`` (n,) lowered to each origin's first entering crossing among its candidate
    ``segments`` (P, 2, 2) (origin ``pts``), within its ray's length."""
    if len(pts) == 0:
        return out
    t = _entering_hits(segments, origins[pts], directions[pts][:, None, :])[:, 0]
    t = np.where(t <= lengths[pts], t, np.inf)
    np.minimum.at(out, pts, t)
    return out


class SegmentStack:
    """The segment sets of several maps (a vector env's copies) cast as one array program.

    Every query takes each origin's map slot.  A ray meets only its own map's segments and the
    distances are :class:`SegmentRayCaster`'s arithmetic on the same segments, so a ray gives
    the same distance, bit for bit, as on its own map's caster.

    Each slot keeps its own candidate grid (the caster's) in one pool of arrays, and one compiled
    pass over every origin reads only its own slot's cells.  :meth:`replace` (an auto-reset drew
    a new map) appends the new slots' data to the pool; it is compacted once the dead data
    outweighs the live, so a replacement costs about its own map, not the stack.

    Parameters
    ----------
    casters : sequence of SegmentRayCaster
        Slot 0 first.
    reach : float
        The longest query distance (m) that will be asked (range or move length); kept for
        callers, the grid needs no bound.
    """

    def __init__(self, casters, reach: float) -> None:
        self._pool = _SegmentPool(casters)
        self._reach = float(reach)

    def __len__(self) -> int:
        return len(self._pool.grid)

    def replace(self, items) -> None:
        """Replace slots' segments: ``items`` is a sequence of (slot, SegmentRayCaster)."""
        for slot, caster in items:
            self._pool.replace(slot, caster)

    def _pairs(self, origins, maps, distance):
        """Candidate (origin index (P,), segments (P, 2, 2)) of each origin's own map within
        ``distance`` (a superset: see :class:`SegmentRayCaster`)."""
        tables = self._pool.tables()
        pts, idx = _kernels.segment_candidates(np.ascontiguousarray(origins, dtype=float),
                                               np.ascontiguousarray(maps, dtype=np.intp), float(distance), *tables)
        return pts, tables[0][idx]

    def cast(self, origins, directions, max_range: float, maps) -> np.ndarray:
        """(n, M) distances along M shared directions; see :meth:`SegmentRayCaster.cast`."""
        origins = np.asarray(origins, dtype=float)
        maps = np.asarray(maps, dtype=np.intp)
        out = np.full((len(origins), len(directions)), float(max_range))
        if len(origins) == 0:
            return out
        pts, segs = self._pairs(origins, maps, float(max_range))
        if len(pts) == 0:
            return out
        return _fan_cast(out, origins, directions, max_range, pts, segs)

    def cast_each(self, origins, directions, lengths, maps) -> np.ndarray:
        """(n,) distance along one ray per origin; see :meth:`SegmentRayCaster.cast_each`."""
        origins = np.asarray(origins, dtype=float)
        maps = np.asarray(maps, dtype=np.intp)
        out = np.full(len(origins), np.inf)
        if len(origins) == 0:
            return out
        pts, segs = self._pairs(origins, maps, float(np.max(lengths, initial=0.0)))
        return _cast_each_pairs(out, origins, directions, lengths, pts, segs)


#: Flocks of at most this many vehicles get their pairs from a dense distance table instead of
#: a cKDTree (measured: at N = 20 the table is ~4x faster than the tree for 1 to 1024 flocks).
DENSE_PAIRS_MAX = 64


def candidate_pairs(positions: np.ndarray, reach: float, groups=None) -> np.ndarray:
    """(P, 2) index pairs i < j of the same group that may be within ``reach``: a superset of
    the pairs whose exact distance is < reach (callers measure it), never crossing groups.

    Small flocks (contiguous groups of one size <= :data:`DENSE_PAIRS_MAX`, as a vector env
    lays them out) use a dense (G, S, S) distance table; otherwise one cKDTree over all groups,
    each moved along x clear of the others for the query only.  Either way the callers compute
    distances from the unmoved positions, so a group's pairs are those it has alone.
    """
    n = len(positions)
    size = _block_size(n, groups)
    if size is not None and size <= DENSE_PAIRS_MAX:
        p = positions.reshape(-1, size, 2)
        dist = np.linalg.norm(p[:, None, :, :] - p[:, :, None, :], axis=-1)  # (G, S, S)
        i, j = np.triu_indices(size, 1)
        g, k = np.nonzero(dist[:, i, j] <= reach * (1.0 + 1e-12) + 1e-12)
        return np.stack([g * size + i[k], g * size + j[k]], axis=1).astype(np.intp)
    from scipy.spatial import cKDTree

    if groups is None:
        return cKDTree(positions).query_pairs(reach, output_type="ndarray")
    groups = np.asarray(groups)
    g = groups.astype(float)
    span = float(np.ptp(positions[:, 0])) + 2.0 * reach + 1.0
    shifted = positions + np.stack([g * span, np.zeros_like(g)], axis=1)
    # the shift rounds positions by ~1e-16 of their size: widen the query by far more than that
    slack = 1e-9 * (1.0 + float(np.abs(shifted).max(initial=0.0)))
    pairs = cKDTree(shifted).query_pairs(reach + slack, output_type="ndarray")
    if len(pairs):
        pairs = pairs[groups[pairs[:, 0]] == groups[pairs[:, 1]]]
    return pairs


def near_pairs(positions: np.ndarray, reach: float, groups=None) -> np.ndarray:
    """:func:`candidate_pairs`' superset of the pairs within ``reach``, in no particular order
    (for callers that use them as a set): one flock beyond the dense table's from a compiled
    grid of cells (``_kernels.grid_pairs``), else :func:`candidate_pairs`."""
    if groups is None and len(positions) > DENSE_PAIRS_MAX:
        ok, pairs = _kernels.grid_pairs(np.ascontiguousarray(positions, dtype=float), float(reach),
                                        16 * len(positions) + 4096)
        if ok:
            return pairs
    return candidate_pairs(positions, reach, groups)


def neighbour_lists(positions: np.ndarray, R: float, groups=None):
    """Every vehicle's neighbours closer than R (the open disc), never crossing groups, as lists.

    One :func:`near_pairs` query, the exact distances ``np.linalg.norm(p_j - p_i)``
    (compiled: the same arithmetic) and a sort of each vehicle's row of (neighbour, pair) keys
    instead of a lexsort of every pair.  The last call's lists are kept (read-only) and
    returned again for the same positions, R and groups (bit for bit): the env's observation
    and the controller's next step read the same positions.

    Returns
    -------
    start : (n + 1,) int array
        Vehicle i's neighbours are ``dst[start[i]:start[i + 1]]``, in increasing index.
    dst : (P,) int array
    dist : (P,) float array
        ``|p_dst - p_i|`` (m).
    """
    positions = np.ascontiguousarray(positions, dtype=float)
    n = len(positions)
    key = (positions.shape, positions.tobytes(), float(R),
           None if groups is None else np.ascontiguousarray(groups, dtype=np.intp).tobytes())
    last = _LAST_LISTS[0]
    if last is not None and last[0] == key:
        return last[1]
    if n < 2:
        lists = np.zeros(n + 1, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros(0)
    else:
        pairs = np.ascontiguousarray(near_pairs(positions, R, groups), dtype=np.intp).reshape(-1, 2)
        if n >= 2**31 or len(pairs) >= 2**32:
            raise ValueError(f"neighbour_lists: {n} vehicles, {len(pairs)} candidate pairs: more than the keys hold")
        keys, dist, kb, deg = _kernels.pair_keys(positions, pairs, float(R))
        keys.sort(axis=1)  # distinct integers: numpy's sort, any algorithm, the same order
        lists = _kernels.neighbour_lists(keys, dist, kb, deg)
    for a in lists:
        a.flags.writeable = False
    _LAST_LISTS[0] = (key, lists, [None])
    return lists


_LAST_LISTS = [None]  # (key, lists, [their order by distance or None]) of the last neighbour_lists call


def neighbour_order(start: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Each list of :func:`neighbour_lists` in order of distance, ties by index (the stable
    argsort of the row's distances): (P,) positions within the rows, row i's at
    ``start[i]:start[i + 1]``.  The rows' keys (distance bits and position, distinct) are sorted
    by numpy's sort along the rows: an exact integer sort, any algorithm gives the same order.
    Kept with the last lists (read-only)."""
    last = _LAST_LISTS[0]
    mine = last is not None and last[1][0] is start and last[1][2] is dist
    if mine and last[2][0] is not None:
        return last[2][0]
    keys, packed, bits = _kernels.distance_keys(start, dist)
    keys.sort(axis=1)
    order = _kernels.distance_order(start, dist, keys, packed, bits)
    if mine:
        order.flags.writeable = False
        last[2][0] = order
    return order


def _block_size(n: int, groups) -> int | None:
    """S when the n rows are contiguous groups of S (one group when ``groups`` is None), else None."""
    if n == 0:
        return None
    if groups is None:
        return n
    groups = np.asarray(groups)
    count = int(groups[-1]) + 1
    if count <= 0 or n % count:
        return None
    size = n // count
    if groups[0] != 0 or not np.array_equal(groups, np.repeat(np.arange(count), size)):
        return None
    return size
