"""The navigation function of one map, :class:`NavigationFunction`: its construction (free
space, grid, blocking, grid values) and its queries (see the package docstring)."""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
import shapely
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import MultiPolygon, Polygon, box

from .._lazy import navigation_kernels as _kernels
from ..errors import ConfigError, GoalError
from .grid import _grid_eval, _grid_local

_ZERO_SLOT = np.zeros(1, dtype=np.intp)  # one map for every point (per = n)

__all__ = ["NavigationFunction"]

#: Segments per quarter circle of the polygonal obstacle inflation.
_QUAD_SEGS = 16
#: Buffer distance factor making the polygonal inflation circumscribe the exact disc sum.
_CIRCUMSCRIBE = 1.0 / math.cos(math.pi / (4 * _QUAD_SEGS))
#: Largest grid accepted (nodes); protects against absurd resolutions.
_MAX_NODES = 60_000_000


def _check_positive_finite(name: str, value: Any, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        what = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be finite and {what} (metres), got {value!r}")
    return v


def _as_polygon_list(obstacles: Iterable[Any], what: str = "obstacles") -> list:
    if isinstance(obstacles, (Polygon, MultiPolygon)):
        obstacles = [obstacles]
    out = []
    try:
        items = list(obstacles)
    except TypeError:
        raise ConfigError(
            f"{what} must be an iterable of shapely Polygons, got {obstacles!r}") from None
    for k, g in enumerate(items):
        if not isinstance(g, (Polygon, MultiPolygon)):
            raise ConfigError(
                f"{what}[{k}] must be a shapely Polygon or MultiPolygon, got {type(g).__name__}")
        if g.is_empty:
            continue
        if not g.is_valid:
            raise ConfigError(f"{what}[{k}] is not a valid polygon: {shapely.is_valid_reason(g)}")
        if not np.all(np.isfinite(shapely.get_coordinates(g))):
            raise ConfigError(f"{what}[{k}] has non-finite coordinates")
        out.append(g)
    return out


def _in_edge_hull(x0: float, y0: float, x1: float, y1: float, h2: float, px: float,
                  py: float) -> bool:
    """Whether (px, py), inside the bounding box of the hull of the squares of half-side ``h2``
    at the ends of segment (x0, y0) -> (x1, y1) (the compiled pass checked that exactly), is
    on its two slanted sides, in exact rational arithmetic on the corners as doubles round
    them.  Decides what ``_kernels.block_edge_hulls`` leaves undecided."""
    from fractions import Fraction as Q

    ox = h2 if y1 > y0 else -h2
    oy = -h2 if x1 > x0 else h2

    def orient(sign):
        ux, uy = Q(x0 + sign * ox), Q(y0 + sign * oy)     # the double corner, then exact
        vx, vy = Q(x1 + sign * ox), Q(y1 + sign * oy)
        return (vx - ux) * (Q(py) - uy) - (vy - uy) * (Q(px) - ux)

    return orient(1.0) >= 0 and orient(-1.0) <= 0



class NavigationFunction:
    r"""Grid navigation function with min-plus L1 interpolation (see the module docstring).

    Parameters
    ----------
    bounds : sequence of 4 floats
        ``(xmin, ymin, xmax, ymax)`` of the map, in m.  The map boundary is an obstacle.
    goal : array_like, shape (2,)
        Goal point ``p*`` in m.  Must lie in the bounds and on a free node.
    obstacles : iterable of shapely Polygon or MultiPolygon, optional
        Known obstacles (may be non-convex and have holes), in m.
    resolution : float, optional
        Grid spacing ``h`` in m (default 0.1).
    inflation : float, optional
        Vehicle radius ``r >= 0`` in m; obstacles are grown by it and the bounds shrunk by it.
    connectivity : {4, 8}, optional
        Grid neighbourhood.  4 (default) is the paper's choice and the only one with the
        constant-gradient / no-local-minimum guarantees; 8 uses bilinear interpolation.

    Raises
    ------
    ConfigError
        Malformed ``bounds``, ``resolution``, ``inflation``, ``connectivity`` or obstacles.
    GoalError
        Goal outside the bounds, inside an inflated obstacle or on a blocked node.

    Attributes
    ----------
    origin : tuple of float
        ``(x0, y0)``: position (m) of node ``(0, 0)``; node ``(i, j)`` is at
        ``(x0 + i h, y0 + j h)`` (computed internally as ``goal + (i - i_g, j - j_g) h``).
    resolution : float
        ``h`` in m.
    shape : tuple of int
        ``(nx, ny)``: number of nodes along x and y.
    goal_index : tuple of int
        ``(i_g, j_g)``: node index of the goal.
    """

    # ------------------------------------------------------------------ construction
    def __init__(self, bounds, goal, obstacles=(), *, resolution: float = 0.1,
                 inflation: float = 0.0, connectivity: int = 4) -> None:
        h = _check_positive_finite("resolution", resolution)
        r = _check_positive_finite("inflation", inflation, allow_zero=True)
        if isinstance(connectivity, bool) or connectivity not in (4, 8):
            raise ConfigError(f"connectivity must be 4 or 8, got {connectivity!r}")
        try:
            b = np.asarray(bounds, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"bounds must be (xmin, ymin, xmax, ymax), got {bounds!r}") from None
        if b.shape != (4,) or not np.all(np.isfinite(b)) or not (b[0] < b[2] and b[1] < b[3]):
            raise ConfigError(
                f"bounds must be 4 finite numbers (xmin, ymin, xmax, ymax) with xmin < xmax and "
                f"ymin < ymax (m), got {bounds!r}")
        try:
            g = np.asarray(goal, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"goal must be a point (x, y), got {goal!r}") from None
        if g.shape != (2,):
            raise ConfigError(f"goal must have shape (2,), got shape {g.shape}")
        xmin, ymin, xmax, ymax = (float(v) for v in b)
        gx, gy = float(g[0]), float(g[1])
        if not (np.all(np.isfinite(g)) and xmin <= gx <= xmax and ymin <= gy <= ymax):
            raise GoalError(
                f"goal ({gx:g}, {gy:g}) is outside the map bounds "
                f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}]")

        self.bounds = (xmin, ymin, xmax, ymax)
        self.goal = np.array([gx, gy])
        self.goal.flags.writeable = False
        self.resolution = h
        self.inflation = r
        self.connectivity = int(connectivity)

        # Grid aligned to the goal and covering the bounds (tolerance avoids spurious nodes).
        eps = 1e-9
        i_lo = math.floor((xmin - gx) / h + eps)
        i_hi = math.ceil((xmax - gx) / h - eps)
        j_lo = math.floor((ymin - gy) / h + eps)
        j_hi = math.ceil((ymax - gy) / h - eps)
        nx, ny = i_hi - i_lo + 1, j_hi - j_lo + 1
        if nx * ny > _MAX_NODES:
            raise ConfigError(
                f"resolution {resolution!r} gives a {nx} x {ny} grid (> {_MAX_NODES} nodes); "
                f"use a coarser resolution")
        self.shape = (nx, ny)
        self.goal_index = (-i_lo, -j_lo)
        self.node_x = gx + (np.arange(nx) - self.goal_index[0]) * h
        self.node_y = gy + (np.arange(ny) - self.goal_index[1]) * h
        self.node_x.flags.writeable = False
        self.node_y.flags.writeable = False
        self.origin = (float(self.node_x[0]), float(self.node_y[0]))

        # Frame: the closed complement of the open shrunk box, within a slightly larger box.
        self._margin = 2.0 * h + r
        m = self._margin
        outer = box(xmin - m, ymin - m, xmax + m, ymax + m)
        if xmin + r < xmax - r and ymin + r < ymax - r:
            self._frame = outer.difference(box(xmin + r, ymin + r, xmax - r, ymax - r))
        else:
            self._frame = outer

        self._obstacle_list: list = []
        self._inflated_parts: list = []
        self._clear_caches()
        self._commit(self._build(_as_polygon_list(obstacles)))

    def _clear_caches(self) -> None:
        self._clearance = None
        self._motion_obstacle = None
        self._obstacles_union = None
        self._inflated_union = None
        self._tables = None

    def copy(self) -> "NavigationFunction":
        """An independent NavigationFunction of the same map, at the cost of a dict copy: the
        grids are read-only and shared, and :meth:`add_obstacles` on either replaces that one's
        grids (and clears its caches) without touching the other's."""
        new = object.__new__(NavigationFunction)
        new.__dict__.update(self.__dict__)
        return new

    def _inflate(self, polys: list) -> list:
        """Inflate polygons by the vehicle radius; returns the list of polygon parts."""
        r = self.inflation
        parts = []
        for p in polys:
            q = p.buffer(r * _CIRCUMSCRIBE, quad_segs=_QUAD_SEGS) if r > 0 else p
            parts.extend(shapely.get_parts(q).tolist())
        return [q for q in parts if not q.is_empty]

    def _blocked_by_frame(self) -> np.ndarray:
        h2 = 0.5 * self.resolution
        xmin, ymin, xmax, ymax = self.bounds
        r = self.inflation
        bx = (self.node_x - h2 <= xmin + r) | (self.node_x + h2 >= xmax - r)
        by = (self.node_y - h2 <= ymin + r) | (self.node_y + h2 >= ymax - r)
        return bx[:, None] | by[None, :]

    def _block_parts(self, blocked: np.ndarray, parts: list) -> None:
        """Mark nodes whose closed square meets one of the polygon ``parts`` (in place).

        A node is blocked iff it lies in the Minkowski sum of a part and its square: inside the
        part (compiled even-odd pass), or in the convex hull of the squares at an edge's two ends
        (compiled hull pass, exact on the corners as numpy rounds them; the few tests its error
        bound cannot certify are decided here in rational arithmetic).  Was shapely's union of
        each part with its edge hulls and a point-in-polygon test per node: 47.6 ms per map,
        now 0.55; the same blocked sets on the built-in maps and 1,207 generated ones, and the
        definition's where the union's overlay rounded a touching corner away
        (tests/test_kernels.py)."""
        if not parts:
            return
        h2 = 0.5 * self.resolution
        rings, ring_part = shapely.get_rings(np.asarray(parts, dtype=object), return_index=True)
        coords, ring_of_pt = shapely.get_coordinates(rings, return_index=True)
        same = ring_of_pt[:-1] == ring_of_pt[1:]
        a = np.ascontiguousarray(coords[:-1][same])
        c = np.ascontiguousarray(coords[1:][same])
        edge_part = ring_part[ring_of_pt[:-1][same]]          # non-decreasing: rings in part order
        part_start = np.searchsorted(edge_part, np.arange(len(parts) + 1))
        x, y = self.node_x, self.node_y
        ax, ay, cx, cy = a[:, 0].copy(), a[:, 1].copy(), c[:, 0].copy(), c[:, 1].copy()
        _kernels.block_interiors(blocked, x, y, ax, ay, cx, cy, part_start)
        undecided = np.empty((256, 3), dtype=np.int64)
        while True:
            n = _kernels.block_edge_hulls(blocked, x, y, ax, ay, cx, cy, h2, undecided)
            if n <= len(undecided):
                break
            undecided = np.empty((2 * n, 3), dtype=np.int64)   # the pass is idempotent
        for i, j, e in undecided[:n]:
            if not blocked[i, j] and _in_edge_hull(ax[e], ay[e], cx[e], cy[e], h2, x[i], y[j]):
                blocked[i, j] = True

    def _build(self, obstacle_list: list) -> dict:
        """Compute blocking, grid values and cell tables for ``obstacle_list``."""
        parts = self._inflate(obstacle_list)
        blocked = self._blocked_by_frame()
        self._block_parts(blocked, parts)
        ig, jg = self.goal_index
        if blocked[ig, jg]:
            gx, gy = self.goal
            xmin, ymin, xmax, ymax = self.bounds
            r = self.inflation
            inside = any(shapely.intersects_xy(p, gx, gy) for p in parts)
            if inside or not (xmin + r < gx < xmax - r and ymin + r < gy < ymax - r):
                why = (f"inside an obstacle inflated by the vehicle radius {self.inflation:g} m "
                       f"(or within that radius of the map boundary)")
            else:
                why = (f"too close to an inflated obstacle or the boundary: its grid node's square "
                       f"of side h = {self.resolution:g} m meets the inflated obstacle set")
            raise GoalError(f"goal ({gx:g}, {gy:g}) is {why}")
        if self.connectivity == 4:
            F = self._bfs4(blocked)
        else:
            F = self._dijkstra8(blocked)
        finite = np.isfinite(F)
        valid = finite[:-1, :-1] & finite[1:, :-1] & finite[:-1, 1:] & finite[1:, 1:]
        corners = np.stack([F[:-1, :-1], F[1:, :-1], F[:-1, 1:], F[1:, 1:]], axis=-1)
        corners = np.ascontiguousarray(corners.reshape(-1, 4))
        # padded table: vp[i+1, j+1] = valid[i, j]; cells -1 and nx-1 are invalid.
        vp = np.zeros((valid.shape[0] + 2, valid.shape[1] + 2), dtype=bool)
        vp[1:-1, 1:-1] = valid
        for arr in (blocked, F, valid, corners, vp):
            arr.flags.writeable = False
        return dict(obstacle_list=list(obstacle_list), parts=parts, blocked=blocked, F=F,
                    valid=valid, corners=corners, valid_padded=vp)

    def _commit(self, state: dict) -> None:
        self._obstacle_list = state["obstacle_list"]
        self._inflated_parts = state["parts"]
        self._blocked = state["blocked"]
        self._F = state["F"]
        self._valid = state["valid"]
        self._corners = state["corners"]
        self._valid_padded = state["valid_padded"]
        self._clear_caches()

    def _bfs4(self, blocked: np.ndarray) -> np.ndarray:
        """Breadth-first levels on the 4-neighbour graph (unit cost h), compiled."""
        nx, ny = self.shape
        S = ny + 2
        open_ = np.zeros((nx + 2, S), dtype=bool)
        open_[1:-1, 1:-1] = ~blocked
        start = (self.goal_index[0] + 1) * S + self.goal_index[1] + 1
        level = _kernels.bfs4_levels(open_.ravel(), start, S)
        level = level.reshape(nx + 2, S)[1:-1, 1:-1]
        return np.where(level >= 0, level * self.resolution, np.inf)

    def _dijkstra8(self, blocked: np.ndarray) -> np.ndarray:
        """Dijkstra on the 8-neighbour graph (costs h, √2 h, no corner cutting)."""
        nx, ny = self.shape
        h = self.resolution
        free = ~blocked
        idx = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, w = [], [], []

        def add(mask, a, b, cost):
            rows.append(a[mask])
            cols.append(b[mask])
            w.append(np.full(int(mask.sum()), cost))

        add(free[:-1, :] & free[1:, :], idx[:-1, :], idx[1:, :], h)
        add(free[:, :-1] & free[:, 1:], idx[:, :-1], idx[:, 1:], h)
        side = free[1:, :-1] & free[:-1, 1:]
        add(free[:-1, :-1] & free[1:, 1:] & side, idx[:-1, :-1], idx[1:, 1:], math.sqrt(2) * h)
        side2 = free[:-1, :-1] & free[1:, 1:]
        add(free[:-1, 1:] & free[1:, :-1] & side2, idx[:-1, 1:], idx[1:, :-1], math.sqrt(2) * h)
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        G = coo_matrix((np.concatenate(w), (r, c)), shape=(nx * ny, nx * ny)).tocsr()
        start = self.goal_index[0] * ny + self.goal_index[1]
        F = dijkstra(G, directed=False, indices=start).reshape(nx, ny)
        F[blocked] = np.inf
        return F

    # ------------------------------------------------------------------ public arrays
    @property
    def node_values(self) -> np.ndarray:
        """Grid values ``F``, shape (nx, ny), float64, m; ``inf`` at blocked/unreachable nodes."""
        return self._F

    @property
    def blocked(self) -> np.ndarray:
        """Blocked nodes (supercover rule), shape (nx, ny), bool."""
        return self._blocked

    @property
    def valid_cells(self) -> np.ndarray:
        """Cells whose 4 corners have finite ``F``, shape (nx-1, ny-1), bool.

        Cell ``(i, j)`` is the closed square with corners nodes ``(i, j)`` and ``(i+1, j+1)``.
        """
        return self._valid

    @property
    def obstacles(self):
        """Union of the known (un-inflated) obstacles, a shapely geometry (possibly empty)."""
        if self._obstacles_union is None:
            self._obstacles_union = (shapely.union_all(self._obstacle_list)
                                     if self._obstacle_list else Polygon())
        return self._obstacles_union

    @property
    def inflated_obstacles(self):
        """Inflated obstacle set ``O`` (obstacles grown by ``r`` ∪ boundary frame), shapely.

        The frame is the closed complement of the bounds box shrunk by ``r``, cut to the bounds
        grown by ``2h + r``.
        """
        if self._inflated_union is None:
            self._inflated_union = shapely.union_all(self._inflated_parts + [self._frame])
        return self._inflated_union

    @property
    def clearance_grid(self) -> np.ndarray:
        r"""Per-cell lower bound (m) of the distance to the non-admissible region, (nx-1, ny-1).

        For a valid cell ``C`` with centre ``c``: ``max(0, d(c) - √2 h)``, where ``d(c)`` is the
        Euclidean distance from ``c`` to the nearest *invalid* cell centre
        (``scipy.ndimage.distance_transform_edt``).  For every point ``p`` of the closed cell
        ``C`` and every point ``q`` of any invalid cell, ``|p - q| >= clearance``, i.e. the
        disc of that radius around any point of ``C`` lies in the admissible region.
        Proof: for two cells with centre offset ``(a h, b h)`` (integers) the distance between
        the squares is ``h |((|a|-1)_+, (|b|-1)_+)| >= h (|(a, b)| - √2)``.  (Subtracting only
        ``h`` would not be conservative: diagonally adjacent cells touch, yet their centres are
        ``√2 h`` apart.)  Invalid cells get 0.  Computed lazily and cached.
        """
        if self._clearance is None:
            h = self.resolution
            d = ndimage.distance_transform_edt(self._valid, sampling=h)
            c = np.where(self._valid, np.maximum(d - math.sqrt(2.0) * h, 0.0), 0.0)
            c.flags.writeable = False
            self._clearance = c
        return self._clearance

    # ------------------------------------------------------------------ evaluation
    def _prepare(self, points):
        P = np.asarray(points, dtype=np.float64)
        single = P.ndim == 1
        if single:
            P = P[None, :]
        if P.ndim != 2 or P.shape[1] != 2:
            raise ConfigError(
                f"points must have shape (2,) or (n, 2), got shape {np.shape(points)}")
        return P, single

    def _local(self, P: np.ndarray):
        """Grid coordinates: clipped cell indices, fractional offsets and the inside mask."""
        return _grid_local(P, self.goal[0], self.goal[1], self.goal_index[0], self.goal_index[1],
                           self.shape[0], self.shape[1], self.resolution)

    def kernel_tables(self):
        """The grid as the compiled kernels read it (one map: slot 0): (corners (cells, 4),
        base (1,), goal (1, 2), goal_index (1, 2), shape (1, 2))."""
        tables = getattr(self, "_tables", None)  # built on first use (and after unpickling)
        if tables is None:
            tables = self._tables = (self._corners, _ZERO_SLOT, np.array(self.goal, dtype=float).reshape(1, 2),
                                     np.array([self.goal_index], dtype=np.intp),
                                     np.array([self.shape], dtype=np.intp))
        return tables

    def _eval(self, P: np.ndarray, want_grad: bool):
        if self.connectivity == 4:
            if len(P) == 0:
                return np.empty(0), (np.empty((0, 2)) if want_grad else None)
            f, g = _kernels.grid_eval4(np.ascontiguousarray(P, dtype=np.float64), *self.kernel_tables(),
                                       _ZERO_SLOT, len(P), float(self.resolution), want_grad)
            return f, (g if want_grad else None)
        return _grid_eval(P, self._corners, 0, self.goal[0], self.goal[1], self.goal_index[0],
                          self.goal_index[1], self.shape[0], self.shape[1], self.resolution,
                          self.connectivity, want_grad)

    def value(self, points) -> np.ndarray:
        """Navigation function ``f`` at ``points``.

        Parameters
        ----------
        points : array_like, shape (n, 2) or (2,)
            Positions in m.

        Returns
        -------
        ndarray, shape (n,), or float for a single point
            ``f`` in m; ``inf`` outside the grid (or for non-finite points) and where all
            corners of the cell are unreachable.
        """
        P, single = self._prepare(points)
        f, _ = self._eval(P, False)
        return f[0] if single else f

    def gradient(self, points) -> np.ndarray:
        """Gradient of ``f`` at ``points``, shape (n, 2) (or (2,)); dimensionless.

        With 4-connectivity each component is ±1 (norm √2); on kinks the gradient of the
        deterministic argmin corner is returned (a valid one-sided gradient).  NaN where
        ``f`` is infinite.
        """
        return self.value_and_gradient(points)[1]

    def value_and_gradient(self, points):
        """``f`` and its gradient in one pass (the controller's hot path).

        Parameters
        ----------
        points : array_like, shape (n, 2) or (2,)
            Positions in m.

        Returns
        -------
        f : ndarray, shape (n,) (float for a single point)
            Values in m (see :meth:`value`).
        grad : ndarray, shape (n, 2) ((2,) for a single point)
            Gradients (see :meth:`gradient`).
        """
        P, single = self._prepare(points)
        f, g = self._eval(P, True)
        return (f[0], g[0]) if single else (f, g)

    def is_admissible(self, points) -> np.ndarray:
        """Whether each point lies in a closed valid cell (where ``f`` has its guarantees).

        Parameters
        ----------
        points : array_like, shape (n, 2) or (2,)
            Positions in m.

        Returns
        -------
        ndarray of bool, shape (n,) (a bool for a single point)
        """
        P, single = self._prepare(points)
        nx, ny = self.shape
        inv_h = 1.0 / self.resolution
        u = (P[:, 0] - self.goal[0]) * inv_h + self.goal_index[0]
        v = (P[:, 1] - self.goal[1]) * inv_h + self.goal_index[1]
        inside = (u >= 0.0) & (u <= nx - 1) & (v >= 0.0) & (v <= ny - 1)
        u = np.where(inside, u, 0.5)
        v = np.where(inside, v, 0.5)
        vp = self._valid_padded
        ia = np.floor(u).astype(np.intp) + 1
        ib = np.ceil(u).astype(np.intp)          # (ceil(u) - 1) + 1
        ja = np.floor(v).astype(np.intp) + 1
        jb = np.ceil(v).astype(np.intp)
        ok = vp[ia, ja] | vp[ia, jb] | vp[ib, ja] | vp[ib, jb]
        ok &= inside
        return ok[0] if single else ok

    def cell_index(self, points):
        """Index ``(i, j)`` of the cell containing each point, clipped to the grid.

        Parameters
        ----------
        points : array_like, shape (n, 2) or (2,)
            Positions in m.

        Returns
        -------
        i, j : ndarray of int, shape (n,) (ints for a single point)
            Cell ``(i, j)`` spans ``[x_i, x_{i+1}] x [y_j, y_{j+1}]``; ``0 <= i <= nx-2``,
            ``0 <= j <= ny-2``.  Points on a shared edge go to the higher cell (except at
            the last row/column).  Non-finite coordinates map to 0 (or the last index for +inf).
        """
        P, single = self._prepare(points)
        i, j, _, _, _ = self._local(P)
        return (i[0], j[0]) if single else (i, j)

    def check_reachable(self, points, what: str = "start positions") -> None:
        """Raise :class:`GoalError` if ``f`` is infinite at any of ``points``.

        Parameters
        ----------
        points : array_like, shape (n, 2) or (2,)
            Positions in m.
        what : str
            What the points are, for the message.
        """
        P, _ = self._prepare(points)
        f, _ = self._eval(P, False)
        bad = np.flatnonzero(~np.isfinite(f))
        if bad.size:
            k = int(bad[0])
            raise GoalError(
                f"{what}: point {k} at ({P[k, 0]:g}, {P[k, 1]:g}) is unreachable from the goal "
                f"({self.goal[0]:g}, {self.goal[1]:g}) (navigation function is infinite there; "
                f"{bad.size} of {len(f)} points unreachable)")

    def motion_obstacle(self):
        """Closure of the complement of the admissible region (union of valid cells).

        Returns
        -------
        shapely geometry
            ``box(bounds grown by 2h + r) \\ ∪ valid cells``: the region the controller must
            avoid, with staircase edges on the grid.  Cached.
        """
        if self._motion_obstacle is None:
            V = self._valid.T                    # rows: j, columns: i
            pad = np.zeros((V.shape[0], V.shape[1] + 2), dtype=np.int8)
            pad[:, 1:-1] = V
            d = np.diff(pad, axis=1)
            js, i_start = np.nonzero(d == 1)
            _, i_end = np.nonzero(d == -1)
            x, y = self.node_x, self.node_y
            boxes = shapely.box(x[i_start], y[js], x[i_end], y[js + 1])
            region = shapely.union_all(boxes) if len(boxes) else Polygon()
            xmin, ymin, xmax, ymax = self.bounds
            m = self._margin
            self._motion_obstacle = box(xmin - m, ymin - m, xmax + m, ymax + m).difference(region)
        return self._motion_obstacle

    # ------------------------------------------------------------------ updates
    def add_obstacles(self, obstacles) -> None:
        """Add newly discovered obstacles and recompute ``F`` and all derived data.

        Parameters
        ----------
        obstacles : shapely Polygon/MultiPolygon or iterable of them
            New obstacles in m (un-inflated).

        Raises
        ------
        GoalError
            If the goal becomes blocked; the object is left unchanged.
        """
        new = _as_polygon_list(obstacles)
        if not new:
            return
        self._commit(self._build(self._obstacle_list + new))

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for k in ("_clearance", "_motion_obstacle", "_obstacles_union", "_inflated_union", "_tables"):
            state[k] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        for name in ("_blocked", "_F", "_valid", "_corners", "_valid_padded", "node_x", "node_y",
                     "goal"):
            arr = getattr(self, name)
            arr.flags.writeable = False

    def __repr__(self) -> str:
        return (f"NavigationFunction(bounds={self.bounds}, goal=({self.goal[0]:g}, "
                f"{self.goal[1]:g}), resolution={self.resolution:g}, inflation={self.inflation:g}, "
                f"connectivity={self.connectivity}, shape={self.shape}, "
                f"obstacles={len(self._obstacle_list)})")
