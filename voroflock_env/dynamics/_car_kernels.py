"""Compiled per-car loops of the car simulation (numba): the tyre-force law of a substep,
the pure-pursuit tracker, the fused physics step of :meth:`CarWorld.drive
<voroflock_env.dynamics.car.CarWorld.drive>`, and the planner's candidate manoeuvres — each
one pass over the cars instead of tens to hundreds of numpy calls on (N,) arrays.

Why (profiled, ``paper-fig6``, 20 cars, the Voronoi policy in waypoint mode): a control
period is 200 physics steps, and the tracker (one call per physics step) and the force law
(one per substep) were ~2/3 of the control step, nearly all of it the fixed cost of numpy calls
on 20-element arrays; once those were compiled, the Python between them (property copies,
pymunk's batch wrappers: ~70 µs per physics step) and the planner's 338 blocks of closed forms
(~60 % of planning) were the rest.

Bit for bit: the kernels do the numpy code's floating-point operations in the same order with
the same operands (no fast-math: nothing is contracted or reassociated), with numpy's
``minimum``/``maximum``/``sign``/``mod``/``argmin``/``argmax`` rules (``sqrt`` is correctly
rounded in both).  ``servo_angles``, ``tyre_forces``, ``track_before_steer`` and
``track_after_steer`` leave every transcendental function to numpy, computed between the
kernels; ``track_command``, ``substep_forces`` and ``generate_candidates`` call the C library's
``cos``/``sin``/``atan``/``atan2`` themselves, which are numpy's wherever numpy has no SIMD
versions of them (x86-64 without AVX-512: checked, and the bit-for-bit tests made exact, by
``tests/test_car_kernels.py``); elsewhere they differ from the numpy formulation in the last
bits, deterministically.  ``shield_brake`` (the tracker's safety shield) calls the C library's
``sin``/``cos``/``atan2`` in both loops, as its reference does through Python's ``math``.
The numpy formulations are kept in ``tests/numpy_reference.py`` as the oracle of
``tests/test_car_kernels.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["servo_angles", "tyre_forces", "track_before_steer", "track_after_steer", "shield_brake", "commands",
           "track_command",
           "substep_forces", "generate_candidates", "sample_candidates", "check_points",
           "candidate_durations"]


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


# ----------------------------------------------------------------------------- fused physics step
# CarWorld.drive: one physics step of the waypoint tracker straight from pymunk's batch records,
# then the force law of each substep, without the numpy calls, property copies and record reads
# between them (~70 µs of Python per physics step at 20 cars, 200 physics steps per control
# period).  Same arithmetic as WaypointTracker.__call__ + CarWorld._commands and
# CarWorld._substep; the trigonometry here is the C library's (see "planner candidates" below:
# numpy's own where numpy has no SIMD trigonometry, which tests/test_car_kernels.py checks).


@njit(cache=True, nogil=True)
def track_command(rec, rows, ca, cp, cv, cw, paths, arcs, tangents, sdir, seg_end_of, last, kappa, idx, start, end,
                  launched, done, flowing, end_speed, cruise, deadline, elapsed, any_flow, b, wheelbase, physics_dt,
                  a_brake, max_speed, gain, mass, engine_force, lateral_accel, look_lo, look_hi, window, la_window,
                  cusp_tol, end_tol, stop_speed, steer_tol, max_steer, steer_now, crashed, thr_out, st_out,
                  traj, k, shield_on, halted, sh_centres, sh_table, sh_inner, sh_decel, sh_pad, sh_lag, sh_arc_step,
                  sh_full_speed):  # pragma: no cover - compiled
    """The tracker's commands for one physics step, read from the records ``rec`` (car i in row
    ``rows[i]``; angle, position, velocity at columns ``ca``, ``cp``, ``cv``), clipped and
    zeroed for crashed cars as CarWorld._commands (``thr_out``, ``st_out``: throttle in [−1, 1],
    front-wheel angle command in rad); the centres go to ``traj[k]``.  False if a command is
    not finite."""
    n = len(rows)
    pos = np.empty((n, 2))
    ec = np.empty(n)
    es = np.empty(n)
    v = np.empty(n)
    for i in range(n):
        r = rows[i]
        th = rec[r, ca]
        ec[i] = math.cos(th)
        es[i] = math.sin(th)
        pos[i, 0] = rec[r, cp]
        pos[i, 1] = rec[r, cp + 1]
        traj[k, i, 0] = pos[i, 0]
        traj[k, i, 1] = pos[i, 1]
        v[i] = rec[r, cv] * ec[i] + rec[r, cv + 1] * es[i]
    tan_delta = np.empty(n)
    thr = np.empty(n)
    stopped = np.empty(n, dtype=np.bool_)
    track_before_steer(pos, ec, es, v, paths, arcs, tangents, sdir, seg_end_of, last, kappa, idx, start, end,
                       launched, done, flowing, end_speed, cruise, deadline, elapsed, any_flow, b, wheelbase,
                       physics_dt, a_brake, max_speed, gain, mass, engine_force, lateral_accel, look_lo, look_hi,
                       window, la_window, cusp_tol, end_tol, stop_speed, tan_delta, thr, stopped)
    delta = np.empty(n)
    for i in range(n):
        delta[i] = math.atan(tan_delta[i])
    steer = np.empty(n)
    track_after_steer(delta, steer_now, max_steer, steer_tol, gain, v, stopped, launched, done, thr, steer)
    if shield_on:
        vel = np.empty((n, 2))
        yaw = np.empty(n)
        for i in range(n):
            r = rows[i]
            vel[i, 0] = rec[r, cv]
            vel[i, 1] = rec[r, cv + 1]
            yaw[i] = rec[r, cw]
        shield_brake(pos, vel, yaw, v, steer_now, stopped, done, halted, sh_centres, sh_table, sh_inner, sh_decel,
                     sh_pad, sh_lag, sh_arc_step, sh_full_speed, gain, max_steer, thr, steer)
    return commands(thr, steer, max_steer, crashed, thr_out, st_out)


@njit(cache=True, nogil=True)
def substep_forces(rec, rows, ca, cv, cw, delta, delta_cmd, rate, thr, set_arr, engine_force, f_roll, inv_v_eps,
                   dv_step, max_speed, f_long_max, a, k_corner, f_axle):  # pragma: no cover - compiled
    """CarWorld._substep up to the batch write: the steering servo (``delta`` in place) and
    the force law, from the records ``rec`` into the rows ``rows`` of ``set_arr``."""
    n = len(rows)
    th = np.empty(n)
    vx = np.empty(n)
    vy = np.empty(n)
    w = np.empty(n)
    for i in range(n):
        r = rows[i]
        th[i] = rec[r, ca]
        vx[i] = rec[r, cv]
        vy[i] = rec[r, cv + 1]
        w[i] = rec[r, cw]
    front = np.empty(n)
    servo_angles(th, delta, delta_cmd, rate, front)
    c = np.empty(n)
    s = np.empty(n)
    cd = np.empty(n)
    sd = np.empty(n)
    cdl = np.empty(n)
    for i in range(n):
        c[i] = math.cos(th[i])
        s[i] = math.sin(th[i])
        cd[i] = math.cos(front[i])
        sd[i] = math.sin(front[i])
        cdl[i] = math.cos(delta[i])
    out = np.empty((n, 3))
    tyre_forces(vx, vy, w, c, s, cd, sd, cdl, thr, out, engine_force, f_roll, inv_v_eps, dv_step, max_speed,
                f_long_max, a, k_corner, f_axle)
    for i in range(n):
        r = rows[i]
        set_arr[r, 0] = out[i, 0]
        set_arr[r, 1] = out[i, 1]
        set_arr[r, 2] = out[i, 2]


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
