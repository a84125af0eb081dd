"""The numpy formulations that ``voroflock_env._kernels`` replaced, kept as the oracle of
tests/test_kernels.py (the compiled kernels must equal them bit for bit).

These are the pre-kernel bodies of ``geometry.halfplane_extent``, ``grid_ray_cast``,
``drop_collinear_vertices``, ``fan_centroid`` and ``controller._crossings`` (main at 2c1b377),
and the 4-connectivity branch of ``navigation._grid_eval``, unchanged but for their
docstrings.  Not used by the package.
"""

import numpy as np

from voroflock_env.geometry import _STEEP, _refined_rule, sequential_sum, TRIANGLE_RULES
from voroflock_env.navigation import _grid_local

_TWO_PI = 2.0 * np.pi
#: Gradient of each min-plus candidate, in corner order (i,j), (i+1,j), (i,j+1), (i+1,j+1).
_CORNER_GRAD = np.array([[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])


def halfplane_extent(directions: np.ndarray, normals: np.ndarray, offsets: np.ndarray, *, with_index: bool=False):
    n, k = directions.shape[:2]
    if normals.shape[1] == 0:
        ext = np.full((n, k), np.inf)
        return (ext, np.full((n, k), -1, dtype=np.intp)) if with_index else ext
    with np.errstate(divide='ignore'):
        inverse = np.where(offsets > 0.0, 1.0 / offsets, 1e+300)
    scaled = normals * inverse[:, :, None]
    ratio = directions[:, :, None, 0] * scaled[:, None, :, 0]
    ratio += directions[:, :, None, 1] * scaled[:, None, :, 1]
    if with_index:
        which = np.argmax(ratio, axis=2)
        best = np.take_along_axis(ratio, which[:, :, None], axis=2)[:, :, 0]
    else:
        best = ratio.max(axis=2)
    hit = best > 1e-12
    with np.errstate(divide='ignore'):
        ext = np.where(hit, 1.0 / np.where(hit, best, 1.0), np.inf)
    if with_index:
        return (ext, np.where(hit, which, -1))
    return ext

def grid_ray_cast(origins: np.ndarray, directions: np.ndarray, t_max: np.ndarray, free_cells: np.ndarray, grid_origin: tuple[float, float], h: float, padded=None) -> np.ndarray:
    n = origins.shape[0]
    hit = np.full(n, np.inf)
    if n == 0:
        return hit
    if padded is None:
        nx, ny = free_cells.shape
        table = np.pad(free_cells, 1).reshape(-1)
        base = 0
        x0, y0 = (grid_origin[0], grid_origin[1])
    else:
        table, base, nx, ny = padded
        x0, y0 = (grid_origin[:, 0], grid_origin[:, 1]) if np.ndim(grid_origin) == 2 else grid_origin
    dx = directions[:, 0]
    dy = directions[:, 1]
    gx = (origins[:, 0] - x0) / h
    gy = (origins[:, 1] - y0) / h
    ci = np.floor(gx + 1e-09 * dx).astype(np.intp)
    cj = np.floor(gy + 1e-09 * dy).astype(np.intp)
    with np.errstate(divide='ignore', invalid='ignore'):
        inv_dx = np.where(dx != 0, 1.0 / np.abs(dx), np.inf)
        inv_dy = np.where(dy != 0, 1.0 / np.abs(dy), np.inf)
        next_x = np.where(dx > 0, ci + 1 - gx, gx - ci) * h * inv_dx
        next_y = np.where(dy > 0, cj + 1 - gy, gy - cj) * h * inv_dy
    next_x = np.where(np.isnan(next_x), np.inf, next_x)
    next_y = np.where(np.isnan(next_y), np.inf, next_y)
    delta_x = h * inv_dx
    delta_y = h * inv_dy
    width = ny + 2
    inside = (ci >= 0) & (ci < nx) & (cj >= 0) & (cj < ny)
    cell = base + (np.where(inside, ci, -1) + 1) * width + np.where(inside, cj, -1) + 1
    start_free = inside & table[cell]
    hit[~start_free] = 0.0
    active = np.flatnonzero(start_free)
    cell = cell[active]
    step_x = np.where(dx > 0, 1, -1)[active] * (width if np.ndim(width) == 0 else width[active])
    step_y = np.where(dy > 0, 1, -1)[active]
    next_x, next_y = (next_x[active], next_y[active])
    delta_x, delta_y = (delta_x[active], delta_y[active])
    tm = t_max[active]
    while active.size:
        along_x = next_x <= next_y
        t_cross = np.where(along_x, next_x, next_y)
        cell = cell + np.where(along_x, step_x, step_y)
        next_x = np.where(along_x, next_x + delta_x, next_x)
        next_y = np.where(along_x, next_y, next_y + delta_y)
        going = t_cross < tm
        free = table[cell]
        stop = going & ~free
        hit[active[stop]] = t_cross[stop]
        keep = np.flatnonzero(going & free)
        if keep.size == active.size:
            continue
        active, cell, next_x, next_y, tm = (active[keep], cell[keep], next_x[keep], next_y[keep], tm[keep])
        step_x, step_y, delta_x, delta_y = (step_x[keep], step_y[keep], delta_x[keep], delta_y[keep])
    return hit

def _compact(vertices: np.ndarray, drop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    drop = drop & ~np.all(drop, axis=1, keepdims=True)
    count = (~drop).sum(axis=1)
    order = np.argsort(drop, axis=1, kind='stable')
    width = int(count.max()) if len(count) else 0
    out = np.take_along_axis(vertices, order[:, :width, None], axis=1)
    pad = np.arange(width)[None, :] >= count[:, None]
    last = np.take_along_axis(out, (count - 1)[:, None, None], axis=1)
    return (np.where(pad[..., None], last, out), count)

def drop_collinear_vertices(vertices: np.ndarray) -> np.ndarray:
    if vertices.shape[1] == 0:
        return vertices
    repeat = np.zeros(vertices.shape[:2], dtype=bool)
    repeat[:, 1:] = np.all(vertices[:, 1:] == vertices[:, :-1], axis=2)
    v, count = _compact(vertices, repeat)
    k = np.arange(v.shape[1])[None, :]
    cyc = np.maximum(count[:, None], 1)
    prev = np.take_along_axis(v, ((k - 1) % cyc)[..., None], axis=1)
    nxt = np.take_along_axis(v, ((k + 1) % cyc)[..., None], axis=1)
    a = v - prev
    b = nxt - v
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
    la = np.hypot(a[..., 0], a[..., 1])
    lb = np.hypot(b[..., 0], b[..., 1])
    straight = (np.abs(cross) <= 1e-10 * la * lb) & (dot > 0) & (k < count[:, None]) & (count[:, None] > 3)
    return _compact(v, straight | (k >= count[:, None]))[0]

def fan_centroid(centres: np.ndarray, vertices: np.ndarray, density_exponent, rule: str='deg5') -> tuple[np.ndarray, np.ndarray]:
    bary, weights = TRIANGLE_RULES[rule]
    n_vehicles, k_tri = vertices.shape[:2]
    q_nodes = len(weights)
    nxt = np.roll(vertices, -1, axis=1)
    area = 0.5 * (vertices[:, :, 0] * nxt[:, :, 1] - vertices[:, :, 1] * nxt[:, :, 0])
    nodes = bary[None, None, :, 1, None] * vertices[:, :, None, :]
    nodes = nodes + bary[None, None, :, 2, None] * nxt[:, :, None, :]
    per_vehicle = np.concatenate([nodes.reshape(n_vehicles, -1, 2), vertices, np.zeros((n_vehicles, 1, 2))], axis=1)
    owner = np.repeat(np.arange(n_vehicles), per_vehicle.shape[1])
    g_all = np.asarray(density_exponent((per_vehicle + centres[:, None, :]).reshape(-1, 2), owner), dtype=float).reshape(n_vehicles, -1)
    g = g_all[:, :k_tri * q_nodes].reshape(n_vehicles, k_tri, q_nodes)
    g_vert = g_all[:, k_tri * q_nodes:-1]
    g_centre = g_all[:, -1:]
    g_lin = bary[None, None, :, 0] * g_centre[:, :, None]
    g_lin = g_lin + bary[None, None, :, 1] * g_vert[:, :, None]
    g_lin = g_lin + bary[None, None, :, 2] * np.roll(g_vert, -1, axis=1)[:, :, None]
    scale = 1.0 + np.abs(g_lin)
    kinked = (np.abs(g - g_lin) > 1e-09 * scale).any(axis=2)
    corners = np.stack([np.broadcast_to(g_centre, g_vert.shape), g_vert, np.roll(g_vert, -1, axis=1)])
    steep = corners.max(axis=0) - corners.min(axis=0) > _STEEP
    kinked = (kinked | steep) & (area != 0.0)
    w = np.exp(-g) * weights[None, None, :] * area[:, :, None]
    tri_mass = sequential_sum(w, axis=2)
    tri_mx = sequential_sum(w * nodes[..., 0], axis=2)
    tri_my = sequential_sum(w * nodes[..., 1], axis=2)
    if kinked.any():
        rows, cols = np.nonzero(kinked)
        rb, rw = _refined_rule(rule)
        a = vertices[rows, cols]
        b = nxt[rows, cols]
        sub_nodes = rb[None, :, 1, None] * a[:, None, :] + rb[None, :, 2, None] * b[:, None, :]
        sub_owner = np.repeat(rows, sub_nodes.shape[1])
        g_sub = np.asarray(density_exponent((sub_nodes + centres[rows][:, None, :]).reshape(-1, 2), sub_owner), dtype=float).reshape(len(rows), -1)
        ws = np.exp(-g_sub) * rw[None, :] * area[rows, cols][:, None]
        tri_mass[rows, cols] = sequential_sum(ws, axis=1)
        tri_mx[rows, cols] = sequential_sum(ws * sub_nodes[..., 0], axis=1)
        tri_my[rows, cols] = sequential_sum(ws * sub_nodes[..., 1], axis=1)
    zero = area == 0.0
    tri_mass[zero] = tri_mx[zero] = tri_my[zero] = 0.0
    mass = sequential_sum(tri_mass, axis=1)
    mx = sequential_sum(tri_mx, axis=1)
    my = sequential_sum(tri_my, axis=1)
    with np.errstate(divide='ignore', invalid='ignore'):
        rel = np.stack([mx / mass, my / mass], axis=1)
    rel = np.where((mass > 0)[:, None] & np.isfinite(rel), rel, 0.0)
    return (centres + rel, mass)

def _crossings(which, normals, offsets, disc):
    nxt = np.roll(which, -1, axis=1)
    rows, cols = np.nonzero(which != nxt)
    a = which[rows, cols]
    b = nxt[rows, cols]
    na = normals[rows, np.maximum(a, 0)]
    nb = normals[rows, np.maximum(b, 0)]
    ba = offsets[rows, np.maximum(a, 0)]
    bb = offsets[rows, np.maximum(b, 0)]
    px = np.full(len(rows), np.nan)
    py = np.full(len(rows), np.nan)
    with np.errstate(divide='ignore', invalid='ignore'):
        det = na[:, 0] * nb[:, 1] - na[:, 1] * nb[:, 0]
        ll = (a >= 0) & (b >= 0) & (np.abs(det) > 1e-12)
        px = np.where(ll, (ba * nb[:, 1] - bb * na[:, 1]) / det, px)
        py = np.where(ll, (na[:, 0] * bb - nb[:, 0] * ba) / det, py)
        for line_n, line_b, sel, sign in ((na, ba, (a >= 0) & (b < 0), 1.0), (nb, bb, (a < 0) & (b >= 0), -1.0)):
            half = np.sqrt(np.maximum(disc * disc - line_b * line_b, 0.0))
            px = np.where(sel, line_n[:, 0] * line_b - sign * half * line_n[:, 1], px)
            py = np.where(sel, line_n[:, 1] * line_b + sign * half * line_n[:, 0], py)
    return (rows, cols, np.mod(np.arctan2(py, px), _TWO_PI), np.hypot(px, py))


def grid_eval4(P, corners, base, gx, gy, gi, gj, nx, ny, h, want_grad):
    i, j, s, t, inside = _grid_local(P, gx, gy, gi, gj, nx, ny, h)
    kc = i * (ny - 1)
    kc += j
    kc += base
    if kc.ndim != 1:
        kc, s, t, inside = (kc.ravel(), s.ravel(), t.ravel(), inside.ravel())
    n = kc.shape[0]
    C = corners.take(kc, axis=0)
    s *= h
    t *= h
    ab = s + t
    amb = s - t
    C[:, 0] += ab
    C[:, 1] += h - amb
    C[:, 2] += h + amb
    ab -= 2.0 * h
    C[:, 3] -= ab
    k = C.argmin(axis=1)
    f = C[np.arange(n), k]
    f[~inside] = np.inf
    if not want_grad:
        return (f, None)
    g = _CORNER_GRAD.take(k, axis=0)
    g[~np.isfinite(f)] = np.nan
    return (f, g)
