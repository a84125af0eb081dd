"""Compiled inner loops of the navigation function (numba): f of 4-connectivity min-plus
interpolation on the grid (one map or a stack of maps), and the map building's blocking passes
and breadth-first levels.  ``_f4`` (f at one point) is inlined into the controller's kernels
(:mod:`voroflock_env.controller._kernels`) as well.

Bit for bit, and compiled on first use (``cache=True``), as
:mod:`voroflock_env._geometry_kernels` describes for all the kernels of the pure core; the
numpy formulations are the oracle of ``tests/test_kernels.py`` (``tests/numpy_reference.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bfs4_levels", "block_edge_hulls", "block_interiors", "grid_eval4"]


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
    flat over maps).  The arithmetic of ``navigation.grid._grid_local`` / ``_grid_eval``.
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
