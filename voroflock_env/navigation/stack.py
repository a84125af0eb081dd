"""Several navigation functions evaluated as one array program, :class:`NavigationStack` (the
maps of a vector env)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._lazy import navigation_kernels as _kernels
from ..errors import ConfigError
from .grid import _grid_eval, _grid_local

if TYPE_CHECKING:
    from .function import NavigationFunction

__all__ = ["NavigationStack"]


class NavigationStack:
    """Several navigation functions (the maps of a vector env) evaluated as one array program.

    Every query takes, beside the points, the index of each point's map (its *slot*).  The grid
    arithmetic is that of :class:`NavigationFunction` with the map's parameters gathered per
    point (:func:`_grid_eval`), so a point evaluates bit for bit as on its own map.  Maps must
    share the resolution and connectivity (one scenario template); their shapes may differ.
    Each slot's tables live in a fixed-capacity row of a 2-D array, so :meth:`set` replaces one
    map (an auto-reset of a procedural scenario) without touching the others.

    Parameters
    ----------
    navs : sequence of NavigationFunction
        The maps, slot 0 first.
    slack : int
        Room for maps this many grid nodes larger in each direction than the largest given
        (procedural maps of one size differ by a node or so), so :meth:`set` rarely reallocates.
    """

    def __init__(self, navs, slack: int = 0) -> None:
        navs = list(navs)
        if not navs:
            raise ConfigError("NavigationStack: expected at least one navigation function")
        self.resolution = navs[0].resolution
        self.connectivity = navs[0].connectivity
        m = len(navs)
        self.goal = np.zeros((m, 2))
        self.goal_index = np.zeros((m, 2), dtype=np.intp)
        self.shape = np.zeros((m, 2), dtype=np.intp)
        self.origin = np.zeros((m, 2))
        self._cap = 0
        self._pcap = 0
        grow = int(slack)
        self._alloc(m, max((nx - 1 + grow) * (ny - 1 + grow) for nx, ny in (n.shape for n in navs)),
                    max((nx + 1 + grow) * (ny + 1 + grow) for nx, ny in (n.shape for n in navs)))
        for slot, nav in enumerate(navs):
            self.set(slot, nav)

    def __len__(self) -> int:
        return len(self.goal)

    def _alloc(self, m: int, cap: int, pcap: int) -> None:
        """(Re)allocate the per-slot tables with room for ``cap`` cells, keeping their rows."""
        old = getattr(self, "_corners", None)
        corners = np.full((m, cap, 4), np.inf)
        valid = np.zeros((m, cap), dtype=bool)
        clearance = np.zeros((m, cap))
        padded = np.zeros((m, pcap), dtype=bool)
        if old is not None:
            corners[:, :self._cap] = self._corners
            valid[:, :self._cap] = self._valid
            clearance[:, :self._cap] = self._clearance
            padded[:, :self._pcap] = self._padded
        self._corners, self._valid, self._clearance, self._padded = corners, valid, clearance, padded
        self._cap, self._pcap = cap, pcap
        # each slot's first entry in the flat tables, as the compiled kernels index them
        self._cell_base = np.arange(m, dtype=np.intp) * cap
        self._pad_base = np.arange(m, dtype=np.intp) * pcap

    def set(self, slot: int, nav: "NavigationFunction") -> None:
        """Put ``nav`` in ``slot`` (same resolution and connectivity as the stack)."""
        if nav.resolution != self.resolution or nav.connectivity != self.connectivity:
            raise ConfigError(
                f"NavigationStack: every map needs resolution {self.resolution:g} and connectivity "
                f"{self.connectivity}, got {nav.resolution:g} and {nav.connectivity}")
        nx, ny = nav.shape
        cells, pcells = (nx - 1) * (ny - 1), (nx + 1) * (ny + 1)
        if cells > self._cap or pcells > self._pcap:
            self._alloc(len(self), max(cells, self._cap), max(pcells, self._pcap))
        self.goal[slot] = nav.goal
        self.goal_index[slot] = nav.goal_index
        self.shape[slot] = nav.shape
        self.origin[slot] = nav.origin
        self._corners[slot, :cells] = nav._corners
        self._valid[slot, :cells] = nav.valid_cells.ravel()
        self._clearance[slot, :cells] = nav.clearance_grid.ravel()
        self._padded[slot, :pcells] = nav._valid_padded.ravel()

    # ------------------------------------------------------------------ queries
    def _params(self, maps):
        m = np.asarray(maps, dtype=np.intp)
        return (self.goal[m, 0], self.goal[m, 1], self.goal_index[m, 0], self.goal_index[m, 1],
                self.shape[m, 0], self.shape[m, 1], m)

    def _eval(self, points, maps, want_grad):
        P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        m = np.asarray(maps, dtype=np.intp).reshape(-1)
        if self.connectivity == 4:
            return self._eval4(P, m, want_grad)
        gx, gy, gi, gj, nx, ny, m = self._params(m)
        return _grid_eval(P, self._corners.reshape(-1, 4), m * self._cap, gx, gy, gi, gj, nx, ny,
                          self.resolution, self.connectivity, want_grad)

    def kernel_tables(self):
        """The maps as the compiled kernels read them: (corners (M·cap, 4), base (M,) (each
        slot's first cell), goal (M, 2), goal_index (M, 2), shape (M, 2))."""
        return self._corners.reshape(-1, 4), self._cell_base, self.goal, self.goal_index, self.shape

    def _eval4(self, P, maps, want_grad):
        """The compiled 4-connectivity evaluation: point t on slot ``maps[t // per]``."""
        if len(P) == 0:
            return np.empty(0), (np.empty((0, 2)) if want_grad else None)
        f, g = _kernels.grid_eval4(np.ascontiguousarray(P), *self.kernel_tables(), maps, len(P) // len(maps),
                                   float(self.resolution), want_grad)
        return f, (g if want_grad else None)

    def value(self, points, maps) -> np.ndarray:
        """f (m) at points (n, 2) on maps (n,) (slot indices); see :meth:`NavigationFunction.value`."""
        return self._eval(points, maps, False)[0]

    def value_and_gradient(self, points, maps):
        """(f (n,), ∇f (n, 2)) at points (n, 2) on maps (n,)."""
        return self._eval(points, maps, True)

    def value_rows(self, points, maps, want_grad: bool = False):
        """f at points (n, ..., 2) whose row k lies on map ``maps[k]`` ((n,)), flat (n·…,):
        the grid parameters are gathered once per row and broadcast, not once per point (the
        controller's calls: many points per vehicle).  Same arithmetic as :meth:`value`.  With
        ``want_grad``, (f, ∇f (n·…, 2))."""
        P = np.asarray(points, dtype=np.float64)
        if self.connectivity == 4:
            f, g = self._eval4(P.reshape(-1, 2), np.asarray(maps, dtype=np.intp).reshape(-1), want_grad)
            return (f, g) if want_grad else f
        m = np.asarray(maps, dtype=np.intp).reshape((-1,) + (1,) * (P.ndim - 2))
        gx, gy, gi, gj, nx, ny, m = self._params(m)
        f, g = _grid_eval(P, self._corners.reshape(-1, 4), m * self._cap, gx, gy, gi, gj, nx, ny,
                          self.resolution, self.connectivity, want_grad)
        return (f, g) if want_grad else f

    def cell(self, points, maps) -> np.ndarray:
        """(n,) flat index of the cell holding each point (clipped to its grid), into the
        tables of :meth:`clearance` and the ray cast."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        gx, gy, gi, gj, nx, ny, m = self._params(maps)
        i, j, *_ = _grid_local(P, gx, gy, gi, gj, nx, ny, self.resolution)
        return m * self._cap + i * (ny - 1) + j

    def clearance(self, points, maps) -> np.ndarray:
        """(n,) :attr:`NavigationFunction.clearance_grid` of each point's cell (m)."""
        return self._clearance.reshape(-1)[self.cell(points, maps)]

    def is_admissible(self, points, maps) -> np.ndarray:
        """(n,) bool; see :meth:`NavigationFunction.is_admissible`."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        gx, gy, gi, gj, nx, ny, m = self._params(maps)
        inv_h = 1.0 / self.resolution
        u = (P[:, 0] - gx) * inv_h + gi
        v = (P[:, 1] - gy) * inv_h + gj
        inside = (u >= 0.0) & (u <= nx - 1) & (v >= 0.0) & (v <= ny - 1)
        u = np.where(inside, u, 0.5)
        v = np.where(inside, v, 0.5)
        vp = self._padded.reshape(-1)
        row = m * self._pcap
        width = ny + 1
        ia = np.floor(u).astype(np.intp) + 1
        ib = np.ceil(u).astype(np.intp)
        ja = np.floor(v).astype(np.intp) + 1
        jb = np.ceil(v).astype(np.intp)
        ok = (vp[row + ia * width + ja] | vp[row + ia * width + jb] | vp[row + ib * width + ja]
              | vp[row + ib * width + jb])
        ok &= inside
        return ok

    def ray_cast(self, origins, directions, t_max, maps) -> np.ndarray:
        """Grid ray cast among each map's valid cells (see :func:`geometry.grid_ray_cast`);
        ``maps``: the slot of every ray (n,), or of every ``n / len(maps)`` consecutive rays."""
        from ..geometry import grid_walk

        m = np.asarray(maps, dtype=np.intp).reshape(-1)
        if len(origins) == 0:
            return np.full(0, np.inf)
        per = len(origins) // len(m)  # rays per entry of maps (1: a slot per ray)
        return grid_walk(origins, directions, t_max, self._padded.reshape(-1), self._pad_base, self.origin,
                         self.shape - 1, m, per, self.resolution)
