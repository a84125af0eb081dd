"""Start placement: the hexagonal lattice that fills a start region, and its sizes.

:meth:`Scenario.sample_start <voroflock_env.scenario.model.Scenario.sample_start>` fills
``vehicles.start.region`` with a hexagonal lattice of pitch ``spacing`` (random offset, random
rotation within ±10°), keeps the admissible, reachable points at least
``2 radius + spacing/2`` from obstacles and walls (:func:`_lattice_candidates`), and jitters the
chosen ones by up to ``_JITTER · spacing``.  The checks use the same candidates (unrotated,
unshifted) to prove that a region holds the flock, and the procedural generator sizes its start
region with :func:`_start_region_side`.

The functions here take the specs by duck type (``m`` is a
:class:`~voroflock_env.scenario.model.MapSpec`, ``controller`` a
:class:`~voroflock_env.scenario.model.ControllerSpec`) so that the model can import them.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from ..navigation import NavigationFunction

#: Largest start jitter, as a fraction of the lattice spacing (uniform in a disc).
_JITTER = 0.05
#: Largest random rotation (rad) of the start lattice.
_MAX_ROTATION = math.pi / 18
#: Random lattice draws tried before falling back to the unrotated, unshifted lattice.
_START_TRIES = 8


def _lattice_size(region, spacing: float) -> float:
    """Points :func:`_hex_lattice` generates for ``region`` before keeping those inside it (a
    float, computed without allocating: may be astronomical or ``inf``)."""
    xmin, ymin, xmax, ymax = (float(v) for v in region)
    half = 0.5 * math.hypot(xmax - xmin, ymax - ymin) + 2 * spacing
    row = spacing * math.sqrt(3.0) / 2
    with np.errstate(over="ignore"):
        nb = np.float64(half) / row + 2.0
        na = np.float64(half) / spacing + 2.0
        return float((2.0 * nb + 1.0) * (2.0 * na + 1.0))


def _hex_lattice(region, spacing: float, offset, angle: float) -> np.ndarray:
    """Points of a hexagonal lattice (pitch ``spacing``) inside the closed ``region``."""
    xmin, ymin, xmax, ymax = region
    c = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    half = 0.5 * math.hypot(xmax - xmin, ymax - ymin) + 2 * spacing
    row = spacing * math.sqrt(3.0) / 2
    nb = int(math.ceil(half / row)) + 1
    na = int(math.ceil(half / spacing)) + 1
    b = np.arange(-nb, nb + 1)
    a = np.arange(-na, na + 1)
    A, B = np.meshgrid(a, b)
    x = (A + 0.5 * (B % 2) + offset[0]) * spacing
    y = (B + offset[1]) * row
    ca, sa = math.cos(angle), math.sin(angle)
    P = np.stack([ca * x - sa * y, sa * x + ca * y], axis=-1).reshape(-1, 2) + c
    inside = (P[:, 0] >= xmin) & (P[:, 0] <= xmax) & (P[:, 1] >= ymin) & (P[:, 1] <= ymax)
    return P[inside]


def _clearance(m, points: np.ndarray) -> np.ndarray:
    """Distance (m) from each point to the nearest wall or obstacle of map ``m`` (0 inside an obstacle)."""
    xmin, ymin, xmax, ymax = m.bounds
    d = np.minimum.reduce([points[:, 0] - xmin, xmax - points[:, 0], points[:, 1] - ymin,
                           ymax - points[:, 1]])
    d = np.maximum(d, 0.0)
    if m.obstacles and len(points):
        union = shapely.union_all(m.polygons())
        d = np.minimum(d, shapely.distance(union, shapely.points(points)))
    return d


def _lattice_candidates(m, nav: NavigationFunction, region, spacing: float, radius: float,
                        offset, angle: float) -> np.ndarray:
    """Lattice points of ``region`` (offset and rotation as given) where a vehicle of map ``m`` may
    start: ``2 radius + spacing/2`` clear of obstacles and walls, admissible and reachable."""
    pts = _hex_lattice(region, spacing, offset, angle)
    if len(pts) == 0:
        return pts
    keep = _clearance(m, pts) >= 2.0 * radius + 0.5 * spacing
    keep &= nav.is_admissible(pts)
    keep &= np.isfinite(nav.value(pts))
    return pts[keep]


def _default_spacing(controller, radius: float) -> float:
    """Start lattice pitch (m) when none is given: ``max(0.6 d, 2.5 radius)``."""
    return max(0.6 * controller.d, 2.5 * radius)


def _start_region_side(count: int, spacing: float, radius: float) -> float:
    """Side (m) of a square start region that holds ``count`` vehicles with room to spare."""
    clear = 2.0 * radius + 0.5 * spacing
    area = 1.6 * count * spacing * spacing * math.sqrt(3.0) / 2.0
    return 2.0 * clear + math.sqrt(area) + spacing
