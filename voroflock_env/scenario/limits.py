"""Input limits of scenario files: caps on every number that sizes an allocation or a loop.

A scenario file is data from anywhere, so the parser checks, before anything is allocated or
simulated, that the file cannot make the process run out of memory or hang: the navigation grid
(computed from ``map.bounds`` and ``controller.grid_resolution`` before the grid exists), ray
counts, vehicle and obstacle counts, polygon vertices, the step budget, the car physics steps per
env step, the start lattice, and the YAML itself (file size, nesting depth, nodes after alias
expansion).  A value over a cap raises :class:`~voroflock_env.errors.ConfigError` with one line
naming the file, the field, the value and the cap, e.g.::

    big.yaml: controller.grid_resolution: the navigation grid of map.bounds [0, 0, 770, 770] at
    0.1 m would have 59,305,401 nodes (7,701 x 7,701), more than the cap of 4,000,000 (raise it
    with VOROFLOCK_LIMITS=grid_nodes=...)

(one line in reality).  The caps are the fields of :class:`ScenarioLimits`; the defaults leave a
wide margin over every built-in scenario, the benchmarks and the tests (the needs are listed
with each field).  Raise them

* for a process: the environment variable ``VOROFLOCK_LIMITS="grid_nodes=20000000,rays=8192"``
  (comma-separated ``key=value``; ``_`` may group digits in a value, as
  ``20_000_000``; a bad key or value is a ConfigError naming the variable);
* for one call: ``load_scenario(path, limits=ScenarioLimits(grid_nodes=20_000_000))`` or
  ``parse_scenario(data, source, limits=...)`` (an explicit ``limits`` ignores the variable);
  the scenario keeps them for :meth:`~.model.Scenario.validate`, ``with_overrides`` and
  ``realize``.

One limit is not configurable: ``episode.goal_radius`` may not exceed the map diagonal (the goal
is in the map, so every point of the map is within the diagonal of it: a larger radius means
nothing).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

from ..errors import ConfigError

__all__ = ["ScenarioLimits", "LIMITS_ENV", "current_limits"]

#: The environment variable that overrides the defaults.
LIMITS_ENV = "VOROFLOCK_LIMITS"


@dataclass(frozen=True)
class ScenarioLimits:
    """Caps on scenario input (all positive integers).

    Each default is far above what the built-in scenarios (``voroflock_env/scenarios``), the
    benchmarks and the tests need (the largest such need is in brackets) and small enough that a
    file at the cap still loads in seconds and well under 1 GiB.

    Attributes
    ----------
    grid_nodes : int
        Navigation-grid nodes, ``nx * ny`` of ``map.bounds`` (or ``procedural.size``) at
        ``controller.grid_resolution`` [251,001: paper-fig4, 50 m x 50 m at 0.1 m; the
        benchmarks: 1,002,001, 100 m x 100 m].  Default 4,000,000 (200 m x 200 m at 0.1 m): the
        grid's build measured 0.8 s and 170 MiB at 4M nodes, 3.1 s and 670 MiB at 16M; ``check``
        plus a 3-step ``run`` of a 199 m x 199 m map: 5.3 s, 530 MiB.
    rays : int
        ``controller.n_rays`` [64; tests: 256].  Default 4,096 (3 steps of paper-fig3 with
        4,096 rays: 1.3 s, 60 MiB).
    observation_rays : int
        ``observation.rays`` [16].  Default 256: each observation ray is cast against every
        wall segment within ``controller.R``, all at once (forest with R = 60 m and 1,024 rays
        measured 1.1 GiB and 7 s per step).
    neighbours : int
        ``observation.neighbours`` [6].  Default 1,024.
    vehicles : int
        ``vehicles.count`` [20; benchmarks: 200 cars, 4,096 integrators in the scale family].
        Default 5,000 (the scale family's 4,096 vehicles with room to spare).
    obstacles : int
        Obstacles in ``map.obstacles`` and ``procedural.obstacles`` [12: forest].  Default 1,000.
    polygon_vertices : int
        Vertices of one obstacle, shell and holes together [13].  Default 1,000 (the grid's
        build takes 0.3 s for one 1,000-vertex star, 1.1 s for 2,000, and grows faster).
    total_vertices : int
        Vertices of all obstacles together [106: forest].  Default 10,000.
    max_steps : int
        ``episode.max_steps`` [1,000].  Default 100,000 (a run records every step).
    physics_steps : int
        pymunk steps in one env step of a car scenario: ``substeps`` x
        ``control_period / physics_dt`` (waypoint actions) and ``substeps`` x ``action_repeat``
        (actuator actions) [400: paper-fig6].  Default 20,000 (about 60 us each for 20 cars;
        paper-fig6 at the cap measured 7.6 s for ``check`` plus 3 steps).
    start_lattice : int
        Points of the hexagonal lattice that fills ``vehicles.start.region`` (region size over
        ``spacing``) [506: corridor].  Default 1,000,000 (a lattice at the cap: 2.3 s, 90 MiB).
    yaml_bytes : int
        Size of a scenario file [2.4 KiB: forest; a 5,000-vertex obstacle: 230 KiB].  Default 4 MiB.
    yaml_depth : int
        Nesting depth of the YAML, scalars included (the top-level mapping is 1) [6].  Default 64.
    yaml_nodes : int
        YAML nodes with every alias expanded (so an alias bomb fails at once) [about 400:
        forest; a 5,000-vertex obstacle: 15,000].  Default 1,000,000.
    """

    grid_nodes: int = 4_000_000
    rays: int = 4_096
    observation_rays: int = 256
    neighbours: int = 1_024
    vehicles: int = 5_000
    obstacles: int = 1_000
    polygon_vertices: int = 1_000
    total_vertices: int = 10_000
    max_steps: int = 100_000
    physics_steps: int = 20_000
    start_lattice: int = 1_000_000
    yaml_bytes: int = 4 * 1024 * 1024
    yaml_depth: int = 64
    yaml_nodes: int = 1_000_000

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"ScenarioLimits.{f.name}: expected a positive integer, got "
                                  f"{_short(v)}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The limit names (the keys of ``VOROFLOCK_LIMITS``)."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_string(cls, text: str, what: str = LIMITS_ENV) -> "ScenarioLimits":
        """The defaults with ``"key=value,key=value"`` applied; errors name ``what``."""
        values: dict[str, int] = {}
        for item in text.split(","):
            item = item.strip()
            if not item:
                continue
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep:
                raise ConfigError(f"{what}: expected key=value items separated by commas, got "
                                  f"{_short(item)}")
            if key not in cls.names():
                raise ConfigError(f"{what}: unknown limit {_short(key)} (known: "
                                  f"{', '.join(cls.names())})")
            raw = raw.strip().replace("_", "")
            if not raw.isdigit() or len(raw) > 18 or int(raw) < 1:
                raise ConfigError(f"{what}: {key}: expected a positive integer, got {_short(raw)}")
            values[key] = int(raw)
        return cls(**values)

    @classmethod
    def from_env(cls) -> "ScenarioLimits":
        """The defaults, with ``VOROFLOCK_LIMITS`` applied when set."""
        text = os.environ.get(LIMITS_ENV, "")
        return cls.from_string(text) if text.strip() else cls()

    def hint(self, name: str) -> str:
        """How to raise limit ``name``, for error messages."""
        return f"raise it with {LIMITS_ENV}={name}=..."


def current_limits(limits: ScenarioLimits | None = None) -> ScenarioLimits:
    """``limits`` if given, else the defaults with ``VOROFLOCK_LIMITS`` applied."""
    if limits is None:
        return ScenarioLimits.from_env()
    if not isinstance(limits, ScenarioLimits):
        raise ConfigError(f"limits: expected a ScenarioLimits, got {type(limits).__name__}")
    return limits


def _short(value) -> str:
    if isinstance(value, str):
        text = repr(value[:80])
    elif isinstance(value, int) and abs(value).bit_length() <= 64:
        text = repr(value)
    else:
        text = f"a {type(value).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."
