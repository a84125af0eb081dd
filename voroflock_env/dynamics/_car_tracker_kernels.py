"""Compiled per-car loops of the waypoint tracker (numba): :class:`WaypointTracker
<voroflock_env.dynamics.car_tracker.WaypointTracker>`'s pure pursuit up to the steering angle's
arctan and from it, and its safety shield (the stopping arc against the polar table of W_i).
The fused physics step (:mod:`~voroflock_env.dynamics._car_kernels`) calls them too.

Bit for bit as :mod:`~voroflock_env.dynamics._car_kernels` describes: ``track_before_steer`` and
``track_after_steer`` leave every transcendental function to numpy, computed between the
kernels; ``shield_brake`` calls the C library's ``sin``/``cos``/``atan2``, as its reference does
through Python's ``math``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._car_numpy_rules import _clip, _mn, _mx, _np_sign

__all__ = ["track_before_steer", "track_after_steer", "shield_brake"]


@njit(cache=True, nogil=True)
def track_before_steer(pos, ec, es, v, paths, arcs, tangents, sdir, seg_end_of, last, kappa,
                       idx, start, end, launched, done, flowing, end_speed, cruise, deadline,
                       elapsed, any_flow, b, wheelbase, physics_dt, a_brake, max_speed, gain,
                       mass, engine_force, lateral_accel, look_lo, look_hi, window, la_window,
                       cusp_tol, end_tol, stop_speed, tan_out, thr_out, stopped_out):  # pragma: no cover - compiled
    """WaypointTracker.__call__ up to the steering angle's arctan, per car: segment switching
    (state ``idx``, ``start``, ``end``, ``launched``, ``done`` updated in place), the lookahead
    point, tan of the pure-pursuit angle (``tan_out``), the speed reference and the throttle
    before the standstill hold (``thr_out``), and ``stopped_out``.  ``ec, es``: cos, sin of
    the headings."""
    n = len(v)
    for i in range(n):
        e0, e1 = ec[i], es[i]
        r0 = pos[i, 0] - b * e0
        r1 = pos[i, 1] - b * e1
        stopped = abs(v[i]) < stop_speed
        # segment switching at cusps / end (twice at most, as the numpy loop)
        for it in range(2):
            d_seg = sdir[i, end[i]]
            fwd = d_seg > 0
            which = 1 if fwd else 0
            p0 = pos[i, 0] if fwd else r0
            p1 = pos[i, 1] if fwd else r1
            # argmin of the squared distances over the window: the first minimum, or the first NaN
            best = 0.0
            jbest = -1
            for a in range(window):
                wj = idx[i] + a
                if wj > end[i]:
                    wj = end[i]
                dx = paths[which, i, wj, 0] - p0
                dy = paths[which, i, wj, 1] - p1
                dist = dx * dx + dy * dy
                if jbest < 0 or (best == best and (dist < best or dist != dist)):
                    best = dist
                    jbest = wj
            if jbest > idx[i]:
                idx[i] = jbest
            k = idx[i]
            s_proj = arcs[which, i, k] + d_seg * ((p0 - paths[which, i, k, 0]) * tangents[which, i, k, 0]
                                                  + (p1 - paths[which, i, k, 1]) * tangents[which, i, k, 1])
            rem = arcs[which, i, end[i]] - s_proj
            final = end[i] >= last[i]
            at_end = (abs(rem) < (end_tol if final else cusp_tol)) and stopped and not done[i]
            flow_end = False
            if any_flow:
                flow_end = final and flowing[i]
                if flow_end:
                    at_end = (rem < end_tol) and not done[i]
            if at_end and final:
                done[i] = True
            switch = at_end and not final
            if not switch:
                break
            start[i] = end[i]
            idx[i] = end[i]
            nxt = end[i] + 1
            if nxt > last[i]:
                nxt = last[i]
            end[i] = seg_end_of[i, nxt]
            launched[i] = False
        # lookahead point at s_proj + ld, extended along the end tangent
        ld = _clip(0.07 + 0.05 * abs(v[i]), look_lo, look_hi)
        s_target = s_proj + ld
        has = False
        j1 = -1
        for a in range(la_window):
            wj = idx[i] + a
            if wj > end[i]:
                wj = end[i]
            if a == 0:
                j1 = wj  # argmax of an all-False row is 0
            if arcs[which, i, wj] >= s_target:
                has = True
                j1 = wj
                break
        j0 = j1 - 1
        if j0 < idx[i]:
            j0 = idx[i]
        s0 = arcs[which, i, j0]
        s1 = arcs[which, i, j1]
        if s1 > s0:
            frac = _clip((s_target - s0) / _mx(s1 - s0, 1e-12), 0.0, 1.0)
        else:
            frac = 1.0
        if has:
            q0 = paths[which, i, j0, 0]
            q1 = paths[which, i, j0, 1]
            l0 = q0 + frac * (paths[which, i, j1, 0] - q0)
            l1 = q1 + frac * (paths[which, i, j1, 1] - q1)
        else:
            ke = end[i]
            t = d_seg * _mx(s_target - arcs[which, i, ke], 0.0)
            l0 = paths[which, i, ke, 0] + t * tangents[which, i, ke, 0]
            l1 = paths[which, i, ke, 1] + t * tangents[which, i, ke, 1]
        rel0 = l0 - p0
        rel1 = l1 - p1
        lx = rel0 * e0 + rel1 * e1
        ly = -rel0 * e1 + rel1 * e0
        d2 = lx * lx + ly * ly
        if fwd:
            den_f = _mx(d2 + wheelbase * lx, 0.3 * d2)
            tan_out[i] = 2.0 * wheelbase * ly / _mx(den_f, 1e-9)
        else:
            tan_out[i] = 2.0 * wheelbase * ly / _mx(d2, 1e-9)
        # speed reference on the current segment
        rem_ahead = rem - d_seg * v[i] * physics_dt
        v_stop = np.sqrt(2.0 * a_brake * abs(rem_ahead))
        v_sched = 0.0
        if any_flow:
            ahead = _mx(rem_ahead, 0.0)
            if flow_end:
                v_stop = np.sqrt(end_speed[i] * end_speed[i] + 2.0 * a_brake * ahead)
            time_left = _mx(deadline[i] - elapsed, physics_dt)
            v_sched = _mx(cruise[i], ahead / time_left)
            v_mag = _mn(_mn(v_sched, max_speed) if flow_end else max_speed, v_stop)
        else:
            v_mag = _mn(max_speed, v_stop)
        # cornering over the samples up to the lookahead point
        kw = 0.0
        for a in range(la_window):
            wj = idx[i] + a
            if wj > end[i]:
                wj = end[i]
            kv = abs(kappa[i, wj]) if wj <= j1 else 0.0
            kw = _mx(kw, kv) if a > 0 else kv
        kc = kw / np.sqrt(1.0 + (b * kw) * (b * kw))
        v_mag = _mn(v_mag, np.sqrt(lateral_accel / _mx(kc, 1e-9)))
        direction = 1.0 if (any_flow and flow_end) else _np_sign(rem_ahead)
        v_ref = d_seg * direction * v_mag
        braking = (v_stop <= v_mag) and (v_stop < max_speed) and (v[i] * v_ref > 0) and (abs(v[i]) > stop_speed)
        if any_flow:
            braking = braking and ((not flow_end) or (v_stop < v_sched))
        ff = -_np_sign(v_ref) * a_brake * mass / engine_force if braking else 0.0
        thr_out[i] = _clip(gain * (v_ref - v[i]) + ff, -1.0, 1.0)
        stopped_out[i] = stopped


@njit(cache=True, nogil=True)
def track_after_steer(delta, delta_now, max_steer, steer_tol, gain, v, stopped, launched, done,
                      thr, steer):  # pragma: no cover - compiled
    """The rest of WaypointTracker.__call__ from the pure-pursuit angle ``delta``: the steer
    command, driving off only once the steering is set at standstill (``launched`` updated in
    place), holding the brake when done or waiting; ``thr`` (from :func:`track_before_steer`)
    and ``steer`` are written in place."""
    for i in range(len(delta)):
        st = _clip(delta[i] / max_steer, -1.0, 1.0)
        steer_err = abs(_clip(delta[i], -max_steer, max_steer) - delta_now[i])
        if (steer_err < steer_tol) or not stopped[i]:
            launched[i] = True
        if done[i] or not launched[i]:
            thr[i] = _clip(-gain * v[i], -1.0, 1.0)
        steer[i] = 0.0 if done[i] else st


@njit(cache=True, nogil=True, inline="always")
def _stop_arc_leaves(px, py, vx, vy, yaw_rate, reach, step, cx, cy, table):  # pragma: no cover - compiled
    """Whether the centre's stopping arc leaves the polar table of W_i: the arc along the
    centre's velocity (vx, vy) turning at the yaw rate (curvature yaw_rate / speed, so a car
    that slides keeps sliding) for ``reach`` m, tested every ``step`` m and at its end against
    ``table`` (M sector bounds around (cx, cy), sector j the directions 2πj/M to 2π(j+1)/M)."""
    m = table.shape[0]
    sp = math.sqrt(vx * vx + vy * vy)
    if sp == 0.0:
        return False
    ux, uy = vx / sp, vy / sp
    k = yaw_rate / sp
    n_pts = int(math.ceil(reach / step))
    if n_pts < 1:
        n_pts = 1
    for q in range(1, n_pts + 1):
        s = reach * q / n_pts
        half = 0.5 * k * s
        chord = s if abs(half) < 1e-12 else math.sin(half) / (0.5 * k)
        ch, sh = math.cos(half), math.sin(half)
        rx = px + chord * (ux * ch - uy * sh) - cx
        ry = py + chord * (uy * ch + ux * sh) - cy
        dist = math.sqrt(rx * rx + ry * ry)
        if dist == 0.0:
            continue
        j = int(math.floor(math.atan2(ry, rx) * (m / (2.0 * math.pi)))) % m
        if not dist < table[j]:
            return True
    return False


@njit(cache=True, nogil=True, inline="always")
def _sector_min(dx, dy, r, reach, table):  # pragma: no cover - compiled
    """The least bound of the sectors a point within ``reach`` of (dx, dy) (from the centre,
    at distance r > reach) can lie in, one sector more on each side: the arc's early out."""
    m = table.shape[0]
    half = math.asin(reach / r)
    a0 = math.atan2(dy, dx)
    scale = m / (2.0 * math.pi)
    jlo = int(math.floor((a0 - half) * scale)) - 1
    jhi = int(math.floor((a0 + half) * scale)) + 1
    if jhi - jlo + 1 >= m:
        jhi = jlo + m - 1
    mn = np.inf
    for j in range(jlo, jhi + 1):
        t = table[j % m]
        if t < mn:
            mn = t
    return mn


@njit(cache=True, nogil=True)
def shield_brake(pos, vel, yaw_rate, v, delta_now, stopped, done, halted, centres, table, inner, decel, pad, lag,
                 arc_step, full_speed, gain, max_steer, thr, steer):  # pragma: no cover - compiled
    """WaypointTracker's safety shield, after :func:`track_after_steer`: a moving car whose
    stopping arc (``|vel|²/(2·decel) + pad + lag·|vel|`` m along its velocity, turning at its
    yaw rate, tested every ``arc_step`` m) would leave its table of W_i is ``halted`` for the
    rest of the period: full brake against ``v`` (the signed speed along the heading;
    proportional below ``full_speed``), the wheels held where they are, ``done`` once stopped.
    ``inner[i]``: the least of row i's table (a car whose arc stays nearer its centre is not
    tested further).  ``thr``, ``steer``, ``done``, ``halted`` are updated in place."""
    for i in range(len(v)):
        if done[i]:
            continue
        if not halted[i] and not stopped[i]:
            sp = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
            reach = sp * sp / (2.0 * decel) + pad + lag * sp
            dx = pos[i, 0] - centres[i, 0]
            dy = pos[i, 1] - centres[i, 1]
            r = math.sqrt(dx * dx + dy * dy)
            if r + reach < inner[i] or (reach < r and r + reach < _sector_min(dx, dy, r, reach, table[i])):
                pass  # the whole arc lies nearer the centre than every sector it can reach
            elif _stop_arc_leaves(pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1], yaw_rate[i], reach, arc_step,
                                centres[i, 0], centres[i, 1], table[i]):
                halted[i] = True
        if halted[i]:
            if stopped[i]:
                done[i] = True
                thr[i] = _clip(-gain * v[i], -1.0, 1.0)
                steer[i] = 0.0
            else:
                if v[i] > full_speed:
                    thr[i] = -1.0
                elif v[i] < -full_speed:
                    thr[i] = 1.0
                else:
                    thr[i] = _clip(-gain * v[i], -1.0, 1.0)
                steer[i] = _clip(delta_now[i] / max_steer, -1.0, 1.0)
