"""The kinematic reference model of the cars: no tyres, no contacts, closed-form motion.

:class:`KinematicCars` is an exact kinematic bicycle with the same interface and steering servo
as :class:`~voroflock_env.dynamics.car.CarWorld`, for isolating planner from physics errors.

It moves by the planner's closed-form primitive (:mod:`voroflock_env.dynamics.car_planner`), and
:func:`~voroflock_env.dynamics.car_tracker.drive_to_targets` drives it through that interface.
"""

from __future__ import annotations

import numpy as np

from .car import STEER_RATE
from .car_params import CarParams
from .car_planner import _advance

__all__ = ["KinematicCars"]


class KinematicCars:
    """Exact kinematic bicycle cars with CarWorld's command interface (no tyres, no contacts).

    Throttle u gives the acceleration ``u·engine_force/mass`` along the heading (speed clipped to
    ±max_speed); steering goes through the same rate-limited servo as CarWorld; the rear axle
    moves along the heading, ``θ' = v·tan δ / wheelbase`` with v the signed longitudinal speed.
    Integrated in closed form per substep.
    """

    def __init__(self, params: CarParams, positions, headings) -> None:
        self.params = params
        p = np.asarray(positions, float).reshape(-1, 2)
        self.n = len(p)
        self._th = np.asarray(headings, float).reshape(self.n).copy()
        b = 0.5 * params.wheelbase
        self._rear = p - b * np.stack([np.cos(self._th), np.sin(self._th)], axis=1)
        self._v = np.zeros(self.n)
        self._steer = np.zeros(self.n)
        self.dt = params.physics_dt / params.substeps
        self.time = 0.0

    @property
    def positions(self):
        b = 0.5 * self.params.wheelbase
        return self._rear + b * np.stack([np.cos(self._th), np.sin(self._th)], axis=1)

    @property
    def headings(self):
        return self._th.copy()

    @property
    def speeds(self):
        return self._v.copy()

    @property
    def steering(self):
        return self._steer.copy()

    @property
    def crashed(self):
        return np.zeros(self.n, dtype=bool)

    def step(self, throttle=None, steer=None, n_physics_steps: int = 1, controller=None) -> None:
        prm = self.params
        for _ in range(int(n_physics_steps)):
            if controller is not None:
                throttle, steer = controller(self)
            thr = np.clip(np.zeros(self.n) if throttle is None else np.asarray(throttle, float), -1, 1)
            cmd = np.clip(np.zeros(self.n) if steer is None else np.asarray(steer, float), -1, 1) * prm.max_steer
            for _ in range(prm.substeps):
                self._steer += np.clip(cmd - self._steer, -STEER_RATE * self.dt, STEER_RATE * self.dt)
                self._v = np.clip(self._v + thr * prm.engine_force / prm.mass * self.dt, -prm.max_speed, prm.max_speed)
                s = self._v * self.dt
                k = np.tan(self._steer) / prm.wheelbase
                x, y, th = _advance(self._rear[:, 0], self._rear[:, 1], self._th, k, s)
                self._rear = np.stack([x, y], axis=1)
                self._th = th
                self.time += self.dt
