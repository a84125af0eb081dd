"""One evaluation loop for every policy: episodes, their metrics and aggregates.

:func:`run_episode` plays one seeded episode and records what the metrics need;
:func:`aggregate` turns per-episode metrics into mean, std and a 95 % interval;
:func:`evaluate` is ``voroflock evaluate`` (seeded episodes per scenario, locally or as Ray
tasks).  The CLI's ``run`` and ``evaluate`` and the benchmark all go through here, so a number
means the same everywhere.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from voroflock_env.errors import ConfigError
from voroflock_env.io import write_json_atomic
from voroflock_env.metrics import summarize_episode

__all__ = ["EpisodeResult", "EvaluationInterrupted", "run_episode", "evaluate", "aggregate",
           "headings_from_trajectory", "load_with_overrides", "format_mean"]


@dataclass
class EpisodeResult:
    """What one episode produced.

    Attributes
    ----------
    positions : (T+1, N, 2) float array, m
    f : (T+1, N) float array, m
    collisions_vehicle, collisions_obstacle : (T, N) int arrays
    rewards : (T, N) float array
    compute_seconds : (T,) float array
        Wall time of ``policy.predict`` per step.
    interrupted : bool
        True if the episode was stopped (Ctrl-C) before it ended.
    """

    positions: list = field(default_factory=list)
    f: list = field(default_factory=list)
    collisions_vehicle: list = field(default_factory=list)
    collisions_obstacle: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    compute_seconds: list = field(default_factory=list)
    interventions: list = field(default_factory=list)
    excursions: list = field(default_factory=list)
    headings: list = field(default_factory=list)
    braked: list = field(default_factory=list)
    interrupted: bool = False
    seed: int | None = None

    @property
    def steps(self) -> int:
        return max(len(self.positions) - 1, 0)

    def arrays(self) -> dict:
        n = len(self.positions[0]) if self.positions else 0
        return {
            "positions": np.asarray(self.positions, dtype=float).reshape(-1, n, 2),
            "f": np.asarray(self.f, dtype=float).reshape(-1, n),
            "collisions_vehicle": np.asarray(self.collisions_vehicle, dtype=np.int64).reshape(-1, n),
            "collisions_obstacle": np.asarray(self.collisions_obstacle, dtype=np.int64).reshape(-1, n),
            "rewards": np.asarray(self.rewards, dtype=float).reshape(-1, n),
            "compute_seconds": np.asarray(self.compute_seconds, dtype=float),
        }

    def metrics(self, env) -> dict:
        """Episode metrics (see :func:`voroflock_env.metrics.summarize_episode`)."""
        a = self.arrays()
        sc = env.unwrapped.scenario
        params = env.unwrapped.controller_params
        m = summarize_episode(
            a["positions"],
            goal=sc.map.goal,
            goal_radius=sc.episode.goal_radius,
            d=params.d,
            R=params.R,
            radius=params.radius,
            u_max=params.u_max,
            obstacles=env.unwrapped.obstacles,
            bounds=sc.map.bounds,
            f=a["f"],
            collisions_vehicle=a["collisions_vehicle"],
            collisions_obstacle=a["collisions_obstacle"],
            compute_seconds=a["compute_seconds"],
        )
        m["return_mean"] = float(a["rewards"].sum(axis=0).mean()) if a["rewards"].size else 0.0
        if sc.dynamics.model == "car":
            # cars: an obstacle contact is a crash (ditch); vehicle contacts are physical contacts
            m["crashes"] = m["collisions_obstacle"]
            m["car_contacts"] = m["collisions_vehicle"]
            exc = np.asarray(self.excursions, dtype=float)
            valid = np.isfinite(exc)
            m["left_safe_set_fraction"] = float(np.mean(exc[valid] > 0)) if valid.any() else 0.0
            m["max_excursion"] = float(np.max(exc[valid], initial=0.0)) if valid.any() else 0.0
            # car-steps in which no manoeuvre fitted W_i and the period, so the car braked
            m["braked_fraction"] = float(np.mean(np.asarray(self.braked)[valid])) if valid.any() else 0.0
        m["interventions"] = int(np.sum(self.interventions)) if self.interventions else 0
        m["interrupted"] = bool(self.interrupted)
        m["seed"] = self.seed
        return m


def run_episode(env, policy, seed: int | None, max_steps: int | None = None, on_step=None) -> EpisodeResult:
    """Play one episode of ``policy`` on ``env`` from ``env.reset(seed=seed)``.

    Parameters
    ----------
    max_steps : int, optional
        Stop after this many steps even if the env has not ended the episode.
    on_step : callable, optional
        ``on_step(step_index, infos)`` after every step (progress bars).

    A ``KeyboardInterrupt`` ends the episode early: the result keeps the steps done and is
    marked ``interrupted``; the interrupt is then re-raised by the caller's choice
    (see ``EpisodeResult.interrupted``).
    """
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed=seed)
    res = EpisodeResult(seed=seed)
    n = len(base.possible_agents)
    res.positions.append(base.positions)
    res.f.append(base.navigation_function.value(base.positions))
    if base.headings is not None:
        res.headings.append(base.headings)
    step = 0
    try:
        while env.agents and (max_steps is None or step < max_steps):
            t0 = time.perf_counter()
            actions = policy.predict(obs)
            res.compute_seconds.append(time.perf_counter() - t0)
            obs, rewards, _, _, infos = env.step(actions)
            cv = np.zeros(n, dtype=np.int64)
            co = np.zeros(n, dtype=np.int64)
            rw = np.zeros(n)
            changed = 0
            exc = np.full(n, np.nan)
            brk = np.zeros(n, dtype=bool)
            for i, agent in enumerate(base.possible_agents):
                info = infos.get(agent, {})
                cv[i] = info.get("collisions_vehicle", 0)
                co[i] = info.get("collisions_obstacle", 0)
                rw[i] = rewards.get(agent, 0.0)
                changed += int(info.get("filter_changed", False))
                if "excursion" in info:
                    exc[i] = info["excursion"]
                brk[i] = bool(info.get("braked", False))
            res.positions.append(base.positions)
            if base.headings is not None:
                res.headings.append(base.headings)
            fv = base.navigation_function.value(base.positions)
            res.f.append(fv)
            res.collisions_vehicle.append(cv)
            res.collisions_obstacle.append(co)
            res.rewards.append(rw)
            res.interventions.append(changed)
            res.excursions.append(exc)
            res.braked.append(brk)
            step += 1
            if on_step is not None:
                on_step(step, infos)
    except KeyboardInterrupt:
        res.interrupted = True
    return res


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

    Episode ``e`` of every scenario is :func:`baselines.benchmark.run_one` from env seed
    ``seed + e`` with a policy made with that seed, so both backends give the same per-episode
    metrics (timings aside).  An episode cut by Ctrl-C is dropped; the finished ones are kept.

    Parameters
    ----------
    scenarios : sequence of str, path or Scenario
        Built-in names or YAML paths; a repeated name is labelled ``NAME-2``, ``NAME-3``...
    policy : str
        ``NAME[:ARG][+filter]`` (:func:`baselines.benchmark.parse_policy`).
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
        ``"ray"``: every episode is a Ray task (:func:`baselines.ray_backend.run_episodes_ray`;
        needs the ``distributed`` extra).  An episode whose task fails twice is left out of the
        metrics and listed in the scenario's ``failed_episodes``.
    address, num_cpus : optional
        Ray cluster to join, or the CPUs of a local Ray.

    Returns
    -------
    dict
        ``{"policy", "seed", "episodes" (requested per scenario), "backend", "scenarios"}``;
        ``scenarios`` maps each label, in the given order, to ``{"source", "episodes"`` (the
        per-episode metrics, each with its ``seed``), ``"aggregate"`` (:func:`aggregate`),
        ``"failed_episodes"`` (``{"failed", "error", "seed", "episode"}``), ``"interrupted"}``.

    Raises
    ------
    ConfigError
        A bad scenario, policy, seed, episode count or backend, before any episode runs.
    EvaluationInterrupted
        On Ctrl-C, after writing the finished episodes.
    """
    from voroflock_env.environment import parallel_env

    from .benchmark import _load_scenarios, check_run_arguments, parse_policy, run_one, safety_filter

    check_run_arguments(backend, episodes, seed)
    episodes, seed = int(episodes), int(seed)
    spec = parse_policy(policy)
    wrapper = safety_filter() if spec.filtered else None
    loaded = _load_scenarios(scenarios, None, overrides)
    if not loaded:
        raise ConfigError("scenarios: expected at least one scenario")
    spec.make(seed=seed)  # a bad policy argument (a learned policy's file) fails here, before any episode
    tick = progress if progress is not None else (lambda: None)
    report = {"policy": spec.label, "seed": seed, "episodes": episodes, "backend": backend, "scenarios": {}}
    entries: dict[int, dict] = {}  # scenario index -> report entry, as scenarios finish

    def entry(k, metrics, failed, interrupted):
        return {"source": loaded[k][1], "episodes": metrics, "aggregate": aggregate(metrics),
                "failed_episodes": failed, "interrupted": bool(interrupted)}

    def write():
        report["scenarios"] = {loaded[k][0]: entries[k] for k in sorted(entries)}
        if out is not None:
            write_json_atomic(Path(out) / "metrics.json", report)

    def write_quietly():  # an error is on its way up: keep what finished, never mask the error
        if not entries:  # nothing finished (e.g. the cluster could not be joined): leave out alone
            return
        try:
            write()
        except Exception:  # noqa: BLE001
            pass

    if backend == "ray":
        from .ray_backend import RayInterrupted, block_collector, run_episodes_ray

        jobs = [(sc, spec.label, seed + e, None, None, False) for _, _, sc in loaded for e in range(episodes)]
        results: list = [None] * len(jobs)  # job k * episodes + e: scenario k, episode e

        def ray_entry(k, interrupted=False):
            metrics, failed = [], []
            for e, m in enumerate(results[k * episodes:(k + 1) * episodes]):
                if m is None:
                    continue
                if m.get("failed"):
                    failed.append(dict(m, seed=seed + e, episode=e))
                else:
                    metrics.append({key: v for key, v in m.items() if key != "_start"})
            return entry(k, metrics, failed, interrupted and len(metrics) + len(failed) < episodes)

        def on_scenario(k):
            entries[k] = ray_entry(k)
            write()

        try:
            run_episodes_ray(jobs, address=address, num_cpus=num_cpus, progress=tick,
                             on_result=block_collector(results, episodes, on_scenario))
        except RayInterrupted:
            for k in range(len(loaded)):
                if k not in entries and any(r is not None for r in results[k * episodes:(k + 1) * episodes]):
                    entries[k] = ray_entry(k, interrupted=True)
            write()
            raise EvaluationInterrupted(report) from None
        except Exception:
            write_quietly()
            raise
        write()
        return report

    current: tuple[int, list] | None = None  # the scenario in progress and its finished episodes
    try:
        for k, (_, _, sc) in enumerate(loaded):
            env = parallel_env(sc)
            if wrapper is not None:
                env = wrapper(env, mode="safe")
            current = (k, [])
            for e in range(episodes):
                m = run_one(sc, spec.label, seed + e, env=env)
                m.pop("_start")
                current[1].append(m)
                tick()
            entries[k] = entry(k, current[1], [], False)
            current = None
            write()
    except KeyboardInterrupt:
        if current is not None and current[1]:
            entries[current[0]] = entry(current[0], current[1], [], True)
        write()
        raise EvaluationInterrupted(report) from None
    except Exception:
        write_quietly()
        raise
    write()
    return report


def load_with_overrides(spec, overrides=None, max_steps: int | None = None):
    """A scenario (name, path or object) with ``--set``-style overrides and a step limit."""
    from voroflock_env.scenario import load_scenario

    sc = load_scenario(spec)
    if overrides:
        sc = sc.with_overrides(dict(overrides))
    if max_steps is not None:
        sc = sc.with_overrides({"episode.max_steps": int(max_steps)})
    return sc


def format_mean(stat, digits: int = 2) -> str:
    """``"1.23"`` from an :func:`aggregate` entry, ``"-"`` when undefined."""
    if not stat or stat.get("mean") is None:
        return "-"
    return f"{stat['mean']:.{digits}f}"


def headings_from_trajectory(positions: np.ndarray) -> np.ndarray:
    """(T+1, N) heading (rad) of integrator vehicles: the direction of the last displacement,
    kept while a vehicle stands still; 0 before its first move."""
    p = np.asarray(positions, float)
    out = np.zeros(p.shape[:2])
    if len(p) < 2:
        return out
    moves = np.diff(p, axis=0)
    current = np.zeros(p.shape[1])
    for k in range(len(moves)):
        moving = np.linalg.norm(moves[k], axis=1) > 0
        current = np.where(moving, np.arctan2(moves[k, :, 1], moves[k, :, 0]), current)
        out[k + 1] = current
    return out


def _t_quantile(df: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, df))


def aggregate(episodes: list[dict]) -> dict:
    """Mean, std and 95 % t-interval of every numeric metric over episodes.

    Booleans count as 0/1 (``gathered`` becomes the success rate); a metric that is None in some
    episodes (``steps_to_gather`` of an episode that did not gather) is aggregated over the
    episodes where it is defined, and ``n`` says how many.
    """
    keys = [k for k in episodes[0] if k not in ("seed", "interrupted")] if episodes else []
    out = {}
    for k in keys:
        vals = [e.get(k) for e in episodes]
        vals = [float(v) for v in vals if isinstance(v, (int, float, bool, np.integer, np.floating)) and v is not None]
        vals = [v for v in vals if math.isfinite(v)]
        if not vals:
            out[k] = {"mean": None, "std": None, "ci95": None, "n": 0}
            continue
        arr = np.asarray(vals)
        mean = float(arr.mean())
        std = float(arr.std(ddof=1)) if len(arr) > 1 else 0.0
        half = _t_quantile(len(arr) - 1) * std / math.sqrt(len(arr)) if len(arr) > 1 else 0.0
        out[k] = {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "n": len(arr)}
    return out
