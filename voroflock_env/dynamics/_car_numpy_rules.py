"""numpy's ``minimum`` / ``maximum`` / ``clip`` / ``sign`` rules on floats, compiled (numba,
inlined): the building blocks of the car kernels (:mod:`~voroflock_env.dynamics._car_kernels`,
:mod:`~voroflock_env.dynamics._car_tracker_kernels`, :mod:`~voroflock_env.dynamics._car_planner_kernels`),
so that each reproduces the numpy formulation's NaN and tie rules bit for bit."""

from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _mn(a, b):  # pragma: no cover - compiled
    """np.minimum on two floats (NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a < b else b


@njit(cache=True, nogil=True, inline="always")
def _mx(a, b):  # pragma: no cover - compiled
    """np.maximum on two floats (NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a > b else b


@njit(cache=True, nogil=True, inline="always")
def _clip(x, lo, hi):  # pragma: no cover - compiled
    """car._clip: np.minimum(np.maximum(x, lo), hi)."""
    return _mn(_mx(x, lo), hi)


@njit(cache=True, nogil=True, inline="always")
def _np_sign(x):  # pragma: no cover - compiled
    """np.sign of a float: ±1, +0.0 for either zero, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x
