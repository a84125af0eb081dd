"""The one action rule of the env: an action is a vector in the unit disc.

Every place that turns an action into a move (the env, the safety filter, the car fleet) or
adds two actions (a residual on the Voronoi policy, Olfati-Saber's speed limit) clips with
:func:`clip_to_unit_disc`, so a number means the same everywhere.
"""

from __future__ import annotations

import numpy as np

__all__ = ["clip_to_unit_disc"]


def clip_to_unit_disc(a) -> np.ndarray:
    """Rows of ``a`` (shape (..., 2)) with norm above 1 scaled back to norm 1, as float64.

    Rows inside the disc are returned unchanged (bit for bit).
    """
    a = np.asarray(a, dtype=np.float64)
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.where(norm > 1.0, a / np.maximum(norm, 1e-300), a)
