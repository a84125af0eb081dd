"""Compiled inner loops of the controller (numba): problem (3)'s ray samples, bisection and
pattern search, the sector bounds of the half-planes, the polar cells' crossings and merge, and
the centroid's density exponent on the fan.  They inline ``_f4`` (f at a point) of
:mod:`voroflock_env.navigation._kernels` and the ray walk and half-plane reductions of
:mod:`voroflock_env._geometry_kernels`.

Bit for bit, and compiled on first use (``cache=True``), as
:mod:`voroflock_env._geometry_kernels` describes for all the kernels of the pure core; the
numpy formulations are the oracle of ``tests/test_kernels.py`` (``tests/numpy_reference.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._geometry_kernels import _plane_scales, _plane_sweep, _walk
from ..navigation._kernels import _f4

__all__ = ["fan_exponent", "fan_sub_exponent", "halfplane_sector_bound", "line_crossings", "merge_vertex_rays",
           "pattern_search", "ray_bisect", "ray_samples"]


@njit(cache=True, nogil=True)
def ray_samples(p, dirs, ext, proj_raw, fractions, lim, margin, u_max, slots,
                corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """Problem (3)'s candidates on rays (``controller.solve._solve_slow``): per ray j of row i, the
    usable length t_cap (inside W_i by the margin, at most u_max), the projection of the target
    clipped to [0, t_cap], and among it and t_cap·fractions the feasible sample (t > 0,
    f(p_i + t u) < lim_i) closest to the projection.  Row i on map ``slots[i]``.
    Returns (t_best, proj, found), each (n, J)."""
    n, k = dirs.shape[0], dirs.shape[1]
    inv_h = 1.0 / h
    two_h = 2.0 * h
    t_best = np.empty((n, k))
    proj = np.empty((n, k))
    found = np.empty((n, k), dtype=np.bool_)
    for i in range(n):
        m = slots[i]
        for j in range(k):
            usable = ext[i, j] * (1.0 - 1e-9) - margin
            usable = usable if (usable <= u_max or usable != usable) else u_max  # np.minimum
            cap = usable if (usable >= 0.0 or usable != usable) else 0.0        # np.maximum
            x = proj_raw[i, j]
            x = x if (x != x or x > 0.0) else 0.0                                # np.clip
            x = x if (x != x or x < cap) else cap
            proj[i, j] = x
            d0 = dirs[i, j, 0]
            d1 = dirs[i, j, 1]
            best_t = x
            best_gap = np.inf
            for q in range(len(fractions) + 1):
                t = x if q == 0 else cap * fractions[q - 1]
                if not t > 0:
                    continue
                val, _ = _f4(p[i, 0] + t * d0, p[i, 1] + t * d1, m, corners, base, goal, goal_index,
                             shape, h, inv_h, two_h)
                if not val < lim[i]:
                    continue
                gap = abs(t - x)
                if gap < best_gap:  # argmin: the first minimum
                    best_gap = gap
                    best_t = t
                    if gap == 0.0:
                        break  # no later sample is strictly nearer: the argmin is decided
            if best_gap < np.inf:
                t_best[i, j] = best_t
                found[i, j] = True
            else:
                t_best[i, j] = x  # argmin of all-inf gaps: the first sample, the projection
                found[i, j] = False
    return t_best, proj, found


@njit(cache=True, nogil=True)
def ray_bisect(p, dirs, lo, hi, lim, slots, iterations,
               corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """Bisect each ray from its feasible ``lo`` towards ``hi``, ``lo`` staying feasible
    (t > 0, f(p + t u) < lim), ``iterations`` times.  Returns the final lo (L,)."""
    inv_h = 1.0 / h
    two_h = 2.0 * h
    out = np.empty(len(lo))
    for i in range(len(lo)):
        a = lo[i]
        b = hi[i]
        for _ in range(iterations):
            mid = 0.5 * (a + b)
            ok = False
            if mid > 0:
                val, _k = _f4(p[i, 0] + mid * dirs[i, 0], p[i, 1] + mid * dirs[i, 1], slots[i], corners, base,
                              goal, goal_index, shape, h, inv_h, two_h)
                ok = val < lim[i]
            if ok:
                a = mid
            else:
                b = mid
        out[i] = a
    return out


@njit(cache=True, nogil=True)
def halfplane_sector_bound(normals, offsets, columns, edges):  # pragma: no cover - compiled
    """Per row and angular sector the least ray length to the half-planes' boundary over the
    sector's directions (the reduction of ``controller.cell.sector_extent``), (N, M): sector j spans
    the unit vectors ``edges[j]`` to ``edges[(j + 1) % M]`` counter-clockwise.  A half-plane's
    ``s = n / b`` stops a ray u at ``1 / (s·u)``; over a sector ``s·u`` is largest at the edge
    nearer s's direction, or ``|s|`` in the sector holding it.  Row r reads its first
    ``columns[r]`` half-planes (all when ``columns`` is empty); inf where none binds."""
    n, m = normals.shape[0], edges.shape[0]
    s0 = np.empty(normals.shape[1])
    s1 = np.empty(normals.shape[1])
    dots = np.empty(m)
    best = np.empty(m)
    out = np.empty((n, m))
    for r in range(n):
        c = columns[r] if len(columns) else normals.shape[1]
        _plane_scales(normals, offsets, r, c, s0, s1)
        for j in range(m):
            best[j] = 0.0
        for k in range(c):
            a0 = s0[k]
            a1 = s1[k]
            if a0 == 0.0 and a1 == 0.0:
                continue  # padding (b = inf)
            for j in range(m):
                dots[j] = edges[j, 0] * a0 + edges[j, 1] * a1
            for j in range(m - 1):
                g = dots[j] if dots[j] > dots[j + 1] else dots[j + 1]
                if g > best[j]:
                    best[j] = g
            g = dots[m - 1] if dots[m - 1] > dots[0] else dots[0]
            if g > best[m - 1]:
                best[m - 1] = g
            jn = int(math.floor(math.atan2(a1, a0) * (m / (2.0 * math.pi)))) % m
            g = math.hypot(a0, a1)
            if g > best[jn]:
                best[jn] = g
        for j in range(m):
            out[r, j] = 1.0 / best[j] if best[j] > 1e-12 else np.inf
    return out


@njit(cache=True, nogil=True, inline="always")
def _np_minimum(a, b):  # pragma: no cover - compiled
    """np.minimum of two floats: NaN propagates (the first NaN)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


@njit(cache=True, nogil=True)
def pattern_search(q, d2, p, c, lim, step0, iterations, pattern, normals, offsets, columns,
                   disc, margin, u_max, visible, contact, table, wbase, worigin, wshape, wslots, slots,
                   corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """Problem (3)'s feasible pattern search (``controller.solve._solve_slow``), every iteration of
    every row in one pass: from ``q`` (s, 2) at squared distance ``d2`` (s,) of the target ``c``,
    try the 8 ``pattern`` moves of length ``step`` and one towards ``c``, take the trial nearest
    ``c`` among those inside W_i (its exact extent along the trial's direction from ``p``: the
    half-planes' (``halfplane_bound``'s reduction), the disc, the visibility walk where
    ``visible``, 0 in ``contact``; usable by the margin, at most ``u_max``) with f < ``lim``,
    if it is nearer than the current point, else halve the step.  Row s reads the half-planes
    ``normals[s, :columns[s]]`` (all when ``columns`` is empty), walks grid ``wslots[s]`` and
    evaluates f on map ``slots[s]``.  Returns the final points (s, 2) (``q`` is not changed)."""
    n = q.shape[0]
    nm = normals.shape[1]
    npat = pattern.shape[0]
    nt = npat + 1
    inv_h = 1.0 / h
    two_h = 2.0 * h
    out = q.copy()
    s0 = np.empty(nm)
    s1 = np.empty(nm)
    tx = np.empty(nt)
    ty = np.empty(nt)
    dx = np.empty(nt)
    dy = np.empty(nt)
    dist = np.empty(nt)
    best = np.empty(nt)
    arg = np.empty(nt, dtype=np.intp)
    for r in range(n):
        ncol = columns[r] if len(columns) else nm
        clean_planes = _plane_scales(normals, offsets, r, ncol, s0, s1)
        px = p[r, 0]
        py = p[r, 1]
        cx = c[r, 0]
        cy = c[r, 1]
        qx = out[r, 0]
        qy = out[r, 1]
        dq = d2[r]
        step = step0
        m_walk = wslots[r]
        m_f = slots[r]
        for _ in range(iterations):
            to_x = cx - qx
            to_y = cy - qy
            nc = np.sqrt(to_x * to_x + to_y * to_y)
            if nc > 0:
                ux = to_x / nc
                uy = to_y / nc
            else:
                ux = 0.0
                uy = 0.0
            reach = _np_minimum(step, nc)
            clean = clean_planes
            for k in range(nt):
                if k < npat:
                    mx = pattern[k, 0] * step
                    my = pattern[k, 1] * step
                else:
                    mx = ux * reach
                    my = uy * reach
                tx[k] = qx + mx
                ty[k] = qy + my
                rx = tx[k] - px
                ry = ty[k] - py
                dk = np.sqrt(rx * rx + ry * ry)
                dist[k] = dk
                if dk > 0:
                    dx[k] = rx / dk
                    dy[k] = ry / dk
                else:
                    dx[k] = 1.0
                    dy[k] = 0.0
                clean = clean and dx[k] == dx[k] and dy[k] == dy[k]
            # halfplane_bound's reduction over this row's trial directions
            if nm > 0:
                _plane_sweep(dx, dy, nt, s0, s1, ncol, clean, best, arg)
            pick = -1
            pick_d2 = np.inf
            for k in range(nt):
                ext = 1.0 / best[k] if (nm > 0 and best[k] > 1e-12) else np.inf
                ext = _np_minimum(ext, disc)
                if visible[r]:
                    vis = _walk(px, py, dx[k], dy[k], disc, table, wbase[m_walk], worigin[m_walk, 0],
                                worigin[m_walk, 1], wshape[m_walk, 0], wshape[m_walk, 1], h)
                    ext = _np_minimum(ext, vis)
                if contact[r]:
                    ext = 0.0
                ext = ext if (ext != ext or ext >= 0.0) else 0.0  # np.maximum(ext, 0)
                usable = _np_minimum(ext * (1.0 - 1e-9) - margin, u_max)
                good = dist[k] > 0 and dist[k] <= usable
                if good:
                    val, _k = _f4(tx[k], ty[k], m_f, corners, base, goal, goal_index, shape, h, inv_h, two_h)
                    good = val < lim[r]
                if good:
                    ex = tx[k] - cx
                    ey = ty[k] - cy
                    dk2 = ex * ex + ey * ey
                else:
                    dk2 = np.inf
                # argmin: the first minimum, or the first NaN
                if pick < 0:
                    pick, pick_d2 = k, dk2
                elif pick_d2 == pick_d2 and (dk2 != dk2 or dk2 < pick_d2):
                    pick, pick_d2 = k, dk2
            if pick_d2 < dq:
                qx = tx[pick]
                qy = ty[pick]
                dq = pick_d2
            else:
                step = step * 0.5
        out[r, 0] = qx
        out[r, 1] = qy
    return out


# ------------------------------------------------------------------------------------------
# polar cells (controller.cell._crossings / _polar_cells' arithmetic; arctan2, hypot, cos, sin stay
# numpy's)


@njit(cache=True, nogil=True)
def line_crossings(which, normals, offsets, disc):  # pragma: no cover - compiled
    """Where the binding constraint changes between ray j and ray j+1 (cyclically), the point
    where the two binding lines (or a line and the disc, ``which`` = -1) cross, relative to
    the centre; NaN for parallel lines.  Row-major order, as ``np.nonzero``.
    Returns (rows, cols, px, py)."""
    n, k = which.shape
    m = 0
    for r in range(n):
        for j in range(k):
            if which[r, j] != which[r, (j + 1) % k]:
                m += 1
    rows = np.empty(m, dtype=np.intp)
    cols = np.empty(m, dtype=np.intp)
    px = np.empty(m)
    py = np.empty(m)
    i = 0
    for r in range(n):
        for j in range(k):
            a = which[r, j]
            b = which[r, (j + 1) % k]
            if a == b:
                continue
            rows[i] = r
            cols[i] = j
            ia = a if a > 0 else 0
            ib = b if b > 0 else 0
            na0, na1 = normals[r, ia, 0], normals[r, ia, 1]
            nb0, nb1 = normals[r, ib, 0], normals[r, ib, 1]
            ba = offsets[r, ia]
            bb = offsets[r, ib]
            x = np.nan
            y = np.nan
            det = na0 * nb1 - na1 * nb0
            if a >= 0 and b >= 0 and abs(det) > 1e-12:
                x = (ba * nb1 - bb * na1) / det
                y = (na0 * bb - nb0 * ba) / det
            if a >= 0 and b < 0:  # line -> disc: the counter-clockwise end of line a
                half = np.sqrt(max(disc * disc - ba * ba, 0.0))
                x = na0 * ba - 1.0 * half * na1
                y = na1 * ba + 1.0 * half * na0
            if a < 0 and b >= 0:  # disc -> line: the start of line b
                half = np.sqrt(max(disc * disc - bb * bb, 0.0))
                x = nb0 * bb - -1.0 * half * nb1
                y = nb1 * bb + -1.0 * half * nb0
            px[i] = x
            py[i] = y
            i += 1
    return rows, cols, px, py


@njit(cache=True, nogil=True)
def merge_vertex_rays(base, base_ext, extra, extra_ext):  # pragma: no cover - compiled
    """The uniform rays (angles ``base`` (K,), extents (N, K)) and at most one vertex ray per
    interval (``extra`` (N, K) angles, inf for none) in increasing angle, stably (a uniform ray
    before a vertex ray of the same angle), padded by repeating the last ray.
    Returns (angles (N, W), extents (N, W))."""
    n, k = base_ext.shape
    count = np.empty(n, dtype=np.intp)
    width = 0
    for r in range(n):
        c = k
        for j in range(k):
            if extra[r, j] < np.inf:
                c += 1
        count[r] = c
        width = max(width, c)
    angles = np.empty((n, width))
    ext = np.empty((n, width))
    vals = np.empty(2 * k)
    exts = np.empty(2 * k)
    for r in range(n):
        c = 0
        for j in range(k):
            vals[c] = base[j]
            exts[c] = base_ext[r, j]
            c += 1
        for j in range(k):
            if extra[r, j] < np.inf:
                vals[c] = extra[r, j]
                exts[c] = extra_ext[r, j]
                c += 1
        order = np.argsort(vals[:c], kind="mergesort")  # stable
        for a in range(width):
            src = order[min(a, c - 1)]
            angles[r, a] = vals[src]
            ext[r, a] = exts[src]
    return angles, ext


@njit(cache=True, nogil=True)
def fan_exponent(centres, vertices, bary, k_density, f_ref, slots,
                 corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """:func:`fan_nodes` and the centroid's density exponent ``k (f(q) - f_ref[r])`` at its
    points in one pass, the points never stored: (g (N, K·Q + K + 1), area (N, K))."""
    n, k = vertices.shape[0], vertices.shape[1]
    nq = bary.shape[0]
    inv_h = 1.0 / h
    two_h = 2.0 * h
    g = np.empty((n, k * nq + k + 1))
    area = np.empty((n, k))
    for r in range(n):
        cx = centres[r, 0]
        cy = centres[r, 1]
        m = slots[r]
        fr = f_ref[r]
        for a in range(k):
            b = a + 1 if a + 1 < k else 0
            vx, vy = vertices[r, a, 0], vertices[r, a, 1]
            wx, wy = vertices[r, b, 0], vertices[r, b, 1]
            area[r, a] = 0.5 * (vx * wy - vy * wx)
            for q in range(nq):
                val, _ = _f4((bary[q, 1] * vx + bary[q, 2] * wx) + cx, (bary[q, 1] * vy + bary[q, 2] * wy) + cy,
                             m, corners, base, goal, goal_index, shape, h, inv_h, two_h)
                g[r, a * nq + q] = k_density * (val - fr)
            val, _ = _f4(vx + cx, vy + cy, m, corners, base, goal, goal_index, shape, h, inv_h, two_h)
            g[r, k * nq + a] = k_density * (val - fr)
        val, _ = _f4(0.0 + cx, 0.0 + cy, m, corners, base, goal, goal_index, shape, h, inv_h, two_h)
        g[r, k * nq + k] = k_density * (val - fr)
    return g, area


@njit(cache=True, nogil=True)
def fan_sub_exponent(centres, vertices, rows, cols, sub_bary, k_density, f_ref, slots,
                     corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """:func:`fan_sub_nodes` and the density exponent at them in one pass: (m, S)."""
    k = vertices.shape[1]
    ns = sub_bary.shape[0]
    inv_h = 1.0 / h
    two_h = 2.0 * h
    g = np.empty((len(rows), ns))
    for i in range(len(rows)):
        r, a = rows[i], cols[i]
        b = a + 1 if a + 1 < k else 0
        m = slots[r]
        fr = f_ref[r]
        vx, vy = vertices[r, a, 0], vertices[r, a, 1]
        wx, wy = vertices[r, b, 0], vertices[r, b, 1]
        cx, cy = centres[r, 0], centres[r, 1]
        for q in range(ns):
            val, _ = _f4((sub_bary[q, 1] * vx + sub_bary[q, 2] * wx) + cx,
                         (sub_bary[q, 1] * vy + sub_bary[q, 2] * wy) + cy,
                         m, corners, base, goal, goal_index, shape, h, inv_h, two_h)
            g[i, q] = k_density * (val - fr)
    return g
