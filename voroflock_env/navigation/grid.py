"""The grid arithmetic of the navigation function, shared by one map
(:class:`~voroflock_env.navigation.function.NavigationFunction`) and a stack of maps
(:class:`~voroflock_env.navigation.stack.NavigationStack`): grid coordinates of points, and the
8-connectivity (bilinear) evaluation; 4-connectivity is the compiled ``_kernels.grid_eval4``."""

from __future__ import annotations

import numpy as np


def _grid_local(P, gx, gy, gi, gj, nx, ny, h):
    """Grid coordinates of points P (..., 2): clipped cell indices, fractional offsets and the
    inside mask.  The grid's parameters are scalars (one map) or arrays broadcasting against
    P[..., 0] (a map per point or per row, :class:`NavigationStack`): the same arithmetic either
    way, so a stacked map evaluates bit for bit like its own NavigationFunction."""
    inv_h = 1.0 / h
    u = P[..., 0] - gx
    u *= inv_h
    u += gi
    v = P[..., 1] - gy
    v *= inv_h
    v += gj
    inside = (u >= 0.0) & (u <= nx - 1) & (v >= 0.0) & (v <= ny - 1)
    i = np.fmin(np.fmax(u, 0.0), nx - 2).astype(np.intp)
    j = np.fmin(np.fmax(v, 0.0), ny - 2).astype(np.intp)
    u -= i
    v -= j
    return i, j, u, v, inside


def _grid_eval(P, corners, base, gx, gy, gi, gj, nx, ny, h, connectivity, want_grad):
    """f (and its gradient) at P (..., 2) from a corner table, flat: (P.size / 2,); ``base`` is
    the index of the map's first cell in ``corners`` (0, or an array broadcasting against
    P[..., 0] for a stack, like the other grid parameters).  See :func:`_grid_local`.
    8-connectivity (bilinear) only: 4-connectivity is the compiled ``_kernels.grid_eval4``
    (its numpy formulation is the oracle of tests/test_kernels.py)."""
    if connectivity != 8:
        raise ValueError("navigation._grid_eval: 8-connectivity only (4 is _kernels.grid_eval4)")
    i, j, s, t, inside = _grid_local(P, gx, gy, gi, gj, nx, ny, h)
    kc = i * (ny - 1)
    kc += j
    kc += base
    if kc.ndim != 1:
        kc, s, t, inside = kc.ravel(), s.ravel(), t.ravel(), inside.ravel()
    # bilinear over finite corners
    C = corners.take(kc, axis=0)
    fin = np.isfinite(C)
    Cz = np.where(fin, C, 0.0)
    s1, t1 = 1.0 - s, 1.0 - t
    w = np.stack([s1 * t1, s * t1, s1 * t, s * t], axis=1) * fin
    ws = np.stack([-t1, t1, -t, t], axis=1) * fin
    wt = np.stack([-s1, -s, s1, s], axis=1) * fin
    D = w.sum(axis=1)
    N = (w * Cz).sum(axis=1)
    ok = inside & (D > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(ok, N / D, np.inf)
        if not want_grad:
            return f, None
        Ds, Dt = ws.sum(axis=1), wt.sum(axis=1)
        Ns, Nt = (ws * Cz).sum(axis=1), (wt * Cz).sum(axis=1)
        g = np.stack([(Ns * D - N * Ds) / (D * D), (Nt * D - N * Dt) / (D * D)], axis=1) / h
    g[~ok] = np.nan
    return f, g
