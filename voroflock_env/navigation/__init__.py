r"""Grid navigation function ``f`` of Lindhé, Ögren and Johansson (ICRA 2005), Section II.A.

``f(p)`` approximates the length (in metres) of the shortest collision-free path from ``p`` to
the goal ``p*``.  It is computed on a uniform grid of spacing ``h`` and interpolated.

Construction
------------
1. **Free space.**  The vehicle radius ``r`` (``inflation``) is absorbed into the obstacles:
   the inflated obstacle set is ``O = (obstacles ⊕ disc(r)) ∪ (R² \ B_r)``, where ``B_r`` is the
   open bounds box shrunk by ``r``; i.e. the map boundary is an obstacle too.  The disc is
   approximated by a polygon that *circumscribes* it (buffer distance ``r / cos(π / 64)`` with 16
   segments per quarter circle), so the inflation is conservative.
2. **Grid.**  Nodes are ``goal + (i - i_g, j - j_g) h``: the grid is aligned to the goal, so the
   goal is exactly a node and ``f(goal) == 0`` exactly.  The nodes cover the bounds (the first
   node is at or left of ``xmin``, the last at or right of ``xmax``), so the outermost ring of
   nodes is always blocked.
3. **Blocking (supercover rule).**  A node ``n`` is blocked iff the closed square
   ``n + [-h/2, h/2]²`` meets ``O``.  Equivalently ``n ∈ O ⊕ square``; the Minkowski sum of each
   inflated polygon ``P`` with the square is ``P ∪ ⋃_{edges e of ∂P} conv(e ⊕ square)``, built
   with vectorised shapely calls; nodes are then tested with ``shapely.intersects_xy`` only inside
   each sum's bounding box.  The boundary part is analytic.  Consequences: every 4-edge between
   two free nodes and every cell whose four corners are free lie in free space.
4. **Grid values ``F``.**  With ``connectivity=4`` (the paper's choice) ``F`` is the unit-cost
   (cost ``h``) breadth-first distance on the 4-neighbour graph of free nodes, computed by a
   vectorised wavefront; with ``connectivity=8``, Dijkstra with costs ``h`` and ``√2 h``
   (diagonal moves only when both side nodes are free).  Unreachable and blocked nodes get
   ``F = inf``.  A *valid cell* is a cell whose four corners all have finite ``F``.

Interpolation (4-connectivity): "min-plus L1"
---------------------------------------------
For ``p`` in a cell with corners ``c``::

    f(p) = min_c  F(c) + ||p - c||_1 ,      ∇f(p) = (±1, ±1)  (from the argmin corner)

Blocked corners (``F = inf``) drop out of the min.  Ties are broken deterministically in the
corner order ``(i, j), (i+1, j), (i, j+1), (i+1, j+1)``.  Why this has the properties the paper
claims (proof sketch, design notes §1.4):

* **Adjacent values differ by exactly h.**  The 4-neighbour grid graph is bipartite (colour
  ``(i + j) mod 2``), so ``F(a)/h`` and ``F(b)/h`` have different parities for adjacent
  reachable ``a, b``; with the triangle inequality ``|F(a) - F(b)| <= h`` this forces
  ``|F(a) - F(b)| = h``.  A valid cell therefore only has two corner patterns (up to rotation):
  *corner cells* ``(v, v+h, v+2h, v+h)`` and *saddle cells* ``(v, v+h, v, v+h)``.
* **Continuity.**  On an edge with end values ``F_a`` and ``F_a + h``, at distance ``t h`` from
  ``a``, the edge corners give ``F_a + t h``; a far corner next to ``a`` has ``F >= F_a - h`` at
  L1 distance ``(1 + t) h`` and a far corner next to ``b`` has ``F >= F_a`` at ``(2 - t) h``; both
  are ``>= F_a + t h``, so both cells agree on the edge.
* **Constant gradient norm.**  Each candidate ``F(c) + ||p - c||_1`` is affine in ``p`` with
  gradient ``(±1, ±1)``; ``f`` is their minimum, so wherever it is differentiable
  ``||∇f|| = √2`` exactly (f is a length; divide by √2 for a unit norm).  Equivalently, f is the
  piecewise-linear interpolant on triangles whose saddle-cell diagonal joins the two *high*
  corners.  (Bilinear interpolation has a zero gradient at saddle-cell centres; a fixed
  diagonal has flat valleys.)
* **No local minimum except the goal.**  Let ``c*`` be the argmin corner for ``p``.  If
  ``p != c*``, moving from ``p`` toward ``c*`` along an axis that reduces ``||p - c*||_1`` lowers
  f at rate ``>= 1`` and stays in the cell (the box spanned by ``p`` and ``c*`` is inside it).  If
  ``p = c* != goal``, the BFS predecessor of ``c*`` is a 4-neighbour with ``F = F(c*) - h`` and
  moving toward it lowers f at rate 1.  Moreover ``-∇f`` never leaves the valid region within a
  cell.
* **Remark 4.3.**  ``f(p)`` is the length of an actual free staircase path, so ``f >= f̂`` (the
  geodesic distance); following the geodesic by staircases gives ``f <= √2 f̂ + O(h)``.

These guarantees hold on the *admissible region*: the union of closed valid cells
(:meth:`NavigationFunction.is_admissible`).  The controller must keep vehicles inside it
(:meth:`NavigationFunction.motion_obstacle` is its complement).

Interpolation (8-connectivity)
------------------------------
For comparison only (the paper's Fig. 1): bilinear interpolation over the finite corners
(weights renormalised when some corner is infinite).  **None of the guarantees above hold**: the
8-neighbour values of adjacent nodes can be arbitrarily close, giving arbitrarily small
gradients.

Units: every length (bounds, goal, resolution, inflation, f, clearance) is in metres; gradients
are dimensionless (m/m).

The package
-----------
:mod:`~voroflock_env.navigation.function` (:class:`NavigationFunction`: one map, built and
evaluated), :mod:`~voroflock_env.navigation.stack` (:class:`NavigationStack`: several maps as one
array program), :mod:`~voroflock_env.navigation.grid` (the grid arithmetic both share) and
:mod:`~voroflock_env.navigation._kernels` (the compiled loops, numba, imported on first use).
"""

from __future__ import annotations

from .function import NavigationFunction
from .grid import _grid_eval, _grid_local  # noqa: F401 - importable from here, as before the split
from .stack import NavigationStack  # noqa: F401 - not in __all__, as before the split

__all__ = ["NavigationFunction"]
