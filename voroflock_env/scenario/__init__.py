"""Scenario files: the map, the flock, the controller and the episode, as validated YAML.

A scenario is a YAML mapping with these sections (lengths in metres)::

    name: paper-fig3
    description: "..."                 # optional
    map:
      bounds: [0.0, 0.0, 30.0, 30.0]    # xmin, ymin, xmax, ymax; the boundary is a wall
      goal: [27.0, 27.0]
      obstacles:                        # simple polygons, non-convex allowed, either winding
        - [[6, 4], [10, 3], [12, 6], [9, 7], [10, 10], [7, 11], [5, 8]]
        - {shell: [[14, 14], [20, 14], [20, 20], [14, 20]],
           holes: [[[15, 15], [19, 15], [19, 19], [15, 19]]]}
    vehicles:
      count: 20
      radius: 0.1                       # collisions are judged with it
      start:
        positions: [[1.0, 1.0], ...]    # exactly `count` points, or instead
        # region: [xmin, ymin, xmax, ymax]
        # spacing: 0.5                  # hexagonal lattice, sampled at reset
    controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3,          # required
                 epsilon: 1.0e-9, grid_resolution: 0.1,       # optional, these defaults
                 n_rays: 64, connectivity: 4,
                 progress: paper,                   # or descent: the stall-free rule
                 step_gain: 1.0,                    # in [1, 2]: over-relaxed target (1: the paper)
                 centroid_cell: point}              # or safe (W_i); unset: safe for cars
    dynamics: {model: integrator}       # one of DYNAMICS_MODELS
    episode: {max_steps: 600, goal_radius: 3.0}
    reward: {progress: 1.0, formation: 0.1, collision: 1.0, goal: 10.0, effort: 0.01}  # optional
    observation: {neighbours: 6, rays: 16}                    # optional

Required: ``name``, ``map``, ``vehicles``, ``controller``, ``dynamics``, ``episode``; unknown
keys are errors.  Every problem raises :class:`~voroflock_env.errors.ConfigError` with one line
``SOURCE: FIELD: what was expected, got what``, e.g.
``configs/x.yaml: vehicles.count: expected a positive integer, got -3``.

Validation is geometric as well as syntactic: obstacles must be valid simple polygons inside the
bounds, the navigation function is built (so a goal inside an inflated obstacle is reported on
``map.goal``), explicit start positions must be separated, clear of obstacles, admissible for the
navigation function and reachable, and a start region must actually hold ``count`` vehicles at
the given spacing.

A scenario with a ``procedural`` section (``{size: 20, obstacles: 5, obstacle_size: [1.0, 2.5]}``)
is a *template*: it has no ``map`` section and its ``vehicles.start`` is ``{spacing: S}`` only.
:meth:`Scenario.realize` turns it into a concrete scenario with :func:`generate_random_scenario`,
from the caller's ``numpy.random.Generator``; the environment calls it at every reset.  For a
concrete scenario ``realize`` returns ``self``.

Input limits
------------
Every number that sizes an allocation or a loop is capped at parse time, before anything is
allocated (the navigation grid's nodes from ``map.bounds`` and ``controller.grid_resolution``,
ray, vehicle, obstacle and vertex counts, ``episode.max_steps``, car physics steps per env
step, the start lattice, and the YAML's size, depth and alias-expanded nodes); the caps are
:class:`~.limits.ScenarioLimits`, raised with ``VOROFLOCK_LIMITS="grid_nodes=20000000,rays=8192"``
or ``load_scenario(path, limits=ScenarioLimits(...))``.  ``episode.goal_radius`` may not exceed
the map diagonal.

Modules (each imports only those above it)
------------------------------------------
* :mod:`.limits`     — :class:`ScenarioLimits`, the input caps, and ``VOROFLOCK_LIMITS``;
* :mod:`.dialect`    — the YAML dialect (duplicate keys are errors, ``1e-9`` is a float) and the
  field checks behind the one-line error messages;
* :mod:`.lattice`    — start placement: the hexagonal start lattice, clearance, region sizes;
* :mod:`.model`      — the frozen spec dataclasses and :class:`Scenario`;
* :mod:`.checks`     — the geometric validation of a parsed scenario;
* :mod:`.parse`      — :func:`parse_scenario` and the loaders (:func:`load_scenario`, built-ins);
* :mod:`.procedural` — seeded random obstacles and :func:`generate_random_scenario`.

The built-in scenario files are the package data ``voroflock_env/scenarios/*.yaml``.
"""

from .model import DYNAMICS_KEYS  # noqa: F401 - importable from here, as before; not in __all__
from .model import (
    DYNAMICS_MODELS,
    ControllerSpec,
    DynamicsSpec,
    EpisodeSpec,
    MapSpec,
    ObservationSpec,
    ObstacleSpec,
    ProceduralSpec,
    RewardSpec,
    Scenario,
    StartSpec,
    VehicleSpec,
)
from .limits import LIMITS_ENV, ScenarioLimits
from .parse import (CAR_CONNECTIVITY, CAR_PREFIX, builtin_names, builtin_path, car_radius, car_variant,
                    car_variant_names, load_scenario, parse_scenario)
from .procedural import generate_random_scenario

__all__ = [
    "DYNAMICS_MODELS",
    "ObstacleSpec",
    "MapSpec",
    "StartSpec",
    "VehicleSpec",
    "ControllerSpec",
    "DynamicsSpec",
    "EpisodeSpec",
    "RewardSpec",
    "ObservationSpec",
    "ProceduralSpec",
    "Scenario",
    "ScenarioLimits",
    "LIMITS_ENV",
    "load_scenario",
    "parse_scenario",
    "builtin_names",
    "car_radius",
    "car_variant",
    "car_variant_names",
    "CAR_PREFIX",
    "CAR_CONNECTIVITY",
    "builtin_path",
    "generate_random_scenario",
]
