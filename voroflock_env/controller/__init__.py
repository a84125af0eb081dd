"""The coordination algorithm of Lindhé, Ögren and Johansson (ICRA 2005), for a whole flock.

One call, :func:`flock_step`, maps the positions of N vehicles to their next positions, running
the paper's steps 1–5 for every vehicle at once:

1. *Sensor reading.*  Neighbours ``P_i`` = vehicles in the open disc ``B_R(p_i)`` (a cell grid).
2. *Mirror neighbours.*  If ``p_i`` is not in the interior of ``conv(P_i)`` (decided by the
   largest angular gap between neighbour directions: ``>= π`` means not inside; this covers 0, 1
   and 2 neighbours, collinear neighbours and ``p_i`` on the hull boundary), every neighbour
   ``p_j`` gets a mirror ``p_i - d (p_j - p_i)/|p_j - p_i|``.
3. *Safe set* ``W_i = V_i ∩ S_i ∩ B(p_i)``.  V_i is bounded by the bisectors with the real and
   mirror neighbours, the real ones moved by the vehicle radius r towards p_i (so two safe sets
   are at least 2r apart); S_i is the part visible from p_i among the navigation function's motion
   obstacle; the disc has radius ``R/2 - r`` (not ``R/2``: with the radius, two vehicles just
   beyond R could otherwise both advance R/2 and touch).  W_i is star-shaped about p_i and is
   held in polar form (see :mod:`voroflock_env.geometry`).
4. *Optimization.*  The weighted centroid ``C_{W_i}`` with density ``exp(-k f)`` (eq. 1),
   computed as ``exp(-k (f - f(p_i)))`` so that it never underflows, over the paper's cell of
   point vehicles (see "The coverage cell" below), then problem (3):
   minimise ``|p - C|²`` over ``p ∈ W_i ∩ B_{u_max}(p_i)`` with ``f(p) < f(p_i) - ε``.
5. *Actuation.*  The minimiser is the next position.

The one deviation from the paper
--------------------------------
The paper solves (3) over W_i and then saturates the step to ``u_max`` (step 5).  Away from
obstacles f is convex along the step and saturation keeps the descent, but f is not convex
behind obstacles (it rises towards a ridge), so the saturated point can have
``f >= f(p_i)``, breaking Prop. 4.2.  We solve (3) over ``W_i ∩ B_{u_max}(p_i)`` instead, with
the centroid still taken over W_i: the result never needs saturating, and both Prop. 4.1
(safety) and Prop. 4.2 (descent) hold exactly at every step.  Where the paper's saturated point
is feasible it is also our answer (the closest point of the disc to C).

Solving (3)
-----------
*Fast path*: the point ``p_i + min(|C - p_i|, u_max) · (C - p_i)/|C - p_i|`` is the minimiser
over the disc; when it lies in W_i (checked with one exact ray) and satisfies the descent
constraint it is optimal.  This is the common case.  *Slow path*: candidates on every ray of
W_i's polar form (the projection of C on the ray, the ray's end, and a geometric ladder of
points towards p_i, so that a descent step is found however short it must be), plus rays along
``-∇f`` and the four axis directions (f decreases at rate >= 1 along one of them), then a
feasible pattern search.  Every accepted point is checked exactly (ray length and f), so the
answer is always in W_i and always descends; if no candidate is feasible the vehicle stands
still.

The progress rule (``ControllerParams.progress = "descent"``)
-------------------------------------------------------------
With the paper's rule a vehicle whose weighted centroid lies at or behind it (a neighbour down
the gradient, or mirror bisectors and an obstacle cut balancing the ``exp(-k f)`` pull) gets the
point of the descent set next to p_i, ε below f(p_i), at every step: it stalls
(``centroid_uphill`` / ``centroid_at_vehicle`` in :data:`STALL_CAUSES`), or crawls along the
descent set's boundary with f hardly falling, although W_i ∩ B_{u_max} holds full steps
downhill.  ``"descent"`` keeps the paper's step wherever it lowers f by at least
``STALL_FRACTION · u_max``; where it lowers f by less, problem (3) is solved again, same target,
same W_i, with the descent constraint raised to ``f < f(p_i) - max(ε, PROGRESS_DROP · u_max)``
(then, if that is infeasible, ``2 STALL_FRACTION · u_max``); if neither is feasible the paper's
point stays.  It is stateless (one call sees only the current positions), decentralized like
the rest, leaves every other step bit for bit the paper's, and keeps both propositions exactly:
the new point comes from the same solver, checked against the same ray extents and margins, and
its f is lower by more than ε.  The default ``"paper"`` is the paper's algorithm.
``step_gain`` (over-relaxation, below) is a separate parameter; the ``voronoi:progress`` preset
uses both.

The coverage cell and the vehicle radius
----------------------------------------
The paper's vehicles are points.  A radius r moves W_i's real bisectors by r (so that two safe
sets stay 2r apart: Prop. 4.1 for discs), but the centroid is taken over the paper's cell of
point vehicles, ``V_i ∩ S_i ∩ B_{R/2}`` with unmoved bisectors (:func:`coverage_cells`): were it
taken over W_i, every cell of a lattice would shrink by r and the formation contract to d - r.
Mirror neighbours are virtual and never moved.  Where the point-cell centroid falls outside W_i
(a crowd pressed together by a steep density: the point cells reach r past W_i's bisectors),
W_i's own centroid is taken, which always lies inside W_i; otherwise the vehicle would go to
W_i's edge step after step until the crowd packs at 2r and jams.  At r = 0 (and no safety
margin) both cells are the paper's W_i.

Over-relaxation (``ControllerParams.step_gain``)
------------------------------------------------
Problem (3) seeks ``p_i + g (C - p_i)``.  g = 1 is the paper.  The coverage law moves a vehicle
only as far as its centroid, which in a flock of spacing d lies ``~k d²/12`` ahead: on the
built-in maps (d = 1, k = 1) about 0.08 m a step against u_max = 0.3.  g in (1, 2) is the
over-relaxed Lloyd iteration (convergent below 2); every constraint of (3) still applies to the
scaled target, so both propositions hold, and a lattice in uniform flow still moves as one.

Stopping rule for ε
-------------------
``ε`` below one ulp of f (the paper's 1e-16 once f > 1) makes the constraint a strict
``f(p) < f(p_i)`` in float64: vehicles then creep towards the goal forever.  Runs stop either at
their step limit or when every vehicle has moved less than ``settle_tolerance`` for
``settle_steps`` consecutive steps (see :func:`is_settled`).

Decentralization
----------------
Vehicle i's result depends only on its position, its neighbours within R, the navigation
function and its grid.  The batch is padded to the largest neighbour count, but every reduction
is either a ``min`` or a left-to-right sum (:func:`geometry.sequential_sum`), so padding does not
change a bit of any vehicle's result.

The package
-----------
One idea a module, each importing only the ones below it:
:mod:`~voroflock_env.controller.params` (:class:`ControllerParams`),
:mod:`~voroflock_env.controller.terrain` (the map queries), :mod:`~voroflock_env.controller.neighbours`
(steps 1–2 and V_i's half-planes), :mod:`~voroflock_env.controller.cell` (step 3: the safe sets and
their extents), :mod:`~voroflock_env.controller.solve` (problem (3) off the fast path, the safety
filter's projection), :mod:`~voroflock_env.controller.progress` (the stall causes and the progress
rule), :mod:`~voroflock_env.controller.step` (the flock step).  The compiled inner loops are in
:mod:`~voroflock_env.controller._kernels` and :mod:`~voroflock_env.controller._cell_kernels` (steps
1–3's tables from the neighbour lists; numba, imported on first use).
"""

from __future__ import annotations

from .cell import SafeSets, compute_safe_sets, coverage_cells, ray_extent, sector_extent
from .neighbours import cell_halfplanes, find_neighbours, needs_mirrors
from .params import CENTROID_CELLS, NUMBER_RANGES, PROGRESS_RULES, ControllerParams, expected_range, in_range
from .progress import STALL_CAUSES, STALL_FRACTION, stall_causes
from .solve import nearest_safe_points
from .step import FlockStep, VoronoiController, flock_step, is_settled, validate_positions

# Not in __all__, importable from here as before the split (the car modules, vector env, tests):
from .cell import _crossings, _least_over_sectors, _prune_constraints, _sector_directions  # noqa: F401
from .progress import PROGRESS_DROP  # noqa: F401
from .solve import _pattern_search, _pattern_search_compiled, _usable  # noqa: F401
from .terrain import GridExponent, Terrain  # noqa: F401

__all__ = [
    "ControllerParams",
    "NUMBER_RANGES",
    "expected_range",
    "in_range",
    "PROGRESS_RULES",
    "CENTROID_CELLS",
    "SafeSets",
    "FlockStep",
    "STALL_CAUSES",
    "STALL_FRACTION",
    "stall_causes",
    "find_neighbours",
    "cell_halfplanes",
    "ray_extent",
    "sector_extent",
    "nearest_safe_points",
    "needs_mirrors",
    "compute_safe_sets",
    "coverage_cells",
    "flock_step",
    "validate_positions",
    "is_settled",
    "VoronoiController",
]
