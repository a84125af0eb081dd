"""``voroflock evaluate``: seeded episodes of one policy on every scenario, and their aggregates."""

from __future__ import annotations

from pathlib import Path

from voroflock_env.io import deferred_signals, write_json_atomic

from ..policies.registry import parse_policy, safety_filter
from .episode import check_run_arguments, load_scenarios
from .stats import aggregate
from .sweep import EpisodeJob, SweepInterrupted, block_outcome, run_sweep

__all__ = ["EvaluationInterrupted", "evaluate"]


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`evaluate`; ``report`` holds the finished episodes (the scenarios
    left unfinished are marked ``"interrupted": true``).  ``metrics.json`` was written."""

    def __init__(self, report):
        super().__init__("evaluation interrupted")
        self.report = report


def evaluate(scenarios, policy: str, episodes: int, seed: int, overrides: dict | None = None, out=None,
             progress=None, backend: str = "local", address: str | None = None,
             num_cpus: int | None = None) -> dict:
    """``episodes`` seeded episodes of ``policy`` on every scenario: the report of ``voroflock evaluate``.

    Episode ``e`` of every scenario is :func:`~baselines.evaluation.episode.run_one` from env
    seed ``seed + e``, so both backends give the same per-episode metrics (timings aside).  An
    episode cut by Ctrl-C is dropped; the finished ones are kept.

    Parameters
    ----------
    scenarios : sequence of str, path or Scenario
        Built-in names or YAML paths; a repeated name is labelled ``NAME-2``, ``NAME-3``...
    policy : str
        ``NAME[:ARG][+filter]`` (:func:`baselines.policies.registry.parse_policy`).
    episodes, seed : int
        Episodes per scenario (> 0) and the first env seed (>= 0).
    overrides : dict, optional
        Dotted scenario overrides (``{"episode.max_steps": "8"}``).
    out : path, optional
        Folder of ``metrics.json`` (the report), written after every scenario whose episodes have
        all finished, at the end, and after Ctrl-C or an error.
    progress : callable, optional
        ``progress()`` after every finished episode (with ``ray``, failed ones too).
    backend : {"local", "ray"}
        ``"ray"``: every episode is a Ray task (:mod:`baselines.distributed`; needs the
        ``distributed`` extra).  An episode whose task fails twice is left out of the metrics
        and listed in the scenario's ``failed_episodes``.
    address, num_cpus : optional
        Ray cluster to join, or the CPUs of a local Ray.

    Returns
    -------
    dict
        ``{"policy", "seed", "episodes" (requested per scenario), "backend", "scenarios"}``;
        ``scenarios`` maps each label, in the given order, to ``{"source", "episodes"`` (the
        per-episode metrics, each with its ``seed``), ``"aggregate"``
        (:func:`~baselines.evaluation.stats.aggregate`), ``"failed_episodes"`` (``{"failed",
        "error", "seed", "episode"}``), ``"interrupted"}``.

    Raises
    ------
    ConfigError
        A bad scenario, policy, seed, episode count or backend, before any episode runs.
    EvaluationInterrupted
        On Ctrl-C, after writing the finished episodes.
    """
    check_run_arguments(backend, episodes, seed)
    episodes, seed = int(episodes), int(seed)
    spec = parse_policy(policy)
    if spec.filtered:
        safety_filter()  # FilterUnavailableError before any episode
    loaded = load_scenarios(scenarios, None, overrides)
    # a bad policy argument (a learned policy's file) fails here, before any episode
    instance = spec.make(seed=seed)
    blocks = [[EpisodeJob(sc, spec.label, seed + e) for e in range(episodes)] for _, _, sc in loaded]

    def build(results, finished, cut) -> dict:
        entries = {}
        for k, (label, source, _) in enumerate(loaded):
            done, failed = block_outcome(blocks[k], results[k])
            if k not in finished and k not in cut:
                continue
            metrics = [r.metrics for _, r in done]
            entries[label] = {"source": source, "episodes": metrics, "aggregate": aggregate(metrics),
                              "failed_episodes": failed, "interrupted": bool(k in cut)}
        return {"policy": spec.label, "seed": seed, "episodes": episodes, "backend": backend, "scenarios": entries}

    def write(report, final):
        if out is not None:
            with deferred_signals():  # a Ctrl-C/SIGTERM meanwhile waits until the file is complete
                write_json_atomic(Path(out) / "metrics.json", report)

    try:
        return run_sweep(blocks, build, write, backend=backend, address=address, num_cpus=num_cpus,
                         progress=progress, policies={spec.label: instance})
    except SweepInterrupted as stop:
        raise EvaluationInterrupted(stop.report) from None
