"""The guarantee gap: the same scenarios and seeds under the ideal integrator model and on cars.

The analytic guarantees (Prop. 4.1 and 4.2) hold for integrator vehicles.  On car-like vehicles
the coordination algorithm is only the high level of a control hierarchy, and what the
guarantee is worth depends on how well the low level keeps each car inside the W_i it was
given.  :func:`gap_report` measures it: collisions (integrators) against crashes and contacts
(cars), separations, clearance, steps to gather, and how often and how far a car left its W_i.
"""

from __future__ import annotations

from voroflock_env.environment import parallel_env
from voroflock_env.scenario import car_radius, load_scenario

from ..policies.registry import make_policy
from .episode import run_episode
from .stats import aggregate

__all__ = ["gap_report", "as_dynamics"]


def as_dynamics(scenario, model: str):
    """The scenario with ``model`` dynamics; an integrator scenario is given cars with the
    default 1:10 parameters and a vehicle radius of at least their footprint."""
    sc = load_scenario(scenario)
    if sc.dynamics.model == model:
        return sc
    if model == "integrator":
        return sc.with_overrides({"dynamics": {"model": "integrator"}})
    over = {"dynamics": {"model": "car", "action": "waypoint"}}
    radius = car_radius(sc)
    if radius != sc.vehicles.radius:
        over["vehicles.radius"] = radius
    return sc.with_overrides(over)


def gap_report(scenarios, episodes: int = 3, seed: int = 0, max_steps: int | None = None, progress=None) -> list[dict]:
    """One record per scenario and dynamics model (same seeds for both).

    Returns
    -------
    list of dict
        ``scenario``, ``dynamics``, ``episodes``, ``aggregate`` (metric -> mean/std/ci95/n) and
        ``episode_metrics``.
    """
    records = []
    for spec in scenarios:
        for model in ("integrator", "car"):
            sc = as_dynamics(spec, model)
            if max_steps is not None:
                sc = sc.with_overrides({"episode.max_steps": max_steps})
            env = parallel_env(sc)
            eps = []
            for e in range(episodes):
                res = run_episode(env, make_policy("voronoi:paper", seed=seed + e), seed + e)
                eps.append(res.metrics(env))
                if progress is not None:
                    progress()
                if res.interrupted:
                    raise KeyboardInterrupt
            records.append({"scenario": sc.name, "dynamics": model, "episodes": len(eps),
                            "aggregate": aggregate(eps), "episode_metrics": eps})
    return records
