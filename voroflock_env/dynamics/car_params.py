"""Parameters of the car-like vehicles (the paper's Section V.B), with 1:10 model-car defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..errors import ConfigError

__all__ = ["CarParams", "CAR_ACTIONS", "CAR_MOTIONS"]

#: Action modes of car dynamics: raw actuators, or waypoints reached by the low-level controller.
CAR_ACTIONS = ("waypoint", "actuator")
#: How waypoint-mode cars end a control period: ``stop`` (the paper's hierarchy: every plan ends
#: at a standstill) or ``flow`` (a plan may end moving where its braking path fits the safe sets;
#: :mod:`~voroflock_env.dynamics.car_planner`, "Flowing motion").
CAR_MOTIONS = ("stop", "flow")


@dataclass(frozen=True)
class CarParams:
    """A car: a rigid box with an engine along its heading and a steered front axle.

    Attributes
    ----------
    length, width : float
        Body footprint (m).  The vehicle radius of the scenario must be at least the footprint's
        circumradius ``hypot(length, width) / 2`` (the safe sets are built with that radius).
    mass : float
        kg.
    wheelbase : float
        Distance between the axles (m), centred on the body.
    max_speed : float
        Speed limit (m/s), forward and reverse.
    max_steer : float
        Largest steering angle of the front wheels (rad).
    engine_force : float
        Engine force at full throttle (N); full negative throttle brakes, then reverses.
    tyre_grip : float
        Friction coefficient of the tyres: each axle's lateral force saturates at
        ``tyre_grip * g * mass / 2`` (then the car skids).
    cornering_stiffness : float
        Lateral tyre force per unit lateral slip speed, per axle (N per m/s), below saturation.
    physics_dt : float
        Physics step (s); each is split into ``substeps`` pymunk steps.
    substeps : int
    control_period : float
        Period of the coordination algorithm (s): one env step in waypoint mode (the paper's k).
    action_repeat : int
        Physics steps one actuator action is held for (one env step in actuator mode).
    """

    length: float = 0.40
    width: float = 0.20
    mass: float = 1.5
    wheelbase: float = 0.26
    max_speed: float = 1.5
    max_steer: float = 0.5
    engine_force: float = 8.0
    tyre_grip: float = 0.9
    cornering_stiffness: float = 40.0
    physics_dt: float = 0.01
    substeps: int = 2
    control_period: float = 2.0
    action_repeat: int = 10

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"dynamics.{f.name}: expected a finite number, got {v!r}")
            if v <= 0:
                raise ConfigError(f"dynamics.{f.name}: expected > 0, got {v!r}")
        for name in ("substeps", "action_repeat"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ConfigError(f"dynamics.{name}: expected an integer, got {getattr(self, name)!r}")
        if self.wheelbase >= self.length:
            raise ConfigError(f"dynamics.wheelbase: expected < length = {self.length:g} m, got {self.wheelbase!r}")
        if self.max_steer >= math.pi / 2:
            raise ConfigError(f"dynamics.max_steer: expected < π/2 rad, got {self.max_steer!r}")
        steps = self.control_period / self.physics_dt
        if abs(steps - round(steps)) > 1e-9:
            raise ConfigError(
                f"dynamics.control_period: expected a multiple of physics_dt = {self.physics_dt:g} s, "
                f"got {self.control_period!r}"
            )

    @property
    def footprint_radius(self) -> float:
        """Circumradius of the body (m): the smallest vehicle radius that covers it."""
        return 0.5 * math.hypot(self.length, self.width)

    @property
    def min_turn_radius(self) -> float:
        """Turning radius (m) of the body centre at full steering (kinematic bicycle)."""
        rear_to_centre = 0.5 * self.wheelbase
        r_rear = self.wheelbase / math.tan(self.max_steer)
        return math.hypot(r_rear, rear_to_centre)

    @property
    def physics_steps_per_control(self) -> int:
        return int(round(self.control_period / self.physics_dt))
