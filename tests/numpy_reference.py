"""The numpy formulations that ``voroflock_env._kernels`` replaced, kept as the oracle of
tests/test_kernels.py (the compiled kernels must equal them bit for bit).

These are the pre-kernel bodies of ``geometry.halfplane_extent``, ``grid_ray_cast``,
``drop_collinear_vertices``, ``fan_centroid`` and ``controller._crossings`` (main at 2c1b377),
the 4-connectivity branch of ``navigation._grid_eval``, and ``NavigationFunction._block_parts``
and ``_bfs4`` (main at a134896; ``self`` renamed ``nav``), ``WaypointTracker.__call__`` and the
force part of ``CarWorld._substep`` (main at a134896), and the STRtree candidate query of
``SegmentRayCaster.cast`` / ``cast_each`` (main at 906415f, as :func:`tree_cast` /
:func:`tree_cast_each`), and the planner's candidate generation ``car_planner._generate`` with its closed
forms, ``_sample`` with ``_segments``, ``_check_points`` and ``_durations`` (main at 6170d52, as
:func:`generate_candidates`, :func:`sample_candidates`, :func:`check_points`, :func:`candidate_durations`),
unchanged but for their docstrings.  Not used by the package.
"""

import math

import numpy as np
import shapely
from pymunk.batch import BodyFields as _F

from voroflock_env.dynamics.car import ROLLING_V_EPS, STEER_RATE
from voroflock_env.dynamics.car_planner import (ARC, CURVATURE_FRACTIONS, REVERSE, REVERSE_LENGTHS, STRAIGHT_TURN,
                                                TURN_STRAIGHT, _EPS_S, _trap_time)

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


def block_parts(nav, blocked: np.ndarray, parts: list) -> None:
    if not parts:
        return
    h = nav.resolution
    h2 = 0.5 * h
    arr = np.asarray(parts, dtype=object)
    rings, ring_part = shapely.get_rings(arr, return_index=True)
    coords, ring_of_pt = shapely.get_coordinates(rings, return_index=True)
    same = ring_of_pt[:-1] == ring_of_pt[1:]
    a, c = coords[:-1][same], coords[1:][same]
    edge_part = ring_part[ring_of_pt[:-1][same]]
    off = np.array([[-h2, -h2], [h2, -h2], [h2, h2], [-h2, h2]])
    pts = np.concatenate([a[:, None, :] + off, c[:, None, :] + off], axis=1)  # (m, 8, 2)
    hulls = shapely.convex_hull(shapely.multipoints(pts))
    order = np.argsort(edge_part, kind="stable")
    splits = np.searchsorted(edge_part[order], np.arange(len(parts) + 1))
    x, y = nav.node_x, nav.node_y
    nx, ny = nav.shape
    for k, part in enumerate(parts):
        sums = hulls[order[splits[k]:splits[k + 1]]]
        msum = shapely.union_all(np.concatenate([[part], sums]))
        x0, y0, x1, y1 = msum.bounds
        i0 = max(int(np.searchsorted(x, x0, side="left")), 0)
        i1 = min(int(np.searchsorted(x, x1, side="right")), nx)
        j0 = max(int(np.searchsorted(y, y0, side="left")), 0)
        j1 = min(int(np.searchsorted(y, y1, side="right")), ny)
        if i0 >= i1 or j0 >= j1:
            continue
        sub = blocked[i0:i1, j0:j1]
        todo = ~sub
        if not todo.any():
            continue
        ii, jj = np.nonzero(todo)
        shapely.prepare(msum)
        hit = shapely.intersects_xy(msum, x[i0 + ii], y[j0 + jj])
        sub[ii[hit], jj[hit]] = True


def bfs4(nav, blocked: np.ndarray) -> np.ndarray:
    nx, ny = nav.shape
    S = ny + 2
    open_ = np.zeros((nx + 2, S), dtype=bool)
    open_[1:-1, 1:-1] = ~blocked
    open_ = open_.ravel()
    level = np.full(open_.size, -1, dtype=np.int64)
    start = (nav.goal_index[0] + 1) * S + nav.goal_index[1] + 1
    open_[start] = False
    level[start] = 0
    offs = np.array([1, -1, S, -S], dtype=np.intp)
    owner = np.empty(open_.size, dtype=np.intp)
    ar = np.arange(4 * 1024, dtype=np.intp)
    frontier = np.array([start], dtype=np.intp)
    k = 0
    while frontier.size:
        nb = (frontier[:, None] + offs).ravel()
        nb = nb[open_[nb]]
        if nb.size == 0:
            break
        if nb.size > ar.size:
            ar = np.arange(2 * nb.size, dtype=np.intp)
        idx = ar[:nb.size]
        owner[nb] = idx
        nb = nb[owner[nb] == idx]          # de-duplicate in O(n)
        open_[nb] = False
        k += 1
        level[nb] = k
        frontier = nb
    level = level.reshape(nx + 2, S)[1:-1, 1:-1]
    F = np.where(level >= 0, level * nav.resolution, np.inf)
    return F


def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def tracker_call(self, world):
    pos = np.asarray(world.positions, float)
    th = np.asarray(world.headings, float)
    v = np.asarray(world.speeds, float)
    delta_now = np.asarray(world.steering, float)
    prm = self.params
    rows = self._rows
    e = np.stack([np.cos(th), np.sin(th)], axis=1)
    rear = pos - self.b * e

    paths, arcs, tangents = self._paths, self._arcs, self._tangents
    # segment switching at cusps / end
    for _ in range(2):
        d_seg = self.sdir[rows, self.end]
        fwd = d_seg > 0
        which = fwd.astype(np.intp)
        which_col = which[:, None]
        p_tr = np.where(fwd[:, None], pos, rear)
        # projection in a window ahead of the current index, within the segment
        w = self.idx[:, None] + np.arange(self.window)[None, :]
        w = np.minimum(w, self.end[:, None])
        pw = paths[which_col, rows[:, None], w]
        dist = np.sum((pw - p_tr[:, None, :]) ** 2, axis=2)
        j = w[rows, np.argmin(dist, axis=1)]
        self.idx = np.maximum(self.idx, j)
        pj = paths[which, rows, self.idx]
        tj = tangents[which, rows, self.idx]
        s_proj = arcs[which, rows, self.idx] + d_seg * np.sum((p_tr - pj) * tj, axis=1)
        rem = arcs[which, rows, self.end] - s_proj
        stopped = np.abs(v) < self.stop_speed
        final = self.end >= self.last
        at_end = (np.abs(rem) < np.where(final, self.end_tol, self.cusp_tol)) & stopped & ~self.done
        if self._any_flow:
            flow_end = final & self.flowing
            at_end = np.where(flow_end, (rem < self.end_tol) & ~self.done, at_end)
        newly_done = at_end & final
        self.done |= newly_done
        switch = at_end & ~final
        if not switch.any():
            break
        self.start = np.where(switch, self.end, self.start)
        self.idx = np.where(switch, self.end, self.idx)
        self.end = np.where(switch, self.seg_end_of[rows, np.minimum(self.end + 1, self.last)], self.end)
        self.launched &= ~switch

    # lookahead point: at s_proj + ld on the tracked path, extended along the end tangent
    ld = _clip(0.07 + 0.05 * np.abs(v), *self.lookahead)
    s_target = s_proj + ld
    w = self.idx[:, None] + np.arange(self.la_window)[None, :]
    w = np.minimum(w, self.end[:, None])
    sw = arcs[which_col, rows[:, None], w]
    beyond = sw >= s_target[:, None]
    has = beyond.any(axis=1)
    k = np.argmax(beyond, axis=1)
    j1 = w[rows, k]
    j0 = np.maximum(j1 - 1, self.idx)
    s0, s1 = arcs[which, rows, j0], arcs[which, rows, j1]
    frac = np.where(s1 > s0, _clip((s_target - s0) / np.maximum(s1 - s0, 1e-12), 0.0, 1.0), 1.0)
    p0, p1 = paths[which, rows, j0], paths[which, rows, j1]
    look = p0 + frac[:, None] * (p1 - p0)
    endp = paths[which, rows, self.end]
    ext = endp + (d_seg * np.maximum(s_target - arcs[which, rows, self.end], 0.0))[:, None] \
        * tangents[which, rows, self.end]
    look = np.where(has[:, None], look, ext)

    rel = look - p_tr
    lx = rel[:, 0] * e[:, 0] + rel[:, 1] * e[:, 1]
    ly = -rel[:, 0] * e[:, 1] + rel[:, 1] * e[:, 0]
    d2 = lx * lx + ly * ly
    wb = prm.wheelbase
    den_f = np.maximum(d2 + wb * lx, 0.3 * d2)
    tan_f = 2.0 * wb * ly / np.maximum(den_f, 1e-9)
    tan_r = 2.0 * wb * ly / np.maximum(d2, 1e-9)
    delta = np.arctan(np.where(fwd, tan_f, tan_r))
    steer = _clip(delta / prm.max_steer, -1.0, 1.0)

    # speed reference on the current segment
    # (the remaining length one physics step ahead; on the braking branch a feedforward of the
    # planned deceleration, so the P term does not lag behind the curve)
    rem_ahead = rem - d_seg * v * prm.physics_dt
    v_stop = np.sqrt(2.0 * self.a_brake * np.abs(rem_ahead))
    if self._any_flow:
        ahead = np.maximum(rem_ahead, 0.0)
        v_stop = np.where(flow_end, np.sqrt(self.end_speed ** 2 + 2.0 * self.a_brake * ahead), v_stop)
        time_left = np.maximum(self.deadline - self.elapsed, prm.physics_dt)
        v_sched = np.maximum(self.cruise, ahead / time_left)
        v_mag = np.minimum(np.where(flow_end, np.minimum(v_sched, prm.max_speed), prm.max_speed), v_stop)
    else:
        v_mag = np.minimum(prm.max_speed, v_stop)
    # cornering: |v| ≤ sqrt(lateral_accel / κ_centre) over the samples up to the lookahead point
    kw = np.abs(self.plans.kappa[rows[:, None], w])
    kw = np.where(w <= j1[:, None], kw, 0.0).max(axis=1)
    kc = kw / np.sqrt(1.0 + (self.b * kw) ** 2)
    v_mag = np.minimum(v_mag, np.sqrt(self.lateral_accel / np.maximum(kc, 1e-9)))
    direction = np.where(flow_end, 1.0, np.sign(rem_ahead)) if self._any_flow else np.sign(rem_ahead)
    v_ref = d_seg * direction * v_mag
    braking = (v_stop <= v_mag) & (v_stop < prm.max_speed) & (v * v_ref > 0) & (np.abs(v) > self.stop_speed)
    if self._any_flow:
        braking &= ~flow_end | (v_stop < v_sched)
    ff = np.where(braking, -np.sign(v_ref) * self.a_brake * prm.mass / prm.engine_force, 0.0)
    thr = _clip(self.gain * (v_ref - v) + ff, -1.0, 1.0)
    # set the steering at standstill before driving off
    steer_err = np.abs(_clip(delta, -prm.max_steer, prm.max_steer) - delta_now)
    self.launched |= (steer_err < self.steer_tol) | ~stopped
    wait = ~self.launched
    hold = self.done | wait
    thr = np.where(hold, _clip(-self.gain * v, -1.0, 1.0), thr)
    steer = np.where(self.done, 0.0, steer)
    if self.shield_on:
        shield_brake(self, world, pos, e, v, delta_now, stopped, thr, steer)
    self.elapsed += prm.physics_dt
    return thr, steer


def _stop_arc_leaves(p, vel, yaw_rate, reach, step, centre, table):
    """The stopping arc along ``vel`` turning at the yaw rate, every ``step`` m, against the sector bounds."""
    m = len(table)
    sp = math.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
    if sp == 0.0:
        return False
    u = (vel[0] / sp, vel[1] / sp)
    k = yaw_rate / sp
    n_pts = max(int(math.ceil(reach / step)), 1)
    for q in range(1, n_pts + 1):
        s = reach * q / n_pts
        half = 0.5 * k * s
        chord = s if abs(half) < 1e-12 else math.sin(half) / (0.5 * k)
        ch, sh = math.cos(half), math.sin(half)
        rx = p[0] + chord * (u[0] * ch - u[1] * sh) - centre[0]
        ry = p[1] + chord * (u[1] * ch + u[0] * sh) - centre[1]
        dist = math.sqrt(rx * rx + ry * ry)
        if dist == 0.0:
            continue
        j = int(math.floor(math.atan2(ry, rx) * (m / (2.0 * math.pi)))) % m
        if not dist < table[j]:
            return True
    return False


def _sector_min(dx, dy, r, reach, table):
    """The least bound of the sectors within reach of the point, one more each side."""
    m = len(table)
    half = math.asin(reach / r)
    a0 = math.atan2(dy, dx)
    scale = m / (2.0 * math.pi)
    jlo = int(math.floor((a0 - half) * scale)) - 1
    jhi = min(int(math.floor((a0 + half) * scale)) + 1, jlo + m - 1)
    return min(table[j % m] for j in range(jlo, jhi + 1))


def shield_brake(self, world, pos, e, v, delta_now, stopped, thr, steer):
    """The tracker's safety shield (in place): halt a moving car whose stopping arc leaves W_i."""
    prm = self.params
    vel, yaw = self._motion(world, e[:, 0], e[:, 1], v, delta_now)
    for i in range(len(v)):
        if self.done[i]:
            continue
        if not self.halted[i] and not stopped[i]:
            sp = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
            reach = sp * sp / (2.0 * self.shield_decel) + self.shield_pad + self.shield_lag * sp
            dx, dy = pos[i, 0] - self.shield_centres[i, 0], pos[i, 1] - self.shield_centres[i, 1]
            r = math.sqrt(dx * dx + dy * dy)
            if r + reach < self.shield_inner[i] or (reach < r and r + reach < _sector_min(dx, dy, r, reach,
                                                                                      self.shield_table[i])):
                pass  # the arc is nearer the centre than every sector it can reach
            elif _stop_arc_leaves(pos[i], vel[i], yaw[i], reach, self.shield_arc_step,
                                self.shield_centres[i], self.shield_table[i]):
                self.halted[i] = True
        if self.halted[i]:
            if stopped[i]:
                self.done[i] = True
                thr[i] = min(max(-self.gain * v[i], -1.0), 1.0)
                steer[i] = 0.0
            else:
                if v[i] > self.shield_full_speed:
                    thr[i] = -1.0
                elif v[i] < -self.shield_full_speed:
                    thr[i] = 1.0
                else:
                    thr[i] = min(max(-self.gain * v[i], -1.0), 1.0)
                steer[i] = min(max(delta_now[i] / prm.max_steer, -1.0), 1.0)


def car_forces(self, thr: np.ndarray, delta_cmd: np.ndarray):
    prm = self.params
    dt = self.dt
    rec = self._records()
    col = self._col
    th = rec[:, col[_F.ANGLE]]
    cp = col[_F.VELOCITY]
    vx, vy = rec[:, cp], rec[:, cp + 1]
    w = rec[:, col[_F.ANGULAR_VELOCITY]]

    # 1. steering servo
    rate = STEER_RATE * dt
    delta = self._steer
    delta += _clip(delta_cmd - delta, -rate, rate)

    c, s = np.cos(th), np.sin(th)
    # 2. longitudinal force along the heading
    v_long = vx * c + vy * s
    f_long = thr * prm.engine_force - self._f_roll * _clip(v_long * (1.0 / ROLLING_V_EPS), -1.0, 1.0)
    v_pred = v_long + f_long * self._dv_step
    over = np.abs(v_pred) > prm.max_speed
    if over.any():
        f_gov = (_clip(v_pred, -prm.max_speed, prm.max_speed) - v_long) / self._dv_step
        f_long = np.where(over, _clip(f_gov, -self._f_long_max, self._f_long_max), f_long)

    # 3. lateral tyre forces; axle point velocities v + ω × (±a e)
    a = self._a
    aw = a * w
    # front axle point velocity: (vx - aw s, vy + aw c); rear: (vx + aw s, vy - aw c)
    cd, sd = np.cos(th + delta), np.sin(th + delta)
    # lateral axes: front n_f = (-sd, cd), rear n = (-s, c)
    slip_f = -(vx - aw * s) * sd + (vy + aw * c) * cd
    slip_r = -(vx + aw * s) * s + (vy - aw * c) * c
    k = -prm.cornering_stiffness
    ff = _clip(k * slip_f, -self._f_axle, self._f_axle)
    fr = _clip(k * slip_r, -self._f_axle, self._f_axle)

    # 4. net force and torque (r × F with r_f = a e, r_r = -a e; e × n_f = cos δ, e × n = 1)
    out = self._set_arr[: self.n] if self._rec_is_prefix else np.empty((self.n, 3))
    out[:, 0] = f_long * c - ff * sd - fr * s
    out[:, 1] = f_long * s + ff * cd + fr * c
    out[:, 2] = a * (ff * np.cos(delta) - fr)
    return out


def _tree(segments):
    return shapely.STRtree(shapely.linestrings(segments)) if len(segments) else None


def tree_cast(segments, origins, directions, max_range):
    from voroflock_env.geometry import _fan_cast

    tree = _tree(segments)
    n = len(origins)
    out = np.full((n, len(directions)), float(max_range))
    if tree is None or n == 0:
        return out
    pts, segs = tree.query(shapely.points(origins), predicate="dwithin", distance=max_range)
    if len(pts) == 0:
        return out
    return _fan_cast(out, origins, directions, max_range, pts, segments[segs])


def tree_cast_each(segments, origins, directions, lengths):
    from voroflock_env.geometry import _entering_hits

    tree = _tree(segments)
    n = len(origins)
    out = np.full(n, np.inf)
    if tree is None or n == 0:
        return out
    pts, segs = tree.query(shapely.points(origins), predicate="dwithin", distance=float(np.max(lengths, initial=0.0)))
    if len(pts) == 0:
        return out
    t = _entering_hits(segments[segs], origins[pts], directions[pts][:, None, :])[:, 0]
    t = np.where(t <= lengths[pts], t, np.inf)
    np.minimum.at(out, pts, t)
    return out


# ----------------------------------------------------------------------------- car planner candidates
# The planner's kernels call the C library's trigonometry (numba lowers math.* to it), and
# numpy's own differs in the last bit where numpy has SIMD versions (x86-64 with AVX-512): at a
# degenerate arc centre one bit flips a branch, so no tolerance can hold.  This oracle therefore
# computes with the C library's functions too, element by element, and the comparison is exact
# on every CPU.


def _libm(f, nin, finite_only=False):
    """numpy-style elementwise ``f`` (a ``math`` function) through the C library."""
    g = (lambda *a: f(*a) if math.isfinite(a[0]) else math.nan) if finite_only else f
    uf = np.frompyfunc(g, nin, 1)
    return lambda *a: np.asarray(uf(*(np.asarray(x, dtype=float) for x in a)), dtype=float)


_sin = _libm(math.sin, 1, finite_only=True)
_cos = _libm(math.cos, 1, finite_only=True)
_atan = _libm(math.atan, 1)
_atan2 = _libm(math.atan2, 2)


def _advance_libm(x, y, th, k, s):
    """car_planner._advance with the C library's sin and cos (np.sinc's rule: sin(πx)/(πx), eps at 0)."""
    dth = k * s
    half = 0.5 * dth
    px = np.pi * (half / np.pi)
    px = np.where(px == 0.0, np.pi * 1.0e-20, px)
    chord = s * (_sin(px) / px)
    return x + chord * _cos(th + half), y + chord * _sin(th + half), th + dth

_TWO_PI = 2.0 * np.pi


def _signed_turn(delta, k, direction):
    """Rotation (rad) that moves a rigid car by the angle ``delta`` (any branch) on a circle of
    curvature ``k`` in ``direction`` (+1 forward, −1 reverse): its sign is ``direction·sign(k)``."""
    sig = direction * np.sign(k)
    return sig * np.mod(sig * delta, _TWO_PI)


# closed forms of the planner's candidates
# All in the local frame of the rear axle (origin, heading +x); the centre starts at (b, 0);
# (X, Y) is the target of the centre.  Each returns (k, s) arrays of its primitives and a
# validity mask (curvature limits are checked later).


def _arc(X, Y, b, direction):
    """Single arc (rear curvature k, rear length s) moving the centre from (b, 0) to (X, Y)."""
    den = X * X + Y * Y - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(den != 0.0, 2.0 * Y / den, np.inf)
        straight = np.abs(k) < 1e-9
        R = np.where(straight | ~np.isfinite(k), 1.0, 1.0 / k)
        # start and end vectors from the circle's middle (0, R)
        ax, ay = b, -R
        bx, by = X, Y - R
        delta = _atan2(ax * by - ay * bx, ax * bx + ay * by)
        s_arc = _signed_turn(delta, k, direction) / np.where(straight, 1.0, k)
    s = np.where(straight, X - b, s_arc)
    k = np.where(straight, 0.0, k)
    ok = np.isfinite(k) & (s * direction >= 0.0) & np.isfinite(s)
    return k, s, ok


def _cs(X, Y, b, k, direction):
    """Arc of curvature k, then straight (same direction): the rear axle leaves its circle on the
    tangent that passes through the target, which the centre then reaches driving straight."""
    R = 1.0 / k
    t2 = X * X + (Y - R) ** 2 - R * R
    ok = t2 >= 0.0
    d = direction * np.sqrt(np.maximum(t2, 0.0))
    th1 = _atan2(Y - R, X) - _atan2(-R, d)
    s1 = _signed_turn(th1, k, direction) / k
    s2 = d - b
    ok &= s2 * direction >= 0.0
    return s1, s2, ok


def _sc(X, Y, b, k, root, direction=1.0):
    """Straight, then an arc of curvature k, both in ``direction`` (``root`` ±1 picks the solution)."""
    R = 1.0 / k
    q = 2.0 * Y * R - Y * Y + b * b
    ok = q >= 0.0
    xr = root * np.sqrt(np.maximum(q, 0.0))
    s1 = X - xr
    ok &= s1 * direction >= 0.0
    delta = _atan2(b * (Y - R) + R * xr, b * xr - R * (Y - R))
    s2 = _signed_turn(delta, k, direction) / k
    return s1, s2, ok


def generate_candidates(start, target_c, b, klim, forward_only: bool = False):
    """car_planner._generate in numpy (the oracle of _car_kernels.generate_candidates): all candidates of all cars.  ``start`` (N, 3) rear pose after braking; ``target_c`` (N, 2).
    ``forward_only``: the forward kinds alone (a moving car's launch candidates)."""
    n = len(start)
    cars = np.arange(n)
    blocks = []  # (car, kind, [(k, s) x3], ok)

    def local(pose, tgt):
        dx, dy = tgt[:, 0] - pose[:, 0], tgt[:, 1] - pose[:, 1]
        c, s = _cos(pose[:, 2]), _sin(pose[:, 2])
        return c * dx + s * dy, -s * dx + c * dy

    def forward_set(pose, tgt, car_idx, prefix, kind_override=None):
        X, Y = local(pose, tgt)
        out = []
        k, s, ok = _arc(X, Y, b, 1.0)
        out.append((ARC, [prefix[0], (k, s)], ok))
        for frac in CURVATURE_FRACTIONS:
            for sign in (1.0, -1.0):
                kk = np.full(len(X), sign * frac * klim)
                s1, s2, ok = _cs(X, Y, b, kk, 1.0)
                out.append((TURN_STRAIGHT, [prefix[0], (kk, s1), (0.0 * kk, s2)], ok))
                for root in (1.0, -1.0):
                    s1, s2, ok = _sc(X, Y, b, kk, root)
                    out.append((STRAIGHT_TURN, [prefix[0], (0.0 * kk, s1), (kk, s2)], ok))
        for kind, prims, ok in out:
            blocks.append((car_idx, kind if kind_override is None else kind_override, prims, ok))

    zero = np.zeros(n)
    forward_set(start, target_c, cars, [(zero, zero)])
    if forward_only:
        return _pack_candidates(blocks, n)
    # reverse-only: single reverse arc and reverse CS
    X, Y = local(start, target_c)
    k, s, ok = _arc(X, Y, b, -1.0)
    blocks.append((cars, REVERSE, [(k, s)], ok))
    for frac in CURVATURE_FRACTIONS:
        for sign in (1.0, -1.0):
            kk = np.full(n, sign * frac * klim)
            s1, s2, ok = _cs(X, Y, b, kk, -1.0)
            blocks.append((cars, REVERSE, [(kk, s1), (0.0 * kk, s2)], ok))
            for root in (1.0, -1.0):
                s1, s2, ok = _sc(X, Y, b, kk, root, -1.0)
                blocks.append((cars, REVERSE, [(0.0 * kk, s1), (kk, s2)], ok))
    # reverse first, then forward
    for kr in (klim, 0.0, -klim):
        for length in REVERSE_LENGTHS:
            kk = np.full(n, kr)
            ss = np.full(n, -length)
            x2, y2, th2 = _advance_libm(start[:, 0], start[:, 1], start[:, 2], kk, ss)
            pose2 = np.stack([x2, y2, th2], axis=1)
            forward_set(pose2, target_c, cars, [(kk, ss)], kind_override=REVERSE)
    return _pack_candidates(blocks, n)


def _pack_candidates(blocks, n):
    """Candidate blocks of n cars each as one :class:`_Candidates`."""
    # slot 0 is the braking prefix (filled by the caller), slots 1..3 the manoeuvre
    M = len(blocks) * n
    car = np.empty(M, dtype=np.intp)
    kind = np.empty(M, dtype=np.intp)
    K = np.zeros((M, 4))
    S = np.zeros((M, 4))
    okall = np.empty(M, dtype=bool)
    for bi, (cidx, kd, prims, ok) in enumerate(blocks):
        sl = slice(bi * n, (bi + 1) * n)
        car[sl] = cidx
        kind[sl] = kd
        okall[sl] = ok
        for j, (k, s) in enumerate(prims):
            K[sl, 1 + j] = k
            S[sl, 1 + j] = s
    # forward-only blocks carry a zero-length slot 1 (their "prefix"): harmless, it has no samples
    return car, kind, K, S, okall


def _segments(S, brake):
    """Direction-segment index of every primitive slot (M, 4): a new segment starts at a moving
    slot whose direction differs from the previous moving slot's, or right after the brake slot."""
    M = len(S)
    seg = np.zeros((M, 4), dtype=np.intp)
    cur = np.full(M, -1, dtype=np.intp)
    last_dir = np.zeros(M)
    after_brake = np.zeros(M, dtype=bool)
    for j in range(4):
        moving = np.abs(S[:, j]) > _EPS_S
        d = np.sign(S[:, j])
        new = moving & ((d != last_dir) | after_brake)
        cur = cur + new
        seg[:, j] = np.maximum(cur, 0)
        last_dir = np.where(moving, d, last_dir)
        after_brake = np.where(moving, (j == 0) & brake, after_brake)
    return seg


def sample_candidates(start0, K, S, b, spacing, brake):
    """Dense samples of candidates (nc rows).

    ``start0`` (nc, 3) rear pose at slot 0; K, S (nc, 4).  Returns a dict of padded arrays:
    ``centre (nc, P, 2)``, ``heading``, ``kappa``, ``dir``, ``seg`` (nc, P), ``n`` (nc,).
    Padding repeats the last sample.
    """
    nc = len(K)
    stretch = np.sqrt(1.0 + (b * K) ** 2)
    cnt = np.where(np.abs(S) > _EPS_S, np.maximum(np.ceil(np.abs(S) * stretch / spacing), 1), 0).astype(np.intp)
    n = 1 + cnt.sum(axis=1)
    P = int(n.max()) if nc else 1
    # start pose of every slot
    poses = np.empty((nc, 4, 3))
    x, y, th = start0[:, 0], start0[:, 1], start0[:, 2]
    for j in range(4):
        poses[:, j] = np.stack([x, y, th], axis=1)
        x, y, th = _advance_libm(x, y, th, K[:, j], S[:, j])
    seg = _segments(S, brake)
    offs = 1 + np.concatenate([np.zeros((nc, 1), np.intp), np.cumsum(cnt, axis=1)[:, :-1]], axis=1)
    flat_cnt = cnt.ravel()
    pair = np.repeat(np.arange(nc * 4), flat_cnt)
    first = np.repeat(np.cumsum(flat_cnt) - flat_cnt, flat_cnt)
    i_local = np.arange(len(pair)) - first + 1  # 1..cnt
    row, slot = pair // 4, pair % 4
    u = S[row, slot] * i_local / cnt[row, slot]
    ps = poses[row, slot]
    sx, sy, sth = _advance_libm(ps[:, 0], ps[:, 1], ps[:, 2], K[row, slot], u)
    col = offs[row, slot] + i_local - 1

    rear = np.empty((nc, P, 3))
    kappa = np.empty((nc, P))
    dirs = np.empty((nc, P), dtype=np.int8)
    segs = np.empty((nc, P), dtype=np.intp)
    rear[:, 0] = start0
    # first moving slot gives the attributes of sample 0
    moving = np.abs(S) > _EPS_S
    j0 = np.where(moving.any(axis=1), np.argmax(moving, axis=1), 0)
    r = np.arange(nc)
    kappa[:, 0] = K[r, j0]
    dirs[:, 0] = np.where(moving.any(axis=1), np.sign(S[r, j0]), 1).astype(np.int8)
    segs[:, 0] = seg[r, j0]
    rear[row, col] = np.stack([sx, sy, sth], axis=1)
    kappa[row, col] = K[row, slot]
    dirs[row, col] = np.sign(S[row, slot]).astype(np.int8)
    segs[row, col] = seg[row, slot]
    # pad with the last sample
    idx = np.minimum(np.arange(P)[None, :], (n - 1)[:, None])
    rear = np.take_along_axis(rear, idx[..., None], axis=1)
    kappa = np.take_along_axis(kappa, idx, axis=1)
    dirs = np.take_along_axis(dirs, idx, axis=1)
    segs = np.take_along_axis(segs, idx, axis=1)
    th = rear[..., 2]
    centre = rear[..., :2] + b * np.stack([_cos(th), _sin(th)], axis=-1)
    return dict(centre=centre, heading=th, kappa=kappa, dir=dirs, seg=segs, n=n)


def check_points(smp, b, margin, margin_ramp):
    """Points to test for each sampled candidate (nc, Q, 2) and the mask of those that count."""
    centre, th, kappa, n = smp["centre"], smp["heading"], smp["kappa"], smp["n"]
    nc, P = th.shape
    valid = np.arange(P)[None, :] < n[:, None]
    valid[:, 0] = False  # the car is where it is
    if margin <= 0:
        return centre, valid
    step = np.linalg.norm(np.diff(centre, axis=1), axis=2)
    s = np.concatenate([np.zeros((nc, 1)), np.cumsum(step, axis=1)], axis=1)
    m = margin * np.clip(s / margin_ramp, 0.0, 1.0) if margin_ramp > 0 else np.full_like(s, margin)
    phi = th + _atan(b * kappa)  # direction of the centre's velocity (up to sign)
    tang = np.stack([_cos(phi), _sin(phi)], axis=-1)
    nrm = np.stack([-tang[..., 1], tang[..., 0]], axis=-1)
    left = centre + m[..., None] * nrm
    right = centre - m[..., None] * nrm
    # segment ends: last sample of each segment (≤ 4 per candidate)
    seg = smp["seg"]
    is_end = np.zeros((nc, P), dtype=bool)
    is_end[:, :-1] = seg[:, 1:] != seg[:, :-1]
    is_end[np.arange(nc), n - 1] = True
    is_end &= valid
    order = np.argsort(~is_end, axis=1, kind="stable")[:, :4]
    end_ok = np.take_along_axis(is_end, order, axis=1)
    ec = np.take_along_axis(centre, order[..., None], axis=1)
    et = np.take_along_axis(tang, order[..., None], axis=1)
    em = np.take_along_axis(m, order, axis=1)[..., None]
    pts = np.concatenate([centre, left, right, ec + em * et, ec - em * et], axis=1)
    mask = np.concatenate([valid, valid, valid, end_ok, end_ok], axis=1)
    return pts, mask


def candidate_durations(c, v0, steer0, params, a):
    """Planned travel time (s), its motion part (without the servo time) and the centre path
    length (m) of every candidate."""
    b = 0.5 * params.wheelbase
    vmax = params.max_speed
    wb = params.wheelbase
    M = len(c.car)
    v = v0[c.car]
    t = np.abs(v) / a  # braking prefix
    t_servo = np.zeros(M)
    brake = np.abs(c.S[:, 0]) > _EPS_S
    prev_delta = np.where(brake, 0.0, steer0[c.car])
    seg_len = np.zeros(M)
    last_dir = np.zeros(M)
    total = np.abs(c.S[:, 0])
    for j in range(1, 4):
        sj = c.S[:, j]
        moving = np.abs(sj) > _EPS_S
        d = np.sign(sj)
        new = moving & (d != last_dir)  # the first moving slot always starts a segment
        t = t + np.where(new & (seg_len > 0), _trap_time(seg_len, a, vmax), 0.0)
        seg_len = np.where(new, 0.0, seg_len)
        delta = _atan(wb * c.K[:, j])
        t_servo = t_servo + np.where(new, np.abs(delta - prev_delta) / STEER_RATE, 0.0)
        prev_delta = np.where(moving, delta, prev_delta)
        last_dir = np.where(moving, d, last_dir)
        lj = np.abs(sj) * np.sqrt(1.0 + (b * c.K[:, j]) ** 2)
        seg_len = seg_len + np.where(moving, lj, 0.0)
        total = total + np.where(moving, lj, 0.0)
    t = t + np.where(seg_len > 0, _trap_time(seg_len, a, vmax), 0.0)
    return t + t_servo, t, total
