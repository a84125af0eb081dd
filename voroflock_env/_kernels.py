"""Compiled inner loops of the controller (numba): f on the grid, the grid ray walk, the
half-plane extents, the polar cells' crossings and merge, the fan centroid's nodes, density and
sums, the collinear-vertex drop, problem (3)'s ray samples, bisection and pattern search, and the segment
candidates of the range rays and the contact check (a grid of cells per map).

Why compiled (profiled first, cProfile of the vector env's batched Voronoi step, 64 copies of
``random``, 10 vehicles): the time was spread over chains of 10–30 numpy passes over arrays of
10⁴–10⁶ elements, each with its temporaries — f at the quadrature nodes (the fan centroid,
33 %), the half-plane extents (20 %), the visibility walk (16 %), sorting and gathering the
polar cells' rays.  One fused loop per element does the same work without them: 2.5–3× the
batched controller's speed in a same-run A/B against the numpy code (README, "Fast path").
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

import math

import numpy as np
from numba import njit

__all__ = ["bucket_segments", "collinear_compact", "fan_exponent", "fan_nodes", "fan_sub_exponent", "fan_sub_nodes",
           "fan_sub_sums", "fan_sums", "fan_total", "grid_eval4", "grid_walk", "halfplane_bound",
           "halfplane_sector_bound",
           "line_crossings", "merge_vertex_rays", "pattern_search", "ray_bisect", "ray_samples", "segment_candidates"]


@njit(cache=True, nogil=True, inline="always")
def _f4(x, y, m, corners, base, goal, goal_index, shape, h, inv_h, two_h):  # pragma: no cover - compiled
    """f at (x, y) on map m and the argmin corner (see :func:`grid_eval4`)."""
    nx = shape[m, 0]
    ny = shape[m, 1]
    u = (x - goal[m, 0]) * inv_h + goal_index[m, 0]
    v = (y - goal[m, 1]) * inv_h + goal_index[m, 1]
    inside = (u >= 0.0) and (u <= nx - 1) and (v >= 0.0) and (v <= ny - 1)
    # np.fmax(x, 0.0) (NaN -> 0.0), then np.fmin(., n - 2), then truncation
    a = u if u > 0.0 else 0.0
    i = int(a if a < nx - 2 else nx - 2)
    b = v if v > 0.0 else 0.0
    j = int(b if b < ny - 2 else ny - 2)
    s = (u - i) * h
    r = (v - j) * h
    kc = i * (ny - 1) + j + base[m]
    ab = s + r
    amb = s - r
    c0 = corners[kc, 0] + ab
    c1 = corners[kc, 1] + (h - amb)
    c2 = corners[kc, 2] + (h + amb)
    c3 = corners[kc, 3] - (ab - two_h)
    # argmin: the first minimum, or the first NaN
    best = c0
    k = 0
    if best == best:
        if c1 != c1 or c1 < best:
            best = c1
            k = 1
    if best == best:
        if c2 != c2 or c2 < best:
            best = c2
            k = 2
    if best == best:
        if c3 != c3 or c3 < best:
            best = c3
            k = 3
    return (best if inside else np.inf), k


@njit(cache=True, nogil=True)
def grid_eval4(P, corners, base, goal, goal_index, shape, slots, per, h, want_grad):  # pragma: no cover - compiled
    """f (and its gradient) of 4-connectivity min-plus interpolation at P (T, 2).

    Point ``t`` lies on map ``slots[t // per]``: a row of ``goal`` (M, 2) (m), ``goal_index``
    (M, 2) and ``shape`` (M, 2) (nodes), its cells at ``corners[base[slot]:]`` ((cells, 4),
    flat over maps).  The arithmetic of ``navigation._grid_local`` / ``_grid_eval``.
    Returns (f (T,), grad (T, 2); grad is (0, 2) unless ``want_grad``).
    """
    n = P.shape[0]
    f = np.empty(n)
    g = np.empty((n if want_grad else 0, 2))
    inv_h = 1.0 / h
    two_h = 2.0 * h
    for t in range(n):
        val, k = _f4(P[t, 0], P[t, 1], slots[t // per], corners, base, goal, goal_index, shape, h, inv_h, two_h)
        f[t] = val
        if want_grad:
            if val - val != 0.0:  # not finite
                g[t, 0] = np.nan
                g[t, 1] = np.nan
            else:
                g[t, 0] = 1.0 if k == 0 or k == 2 else -1.0
                g[t, 1] = 1.0 if k == 0 or k == 1 else -1.0
    return f, g


@njit(cache=True, nogil=True)
def ray_samples(p, dirs, ext, proj_raw, fractions, lim, margin, u_max, slots,
                corners, base, goal, goal_index, shape, h):  # pragma: no cover - compiled
    """Problem (3)'s candidates on rays (``controller._solve_slow``): per ray j of row i, the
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


@njit(cache=True, nogil=True)
def halfplane_sector_bound(normals, offsets, columns, edges):  # pragma: no cover - compiled
    """Per row and angular sector the least ray length to the half-planes' boundary over the
    sector's directions (the reduction of ``controller.sector_extent``), (N, M): sector j spans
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
    """Problem (3)'s feasible pattern search (``controller._solve_slow``), every iteration of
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
                straight = abs(cross) <= 1e-10 * np.hypot(ax, ay) * np.hypot(bx, by) and dot > 0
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


# ------------------------------------------------------------------------------------------
# polar cells (controller._crossings / _polar_cells' arithmetic; arctan2, hypot, cos, sin stay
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


# --------------------------------------------------------------------------- map building
# Shewchuk's bound on the rounding error of the 2-D orientation determinant evaluated in
# doubles from double inputs, (3 + 16 eps) eps with eps = 2^-53, doubled for margin: a
# determinant larger than this times (|left| + |right|) has the sign of the exact one.
_ORIENT_BOUND = 2.0 * 3.3306690738754716e-16


@njit(cache=True, nogil=True, inline="always")
def _first_at_least(arr, v):  # pragma: no cover - compiled
    """np.searchsorted(arr, v, side="left") on a sorted array."""
    lo, hi = 0, len(arr)
    while lo < hi:
        mid = (lo + hi) >> 1
        if arr[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, inline="always")
def _first_above(arr, v):  # pragma: no cover - compiled
    """np.searchsorted(arr, v, side="right") on a sorted array."""
    lo, hi = 0, len(arr)
    while lo < hi:
        mid = (lo + hi) >> 1
        if arr[mid] <= v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, inline="always")
def _orient_sign(ux, uy, vx, vy, px, py):  # pragma: no cover - compiled
    """Sign of the orientation of p against the line u -> v (+1 left, -1 right), or 0 where
    the double evaluation cannot tell (p on the line or within rounding of it)."""
    left = (vx - ux) * (py - uy)
    right = (vy - uy) * (px - ux)
    det = left - right
    bound = _ORIENT_BOUND * (abs(left) + abs(right))
    if det > bound:
        return 1
    if det < -bound:
        return -1
    return 0


@njit(cache=True, nogil=True)
def block_edge_hulls(blocked, node_x, node_y, ax, ay, cx, cy, h2, undecided):  # pragma: no cover - compiled
    """Mark the nodes whose closed square of half-side ``h2`` meets a segment (in place).

    A node's square meets segment a -> c iff the node lies in the Minkowski sum of the segment
    and the square: the convex hull of the two squares' corners, whose coordinates are rounded
    exactly as ``a + (±h2, ±h2)`` rounds in numpy.  The hull is its bounding box (compared
    exactly) cut by two lines through rounded corners (orientation tests, certified by an error
    bound).  A test the bound cannot certify is written to ``undecided`` as (i, j, edge) for the
    caller to decide in exact arithmetic (a node within ~1e-16 relative of a hull's side).

    Parameters: ``blocked`` (nx, ny) bool, updated; ``node_x`` (nx,), ``node_y`` (ny,) sorted;
    ``ax, ay, cx, cy`` (m,) the segments; ``undecided`` (K, 3) int64.
    Returns the number of undecided tests (only the first K are written).
    """
    n_undecided = 0
    cap = undecided.shape[0]
    for e in range(len(ax)):
        x0, y0, x1, y1 = ax[e], ay[e], cx[e], cy[e]
        bx0 = min(x0, x1) - h2
        bx1 = max(x0, x1) + h2
        by0 = min(y0, y1) - h2
        by1 = max(y0, y1) + h2
        i0 = _first_at_least(node_x, bx0)
        i1 = _first_above(node_x, bx1)
        j0 = _first_at_least(node_y, by0)
        j1 = _first_above(node_y, by1)
        if i0 >= i1 or j0 >= j1:
            continue
        dx = x1 - x0
        dy = y1 - y0
        if dx == 0.0 or dy == 0.0:
            # the hull is its bounding box
            for i in range(i0, i1):
                for j in range(j0, j1):
                    blocked[i, j] = True
            continue
        # the square corners extreme to the right (o) and to the left (-o) of a -> c
        ox = h2 if dy > 0.0 else -h2
        oy = -h2 if dx > 0.0 else h2
        u1x, u1y, v1x, v1y = x0 + ox, y0 + oy, x1 + ox, y1 + oy
        u2x, u2y, v2x, v2y = x0 - ox, y0 - oy, x1 - ox, y1 - oy
        run1 = v1x - u1x
        run2 = v2x - u2x
        slope_ok = run1 != 0.0 and run2 != 0.0
        if slope_ok:
            s1 = (v1y - u1y) / run1
            s2 = (v2y - u2y) / run2
        for i in range(i0, i1):
            px = node_x[i]
            lo_j, hi_j = j0, j1
            if slope_ok:
                # candidate rows: the strip between the two lines at this column, widened by a
                # margin far above rounding (the exact tests below decide)
                ya = u1y + (px - u1x) * s1
                yb = u2y + (px - u2x) * s2
                ylo = min(ya, yb)
                yhi = max(ya, yb)
                pad = 1e-9 * (abs(ylo) + abs(yhi) + 4.0 * h2)
                a = _first_at_least(node_y, ylo - pad)
                b = _first_above(node_y, yhi + pad)
                if a > lo_j:
                    lo_j = a
                if b < hi_j:
                    hi_j = b
            for j in range(lo_j, hi_j):
                if blocked[i, j]:
                    continue
                py = node_y[j]
                t1 = _orient_sign(u1x, u1y, v1x, v1y, px, py)
                t2 = _orient_sign(u2x, u2y, v2x, v2y, px, py)
                if t1 < 0 or t2 > 0:
                    continue
                if t1 > 0 and t2 < 0:
                    blocked[i, j] = True
                    continue
                if n_undecided < cap:
                    undecided[n_undecided, 0] = i
                    undecided[n_undecided, 1] = j
                    undecided[n_undecided, 2] = e
                n_undecided += 1
    return n_undecided


@njit(cache=True, nogil=True)
def block_interiors(blocked, node_x, node_y, ax, ay, cx, cy, part_start):  # pragma: no cover - compiled
    """Mark the nodes inside polygons (in place): even-odd rule over each polygon's edges.

    Edges ``part_start[k]:part_start[k + 1]`` are polygon k's rings (exterior and holes).  A
    node on or within rounding of a polygon's boundary is left to :func:`block_edge_hulls`,
    whose squares cover it: only nodes deeper inside than rounding depend on this pass.
    """
    n_parts = len(part_start) - 1
    ys = np.empty(len(ax))
    for k in range(n_parts):
        e0, e1 = part_start[k], part_start[k + 1]
        if e1 - e0 < 3:
            continue
        xmin = np.inf
        xmax = -np.inf
        for e in range(e0, e1):
            xmin = min(xmin, ax[e], cx[e])
            xmax = max(xmax, ax[e], cx[e])
        for i in range(_first_at_least(node_x, xmin), _first_above(node_x, xmax)):
            px = node_x[i]
            n = 0
            for e in range(e0, e1):
                if (ax[e] <= px) != (cx[e] <= px):
                    ys[n] = ay[e] + (px - ax[e]) * (cy[e] - ay[e]) / (cx[e] - ax[e])
                    n += 1
            if n < 2:
                continue
            cross = np.sort(ys[:n])
            for m in range(0, n - 1, 2):
                for j in range(_first_above(node_y, cross[m]), _first_at_least(node_y, cross[m + 1])):
                    blocked[i, j] = True
    return blocked


@njit(cache=True, nogil=True)
def bfs4_levels(open_, start, stride):  # pragma: no cover - compiled
    """Breadth-first levels on a padded 4-neighbour grid (raveled, row stride ``stride``).

    ``open_`` (S,) bool: the free nodes, the padding False; returns (S,) int64, -1 where
    unreached.  Levels are graph distances, so visiting order cannot change them.
    """
    level = np.full(open_.size, -1, dtype=np.int64)
    queue = np.empty(open_.size, dtype=np.int64)
    seen = open_.copy()
    seen[start] = False
    level[start] = 0
    queue[0] = start
    head, tail = 0, 1
    offs = (1, -1, stride, -stride)
    while head < tail:
        q = queue[head]
        head += 1
        nxt = level[q] + 1
        for o in offs:
            nb = q + o
            if seen[nb]:
                seen[nb] = False
                level[nb] = nxt
                queue[tail] = nb
                tail += 1
    return level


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
