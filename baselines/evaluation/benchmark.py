"""Seed-matched benchmark: every policy on every scenario with the same episodes.

:func:`run_benchmark` plays ``episodes`` episodes of each (policy, scenario) pair through
:func:`baselines.evaluation.episode.run_one` and aggregates their metrics with
:func:`baselines.evaluation.stats.aggregate` (mean, std, 95 % t-interval), so the numbers mean
what they mean in ``voroflock evaluate``; :func:`baselines.evaluation.reports.write_outputs`
writes ``results.json``, ``results.csv``, ``results.md``, ``bars.png`` and
``trajectories_<scenario>.png``.

Seeds
-----
Episode ``e`` of every policy is played from ``env.reset(seed=BENCHMARK_OFFSET + seed + e)``
(:mod:`baselines.seeds`): the same start positions and, for procedural scenarios (``random``),
the same map for all policies.  Training and expert demonstrations use env seeds below
``BENCHMARK_OFFSET`` (1 000 000), the benchmark always adds it (on every scenario, procedural
or not), so a benchmark episode is never one a learned policy was trained on.  The resolved env
seeds are stored in every record.

Policies
--------
A policy spec is ``NAME[:ARG][+filter]`` (:func:`baselines.policies.registry.parse_policy`).
``+filter`` wraps the env in ``voroflock_env.safety.SafetyFilter(env, mode="safe")``; its
interventions (vehicle-steps whose action it changed, ``info["filter_changed"]``) are the
``interventions`` metric.
"""

from __future__ import annotations

from voroflock_env.errors import ConfigError

from ..policies.registry import parse_policy, safety_filter
from ..seeds import BENCHMARK_OFFSET, benchmark_seeds
from .episode import check_run_arguments, load_scenarios
from .reports import write_outputs
from .stats import aggregate
from .sweep import EpisodeJob, SweepInterrupted, block_outcome, run_sweep

__all__ = ["TRAJECTORY_EPISODE", "BenchmarkInterrupted", "run_benchmark"]

#: The episode index whose trajectories ``trajectories_<scenario>.png`` shows (same for all).
TRAJECTORY_EPISODE = 0


class BenchmarkInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_benchmark`; ``records`` holds what was finished (the
    interrupted block is marked ``"interrupted": true``).  The outputs were written."""

    def __init__(self, records):
        super().__init__("benchmark interrupted")
        self.records = records


def _record(pol, label, source, sc, seed, requested, metrics, starts, sample, interrupted, failed_episodes=None):
    agg = aggregate(metrics)

    def mean(key):
        stat = agg.get(key)
        return None if not stat else stat["mean"]

    seps = [m["min_separation"] for m in metrics if m.get("min_separation") is not None]
    rec = {
        "policy": pol.label,
        "base_policy": pol.name,
        "policy_arg": pol.arg,
        "filter": pol.filtered,
        "filter_mode": pol.filter_mode,
        "scenario": label,
        "source": source,
        "dynamics": sc.dynamics.model,
        "vehicles": int(sc.vehicles.count),
        "max_steps": int(sc.episode.max_steps),
        "episodes": len(metrics),
        "episodes_requested": int(requested),
        "seed": int(seed),
        "seed_offset": BENCHMARK_OFFSET,
        "seeds": [m["seed"] for m in metrics],
        "success_rate": mean("gathered"),
        "collisions": int(sum(m["collisions"] for m in metrics)),
        "collisions_per_episode": mean("collisions"),
        "min_separation_min": float(min(seps)) if seps else None,
        "steps_to_gather_mean": mean("steps_to_gather"),
        "interventions": int(sum(m.get("interventions", 0) for m in metrics)),
        "interrupted": bool(interrupted),
        "failed_episodes": list(failed_episodes or []),
        "aggregate": agg,
        "episode_metrics": metrics,
        # in memory only (not in results.json): for the plots and the tests
        "_starts": starts,
        "_trajectory": sample,
    }
    return rec


def run_benchmark(scenarios, policies, episodes: int, seed: int, out=None, max_steps: int | None = None,
                  overrides: dict | None = None, progress=None, backend: str = "local",
                  address: str | None = None, num_cpus: int | None = None) -> list[dict]:
    """Play every policy on every scenario, seed-matched; one record per (policy, scenario).

    Parameters
    ----------
    scenarios : sequence of str, path or Scenario
        Built-in names or YAML paths.
    policies : sequence of str
        Policy specs ``NAME[:ARG][+filter]`` (see the module docstring).
    episodes : int
        Episodes per (policy, scenario); episode ``e`` uses env seed ``BENCHMARK_OFFSET + seed + e``.
    out : path, optional
        Output folder: :func:`write_outputs` is called after every (policy, scenario) block
        (tables only; with the ray backend as each block's last episode finishes) and at the end
        (with plots), also after Ctrl-C or an error.
    max_steps : int, optional
        Overrides ``episode.max_steps`` of every scenario.
    overrides : dict, optional
        Dotted scenario overrides (``{"controller.d": "1.2"}``), applied before ``max_steps``.
    progress : callable, optional
        Called with no argument after every finished episode.
    backend : {"local", "ray"}
        ``"ray"`` plays the episodes as Ray tasks (:mod:`baselines.distributed`; needs the
        ``distributed`` extra); an episode whose task fails twice is left out of the metrics and
        listed in the record's ``failed_episodes`` (``{"failed": true, "error": ..., "seed": ...}``).
    address, num_cpus : optional
        Ray cluster address (``ray.init(address=...)``), or the CPUs of a local Ray.

    Returns
    -------
    list of dict
        The records (see :func:`write_outputs` for their keys; keys starting with ``_`` hold
        in-memory extras: ``_starts``, the (N, 2) start positions of every episode, and
        ``_trajectory``, positions and world view of episode ``TRAJECTORY_EPISODE``).

    Raises
    ------
    ConfigError
        Bad scenario, policy, seed or episode count (before anything runs);
        :class:`FilterUnavailableError` if a ``+filter`` policy is asked for without
        ``voroflock_env.safety``.
    BenchmarkInterrupted
        On Ctrl-C, after writing the finished episodes.
    """
    check_run_arguments(backend, episodes, seed, max_steps)
    if isinstance(policies, str):
        policies = [p for p in policies.split(",") if p.strip()]
    specs = [parse_policy(p) for p in policies]
    if not specs:
        raise ConfigError("policies: expected at least one policy")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"policies: listed twice: {sorted({x for x in labels if labels.count(x) > 1})}")
    if any(s.filtered for s in specs):
        safety_filter()  # FilterUnavailableError before anything runs
    loaded = load_scenarios(scenarios, max_steps, overrides)
    seeds = benchmark_seeds(seed, episodes)
    # one instance per policy, made before anything runs (a learned policy loads its file once,
    # and a bad path fails here); reset(env, seed) rebinds and reseeds it at every episode
    instances = {s.label: s.make(seed=seeds[0]) for s in specs}
    pairs = [(label, source, sc, pol) for label, source, sc in loaded for pol in specs]
    blocks = [[EpisodeJob(sc, pol.label, s, sample=e == TRAJECTORY_EPISODE) for e, s in enumerate(seeds)]
              for _, _, sc, pol in pairs]

    def build(results, finished, cut) -> list:
        records = []
        for b, (label, source, sc, pol) in enumerate(pairs):
            done, failed = block_outcome(blocks[b], results[b])
            if b not in finished and b not in cut:
                continue
            sample = next((dict(r.trajectory, episode=e) for e, r in done if r.trajectory is not None), None)
            records.append(_record(pol, label, source, sc, seed, episodes, [r.metrics for _, r in done],
                                   [r.start for _, r in done], sample, b in cut, failed))
        return records

    def write(records, final):
        if out is not None:
            write_outputs(records, out, plots=final)

    try:
        return run_sweep(blocks, build, write, backend=backend, address=address, num_cpus=num_cpus,
                         progress=progress, policies=instances)
    except SweepInterrupted as stop:
        raise BenchmarkInterrupted(stop.report) from None
