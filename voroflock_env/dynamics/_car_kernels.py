"""Compiled per-car loops of the car physics (numba): the steering servo and the tyre-force law
of a substep, the commands' clipping, and the fused physics step of :meth:`CarWorld.drive
<voroflock_env.dynamics.car.CarWorld.drive>` (the tracker's commands straight from pymunk's
batch records, then the force law) — each one pass over the cars instead of tens to hundreds of
numpy calls on (N,) arrays.  The tracker's loops are in
:mod:`~voroflock_env.dynamics._car_tracker_kernels` (the fused step calls them), the planner's
candidate manoeuvres in :mod:`~voroflock_env.dynamics._car_planner_kernels`, numpy's float rules
in :mod:`~voroflock_env.dynamics._car_numpy_rules`.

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

from ._car_numpy_rules import _clip
from ._car_tracker_kernels import shield_brake, track_after_steer, track_before_steer

__all__ = ["servo_angles", "tyre_forces", "commands", "track_command", "substep_forces"]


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
# CarWorld._substep; the trigonometry here is the C library's (see _car_planner_kernels:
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
