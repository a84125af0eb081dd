"""Why a vehicle stalls (:data:`STALL_CAUSES`, :func:`stall_causes`) and the ``"descent"``
progress rule that frees it (see the package docstring)."""

from __future__ import annotations

import numpy as np

from ..geometry import halfplane_extent
from .cell import SafeSets
from .params import ControllerParams
from .solve import _solve_slow, _usable
from .terrain import Terrain

__all__ = ["STALL_FRACTION", "STALL_CAUSES", "PROGRESS_DROP", "stall_causes"]

#: A step shorter than this fraction of u_max is a stall (the ``stalls`` metric's threshold).
STALL_FRACTION = 1e-3

#: Code table of :attr:`FlockStep.stall_cause` (index = code); the first cause that applies
#: wins, in this order (see :func:`stall_causes` for how each is decided).
STALL_CAUSES = (
    "moving",               # 0  step >= STALL_FRACTION · u_max: not a stall
    "at_goal",              # 1  f(p_i) <= u_max: the goal is within one step
    "no_feasible_point",    # 2  problem (3) infeasible: the vehicle stands still
    "sliver",               # 3  W_i ∩ B_{u_max} holds no step of tau in any direction
    "neighbour_saturated",  # 4  every descent step of tau leaves W_i; a neighbour's bisector cuts the longest
    "obstacle_saturated",   # 5  ... the motion obstacle (visibility) cuts the longest
    "centroid_at_vehicle",  # 6  descent steps of tau exist, but C_{W_i} is within tau of p_i
    "centroid_uphill",      # 7  ... C_{W_i} is farther, with f(C) >= f(p_i) - eps: (3) picks a point by p_i
    "other",                # 8  none of the above (C downhill, outside W_i, and the solver's point by p_i)
    "env_blocked",          # 9  never from flock_step: the controller moved, the executed move did not
)
_CAUSE = {name: code for code, name in enumerate(STALL_CAUSES)}


#: The ``"descent"`` progress rule's required decrease of f, as a fraction of u_max.  Measured
#: (benchmarks/progress_rule.py): 0.5 pushed crowds into the notches of star obstacles until
#: they jammed at 2r (every W_i a sliver); 0.1 frees the stalled vehicles without the push.
PROGRESS_DROP = 0.1


def _progress(safe, nxt, feasible, fast, centroid, f0, nav, params):
    """The progress rule: where the paper's step lowers f by less than STALL_FRACTION · u_max
    (a stall or a crawl), the point of W_i ∩ B_{u_max}(p_i) nearest the target with
    ``f < f(p_i) - max(ε, PROGRESS_DROP · u_max)`` (then, if none, with a decrease of
    ``2 STALL_FRACTION · u_max``), found and checked exactly by the solver of problem (3); the
    paper's point stays where neither exists.  Both propositions hold: the point is inside W_i
    by the same margins, and f falls by more than ε."""
    p = safe.positions
    tau = STALL_FRACTION * params.u_max
    # Progress, not step length: a vehicle that slides along its descent set's boundary towards
    # an uphill centroid moves more than tau per step while f hardly falls (a crawl).
    progress = f0 - Terrain(nav, safe.maps).value(nxt)
    rows = np.flatnonzero(~(progress >= tau) & (safe.extent.max(axis=1) > 0))
    replaced = np.zeros(len(p), dtype=bool)
    if rows.size == 0:
        return nxt, feasible, fast, replaced
    nxt, feasible, fast = nxt.copy(), feasible.copy(), fast.copy()
    q = np.empty((len(rows), 2))
    ok = np.zeros(len(rows), dtype=bool)
    todo = np.arange(len(rows))
    for drop in (PROGRESS_DROP * params.u_max, 2.0 * tau):
        if todo.size == 0:
            break
        lim = f0[rows[todo]] - max(params.epsilon, drop)
        q[todo], ok[todo] = _solve_slow(rows[todo], safe, centroid, lim, nav, params)
        todo = todo[~ok[todo]]
    take = rows[ok]
    nxt[take] = q[ok]
    feasible[take] = True
    fast[take] = False
    replaced[take] = True
    return nxt, feasible, fast, replaced


def stall_causes(safe: SafeSets, next_positions, feasible, centroid, f_before, nav,
                 params: ControllerParams) -> np.ndarray:
    """Why each vehicle of a flock step stalls: codes into :data:`STALL_CAUSES`.

    A vehicle stalls when its step ``|p_i(k+1) - p_i|`` is below ``tau = STALL_FRACTION ·
    u_max`` (the ``stalls`` metric's threshold).  Only the stalled rows are examined (a moving
    flock costs one norm per vehicle); for them, with ``lim = f(p_i) - ε`` and ``usable_k`` the
    usable length of W_i's ray k (inside W_i by the safety margin, at most u_max), the first
    cause that applies wins:

    1. ``at_goal``: ``f(p_i) <= u_max``.
    2. ``no_feasible_point``: problem (3) had no feasible point (``feasible`` False; also a
       vehicle in contact, whose W_i is empty).
    3. ``sliver``: ``max_k usable_k < tau``: W_i is too small for a step of tau in any direction.
    4. / 5. *saturated*: no ray holds a feasible step of tau (``usable_k >= tau`` and
       ``f(p_i + tau u_k) < lim``, exactly), but some ray k descends, ignoring W_i
       (``f(p_i + tau u_k) < lim``; to first order, ``tau ∇f(p_i)·u_k < -ε``, where that point
       has ``f = inf``, inside an obstacle): the descent part of W_i is a sliver.  What cuts the
       longest descent ray decides: its Voronoi-cell extent (the bisectors, real and mirror)
       equal to its extent in W_i is ``neighbour_saturated``, else the visibility ray is
       shorter: ``obstacle_saturated``.

    6. ``centroid_at_vehicle``: a feasible step of tau exists, but ``|C_{W_i} - p_i| < tau``:
       the vehicle sits at its own weighted centroid (an equilibrium of the coverage law), so
       the nearest descent point to C is a step of about ε.
    7. ``centroid_uphill``: C is farther than tau but ``f(C) >= lim``: C is outside the descent
       set and its nearest point in it lies by p_i.
    8. ``other``: none of these (C descends but lies outside W_i ∩ B_{u_max}, and the solver's
       point is by p_i; or no ray descends at tau, which f's lack of local minima rules out away
       from the goal).

    ``env_blocked`` (9) is never returned: the evaluation loop gives it to an executed stall
    whose controller step was not one.  Vectorised over the stalled rows; each vehicle's code
    depends only on its own W_i, C and f, like the step itself.

    Returns
    -------
    (N,) int8 array
    """
    nav = Terrain(nav, safe.maps)
    p = safe.positions
    tau = STALL_FRACTION * params.u_max
    step = np.linalg.norm(np.asarray(next_positions, float) - p, axis=1)
    out = np.zeros(len(p), dtype=np.int8)
    rows = np.flatnonzero(~(step >= tau))  # NaN counts as a stall
    if rows.size == 0:
        return out
    f0 = np.asarray(f_before, float)[rows]
    lim = f0 - params.epsilon
    dirs = safe.directions[rows]
    ext = safe.extent[rows]
    usable = _usable(ext, params)  # (s, K)
    sliver = ~(usable.max(axis=1) >= tau)
    # A feasible step of tau (``has_open``) is checked exactly, like the solver's points: first
    # on the steepest usable ray by f's gradient (one f per vehicle), then, where that fails, on
    # every ray.  There a ray *descends* if f(p_i + tau u) < lim, or, where f is inf (the point
    # is in an obstacle, and the ray must still count), if it does to first order.
    _, grad = nav.value_and_gradient(p[rows], rows)
    with np.errstate(invalid="ignore"):
        slope = np.einsum("skc,sc->sk", dirs, grad)
    descends = slope * tau < -params.epsilon
    usable_ok = usable >= tau
    first = np.argmin(np.where(usable_ok & descends, slope, np.inf), axis=1)
    first_dir = np.take_along_axis(dirs, first[:, None, None], axis=1)[:, 0]
    has_open = (usable_ok & descends).any(axis=1) & (nav.value(p[rows] + tau * first_dir, rows) < lim)
    retry = np.flatnonzero(~has_open & ~sliver)
    if retry.size:
        pts = p[rows[retry], None, :] + tau * dirs[retry]
        f_tau = nav.value(pts, rows[retry])
        exact = f_tau < lim[retry, None]
        has_open[retry] = (usable_ok[retry] & exact).any(axis=1)
        descends[retry] = np.where(np.isfinite(f_tau), exact, descends[retry])
    saturated = descends.any(axis=1) & ~has_open
    # the longest descent ray and what cuts it: the bisectors (the cell's extent is W_i's) or
    # the visibility
    by_neighbour = np.zeros(len(rows), dtype=bool)
    sat = np.flatnonzero(saturated & ~sliver)
    if sat.size:
        best = np.argmax(np.where(descends[sat], usable[sat], -np.inf), axis=1)
        best_dir = np.take_along_axis(dirs[sat], best[:, None, None], axis=1)  # (m, 1, 2)
        cell = halfplane_extent(best_dir, safe.normals[rows[sat]], safe.offsets[rows[sat]])[:, 0]
        best_ext = np.take_along_axis(ext[sat], best[:, None], axis=1)[:, 0]
        by_neighbour[sat] = cell <= best_ext * (1.0 + 1e-9) + 1e-15
    c = np.asarray(centroid, float)[rows]
    with np.errstate(invalid="ignore"):
        at_vehicle = np.linalg.norm(c - p[rows], axis=1) < tau
        uphill = ~(nav.value(c, rows) < lim)
    conditions = [
        f0 <= params.u_max,
        ~np.asarray(feasible, bool)[rows],
        sliver,
        saturated & by_neighbour,
        saturated,
        has_open & at_vehicle,
        has_open & uphill,
    ]
    names = ["at_goal", "no_feasible_point", "sliver", "neighbour_saturated", "obstacle_saturated",
             "centroid_at_vehicle", "centroid_uphill"]
    out[rows] = np.select(conditions, [_CAUSE[k] for k in names], default=_CAUSE["other"])
    return out
