"""Low-level car controller, tracking: drive the planned manoeuvres with the physics.

The plans come from :func:`~voroflock_env.dynamics.car_planner.plan_manoeuvres`.

Tracking
--------
:class:`WaypointTracker` follows the planned path with pure pursuit, batched over cars:
forward segments steer the *centre* onto the circle through the lookahead point (exact for the
kinematic bicycle: ``tan δ = 2·L·y / (d² + L·x)`` for the lookahead point (x, y) at distance d in
the car frame), reverse segments use the rear-axle geometry (``tan δ = 2·L·y_r / d_r²`` on the
rear-axle path).  The lookahead (0.08–0.14 m, growing with speed) runs past the end of a
segment along its end tangent.  Speed reference ``v_ref = ±min(max_speed, sqrt(2·a·remaining))``
on the current direction segment; ``throttle = clip(gain·(v_ref − v), −1, 1)``.  At a cusp the car
stops, sets the next segment's steering at standstill, then goes on; at the end it holds the
brake.  A flowing plan's last segment (``Plans.end_speed > 0``, ``dynamics.motion: flow``) runs
on schedule instead: ``v_ref = min(max(v_c, remaining / time left), sqrt(v_e² + 2·a·remaining))``,
so the car arrives at the period's end at about the end speed; passing the end it brakes
straight (the braking path the planner checked).  A launch (a plan that starts moving) never
stops to set its steering.

Safety shield
-------------
The planner's tracking margin (3 cm) covers the physics' usual tracking error (≤ 2 cm), not all
of it: a max-curvature reverse-then-forward manoeuvre was measured 4 cm off its plan (tyre slip
at the cornering limit, after a reverse that ended 2 cm off), and its car left W_i by 0.6 mm.  So
the tracker also watches W_i itself.  :func:`drive_to_targets` takes ``shield_table``, per car
lower bounds of W_i's extent over 256 angular sectors around its centre (the env's:
:func:`~voroflock_env.dynamics.fleet.shield_table`, exact for the half-planes; any oracle's:
:func:`shield_tables`), and every physics step a moving car tests its *stopping arc* — where
its centre would go braking now, ``|v|²/(2·0.9·engine_force/mass) + 5 mm + |v|·physics_dt``
along its velocity, turning at its yaw rate (so a sliding car is predicted to slide on), every
5 mm — against the table.  Where that arc would leave W_i the car is halted for the rest of the
period: full brake, wheels held, done once stopped (info ``shielded``).  A car that tracks its
plan never triggers it (its stopping arc stays near the plan, which is 3 cm inside W_i), so
rollouts where the margin sufficed are unchanged.

The tracker runs every physics step (200 times a control period), so it is two compiled passes
over the cars (:mod:`~voroflock_env.dynamics._car_kernels`) around numpy's ``arctan`` of the
steering angle: the numpy formulation's arithmetic, bit for bit (``tests/test_car_kernels.py``).
:func:`drive_to_targets` runs it fused with the physics (:meth:`CarWorld.drive
<voroflock_env.dynamics.car.CarWorld.drive>`: the same passes read straight from pymunk's
records, the same motion).

:func:`drive_to_targets` is the env's waypoint step: plan, track for one control period, and
report the outcome (see there for what ``excursion`` measures); it drives a
:class:`~voroflock_env.dynamics.car.CarWorld` or a
:class:`~voroflock_env.dynamics.car_kinematic.KinematicCars`.
"""

from __future__ import annotations

import numpy as np

from .._lazy import car_tracker_kernels as _car_kernels
from ..controller import _least_over_sectors, _sector_directions
from .car import recorded_drive
from .car_params import CarParams
from .car_planner import LATERAL_ACCEL, Plans, plan_acceleration, plan_manoeuvres

__all__ = ["WaypointTracker", "drive_to_targets", "shield_tables"]

#: Sectors of the shield's polar table of W_i (1.4° wide), and the rays cast across each.
SHIELD_DIRECTIONS = 256
SHIELD_SUB_RAYS = 4
#: The shield's braking deceleration, as a share of the engine's (full brake: engine_force/mass,
#: plus rolling resistance): below 1 so the stopping distance it tests is an over-estimate.
SHIELD_DECEL_SHARE = 0.9
#: m kept between the shield's table and W_i's boundary.
SHIELD_SLACK = 0.001


class WaypointTracker:
    """Batched pure-pursuit path tracker with a stopping speed profile (a world controller).

    ``tracker(world) -> (throttle (N,), steer (N,))`` in [−1, 1]; ``world`` has ``positions``,
    ``headings``, ``speeds`` (signed, m/s) and ``steering`` (rad).  Per car state: the current
    direction segment, the progress index on it, whether the segment's steering was set at
    standstill, and whether the car is done (holding the brake at the target).

    Parameters
    ----------
    plans : Plans
    params : CarParams
    gain : float
        Throttle per m/s of speed error.
    lookahead : (float, float)
        Pure-pursuit lookahead range (m); ``clip(0.07 + 0.05·|v|, *lookahead)``.  Shorter than the
        textbook 0.15–0.25 m: a long lookahead cuts the corner where a max-curvature arc meets a
        straight (measured: 3 cm off the plan with 0.15–0.25 m, 1.5 cm with these).
    tolerance : float
        :meth:`status` reports ``reached`` within this distance of the target (m).
    lateral_accel : float
        Cornering speed limit ``sqrt(lateral_accel / κ)`` (m/s²) over the path up to the lookahead
        point: keeps the tyre slip, hence the deviation from the kinematic plan, small.
    shield : (centres (N, 2), table (N, M)) or None
        The safety shield (module docstring): W_i's sector bounds around each car's centre at
        planning time; ``halted`` marks the cars it stopped.  None: no shield.
    """

    window = 12  # samples searched ahead for the projection
    la_window = 40  # samples searched ahead for the lookahead point
    cusp_tol = 0.015  # m of remaining segment length at which a stopped car switches segments
    end_tol = 0.004  # m of remaining length at which a stopped car is done at the target
    stop_speed = 0.05  # m/s counted as stopped
    steer_tol = 0.06  # rad: steering error allowed before driving off from standstill
    shield_pad = 0.005  # m added to the shield's stopping distance (the proportional tail below full_speed)
    shield_full_speed = 0.06  # m/s above which a halted car brakes at full force
    shield_arc_step = 0.005  # m between the points of the stopping arc the shield tests

    def __init__(self, plans: Plans, params: CarParams, *, gain: float = 4.0, lookahead=(0.08, 0.14),
                 tolerance: float = 0.03, lateral_accel: float = LATERAL_ACCEL, shield=None) -> None:
        self.plans = plans
        self.params = params
        self.gain = float(gain)
        self.lookahead = (float(lookahead[0]), float(lookahead[1]))
        self.tolerance = float(tolerance)
        self.lateral_accel = float(lateral_accel)
        self.a_brake = plan_acceleration(params)
        N, P = plans.heading.shape
        self.N, self.P = N, P
        b = 0.5 * params.wheelbase
        self.b = b
        th = plans.heading
        self.centre = plans.path
        self.rear = plans.path - b * np.stack([np.cos(th), np.sin(th)], axis=-1)
        n = plans.n_points
        self.last = n - 1
        self.sid = plans.segment_id
        self.sdir = plans.segment_dir.astype(float)
        # cumulative arc length on each tracked path
        self.s_c = self._cumlen(self.centre)
        self.s_r = self._cumlen(self.rear)
        # end index of every sample's segment
        ar = np.arange(P)
        is_end = np.zeros((N, P), dtype=bool)
        is_end[:, :-1] = self.sid[:, 1:] != self.sid[:, :-1]
        is_end[np.arange(N), self.last] = True
        is_end &= ar[None, :] <= self.last[:, None]
        # next end at or after each index
        nxt = np.where(is_end, ar[None, :], P)
        self.seg_end_of = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]
        self.seg_end_of = np.minimum(self.seg_end_of, self.last[:, None])
        # unit tangents of both paths per sample, pointing forward along the car (exact: the rear
        # axle moves along the heading, the centre at heading + atan(b·κ)); travel = d_seg·t
        phi = th + np.arctan(b * plans.kappa)
        self.t_c = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        self.t_r = np.stack([np.cos(th), np.sin(th)], axis=-1)
        # both tracked paths stacked, [0] rear axle (reverse), [1] centre (forward): every call
        # gathers the few samples it needs by (path, car, index) instead of selecting whole
        # (N, P) arrays per car and physics step
        self._paths = np.stack([self.rear, self.centre])
        self._arcs = np.stack([self.s_r, self.s_c])
        self._tangents = np.stack([self.t_r, self.t_c])
        # state
        self.start = np.zeros(N, dtype=np.intp)
        self.end = self.seg_end_of[:, 0].copy()
        self.idx = np.zeros(N, dtype=np.intp)
        self.launched = np.asarray(plans.launch, dtype=bool).copy()  # a launch never stops to steer
        self.done = (n <= 1) | ~plans.feasible
        self._rows = np.arange(N)
        # flowing plans: their last segment runs at the cruise speed and ends at the end speed,
        # and the car is done (braking straight) once it passes the end, moving or not
        self.end_speed = np.asarray(plans.end_speed, float)
        self.cruise = np.asarray(plans.cruise_speed, float)
        self.flowing = self.end_speed > 0.0
        self._any_flow = bool(self.flowing.any())  # stopping plans skip the flowing terms per physics step
        # ... on schedule: a flowing plan is timed to end with the period, and a car behind it
        # (the P term's lag, drag in turns) speeds up to rem / time left, which a pure cruise
        # reference never does (measured on car-paper-fig3: 1.3 cm short per period without it)
        self.deadline = np.asarray(plans.duration, float)
        self.elapsed = 0.0
        # the safety shield (module docstring): W_i's sector bounds, or none
        self.shield_on = shield is not None
        if self.shield_on:
            centres, table = shield
            self.shield_centres = np.ascontiguousarray(centres, dtype=float).reshape(N, 2)
            self.shield_table = np.ascontiguousarray(table, dtype=float).reshape(N, -1)
        else:
            self.shield_centres, self.shield_table = np.zeros((N, 2)), np.zeros((N, 1))
        self.shield_inner = self.shield_table.min(axis=1)
        self.halted = np.zeros(N, dtype=bool)
        self.shield_decel = SHIELD_DECEL_SHARE * params.engine_force / params.mass
        self.shield_lag = params.physics_dt

    @staticmethod
    def _cumlen(p):
        d = np.linalg.norm(np.diff(p, axis=1), axis=2)
        return np.concatenate([np.zeros((len(p), 1)), np.cumsum(d, axis=1)], axis=1)

    def __call__(self, world):
        pos = np.ascontiguousarray(world.positions, dtype=float)
        th = np.asarray(world.headings, float)
        v = np.ascontiguousarray(world.speeds, dtype=float)
        prm = self.params
        n = self.N
        tan_delta, thr, stopped = np.empty(n), np.empty(n), np.empty(n, dtype=bool)
        # one compiled pass per car; the trigonometry stays numpy's (module _car_kernels)
        ec, es = np.cos(th), np.sin(th)
        _car_kernels.track_before_steer(
            pos, ec, es, v, self._paths, self._arcs, self._tangents, self.sdir, self.seg_end_of,
            self.last, self.plans.kappa, self.idx, self.start, self.end, self.launched, self.done, self.flowing,
            self.end_speed, self.cruise, self.deadline, self.elapsed, self._any_flow, self.b, prm.wheelbase,
            prm.physics_dt, self.a_brake, prm.max_speed, self.gain, prm.mass, prm.engine_force, self.lateral_accel,
            self.lookahead[0], self.lookahead[1], self.window, self.la_window, self.cusp_tol, self.end_tol,
            self.stop_speed, tan_delta, thr, stopped)
        steer = np.empty(n)
        delta_now = np.ascontiguousarray(world.steering, dtype=float)
        _car_kernels.track_after_steer(np.arctan(tan_delta), delta_now, prm.max_steer,
                                       self.steer_tol, self.gain, v, stopped, self.launched, self.done, thr, steer)
        if self.shield_on:
            vel, yaw = self._motion(world, ec, es, v, delta_now)
            _car_kernels.shield_brake(pos, vel, yaw, v, delta_now, stopped, self.done, self.halted,
                                      self.shield_centres, self.shield_table, self.shield_inner, self.shield_decel,
                                      self.shield_pad, self.shield_lag, self.shield_arc_step, self.shield_full_speed,
                                      self.gain, prm.max_steer, thr, steer)
        self.elapsed += prm.physics_dt
        return thr, steer

    def _motion(self, world, ec, es, v, delta_now):
        """The centres' velocities (N, 2) and yaw rates (N,) for the shield: the world's
        (a CarWorld: with the tyres' slip), else the kinematic bicycle's at the wheel angles."""
        vel = getattr(world, "velocities", None)
        yaw = getattr(world, "yaw_rates", None)
        if vel is not None and yaw is not None:
            return np.ascontiguousarray(vel, dtype=float), np.ascontiguousarray(yaw, dtype=float)
        kr = np.tan(delta_now) / self.params.wheelbase
        beta = np.arctan(self.b * kr)
        c, s = np.cos(beta), np.sin(beta)
        speed = v / c  # the centre's speed: the rear axle's over cos(beta)
        vel = np.stack([speed * (ec * c - es * s), speed * (es * c + ec * s)], axis=1)
        return vel, v * kr

    def status(self, world) -> dict:
        """Per car: ``reached`` (within ``tolerance`` of the target), ``error`` (m), ``done``."""
        err = np.linalg.norm(np.asarray(world.positions, float) - self.plans.targets, axis=1)
        return {"reached": err <= self.tolerance, "error": err, "done": self.done.copy()}


# ----------------------------------------------------------------------------- env step


def shield_tables(centres, extent, n_directions: int = SHIELD_DIRECTIONS, sub_rays: int = SHIELD_SUB_RAYS):
    """The safety shield's polar tables for any safe sets given by their ray lengths: (N, M).

    ``extent(rows (n,), directions (n, J, 2)) -> (n, J)`` is the length of W_i along rays from
    ``centres[i]`` (a point at distance d along a ray is inside iff d < extent).  ``table[i, j]``
    bounds W_i's sector j (directions 2πj/M to 2π(j+1)/M): the least length over ``sub_rays + 1``
    rays across it (both edges included), times cos(π/(M·sub_rays)) (a point of a convex set between
    two rays, nearer than both lengths, is inside it: the chord), less :data:`SHIELD_SLACK`.  The
    env's cars use :func:`voroflock_env.dynamics.fleet.shield_table` instead (exact sector bounds
    of the half-planes, rays only where obstacles cut W_i).
    """
    n = len(np.asarray(centres, dtype=float))
    _, rays = _sector_directions(int(n_directions), int(sub_rays))
    dirs = np.ascontiguousarray(np.broadcast_to(rays, (n,) + rays.shape))
    ext = np.asarray(extent(np.arange(n), dirs), dtype=float).reshape(n, n_directions, sub_rays)
    return _least_over_sectors(ext) * np.cos(np.pi / len(rays)) - SHIELD_SLACK


def drive_to_targets(world, targets, inside, params: CarParams, *, margin: float = 0.03, tracker_kwargs=None,
                     shield_table=None, **plan_kwargs) -> dict:
    """Plan and drive all cars of ``world`` to ``targets`` for one control period.

    ``world`` is a :class:`~voroflock_env.dynamics.car.CarWorld` (or
    :class:`~voroflock_env.dynamics.car_kinematic.KinematicCars`);
    it advances ``params.physics_steps_per_control`` physics steps.  ``shield_table`` ((N, M),
    optional): the safety shield's sector bounds of W_i around the cars' current centres (module
    docstring; the env passes :func:`~voroflock_env.dynamics.fleet.shield_table`).

    Returns
    -------
    dict with per-car arrays:
        ``feasible`` (bool), ``kind`` (int codes, :data:`KIND_NAMES`), ``error`` (final distance to
        the target, m), ``reached`` (error ≤ tracker tolerance), ``steps_outside`` (physics steps
        whose recorded centre the oracle puts outside W), ``excursion`` (m, 0 if always inside:
        for recorded centres outside W, the distance to the nearest recorded centre inside W —
        an upper bound of the true distance outside W), ``length`` and ``duration`` (planned),
        and ``plans``, ``trajectory`` ((T+1, N, 2) centres at every physics step),
        ``plan_time`` (s of wall time spent planning), ``shielded`` (bool: the shield halted the car).
    """
    import time

    N = world.positions.shape[0]
    poses = np.concatenate([world.positions, world.headings[:, None]], axis=1)
    t0 = time.perf_counter()
    plans = plan_manoeuvres(poses, world.speeds, targets, inside, params, margin=margin,
                            steering=world.steering, **plan_kwargs)
    plan_time = time.perf_counter() - t0
    shield = None if shield_table is None else (world.positions, shield_table)
    tracker = WaypointTracker(plans, params, shield=shield, **(tracker_kwargs or {}))
    if hasattr(world, "drive"):  # CarWorld: the fused physics loop, the same motion
        traj = world.drive(tracker, params.physics_steps_per_control)
    else:
        traj = recorded_drive(world, tracker, params.physics_steps_per_control)  # (T+1, N, 2)
    pts = np.ascontiguousarray(traj.transpose(1, 0, 2))  # (N, T+1, 2)
    ins = np.asarray(inside(np.arange(N), pts), dtype=bool)
    steps_outside = (~ins).sum(axis=1)
    excursion = np.zeros(N)
    for i in np.flatnonzero(steps_outside):
        out_p = pts[i][~ins[i]]
        in_p = pts[i][ins[i]]
        if len(in_p) == 0:
            excursion[i] = np.inf
            continue
        d = np.linalg.norm(out_p[:, None, :] - in_p[None, :, :], axis=2).min(axis=1)
        excursion[i] = d.max()
    st = tracker.status(world)
    return {
        "feasible": plans.feasible.copy(),
        "kind": plans.kind.copy(),
        "error": st["error"],
        "reached": st["reached"],
        "steps_outside": steps_outside,
        "excursion": excursion,
        "length": plans.length.copy(),
        "duration": plans.duration.copy(),
        "plans": plans,
        "trajectory": traj,
        "plan_time": plan_time,
        "shielded": tracker.halted.copy(),
    }
