"""The car-aware high-level step: the paper's p_i(k+1), chosen among the points a car can reach.

The paper's step (problem (3)) picks the point of ``W_i ∩ B_{u_max}(p_i)`` nearest the centroid
with ``f < f(p_i) − ε``, blind to the car's heading.  A target beside or behind a car may have no
manoeuvre that keeps the car inside W_i and fits the control period; the car then brakes, and a
target it does reach is reached within the tracking error only, so f can rise by that error.

:func:`car_aware_targets` keeps problem (3)'s objective and constraints but adds the car's:

1. candidates: the paper's point first, then a polar grid of ``W_i ∩ B_{u_max}(p_i)``
   (``directions`` angles from the direction of the step target, ``radii`` fractions of the
   usable extent along each, exact along the ray: :func:`~voroflock_env.controller.ray_extent`);
2. progress measured at the point the car will reach: candidates with
   ``f(q) + δ·|∇f(q)| < f(p_i) − ε`` come first, δ the tracker's tolerance (the distance from q
   within which the tracker stops), so f falls by ε wherever in that disc the car stops (f is a
   geodesic distance: 1-Lipschitz away from the grid's corners, where |∇f| bounds it locally);
   then, only where none of those is reachable, candidates with ``f(q) < f(p_i) − ε`` (problem
   (3)'s own constraint, which holds at the reached point up to the tracking error) — without
   them a crowd whose every descent is shorter than δ stands still for ever;
3. reachability: each candidate, nearest the step target first, is given to the env's own planner
   (:func:`~voroflock_env.dynamics.car_planner.plan_manoeuvres`, the same W_i oracle, margin and
   period as the env's waypoint step), a few per car per round, batched over cars; the first
   candidate with a feasible manoeuvre is the car's target;
4. none: the car's own position (the env's planner stays: the car brakes inside W_i);
4b. holding (``hold``, with ``yield_gap`` > 0; in the ``voronoi:car-queue`` preset): a car does not
   close in on a *stuck* downhill neighbour (one left with no target by 1–4) within
   ``2r + 2·yield_gap``: its candidates that shrink the distance to one are dropped and it is
   planned again; with none left it is stuck too, so the hold spreads back along a queue.
   Without it, the car behind a yielding one takes the room it has just made (the yielding
   car, no longer stuck, then moves back: the pair shuttles) and a crowd packed at a narrow
   mouth never loosens; with it, the room made stays made (docs/results/cars.md);
5. yielding (``yield_gap`` > 0, the ``voronoi:car-yield`` preset; off by default): a car left
   with no target in 1–4 whose *downhill* neighbours (``f(p_j) < f(p_i)``) lie within
   ``2r + 2·yield_gap`` of it makes room for them instead: its target is the reachable point
   of the polar grid that moves it away from every such neighbour (its distance to each grows
   by more than 1 cm), ranked by ``f(q) − f(p_i) − gain`` (little climb, much room first; gain
   the smallest growth), planned like the others.  At a narrow mouth a jam is mutual — each
   car's descent is blocked by the car ahead, whose own W_i is a few centimetres deep — and
   the car ahead only gets room when the ones behind give it: yielding breaks that (measured
   in docs/results/cars.md).  The cost: f rises at the yielding cars, by at most u_max·√2 a period
   (problem (3)'s descent is given up there, never W_i: a reachable point of W_i is safe).
6. turning (``turn``; in the ``voronoi:car-queue`` preset): a car that has not yielded and cannot
   reach any of W_i's descent points (not a held one: the leader of a jam, facing along the wall
   beside a mouth) turns towards them instead: every point of its polar grid is planned, and the target
   is the one whose planned end heading points most nearly down −∇f there, less
   :data:`TURN_CLIMB_COST` per metre of f climbed, if it aligns the car better than now by at
   least :data:`TURN_MIN_GAIN` (the cosine).  Typically a reverse that swings the nose round; the
   next period's descent is then within reach.  Like yielding it gives up problem (3)'s descent
   for that period, never W_i.

Because the env plans the same target with the same planner and inputs, the manoeuvre it drives
is the one found feasible here.  Pure arrays: no env, no pymunk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controller import ControllerParams, Terrain, _usable, ray_extent
from .car_params import CarParams
from .car_planner import STAY_RADIUS, plan_manoeuvres

__all__ = ["CarTargets", "car_aware_targets", "first_reachable", "reachable_points", "TRACKING_TOLERANCE"]

#: δ (m): the tracker stops within this distance of its target
#: (:class:`~voroflock_env.dynamics.car_tracker.WaypointTracker`'s ``tolerance``).
TRACKING_TOLERANCE = 0.03


@dataclass(frozen=True)
class CarTargets:
    """Result of :func:`car_aware_targets` for N cars.

    Attributes
    ----------
    targets : (N, 2) float
        p_i(k+1) (m): the chosen reachable point, or p_i where none exists.
    reachable : (N,) bool
        A candidate with a feasible manoeuvre was found.
    paper_reachable : (N,) bool
        The paper's own point was that candidate.
    strict : (N,) bool
        The target lowers f by ε wherever within δ of it the car stops (the first tier).
    candidates_planned : (N,) int
        Candidates given to the planner.
    yielded : (N,) bool
        The target makes room for downhill neighbours (step 5; ``reachable`` is False there).
    turned : (N,) bool
        The target turns the car towards −∇f (step 6; ``reachable`` is False there).
    """

    targets: np.ndarray
    reachable: np.ndarray
    paper_reachable: np.ndarray
    strict: np.ndarray
    candidates_planned: np.ndarray
    yielded: np.ndarray
    turned: np.ndarray


def _polar_grid(safe, rel, nav, params: ControllerParams, directions: int, radii):
    """(N, D·R, 2) points of ``W_i ∩ B_{u_max}(p_i)``: ``directions`` rays over the full circle
    from the direction of ``rel`` (N, 2), ``radii`` fractions of the usable extent along each
    (exact along the ray: :func:`~voroflock_env.controller.ray_extent`)."""
    p = safe.positions
    n = len(p)
    theta = np.arctan2(rel[:, 1], rel[:, 0])
    ang = theta[:, None] + np.arange(directions)[None, :] * (2.0 * np.pi / directions)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=2)  # (N, D, 2)
    reach = np.maximum(_usable(ray_extent(safe, np.arange(n), dirs, nav, params), params), 0.0)  # (N, D)
    fr = np.asarray(radii, dtype=float)
    grid = p[:, None, None, :] + (reach[:, :, None] * fr[None, None, :])[..., None] * dirs[:, :, None, :]
    return grid.reshape(n, -1, 2)


def _candidates(step, nav, params: ControllerParams, directions: int, radii):
    """(N, J, 2) candidate points (the paper's point, then the polar grid), their (N, J) sort
    keys (inf: not a candidate), whether each is in the first tier, and (N, J) f at each."""
    safe = step.safe_sets
    p = safe.positions
    n = len(p)
    terrain = Terrain(nav, safe.maps)
    target = p + params.step_gain * (step.centroid - p)
    grid = _polar_grid(safe, target - p, nav, params, directions, radii)
    cand = np.concatenate([step.next_positions[:, None, :], grid], axis=1)  # (N, J, 2)
    j = cand.shape[1]
    flat = cand.reshape(-1, 2)
    owner = np.repeat(np.arange(n), j)
    fq, grad = terrain.value_and_gradient(flat, owner)
    slack = TRACKING_TOLERANCE * np.linalg.norm(grad, axis=1)
    f0 = np.repeat(step.f_before, j)
    moved = np.linalg.norm(flat - p[owner], axis=1) > STAY_RADIUS
    descends = ((fq < f0 - params.epsilon) & moved).reshape(n, j)
    strict = ((fq + slack < f0 - params.epsilon) & moved).reshape(n, j)
    descends[:, 0] &= step.feasible
    strict[:, 0] &= step.feasible
    d2 = np.sum((cand - target[:, None, :]) ** 2, axis=2)
    # Tiers: points where f falls wherever the car stops (the paper's point first, then by
    # distance to the target), then points where f falls at the target itself (the paper's
    # guarantee, up to the tracking error).  The second tier keeps a crowd moving where every
    # descent is shorter than the allowance: with the first alone such a crowd stands still,
    # and since nothing moves, it stands still for ever.
    span = float(np.max(d2, initial=0.0)) + 2.0  # every first-tier key < span - 1
    key = np.where(strict, d2, np.where(descends, span + d2, np.inf))
    key[:, 0] = np.where(strict[:, 0], -1.0, np.where(descends[:, 0], span - 1.0, np.inf))
    return cand, key, strict, fq.reshape(n, j), grad.reshape(n, j, 2)


def car_aware_targets(step, poses, speeds, steering, inside, nav, params: ControllerParams, car: CarParams, *,
                      directions: int = 16, radii=(1.0, 2.0 / 3.0, 1.0 / 3.0), batch: int = 4,
                      margin: float = 0.03, braking_room=None, yield_gap: float = 0.0,
                      hold: bool = False, turn: bool = False) -> CarTargets:
    """The car-aware p_i(k+1) of every car (see the module docstring).

    Parameters
    ----------
    step : FlockStep
        :func:`~voroflock_env.controller.flock_step` at the cars' positions (centroids, W_i, f).
    poses : (N, 3) float
        Centre x, y (m) and heading (rad).
    speeds, steering : (N,) float
        Signed speed (m/s) and front-wheel angle (rad).
    inside : callable
        The W_i membership oracle of the env's waypoint step
        (:func:`~voroflock_env.dynamics.fleet.safe_set_oracle`).
    nav, params, car
        The map's navigation function (or stack), the controller and the car parameters.
    directions, radii
        The candidate grid: angles over the full circle from the step target's direction, and
        fractions of the usable extent along each.
    batch : int
        Candidates per car per planner round.
    margin : float
        The planner's tracking margin (m), as in the env's waypoint step.
    braking_room : callable, optional
        The env's flowing-motion oracle (:func:`~voroflock_env.dynamics.fleet.braking_room_oracle`)
        when its cars flow (``dynamics.motion: flow``), so that reachability is judged by the
        planner the env runs, launches from a moving state included; None for stopping cars.
    yield_gap : float
        Step 5 (m): a car with no target yields to downhill neighbours closer than
        ``2r + 2·yield_gap``; 0 (default) switches it off.
    hold : bool
        Step 4b (with ``yield_gap`` > 0): a car does not close in on a *stuck* downhill neighbour
        within ``2r + 2·yield_gap`` (one left without a target by 1–4, or held itself): its
        candidates that shrink the distance to one are dropped, and with none left it is stuck
        too (and yields, step 5).
    turn : bool
        Step 6: a car that reaches none of W_i's descent points and does not yield turns towards
        them (the reachable point whose planned end heading points most nearly down −∇f).

    Returns
    -------
    CarTargets
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    n = len(poses)
    cand, key, strict, f_cand, g_cand = _candidates(step, nav, params, int(directions), radii)
    chosen, planned = first_reachable(cand, key, poses, speeds, steering, inside, car, batch=batch, margin=margin,
                                      braking_room=braking_room)
    targets = step.safe_sets.positions.copy()
    got = chosen >= 0
    unreachable = ~got  # no reachable descent at all (held cars, below, have one)
    targets[got] = cand[np.flatnonzero(got), chosen[got]]
    yielded = np.zeros(n, dtype=bool)
    if hold and yield_gap > 0.0 and not got.all():
        chosen, got, planned = _hold(step, cand, key, chosen, planned, poses, speeds, steering, inside, car,
                                     params, float(yield_gap), batch=batch, margin=margin,
                                     braking_room=braking_room)
        targets = step.safe_sets.positions.copy()
        targets[got] = cand[np.flatnonzero(got), chosen[got]]
    if yield_gap > 0.0 and not got.all():
        stuck = np.flatnonzero(~got)
        # the polar grid and its f, as _candidates computed them (column 0 is the paper's point)
        ycand = cand[stuck, 1:]
        ykey = _yield_keys(step, stuck, ycand, f_cand[stuck, 1:], params, float(yield_gap))
        speeds = np.broadcast_to(np.asarray(speeds, dtype=float), (n,))
        steering = np.broadcast_to(np.asarray(steering, dtype=float), (n,))
        ychosen, yplanned = first_reachable(
            ycand, ykey, poses[stuck], speeds[stuck], steering[stuck],
            _on_rows(inside, stuck), car, batch=batch, margin=margin,
            braking_room=_on_rows(braking_room, stuck))
        moves = ychosen >= 0
        targets[stuck[moves]] = ycand[np.flatnonzero(moves), ychosen[moves]]
        yielded[stuck[moves]] = True
        planned = planned.copy()
        planned[stuck] += yplanned
    turned = np.zeros(n, dtype=bool)
    if turn:
        left = np.flatnonzero(unreachable & ~yielded & np.isfinite(key).any(axis=1))
        if left.size:
            tcol, tplanned = _turn_targets(step, left, cand[left, 1:], f_cand[left, 1:], g_cand[left, 1:], poses,
                                           speeds, steering, inside, nav, car, margin=margin, braking_room=braking_room)
            moves = tcol >= 0
            targets[left[moves]] = cand[left[moves], 1 + tcol[moves]]
            turned[left[moves]] = True
            planned = planned.copy()
            planned[left] += tplanned
    return CarTargets(targets=targets, reachable=got, paper_reachable=got & (chosen == 0),
                      strict=got & strict[np.arange(n), np.maximum(chosen, 0)], candidates_planned=planned,
                      yielded=yielded, turned=turned)


def _hold(step, cand, key, chosen, planned, poses, speeds, steering, inside, car: CarParams,
          params: ControllerParams, gap: float, *, batch: int, margin: float, braking_room):
    """Step 4b: re-plan, without the candidates that close in on a stuck downhill neighbour
    within ``2r + 2·gap``, every car whose chosen point does; a car left with none is stuck
    too, so the hold spreads back along a queue (to a fixed point: the stuck set only grows).
    Returns the updated ``chosen``, ``got`` and ``planned``."""
    p = step.safe_sets.positions
    n = len(p)
    f0 = step.f_before
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)  # (N, N)
    near = (dist < 2.0 * params.radius + 2.0 * gap) & (f0[None, :] < f0[:, None])
    np.fill_diagonal(near, False)
    chosen = chosen.copy()
    planned = planned.copy()
    speeds = np.broadcast_to(np.asarray(speeds, dtype=float), (n,))
    steering = np.broadcast_to(np.asarray(steering, dtype=float), (n,))
    while True:
        got = chosen >= 0
        guard = near & ~got[None, :]  # (N, N): stuck downhill neighbours in range
        rows = np.flatnonzero(got & guard.any(axis=1))
        if rows.size == 0:
            break
        # (R, J, N): how much each candidate shrinks the distance to each guarded neighbour
        closer = dist[rows][:, None, :] - np.linalg.norm(cand[rows][:, :, None, :] - p[None, None, :, :], axis=3)
        bad = np.where(guard[rows][:, None, :], closer > 0.0, False).any(axis=2)  # (R, J)
        hit = bad[np.arange(rows.size), chosen[rows]]
        if not hit.any():
            break
        rows, bad = rows[hit], bad[hit]
        rkey = np.where(bad, np.inf, key[rows])
        rchosen, rplanned = first_reachable(
            cand[rows], rkey, poses[rows], speeds[rows], steering[rows],
            _on_rows(inside, rows), car, batch=batch, margin=margin,
            braking_room=_on_rows(braking_room, rows))
        chosen[rows] = rchosen
        planned[rows] += rplanned
    return chosen, chosen >= 0, planned


#: Step 6: the least gain in heading alignment (cosine) with −∇f that makes a turning move worth
#: it, and the climb (m of f) that costs as much as a unit of alignment.
TURN_MIN_GAIN = 0.2
TURN_CLIMB_COST = 1.0


def _turn_targets(step, cars, grid, f_grid, g_grid, poses, speeds, steering, inside, nav, car: CarParams, *,
                  margin: float, braking_room):
    """Step 6's (S,) column of ``grid`` (S, J, 2) for each car of ``cars`` (S,) (−1: none): the
    reachable point whose planned end heading points most nearly down −∇f there (f ``f_grid``
    (S, J), ∇f ``g_grid`` (S, J, 2)), less :data:`TURN_CLIMB_COST` per metre of f climbed, and
    better aligned than the car is now by :data:`TURN_MIN_GAIN`.  Every point is planned (one
    batch): the end heading is the planner's.  Returns it and the (S,) candidates planned."""
    p = step.safe_sets.positions
    s_n, j = grid.shape[:2]
    here = p[cars]
    ok = np.isfinite(f_grid) & (np.linalg.norm(grid - here[:, None, :], axis=2) > STAY_RADIUS)
    sk, jk = np.nonzero(ok)
    out = np.full(s_n, -1, dtype=np.intp)
    if sk.size == 0:
        return out, np.zeros(s_n, dtype=np.intp)
    rows = cars[sk]
    speeds = np.broadcast_to(np.asarray(speeds, dtype=float), (len(p),))
    steering = np.broadcast_to(np.asarray(steering, dtype=float), (len(p),))
    plans = plan_manoeuvres(poses[rows], speeds[rows], grid[sk, jk],
                            _on_rows(inside, rows), car, margin=margin,
                            steering=steering[rows],
                            braking_room=_on_rows(braking_room, rows))
    end = plans.heading[np.arange(sk.size), plans.n_points - 1]
    g = g_grid[sk, jk]
    gn = np.maximum(np.linalg.norm(g, axis=1), 1e-12)
    align = -(np.cos(end) * g[:, 0] + np.sin(end) * g[:, 1]) / gn
    _, g0 = Terrain(nav, step.safe_sets.maps).value_and_gradient(here, cars)
    h0 = poses[cars, 2]
    now = -(np.cos(h0) * g0[:, 0] + np.sin(h0) * g0[:, 1]) / np.maximum(np.linalg.norm(g0, axis=1), 1e-12)
    score = align - TURN_CLIMB_COST * np.maximum(f_grid[sk, jk] - step.f_before[cars][sk], 0.0)
    good = plans.feasible & (align > now[sk] + TURN_MIN_GAIN)
    score = np.where(good, score, -np.inf)
    order = np.lexsort((jk, -score, sk))  # per car: best score first, then grid order
    first = order[np.r_[True, sk[order][1:] != sk[order][:-1]]]
    first = first[np.isfinite(score[first])]
    out[sk[first]] = jk[first]
    return out, np.bincount(sk, minlength=s_n).astype(np.intp)


def _yield_keys(step, stuck, grid, f_grid, params: ControllerParams, gap: float):
    """Step 5's (S, J) ranks (inf: not a candidate) of the polar-grid points ``grid`` (S, J, 2),
    with f ``f_grid`` (S, J), of the cars ``stuck`` (S,).  A point qualifies when it moves the car
    away from every downhill neighbour closer than ``2r + 2·gap`` (each distance grows by more
    than :data:`~voroflock_env.dynamics.car_planner.STAY_RADIUS`); rank ``f(q) − f(p_i) − gain``."""
    p = step.safe_sets.positions
    s_n, j = grid.shape[:2]
    here = p[stuck]
    dist = np.linalg.norm(here[:, None, :] - p[None, :, :], axis=2)  # (S, N)
    f0 = step.f_before
    downhill = (dist < 2.0 * params.radius + 2.0 * gap) & (f0[None, :] < f0[stuck][:, None])
    downhill[np.arange(s_n), stuck] = False
    key = np.full((s_n, j), np.inf)
    rows = np.flatnonzero(downhill.any(axis=1))
    if rows.size == 0:
        return key
    g = grid[rows]
    fq = f_grid[rows]
    grown = np.linalg.norm(g[:, :, None, :] - p[None, None, :, :], axis=3) - dist[rows][:, None, :]  # (S', J, N)
    gain = np.where(downhill[rows][:, None, :], grown, np.inf).min(axis=2)
    moved = np.linalg.norm(g - here[rows][:, None, :], axis=2) > STAY_RADIUS
    ok = moved & (gain > STAY_RADIUS) & np.isfinite(fq)
    key[rows] = np.where(ok, fq - f0[stuck][rows][:, None] - gain, np.inf)
    return key


def _on_rows(oracle, rows):
    """``oracle`` (``(cars, points) -> bool``, the env's W_i or braking-room test) for a batch whose
    row k is car ``rows[k]``; None stays None."""
    if oracle is None:
        return None
    return lambda r, pts: oracle(rows[np.asarray(r, dtype=np.intp)], pts)


def first_reachable(cand, key, poses, speeds, steering, inside, car: CarParams, *, batch: int = 4,
                    margin: float = 0.03, braking_room=None):
    """Per car, the best-ranked candidate point the env's planner can reach this period.

    ``cand`` (N, J, 2) points and their (N, J) ranks ``key`` (smaller first; inf: not a
    candidate); the other arguments as :func:`car_aware_targets`'s.  Candidates are planned in
    rank order, ``batch`` per car per round, batched over cars, with the env's planner and W_i
    oracle, so the manoeuvre the env drives to the chosen point is the one found feasible here.
    Returns ``chosen`` (N,) column of the first feasible candidate (−1: none) and ``planned``
    (N,) candidates given to the planner.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    n = len(poses)
    speeds = np.broadcast_to(np.asarray(speeds, dtype=float), (n,))
    steering = np.broadcast_to(np.asarray(steering, dtype=float), (n,))
    order = np.argsort(key, axis=1, kind="stable")
    count = np.isfinite(key).sum(axis=1)
    chosen = np.full(n, -1, dtype=np.intp)
    planned = np.zeros(n, dtype=np.intp)
    pos = np.zeros(n, dtype=np.intp)
    while True:
        todo = np.flatnonzero((chosen < 0) & (pos < count))
        if todo.size == 0:
            break
        take = np.minimum(count[todo] - pos[todo], batch)
        rows = np.repeat(todo, take)
        rank = pos[rows] + np.arange(take.sum()) - np.repeat(np.cumsum(take) - take, take)
        col = order[rows, rank]
        plans = plan_manoeuvres(poses[rows], speeds[rows], cand[rows, col],
                                _on_rows(inside, rows), car,
                                margin=margin, steering=steering[rows],
                                braking_room=_on_rows(braking_room, rows))
        planned[todo] += take
        pos[todo] += take
        for k in np.flatnonzero(plans.feasible)[::-1]:  # the best-ranked feasible of each car wins
            chosen[rows[k]] = col[k]
    return chosen, planned


def reachable_points(safe, proposals, poses, speeds, steering, inside, nav, params: ControllerParams,
                     car: CarParams, *, directions: int = 16, radii=(1.0, 2.0 / 3.0, 1.0 / 3.0), batch: int = 4,
                     margin: float = 0.03, braking_room=None):
    """The point nearest each proposal that the car can reach inside W_i this period (the
    ``safe+reachable`` safety filter's projection).

    Candidates: the proposal itself first (normally already in W_i ∩ B_{u_max}(p_i):
    :func:`~voroflock_env.controller.nearest_safe_points`), then the polar grid of
    ``W_i ∩ B_{u_max}(p_i)`` of :func:`car_aware_targets` (``directions`` angles from the
    proposal's direction, ``radii`` fractions of the usable extent along each), nearest the
    proposal first; the first one the env's planner reaches (:func:`first_reachable`) is the
    car's point, and p_i (the car brakes inside W_i) where none is.  No descent condition: any
    reachable point of W_i is safe.

    Returns ``points`` (N, 2) and ``reachable`` (N,) bool.
    """
    p = safe.positions
    n = len(p)
    q = np.asarray(proposals, dtype=float).reshape(n, 2)
    grid = _polar_grid(safe, q - p, nav, params, int(directions), radii)
    cand = np.concatenate([q[:, None, :], grid], axis=1)  # (N, J, 2)
    key = np.sum((cand - q[:, None, :]) ** 2, axis=2)
    key[:, 0] = -1.0
    chosen, _ = first_reachable(cand, key, poses, speeds, steering, inside, car, batch=batch, margin=margin,
                                braking_room=braking_room)
    got = chosen >= 0
    points = p.copy()
    points[got] = cand[np.flatnonzero(got), chosen[got]]
    return points, got
