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

from .._lazy import car_planner_kernels as _car_kernels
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
_FRACTIONS = np.array(CURVATURE_FRACTIONS)  # as the compiled candidate generator takes them
_REVERSE = np.array(REVERSE_LENGTHS)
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


@dataclass
class _Candidates:
    car: np.ndarray  # (M,) int
    kind: np.ndarray  # (M,) int
    K: np.ndarray  # (M, 4) rear curvature per primitive (slot 0: braking prefix)
    S: np.ndarray  # (M, 4) signed rear length per primitive
    ok: np.ndarray  # (M,) bool


def _generate(start, target_c, b, klim, forward_only: bool = False):
    """All candidates of all cars.  ``start`` (N, 3) rear pose after braking; ``target_c`` (N, 2).
    ``forward_only``: the forward kinds alone (a moving car's launch candidates).

    Blocks of N rows (row ``block·N + car``), in this order: from the start pose the forward set
    (``arc``; per curvature fraction and side ``turn-straight`` then ``straight-turn`` for both
    roots), then (unless ``forward_only``) the reverse-only kinds (one reverse arc; per fraction
    and side reverse CS, then SC for both roots), then for each reverse curvature (κ_max, 0,
    −κ_max) and length in :data:`REVERSE_LENGTHS` the forward set from the reached pose.  Slot 0 of
    K and S (the braking prefix) is left zero; the forward sets carry their prefix in slot 1.

    One compiled pass (:func:`~voroflock_env.dynamics._car_kernels.generate_candidates`, 36×
    the numpy formulation's speed at 20 cars: 338 blocks of closed forms on (N,) arrays were ~60 %
    of planning); the numpy formulation is the oracle in ``tests/numpy_reference.py``.
    """
    start = np.ascontiguousarray(start, dtype=float)
    n = len(start)
    K, S, ok, kind = _car_kernels.generate_candidates(start, np.ascontiguousarray(target_c, dtype=float), float(b),
                                                      float(klim), _FRACTIONS, _REVERSE, bool(forward_only))
    return _Candidates(np.tile(np.arange(n), len(kind) // max(n, 1)), kind, K, S, ok)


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
    length (m) of every candidate.

    Per direction segment a stop-to-stop trapezoid (:func:`_trap_time`), after the braking
    prefix (|v0| / a), plus the servo time to set each segment's first curvature at standstill
    (|Δδ| / STEER_RATE).  One compiled pass
    (:func:`~voroflock_env.dynamics._car_kernels.candidate_durations`; the numpy formulation is
    the oracle in ``tests/numpy_reference.py``).
    """
    return _car_kernels.candidate_durations(np.ascontiguousarray(c.car, dtype=np.intp), np.ascontiguousarray(c.K),
                                            np.ascontiguousarray(c.S), np.ascontiguousarray(v0, dtype=float),
                                            np.ascontiguousarray(steer0, dtype=float), float(a),
                                            float(params.max_speed), float(params.wheelbase), float(STEER_RATE),
                                            _EPS_S)


def _sample(start0, K, S, b, spacing, brake):
    """Dense samples of candidates (nc rows).

    ``start0`` (nc, 3) rear pose at slot 0; K, S (nc, 4).  Returns a dict of padded arrays:
    ``centre (nc, P, 2)``, ``heading``, ``kappa``, ``dir``, ``seg`` (nc, P), ``n`` (nc,).
    Padding repeats the last sample.  Each primitive slot holds ``ceil(length / spacing)``
    samples (centre path length; at least one when it moves); a sample's direction segment
    starts anew at a moving slot whose direction differs from the previous moving one's, or right
    after the braking slot.  One compiled pass
    (:func:`~voroflock_env.dynamics._car_kernels.sample_candidates`; the numpy formulation is the
    oracle in ``tests/numpy_reference.py``).
    """
    centre, heading, kappa, dirs, segs, n = _car_kernels.sample_candidates(
        np.ascontiguousarray(start0, dtype=float), np.ascontiguousarray(K, dtype=float),
        np.ascontiguousarray(S, dtype=float), float(b), float(spacing), np.ascontiguousarray(brake, dtype=bool),
        _EPS_S)
    return dict(centre=centre, heading=heading, kappa=kappa, dir=dirs, seg=segs, n=n)


def _check_points(smp, b, margin, margin_ramp):
    """Points to test for each sampled candidate (nc, Q, 2) and the mask of those that count:
    every sample after the first, the points ``±m`` across the path (m the margin, ramped up from
    0 over the first ``margin_ramp`` m of path), and ``±m`` along it at the first four segment
    ends.  Compiled (:func:`~voroflock_env.dynamics._car_kernels.check_points`)."""
    centre, n = smp["centre"], smp["n"]
    if margin <= 0:
        valid = np.arange(centre.shape[1])[None, :] < n[:, None]
        valid[:, 0] = False  # the car is where it is
        return centre, valid
    return _car_kernels.check_points(centre, smp["heading"], smp["kappa"], smp["seg"], n, float(b), float(margin),
                                     float(margin_ramp))


def _all_inside(inside, rows, pts, mask, probe_stride: int = 8):
    """Rows whose counted points (``mask``) are all inside W (the ``inside`` oracle).

    With ``probe_stride`` > 1 every probe_stride-th point is tested first and only the rows that
    pass are tested in full: the same answer (a point's membership does not depend on the other
    points of the call), with the oracle's work cut where most rows fail.
    """
    if probe_stride > 1 and pts.shape[1] > probe_stride:
        probe = slice(0, None, probe_stride)
        good = np.all(np.asarray(inside(rows, pts[:, probe]), dtype=bool) | ~mask[:, probe], axis=1)
        sub = np.flatnonzero(good)
        if sub.size:
            ins = np.asarray(inside(rows[sub], pts[sub]), dtype=bool)
            good[sub] = np.all(ins | ~mask[sub], axis=1)
        return good
    return np.all(np.asarray(inside(rows, pts), dtype=bool) | ~mask, axis=1)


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
        # the first round's candidates are mostly feasible; later rounds' mostly not, and a
        # sparse probe of their points rejects most of those at a fraction of the oracle's cost
        good = _all_inside(inside, rows_car, pts, mask, probe_stride=1 if round_size == batch else 8)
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
