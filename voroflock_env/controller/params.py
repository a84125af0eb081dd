"""The controller's parameters (:class:`ControllerParams`) and the values of its choices."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..errors import ConfigError
from ..geometry import TRIANGLE_RULES

__all__ = ["ControllerParams", "PROGRESS_RULES", "CENTROID_CELLS", "NUMBER_RANGES", "expected_range",
           "in_range"]

#: Values of :attr:`ControllerParams.progress`: ``"paper"`` is the paper's problem (3) as it is;
#: ``"descent"`` adds the stateless progress rule (see :func:`flock_step`).
PROGRESS_RULES = ("paper", "descent")
#: Values of :attr:`ControllerParams.centroid_cell`.
CENTROID_CELLS = ("point", "safe")

#: The range of each numeric parameter, written once: ``name: (low, high, low_is_open)``.
#: :class:`ControllerParams` checks it, and the scenario parser checks it again to name the file
#: and the field of a bad value.  ``n_rays`` is an integer as well.
NUMBER_RANGES = {
    "d": (0.0, math.inf, True),
    "R": (0.0, math.inf, True),
    "k": (0.0, math.inf, False),
    "epsilon": (0.0, math.inf, False),
    "u_max": (0.0, math.inf, True),
    "radius": (0.0, math.inf, False),
    "n_rays": (8, math.inf, False),
    "safety_margin": (0.0, math.inf, False),
    "step_gain": (1.0, 2.0, False),
}


def in_range(name: str, value: float) -> bool:
    """Whether ``value`` lies in :data:`NUMBER_RANGES` ``[name]``."""
    low, high, low_open = NUMBER_RANGES[name]
    return (value > low if low_open else value >= low) and value <= high


def expected_range(name: str) -> str:
    """The words of :data:`NUMBER_RANGES` ``[name]`` for an error message: ``"a number > 0"``,
    ``"a number in [1, 2]"``, ``"an integer >= 8"``."""
    low, high, low_open = NUMBER_RANGES[name]
    if name == "n_rays":
        return f"an integer >= {low:g}"
    if math.isfinite(high):
        return f"a number in {'(' if low_open else '['}{low:g}, {high:g}]"
    return f"a number {'>' if low_open else '>='} {low:g}"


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
        for name in NUMBER_RANGES:
            value = getattr(self, name)
            if not in_range(name, value) or (name == "n_rays" and int(value) != value):
                raise ConfigError(f"controller.{name}: expected {expected_range(name)}, got {value!r}")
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
