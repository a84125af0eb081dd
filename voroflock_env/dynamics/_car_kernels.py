"""Compiled per-car loops of the car simulation (numba): the tyre-force law of a substep and
the pure-pursuit tracker, each one pass over the cars instead of 40–100 numpy calls on (N,)
arrays per physics step.

Why (profiled, ``paper-fig6``, 20 cars, the Voronoi policy in waypoint mode): a control
period is 200 physics steps, and the tracker (one call per physics step) and the force law
(one per substep) were ~2/3 of the control step, nearly all of it the fixed cost of numpy calls
on 20-element arrays.

Bit for bit: the kernels do the numpy code's floating-point operations in the same order with
the same operands (no fast-math: nothing is contracted or reassociated), with numpy's
``minimum``/``maximum``/``sign``/``argmin``/``argmax`` rules; every transcendental
function (``cos``, ``sin``, ``arctan``) stays numpy's, computed between the kernels
(``sqrt`` is correctly rounded in both).  So trajectories are those of the numpy formulation,
which ``tests/numpy_reference.py`` keeps as the oracle of ``tests/test_car_kernels.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["servo_angles", "tyre_forces", "track_before_steer", "track_after_steer"]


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
def _sign(x):  # pragma: no cover - compiled
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0.0, -0.0 or NaN, as np.sign


@njit(cache=True, nogil=True)
def servo_angles(th, delta, delta_cmd, rate, th_plus_delta):  # pragma: no cover - compiled
    """Step 1 of a substep: the steering servo ``delta += clip(delta_cmd - delta, ±rate)``
    (in place), and ``th + delta`` for the front wheels' trigonometry."""
    for i in range(len(delta)):
        delta[i] += _clip(delta_cmd[i] - delta[i], -rate, rate)
        th_plus_delta[i] = th[i] + delta[i]


@njit(cache=True, nogil=True)
def tyre_forces(vx, vy, w, c, s, cd, sd, cdl, thr, out, engine_force, f_roll, inv_v_eps, dv_step,
                max_speed, f_long_max, a, k_corner, f_axle):  # pragma: no cover - compiled
    """Steps 2–4 of a substep (car.py): longitudinal force with the speed governor, lateral
    tyre forces, net force and torque into ``out`` (N, 3).  ``c, s``: cos, sin of the heading;
    ``cd, sd``: of heading + steering; ``cdl``: cos of the steering."""
    for i in range(len(vx)):
        v_long = vx[i] * c[i] + vy[i] * s[i]
        f_long = thr[i] * engine_force - f_roll * _clip(v_long * inv_v_eps, -1.0, 1.0)
        v_pred = v_long + f_long * dv_step
        if abs(v_pred) > max_speed:
            f_gov = (_clip(v_pred, -max_speed, max_speed) - v_long) / dv_step
            f_long = _clip(f_gov, -f_long_max, f_long_max)
        aw = a * w[i]
        slip_f = -(vx[i] - aw * s[i]) * sd[i] + (vy[i] + aw * c[i]) * cd[i]
        slip_r = -(vx[i] + aw * s[i]) * s[i] + (vy[i] - aw * c[i]) * c[i]
        ff = _clip(k_corner * slip_f, -f_axle, f_axle)
        fr = _clip(k_corner * slip_r, -f_axle, f_axle)
        out[i, 0] = f_long * c[i] - ff * sd[i] - fr * s[i]
        out[i, 1] = f_long * s[i] + ff * cd[i] + fr * c[i]
        out[i, 2] = a * (ff * cdl[i] - fr)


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
        direction = 1.0 if (any_flow and flow_end) else _sign(rem_ahead)
        v_ref = d_seg * direction * v_mag
        braking = (v_stop <= v_mag) and (v_stop < max_speed) and (v[i] * v_ref > 0) and (abs(v[i]) > stop_speed)
        if any_flow:
            braking = braking and ((not flow_end) or (v_stop < v_sched))
        ff = -_sign(v_ref) * a_brake * mass / engine_force if braking else 0.0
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


@njit(cache=True, nogil=True)
def commands(throttle, steer, max_steer, crashed, thr, st):  # pragma: no cover - compiled
    """CarWorld._commands on (N,) arrays: False if a command is not finite, else ``thr`` =
    clip(throttle, ±1) and ``st`` = clip(steer, ±1)·max_steer, zero for crashed cars."""
    for i in range(len(throttle)):
        a, b = throttle[i], steer[i]
        if not (np.isfinite(a) and np.isfinite(b)):
            return False
    for i in range(len(throttle)):
        if crashed[i]:
            thr[i] = 0.0
            st[i] = 0.0
        else:
            thr[i] = _clip(throttle[i], -1.0, 1.0)
            st[i] = _clip(steer[i], -1.0, 1.0) * max_steer
    return True
