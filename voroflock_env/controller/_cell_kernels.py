"""Compiled tables of steps 1–3 (numba): the half-planes of every V_i from the neighbour lists
(the mirror rule, the bisectors, both offset sets and each row's order by offset, and the rows
sorted by offset as far as they are read), the polar cells' vertex rays, and the fan centroid
over the fan's live (non-zero-area) triangles only.

Why (profiled first, cProfile of 10 steps of ``scale-1024-0`` and ``scale-1024-128``, 1,024
vehicles with 50–90 neighbours each): the lexsorts of every neighbour pair (the observation's
and the controller's), the (N, 2M) tables of the half-planes with their stable argsorts and
gathers, and the fan's quadrature at the zero-area padding triangles (86 % of them) were most
of a step, and on a shared machine much of that was fresh memory.  These kernels do the same
arithmetic on the lists instead, and sort each row once, by distance.

Bit for bit, and compiled on first use (``cache=True``), as
:mod:`voroflock_env._geometry_kernels` describes for all the kernels of the pure core
(arctan2, cos, sin and exp stay numpy's, computed on the same numbers; hypot is libm's, as
numpy's is, and numpy's remainder is ``npy_divmod``'s fmod rule); the numpy formulations they
replace are the oracle of ``tests/test_kernels.py``.  Single-threaded: numba's ``prange`` over
the rows (bit for bit whatever the thread count) was measured slower on the 2-core shared
machine (the refined fan's 909 rows: 5.6 ms serial, 11.6 ms on 2 threads).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._geometry_kernels import _plane_scales, _plane_sweep, _stable_sort
from ..navigation._kernels import _f4

__all__ = ["column_order", "count_below", "crossing_bound", "fan_live", "fan_live_exponent", "fan_live_sub_sums", "fan_live_sums",
           "fan_live_total", "halfplane_lists", "halfplane_rows_extent", "halfplane_table", "merge_vertex_rays_dirs",
           "neighbour_offsets", "neighbour_table", "sorted_halfplanes", "star_area", "take_columns",
           "vertex_rays"]


@njit(cache=True, nogil=True)
def neighbour_offsets(positions, start, dst):  # pragma: no cover - compiled
    """``p_dst - p_src`` of every listed pair (P, 2) (:func:`geometry.neighbour_lists`' CSR)."""
    n = start.shape[0] - 1
    rel = np.empty((dst.shape[0], 2))
    for i in range(n):
        for e in range(start[i], start[i + 1]):
            j = dst[e]
            rel[e, 0] = positions[j, 0] - positions[i, 0]
            rel[e, 1] = positions[j, 1] - positions[i, 1]
    return rel


@njit(cache=True, nogil=True)
def neighbour_table(start, dst):  # pragma: no cover - compiled
    """``find_neighbours``' (N, M) table (-1 padded, M the largest count) and counts."""
    n = start.shape[0] - 1
    m = 0
    for i in range(n):
        m = max(m, start[i + 1] - start[i])
    out = np.full((n, m), -1, dtype=np.intp)
    count = np.empty(n, dtype=np.intp)
    for i in range(n):
        count[i] = start[i + 1] - start[i]
        for q in range(count[i]):
            out[i, q] = dst[start[i] + q]
    return out, count


@njit(cache=True, nogil=True, inline="always")
def _sorted_at(keys, idx, finite, pad, q):  # pragma: no cover - compiled
    """Entry q of a row of ``needs_mirrors``' np.sort: the row's numbers sorted (``keys[idx]``,
    ``finite`` of them), then ``pad`` inf (the padding), then its NaN."""
    if q < finite:
        return keys[idx[q]]
    if q < finite + pad:
        return np.inf
    return keys[idx[q - pad]]


@njit(cache=True, nogil=True)
def _mirror_rule(ang, a, c, m, keys, idx, tmp, two_pi, gap_limit):  # pragma: no cover - compiled
    """``needs_mirrors`` for the row of angles ``ang[a:a + c]`` in a table of width m."""
    if c == 0:
        return False
    # Neighbours in each of the 8 octants: every gap, the wrap included, is below π/2 < π − tol
    # (the result of the sorted gaps below, without the sort: the interior of a flock).
    seen = 0
    for q in range(c):
        t = ang[a + q]
        if not (t >= -math.pi and t <= math.pi):
            seen = -1  # NaN (or anything odd): the sort decides
            break
        o = int((t + math.pi) * (4.0 / math.pi))
        seen |= 1 << (o if o < 8 else 7)
    if seen == 255:
        return False
    for q in range(c):
        keys[q] = ang[a + q]
        idx[q] = q
    _stable_sort(keys, idx, tmp, c)
    finite = c
    while finite > 0 and keys[idx[finite - 1]] != keys[idx[finite - 1]]:
        finite -= 1
    pad = m - c
    inner = -np.inf
    for q in range(c - 1):
        g = _sorted_at(keys, idx, finite, pad, q + 1) - _sorted_at(keys, idx, finite, pad, q)
        if g != g or inner != inner:
            inner = np.nan  # np.max propagates NaN
        elif g > inner:
            inner = g
    wrap = _sorted_at(keys, idx, finite, pad, 0) + two_pi - _sorted_at(keys, idx, finite, pad, c - 1)
    if inner != inner or wrap != wrap:
        return False  # np.maximum propagates NaN; NaN >= x is False
    return (inner if inner > wrap else wrap) >= gap_limit


@njit(cache=True, nogil=True)
def _sort_row(offsets, r, c, order, keys, idx, tmp):  # pragma: no cover - compiled
    """Row r of ``np.argsort(offsets, axis=1, kind="stable")`` into order[r]: the numbers
    sorted stably, then the +inf and then the NaN entries in column order."""
    k = 0
    for q in range(c):
        v = offsets[r, q]
        keys[q] = v
        if v == v and v != np.inf:
            idx[k] = q
            k += 1
    _stable_sort(keys, idx, tmp, k)  # idx holds columns, keys is indexed by column
    for q in range(k):
        order[r, q] = idx[q]
    for q in range(c):
        if offsets[r, q] == np.inf:
            order[r, k] = q
            k += 1
    for q in range(c):
        v = offsets[r, q]
        if v != v:
            order[r, k] = q
            k += 1


@njit(cache=True, nogil=True)
def _rank_offsets(b, a, c, near, rank):  # pragma: no cover - compiled
    """Row ``a:a+c``'s real offsets ``b`` in stable-sort order into ``rank[a:a+c]``, from the
    positions by distance ``near`` (offsets that rise with the distance: equal offsets of
    different distances, W_i's clamp at 0 or rounding, go by column).  False unless the row's
    offsets are then numbers in non-decreasing order (the caller's fallback: a full sort)."""
    for q in range(c):
        v = near[a + q]
        t = q - 1
        while t >= 0 and b[a + rank[a + t]] == b[a + v] and rank[a + t] > v:
            rank[a + t + 1] = rank[a + t]
            t -= 1
        rank[a + t + 1] = v
    for q in range(c):
        x = b[a + rank[a + q]]
        if not (x == x and x != np.inf and x != -np.inf):
            return False
        if q > 0 and x < b[a + rank[a + q - 1]]:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def halfplane_lists(start, dst, dist, rel, ang, near, radius, margin, d, mirror, two_pi,
                    gap_limit):  # pragma: no cover - compiled
    """``controller.neighbours._halfplanes`` on the neighbour lists: the (N, M) table (-1
    padded, M the largest count), counts, mirrored (``needs_mirrors`` on that table: its sort,
    gaps, wrap and NaN rules), and per listed pair (P,) the unit normal of its bisector, its
    offset in W_i and in the point-vehicle cell; per row the real offsets' stable-sort order
    (``rank``, positions in the row) and how many of them precede the mirrors (``split``), for
    both offset sets, and whether every row's order held (``_rank_offsets``).  ``ang``: numpy's
    arctan2 of ``rel`` (P, 2), ``dist`` its norms, ``near`` each row's positions by distance
    (``geometry.neighbour_order``).  Same operations, operands and order as the numpy
    formulation (``rel / dist``, ``0.5·dist − r``; :func:`halfplane_table` expands the rest).
    Returns (nbr, count, mirrored, unit, safe_b, point_b, safe_rank, point_rank, safe_split,
    point_split, ok)."""
    n = start.shape[0] - 1
    p = dst.shape[0]
    m = 0
    for i in range(n):
        m = max(m, start[i + 1] - start[i])
    nbr = np.full((n, m), -1, dtype=np.intp)
    count = np.empty(n, dtype=np.intp)
    mirrored = np.zeros(n, dtype=np.bool_)
    unit = np.empty((p, 2))
    safe_b = np.empty(p)
    point_b = np.empty(p)
    safe_rank = np.empty(p, dtype=np.intp)
    point_rank = np.empty(p, dtype=np.intp)
    safe_split = np.zeros(n, dtype=np.intp)
    point_split = np.zeros(n, dtype=np.intp)
    keys = np.empty(m)
    idx = np.empty(m, dtype=np.intp)
    tmp = np.empty(m, dtype=np.intp)
    half_d = 0.5 * d
    ok = half_d == half_d and half_d != np.inf and half_d != -np.inf
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        count[i] = c
        mir = _mirror_rule(ang, a, c, m, keys, idx, tmp, two_pi, gap_limit) and mirror
        mirrored[i] = mir
        for e in range(a, a + c):
            nbr[i, e - a] = dst[e]
            dd = dist[e]
            unit[e, 0] = rel[e, 0] / dd
            unit[e, 1] = rel[e, 1] / dd
            half = 0.5 * dd - radius
            x = half - margin
            safe_b[e] = (x if x >= 0.0 else 0.0) if half >= 0.0 else x  # np.maximum(x, 0): x is a number
            point_b[e] = 0.5 * dd
        ok = _rank_offsets(safe_b, a, c, near, safe_rank) and ok
        ok = _rank_offsets(point_b, a, c, near, point_rank) and ok
        if mir:  # the reals at most d/2 go first (ties: lower column), then the mirrors
            q = 0
            while q < c and not (half_d < safe_b[a + safe_rank[a + q]]):
                q += 1
            safe_split[i] = q
            q = 0
            while q < c and not (half_d < point_b[a + point_rank[a + q]]):
                q += 1
            point_split[i] = q
    return nbr, count, mirrored, unit, safe_b, point_b, safe_rank, point_rank, safe_split, point_split, ok


@njit(cache=True, nogil=True)
def halfplane_table(start, unit, b, mirrored, m, half_d):  # pragma: no cover - compiled
    """:func:`halfplane_lists`' rows as ``_halfplanes``' tables: normals (N, 2M, 2) ``[unit,
    -unit]`` (padding 0.0, its negation -0.0) and offsets (N, 2M) ``[b, d/2 where mirrored]``,
    inf elsewhere."""
    n = start.shape[0] - 1
    normals = np.zeros((n, 2 * m, 2))
    offsets = np.full((n, 2 * m), np.inf)
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        for q in range(m):
            if q < c:
                ux, uy = unit[a + q, 0], unit[a + q, 1]
                normals[i, q, 0], normals[i, q, 1] = ux, uy
                offsets[i, q] = b[a + q]
                if mirrored[i]:
                    offsets[i, m + q] = half_d
            else:
                ux, uy = 0.0, 0.0
            normals[i, m + q, 0], normals[i, m + q, 1] = -ux, -uy
    return normals, offsets


@njit(cache=True, nogil=True)
def sorted_halfplanes(start, unit, b, rank, split, mirrored, m, half_d, width):  # pragma: no cover - compiled
    """The first ``width`` columns of :func:`halfplane_table`'s tables sorted along the rows by
    offset, stably (``np.take_along_axis`` by ``np.argsort(offsets, axis=1, kind="stable")``):
    per row the reals up to d/2, the mirrors, the other reals (``rank``, ``split``), then the
    inf columns in column order.  Returns (normals (N, width, 2), offsets (N, width))."""
    n = start.shape[0] - 1
    out_n = np.empty((n, width, 2))
    out_b = np.empty((n, width))
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        mir = mirrored[i]
        s = split[i] if mir else c
        nm = c if mir else 0
        for t in range(width):
            if t < s or (t >= s + nm and t < c + nm):
                e = a + rank[a + (t if t < s else t - nm)]
                out_n[i, t, 0], out_n[i, t, 1] = unit[e, 0], unit[e, 1]
                out_b[i, t] = b[e]
            elif t < c + nm:  # a mirror: column m + (t - s)
                e = a + t - s
                out_n[i, t, 0], out_n[i, t, 1] = -unit[e, 0], -unit[e, 1]
                out_b[i, t] = half_d
            else:  # inf columns in order: c..m-1, then m..m+c-1 unless mirrored, then m+c..2m-1
                col = c + (t - c - nm)
                if mir and col >= m:
                    col += c
                if col < m:
                    out_n[i, t, 0], out_n[i, t, 1] = 0.0, 0.0
                elif col < m + c:
                    out_n[i, t, 0], out_n[i, t, 1] = -unit[a + col - m, 0], -unit[a + col - m, 1]
                else:
                    out_n[i, t, 0], out_n[i, t, 1] = -0.0, -0.0
                out_b[i, t] = np.inf
    return out_n, out_b


@njit(cache=True, nogil=True)
def count_below(start, b, mirrored, half_d, bound):  # pragma: no cover - compiled
    """Per row how many of :func:`halfplane_table`'s offsets are below ``bound[i]``."""
    n = start.shape[0] - 1
    out = np.empty(n, dtype=np.intp)
    for i in range(n):
        a = start[i]
        c = start[i + 1] - a
        k = 0
        for e in range(a, a + c):
            if b[e] < bound[i]:
                k += 1
        if mirrored[i] and half_d < bound[i]:
            k += c
        out[i] = k
    return out


@njit(cache=True, nogil=True)
def column_order(offsets):  # pragma: no cover - compiled
    """``np.argsort(offsets, axis=1, kind="stable")``: per row the numbers sorted stably, then
    the +inf and then the NaN entries in column order."""
    n, c = offsets.shape
    order = np.empty((n, c), dtype=np.intp)
    keys = np.empty(c)
    idx = np.empty(c, dtype=np.intp)
    tmp = np.empty(c, dtype=np.intp)
    for r in range(n):
        _sort_row(offsets, r, c, order, keys, idx, tmp)
    return order


@njit(cache=True, nogil=True)
def take_columns(normals, offsets, order, width):  # pragma: no cover - compiled
    """``np.take_along_axis`` of normals (N, C, 2) and offsets (N, C) by ``order[:, :width]``."""
    n = offsets.shape[0]
    out_n = np.empty((n, width, 2))
    out_b = np.empty((n, width))
    for r in range(n):
        for q in range(width):
            s = order[r, q]
            out_n[r, q, 0] = normals[r, s, 0]
            out_n[r, q, 1] = normals[r, s, 1]
            out_b[r, q] = offsets[r, s]
    return out_n, out_b


@njit(cache=True, nogil=True)
def halfplane_rows_extent(dirs, rows, normals, offsets, columns):  # pragma: no cover - compiled
    """``halfplane_extent(dirs[:, None], normals[rows], offsets[rows], columns=columns[rows])[:, 0]``
    without gathering the rows: ray i (unit ``dirs[i]``) of row ``rows[i]`` (all columns when
    ``columns`` is empty); ``halfplane_bound``'s arithmetic (``rows`` need not be sorted)."""
    m = rows.shape[0]
    nc = normals.shape[1]
    s0 = np.empty(nc)
    s1 = np.empty(nc)
    d0 = np.empty(1)
    d1 = np.empty(1)
    best = np.empty(1)
    arg = np.empty(1, dtype=np.intp)
    out = np.empty(m)
    last = -1
    clean_planes = True
    c = nc
    for i in range(m):
        r = rows[i]
        if r != last:
            c = columns[r] if len(columns) else nc
            clean_planes = _plane_scales(normals, offsets, r, c, s0, s1)
            last = r
        d0[0] = dirs[i, 0]
        d1[0] = dirs[i, 1]
        if nc == 0:
            out[i] = np.inf
            continue
        clean = clean_planes and d0[0] == d0[0] and d1[0] == d1[0]
        _plane_sweep(d0, d1, 1, s0, s1, c, clean, best, arg)
        out[i] = 1.0 / best[0] if best[0] > 1e-12 else np.inf
    return out


@njit(cache=True, nogil=True, inline="always")
def _np_mod(x, b):  # pragma: no cover - compiled
    """numpy's remainder of floats (``npy_divmod``'s): fmod, moved to the sign of b, 0 as +0."""
    mod = np.fmod(x, b)
    if mod != 0.0:  # NaN too
        if (b < 0.0) != (mod < 0.0):
            mod += b
    else:
        mod = math.copysign(0.0, b)
    return mod


@njit(cache=True, nogil=True, inline="always")
def _in_sector(theta, r, c, angles, two_pi):  # pragma: no cover - compiled
    """``controller.cell._in_sector`` of one crossing: theta between ray c and the next of row r."""
    k = angles.shape[1]
    lo = angles[r, c]
    hi = angles[r, (c + 1) % k] + (two_pi if c == k - 1 else 0.0)
    return _np_mod(theta - lo, two_pi) < (hi - lo)


@njit(cache=True, nogil=True)
def crossing_bound(ext, disc, rows, cols, ang, px, py, angles, two_pi):  # pragma: no cover - compiled
    """``_prune_constraints``' bound of the head's cell from its ray extents (N, K) and the
    crossings of ``line_crossings`` (``ang``: numpy's arctan2 of (py, px)): per row the largest
    ``np.minimum(ext, disc)``, then ``np.maximum.at`` of ``min(radius, disc)`` at the trusted
    crossings (``hypot`` finite, ``np.mod(ang, 2π)`` in its sector), the numpy arithmetic."""
    n, k = ext.shape
    bound = np.empty(n)
    for r in range(n):
        b = -np.inf
        for j in range(k):
            v = ext[r, j]
            v = v if (v != v or v <= disc) else disc  # np.minimum(ext, disc)
            if v != v or b != b:
                b = np.nan  # np.max propagates NaN
            elif v > b:
                b = v
        bound[r] = b
    for i in range(rows.shape[0]):
        radius = np.hypot(px[i], py[i])
        r = rows[i]
        v = np.inf
        if radius - radius == 0.0 and _in_sector(_np_mod(ang[i], two_pi), r, cols[i], angles, two_pi):
            v = radius if radius <= disc else disc
        b = bound[r]
        bound[r] = b if (b != b or b >= v) else v  # np.maximum (v is never NaN)
    return bound


@njit(cache=True, nogil=True)
def vertex_rays(rows, cols, ang, angles, two_pi):  # pragma: no cover - compiled
    """``_polar_cells``' vertex rays: the crossings whose angle ``np.mod(ang, 2π)`` is finite
    and in its sector, in order: (rows, cols, theta)."""
    m = rows.shape[0]
    theta = np.empty(m)
    keep = np.empty(m, dtype=np.bool_)
    kept = 0
    for i in range(m):
        t = _np_mod(ang[i], two_pi)
        theta[i] = t
        keep[i] = t - t == 0.0 and _in_sector(t, rows[i], cols[i], angles, two_pi)
        kept += keep[i]
    out_r = np.empty(kept, dtype=np.intp)
    out_c = np.empty(kept, dtype=np.intp)
    out_t = np.empty(kept)
    kept = 0
    for i in range(m):
        if keep[i]:
            out_r[kept], out_c[kept], out_t[kept] = rows[i], cols[i], theta[i]
            kept += 1
    return out_r, out_c, out_t


@njit(cache=True, nogil=True)
def merge_vertex_rays_dirs(base, base_dirs, base_ext, rows, cols, theta, vdir, vext, disc):  # pragma: no cover
    """``merge_vertex_rays`` from the vertex rays as lists (row ``rows[v]``, interval
    ``cols[v]``, angle ``theta[v]``, row-major, at most one per interval), with the rays' unit
    vectors gathered (``base_dirs`` (K, 2) of ``base``, ``vdir`` (V, 2) of ``theta``: numpy's
    cos and sin of the same angles) instead of computed again.  The stable sort of the row's
    uniform then vertex angles is the sort by (angle, that index): each vertex ray is placed
    after its interval's uniform ray first (nearly sorted), then insertion-sorted by that key.
    Returns (angles (N, W), directions (N, W, 2), ``np.minimum(extents, disc)`` (N, W))."""
    n, k = base_ext.shape
    count = np.full(n, k, dtype=np.intp)
    for v in range(rows.shape[0]):
        count[rows[v]] += 1
    width = 0
    for r in range(n):
        width = max(width, count[r])
    angles = np.empty((n, width))
    dirs = np.empty((n, width, 2))
    ext = np.empty((n, width))
    vals = np.empty(2 * k)
    key = np.empty(2 * k, dtype=np.intp)  # the index in merge_vertex_rays' vals: base j, then the vertices
    src = np.empty(2 * k, dtype=np.intp)  # -1 - j: uniform ray j; v >= 0: vertex ray v
    v = 0
    for r in range(n):
        c = 0
        e = 0
        for j in range(k):
            vals[c] = base[j]
            key[c] = j
            src[c] = -1 - j
            c += 1
            if v < rows.shape[0] and rows[v] == r and cols[v] == j:
                vals[c] = theta[v]
                key[c] = k + e
                src[c] = v
                c += 1
                e += 1
                v += 1
        for a in range(1, c):  # by (angle, index): stable, NaN last
            x, kx, sx = vals[a], key[a], src[a]
            t = a - 1
            while t >= 0:
                y = vals[t]
                if x < y or (y != y and x == x) or (not (y < x or (x != x and y == y)) and kx < key[t]):
                    vals[t + 1], key[t + 1], src[t + 1] = vals[t], key[t], src[t]
                    t -= 1
                else:
                    break
            vals[t + 1], key[t + 1], src[t + 1] = x, kx, sx
        for a in range(width):
            b = min(a, c - 1)
            angles[r, a] = vals[b]
            q = src[b]
            if q < 0:
                e = base_ext[r, -1 - q]
                dirs[r, a, 0] = base_dirs[-1 - q, 0]
                dirs[r, a, 1] = base_dirs[-1 - q, 1]
            else:
                e = vext[q]
                dirs[r, a, 0] = vdir[q, 0]
                dirs[r, a, 1] = vdir[q, 1]
            ext[r, a] = e if (e != e or e <= disc) else disc  # np.minimum(e, disc)
    return angles, dirs, ext


# ------------------------------------------------------------------------------------------
# the fan centroid over the live triangles (geometry.fan_centroid with a GridExponent): the
# nodes, sums and totals of geometry's fan_exponent / fan_sums / fan_sub_sums / fan_total at
# the triangles of non-zero area only.  A zero-area triangle (the padding repeats a vertex)
# adds exactly 0.0 to the totals and is never refined, so its nodes are never read.


@njit(cache=True, nogil=True)
def fan_live(vertices):  # pragma: no cover - compiled
    """The fan triangles' signed areas (N, K) (``0.5 (v × w)``) and the live ones (area != 0,
    NaN included), row-major: (area, rows, cols)."""
    n, k = vertices.shape[0], vertices.shape[1]
    area = np.empty((n, k))
    live = 0
    for r in range(n):
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            area[r, a] = 0.5 * (vertices[r, a, 0] * vertices[r, b, 1] - vertices[r, a, 1] * vertices[r, b, 0])
            if area[r, a] != 0.0:
                live += 1
    rows = np.empty(live, dtype=np.intp)
    cols = np.empty(live, dtype=np.intp)
    live = 0
    for r in range(n):
        for a in range(k):
            if area[r, a] != 0.0:
                rows[live] = r
                cols[live] = a
                live += 1
    return area, rows, cols


@njit(cache=True, nogil=True)
def fan_live_exponent(centres, vertices, rows, cols, bary, k_density, f_ref, slots,
                      corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """The density exponent ``k (f(q) - f_ref[r])`` at the live triangles' nodes (L, Q) and at
    their corners and the centre ((N, K + 1): vertex a at column a, the centre at K; the other
    entries are never read) — ``fan_exponent``'s points and arithmetic."""
    n, k = vertices.shape[0], vertices.shape[1]
    nq = bary.shape[0]
    inv_h = 1.0 / h
    two_h = 2.0 * h
    g = np.empty((rows.shape[0], nq))
    corner = np.empty((n, k + 1))
    done = np.zeros((n, k + 1), dtype=np.bool_)
    for i in range(rows.shape[0]):
        r, a = rows[i], cols[i]
        b = a + 1 if a + 1 < k else 0
        cx, cy = centres[r, 0], centres[r, 1]
        m = slots[r]
        fr = f_ref[r]
        vx, vy = vertices[r, a, 0], vertices[r, a, 1]
        wx, wy = vertices[r, b, 0], vertices[r, b, 1]
        for q in range(nq):
            val, _ = _f4((bary[q, 1] * vx + bary[q, 2] * wx) + cx, (bary[q, 1] * vy + bary[q, 2] * wy) + cy,
                         m, corners, base, goal, goal_index, shape, h, inv_h, two_h)
            g[i, q] = k_density * (val - fr)
        for c in (a, b, k):
            if not done[r, c]:
                px = vertices[r, c, 0] if c < k else 0.0
                py = vertices[r, c, 1] if c < k else 0.0
                val, _ = _f4(px + cx, py + cy, m, corners, base, goal, goal_index, shape, h, inv_h, two_h)
                corner[r, c] = k_density * (val - fr)
                done[r, c] = True
    return g, corner


@njit(cache=True, nogil=True)
def fan_live_sums(vertices, area, rows, cols, g, corner, dens, bary, weights, steep):  # pragma: no cover - compiled
    """``fan_sums`` of the live triangles: (mass, mx, my, refine), each (L,)."""
    k = vertices.shape[1]
    nq = bary.shape[0]
    m = rows.shape[0]
    mass = np.empty(m)
    mx = np.empty(m)
    my = np.empty(m)
    refine = np.empty(m, dtype=np.bool_)
    for i in range(m):
        r, a = rows[i], cols[i]
        b = a + 1 if a + 1 < k else 0
        vx, vy = vertices[r, a, 0], vertices[r, a, 1]
        wx, wy = vertices[r, b, 0], vertices[r, b, 1]
        gc = corner[r, k]
        ga = corner[r, a]
        gb = corner[r, b]
        kinked = False
        sm = sx = sy = 0.0
        for q in range(nq):
            gq = g[i, q]
            lin = bary[q, 0] * gc
            lin = lin + bary[q, 1] * ga
            lin = lin + bary[q, 2] * gb
            if abs(gq - lin) > 1e-9 * (1.0 + abs(lin)):
                kinked = True
            w = dens[i, q] * weights[q] * area[r, a]
            wx_ = w * (bary[q, 1] * vx + bary[q, 2] * wx)
            wy_ = w * (bary[q, 1] * vy + bary[q, 2] * wy)
            if q == 0:  # a cumsum starts from its first term (not 0.0 + it: -0.0 stays)
                sm, sx, sy = w, wx_, wy_
            else:
                sm += w
                sx += wx_
                sy += wy_
        hi = gc
        lo = gc
        for c in (ga, gb):  # np.max / np.min: NaN propagates
            if c != c or hi != hi:
                hi = np.nan
            elif c > hi:
                hi = c
            if c != c or lo != lo:
                lo = np.nan
            elif c < lo:
                lo = c
        refine[i] = (kinked or (hi - lo) > steep) and area[r, a] != 0.0
        mass[i] = sm
        mx[i] = sx
        my[i] = sy
    return mass, mx, my, refine


@njit(cache=True, nogil=True)
def fan_live_sub_sums(vertices, area, rows, cols, which, dens, sub_bary, sub_weights, mass, mx, my):  # pragma: no cover
    """``fan_sub_sums`` of the refined live triangles ``which`` (indices into the live lists)."""
    k = vertices.shape[1]
    ns = sub_bary.shape[0]
    for t in range(which.shape[0]):
        i = which[t]
        r, a = rows[i], cols[i]
        b = a + 1 if a + 1 < k else 0
        vx, vy = vertices[r, a, 0], vertices[r, a, 1]
        wx, wy = vertices[r, b, 0], vertices[r, b, 1]
        sm = sx = sy = 0.0
        for q in range(ns):
            w = dens[t, q] * sub_weights[q] * area[r, a]
            wx_ = w * (sub_bary[q, 1] * vx + sub_bary[q, 2] * wx)
            wy_ = w * (sub_bary[q, 1] * vy + sub_bary[q, 2] * wy)
            if q == 0:
                sm, sx, sy = w, wx_, wy_
            else:
                sm += w
                sx += wx_
                sy += wy_
        mass[i] = sm
        mx[i] = sx
        my[i] = sy


@njit(cache=True, nogil=True)
def fan_live_total(centres, area, rows, cols, mass, mx, my):  # pragma: no cover - compiled
    """``fan_total`` from the live triangles' sums (the others exactly 0.0, in their places)."""
    n, k = area.shape
    out = np.empty((n, 2))
    total = np.empty(n)
    i = 0
    m = rows.shape[0]
    for r in range(n):
        sm = sx = sy = 0.0
        for a in range(k):
            tm = tx = ty = 0.0
            if i < m and rows[i] == r and cols[i] == a:
                tm, tx, ty = mass[i], mx[i], my[i]
                i += 1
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
def star_area(directions, extent):  # pragma: no cover - compiled
    """``geometry.star_polygon_area(directions * extent[:, :, None])`` without the vertices:
    ``0.5 ·`` the left-to-right sum (a cumsum's last) of ``v_a × v_(a+1)`` (cyclic), (N,)."""
    n, k = extent.shape
    out = np.empty(n)
    for r in range(n):
        s = 0.0
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            vx = directions[r, a, 0] * extent[r, a]
            vy = directions[r, a, 1] * extent[r, a]
            wx = directions[r, b, 0] * extent[r, b]
            wy = directions[r, b, 1] * extent[r, b]
            cross = vx * wy - vy * wx
            s = cross if a == 0 else s + cross
        out[r] = 0.5 * s
    return out
