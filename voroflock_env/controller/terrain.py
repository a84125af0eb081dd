"""The controller's map queries (:class:`Terrain`: one navigation function or a stack of them)
and the centroid's density exponent on the grid (:class:`GridExponent`)."""

from __future__ import annotations

import numpy as np

from .._lazy import cell_kernels as _cells
from .._lazy import controller_kernels as _kernels
from ..errors import ConfigurationError
from ..geometry import _STEEP, TRIANGLE_RULES, _refined_rule, fan_centroid, grid_ray_cast

__all__ = ["Terrain", "GridExponent", "grid_fan_centroid"]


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


def grid_fan_centroid(centres, vertices, exponent: GridExponent, rule: str = "deg5"):
    """:func:`~voroflock_env.geometry.fan_centroid` with the density ``exp(-exponent)``, bit
    for bit, evaluated at the live (non-zero-area) fan triangles only when the exponent is
    compiled (4-connectivity): a zero-area triangle (the padding that repeats a row's last
    vertex, most of a flock's triangles) adds exactly 0.0 and is never refined, so its nodes,
    whose density ``fan_centroid`` computes anyway, are never read.  Returns (centroid, mass)."""
    if exponent.on_fan is None:
        return fan_centroid(centres, vertices, exponent, rule)
    bary, weights = TRIANGLE_RULES[rule]
    centres = np.ascontiguousarray(centres, dtype=float)
    vertices = np.ascontiguousarray(vertices, dtype=float)
    area, rows, cols = _cells.fan_live(vertices)
    tables = exponent._tables(len(centres))
    g, corner = _cells.fan_live_exponent(centres, vertices, rows, cols, bary, exponent.k, *tables)
    mass, mx, my, refine = _cells.fan_live_sums(vertices, area, rows, cols, g, corner, np.exp(-g), bary, weights,
                                                _STEEP)
    which = np.flatnonzero(refine)
    if which.size:
        # a kink of f inside the triangle, or a steep density (large k): the 4**3 subdivision,
        # _REFINE_CHUNK triangles at a time (each on its own: the same numbers, in cache)
        rb, rw = _refined_rule(rule)
        for lo in range(0, which.size, _REFINE_CHUNK):
            part = which[lo: lo + _REFINE_CHUNK]
            g_sub = _kernels.fan_sub_exponent(centres, vertices, rows[part], cols[part], rb, exponent.k, *tables)
            _cells.fan_live_sub_sums(vertices, area, rows, cols, part, np.exp(-g_sub), rb, rw, mass, mx, my)
    return _cells.fan_live_total(centres, area, rows, cols, mass, mx, my)


_REFINE_CHUNK = 96  # refined triangles per pass: 96 · 448 nodes, 344 kB of exponents
