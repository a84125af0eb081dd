"""Problem (3) off the fast path: the candidates on rays, their bisection and the feasible
pattern search (numpy, and compiled for 4-connectivity grids), and the safety filter's
projection onto W_i ∩ B_{u_max}(p_i) (:func:`nearest_safe_points`)."""

from __future__ import annotations

import math

import numpy as np

from .._lazy import controller_kernels as _kernels
from .cell import SafeSets, _in_contact, ray_extent
from .params import ControllerParams
from .terrain import Terrain

__all__ = ["nearest_safe_points"]

_TWO_PI = 2.0 * math.pi


def _usable(extent, params):
    """Largest usable step along rays of length ``extent``: inside W_i by the safety margin."""
    return np.minimum(extent * (1.0 - 1e-9) - params.safety_margin, params.u_max)


_UNIFORM = np.arange(1, 17) / 16.0
_LONG_LADDER = np.concatenate([_UNIFORM, 2.0 ** -np.arange(5, 41)])  # down to ~1e-12 of the length
_BISECTIONS = 24
_PATTERN_ITERATIONS = 14
_PATTERN = np.stack([np.cos(np.arange(8) * (_TWO_PI / 8)), np.sin(np.arange(8) * (_TWO_PI / 8))], axis=1)
_NO_COLUMNS = np.zeros(0, dtype=np.intp)  # pattern_search: every row reads every half-plane


def _solve_slow(rows, safe, centroid, f_limit, nav, params):
    """The point of W_i ∩ B_{u_max}(p_i) with f < f_limit nearest to ``centroid[rows]``, by
    candidates on rays and a feasible pattern search (problem (3) when the fast path failed,
    and the safety filter's projection).  Returns (points, feasible)."""
    nav = Terrain(nav, safe.maps)
    p = safe.positions[rows]
    c_rel = centroid[rows] - p
    n = len(rows)
    _, grad = nav.value_and_gradient(p, rows)
    gnorm = np.linalg.norm(grad, axis=1, keepdims=True)
    descent = np.where(gnorm > 0, -grad / np.where(gnorm > 0, gnorm, 1.0), [1.0, 0.0])
    cnorm = np.linalg.norm(c_rel, axis=1, keepdims=True)
    towards_c = np.where(cnorm > 0, c_rel / np.where(cnorm > 0, cnorm, 1.0), descent)
    axes = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    extra_dirs = np.concatenate(
        [descent[:, None], towards_c[:, None], np.broadcast_to(axes, (n, 4, 2))], axis=1
    )
    extra_ext = ray_extent(safe, rows, extra_dirs, nav, params)
    c_abs = centroid[rows]

    def feasible_at(dirs, ts):
        pts = p[:, None, None, :] + ts[..., None] * dirs[:, :, None, :]
        fv = nav.value(pts, rows)
        return pts, (ts > 0) & (fv < f_limit[:, None, None])

    tables = nav.grid_tables(rows)

    def candidates_on_rays(dirs, ext, fractions):
        """Per ray, the feasible sample closest to C's projection: (t_best, proj, found)."""
        if tables is not None:  # compiled: the same samples, checks and choice, one pass
            return _kernels.ray_samples(p, dirs, ext, np.einsum("njc,nc->nj", dirs, c_rel), fractions,
                                        f_limit, params.safety_margin, params.u_max, *tables)
        t_cap = np.maximum(_usable(ext, params), 0.0)  # (n, J)
        proj = np.clip(np.einsum("njc,nc->nj", dirs, c_rel), 0.0, t_cap)
        ts = np.concatenate([proj[..., None], t_cap[..., None] * fractions], axis=2)
        _, ok = feasible_at(dirs, ts)
        gap = np.where(ok, np.abs(ts - proj[..., None]), np.inf)
        pick = np.argmin(gap, axis=2)
        t_best = np.take_along_axis(ts, pick[..., None], axis=2)[..., 0]
        found = np.isfinite(np.take_along_axis(gap, pick[..., None], axis=2)[..., 0])
        return t_best, proj, found

    # W_i's own rays sampled uniformly; the descent and axis rays also with a geometric ladder,
    # so that a descent step is found however short it must be (f falls at rate >= 1 along an
    # axis direction).
    dirs = np.concatenate([safe.directions[rows], extra_dirs], axis=1)
    ta, pa, fa = candidates_on_rays(safe.directions[rows], safe.extent[rows], _UNIFORM)
    tb, pb, fb = candidates_on_rays(extra_dirs, extra_ext, _LONG_LADDER)
    t_best, proj, found = (np.concatenate(pair, axis=1) for pair in ((ta, tb), (pa, pb), (fa, fb)))

    def point_and_d2(origin, t, direction, target):
        """origin + t·direction and its squared distance to target (arrays broadcast)."""
        q_ = origin + t[..., None] * direction
        return q_, np.sum((q_ - target) ** 2, axis=-1)

    # Each ray's point is then bisected from its feasible sample (lo) towards the projection
    # (hi), lo staying feasible.  Only rays that can still win are bisected: a ray's final
    # distance to C is at least its projection's (LB) and at most its sample's (UB), so a ray
    # whose LB exceeds the row's smallest UB (with a margin far above rounding) cannot be the
    # nearest; skipping it leaves the chosen point the same, bit for bit, at a fraction of the
    # cost (the bisection evaluated f on every ray of every row 24 times).
    _, ub = point_and_d2(p[:, None, :], t_best, dirs, c_abs[:, None, :])
    ub = np.where(found, ub, np.inf)
    _, lb = point_and_d2(p[:, None, :], proj, dirs, c_abs[:, None, :])
    row_best = ub.min(axis=1, initial=np.inf)
    live_r, live_j = np.nonzero(found & ~(lb > row_best[:, None] + 1e-12 * (1.0 + row_best[:, None])))
    lo = t_best[live_r, live_j]
    hi = proj[live_r, live_j]
    live_dirs = dirs[live_r, live_j]
    live_p = p[live_r]
    live_lim = f_limit[live_r]
    if tables is not None:  # compiled: the same bisection, f inline
        lo = _kernels.ray_bisect(live_p, live_dirs, lo, hi, live_lim, tables[0][live_r], _BISECTIONS, *tables[1:])
    else:
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ok_mid = (mid > 0) & (nav.value(live_p + mid[:, None] * live_dirs, rows[live_r]) < live_lim)
            lo = np.where(ok_mid, mid, lo)
            hi = np.where(ok_mid, hi, mid)
    live_pts, live_d2 = point_and_d2(live_p, lo, live_dirs, c_abs[live_r])
    dist2 = np.full(found.shape, np.inf)
    dist2[live_r, live_j] = live_d2
    pts = np.zeros(found.shape + (2,))
    pts[live_r, live_j] = live_pts
    best = np.argmin(dist2, axis=1)
    feasible = np.isfinite(dist2[np.arange(n), best])
    q = pts[np.arange(n), best]
    q = np.where(feasible[:, None], q, p)
    best_d2 = np.where(feasible, dist2[np.arange(n), best], np.inf)
    # Feasible pattern search: accept only exactly checked improvements, halve on failure.
    if feasible.any():
        sub = np.flatnonzero(feasible)
        search = _pattern_search if tables is None else _pattern_search_compiled
        q[sub] = search(rows[sub], q[sub], best_d2[sub], c_abs[sub], f_limit[sub], safe, nav, params)
    return q, feasible


def _pattern_search(vehicles, q, d2, target, f_limit, safe, nav, params):
    """The feasible pattern search of :func:`_solve_slow` for the vehicles ``vehicles`` (s,):
    from points ``q`` (s, 2) at squared distance ``d2`` (s,) of ``target`` (s, 2), try the 8
    pattern moves of the current step and one towards the target; take the trial nearest the
    target among those in W_i (exact extent, usable by the margin) with f < ``f_limit`` when
    it is nearer than the current point, else halve the step.  Returns the points (s, 2).
    numpy; :func:`_pattern_search_compiled` is the same arithmetic in one compiled pass (the
    4-connectivity grids'), and tests check that they agree bit for bit."""
    p = safe.positions[vehicles]
    step = np.full(len(vehicles), params.u_max / 8.0)
    every = np.arange(len(vehicles))
    for _ in range(_PATTERN_ITERATIONS):
        to_c = target - q
        nc = np.linalg.norm(to_c, axis=1, keepdims=True)
        toward = np.where(nc > 0, to_c / np.where(nc > 0, nc, 1.0), 0.0)
        moves = np.concatenate(
            [_PATTERN[None] * step[:, None, None], (toward * np.minimum(step[:, None], nc))[:, None]],
            axis=1,
        )
        trial = q[:, None, :] + moves  # (s, 9, 2)
        rel = trial - p[:, None, :]
        dist = np.linalg.norm(rel, axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            tdir = np.where(dist[..., None] > 0, rel / dist[..., None], [1.0, 0.0])
        t_ext = ray_extent(safe, vehicles, tdir, nav, params)
        inside = (dist > 0) & (dist <= _usable(t_ext, params))
        fv_t = nav.value(trial, vehicles)
        good = inside & (fv_t < f_limit[:, None])
        d2_t = np.where(good, np.sum((trial - target[:, None, :]) ** 2, axis=2), np.inf)
        j = np.argmin(d2_t, axis=1)
        cand = d2_t[every, j]
        better = cand < d2
        q = np.where(better[:, None], trial[every, j], q)
        d2 = np.where(better, cand, d2)
        step = np.where(better, step, step * 0.5)
    return q


def _pattern_search_compiled(vehicles, q, d2, target, f_limit, safe, nav, params):
    """:func:`_pattern_search` by :func:`voroflock_env._kernels.pattern_search` (4-connectivity)."""
    nav = Terrain(nav, safe.maps)
    columns = _NO_COLUMNS if safe.columns is None else np.ascontiguousarray(safe.columns[vehicles], dtype=np.intp)
    slots, *tables = nav.grid_tables(vehicles)
    return _kernels.pattern_search(
        np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(d2, dtype=float),
        np.ascontiguousarray(safe.positions[vehicles]), np.ascontiguousarray(target, dtype=float),
        np.ascontiguousarray(f_limit, dtype=float), params.u_max / 8.0, _PATTERN_ITERATIONS, _PATTERN,
        np.ascontiguousarray(safe.normals[vehicles], dtype=float), np.ascontiguousarray(safe.offsets[vehicles], dtype=float),
        columns, float(params.disc_radius), float(params.safety_margin), float(params.u_max),
        np.ascontiguousarray(safe.visible_limited[vehicles]), _in_contact(safe.offsets[vehicles]),
        *nav.walk_tables(vehicles), slots, *tables)


def _accept_or_solve(safe, accepted, points, targets, f_limit, nav, params):
    """``points`` where ``accepted``; elsewhere the solver's point of W_i ∩ B_{u_max}(p_i) with
    f < f_limit nearest to ``targets`` (p_i when none).  Returns (points (N, 2), feasible (N,))."""
    out = np.where(accepted[:, None], points, safe.positions)
    feasible = accepted.copy()
    rows = np.flatnonzero(~accepted)
    if rows.size:
        out[rows], feasible[rows] = _solve_slow(rows, safe, targets, f_limit[rows], nav, params)
    return out, feasible


def nearest_safe_points(safe: SafeSets, proposals, nav, params: ControllerParams, *, descent: bool = False):
    """Project proposed next positions onto each vehicle's W_i ∩ B_{u_max}(p_i).

    The safety filter's core: a proposal that is already in W_i ∩ B_{u_max}(p_i) (and, with
    ``descent``, satisfies f(q) < f(p_i) − ε) is returned unchanged, bit for bit; otherwise the
    nearest such point found by the solver of problem (3), or p_i itself when none exists
    (only possible with ``descent``).

    Parameters
    ----------
    safe : SafeSets
        From :func:`compute_safe_sets` at the current positions.
    proposals : (N, 2) float array
        Proposed next positions (m).
    descent : bool
        Also enforce the descent constraint of eq. (3).

    Returns
    -------
    points : (N, 2) float array
    changed : (N,) bool array
    feasible : (N,) bool array
        False where no point satisfied the constraints (the vehicle stands still).
    """
    nav = Terrain(nav, safe.maps)
    p = safe.positions
    q = np.asarray(proposals, dtype=float)
    n = len(p)
    rel = q - p
    dist = np.linalg.norm(rel, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dirs = np.where(dist[:, None] > 0, rel / dist[:, None], [1.0, 0.0])
    ext = ray_extent(safe, np.arange(n), dirs[:, None, :], nav, params)[:, 0]
    f_limit = nav.value(p) - params.epsilon if descent else np.full(n, np.inf)
    # Accept with half the controller's margin: a controller step, rounded through an action
    # (next - p) / u_max and back, must pass unchanged, and is still inside W_i by margin / 2.
    accept = np.minimum(ext * (1.0 - 1e-9) - 0.5 * params.safety_margin, params.u_max * (1.0 + 1e-12))
    ok = (dist == 0) | (dist <= accept)
    if descent:
        ok &= (dist > 0) & (nav.value(q) < f_limit)
    out, feasible = _accept_or_solve(safe, ok, q, q, f_limit, nav, params)
    return out, ~ok, feasible
