"""Vehicle dynamics: ideal integrators (the paper's Section V.A) and car-like vehicles (V.B).

* :mod:`.integrator` — contact resolution for the integrator flock (:func:`resolve_moves`);
* :mod:`.car_params`, :mod:`.car` — car parameters and the pymunk cars (``CarWorld``);
* :mod:`.car_planner` — the low-level controller's manoeuvre planning inside the safe sets;
* :mod:`.car_tracker` — its path tracker and the env's waypoint step (``drive_to_targets``);
* :mod:`.car_kinematic` — an exact kinematic bicycle with ``CarWorld``'s interface;
* :mod:`.fleet` — the env's car backend.

Only :func:`resolve_moves` is imported here (the car modules need pymunk).
"""

from .integrator import resolve_moves

__all__ = ["resolve_moves"]
