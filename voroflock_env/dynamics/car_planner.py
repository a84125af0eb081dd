"""Low-level car controller, planning: a manoeuvre from the current pose to the algorithm's target.

The paper's control hierarchy (Sections III and V.B): every control period all cars plan at
the same instant; car i gets a target p_i(k+1) inside its safe set W_i (a star-shaped region
around its centre, already shrunk by the car's footprint radius, so "centre inside W_i" keeps
the whole body in the unshrunk set).  The car must drive there within the period without its
centre ever leaving W_i; if no manoeuvre fits, it brakes and stays inside W_i.  Fig. 5(b) of the
paper shows the three situations this module resolves: (a) room to turn: one forward arc;
(b) the natural arc would leave W_i: turn first (or drive straight first), then the rest;
(c) the target is too close beside the car for a forward turn: reverse, then drive ahead.

Geometry (kinematic bicycle)
----------------------------
Plans are built for the *rear axle*, which moves tangent to the heading: a manoeuvre is a
chain of at most four primitives (rear-axle curvature κ, signed rear-axle length s; s < 0 is
reverse), with ``|κ| ≤ curvature_margin · tan(max_steer) / wheelbase`` (at full lock the
centre then turns on ``CarParams.min_turn_radius``).  The centre is ``rear + (wheelbase/2)·e``
with e the heading, so the centre path of every primitive is exact for the kinematic model
(the centre's velocity points at ``heading + atan(κ·wheelbase/2)``: the single arc of
candidate (a) is the circle through the centre and the target whose middle lies on the rear
axle line, the exact constant-steering path, rather than the circle tangent to the heading).

Candidates (per car, generated in closed form for all cars at once)
-------------------------------------------------------------------
* ``arc``           : one forward arc (or the straight line) through the target;
* ``turn-straight`` : forward arc with ``|κ| ∈ {1, 1/2}·κ_max``, left or right, then straight to
  the target (the rear axle leaves the circle on its tangent through the target; Dubins CS);
* ``straight-turn`` : straight, then a forward arc of those curvatures (both roots);
* ``reverse``       : a reverse arc (steer left / straight / right, lengths ``REVERSE_LENGTHS``)
  followed by any of the forward kinds above from the reached pose; also a single reverse arc
  and reverse CS paths (targets behind the car).

Every candidate's centre path is sampled at most ``spacing`` (1.5 cm) apart.  A candidate is
feasible iff (1) its curvatures are admissible, (2) its travel time fits the period: per
direction segment a trapezoidal stop-to-stop profile with ``a = 0.6·engine_force/mass`` and
``max_speed``, plus the steering servo time to set the segment's first curvature while stopped
(the tracker steers at standstill; :data:`~voroflock_env.dynamics.car.STEER_RATE`), a full stop at
every direction change; (3) every sample after the start, the two points ``±margin`` off it
along the path normal, and the points ``±margin`` along the path at every segment end, are
inside W_i (the margin ramps up from 0 over the first ``margin_ramp`` of path, since the car
starts exactly where it is; it covers the tracking error of the real physics).  The feasible
candidate with the least time is chosen (ties: the shortest), except that the single forward arc
is taken whenever it is feasible (``prefer_arc``: the paper's case (a); in open space a
max-curvature turn-straight path is usually a little shorter than the arc).  The oracle is queried lazily: the
candidates of all unresolved cars are checked in order of increasing time, a few per car per
round, so a typical car costs one or two oracle calls over ~8 candidates.

A car moving at planning time first brakes straight to a stop (``v²/(2a)`` along its heading);
its plan starts from the predicted stopping pose and includes the braking segment.

Flowing motion (``braking_room`` given; the scenario's ``dynamics.motion: flow``)
-------------------------------------------------------------------------------
Stop-and-go is the paper's hierarchy but not a car's way to drive.  With a ``braking_room``
oracle a plan may end the period *moving*, and a moving car may plan without braking first:

* a car moving forward at planning time also gets the forward candidates from its current pose
  (no braking prefix, the speed profile starts at its speed; a *launch*); the braked candidates
  stay, so flowing never has fewer options than stopping;
* the chosen plan, if its last direction segment is forward, is re-timed to end exactly at the
  period's end: speed v0 → cruise v_c → end speed v_e (acceleration ``a`` each way), with
  ``v_e = v_c`` unless braking from v_c does not fit, then the largest v_e that does;
* the guarantee: the braking path from the end point (straight along the end tangent, length
  ``v_e²/(2a)``, with the tracking margin around it) must lie inside W_i(k) — checked by the
  oracle like the path — and be no longer than ``braking_room(end point)``: the radius of a disc
  around the end point that lies in W_i(k+1) *whatever the other cars do* within their own
  W_j(k) (see :func:`~voroflock_env.dynamics.fleet.braking_room_oracle`).  So at the next period
  the car can always stop inside its new safe set, and the planner of period k+1 (or the brake,
  when nothing fits) starts from a state that Prop. 4.1's argument still covers.  Where the
  room is too small the plan stops as before.

The plans (:class:`Plans`) are driven by
:class:`~voroflock_env.dynamics.car_tracker.WaypointTracker`;
:func:`~voroflock_env.dynamics.car_tracker.drive_to_targets` plans and tracks in one call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .car import STEER_RATE
from .car_params import CarParams

__all__ = [
    "KIND_NAMES",
    "KIND_CODES",
    "REVERSE_LENGTHS",
    "Plans",
    "plan_manoeuvres",
    "plan_acceleration",
]

#: Plan kinds by integer code (``Plans.kind``).  ``none``: no feasible manoeuvre, the car brakes;
#: ``stay``: the target is within :data:`STAY_RADIUS` of the car.
KIND_NAMES = ("none", "stay", "arc", "turn-straight", "straight-turn", "reverse")
KIND_CODES = {name: code for code, name in enumerate(KIND_NAMES)}
NONE, STAY, ARC, TURN_STRAIGHT, STRAIGHT_TURN, REVERSE = range(6)

#: Rear-axle lengths (m) of the first (reverse) primitive of reverse manoeuvres.
REVERSE_LENGTHS = (0.04, 0.08, 0.12, 0.16, 0.2, 0.25, 0.3, 0.4)
#: Fractions of the admissible curvature used by turn-straight / straight-turn / reverse arcs.
CURVATURE_FRACTIONS = (1.0, 0.5)
#: Target this close to the car (m) gives the trivial plan (stay).
STAY_RADIUS = 0.01
#: Fraction of engine_force / mass the plans use for acceleration and braking.
ACCEL_MARGIN = 0.6
#: Cornering limit (m/s²) of the tracker's speed reference, |v| ≤ sqrt(LATERAL_ACCEL / κ_centre);
#: a flowing plan's cruise speed respects it too.
LATERAL_ACCEL = 3.0
#: Below this end speed (m/s) a flowing plan stops instead (a crawl is a stop in all but name).
MIN_END_SPEED = 0.01
#: Forward speed (m/s) above which a car is planned as moving (a launch, or braking first).
MOVING_SPEED = 1e-3

_TWO_PI = 2.0 * math.pi
_EPS_S = 1e-9


def plan_acceleration(params: CarParams) -> float:
    """Acceleration (m/s²) of the planned speed profiles and of the tracker's braking curve."""
    return ACCEL_MARGIN * params.engine_force / params.mass


def _rear_curvature_limit(params: CarParams) -> float:
    """Largest rear-axle curvature (1/m): full lock, ``tan(max_steer) / wheelbase``."""
    return math.tan(params.max_steer) / params.wheelbase


def _trap_time(length, a, vmax):
    """Stop-to-stop time (s) over ``length`` (m) with acceleration ``a`` and speed limit ``vmax``."""
    length = np.asarray(length, float)
    full = length >= vmax * vmax / a
    return np.where(full, length / vmax + vmax / a, 2.0 * np.sqrt(np.maximum(length, 0.0) / a))


def _advance(x, y, th, k, s):
    """Rear-axle pose after a primitive of curvature ``k`` and signed length ``s`` (exact, k = 0 ok)."""
    dth = k * s
    half = 0.5 * dth
    chord = s * np.sinc(half / np.pi)
    return x + chord * np.cos(th + half), y + chord * np.sin(th + half), th + dth


def _signed_turn(delta, k, direction):
    """Rotation (rad) that moves a rigid car by the angle ``delta`` (any branch) on a circle of
    curvature ``k`` in ``direction`` (+1 forward, −1 reverse): its sign is ``direction·sign(k)``."""
    sig = direction * np.sign(k)
    return sig * np.mod(sig * delta, _TWO_PI)


# --------------------------------------------------------------------------- closed forms
# All in the local frame of the rear axle (origin, heading +x); the centre starts at (b, 0);
# (X, Y) is the target of the centre.  Each returns (k, s) arrays of its primitives and a
# validity mask (curvature limits are checked later).


def _arc(X, Y, b, direction):
    """Single arc (rear curvature k, rear length s) moving the centre from (b, 0) to (X, Y)."""
    den = X * X + Y * Y - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(den != 0.0, 2.0 * Y / den, np.inf)
        straight = np.abs(k) < 1e-9
        R = np.where(straight | ~np.isfinite(k), 1.0, 1.0 / k)
        # start and end vectors from the circle's middle (0, R)
        ax, ay = b, -R
        bx, by = X, Y - R
        delta = np.arctan2(ax * by - ay * bx, ax * bx + ay * by)
        s_arc = _signed_turn(delta, k, direction) / np.where(straight, 1.0, k)
    s = np.where(straight, X - b, s_arc)
    k = np.where(straight, 0.0, k)
    ok = np.isfinite(k) & (s * direction >= 0.0) & np.isfinite(s)
    return k, s, ok


def _cs(X, Y, b, k, direction):
    """Arc of curvature k, then straight (same direction): the rear axle leaves its circle on the
    tangent that passes through the target, which the centre then reaches driving straight."""
    R = 1.0 / k
    t2 = X * X + (Y - R) ** 2 - R * R
    ok = t2 >= 0.0
    d = direction * np.sqrt(np.maximum(t2, 0.0))
    th1 = np.arctan2(Y - R, X) - np.arctan2(-R, d)
    s1 = _signed_turn(th1, k, direction) / k
    s2 = d - b
    ok &= s2 * direction >= 0.0
    return s1, s2, ok


def _sc(X, Y, b, k, root, direction=1.0):
    """Straight, then an arc of curvature k, both in ``direction`` (``root`` ±1 picks the solution)."""
    R = 1.0 / k
    q = 2.0 * Y * R - Y * Y + b * b
    ok = q >= 0.0
    xr = root * np.sqrt(np.maximum(q, 0.0))
    s1 = X - xr
    ok &= s1 * direction >= 0.0
    delta = np.arctan2(b * (Y - R) + R * xr, b * xr - R * (Y - R))
    s2 = _signed_turn(delta, k, direction) / k
    return s1, s2, ok


@dataclass
class _Candidates:
    car: np.ndarray  # (M,) int
    kind: np.ndarray  # (M,) int
    K: np.ndarray  # (M, 4) rear curvature per primitive (slot 0: braking prefix)
    S: np.ndarray  # (M, 4) signed rear length per primitive
    ok: np.ndarray  # (M,) bool


def _generate(start, target_c, b, klim, forward_only: bool = False):
    """All candidates of all cars.  ``start`` (N, 3) rear pose after braking; ``target_c`` (N, 2).
    ``forward_only``: the forward kinds alone (a moving car's launch candidates)."""
    n = len(start)
    cars = np.arange(n)
    blocks = []  # (car, kind, [(k, s) x3], ok)

    def local(pose, tgt):
        dx, dy = tgt[:, 0] - pose[:, 0], tgt[:, 1] - pose[:, 1]
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        return c * dx + s * dy, -s * dx + c * dy

    def forward_set(pose, tgt, car_idx, prefix, kind_override=None):
        X, Y = local(pose, tgt)
        out = []
        k, s, ok = _arc(X, Y, b, 1.0)
        out.append((ARC, [prefix[0], (k, s)], ok))
        for frac in CURVATURE_FRACTIONS:
            for sign in (1.0, -1.0):
                kk = np.full(len(X), sign * frac * klim)
                s1, s2, ok = _cs(X, Y, b, kk, 1.0)
                out.append((TURN_STRAIGHT, [prefix[0], (kk, s1), (0.0 * kk, s2)], ok))
                for root in (1.0, -1.0):
                    s1, s2, ok = _sc(X, Y, b, kk, root)
                    out.append((STRAIGHT_TURN, [prefix[0], (0.0 * kk, s1), (kk, s2)], ok))
        for kind, prims, ok in out:
            blocks.append((car_idx, kind if kind_override is None else kind_override, prims, ok))

    zero = np.zeros(n)
    forward_set(start, target_c, cars, [(zero, zero)])
    if forward_only:
        return _pack(blocks, n)
    # reverse-only: single reverse arc and reverse CS
    X, Y = local(start, target_c)
    k, s, ok = _arc(X, Y, b, -1.0)
    blocks.append((cars, REVERSE, [(k, s)], ok))
    for frac in CURVATURE_FRACTIONS:
        for sign in (1.0, -1.0):
            kk = np.full(n, sign * frac * klim)
            s1, s2, ok = _cs(X, Y, b, kk, -1.0)
            blocks.append((cars, REVERSE, [(kk, s1), (0.0 * kk, s2)], ok))
            for root in (1.0, -1.0):
                s1, s2, ok = _sc(X, Y, b, kk, root, -1.0)
                blocks.append((cars, REVERSE, [(0.0 * kk, s1), (kk, s2)], ok))
    # reverse first, then forward
    for kr in (klim, 0.0, -klim):
        for length in REVERSE_LENGTHS:
            kk = np.full(n, kr)
            ss = np.full(n, -length)
            x2, y2, th2 = _advance(start[:, 0], start[:, 1], start[:, 2], kk, ss)
            pose2 = np.stack([x2, y2, th2], axis=1)
            forward_set(pose2, target_c, cars, [(kk, ss)], kind_override=REVERSE)
    return _pack(blocks, n)


def _pack(blocks, n):
    """Candidate blocks of n cars each as one :class:`_Candidates`."""
    # slot 0 is the braking prefix (filled by the caller), slots 1..3 the manoeuvre
    M = len(blocks) * n
    car = np.empty(M, dtype=np.intp)
    kind = np.empty(M, dtype=np.intp)
    K = np.zeros((M, 4))
    S = np.zeros((M, 4))
    okall = np.empty(M, dtype=bool)
    for bi, (cidx, kd, prims, ok) in enumerate(blocks):
        sl = slice(bi * n, (bi + 1) * n)
        car[sl] = cidx
        kind[sl] = kd
        okall[sl] = ok
        for j, (k, s) in enumerate(prims):
            K[sl, 1 + j] = k
            S[sl, 1 + j] = s
    # forward-only blocks carry a zero-length slot 1 (their "prefix"): harmless, it has no samples
    return _Candidates(car, kind, K, S, okall)


def _segments(S, brake):
    """Direction-segment index of every primitive slot (M, 4): a new segment starts at a moving
    slot whose direction differs from the previous moving slot's, or right after the brake slot."""
    M = len(S)
    seg = np.zeros((M, 4), dtype=np.intp)
    cur = np.full(M, -1, dtype=np.intp)
    last_dir = np.zeros(M)
    after_brake = np.zeros(M, dtype=bool)
    for j in range(4):
        moving = np.abs(S[:, j]) > _EPS_S
        d = np.sign(S[:, j])
        new = moving & ((d != last_dir) | after_brake)
        cur = cur + new
        seg[:, j] = np.maximum(cur, 0)
        last_dir = np.where(moving, d, last_dir)
        after_brake = np.where(moving, (j == 0) & brake, after_brake)
    return seg


def _launch_stop_time(length, v0, a, vmax):
    """Time (s) over ``length`` (m) starting at speed ``v0`` ≥ 0 and ending stopped (accelerate to
    at most ``vmax``, brake at ``a``); inf where braking from v0 alone needs more than ``length``."""
    length = np.asarray(length, float)
    v0 = np.asarray(v0, float)
    vp = np.sqrt(np.maximum(a * length + 0.5 * v0 * v0, 0.0))  # peak speed without the limit
    t_part = (vp - v0) / a + vp / a
    t_full = (vmax - v0) / a + vmax / a + (length - (2.0 * vmax * vmax - v0 * v0) / (2.0 * a)) / vmax
    t = np.where(vp > vmax, t_full, t_part)
    return np.where(length >= v0 * v0 / (2.0 * a) - 1e-12, t, np.inf)


def _flow_profile(length, v0, T, a, vmax, end_cap):
    """Cruise speed v_c and end speed v_e = min(v_c, end_cap) of the profile v0 → v_c → v_e that
    covers ``length`` (m) in exactly ``T`` (s) at acceleration ``a``, v_c ≤ ``vmax`` (arrays).

    The distance covered is ``v_c T − sgn(v_c − v0)(v_c − v0)²/(2a) − (v_c − v_e)²/(2a)``,
    increasing in v_c wherever the speed changes fit in T; solved by bisection.  Returns
    (v_c, v_e, ok); ok is False where no such profile exists (the plan then stops as before).
    """
    length, v0, T, vmax, end_cap = np.broadcast_arrays(*(np.asarray(x, float) for x in (length, v0, T, vmax, end_cap)))

    def covered(vc):
        ve = np.minimum(vc, end_cap)
        up, dn = vc - v0, vc - ve
        dist = vc * T - np.sign(up) * up * up / (2.0 * a) - dn * dn / (2.0 * a)
        fits = np.abs(up) / a + dn / a <= T
        return dist, fits

    lo = np.zeros_like(length)
    hi = vmax.copy()
    for _ in range(48):  # 2^-48 of 1.5 m/s: far below the tracker's resolution
        mid = 0.5 * (lo + hi)
        dist, _ = covered(mid)
        below = dist < length
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    vc = 0.5 * (lo + hi)
    dist, fits = covered(vc)
    ok = fits & (np.abs(dist - length) < 1e-6) & (T > 0)
    return vc, np.minimum(vc, end_cap), ok


def _durations(c: _Candidates, v0, steer0, params, a):
    """Planned travel time (s), its motion part (without the servo time) and the centre path
    length (m) of every candidate."""
    b = 0.5 * params.wheelbase
    vmax = params.max_speed
    wb = params.wheelbase
    M = len(c.car)
    v = v0[c.car]
    t = np.abs(v) / a  # braking prefix
    t_servo = np.zeros(M)
    brake = np.abs(c.S[:, 0]) > _EPS_S
    prev_delta = np.where(brake, 0.0, steer0[c.car])
    seg_len = np.zeros(M)
    last_dir = np.zeros(M)
    total = np.abs(c.S[:, 0])
    for j in range(1, 4):
        sj = c.S[:, j]
        moving = np.abs(sj) > _EPS_S
        d = np.sign(sj)
        new = moving & (d != last_dir)  # the first moving slot always starts a segment
        t = t + np.where(new & (seg_len > 0), _trap_time(seg_len, a, vmax), 0.0)
        seg_len = np.where(new, 0.0, seg_len)
        delta = np.arctan(wb * c.K[:, j])
        t_servo = t_servo + np.where(new, np.abs(delta - prev_delta) / STEER_RATE, 0.0)
        prev_delta = np.where(moving, delta, prev_delta)
        last_dir = np.where(moving, d, last_dir)
        lj = np.abs(sj) * np.sqrt(1.0 + (b * c.K[:, j]) ** 2)
        seg_len = seg_len + np.where(moving, lj, 0.0)
        total = total + np.where(moving, lj, 0.0)
    t = t + np.where(seg_len > 0, _trap_time(seg_len, a, vmax), 0.0)
    return t + t_servo, t, total


def _sample(start0, K, S, b, spacing, brake):
    """Dense samples of candidates (nc rows).

    ``start0`` (nc, 3) rear pose at slot 0; K, S (nc, 4).  Returns a dict of padded arrays:
    ``centre (nc, P, 2)``, ``heading``, ``kappa``, ``dir``, ``seg`` (nc, P), ``n`` (nc,).
    Padding repeats the last sample.
    """
    nc = len(K)
    stretch = np.sqrt(1.0 + (b * K) ** 2)
    cnt = np.where(np.abs(S) > _EPS_S, np.maximum(np.ceil(np.abs(S) * stretch / spacing), 1), 0).astype(np.intp)
    n = 1 + cnt.sum(axis=1)
    P = int(n.max()) if nc else 1
    # start pose of every slot
    poses = np.empty((nc, 4, 3))
    x, y, th = start0[:, 0], start0[:, 1], start0[:, 2]
    for j in range(4):
        poses[:, j] = np.stack([x, y, th], axis=1)
        x, y, th = _advance(x, y, th, K[:, j], S[:, j])
    seg = _segments(S, brake)
    offs = 1 + np.concatenate([np.zeros((nc, 1), np.intp), np.cumsum(cnt, axis=1)[:, :-1]], axis=1)
    flat_cnt = cnt.ravel()
    pair = np.repeat(np.arange(nc * 4), flat_cnt)
    first = np.repeat(np.cumsum(flat_cnt) - flat_cnt, flat_cnt)
    i_local = np.arange(len(pair)) - first + 1  # 1..cnt
    row, slot = pair // 4, pair % 4
    u = S[row, slot] * i_local / cnt[row, slot]
    ps = poses[row, slot]
    sx, sy, sth = _advance(ps[:, 0], ps[:, 1], ps[:, 2], K[row, slot], u)
    col = offs[row, slot] + i_local - 1

    rear = np.empty((nc, P, 3))
    kappa = np.empty((nc, P))
    dirs = np.empty((nc, P), dtype=np.int8)
    segs = np.empty((nc, P), dtype=np.intp)
    rear[:, 0] = start0
    # first moving slot gives the attributes of sample 0
    moving = np.abs(S) > _EPS_S
    j0 = np.where(moving.any(axis=1), np.argmax(moving, axis=1), 0)
    r = np.arange(nc)
    kappa[:, 0] = K[r, j0]
    dirs[:, 0] = np.where(moving.any(axis=1), np.sign(S[r, j0]), 1).astype(np.int8)
    segs[:, 0] = seg[r, j0]
    rear[row, col] = np.stack([sx, sy, sth], axis=1)
    kappa[row, col] = K[row, slot]
    dirs[row, col] = np.sign(S[row, slot]).astype(np.int8)
    segs[row, col] = seg[row, slot]
    # pad with the last sample
    idx = np.minimum(np.arange(P)[None, :], (n - 1)[:, None])
    rear = np.take_along_axis(rear, idx[..., None], axis=1)
    kappa = np.take_along_axis(kappa, idx, axis=1)
    dirs = np.take_along_axis(dirs, idx, axis=1)
    segs = np.take_along_axis(segs, idx, axis=1)
    th = rear[..., 2]
    centre = rear[..., :2] + b * np.stack([np.cos(th), np.sin(th)], axis=-1)
    return dict(centre=centre, heading=th, kappa=kappa, dir=dirs, seg=segs, n=n)


def _check_points(smp, b, margin, margin_ramp):
    """Points to test for each sampled candidate (nc, Q, 2) and the mask of those that count."""
    centre, th, kappa, n = smp["centre"], smp["heading"], smp["kappa"], smp["n"]
    nc, P = th.shape
    valid = np.arange(P)[None, :] < n[:, None]
    valid[:, 0] = False  # the car is where it is
    if margin <= 0:
        return centre, valid
    step = np.linalg.norm(np.diff(centre, axis=1), axis=2)
    s = np.concatenate([np.zeros((nc, 1)), np.cumsum(step, axis=1)], axis=1)
    m = margin * np.clip(s / margin_ramp, 0.0, 1.0) if margin_ramp > 0 else np.full_like(s, margin)
    phi = th + np.arctan(b * kappa)  # direction of the centre's velocity (up to sign)
    tang = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    nrm = np.stack([-tang[..., 1], tang[..., 0]], axis=-1)
    left = centre + m[..., None] * nrm
    right = centre - m[..., None] * nrm
    # segment ends: last sample of each segment (≤ 4 per candidate)
    seg = smp["seg"]
    is_end = np.zeros((nc, P), dtype=bool)
    is_end[:, :-1] = seg[:, 1:] != seg[:, :-1]
    is_end[np.arange(nc), n - 1] = True
    is_end &= valid
    order = np.argsort(~is_end, axis=1, kind="stable")[:, :4]
    end_ok = np.take_along_axis(is_end, order, axis=1)
    ec = np.take_along_axis(centre, order[..., None], axis=1)
    et = np.take_along_axis(tang, order[..., None], axis=1)
    em = np.take_along_axis(m, order, axis=1)[..., None]
    pts = np.concatenate([centre, left, right, ec + em * et, ec - em * et], axis=1)
    mask = np.concatenate([valid, valid, valid, end_ok, end_ok], axis=1)
    return pts, mask


@dataclass
class Plans:
    """Manoeuvres of N cars for one control period.

    Attributes
    ----------
    path : (N, P, 2) float
        Planned centre positions (m), ``n_points[i]`` valid samples per car (≤ 1.5 cm apart),
        padded by repeating the last one.  Sample 0 is the car's position at planning time.
    heading : (N, P) float
        Planned heading (rad) at each sample.
    kappa : (N, P) float
        Rear-axle curvature (1/m) of the primitive that ends at each sample.
    segment_dir : (N, P) int8
        +1 forward, −1 reverse: the direction of the motion that arrives at each sample (sample
        0: that of the first motion).
    segment_id : (N, P) int
        Direction segment of each sample (a stop separates segments; the sample ending one
        segment starts the next in the tracker).
    n_points : (N,) int
    length : (N,) float
        Length of the centre path (m).
    duration : (N,) float
        Planned travel time (s), ≤ the control period where feasible.
    kind : (N,) int
        Code into :data:`KIND_NAMES`.
    feasible : (N,) bool
        False: no manoeuvre fits; the car brakes to a stop (path = its position).
    targets : (N, 2) float
        The targets asked for (m).
    candidates_checked : (N,) int
        Candidates whose samples went to the oracle.
    end_speed : (N,) float
        Planned speed (m/s) at the end of the path: 0 for stopping plans; > 0 for a flowing plan,
        which arrives at the period's end and whose braking path from there was checked.
    cruise_speed : (N,) float
        A flowing plan's cruise speed (m/s) on its last segment (0 for stopping plans).
    launch : (N,) bool
        The plan starts at the car's current speed, without braking first.
    """

    path: np.ndarray
    heading: np.ndarray
    kappa: np.ndarray
    segment_dir: np.ndarray
    segment_id: np.ndarray
    n_points: np.ndarray
    length: np.ndarray
    duration: np.ndarray
    kind: np.ndarray
    feasible: np.ndarray
    targets: np.ndarray
    candidates_checked: np.ndarray
    end_speed: np.ndarray | None = None
    cruise_speed: np.ndarray | None = None
    launch: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.kind)
        for name in ("end_speed", "cruise_speed"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(n))
        if self.launch is None:
            self.launch = np.zeros(n, dtype=bool)

    @property
    def kind_names(self) -> list:
        return [KIND_NAMES[int(k)] for k in self.kind]


def plan_manoeuvres(
    poses,
    speeds,
    targets,
    inside: Callable[[np.ndarray, np.ndarray], np.ndarray],
    params: CarParams,
    *,
    margin: float = 0.03,
    margin_ramp: float = 0.1,
    steering=None,
    curvature_margin: float = 0.9,
    spacing: float = 0.015,
    time_budget: float | None = None,
    batch: int = 6,
    prefer_arc: bool = True,
    braking_room: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> Plans:
    """Plan every car's manoeuvre to its target for one control period.

    Parameters
    ----------
    poses : (N, 3) float
        Centre x, y (m) and heading (rad).
    speeds : (N,) float
        Signed speed along the heading (m/s); a moving car first brakes straight to a stop.
    targets : (N, 2) float
        Targets of the centres (m), normally inside W_i.
    inside : callable
        ``inside(rows (n,) int, points (n, P, 2)) -> (n, P) bool``: membership of ``points[k]`` in
        W of car ``rows[k]`` (the caller's oracle; W already shrunk by the footprint radius).
    params : CarParams
    margin : float
        Tracking margin (m): the points ``±margin`` off every sample across the path (and along it
        at segment ends) must be inside W too.  Ramps from 0 over the first ``margin_ramp`` m.
    steering : (N,) float, optional
        Current front-wheel angles (rad), for the servo time of the first segment (default 0).
    curvature_margin : float
        Fraction of the full-lock curvature plans may use (the rest is left to the tracker).
    spacing : float
        Largest distance between centre samples (m), ≤ 0.02.
    time_budget : float, optional
        Time available (s); default ``params.control_period``.
    batch : int
        Candidates per car per oracle round.
    prefer_arc : bool
        Take the single forward arc whenever it is feasible (the paper's Fig. 5(b)a: "sufficient
        space to turn"), even where a max-curvature turn-straight path would be a little faster;
        otherwise the least-time candidate.
    braking_room : callable, optional
        ``braking_room(rows (n,), points (n, P, 2)) -> (n, P)``: the longest braking path (m) a
        car may carry out of the period from each point (see "Flowing motion" above;
        :func:`~voroflock_env.dynamics.fleet.braking_room_oracle`).  None (default): every plan
        ends stopped, and a moving car brakes first — the paper's stop-and-go hierarchy.

    Returns
    -------
    Plans
    """
    poses = np.asarray(poses, float).reshape(-1, 3)
    N = len(poses)
    speeds = np.broadcast_to(np.asarray(speeds, float), (N,)).copy()
    targets = np.asarray(targets, float).reshape(N, 2)
    steer0 = np.zeros(N) if steering is None else np.broadcast_to(np.asarray(steering, float), (N,)).copy()
    budget = params.control_period if time_budget is None else float(time_budget)
    b = 0.5 * params.wheelbase
    a = plan_acceleration(params)
    klim = curvature_margin * _rear_curvature_limit(params)

    centre0 = poses[:, :2]
    th0 = poses[:, 2]
    rear0 = centre0 - b * np.stack([np.cos(th0), np.sin(th0)], axis=1)
    brake_len = speeds * np.abs(speeds) / (2.0 * a)
    brake = np.abs(speeds) > 1e-3
    brake_len = np.where(brake, brake_len, 0.0)
    x1, y1, _ = _advance(rear0[:, 0], rear0[:, 1], th0, np.zeros(N), brake_len)
    start = np.stack([x1, y1, th0], axis=1)
    start0 = np.stack([rear0[:, 0], rear0[:, 1], th0], axis=1)

    cand = _generate(start, targets, b, klim)
    n_braked = len(cand.car)
    flow = braking_room is not None
    moving = np.flatnonzero(speeds > MOVING_SPEED) if flow else np.zeros(0, dtype=np.intp)
    if moving.size:
        # launch candidates: the forward kinds from where the moving car is, at its speed
        lc = _generate(start0[moving], targets[moving], b, klim, forward_only=True)
        cand = _Candidates(np.concatenate([cand.car, moving[lc.car]]), np.concatenate([cand.kind, lc.kind]),
                           np.concatenate([cand.K, lc.K]), np.concatenate([cand.S, lc.S]),
                           np.concatenate([cand.ok, lc.ok]))
    launch = np.arange(len(cand.car)) >= n_braked
    bad = ~(cand.ok & np.all(np.isfinite(cand.K), axis=1) & np.all(np.isfinite(cand.S), axis=1))
    cand.ok &= ~bad
    cand.K[bad] = 0.0
    cand.S[bad] = 0.0
    cand.S[:, 0] = np.where(launch, 0.0, brake_len[cand.car])
    brake_c = brake[cand.car] & ~launch  # sampling: slot 0 is a braking segment
    t, t_motion, total = _durations(cand, speeds, steer0, params, a)
    if moving.size:
        # a launch keeps moving: no stop to set the steering, its profile starts at v0
        t_motion = np.where(launch, _launch_stop_time(total, np.maximum(speeds[cand.car], 0.0), a,
                                                      params.max_speed), t_motion)
        t = np.where(launch, t_motion, t)
    kabs_ok = np.all(np.abs(cand.K) <= klim * (1 + 1e-9), axis=1)
    ok = cand.ok & kabs_ok & (t <= budget) & np.all(np.isfinite(cand.S), axis=1)
    stay = np.linalg.norm(targets - centre0, axis=1) <= STAY_RADIUS

    # order each car's admissible candidates by (time, length)
    idx = np.flatnonzero(ok & ~stay[cand.car])
    # (kinds are coded simplest first: an arc beats an equal straight-turn with a zero arc; with
    # prefer_arc the single arc goes first whenever it is feasible: the paper's case (a))
    not_arc = (cand.kind[idx] != ARC) if prefer_arc else np.zeros(idx.size, dtype=bool)
    order = np.lexsort((cand.kind[idx], np.round(total[idx], 9), np.round(t_motion[idx], 9), not_arc,
                        cand.car[idx]))
    idx = idx[order]
    car_of = cand.car[idx]
    first = np.searchsorted(car_of, np.arange(N))
    count = np.searchsorted(car_of, np.arange(N), side="right") - first

    chosen = np.full(N, -1, dtype=np.intp)
    checked = np.zeros(N, dtype=np.intp)
    pos = np.zeros(N, dtype=np.intp)
    round_size = batch
    while True:
        todo = np.flatnonzero((chosen < 0) & (pos < count) & ~stay)
        if todo.size == 0:
            break
        take = np.minimum(count[todo] - pos[todo], round_size)
        rows_car = np.repeat(todo, take)
        rank = np.arange(take.sum()) - np.repeat(np.cumsum(take) - take, take)
        cidx = idx[first[rows_car] + pos[rows_car] + rank]
        smp = _sample(start0[rows_car], cand.K[cidx], cand.S[cidx], b, spacing, brake_c[cidx])
        pts, mask = _check_points(smp, b, margin, margin_ramp)
        ins = np.asarray(inside(rows_car, pts), dtype=bool)
        good = np.all(ins | ~mask, axis=1)
        checked[todo] += take
        # first good candidate of each car in this round (rows are in rank order per car)
        for r in np.flatnonzero(good)[::-1]:
            chosen[rows_car[r]] = cidx[r]
        pos[todo] += take
        round_size *= 4

    # assemble the plans
    feasible = (chosen >= 0) | stay
    kind = np.where(stay, STAY, np.where(chosen >= 0, cand.kind[np.maximum(chosen, 0)], NONE))
    sel = np.flatnonzero(chosen >= 0)
    if sel.size:
        smp = _sample(start0[sel], cand.K[chosen[sel]], cand.S[chosen[sel]], b, spacing, brake_c[chosen[sel]])
        P = smp["centre"].shape[1]
    else:
        P = 1
    path = np.repeat(centre0[:, None, :], P, axis=1)
    heading = np.repeat(th0[:, None], P, axis=1)
    kappa = np.zeros((N, P))
    sdir = np.ones((N, P), dtype=np.int8)
    sid = np.zeros((N, P), dtype=np.intp)
    n_points = np.ones(N, dtype=np.intp)
    length = np.zeros(N)
    duration = np.zeros(N)
    if sel.size:
        path[sel] = smp["centre"]
        heading[sel] = smp["heading"]
        kappa[sel] = smp["kappa"]
        sdir[sel] = smp["dir"]
        sid[sel] = smp["seg"]
        n_points[sel] = smp["n"]
        length[sel] = total[chosen[sel]]
        duration[sel] = t[chosen[sel]]
    end_speed = np.zeros(N)
    cruise = np.zeros(N)
    launched = np.zeros(N, dtype=bool)
    launched[sel] = launch[chosen[sel]]
    if flow and sel.size:
        ve, vc, ok = _flowing(sel, cand, chosen, launch, t, t_motion, total, smp, speeds, inside, braking_room,
                              params, a, b, margin, spacing, budget)
        end_speed[sel] = np.where(ok, ve, 0.0)
        cruise[sel] = np.where(ok, vc, 0.0)
        duration[sel] = np.where(ok, budget, duration[sel])
    return Plans(
        path=path,
        heading=heading,
        kappa=kappa,
        segment_dir=sdir,
        segment_id=sid,
        n_points=n_points,
        length=length,
        duration=duration,
        kind=kind.astype(np.intp),
        feasible=feasible,
        targets=targets.copy(),
        candidates_checked=checked,
        end_speed=end_speed,
        cruise_speed=cruise,
        launch=launched,
    )


def _flowing(sel, cand, chosen, launch, t, t_motion, total, smp, speeds, inside, braking_room, params, a, b,
             margin, spacing, budget):
    """End and cruise speeds of the chosen plans ``sel`` re-timed to flow (see the module's
    "Flowing motion"): (v_e, v_c, ok) per row of ``sel``; ok False keeps the stopping plan."""
    c = chosen[sel]
    vmax = params.max_speed
    single = np.isin(cand.kind[c], (ARC, TURN_STRAIGHT, STRAIGHT_TURN))  # one forward segment after any brake
    v0 = np.where(launch[c], np.maximum(speeds[sel], 0.0), 0.0)
    seg_len = total[c] - np.abs(cand.S[c, 0])  # the forward segment (the braking prefix is straight)
    # the time before the segment: braking and the steering set at standstill (launch: none)
    t_pre = np.where(launch[c], 0.0, t[c] - _trap_time(seg_len, a, vmax))
    kmax = np.abs(cand.K[c, 1:]).max(axis=1)
    kc = kmax / np.sqrt(1.0 + (b * kmax) ** 2)
    v_lim = np.minimum(vmax, np.sqrt(LATERAL_ACCEL / np.maximum(kc, 1e-9)))
    T = budget - t_pre
    vc, ve, ok = _flow_profile(seg_len, v0, T, a, v_lim, np.inf)
    ok &= single & (seg_len > STAY_RADIUS)
    # the braking path from the end: along the end tangent, with the tracking margin around it
    n = smp["n"] - 1
    r = np.arange(len(sel))
    end = smp["centre"][r, n]
    phi = smp["heading"][r, n] + np.arctan(b * smp["kappa"][r, n])
    tang = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    nrm = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    brake_len = np.where(ok, ve * ve / (2.0 * a), 0.0)
    reach = brake_len + margin
    k = int(np.ceil(reach.max() / spacing)) if len(sel) else 1
    u = np.minimum(spacing * np.arange(1, k + 1)[None, :], reach[:, None])  # (n, k)
    line = end[:, None, :] + u[..., None] * tang[:, None, :]
    pts = np.concatenate([line, line + margin * nrm[:, None, :], line - margin * nrm[:, None, :]], axis=1)
    ins = np.asarray(inside(sel, pts), dtype=bool)
    good = ins[:, :k] & ins[:, k:2 * k] & ins[:, 2 * k:]
    # the longest braking path the line and the room allow (the first bad sample ends it)
    first_bad = np.where(good.all(axis=1), k, np.argmax(~good, axis=1))
    line_ok = np.where(first_bad >= k, reach, spacing * first_bad) - margin
    room = np.asarray(braking_room(sel, end[:, None, :]), dtype=float)[:, 0] - margin
    allowed = np.minimum(line_ok, room)
    full = ok & (brake_len <= allowed)
    # braking from v_c does not fit: slow down to the largest end speed that does
    cap = np.sqrt(2.0 * a * np.maximum(allowed, 0.0))
    vc2, ve2, ok2 = _flow_profile(seg_len, v0, T, a, v_lim, cap)
    part = ok & ~full & ok2 & (ve2 >= MIN_END_SPEED)
    vc = np.where(full, vc, vc2)
    ve = np.where(full, ve, ve2)
    return ve, vc, (full | part) & (ve >= MIN_END_SPEED)
