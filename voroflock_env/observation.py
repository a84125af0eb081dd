"""The named observation layout shared by the environment, the policies and the tests.

Every vehicle observes a fixed-size float32 vector, centred on itself and aligned with the
world axes (integrator vehicles have no heading).  Fields, in order:

=================  =====  =========  ==========================================================
name               size   range      meaning
=================  =====  =========  ==========================================================
velocity           2      [-1, 1]    last displacement / u_max
nav_value          1      [0, 1]     f(p) / f_max (f_max: largest finite f on the map)
nav_descent        2      [-1, 1]    unit vector along -∇f (zero at the goal)
goal_direction     2      [-1, 1]    unit vector towards the goal
goal_distance      1      [0, 1]     |goal − p| / map diagonal
neighbours         2K     [-1, 1]    relative positions / R of the K nearest vehicles within R
                                     (nearest first; zero where absent)
neighbour_mask     K      [0, 1]     1 where that neighbour slot is filled
ranges             M      [0, 1]     distance / R to the motion obstacle along M rays evenly
                                     spaced from angle 0 (+x), counter-clockwise; 1 = clear
=================  =====  =========  ==========================================================

``extra`` fields (car dynamics add heading, speed and steering) are appended by the layout's
``extra_fields`` argument, so positions of the fields above never change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ObservationLayout"]


@dataclass(frozen=True)
class ObservationLayout:
    """Field names, sizes and bounds of the observation vector.

    Parameters
    ----------
    neighbours : int
        K, the number of neighbour slots.
    rays : int
        M, the number of range rays.
    extra_fields : tuple of (name, size, low, high)
        Fields appended after the standard ones.
    """

    neighbours: int = 6
    rays: int = 16
    extra_fields: tuple = ()
    _fields: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        k, m = int(self.neighbours), int(self.rays)
        fields = [
            ("velocity", 2, -1.0, 1.0),
            ("nav_value", 1, 0.0, 1.0),
            ("nav_descent", 2, -1.0, 1.0),
            ("goal_direction", 2, -1.0, 1.0),
            ("goal_distance", 1, 0.0, 1.0),
            ("neighbours", 2 * k, -1.0, 1.0),
            ("neighbour_mask", k, 0.0, 1.0),
            ("ranges", m, 0.0, 1.0),
        ] + [tuple(f) for f in self.extra_fields]
        object.__setattr__(self, "_fields", tuple(fields))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f[0] for f in self._fields)

    @property
    def size(self) -> int:
        return sum(f[1] for f in self._fields)

    def slice(self, name: str) -> slice:
        """The slice of field ``name`` in the observation vector."""
        start = 0
        for fname, size, _, _ in self._fields:
            if fname == name:
                return slice(start, start + size)
            start += size
        raise KeyError(f"no observation field {name!r}; fields: {', '.join(self.names)}")

    @property
    def slices(self) -> dict[str, slice]:
        return {name: self.slice(name) for name in self.names}

    @property
    def low(self) -> np.ndarray:
        return np.concatenate([np.full(s, lo, np.float32) for _, s, lo, _ in self._fields])

    @property
    def high(self) -> np.ndarray:
        return np.concatenate([np.full(s, hi, np.float32) for _, s, _, hi in self._fields])

    def get(self, obs: np.ndarray, name: str) -> np.ndarray:
        """Field ``name`` of one observation (D,) or a batch (..., D); neighbours as (..., K, 2)."""
        out = np.asarray(obs)[..., self.slice(name)]
        if name == "neighbours":
            out = out.reshape(*out.shape[:-1], int(self.neighbours), 2)
        return out

    def pack(self, batch: int, **values) -> np.ndarray:
        """Assemble a (batch, D) float32 array from named fields (missing fields are zero)."""
        out = np.zeros((batch, self.size), dtype=np.float32)
        for name, value in values.items():
            out[:, self.slice(name)] = np.asarray(value, dtype=np.float32).reshape(batch, -1)
        return out
