"""The coordination algorithm of Lindhé, Ögren and Johansson (ICRA 2005), for a whole flock.

One call, :func:`flock_step`, maps the positions of N vehicles to their next positions, running
the paper's steps 1–5 for every vehicle at once:

1. *Sensor reading.*  Neighbours ``P_i`` = vehicles in the open disc ``B_R(p_i)`` (cKDTree).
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
``step_gain`` (over-relaxation, below) is a separate parameter; the ``voronoi-progress`` policy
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
-----------------------------------------------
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
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields

import numpy as np

from ._lazy import kernels as _kernels
from .errors import ConfigError, ConfigurationError
from .geometry import (
    candidate_pairs,
    TRIANGLE_RULES,
    drop_collinear_vertices,
    fan_centroid,
    grid_ray_cast,
    halfplane_extent,
    star_polygon_area,
)

__all__ = [
    "ControllerParams",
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

_TWO_PI = 2.0 * math.pi

#: Values of :attr:`ControllerParams.progress`: ``"paper"`` is the paper's problem (3) as it is;
#: ``"descent"`` adds the stateless progress rule (see :func:`flock_step`).
PROGRESS_RULES = ("paper", "descent")
#: Values of :attr:`ControllerParams.centroid_cell`.
CENTROID_CELLS = ("point", "safe")
_GAP_TOL = 1e-9  # rad; an angular gap within this of π counts as "not inside the hull"


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the coordination algorithm.

    Attributes
    ----------
    d : float
        Desired inter-vehicle spacing in open space (m), > 2·radius.
    R : float
        Sensing radius (m), > 2·radius.  Neighbours are vehicles in the open disc B_R.
    k : float
        Density gain (1/m), >= 0: the trade-off between goal seeking and formation (eq. 1).
    epsilon : float
        Required decrease of f per step (m), >= 0 (problem 3).
    u_max : float
        Largest step per update (m), > 0.
    radius : float
        Vehicle radius r (m), >= 0.  Bisectors are moved by r towards the vehicle.
    n_rays : int
        Uniformly spaced rays of W_i's polar form (>= 8).  Cell vertices are added to them, so
        polygonal cells are exact; n_rays sets the resolution of arcs and of visibility.
    quadrature : {"deg1", "deg2", "deg5"}
        Triangle rule of the centroid quadrature.
    safety_margin : float
        Extra distance (m) kept inside W_i's boundary: the real neighbours' bisectors are moved by
        r + safety_margin, and steps end this far inside the disc and the visible set along
        their ray, so that no two moves ever end closer than 2r (a contact for the env) however
        they slide along a shared bisector.
    mirror_neighbours : bool
        Step 2 of the algorithm; switch off only to study what the mirrors buy (Remark 3.4).
    progress : {"paper", "descent"}
        ``"paper"`` (default): problem (3) exactly as in the paper.  ``"descent"``: where the
        paper's step lowers f by less than ``STALL_FRACTION · u_max`` (a stall or a crawl), the
        vehicle instead takes the point of ``W_i ∩ B_{u_max}(p_i)`` nearest the target among
        those with ``f < f(p_i) - max(ε, PROGRESS_DROP · u_max)``, when one exists (see the
        module docstring).
    step_gain : float
        g in [1, 2]: problem (3) seeks ``p_i + g (C_{W_i} - p_i)`` instead of the centroid
        itself (over-relaxed Lloyd).  1 (default) is the paper.  The vehicle's step towards its
        centroid is scaled by g before the same constraints (W_i, u_max, descent) apply, so both
        propositions hold for every g; a lattice in uniform flow still moves as one (every
        vehicle's step is scaled alike, Lemma 4.6), and g < 2 keeps the coverage iteration
        convergent.  It speeds the flock where the centroid lies less than u_max ahead.
    centroid_cell : {"point", "safe"}
        The cell the centroid is taken over: ``"point"`` (default) the paper's cell of point
        vehicles (:func:`coverage_cells`: spacing d for every radius); ``"safe"`` W_i itself
        (the centroid always lies inside W_i: the choice for cars, whose heading-blind targets
        the Fig. 5 planner reaches less often at W_i's edge).  Both are the paper's at r = 0.
    """

    d: float = 1.0
    R: float = 3.0
    k: float = 1.0
    epsilon: float = 1e-9
    u_max: float = 0.3
    radius: float = 0.0
    n_rays: int = 64
    quadrature: str = "deg5"
    safety_margin: float = 1e-6
    mirror_neighbours: bool = True
    progress: str = "paper"
    step_gain: float = 1.0
    centroid_cell: str = "point"

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "centroid_cell":
                if not isinstance(value, str) or value not in CENTROID_CELLS:
                    raise ConfigError(
                        f"controller.centroid_cell: expected one of {', '.join(CENTROID_CELLS)}, got {value!r}"
                    )
                continue
            if f.name == "progress":
                if not isinstance(value, str) or value not in PROGRESS_RULES:
                    raise ConfigError(
                        f"controller.progress: expected one of {', '.join(PROGRESS_RULES)}, got {value!r}"
                    )
                continue
            if f.name == "mirror_neighbours":
                if not isinstance(value, (bool, np.bool_)):
                    raise ConfigError(f"controller.mirror_neighbours: expected true or false, got {value!r}")
                continue
            if f.name == "quadrature":
                if value not in TRIANGLE_RULES:
                    raise ConfigError(
                        f"controller.quadrature: expected one of {sorted(TRIANGLE_RULES)}, got {value!r}"
                    )
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ConfigError(f"controller.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise ConfigError(f"controller.{f.name}: expected a finite number, got {value!r}")
        checks = [
            ("R", self.R > 0, "> 0"),
            ("d", self.d > 0, "> 0"),
            ("u_max", self.u_max > 0, "> 0"),
            ("k", self.k >= 0, ">= 0"),
            ("epsilon", self.epsilon >= 0, ">= 0"),
            ("radius", self.radius >= 0, ">= 0"),
            ("safety_margin", self.safety_margin >= 0, ">= 0"),
            ("n_rays", int(self.n_rays) == self.n_rays and self.n_rays >= 8, "an integer >= 8"),
            ("step_gain", 1.0 <= self.step_gain <= 2.0, "a number in [1, 2]"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(f"controller.{name}: expected {expected}, got {getattr(self, name)!r}")
        if self.R <= 2 * self.radius:
            raise ConfigError(
                f"controller.R: expected > 2·radius = {2 * self.radius:g} m, got {self.R!r}"
            )
        if self.d <= 2 * self.radius:
            raise ConfigError(
                f"controller.d: expected > 2·radius = {2 * self.radius:g} m, got {self.d!r}"
            )

    @property
    def disc_radius(self) -> float:
        """Radius (m) of the disc bounding W_i: R/2 − r."""
        return 0.5 * self.R - self.radius


@dataclass(frozen=True)
class SafeSets:
    """The safe sets W_i of a flock in polar form, with what produced them.

    Attributes
    ----------
    positions : (N, 2) float array
        Vehicle positions p_i (m).
    angles : (N, K) float array
        Ray angles (rad), increasing along each row in [0, 2π]; padding repeats the last.
    directions : (N, K, 2) float array
        Unit vectors of ``angles``.
    extent : (N, K) float array
        Ray lengths ρ (m): ``p_i + t u`` is in W_i for every ``0 <= t < ρ``.
    neighbours : (N, M) int array
        Indices of the neighbours within R, ``-1`` padded.
    neighbour_count : (N,) int array
    mirrored : (N,) bool array
        Whether mirror neighbours were created.
    normals, offsets : (N, C, 2), (N, C) float arrays
        The half-planes ``n·(q - p_i) <= b`` of V_i (real and mirror bisectors, moved by r);
        padding has ``b = inf``.
    visible_limited : (N,) bool array
        Whether obstacles were within reach (visibility rays were cast).
    maps : (N,) int array or None
        Each vehicle's map slot in a :class:`~voroflock_env.navigation.NavigationStack` (the
        batched controller of a vector env); None for one navigation function.
    columns : (N,) int array or None
        How many of its half-planes each row needs for extents up to the disc (the rest are
        redundant there, see ``_prune_constraints``); None: all of them.
    """

    positions: np.ndarray
    angles: np.ndarray
    directions: np.ndarray
    extent: np.ndarray
    neighbours: np.ndarray
    neighbour_count: np.ndarray
    mirrored: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    visible_limited: np.ndarray
    maps: np.ndarray | None = None
    columns: np.ndarray | None = None

    @property
    def vertices(self) -> np.ndarray:
        """(N, K, 2) polygon vertices relative to p_i (the ray end points)."""
        return self.directions * self.extent[:, :, None]

    @property
    def area(self) -> np.ndarray:
        """(N,) area (m²) of the star polygon through the ray end points."""
        return star_polygon_area(self.vertices)

    def polygon(self, i: int):
        """W_i's star polygon (absolute coordinates) as a shapely Polygon, for plots and tests."""
        import shapely

        pts = self.positions[i] + self.vertices[i]
        _, keep = np.unique(self.angles[i], return_index=True)
        return shapely.Polygon(pts[np.sort(keep)])


@dataclass(frozen=True)
class FlockStep:
    """Result of one synchronous update of the whole flock.

    Attributes
    ----------
    next_positions : (N, 2) float array
        p_i(k+1) (m).
    centroid : (N, 2) float array
        Weighted centroid C_{W_i} (m).
    feasible : (N,) bool array
        Whether problem (3) had a feasible point (False: the vehicle stands still).
    fast_path : (N,) bool array
        Whether the disc projection of the centroid was the answer.
    neighbour_count : (N,) int array
    mirrored : (N,) bool array
    area : (N,) float array
        Area (m²) of W_i.
    f_before, f_after : (N,) float arrays
        Navigation function at p_i(k) and p_i(k+1) (m).
    stall_cause : (N,) int8 array
        Why the vehicle does not move: an index into :data:`STALL_CAUSES` (0, ``"moving"``,
        for a step of at least ``STALL_FRACTION · u_max``); see :func:`stall_causes`.
    safe_sets : SafeSets
        The W_i used, for overlays, filters and tests.
    coverage : (N, K, 2) float array
        Vertices, relative to p_i, of the cells the centroid was taken over
        (:func:`coverage_cells`, or W_i with ``centroid_cell="safe"``).
    progress_rule : (N,) bool array
        Where the ``"descent"`` progress rule replaced the paper's step (all False otherwise).
    """

    next_positions: np.ndarray
    centroid: np.ndarray
    feasible: np.ndarray
    fast_path: np.ndarray
    neighbour_count: np.ndarray
    mirrored: np.ndarray
    area: np.ndarray
    f_before: np.ndarray
    f_after: np.ndarray
    stall_cause: np.ndarray
    safe_sets: SafeSets = field(repr=False)
    coverage: np.ndarray = field(repr=False, default=None)
    progress_rule: np.ndarray = field(repr=False, default=None)

    @property
    def steps(self) -> np.ndarray:
        """(N, 2) displacement u_i (m)."""
        return self.next_positions - self.safe_sets.positions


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


# --------------------------------------------------------------------------------------------
# steps 1–2: neighbours and mirrors


class Terrain:
    """The controller's map queries for a batch of rows: one NavigationFunction, or a
    NavigationStack with a map slot per vehicle (``maps``).  ``rows`` names the vehicle of each
    leading-axis entry of the points (None: all vehicles, in order); the other axes broadcast.
    With one map the calls are exactly the NavigationFunction's (the E = 1 case)."""

    __slots__ = ("nav", "maps")

    def __init__(self, nav, maps=None) -> None:
        if isinstance(nav, Terrain):
            nav, maps = nav.nav, nav.maps if maps is None else maps
        if maps is None and not hasattr(nav, "valid_cells"):
            raise ConfigurationError("a NavigationStack needs maps=: the map slot of every vehicle")
        self.nav = nav
        self.maps = None if maps is None else np.asarray(maps, dtype=np.intp)

    def value(self, points, rows=None) -> np.ndarray:
        pts = np.asarray(points, dtype=float)
        shape = pts.shape[:-1]
        if self.maps is None:
            return self.nav.value(pts.reshape(-1, 2)).reshape(shape)
        return self.nav.value_rows(pts, self.maps if rows is None else self.maps[rows]).reshape(shape)

    def value_and_gradient(self, points, rows=None):
        pts = np.asarray(points, dtype=float)
        if self.maps is None:
            return self.nav.value_and_gradient(pts)
        return self.nav.value_rows(pts, self.maps if rows is None else self.maps[rows], want_grad=True)

    def is_admissible(self, points) -> np.ndarray:
        if self.maps is None:
            return self.nav.is_admissible(points)
        return self.nav.is_admissible(points, self.maps)

    def clearance(self, positions) -> np.ndarray:
        if self.maps is None:
            i, j = self.nav.cell_index(positions)
            return self.nav.clearance_grid[i, j]
        return self.nav.clearance(positions, self.maps)

    def ray_cast(self, origins, dirs, t_max, ray_rows) -> np.ndarray:
        """Visibility along rays; ``ray_rows`` (n,): the vehicle of each ray."""
        nav = self.nav
        if self.maps is None:
            nx, ny = nav.valid_cells.shape
            return grid_ray_cast(origins, dirs, t_max, None, nav.origin, nav.resolution,
                                 padded=(nav._valid_padded.reshape(-1), 0, nx, ny))
        return nav.ray_cast(origins, dirs, t_max, self.maps[ray_rows])

    @property
    def resolution(self) -> float:
        return self.nav.resolution

    def walk_tables(self, rows):
        """What the compiled visibility walk needs for the vehicles ``rows``: (table, base (M,),
        origin (M, 2), shape (M, 2) cells, slots (n,)), the arguments of :meth:`ray_cast`'s walk."""
        nav = self.nav
        if self.maps is None:
            nx, ny = nav.valid_cells.shape
            return (nav._valid_padded.reshape(-1), np.zeros(1, dtype=np.intp),
                    np.asarray(nav.origin, dtype=float).reshape(1, 2), np.array([[nx, ny]], dtype=np.intp),
                    np.zeros(len(rows), dtype=np.intp))
        return (nav._padded.reshape(-1), nav._pad_base, np.asarray(nav.origin, dtype=float), nav.shape - 1,
                self.maps[rows])

    def grid_tables(self, rows):
        """What the compiled kernels need to evaluate f for the vehicles ``rows``: (slots (n,),
        corners, base, goal, goal_index, shape, h), or None for 8-connectivity (numpy only)."""
        if self.nav.connectivity != 4:
            return None
        slots = np.zeros(len(rows), dtype=np.intp) if self.maps is None else self.maps[rows]
        return (slots, *self.nav.kernel_tables(), float(self.nav.resolution))


class GridExponent:
    """The centroid's density exponent ``k (f(q) - f(p_i))`` for :func:`fan_centroid`, row r of a
    call being vehicle ``vehicles[r]`` (all vehicles in order when None).  Beside the plain call
    it evaluates itself on the fan's quadrature points in compiled code (4-connectivity), the
    same numbers without the points being stored."""

    on_fan = None  # 8-connectivity: fan_centroid evaluates the points itself
    on_sub_triangles = None

    def __init__(self, nav: Terrain, f0: np.ndarray, k: float, vehicles=None) -> None:
        self.nav, self.f0, self.k, self.vehicles = nav, f0, k, vehicles
        if nav.nav.connectivity == 4:
            self.on_fan, self.on_sub_triangles = self._on_fan, self._on_sub_triangles

    def _rows(self, owner):
        return owner if self.vehicles is None else self.vehicles[owner]

    def __call__(self, q, owner):
        rows = self._rows(owner)
        return self.k * (self.nav.value(q, rows) - self.f0[rows])

    def _tables(self, n):
        rows = self._rows(np.arange(n))
        return (self.f0[rows], *self.nav.grid_tables(rows))

    def _on_fan(self, centres, vertices, bary):
        return _kernels.fan_exponent(centres, vertices, bary, self.k, *self._tables(len(centres)))

    def _on_sub_triangles(self, centres, vertices, rows, cols, sub_bary):
        return _kernels.fan_sub_exponent(centres, vertices, rows, cols, sub_bary, self.k,
                                         *self._tables(len(centres)))


def validate_positions(positions, nav=None, radius: float = 0.0, *, maps=None, groups=None) -> np.ndarray:
    """Check a configuration and return it as an (N, 2) float64 array.

    Raises
    ------
    ConfigurationError
        Wrong shape, a non-finite coordinate, two vehicles closer than ``2 radius`` (or at one
        point), or a vehicle outside the navigation function's admissible region (inside or
        too close to an obstacle, or outside the map).  The message names the vehicle index and
        its value.

    ``maps`` (with a NavigationStack for ``nav``) and ``groups`` as in :func:`flock_step`:
    vehicles of different groups never meet.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ConfigurationError(f"positions: expected an (N, 2) array, got shape {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ConfigurationError(f"positions[{i}] = {p[i].tolist()}: expected finite coordinates")
    if len(p) > 1:
        pairs = candidate_pairs(p, max(2.0 * radius, 0.0), groups)
        if len(pairs):
            dist = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
            tooclose = (dist <= 2.0 * radius) if radius > 0 else (dist == 0.0)
            if tooclose.any():
                i, j = pairs[np.flatnonzero(tooclose)[0]]
                i, j = int(min(i, j)), int(max(i, j))
                raise ConfigurationError(
                    f"positions[{i}] and positions[{j}] are {np.linalg.norm(p[i] - p[j]):.6g} m apart "
                    f"(at {p[i].tolist()}): expected more than 2·radius = {2 * radius:g} m"
                )
    if nav is not None:
        ok = Terrain(nav, maps).is_admissible(p)
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            raise ConfigurationError(
                f"positions[{i}] = {p[i].tolist()} is inside an obstacle, outside the map or within "
                f"the navigation grid's margin (about 1.5 cells) of an obstacle or wall"
            )
    return p


def find_neighbours(positions: np.ndarray, R: float, groups=None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours within the open disc of radius R (a dense table for small flocks, else a cKDTree).

    Parameters
    ----------
    positions : (N, 2) float array
    R : float
        Sensing radius (m).
    groups : (N,) int array, optional
        Flock of each vehicle (a vector env's copies): neighbours never cross groups.

    Returns
    -------
    neighbours : (N, M) int array
        Neighbour indices in increasing order, padded with -1 (M = largest count, >= 0).
    count : (N,) int array
    """
    n = len(positions)
    if n < 2:
        return np.full((n, 0), -1, dtype=np.intp), np.zeros(n, dtype=np.intp)
    pairs = candidate_pairs(positions, R, groups)
    if len(pairs):
        dist = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
        pairs = pairs[dist < R]  # the paper's disc is open; cKDTree's is closed
    if len(pairs) == 0:
        return np.full((n, 0), -1, dtype=np.intp), np.zeros(n, dtype=np.intp)
    src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    count = np.bincount(src, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    col = np.arange(len(src)) - start[src]
    out = np.full((n, int(count.max())), -1, dtype=np.intp)
    out[src, col] = dst
    return out, count


def needs_mirrors(relative: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The mirror rule of step 2: True where p_i is *not* in the interior of conv(P_i).

    Parameters
    ----------
    relative : (N, M, 2) float array
        Neighbour positions relative to p_i (padding ignored).
    mask : (N, M) bool array
        True for real neighbours.

    Returns
    -------
    (N,) bool array
        True when the largest angular gap between neighbour directions is >= π − 1e-9, i.e.
        when the neighbours fit in a closed half-plane through p_i (0, 1 or 2 neighbours,
        collinear neighbours, p_i on the hull boundary).  With no neighbours there is nothing
        to mirror and the result is False.
    """
    n, m = mask.shape
    if m == 0:
        return np.zeros(n, dtype=bool)
    ang = np.where(mask, np.arctan2(relative[..., 1], relative[..., 0]), np.inf)
    ang = np.sort(ang, axis=1)
    count = mask.sum(axis=1)
    with np.errstate(invalid="ignore"):
        gaps = np.diff(ang, axis=1)
    valid_gap = np.arange(m - 1)[None, :] < (count[:, None] - 1)
    inner = np.where(valid_gap, gaps, -np.inf).max(axis=1, initial=-np.inf)
    last = np.take_along_axis(ang, np.maximum(count - 1, 0)[:, None], axis=1)[:, 0]
    with np.errstate(invalid="ignore"):
        wrap = np.where(count > 0, ang[:, 0] + _TWO_PI - last, np.inf)
    largest = np.maximum(inner, wrap)
    return (count > 0) & (largest >= math.pi - _GAP_TOL)


# --------------------------------------------------------------------------------------------
# step 3: safe sets


def cell_halfplanes(positions: np.ndarray, params: ControllerParams, *, point_vehicles: bool = False):
    """The half-planes bounding every vehicle's Voronoi cell V_i (steps 1–3).

    Parameters
    ----------
    positions : (N, 2) float array
    params : ControllerParams
    point_vehicles : bool
        Return the paper's cell of point vehicles instead: the real bisectors not moved by the
        radius nor the safety margin (the coverage cell of :func:`coverage_cells`).

    Returns
    -------
    normals : (N, C, 2) float array
        Unit normals n of ``n·(q - p_i) <= b``: the real neighbours' bisectors, then the mirror
        neighbours' (``C = 2M``).
    offsets : (N, C) float array
        ``b`` (m).  Real neighbours: half the distance minus the vehicle radius and the safety
        margin (0 when that is negative but the vehicles are not in contact, negative in
        contact).  Mirror neighbours: ``d/2``, never moved (nothing can collide with a virtual
        neighbour, and moving them would shrink the lattice).  ``inf`` for padding and for
        mirrors that are not created.
    neighbours : (N, M) int array
    count : (N,) int array
    mirrored : (N,) bool array
    """
    normals, safe_off, point_off, nbr, count, mirrored = _halfplanes(positions, params)
    return normals, (point_off if point_vehicles else safe_off), nbr, count, mirrored


def _halfplanes(positions, params, groups=None):
    """Both offset sets of :func:`cell_halfplanes` from one neighbour query: (normals, W_i's
    offsets, the point-vehicle offsets, neighbours, count, mirrored)."""
    nbr, count = find_neighbours(positions, params.R, groups)
    mask = nbr >= 0
    rel = positions[np.where(mask, nbr, 0)] - positions[:, None, :]
    rel = np.where(mask[..., None], rel, 0.0)
    mirrored = needs_mirrors(rel, mask) & bool(params.mirror_neighbours)
    dist = np.linalg.norm(rel, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(mask[..., None], rel / dist[..., None], 0.0)
    # Moved by r + the safety margin: safe sets stay 2 (r + margin) apart, so moves ending
    # anywhere inside them (not only a margin inside along their ray) never touch.  Closer than
    # that but not in contact: b = 0, the vehicle may move away or along, never closer; in
    # contact (< 2r, cars): b < 0, no safe set at all.
    half = 0.5 * dist - params.radius
    safe_real = np.where(half >= 0.0, np.maximum(half - params.safety_margin, 0.0), half - params.safety_margin)
    mirror_off = np.where(mask & mirrored[:, None], 0.5 * params.d, np.inf)
    normals = np.concatenate([unit, -unit], axis=1)
    safe_off = np.concatenate([np.where(mask, safe_real, np.inf), mirror_off], axis=1)
    point_off = np.concatenate([np.where(mask, 0.5 * dist, np.inf), mirror_off], axis=1)
    return normals, safe_off, point_off, nbr, count, mirrored


def _crossings(which, normals, offsets, disc):
    """Boundary points where the binding constraint changes between consecutive rays.

    Between ray k and ray k+1 the two binding lines (or a line and the disc) cross; only the
    few (row, k) where the constraint changes are computed.

    Returns
    -------
    rows, cols : (m,) int arrays
        Where the constraint changes (between ray ``cols`` and the next one).
    theta, radius : (m,) float arrays
        Angle (rad, in [0, 2π)) and distance (m) of the crossing; NaN for parallel lines.
    """
    rows, cols, px, py = _kernels.line_crossings(which, normals, offsets, float(disc))
    return rows, cols, np.mod(np.arctan2(py, px), _TWO_PI), np.hypot(px, py)


def _in_sector(theta, rows, cols, angles):
    """Whether ``theta`` lies between ray ``cols`` and the next ray of row ``rows``."""
    k = angles.shape[1]
    lo = angles[rows, cols]
    hi = angles[rows, (cols + 1) % k] + np.where(cols == k - 1, _TWO_PI, 0.0)
    with np.errstate(invalid="ignore"):
        return np.mod(theta - lo, _TWO_PI) < (hi - lo)


def _prune_constraints(directions, angles, normals, offsets, disc):
    """Drop half-planes that cannot cut the cell, keeping the cell exact.

    The cell of the 8 nearest half-planes contains the true cell.  Its farthest point from p_i
    is a ray end point or a crossing of two boundary lines between rays; a half-plane whose line
    is farther than that is redundant.  In a lattice this removes all but the nearest shell.

    Returns (normals, offsets, columns): every row sorted by offset and cut to the widest row's
    need; ``columns`` (N,) how many of its own a row needs (at least 8), or None when nothing was
    pruned.  The columns past a row's need lie beyond its bound, so along any ray they cross
    either farther than a needed line (never binding; ties go to the lower column anyway) or
    beyond the disc, where every extent is cut to the disc and no binding line is recorded:
    reading only a row's own columns gives the same extents, bit for bit, at the cost of the
    row's need instead of the flock's widest (one vehicle on the edge of a 20-vehicle flock
    needs 36 where the others need 8).
    """
    n, c = offsets.shape
    first = 8
    # Sorting every row (even when nothing is pruned) makes the column order, and so the
    # argmax tie-breaks between coinciding lines, a function of the row alone: a stable sort
    # keeps real neighbours before mirrors and both in neighbour order, whatever the padding.
    order = np.argsort(offsets, axis=1, kind="stable")
    normals = np.take_along_axis(normals, order[..., None], axis=1)
    offsets = np.take_along_axis(offsets, order, axis=1)
    if c <= first:
        return normals, offsets, None
    ext, which = halfplane_extent(directions, normals[:, :first], offsets[:, :first], with_index=True)
    which = np.where(ext < disc, which, -1)
    rows, cols, theta, radius = _crossings(which, normals[:, :first], offsets[:, :first], disc)
    trusted = np.isfinite(radius) & _in_sector(theta, rows, cols, angles)
    bound = np.minimum(ext, disc).max(axis=1)
    np.maximum.at(bound, rows, np.where(trusted, np.minimum(radius, disc), np.inf))
    needed = (offsets < bound[:, None]).sum(axis=1)
    keep = max(first, int(needed.max()))
    return normals[:, :keep], offsets[:, :keep], np.maximum(needed, first)


def _obstacle_extent(positions, directions, limit, nav, rows=None, owners=None):
    """Visibility ray lengths among the motion obstacle, (n, K); inf where clear to ``limit``.
    ``owners``: the vehicle of each of ``rows`` (for its map), when rows index a sub-batch."""
    n, k = directions.shape[:2]
    if rows is None:
        rows = np.arange(n)
    origins = np.repeat(positions[rows], k, axis=0)
    dirs = directions[rows].reshape(-1, 2)
    t_max = np.full(len(origins), limit)
    hit = nav.ray_cast(origins, dirs, t_max, np.repeat(rows if owners is None else owners, k))
    return hit.reshape(len(rows), k)


def _near_obstacles(positions, nav, reach):
    """(N,) bool: whether the motion obstacle may be within ``reach`` of each vehicle."""
    return nav.clearance(positions) <= reach + 2.0 * nav.resolution


def _polar_cells(positions, normals, offsets, disc, nav, n_rays):
    """Polar form of ``{n·(q - p_i) <= b} ∩ S_i ∩ B_disc(p_i)`` for every row: ``n_rays``
    uniform rays plus one ray through every vertex of the polygonal part.

    Returns (angles, directions, extent, normals, offsets, near): the pruned half-planes and
    whether visibility rays were cast, see :class:`SafeSets`."""
    n = len(positions)
    k = int(n_rays)
    base = (np.arange(k) + 0.5) * (_TWO_PI / k)  # half-step offset keeps rays off the axes
    base_dirs = np.broadcast_to(np.stack([np.cos(base), np.sin(base)], axis=1), (n, k, 2))
    base_angles = np.broadcast_to(base, (n, k))
    normals, offsets, columns = _prune_constraints(base_dirs, base_angles, normals, offsets, disc)
    base_ext, which = halfplane_extent(base_dirs, normals, offsets, with_index=True, columns=columns)
    which = np.where(base_ext < disc, which, -1)
    # Rays through the cell's vertices make the polar polygon exact for polygonal cells; a
    # crossing that is not a vertex (several edges between two rays) only adds a harmless ray.
    rows, cols, theta, _ = _crossings(which, normals, offsets, disc)
    keep_vertex = np.isfinite(theta) & _in_sector(theta, rows, cols, base_angles)
    rows, cols, theta = rows[keep_vertex], cols[keep_vertex], theta[keep_vertex]
    extra = np.full((n, k), np.inf)
    extra[rows, cols] = theta
    extra_ext = np.full((n, k), np.inf)
    if rows.size:
        vdir = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        extra_ext[rows, cols] = halfplane_extent(vdir[:, None, :], normals[rows], offsets[rows],
                                                 columns=None if columns is None else columns[rows])[:, 0]
    # in angle order; padding repeats the last ray (zero-area triangles)
    angles, cell_ext = _kernels.merge_vertex_rays(base, base_ext, extra, extra_ext)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=2)
    extent = np.minimum(cell_ext, disc)
    near = _near_obstacles(positions, nav, disc)
    rows = np.flatnonzero(near)
    if rows.size:
        vis = _obstacle_extent(positions, directions, disc, nav, rows)
        extent[rows] = np.minimum(extent[rows], vis)
    return angles, directions, extent, normals, offsets, near, columns


def compute_safe_sets(positions, nav, params: ControllerParams, *, halfplanes=None, maps=None,
                      groups=None) -> SafeSets:
    """W_i = V_i ∩ S_i ∩ B_{R/2 - r}(p_i) for every vehicle, in polar form.

    Parameters
    ----------
    positions : (N, 2) float array
        Vehicle positions (m), already validated.
    nav : NavigationFunction
        Supplies the motion obstacle (its grid of valid cells) for S_i.
    params : ControllerParams
    halfplanes : optional
        :func:`cell_halfplanes`' result at these positions, when the caller already has it.
    maps, groups : optional
        As in :func:`flock_step` (a vector env's flocks in one call).

    Returns
    -------
    SafeSets
    """
    nav = Terrain(nav, maps)
    if halfplanes is None:
        halfplanes = _halfplanes(positions, params, groups)
        halfplanes = halfplanes[:2] + halfplanes[3:]
    normals, offsets, nbr, count, mirrored = halfplanes
    angles, directions, extent, normals, offsets, near, columns = _polar_cells(
        positions, normals, offsets, params.disc_radius, nav, params.n_rays
    )
    # A vehicle closer than 2r to a neighbour (cars in contact) has no safe set: it stands still
    # until the others make room.
    extent = np.where(_in_contact(offsets)[:, None], 0.0, np.maximum(extent, 0.0))
    return SafeSets(
        positions=positions,
        angles=angles,
        directions=directions,
        extent=extent,
        neighbours=nbr,
        neighbour_count=count,
        mirrored=mirrored,
        normals=normals,
        offsets=offsets,
        visible_limited=near,
        maps=nav.maps,
        columns=columns,
    )


def coverage_cells(positions, nav, params: ControllerParams, *, halfplanes=None, maps=None,
                   groups=None) -> np.ndarray:
    """The cells the weighted centroid is taken over: the paper's ``V_i ∩ S_i ∩ B_{R/2}(p_i)``
    of *point* vehicles (bisectors not moved by the radius nor the safety margin, disc R/2).

    The vehicle radius is our extension (the paper's vehicles are points).  It moves the
    bisectors of W_i, which bounds the step (safety, Prop. 4.1); taking the centroid over W_i
    as well would make every cell of a lattice shrink by r and the formation contract to
    spacing d - r (and with mirrors, vehicles on the flock's edge lean inwards).  Taken over
    this cell, the centroid is the paper's, and the lattice spacing is d for every radius.
    (:func:`flock_step` falls back to W_i's centroid where this one lies outside W_i.)

    Parameters
    ----------
    positions : (N, 2) float array
    nav : NavigationFunction
    params : ControllerParams
    halfplanes : optional
        ``cell_halfplanes(positions, params, point_vehicles=True)``, when the caller has it.

    Returns
    -------
    (N, K, 2) float array
        Star-polygon vertices relative to p_i (as :attr:`SafeSets.vertices`).
    """
    nav = Terrain(nav, maps)
    if halfplanes is None:
        normals, _, point_off, nbr, count, mirrored = _halfplanes(positions, params, groups)
        halfplanes = (normals, point_off, nbr, count, mirrored)
    normals, offsets, *_ = halfplanes
    _, directions, extent, *_ = _polar_cells(positions, normals, offsets, 0.5 * params.R, nav, params.n_rays)
    return directions * np.maximum(extent, 0.0)[:, :, None]


def _towards(safe, points, nav, params, rows=None):
    """Distance, unit direction and exact W_i extent from p_i towards ``points[rows]``:
    ((n,), (n, 2), (n,)); a zero distance gets the direction (1, 0)."""
    rows = np.arange(len(points)) if rows is None else rows
    rel = points[rows] - safe.positions[rows]
    dist = np.linalg.norm(rel, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        udir = np.where(dist[:, None] > 0, rel / dist[:, None], [1.0, 0.0])
    return dist, udir, ray_extent(safe, rows, udir[:, None, :], nav, params)[:, 0]


def _pad_rays(vertices: np.ndarray, width: int) -> np.ndarray:
    """(n, K, 2) polar vertices padded to ``width`` >= K rays by repeating the last one (zero-area
    fan triangles, as in :func:`compute_safe_sets`)."""
    k = vertices.shape[1]
    if k == width:
        return vertices
    return np.concatenate([vertices, np.repeat(vertices[:, -1:], width - k, axis=1)], axis=1)


def _in_contact(offsets: np.ndarray) -> np.ndarray:
    """(N,) whether a vehicle is closer than 2r to a neighbour (a negative half-plane offset)."""
    return (offsets < 0.0).any(axis=1)


def ray_extent(safe: SafeSets, rows: np.ndarray, directions: np.ndarray, nav, params) -> np.ndarray:
    """Exact length of W_i along arbitrary rays.

    Parameters
    ----------
    rows : (n,) int array
        Vehicle index of each batch row.
    directions : (n, J, 2) float array
        Unit directions, J per row.

    Returns
    -------
    (n, J) float array of ray lengths (m).
    """
    nav = Terrain(nav, safe.maps)
    ext = halfplane_extent(directions, safe.normals[rows], safe.offsets[rows],
                           columns=None if safe.columns is None else safe.columns[rows])
    ext = np.minimum(ext, params.disc_radius)
    near = safe.visible_limited[rows]
    if near.any():
        sub = np.flatnonzero(near)
        vis = _obstacle_extent(safe.positions[rows], directions, params.disc_radius, nav, sub, owners=rows[sub])
        ext[sub] = np.minimum(ext[sub], vis)
    ext = np.where(_in_contact(safe.offsets[rows])[:, None], 0.0, ext)
    return np.maximum(ext, 0.0)


@functools.lru_cache(maxsize=8)
def _sector_directions(m: int, sub_rays: int):
    """Unit vectors of the M sector edges (M, 2) and of the M·sub_rays rays across them."""
    ang = (_TWO_PI / m) * np.arange(m)
    edges = np.ascontiguousarray(np.stack([np.cos(ang), np.sin(ang)], axis=1))
    a = (_TWO_PI / (m * sub_rays)) * np.arange(m * sub_rays)
    rays = np.ascontiguousarray(np.stack([np.cos(a), np.sin(a)], axis=1))
    edges.flags.writeable = False
    rays.flags.writeable = False
    return edges, rays


def _least_over_sectors(lengths: np.ndarray) -> np.ndarray:
    """(n, M) least of (n, M, S) ray lengths per sector (the S rays of :func:`_sector_directions`
    from its first edge), the next sector's first ray (its far edge) included."""
    return np.minimum(lengths.min(axis=2), np.roll(lengths[:, :, 0], -1, axis=1))


def sector_extent(safe: SafeSets, nav, params, n_sectors: int, sub_rays: int = 4) -> np.ndarray:
    """Lower bounds of W_i's ray lengths (:func:`ray_extent`) over angular sectors.

    Sector j holds the directions from angle 2πj/M to 2π(j+1)/M (M = ``n_sectors``).  Returns
    (N, M) ``bound`` with ``bound[i, j] <= ray_extent(i, u)`` for every direction u of sector j:
    exact for the half-planes (the Voronoi cell's and mirror neighbours' lines: a line's ray
    length is least at the sector's direction nearest its normal) and the disc; for the obstacle
    part (vehicles whose W_i the obstacles cut) the least of ``sub_rays + 1`` visibility rays
    across the sector, edges included — where an obstacle corner points into W_i between two of
    them it over-reaches by the corner's depth over their gap.  The safety shield of the car
    tracker tests points against it every physics step (a table look-up instead of a ray cast).
    """
    m = int(n_sectors)
    edges, rays = _sector_directions(m, int(sub_rays))
    columns = np.zeros(0, dtype=np.intp) if safe.columns is None else np.asarray(safe.columns, dtype=np.intp)
    bound = _kernels.halfplane_sector_bound(np.asarray(safe.normals, dtype=float),
                                            np.asarray(safe.offsets, dtype=float), columns, edges)
    bound = np.minimum(bound, params.disc_radius)
    near = np.flatnonzero(safe.visible_limited)
    if len(near):
        dirs = np.broadcast_to(rays, (len(near),) + rays.shape)
        vis = _obstacle_extent(safe.positions[near], dirs, params.disc_radius, Terrain(nav, safe.maps),
                               owners=near).reshape(len(near), m, int(sub_rays))
        bound[near] = np.minimum(bound[near], _least_over_sectors(vis))
    bound = np.where(_in_contact(safe.offsets)[:, None], 0.0, bound)
    return np.maximum(bound, 0.0)


# --------------------------------------------------------------------------------------------
# steps 4–5: centroid and problem (3)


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


def flock_step(positions, nav, params: ControllerParams, *, validate: bool = True, maps=None,
               groups=None) -> FlockStep:
    """One synchronous update of the coordination algorithm for the whole flock.

    Parameters
    ----------
    positions : (N, 2) array_like
        Current positions p_i(k) (m).
    nav : NavigationFunction or NavigationStack
        The navigation function f (its grid also gives the motion obstacle for S_i); a
        :class:`~voroflock_env.navigation.NavigationStack` with ``maps`` for several maps.
    params : ControllerParams
    validate : bool
        Check the configuration first (see :func:`validate_positions`).
    maps : (N,) int array, optional
        Each vehicle's map slot in the NavigationStack ``nav``.
    groups : (N,) int array, optional
        Each vehicle's flock: several independent flocks (a vector env's copies, on one map or
        on a stack) in one call.  Neighbours never cross groups, so every vehicle's result is
        the one its flock gets alone, bit for bit: the decentralised algorithm, batched.

    With ``params.progress == "descent"`` stalled steps are replaced by the progress rule (see
    the module docstring); ``fast_path`` is then False for them and ``stall_cause`` describes
    the final step.

    Returns
    -------
    FlockStep
        Next positions and per-vehicle diagnostics.
    """
    nav = Terrain(nav, maps)
    if validate:
        p = validate_positions(positions, nav.nav, params.radius, maps=nav.maps, groups=groups)
    else:
        p = np.asarray(positions, dtype=float)
    n = len(p)
    normals, safe_off, point_off, nbr, count, mirrored = _halfplanes(p, params, groups)
    safe = compute_safe_sets(p, nav, params, halfplanes=(normals, safe_off, nbr, count, mirrored))
    f0 = nav.value(p)
    f_limit = f0 - params.epsilon
    # shift by f(p_i): exp(-k (f - f_i)) cannot underflow inside W_i (|f - f_i| <= √2 R/2)
    exponent = GridExponent(nav, f0, float(params.k))

    if params.centroid_cell == "point":
        cover = coverage_cells(p, nav, params, halfplanes=(normals, point_off, nbr, count, mirrored))
    else:
        cover = safe.vertices
    centroid, _ = fan_centroid(p, drop_collinear_vertices(cover), exponent, params.quadrature)
    cdist, cdir, ext_c = _towards(safe, centroid, nav, params)
    if params.centroid_cell == "point":
        # A point-cell centroid outside W_i (a crowd pressed together by a steep density, where
        # the point cells reach r past W_i's bisectors) would send the vehicle to W_i's edge,
        # step after step, until the crowd packs at 2r and jams: there the centroid of W_i itself
        # is taken (always inside W_i, as in the paper, whose W_i is the whole cell).
        outside = np.flatnonzero(~(cdist < ext_c))
        if outside.size:
            own, _ = fan_centroid(p[outside], drop_collinear_vertices(safe.vertices[outside]),
                                  GridExponent(nav, f0, float(params.k), outside), params.quadrature)
            centroid[outside] = own
            width = max(cover.shape[1], safe.vertices.shape[1])
            cover = _pad_rays(cover, width)
            cover[outside] = _pad_rays(safe.vertices[outside], width)
            cdist[outside], cdir[outside], ext_c[outside] = _towards(safe, centroid, nav, params, outside)
    # fast path: the closest point of B_{u_max}(p_i) to the target p_i + g (C - p_i); with g = 1
    # that is the centroid, whose ray was just cast
    if params.step_gain == 1.0:
        target = centroid
    else:
        target = p + params.step_gain * (centroid - p)
        cdist, cdir, ext_c = _towards(safe, target, nav, params)
    t = np.minimum(cdist, params.u_max)
    q_fast = p + t[:, None] * cdir
    f_fast = nav.value(q_fast)
    fast = (t > 0) & (t <= _usable(ext_c, params)) & (f_fast < f_limit)
    nxt, feasible = _accept_or_solve(safe, fast, q_fast, target, f_limit, nav, params)
    replaced = np.zeros(n, dtype=bool)
    if params.progress == "descent":
        nxt, feasible, fast, replaced = _progress(safe, nxt, feasible, fast, target, f0, nav, params)
    f1 = nav.value(nxt)
    return FlockStep(
        next_positions=nxt,
        centroid=centroid,
        feasible=feasible,
        fast_path=fast,
        neighbour_count=safe.neighbour_count,
        mirrored=safe.mirrored,
        area=safe.area,
        f_before=f0,
        f_after=f1,
        stall_cause=stall_causes(safe, nxt, feasible, target, f0, nav, params),
        safe_sets=safe,
        coverage=cover,
        progress_rule=replaced,
    )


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


def is_settled(step_norms_history, tolerance: float, steps: int) -> bool:
    """Stopping rule: every vehicle moved less than ``tolerance`` (m) in each of the last
    ``steps`` updates.  ``step_norms_history`` is a sequence of (N,) arrays, newest last."""
    if len(step_norms_history) < steps:
        return False
    return all(float(np.max(s, initial=0.0)) < tolerance for s in step_norms_history[-steps:])


class VoronoiController:
    """The coordination algorithm bound to a navigation function and parameters.

    A thin convenience around :func:`flock_step`; holds no state between steps, so the same
    object can drive any number of flocks.
    """

    def __init__(self, nav, params: ControllerParams | None = None) -> None:
        self.nav = nav
        self.params = params if params is not None else ControllerParams()

    def step(self, positions, *, validate: bool = True) -> FlockStep:
        """See :func:`flock_step`."""
        return flock_step(positions, self.nav, self.params, validate=validate)

    def safe_sets(self, positions) -> SafeSets:
        """W_i for every vehicle (see :func:`compute_safe_sets`)."""
        p = validate_positions(positions, self.nav, self.params.radius)
        return compute_safe_sets(p, self.nav, self.params)
