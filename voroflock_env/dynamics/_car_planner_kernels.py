"""Compiled candidate manoeuvres of the car planner (numba): :mod:`car_planner
<voroflock_env.dynamics.car_planner>`'s closed forms per car and candidate, their samples, the
points' checks and the candidates' durations.

Bit for bit as :mod:`~voroflock_env.dynamics._car_kernels` describes (the trigonometry is the C
library's, see below).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._car_numpy_rules import _clip, _mx, _np_sign

__all__ = ["generate_candidates", "sample_candidates", "check_points", "candidate_durations"]


# ----------------------------------------------------------------------------- planner candidates
# car_planner._generate's closed forms per car and candidate, in its block order.  Unlike the
# tracker's kernels these call the C library's atan2/sin/cos themselves (numba lowers math.* to
# libm): the trigonometry sits between the arithmetic of every candidate, so keeping it numpy's
# would mean a numpy call per closed form again.  Where numpy's float64 trigonometry is libm's
# (no SVML: every x86-64 without AVX-512, checked by tests/test_car_kernels.py) the candidates are
# the numpy formulation's bit for bit; elsewhere they differ in the last bits, deterministically.

_TWO_PI = 2.0 * np.pi
_SINC_EPS = float(np.finfo(np.float64).eps)


@njit(cache=True, nogil=True, inline="always")
def _np_mod(a, b):  # pragma: no cover - compiled
    """np.mod of two floats (numpy's divmod rule: the result takes the divisor's sign)."""
    mod = np.fmod(a, b)
    if b == 0.0:
        return mod
    if mod != 0.0:
        if (b < 0.0) != (mod < 0.0):
            mod += b
    else:
        mod = math.copysign(0.0, b)
    return mod


@njit(cache=True, nogil=True, inline="always")
def _signed_turn_k(delta, k, direction):  # pragma: no cover - compiled
    sig = direction * _np_sign(k)
    return sig * _np_mod(sig * delta, _TWO_PI)


@njit(cache=True, nogil=True, inline="always")
def _arc_k(X, Y, b, direction):  # pragma: no cover - compiled
    """Single arc (rear curvature k, signed rear length s) moving the centre from (b, 0) to the
    target (X, Y), in the rear axle's frame (heading +x): (k, s, ok).  Oracle:
    ``tests/numpy_reference._arc``."""
    den = X * X + Y * Y - b * b
    if den != 0.0:
        k = 2.0 * Y / den
    else:
        k = np.inf
    straight = abs(k) < 1e-9
    R = 1.0 if (straight or not np.isfinite(k)) else 1.0 / k
    ax, ay = b, -R
    bx, by = X, Y - R
    delta = math.atan2(ax * by - ay * bx, ax * bx + ay * by)
    s_arc = _signed_turn_k(delta, k, direction) / (1.0 if straight else k)
    s = X - b if straight else s_arc
    if straight:
        k = 0.0
    ok = np.isfinite(k) and (s * direction >= 0.0) and np.isfinite(s)
    return k, s, ok


@njit(cache=True, nogil=True, inline="always")
def _cs_k(X, Y, b, k, direction):  # pragma: no cover - compiled
    """Arc of curvature k, then straight (both in ``direction``): the rear axle leaves its circle
    on the tangent through the target, which the centre then reaches driving straight: the two
    signed lengths and ok.  Oracle: ``tests/numpy_reference._cs``."""
    R = 1.0 / k
    ym = Y - R
    t2 = X * X + ym * ym - R * R
    ok = t2 >= 0.0
    d = direction * math.sqrt(_mx(t2, 0.0))
    th1 = math.atan2(Y - R, X) - math.atan2(-R, d)
    s1 = _signed_turn_k(th1, k, direction) / k
    s2 = d - b
    ok = ok and (s2 * direction >= 0.0)
    return s1, s2, ok


@njit(cache=True, nogil=True, inline="always")
def _sc_k(X, Y, b, k, root, direction):  # pragma: no cover - compiled
    """Straight, then an arc of curvature k (both in ``direction``; ``root`` ±1 picks the
    solution): the two signed lengths and ok.  Oracle: ``tests/numpy_reference._sc``."""
    R = 1.0 / k
    q = 2.0 * Y * R - Y * Y + b * b
    ok = q >= 0.0
    xr = root * math.sqrt(_mx(q, 0.0))
    s1 = X - xr
    ok = ok and (s1 * direction >= 0.0)
    delta = math.atan2(b * (Y - R) + R * xr, b * xr - R * (Y - R))
    s2 = _signed_turn_k(delta, k, direction) / k
    return s1, s2, ok


@njit(cache=True, nogil=True, inline="always")
def _advance_k(x, y, th, k, s):  # pragma: no cover - compiled
    """car_planner._advance on floats (np.sinc's rule: sin(πx)/(πx), eps at 0)."""
    dth = k * s
    half = 0.5 * dth
    px = np.pi * (half / np.pi)
    if px == 0.0:
        px = _SINC_EPS
    chord = s * (math.sin(px) / px)
    return x + chord * math.cos(th + half), y + chord * math.sin(th + half), th + dth


@njit(cache=True, nogil=True, inline="always")
def _forward_block(X, Y, b, klim, fracs, kind_pref, pk, ps, rowbase, n, i, K, S, ok, kind):  # pragma: no cover - compiled
    """The 13 forward candidates of car i from one pose (local target X, Y) after a prefix
    primitive (pk, ps) in slot 1: blocks rowbase .. rowbase + 12 of n rows each."""
    r = rowbase * n + i
    k, s, g = _arc_k(X, Y, b, 1.0)
    K[r, 1], S[r, 1], K[r, 2], S[r, 2], ok[r] = pk, ps, k, s, g
    kind[r] = 2 if kind_pref < 0 else kind_pref  # ARC
    blk = rowbase + 1
    for fi in range(len(fracs)):
        for sign in (1.0, -1.0):
            kk = sign * fracs[fi] * klim
            s1, s2, g = _cs_k(X, Y, b, kk, 1.0)
            r = blk * n + i
            K[r, 1], S[r, 1], K[r, 2], S[r, 2], K[r, 3], S[r, 3], ok[r] = pk, ps, kk, s1, 0.0 * kk, s2, g
            kind[r] = 3 if kind_pref < 0 else kind_pref  # TURN_STRAIGHT
            blk += 1
            for root in (1.0, -1.0):
                s1, s2, g = _sc_k(X, Y, b, kk, root, 1.0)
                r = blk * n + i
                K[r, 1], S[r, 1], K[r, 2], S[r, 2], K[r, 3], S[r, 3], ok[r] = pk, ps, 0.0 * kk, s1, kk, s2, g
                kind[r] = 4 if kind_pref < 0 else kind_pref  # STRAIGHT_TURN
                blk += 1
    return blk


@njit(cache=True, nogil=True)
def generate_candidates(start, target, b, klim, fracs, rev_lengths, forward_only):  # pragma: no cover - compiled
    """car_planner._generate: every candidate of every car, in its block order.

    ``start`` (n, 3) rear pose after braking, ``target`` (n, 2) centre targets.  Returns (K, S,
    ok, kind) with (M, 4) curvatures and signed lengths (slot 0 zero, filled by the caller), M =
    blocks · n rows, row ``block · n + car``.
    """
    n = start.shape[0]
    nf = 1 + 6 * len(fracs)  # forward blocks per pose
    blocks = nf if forward_only else 2 * nf + 3 * len(rev_lengths) * nf
    M = blocks * n
    K = np.zeros((M, 4))
    S = np.zeros((M, 4))
    ok = np.zeros(M, dtype=np.bool_)
    kind = np.empty(M, dtype=np.intp)
    for i in range(n):
        x0, y0, th0 = start[i, 0], start[i, 1], start[i, 2]
        dx, dy = target[i, 0] - x0, target[i, 1] - y0
        c, s = math.cos(th0), math.sin(th0)
        X, Y = c * dx + s * dy, -s * dx + c * dy
        blk = _forward_block(X, Y, b, klim, fracs, -1, 0.0, 0.0, 0, n, i, K, S, ok, kind)
        if forward_only:
            continue
        # reverse only: a single reverse arc, reverse CS and SC
        k, sr, g = _arc_k(X, Y, b, -1.0)
        r = blk * n + i
        K[r, 1], S[r, 1], ok[r], kind[r] = k, sr, g, 5
        blk += 1
        for fi in range(len(fracs)):
            for sign in (1.0, -1.0):
                kk = sign * fracs[fi] * klim
                s1, s2, g = _cs_k(X, Y, b, kk, -1.0)
                r = blk * n + i
                K[r, 1], S[r, 1], K[r, 2], S[r, 2], ok[r], kind[r] = kk, s1, 0.0 * kk, s2, g, 5
                blk += 1
                for root in (1.0, -1.0):
                    s1, s2, g = _sc_k(X, Y, b, kk, root, -1.0)
                    r = blk * n + i
                    K[r, 1], S[r, 1], K[r, 2], S[r, 2], ok[r], kind[r] = 0.0 * kk, s1, kk, s2, g, 5
                    blk += 1
        # reverse first, then the forward kinds from the reached pose
        for kr in (klim, 0.0, -klim):
            for li in range(len(rev_lengths)):
                ss = -rev_lengths[li]
                x2, y2, th2 = _advance_k(x0, y0, th0, kr, ss)
                dx2, dy2 = target[i, 0] - x2, target[i, 1] - y2
                c2, s2_ = math.cos(th2), math.sin(th2)
                X2, Y2 = c2 * dx2 + s2_ * dy2, -s2_ * dx2 + c2 * dy2
                blk = _forward_block(X2, Y2, b, klim, fracs, 5, kr, ss, blk, n, i, K, S, ok, kind)
    return K, S, ok, kind


@njit(cache=True, nogil=True)
def sample_candidates(start0, K, S, b, spacing, brake, eps_s):  # pragma: no cover - compiled
    """car_planner._sample: dense samples of candidates (nc rows) from their rear pose at slot 0
    ``start0`` (nc, 3) and primitives K, S (nc, 4); ``brake`` (nc,) marks a braking slot 0.
    Returns centre (nc, P, 2), heading, kappa (nc, P), dirs (nc, P) int8, segs (nc, P), n (nc,),
    padded by repeating the last sample."""
    nc = K.shape[0]
    cnt = np.zeros((nc, 4), dtype=np.intp)
    n = np.ones(nc, dtype=np.intp)
    P = 1
    for r in range(nc):
        for j in range(4):
            if abs(S[r, j]) > eps_s:
                bk = b * K[r, j]
                c = math.ceil(abs(S[r, j]) * math.sqrt(1.0 + bk * bk) / spacing)
                cnt[r, j] = int(_mx(c, 1.0))
                n[r] += cnt[r, j]
        if n[r] > P:
            P = n[r]
    rear = np.empty((nc, P, 3))
    kappa = np.empty((nc, P))
    dirs = np.empty((nc, P), dtype=np.int8)
    segs = np.empty((nc, P), dtype=np.intp)
    seg = np.empty(4, dtype=np.intp)
    for r in range(nc):
        # direction segment of every slot (tests/numpy_reference._segments): a new one at a moving
        # slot whose direction differs from the previous moving slot's, or right after the brake
        cur = -1
        last_dir = 0.0
        after_brake = False
        j0 = -1
        for j in range(4):
            moving = abs(S[r, j]) > eps_s
            d = _np_sign(S[r, j])
            if moving and ((d != last_dir) or after_brake):
                cur += 1
            seg[j] = cur if cur > 0 else 0
            if moving:
                last_dir = d
                after_brake = (j == 0) and brake[r]
                if j0 < 0:
                    j0 = j
        x, y, th = start0[r, 0], start0[r, 1], start0[r, 2]
        rear[r, 0, 0], rear[r, 0, 1], rear[r, 0, 2] = x, y, th
        if j0 >= 0:
            kappa[r, 0] = K[r, j0]
            dirs[r, 0] = np.int8(_np_sign(S[r, j0]))
            segs[r, 0] = seg[j0]
        else:
            kappa[r, 0] = K[r, 0]
            dirs[r, 0] = 1
            segs[r, 0] = seg[0]
        col = 1
        for j in range(4):
            c = cnt[r, j]
            for i in range(1, c + 1):
                u = S[r, j] * i / c
                sx, sy, sth = _advance_k(x, y, th, K[r, j], u)
                rear[r, col, 0], rear[r, col, 1], rear[r, col, 2] = sx, sy, sth
                kappa[r, col] = K[r, j]
                dirs[r, col] = np.int8(_np_sign(S[r, j]))
                segs[r, col] = seg[j]
                col += 1
            x, y, th = _advance_k(x, y, th, K[r, j], S[r, j])
        for p in range(col, P):  # pad with the last sample
            rear[r, p, 0], rear[r, p, 1], rear[r, p, 2] = rear[r, col - 1, 0], rear[r, col - 1, 1], rear[r, col - 1, 2]
            kappa[r, p] = kappa[r, col - 1]
            dirs[r, p] = dirs[r, col - 1]
            segs[r, p] = segs[r, col - 1]
    centre = np.empty((nc, P, 2))
    heading = np.empty((nc, P))
    for r in range(nc):
        for p in range(P):
            t = rear[r, p, 2]
            heading[r, p] = t
            centre[r, p, 0] = rear[r, p, 0] + b * math.cos(t)
            centre[r, p, 1] = rear[r, p, 1] + b * math.sin(t)
    return centre, heading, kappa, dirs, segs, n


@njit(cache=True, nogil=True)
def check_points(centre, heading, kappa, segs, n, b, margin, margin_ramp):  # pragma: no cover - compiled
    """car_planner._check_points for margin > 0: the points to test (nc, 3P + E, 2) — every
    sample, ±margin across the path, ±margin along it at the first E = min(P, 4) segment ends —
    and the mask of those that count."""
    nc, P = heading.shape
    E = P if P < 4 else 4
    Q = 3 * P + 2 * E
    pts = np.empty((nc, Q, 2))
    mask = np.zeros((nc, Q), dtype=np.bool_)
    m = np.empty(P)
    tx = np.empty(P)
    ty = np.empty(P)
    for r in range(nc):
        s = 0.0
        for p in range(P):
            if p:
                dx = centre[r, p, 0] - centre[r, p - 1, 0]
                dy = centre[r, p, 1] - centre[r, p - 1, 1]
                s += math.sqrt(dx * dx + dy * dy)
            m[p] = margin * _clip(s / margin_ramp, 0.0, 1.0) if margin_ramp > 0 else margin
            phi = heading[r, p] + math.atan(b * kappa[r, p])
            tx[p] = math.cos(phi)
            ty[p] = math.sin(phi)
            cx, cy = centre[r, p, 0], centre[r, p, 1]
            nx, ny = -ty[p], tx[p]
            pts[r, p, 0], pts[r, p, 1] = cx, cy
            pts[r, P + p, 0], pts[r, P + p, 1] = cx + m[p] * nx, cy + m[p] * ny
            pts[r, 2 * P + p, 0], pts[r, 2 * P + p, 1] = cx - m[p] * nx, cy - m[p] * ny
            valid = 0 < p < n[r]
            mask[r, p] = mask[r, P + p] = mask[r, 2 * P + p] = valid
        # the segment ends in index order, then the other samples (a stable argsort of ~is_end)
        e = 0
        for sweep in range(2):
            for p in range(P):
                if e == E:
                    break
                end = (p == n[r] - 1) or (p < P - 1 and segs[r, p + 1] != segs[r, p])
                end = end and (0 < p < n[r])
                if end != (sweep == 0):
                    continue
                cx, cy = centre[r, p, 0], centre[r, p, 1]
                pts[r, 3 * P + e, 0], pts[r, 3 * P + e, 1] = cx + m[p] * tx[p], cy + m[p] * ty[p]
                pts[r, 3 * P + E + e, 0], pts[r, 3 * P + E + e, 1] = cx - m[p] * tx[p], cy - m[p] * ty[p]
                mask[r, 3 * P + e] = mask[r, 3 * P + E + e] = end
                e += 1
    return pts, mask


@njit(cache=True, nogil=True, inline="always")
def _trap_time_k(length, a, vmax):  # pragma: no cover - compiled
    """car_planner._trap_time on a float."""
    if length >= vmax * vmax / a:
        return length / vmax + vmax / a
    return 2.0 * math.sqrt(_mx(length, 0.0) / a)


@njit(cache=True, nogil=True)
def candidate_durations(car, K, S, v0, steer0, a, vmax, wheelbase, steer_rate, eps_s):  # pragma: no cover - compiled
    """car_planner._durations: per candidate row (car index ``car``, primitives K, S (M, 4)) the
    planned time with the servo time, the motion time and the centre path length."""
    M = K.shape[0]
    b = 0.5 * wheelbase
    t_all = np.empty(M)
    t_motion = np.empty(M)
    total = np.empty(M)
    for r in range(M):
        t = abs(v0[car[r]]) / a
        t_servo = 0.0
        prev_delta = 0.0 if abs(S[r, 0]) > eps_s else steer0[car[r]]
        seg_len = 0.0
        last_dir = 0.0
        tot = abs(S[r, 0])
        for j in range(1, 4):
            sj = S[r, j]
            moving = abs(sj) > eps_s
            d = _np_sign(sj)
            new = moving and (d != last_dir)
            t = t + (_trap_time_k(seg_len, a, vmax) if (new and seg_len > 0) else 0.0)
            if new:
                seg_len = 0.0
            delta = math.atan(wheelbase * K[r, j])
            t_servo = t_servo + (abs(delta - prev_delta) / steer_rate if new else 0.0)
            if moving:
                prev_delta = delta
                last_dir = d
            bk = b * K[r, j]
            lj = abs(sj) * math.sqrt(1.0 + bk * bk)
            seg_len = seg_len + (lj if moving else 0.0)
            tot = tot + (lj if moving else 0.0)
        t = t + (_trap_time_k(seg_len, a, vmax) if seg_len > 0 else 0.0)
        t_all[r] = t + t_servo
        t_motion[r] = t
        total[r] = tot
    return t_all, t_motion, total
