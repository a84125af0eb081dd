"""Steps 4–5 for the whole flock: :func:`flock_step` (centroid, problem (3), the progress rule)
and its result :class:`FlockStep`; the configuration check, the stopping rule and
:class:`VoronoiController`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigurationError
from ..geometry import candidate_pairs, drop_collinear_vertices
from .cell import SafeSets, compute_safe_sets, coverage_cells, ray_extent
from .neighbours import HalfplaneLists
from .params import ControllerParams
from .progress import _progress, stall_causes
from .solve import _accept_or_solve, _usable
from .terrain import GridExponent, Terrain, grid_fan_centroid

__all__ = ["FlockStep", "flock_step", "validate_positions", "is_settled", "VoronoiController"]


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



def validate_positions(positions, nav=None, radius: float = 0.0, *, maps=None, groups=None) -> np.ndarray:
    """Check a configuration and return it as an (N, 2) float64 array.

    ``maps`` (with a NavigationStack for ``nav``) and ``groups`` as in :func:`flock_step`:
    vehicles of different groups never meet.

    Raises
    ------
    ConfigurationError
        Wrong shape, a non-finite coordinate, two vehicles closer than ``2 radius`` (or at one
        point), or a vehicle outside the navigation function's admissible region (inside or
        too close to an obstacle, or outside the map).  The message names the vehicle index and
        its value.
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
    lists = HalfplaneLists(p, params, groups)
    if lists.ordered:  # the sorted half-planes straight from the lists (no (N, 2M) tables)
        safe_planes = (None, None, lists.neighbours, lists.count, lists.mirrored, lists.source("safe"))
        point_planes = (None, None, lists.neighbours, lists.count, lists.mirrored, lists.source("point"))
    else:
        normals, safe_off = lists.table("safe")
        point_planes = (normals, lists.table("point", normals=False)[1], lists.neighbours, lists.count,
                        lists.mirrored)
        safe_planes = (normals, safe_off) + point_planes[2:]
    safe = compute_safe_sets(p, nav, params, halfplanes=safe_planes)
    f0 = nav.value(p)
    f_limit = f0 - params.epsilon
    # shift by f(p_i): exp(-k (f - f_i)) cannot underflow inside W_i (|f - f_i| <= √2 R/2)
    exponent = GridExponent(nav, f0, float(params.k))

    if params.centroid_cell == "point":
        cover = coverage_cells(p, nav, params, halfplanes=point_planes)
    else:
        cover = safe.vertices
    centroid, _ = grid_fan_centroid(p, drop_collinear_vertices(cover), exponent, params.quadrature)
    cdist, cdir, ext_c = _towards(safe, centroid, nav, params)
    if params.centroid_cell == "point":
        # A point-cell centroid outside W_i (a crowd pressed together by a steep density, where
        # the point cells reach r past W_i's bisectors) would send the vehicle to W_i's edge,
        # step after step, until the crowd packs at 2r and jams: there the centroid of W_i itself
        # is taken (always inside W_i, as in the paper, whose W_i is the whole cell).
        outside = np.flatnonzero(~(cdist < ext_c))
        if outside.size:
            own, _ = grid_fan_centroid(p[outside], drop_collinear_vertices(safe.vertices[outside]),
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
