"""The env's car backend: a pymunk :class:`~voroflock_env.dynamics.car.CarWorld` driven in
one of two action modes, with the paper's control hierarchy for waypoints.

* ``waypoint``: the action is a target relative to the car (world axes, units of u_max, norm
  clipped to 1) — the same meaning as the integrator action, so the Voronoi policy works
  unchanged.  Every control period all cars plan at the same instant (the paper synchronises
  them by GPS time): the safe sets W_i are computed from the current positions, and the
  low-level controller (:mod:`~voroflock_env.dynamics.car_planner`,
  :mod:`~voroflock_env.dynamics.car_tracker`) plans and tracks a manoeuvre
  that ends at the target without the car's centre leaving W_i, or brakes when none fits.
  W_i is built with the vehicle radius (>= the car's footprint circumradius), so "centre in
  W_i" keeps the whole body inside the unshrunk safe region.
* ``actuator``: the action is (throttle, steering) in [-1, 1], held for ``action_repeat``
  physics steps.
"""

from __future__ import annotations

import numpy as np

from ..actions import clip_to_unit_disc
from ..controller import compute_safe_sets, ray_extent
from .car import CarWorld

__all__ = ["CarFleet", "safe_set_oracle"]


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

            res = drive_to_targets(self.sim, targets, safe_set_oracle(safe, w.nav, w.params), self.car)
            kinds = np.asarray(res["kind"])
            out["manoeuvre"] = np.array([KIND_NAMES[int(k)] for k in kinds], dtype=object)
            out["braked"] = ~np.asarray(res["feasible"], dtype=bool) & live
            out["left_safe_set"] = np.asarray(res["excursion"]) > 0
            out["excursion"] = np.asarray(res["excursion"], dtype=float)
            out["target_error"] = np.asarray(res["error"], dtype=float)
        else:
            throttle = np.clip(a[:, 0], -1.0, 1.0)
            steer = np.clip(a[:, 1], -1.0, 1.0)
            self.sim.step(throttle, steer, n_physics_steps=int(self.car.action_repeat))
        out["crashed_now"] = self.sim.crashed_step.copy()
        out["contacts"] = np.asarray(self.sim.contacts_per_car_step, dtype=np.intp).reshape(n)
        return out
