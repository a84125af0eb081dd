"""Compiled inner loops of :mod:`voroflock_env.geometry` (numba): the grid ray walk, the
half-plane extents, the fan centroid's nodes and sums, the collinear-vertex drop, the
segment candidates of the range rays and the contact check (a grid of cells per map), and the
neighbour lists (pairs within R from a cell grid, per vehicle by index and by distance, and the
observation's neighbour terms, without a lexsort of every pair: issue 34).  The
navigation function's kernels are in :mod:`voroflock_env.navigation._kernels`, the controller's
in :mod:`voroflock_env.controller._kernels`; the ray walk and the half-plane reductions here are
shared with the controller's (inlined there).

Why compiled (profiled first, cProfile of the vector env's batched Voronoi step, 64 copies of
``random``, 10 vehicles): the time was spread over chains of 10–30 numpy passes over arrays of
10⁴–10⁶ elements, each with its temporaries — f at the quadrature nodes (the fan centroid,
33 %), the half-plane extents (20 %), the visibility walk (16 %), sorting and gathering the
polar cells' rays.  One fused loop per element does the same work without them: 2.5–3× the
batched controller's speed in a same-run A/B against the numpy code (docs/decisions/2026-12-25-compiled-kernels-equal-numpy.md).
numpy stays where it is one call on a large array anyway.

Bit for bit: every kernel performs the numpy formulation's floating-point operations in the
same order, with the same operands (numba compiles without fast-math, so nothing is
contracted into fused multiply-adds or reassociated), and reproduces numpy's tie and NaN rules
(``argmin``/``argmax`` take the first minimum/maximum, or the first NaN; ``np.minimum``,
``np.maximum``, ``np.clip`` as numpy defines them).  No transcendental function is compiled here
(``exp``, ``arctan2``, ``hypot`` of the crossings, ``cos`` and ``sin`` stay numpy's; the
collinear test's ``hypot`` is libm's, as numpy's is), so every trajectory, table and model of
the project is unchanged.  The numpy formulations are kept as the oracle of
``tests/test_kernels.py`` (``tests/numpy_reference.py``).

Compiled on first use and cached beside the module (numba's ``cache=True``; a read-only
install caches in the user's cache directory): ~20 s once per machine for all of them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bucket_segments", "collinear_compact", "fan_nodes", "fan_sub_nodes", "fan_sub_sums", "fan_sums",
           "fan_total", "grid_pairs", "grid_walk", "halfplane_bound", "distance_keys",
           "distance_order", "neighbour_lists", "pair_keys", "pair_terms", "pairs_in_order",
           "segment_candidates"]


@njit(cache=True, nogil=True, inline="always")
def _walk(ox, oy, dx, dy, tm, table, base_m, origin_x, origin_y, nx, ny, h):  # pragma: no cover - compiled
    """One ray of :func:`grid_walk` on the grid whose padded table starts at ``table[base_m]``."""
    width = ny + 2
    gx = (ox - origin_x) / h
    gy = (oy - origin_y) / h
    # The start cell is the one the ray enters first: nudging along the ray decides ties on
    # cell boundaries in the ray's favour only when the cell it moves into is free.
    ci = int(np.floor(gx + 1e-9 * dx))
    cj = int(np.floor(gy + 1e-9 * dy))
    inv_dx = 1.0 / abs(dx) if dx != 0 else np.inf
    inv_dy = 1.0 / abs(dy) if dy != 0 else np.inf
    next_x = ((ci + 1 - gx) if dx > 0 else (gx - ci)) * h * inv_dx
    next_y = ((cj + 1 - gy) if dy > 0 else (gy - cj)) * h * inv_dy
    if next_x != next_x:
        next_x = np.inf
    if next_y != next_y:
        next_y = np.inf
    delta_x = h * inv_dx
    delta_y = h * inv_dy
    if not (ci >= 0 and ci < nx and cj >= 0 and cj < ny):
        return 0.0
    cell = base_m + (ci + 1) * width + cj + 1
    if not table[cell]:
        return 0.0
    # the border of the table is blocked: a ray stops on it at the latest, no bounds checks
    step_x = width if dx > 0 else -width
    step_y = 1 if dy > 0 else -1
    while True:
        if next_x <= next_y:
            t_cross = next_x
            cell += step_x
            next_x = next_x + delta_x
        else:
            t_cross = next_y
            cell += step_y
            next_y = next_y + delta_y
        if not t_cross < tm:
            return np.inf
        if not table[cell]:
            return t_cross


@njit(cache=True, nogil=True)
def grid_walk(origins, directions, t_max, table, base, origin, shape, slots, per, h):  # pragma: no cover - compiled
    """Distance along rays to the first blocked cell (the walk of ``geometry.grid_ray_cast``).

    Ray ``t`` lies on map ``m = slots[t // per]``: grid origin ``origin[m]`` (m), ``shape[m]``
    cells, its padded table (blocked border, ``(shape + 2)`` cells) at ``table[base[m]:]``.  Returns (T,) distances:
    0 where the origin's cell is blocked, inf where the ray stays free up to ``t_max``.
    """
    n = origins.shape[0]
    hit = np.empty(n)
    for t in range(n):
        m = slots[t // per]
        hit[t] = _walk(origins[t, 0], origins[t, 1], directions[t, 0], directions[t, 1], t_max[t], table,
                       base[m], origin[m, 0], origin[m, 1], shape[m, 0], shape[m, 1], h)
    return hit


@njit(cache=True, nogil=True, inline="always")
def _plane_scales(normals, offsets, r, c, s0, s1):  # pragma: no cover - compiled
    """Row r's first ``c`` half-planes as ``n / b`` into s0, s1 (``b <= 0``: an inverse so large
    that any ray with n·u > 0 stops at once); whether none of them is NaN."""
    clean = True
    for m in range(c):
        b = offsets[r, m]
        inverse = 1.0 / b if b > 0.0 else 1e300
        s0[m] = normals[r, m, 0] * inverse
        s1[m] = normals[r, m, 1] * inverse
        clean = clean and s0[m] == s0[m] and s1[m] == s1[m]
    return clean


@njit(cache=True, nogil=True, inline="always")
def _plane_sweep(d0, d1, k, s0, s1, c, clean, best, arg):  # pragma: no cover - compiled
    """Per ray q < k the largest ``d·s_m`` over the ``c`` half-planes into best[q] and its column
    into arg[q] (numpy's argmax: the first maximum; with a NaN among the numbers, the first NaN)."""
    for q in range(k):
        best[q] = d0[q] * s0[0] + d1[q] * s1[0]
        arg[q] = 0
    if clean:
        # column-major sweep: the loop over the rays vectorises
        for m in range(1, c):
            a0 = s0[m]
            a1 = s1[m]
            for q in range(k):
                ratio = d0[q] * a0 + d1[q] * a1
                if ratio > best[q]:
                    best[q] = ratio
                    arg[q] = m
    else:
        for q in range(k):
            for m in range(1, c):
                if best[q] != best[q]:
                    break
                ratio = d0[q] * s0[m] + d1[q] * s1[m]
                if ratio != ratio or ratio > best[q]:
                    best[q] = ratio
                    arg[q] = m


@njit(cache=True, nogil=True)
def halfplane_bound(directions, normals, offsets, want_index, columns):  # pragma: no cover - compiled
    """Per ray the largest ``n_m·u / b_m`` over the half-planes and its column (the reduction
    of ``geometry.halfplane_extent``): (extent (N, K), which (N, K)).  Row r reads its first
    ``columns[r]`` half-planes (all when ``columns`` is empty)."""
    n, k = directions.shape[0], directions.shape[1]
    s0 = np.empty(normals.shape[1])
    s1 = np.empty(normals.shape[1])
    d0 = np.empty(k)
    d1 = np.empty(k)
    best = np.empty(k)
    arg = np.empty(k, dtype=np.intp)
    ext = np.empty((n, k))
    which = np.empty((n if want_index else 0, k), dtype=np.intp)
    for r in range(n):
        c = columns[r] if len(columns) else normals.shape[1]
        # no NaN among the row's numbers: argmax is the first strict maximum
        clean = _plane_scales(normals, offsets, r, c, s0, s1)
        for q in range(k):
            d0[q] = directions[r, q, 0]
            d1[q] = directions[r, q, 1]
            clean = clean and d0[q] == d0[q] and d1[q] == d1[q]
        _plane_sweep(d0, d1, k, s0, s1, c, clean, best, arg)
        for q in range(k):
            if best[q] > 1e-12:
                ext[r, q] = 1.0 / best[q]
                if want_index:
                    which[r, q] = arg[q]
            else:
                ext[r, q] = np.inf
                if want_index:
                    which[r, q] = -1
    return ext, which


# ------------------------------------------------------------------------------------------
# fan_centroid (geometry.fan_centroid's arithmetic; the density's exp stays numpy's)


@njit(cache=True, nogil=True)
def fan_nodes(centres, vertices, bary):  # pragma: no cover - compiled
    """Absolute quadrature nodes of every fan triangle, then the polygon vertices, then the
    centre, per vehicle: (N, K·Q + K + 1, 2); and the triangles' signed areas (N, K)."""
    n, k = vertices.shape[0], vertices.shape[1]
    nq = bary.shape[0]
    pts = np.empty((n, k * nq + k + 1, 2))
    area = np.empty((n, k))
    for r in range(n):
        cx = centres[r, 0]
        cy = centres[r, 1]
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            vx, vy = vertices[r, a, 0], vertices[r, a, 1]
            wx, wy = vertices[r, b, 0], vertices[r, b, 1]
            area[r, a] = 0.5 * (vx * wy - vy * wx)
            for q in range(nq):
                pts[r, a * nq + q, 0] = (bary[q, 1] * vx + bary[q, 2] * wx) + cx
                pts[r, a * nq + q, 1] = (bary[q, 1] * vy + bary[q, 2] * wy) + cy
            pts[r, k * nq + a, 0] = vx + cx
            pts[r, k * nq + a, 1] = vy + cy
        pts[r, k * nq + k, 0] = 0.0 + cx
        pts[r, k * nq + k, 1] = 0.0 + cy
    return pts, area


@njit(cache=True, nogil=True)
def fan_sums(vertices, area, g_all, dens, bary, weights, steep):  # pragma: no cover - compiled
    """Per fan triangle: the rule's mass and first moments (relative to the centre) from the
    density ``dens`` = exp(-g) at its nodes ((N, K·Q)), and whether it must be refined (g off
    its linear interpolant, or varying by more than ``steep``; never a zero-area triangle).
    Returns (mass, mx, my, refine), each (N, K)."""
    n, k = vertices.shape[0], vertices.shape[1]
    nq = bary.shape[0]
    mass = np.empty((n, k))
    mx = np.empty((n, k))
    my = np.empty((n, k))
    refine = np.empty((n, k), dtype=np.bool_)
    for r in range(n):
        gc = g_all[r, k * nq + k]
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            vx, vy = vertices[r, a, 0], vertices[r, a, 1]
            wx, wy = vertices[r, b, 0], vertices[r, b, 1]
            ga = g_all[r, k * nq + a]
            gb = g_all[r, k * nq + b]
            kinked = False
            sm = sx = sy = 0.0
            for q in range(nq):
                g = g_all[r, a * nq + q]
                lin = bary[q, 0] * gc
                lin = lin + bary[q, 1] * ga
                lin = lin + bary[q, 2] * gb
                if abs(g - lin) > 1e-9 * (1.0 + abs(lin)):
                    kinked = True
                w = dens[r, a * nq + q] * weights[q] * area[r, a]
                wx_ = w * (bary[q, 1] * vx + bary[q, 2] * wx)
                wy_ = w * (bary[q, 1] * vy + bary[q, 2] * wy)
                if q == 0:  # a cumsum starts from its first term (not 0.0 + it: -0.0 stays)
                    sm, sx, sy = w, wx_, wy_
                else:
                    sm += w
                    sx += wx_
                    sy += wy_
            # np.max / np.min over (centre, this vertex, the next): NaN propagates
            hi = gc
            lo = gc
            for c in (ga, gb):
                if c != c or hi != hi:
                    hi = np.nan
                elif c > hi:
                    hi = c
                if c != c or lo != lo:
                    lo = np.nan
                elif c < lo:
                    lo = c
            refine[r, a] = (kinked or (hi - lo) > steep) and area[r, a] != 0.0
            mass[r, a] = sm
            mx[r, a] = sx
            my[r, a] = sy
    return mass, mx, my, refine


@njit(cache=True, nogil=True)
def fan_sub_nodes(centres, vertices, rows, cols, sub_bary):  # pragma: no cover - compiled
    """Absolute nodes (m, S, 2) of the refined rule on triangles (rows[i], cols[i])."""
    k = vertices.shape[1]
    ns = sub_bary.shape[0]
    pts = np.empty((len(rows), ns, 2))
    for i in range(len(rows)):
        r, a = rows[i], cols[i]
        b = a + 1 if a + 1 < k else 0
        for q in range(ns):
            for c in range(2):
                pts[i, q, c] = (sub_bary[q, 1] * vertices[r, a, c]
                                + sub_bary[q, 2] * vertices[r, b, c]) + centres[r, c]
    return pts


@njit(cache=True, nogil=True)
def fan_sub_sums(vertices, area, rows, cols, dens, sub_bary, sub_weights, mass, mx, my):  # pragma: no cover - compiled
    """Overwrite the refined triangles' mass and moments with the refined rule's."""
    k = vertices.shape[1]
    ns = sub_bary.shape[0]
    for i in range(len(rows)):
        r, a = rows[i], cols[i]
        b = a + 1 if a + 1 < k else 0
        vx, vy = vertices[r, a, 0], vertices[r, a, 1]
        wx, wy = vertices[r, b, 0], vertices[r, b, 1]
        sm = sx = sy = 0.0
        for q in range(ns):
            w = dens[i, q] * sub_weights[q] * area[r, a]
            wx_ = w * (sub_bary[q, 1] * vx + sub_bary[q, 2] * wx)
            wy_ = w * (sub_bary[q, 1] * vy + sub_bary[q, 2] * wy)
            if q == 0:
                sm, sx, sy = w, wx_, wy_
            else:
                sm += w
                sx += wx_
                sy += wy_
        mass[r, a] = sm
        mx[r, a] = sx
        my[r, a] = sy


@njit(cache=True, nogil=True)
def fan_total(centres, area, mass, mx, my):  # pragma: no cover - compiled
    """Sum the triangles left to right (zero-area ones exactly 0): (centroid (N, 2), mass (N,))."""
    n, k = area.shape
    out = np.empty((n, 2))
    total = np.empty(n)
    for r in range(n):
        sm = sx = sy = 0.0
        for a in range(k):
            zero = area[r, a] == 0.0  # padding triangles contribute exactly 0.0
            tm = 0.0 if zero else mass[r, a]
            tx = 0.0 if zero else mx[r, a]
            ty = 0.0 if zero else my[r, a]
            if a == 0:
                sm, sx, sy = tm, tx, ty
            else:
                sm += tm
                sx += tx
                sy += ty
        total[r] = sm
        rx = sx / sm if sm > 0 else 0.0
        ry = sy / sm if sm > 0 else 0.0
        out[r, 0] = centres[r, 0] + (rx if rx - rx == 0.0 else 0.0)  # each component finite, else 0
        out[r, 1] = centres[r, 1] + (ry if ry - ry == 0.0 else 0.0)
    return out, total


@njit(cache=True, nogil=True)
def collinear_compact(vertices):  # pragma: no cover - compiled
    """``geometry.drop_collinear_vertices``: per row, drop repeats of the previous vertex, then
    the vertices on the segment between their cyclic neighbours (rows of more than 3); the kept
    ones first, padded by repeating the last kept: (N, K', 2)."""
    n, k = vertices.shape[0], vertices.shape[1]
    first = np.empty((n, k), dtype=np.intp)   # step 1: indices of the distinct vertices
    count1 = np.empty(n, dtype=np.intp)
    width1 = 0
    for r in range(n):
        c = 0
        for a in range(k):
            if a > 0 and vertices[r, a, 0] == vertices[r, a - 1, 0] and vertices[r, a, 1] == vertices[r, a - 1, 1]:
                continue
            first[r, c] = a
            c += 1
        count1[r] = c
        width1 = max(width1, c)
    kept = np.empty((n, max(k, 1)), dtype=np.intp)  # step 2: indices into the rows of vertices
    count2 = np.empty(n, dtype=np.intp)
    width2 = 0
    for r in range(n):
        c1 = count1[r]
        c = 0
        ha = 0.0  # hypot of this vertex's incoming edge: the last vertex's outgoing one
        for a in range(c1):
            straight = False
            if c1 > 3:
                p = first[r, (a - 1) % c1]
                q = first[r, a]
                s = first[r, (a + 1) % c1]
                ax = vertices[r, q, 0] - vertices[r, p, 0]
                ay = vertices[r, q, 1] - vertices[r, p, 1]
                bx = vertices[r, s, 0] - vertices[r, q, 0]
                by = vertices[r, s, 1] - vertices[r, q, 1]
                cross = ax * by - ay * bx
                dot = ax * bx + ay * by
                if a == 0:
                    ha = np.hypot(ax, ay)
                hb = np.hypot(bx, by)  # the same operands as the next vertex's (ax, ay)
                straight = abs(cross) <= 1e-10 * ha * hb and dot > 0
                ha = hb
            if not straight:
                kept[r, c] = first[r, a]
                c += 1
        if c == 0:  # never empty a row: keep every entry of step 1's (padded) row
            for a in range(width1):
                kept[r, a] = first[r, min(a, c1 - 1)]
            c = width1
        count2[r] = c
        width2 = max(width2, c)
    out = np.empty((n, width2, 2))
    for r in range(n):
        c = count2[r]
        for a in range(width2):
            src = kept[r, min(a, c - 1)]
            out[r, a, 0] = vertices[r, src, 0]
            out[r, a, 1] = vertices[r, src, 1]
    return out




# --------------------------------------------------------------------------- segment buckets
# The range sensor and the contact check ask, for each origin, the segments of its map within a
# distance; any superset of those gives the same distances bit for bit (every hit is a min
# over candidates, and a segment farther than the range cannot lower it), so the candidates
# come from a uniform grid of cells instead of an STRtree (whose queries cost 7 % of the vector
# env's residual rollout in cProfile, and its rebuilds part of every auto-reset map).


@njit(cache=True, nogil=True)
def bucket_segments(segments, x0, y0, cell, nx, ny):  # pragma: no cover - compiled
    """Cell lists of segments (S, 2, 2) on the grid of ``nx`` × ``ny`` cells of side ``cell``
    from (x0, y0): CSR ``(start (nx·ny + 1,), items)``, cell ``i·ny + j`` holding every segment
    whose bounding box meets it (clamped to the grid)."""
    count = np.zeros(nx * ny + 1, dtype=np.intp)
    inv = 1.0 / cell
    ranges = np.empty((len(segments), 4), dtype=np.intp)
    for s in range(len(segments)):
        ax, ay, bx, by = segments[s, 0, 0], segments[s, 0, 1], segments[s, 1, 0], segments[s, 1, 1]
        i0 = min(max(int(np.floor((min(ax, bx) - x0) * inv)), 0), nx - 1)
        i1 = min(max(int(np.floor((max(ax, bx) - x0) * inv)), 0), nx - 1)
        j0 = min(max(int(np.floor((min(ay, by) - y0) * inv)), 0), ny - 1)
        j1 = min(max(int(np.floor((max(ay, by) - y0) * inv)), 0), ny - 1)
        ranges[s, 0], ranges[s, 1], ranges[s, 2], ranges[s, 3] = i0, i1, j0, j1
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                count[i * ny + j + 1] += 1
    start = np.cumsum(count)
    items = np.empty(start[-1], dtype=np.intp)
    fill = start[:-1].copy()
    for s in range(len(segments)):
        for i in range(ranges[s, 0], ranges[s, 1] + 1):
            for j in range(ranges[s, 2], ranges[s, 3] + 1):
                c = i * ny + j
                items[fill[c]] = s
                fill[c] += 1
    return start, items


@njit(cache=True, nogil=True)
def segment_candidates(origins, slots, distance, segments, grid, dims, cell0, starts, items):  # pragma: no cover
    """(origin, segment) pairs with the segment within ``distance`` (+ a slack far above
    rounding) of the origin, among the origin's slot's segments: ``(pts (P,), segs (P,))``,
    segment indices into ``segments`` (S, 2, 2) (a pool holding every slot's).

    Per slot ``m``: ``grid[m] = (x0, y0, cell)``, ``dims[m] = (nx, ny)`` (nx = 0: no segments),
    its cell lists (:func:`bucket_segments`) at
    ``starts[cell0[m] : cell0[m] + nx·ny + 1]`` as offsets into ``items``, whose entries are
    pool indices.  Each pair once per origin: a segment is taken in the first cell of the query
    square that holds it (its bounding box's first cell, clamped as :func:`bucket_segments`
    clamps it, or the square's)."""
    cap = max(16, 8 * len(origins))
    pts = np.empty(cap, dtype=np.intp)
    segs = np.empty(cap, dtype=np.intp)
    n = 0
    for o in range(len(origins)):
        m = slots[o]
        nx, ny = dims[m, 0], dims[m, 1]
        if nx == 0:
            continue
        px, py = origins[o, 0], origins[o, 1]
        reach = distance + 1e-9 * (1.0 + abs(px) + abs(py) + distance)
        x0, y0, cell = grid[m, 0], grid[m, 1], grid[m, 2]
        inv = 1.0 / cell
        fi0, fi1 = np.floor((px - reach - x0) * inv), np.floor((px + reach - x0) * inv)
        fj0, fj1 = np.floor((py - reach - y0) * inv), np.floor((py + reach - y0) * inv)
        if not (fi1 >= 0 and fj1 >= 0 and fi0 <= nx - 1 and fj0 <= ny - 1):
            continue  # NaN, or the query square misses the slot's grid (its segments lie inside it)
        i0, i1 = int(max(fi0, 0.0)), int(min(fi1, nx - 1.0))
        j0, j1 = int(max(fj0, 0.0)), int(min(fj1, ny - 1.0))
        r2 = reach * reach
        base = cell0[m]
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                c = base + i * ny + j
                for k in range(starts[c], starts[c + 1]):
                    s = items[k]
                    ax, ay = segments[s, 0, 0], segments[s, 0, 1]
                    bx, by = segments[s, 1, 0], segments[s, 1, 1]
                    si = min(max(int(np.floor((min(ax, bx) - x0) * inv)), 0), nx - 1)
                    sj = min(max(int(np.floor((min(ay, by) - y0) * inv)), 0), ny - 1)
                    if i != max(si, i0) or j != max(sj, j0):
                        continue  # met (or to be met) in an earlier cell of the square
                    ex, ey = bx - ax, by - ay
                    wx, wy = px - ax, py - ay
                    ee = ex * ex + ey * ey
                    t = 0.0 if ee == 0.0 else min(max((wx * ex + wy * ey) / ee, 0.0), 1.0)
                    dx, dy = wx - t * ex, wy - t * ey
                    if dx * dx + dy * dy <= r2:
                        if n == cap:
                            cap *= 2
                            pts2 = np.empty(cap, dtype=np.intp)
                            segs2 = np.empty(cap, dtype=np.intp)
                            pts2[:n] = pts[:n]
                            segs2[:n] = segs[:n]
                            pts, segs = pts2, segs2
                        pts[n] = o
                        segs[n] = s
                        n += 1
    return pts[:n], segs[:n]


# --------------------------------------------------------------------------- neighbour lists
# The sensing disc's pairs as per-vehicle lists (sensing.neighbour_pairs, controller.find_neighbours):
# the exact distances and orders of their numpy formulations (a lexsort of every pair) in O(P).


@njit(cache=True, nogil=True, inline="always")
def _before(a, b):  # pragma: no cover - compiled
    """numpy's sort order of floats: ``a`` before ``b`` (NaN last)."""
    return a < b or (b != b and a == a)


@njit(cache=True, nogil=True)
def _stable_sort(keys, idx, tmp, n):  # pragma: no cover - compiled
    """Sort ``idx[:n]`` by ``keys[idx]`` stably (numpy's stable sort: ties keep their order, NaN
    last): insertion sort of runs of 16, then bottom-up merges; ``tmp`` is scratch (>= n)."""
    run = 16
    for lo in range(0, n, run):
        hi = min(lo + run, n)
        for i in range(lo + 1, hi):
            v = idx[i]
            kv = keys[v]
            j = i - 1
            while j >= lo and _before(kv, keys[idx[j]]):
                idx[j + 1] = idx[j]
                j -= 1
            idx[j + 1] = v
    width = run
    in_idx = True
    while width < n:
        src = idx if in_idx else tmp
        dst = tmp if in_idx else idx
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if _before(keys[src[j]], keys[src[i]]):  # only a strictly earlier right one goes first
                    dst[k] = src[j]
                    j += 1
                else:
                    dst[k] = src[i]
                    i += 1
                k += 1
            while i < mid:
                dst[k] = src[i]
                i += 1
                k += 1
            while j < hi:
                dst[k] = src[j]
                j += 1
                k += 1
        in_idx = not in_idx
        width *= 2
    if not in_idx:
        for i in range(n):
            idx[i] = tmp[i]


@njit(cache=True, nogil=True)
def pair_keys(positions, pairs, reach):  # pragma: no cover - compiled
    """The candidate pairs (P, 2) closer than ``reach`` (the open disc), both ways, as a row per
    vehicle of keys ``(neighbour << kb) | pair`` ((N, W) uint64, W the largest count, padded
    with the largest key): sorted along the rows (:func:`neighbour_lists`), they list each
    vehicle's neighbours in increasing index.  The distance is ``np.linalg.norm(p_j - p_i)``'s
    arithmetic, ``sqrt(dx·dx + dy·dy)`` (the same bits both ways).
    Returns (keys, dist (P,), kb)."""
    n = positions.shape[0]
    m = pairs.shape[0]
    dist = np.empty(m)
    deg = np.zeros(n, dtype=np.intp)
    for k in range(m):
        i, j = pairs[k, 0], pairs[k, 1]
        dx = positions[j, 0] - positions[i, 0]
        dy = positions[j, 1] - positions[i, 1]
        d = np.sqrt(dx * dx + dy * dy)
        dist[k] = d
        if d < reach:
            deg[i] += 1
            deg[j] += 1
    w = 0
    for i in range(n):
        w = max(w, deg[i])
    kb = 1
    while (1 << kb) < m:
        kb += 1
    keys = np.full((n, w), np.uint64(0xFFFFFFFFFFFFFFFF), dtype=np.uint64)
    deg[:] = 0
    for k in range(m):
        if dist[k] < reach:
            i, j = pairs[k, 0], pairs[k, 1]
            keys[i, deg[i]] = (np.uint64(j) << np.uint64(kb)) | np.uint64(k)
            deg[i] += 1
            keys[j, deg[j]] = (np.uint64(i) << np.uint64(kb)) | np.uint64(k)
            deg[j] += 1
    return keys, dist, kb, deg


@njit(cache=True, nogil=True)
def neighbour_lists(keys, dist, kb, deg):  # pragma: no cover - compiled
    """:func:`pair_keys`' rows, sorted, as CSR ``(start (N + 1,), dst, dist)``."""
    n = keys.shape[0]
    start = np.zeros(n + 1, dtype=np.intp)
    for i in range(n):
        start[i + 1] = start[i] + deg[i]
    out_dst = np.empty(start[n], dtype=np.intp)
    out_dist = np.empty(start[n])
    mask = (np.uint64(1) << np.uint64(kb)) - np.uint64(1)
    for i in range(n):
        a = start[i]
        for q in range(deg[i]):
            key = keys[i, q]
            out_dst[a + q] = np.intp(key >> np.uint64(kb))
            out_dist[a + q] = dist[np.intp(key & mask)]
    return start, out_dst, out_dist


@njit(cache=True, nogil=True)
def distance_keys(start, dist):  # pragma: no cover - compiled
    """Per row of the lists a sort key per entry, (N, W) uint64 (W the longest row, padding the
    largest key): the distance's bits (non-negative floats order as their bits) less the row's
    least, shifted left by ``b`` bits, with the entry's position in the low ``b`` bits, so that
    the keys are distinct and sort as (distance, position).  Returns (keys, packed (N,) whether
    a row's keys fit, b); a row whose distances span too many binades for that (or hold a NaN)
    is sorted by :func:`distance_order` itself."""
    n = start.shape[0] - 1
    w = 0
    for i in range(n):
        w = max(w, start[i + 1] - start[i])
    b = 1
    while (1 << b) < w:
        b += 1
    limit = np.uint64(1) << np.uint64(63 - b)
    keys = np.full((n, w), np.uint64(0xFFFFFFFFFFFFFFFF), dtype=np.uint64)
    packed = np.ones(n, dtype=np.bool_)
    bits = dist.view(np.uint64)
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        if c == 0:
            continue
        lo = bits[a]
        hi = bits[a]
        for q in range(c):
            v = bits[a + q]
            lo = min(lo, v)
            hi = max(hi, v)
            if not dist[a + q] >= 0.0 or (v >> np.uint64(63)) != 0:  # NaN, or a sign bit (-0.0)
                packed[i] = False
        if not packed[i] or hi - lo >= limit:
            packed[i] = False
            continue
        for q in range(c):
            keys[i, q] = ((bits[a + q] - lo) << np.uint64(b)) | np.uint64(q)
    return keys, packed, b


@njit(cache=True, nogil=True)
def distance_order(start, dist, keys, packed, b):  # pragma: no cover - compiled
    """Each row's positions in order of (distance, position) — the stable argsort of its
    distances — from :func:`distance_keys`' keys sorted along each row (the packed rows) or by
    a stable merge sort (the others): (P,), row i's at ``start[i]:start[i + 1]``."""
    n = start.shape[0] - 1
    order = np.empty(dist.shape[0], dtype=np.intp)
    mask = (np.uint64(1) << np.uint64(b)) - np.uint64(1)
    w = keys.shape[1]
    vals = np.empty(w)
    idx = np.empty(w, dtype=np.intp)
    tmp = np.empty(w, dtype=np.intp)
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        if packed[i]:
            for q in range(c):
                order[a + q] = np.intp(keys[i, q] & mask)
        else:
            for q in range(c):
                vals[q] = dist[a + q]
                idx[q] = q
            _stable_sort(vals, idx, tmp, c)
            for q in range(c):
                order[a + q] = idx[q]
    return order


@njit(cache=True, nogil=True)
def pairs_in_order(start, dst, dist, order):  # pragma: no cover - compiled
    """The listed pairs by source, then :func:`distance_order`'s order: (src, dst, dist)."""
    n = start.shape[0] - 1
    total = start[n]
    src_out = np.empty(total, dtype=np.intp)
    dst_out = np.empty(total, dtype=np.intp)
    dist_out = np.empty(total)
    for i in range(n):
        a = start[i]
        for q in range(start[i + 1] - a):
            e = a + order[a + q]
            src_out[a + q] = i
            dst_out[a + q] = dst[e]
            dist_out[a + q] = dist[e]
    return src_out, dst_out, dist_out


@njit(cache=True, nogil=True)
def pair_terms(positions, start, dst, dist, order, k, reach, d):  # pragma: no cover - compiled
    """``sensing.formation_terms`` and ``sensing.nearest_neighbours`` of the pairs in
    ``neighbour_pairs``' order (each list by :func:`distance_order`'s ``order``): count (N,),
    mean ``|dist − d| / d`` (N,) (bincount's left-to-right sum from 0.0, then ``/ count``),
    ``(p_j − p_i) / reach`` of the K nearest (N, K, 2) and their mask (N, K)."""
    n = start.shape[0] - 1
    count = np.empty(n, dtype=np.intp)
    formation = np.empty(n)
    rel = np.zeros((n, k, 2))
    mask = np.zeros((n, k))
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        count[i] = c
        err = 0.0
        for q in range(c):
            err += np.abs(dist[a + order[a + q]] - d) / d
        formation[i] = err / max(c, 1) if c > 0 else 0.0
        for q in range(min(c, k)):
            j = dst[a + order[a + q]]
            rel[i, q, 0] = (positions[j, 0] - positions[i, 0]) / reach
            rel[i, q, 1] = (positions[j, 1] - positions[i, 1]) / reach
            mask[i, q] = 1.0
    return count, formation, rel, mask


@njit(cache=True, nogil=True)
def grid_pairs(positions, reach, max_cells):  # pragma: no cover - compiled
    """Every pair i < j (P, 2) within ``reach`` (a superset: a slack of 1e-9 relative, callers
    measure), in no particular order, from a grid of cells of side >= reach: each cell against
    itself and its 4 forward neighbours.  Returns (ok, pairs); not ok (no pairs) for a reach or
    a position that is not finite, or more than ``max_cells`` cells."""
    n = positions.shape[0]
    empty = np.zeros((0, 2), dtype=np.intp)
    if not (reach > 0.0 and reach < np.inf) or n == 0:
        return False, empty
    lo_x, hi_x, lo_y, hi_y = np.inf, -np.inf, np.inf, -np.inf
    for i in range(n):
        x, y = positions[i, 0], positions[i, 1]
        if not (x - x == 0.0 and y - y == 0.0):
            return False, empty
        lo_x, hi_x, lo_y, hi_y = min(lo_x, x), max(hi_x, x), min(lo_y, y), max(hi_y, y)
    cell = reach * (1.0 + 1e-9)
    if not ((hi_x - lo_x) / cell < max_cells and (hi_y - lo_y) / cell < max_cells):
        return False, empty
    nx = int((hi_x - lo_x) / cell) + 1
    ny = int((hi_y - lo_y) / cell) + 1
    if nx * ny > max_cells:
        return False, empty
    start = np.zeros(nx * ny + 1, dtype=np.intp)
    home = np.empty(n, dtype=np.intp)
    for i in range(n):
        home[i] = int((positions[i, 0] - lo_x) / cell) * ny + int((positions[i, 1] - lo_y) / cell)
        start[home[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    members = np.empty(n, dtype=np.intp)
    fill = start[:-1].copy()
    for i in range(n):
        members[fill[home[i]]] = i
        fill[home[i]] += 1
    lim = reach * reach * (1.0 + 1e-9)
    total = 0
    pairs = empty
    for sweep in range(2):
        k = 0
        for ix in range(nx):
            for iy in range(ny):
                c = ix * ny + iy
                for u in range(start[c], start[c + 1]):
                    i = members[u]
                    for dx_, dy_ in ((0, 0), (0, 1), (1, -1), (1, 0), (1, 1)):
                        jx, jy = ix + dx_, iy + dy_
                        if jx >= nx or jy < 0 or jy >= ny:
                            continue
                        c2 = jx * ny + jy
                        for w in range(u + 1 if c2 == c else start[c2], start[c2 + 1]):
                            j = members[w]
                            ex = positions[j, 0] - positions[i, 0]
                            ey = positions[j, 1] - positions[i, 1]
                            if ex * ex + ey * ey <= lim:
                                if sweep == 1:
                                    pairs[k, 0] = min(i, j)
                                    pairs[k, 1] = max(i, j)
                                k += 1
        total = k
        if sweep == 0:
            pairs = np.empty((total, 2), dtype=np.intp)
    return True, pairs
