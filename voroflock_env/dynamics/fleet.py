"""The env's car backend: a pymunk :class:`~voroflock_env.dynamics.car.CarWorld` driven in
one of two action modes, with the paper's control hierarchy for waypoints.

* ``waypoint``: the action is a target relative to the car (world axes, units of u_max, norm
  clipped to 1) — the same meaning as the integrator action, so the Voronoi policy works
  unchanged.  Every control period all cars plan at the same instant (the paper synchronises
  them by GPS time): the safe sets W_i are computed from the current positions, and the
  low-level controller (:mod:`~voroflock_env.dynamics.car_planner`,
  :mod:`~voroflock_env.dynamics.car_tracker`) plans and tracks a manoeuvre
  that ends at the target without the car's centre leaving W_i, or brakes when none fits.
  With ``dynamics.motion: flow`` a manoeuvre may end the period moving, where its braking path
  stays inside W_i and within :func:`braking_room_oracle` of its end point.
  W_i is built with the vehicle radius (>= the car's footprint circumradius), so "centre in
  W_i" keeps the whole body inside the unshrunk safe region.
* ``actuator``: the action is (throttle, steering) in [-1, 1], held for ``action_repeat``
  physics steps.
"""

from __future__ import annotations

import numpy as np

from ..actions import clip_to_unit_disc
from ..controller import compute_safe_sets, ray_extent, sector_extent
from .car import CarWorld

__all__ = ["CarFleet", "safe_set_oracle", "shield_table", "braking_room_oracle"]


def safe_set_oracle(safe, nav, params, margin: float = 0.0):
    """Membership of points in the safe sets: ``inside(rows (n,), points (n, P, 2)) -> (n, P)``.

    Exact along every ray (:func:`voroflock_env.controller.ray_extent`), with the controller's
    safety margin plus ``margin`` (m).
    """

    def inside(rows, points):
        rows = np.asarray(rows, dtype=np.intp)
        rel = np.asarray(points, float) - safe.positions[rows][:, None, :]
        dist = np.linalg.norm(rel, axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            dirs = np.where(dist[..., None] > 0, rel / dist[..., None], [1.0, 0.0])
        ext = ray_extent(safe, rows, dirs, nav, params)
        return dist < ext * (1.0 - 1e-9) - params.safety_margin - margin

    return inside


def shield_table(safe, nav, params):
    """The car tracker's safety-shield table of the safe sets, (N, M) with M =
    :data:`~voroflock_env.dynamics.car_tracker.SHIELD_DIRECTIONS`: a point at distance d from
    car i's centre, in sector j, with d < table[i, j] is inside W_i as :func:`safe_set_oracle`
    measures it (:func:`voroflock_env.controller.sector_extent`, less the safety margin and
    :data:`~voroflock_env.dynamics.car_tracker.SHIELD_SLACK`)."""
    from .car_tracker import SHIELD_DIRECTIONS, SHIELD_SLACK, SHIELD_SUB_RAYS

    bound = sector_extent(safe, nav, params, SHIELD_DIRECTIONS, SHIELD_SUB_RAYS)
    return bound * (1.0 - 1e-9) - params.safety_margin - SHIELD_SLACK


def braking_room_oracle(safe, params):
    """How long a braking path a car may carry into the next period from a point:
    ``room(rows (n,), points (n, P, 2)) -> (n, P)`` (m, ≥ 0), for the cars of the safe sets
    ``safe`` (:class:`~voroflock_env.controller.SafeSets`: their positions and neighbours within R)
    planning with :class:`~voroflock_env.controller.ControllerParams` ``params``.

    The room at q is the radius of a disc around q that lies in W_i(k+1) whatever the other cars
    do inside their own W_j(k), should car i end the period at q; a braking path from q that is
    no longer (and lies in W_i(k), so off the obstacles) is then inside W_i(k+1) too:

    * a neighbour j (|p_j − p_i| = D < R): W_j(k) lies beyond the bisector line moved by
      b = max(D/2 − r − m, 0) towards j (m the safety margin), so |q − p_j(k+1)| ≥ D − s − b with
      s = n·(q − p_i), n the unit vector to j, and i's next half-plane against j holds the disc of
      radius ``(D − s − b)/2 − r − m`` around q;
    * any other car (D ≥ R): p_j(k+1) lies within R/2 − r of p_j, so the disc of radius
      ``(R/2 − r − |q − p_i|)/2 − m`` holds;
    * mirror neighbours of the next period: their bisectors lie d/2 from q;
    * W_i(k+1)'s own disc (radius R/2 − r around q) holds all of these.

    Less the safety margin, clipped at 0.  Decentralized: it reads the positions of the
    neighbours within R only (those W_i(k) is built from).
    """
    positions = safe.positions
    nbr = safe.neighbours  # the neighbour query W_i was built from, not a second one
    mask = nbr >= 0
    rel = np.where(mask[..., None], positions[np.where(mask, nbr, 0)] - positions[:, None, :], 0.0)
    dist = np.linalg.norm(rel, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(mask[..., None], rel / dist[..., None], 0.0)
    r, m = params.radius, params.safety_margin
    half = 0.5 * dist - r
    b = np.where(half >= 0.0, np.maximum(half - m, 0.0), half - m)
    mirror = 0.5 * params.d if params.mirror_neighbours else np.inf

    def room(rows, points):
        rows = np.asarray(rows, dtype=np.intp)
        q = np.asarray(points, dtype=float) - positions[rows][:, None, :]  # (n, P, 2)
        s = np.einsum("npc,nmc->npm", q, unit[rows])
        pair = 0.5 * (dist[rows][:, None, :] - s - b[rows][:, None, :]) - r - m
        pair = np.where(mask[rows][:, None, :], pair, np.inf).min(axis=2, initial=np.inf)
        far = 0.5 * (params.disc_radius - np.linalg.norm(q, axis=2)) - m
        return np.maximum(np.minimum(np.minimum(pair, far), mirror) - m, 0.0)

    return room


class CarFleet:
    """The cars of one episode (a fresh pymunk Space per reset)."""

    def __init__(self, world, positions: np.ndarray, headings: np.ndarray) -> None:
        self.world_spec = world
        self.car = world.car
        self.action = world.scenario.dynamics.action
        self.sim = CarWorld(self.car, world.scenario.map.bounds, world.polygons, positions, headings)

    # read-only state -------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        return self.sim.positions

    @property
    def headings(self) -> np.ndarray:
        return self.sim.headings

    @property
    def speeds(self) -> np.ndarray:
        return self.sim.speeds

    @property
    def steering(self) -> np.ndarray:
        return self.sim.steering

    @property
    def crashed(self) -> np.ndarray:
        return self.sim.crashed

    @property
    def dt(self) -> float:
        """Simulated time of one env step (s)."""
        if self.action == "waypoint":
            return self.car.control_period
        return self.car.action_repeat * self.car.physics_dt

    # one env step ----------------------------------------------------------------------------
    def step(self, actions: np.ndarray, live: np.ndarray) -> dict:
        """Advance one env step.  ``actions`` (N, 2) in [-1, 1]; ``live`` marks running cars."""
        n = len(actions)
        a = np.where(live[:, None], actions, 0.0)
        out: dict = {}
        if self.action == "waypoint":
            w = self.world_spec
            a = clip_to_unit_disc(a)
            p = self.sim.positions
            targets = p + w.params.u_max * a
            safe = compute_safe_sets(p, w.nav, w.params)
            from .car_planner import KIND_NAMES
            from .car_tracker import drive_to_targets

            room = braking_room_oracle(safe, w.params) if w.scenario.dynamics.motion == "flow" else None
            res = drive_to_targets(self.sim, targets, safe_set_oracle(safe, w.nav, w.params), self.car,
                                   braking_room=room, shield_table=shield_table(safe, w.nav, w.params))
            kinds = np.asarray(res["kind"])
            out["manoeuvre"] = np.array([KIND_NAMES[int(k)] for k in kinds], dtype=object)
            out["braked"] = ~np.asarray(res["feasible"], dtype=bool) & live
            out["left_safe_set"] = np.asarray(res["excursion"]) > 0
            out["excursion"] = np.asarray(res["excursion"], dtype=float)
            out["target_error"] = np.asarray(res["error"], dtype=float)
            out["end_speed"] = np.asarray(res["plans"].end_speed, dtype=float)
            out["shielded"] = np.asarray(res["shielded"], dtype=bool) & live
        else:
            throttle = np.clip(a[:, 0], -1.0, 1.0)
            steer = np.clip(a[:, 1], -1.0, 1.0)
            self.sim.step(throttle, steer, n_physics_steps=int(self.car.action_repeat))
        out["crashed_now"] = self.sim.crashed_step.copy()
        out["contacts"] = np.asarray(self.sim.contacts_per_car_step, dtype=np.intp).reshape(n)
        return out
