"""One episode: the evaluation loop every policy goes through, and its record.

:func:`run_episode` plays one seeded episode and records what the metrics need
(:class:`EpisodeResult`); :func:`run_one` is the per-episode work of every sweep (evaluate,
benchmark; locally or as a Ray task) and returns an :class:`EpisodeRecord`.  The CLI's ``run``
and ``evaluate``, the benchmark, the gap report and training-time evaluation all go through
here, so a number means the same everywhere.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from voroflock_env.dynamics.car_planner import KIND_CODES
from voroflock_env.environment import parallel_env
from voroflock_env.errors import ConfigError
from voroflock_env.metrics import summarize_episode
from voroflock_env.scenario import load_scenario

from ..policies.registry import parse_policy

__all__ = ["EpisodeResult", "EpisodeRecord", "run_episode", "run_episodes_vector", "vector_metrics",
           "run_one", "headings_from_trajectory", "load_with_overrides", "load_scenarios", "check_run_arguments"]

#: Manoeuvre codes of a car-step without a move.
_NO_MOVE = (KIND_CODES["none"], KIND_CODES["stay"])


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
    stall_causes : list of (N,) int arrays or None
        Per step, the controller's ``FlockStep.stall_cause`` when the policy exposes one
        (duck-typed: a ``policy.last_step`` with a ``stall_cause``, renewed by that step's
        ``predict``, as :class:`~baselines.policies.scripted.VoronoiPolicy` does); None otherwise.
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
    stood: list = field(default_factory=list)
    flowed: list = field(default_factory=list)
    shielded: list = field(default_factory=list)
    stall_causes: list = field(default_factory=list)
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

    def stall_cause_array(self) -> np.ndarray | None:
        """(T, N) int array of the recorded stall causes, or None unless every step has one."""
        causes = self.stall_causes[: self.steps]
        if not causes or len(causes) != self.steps or any(c is None for c in causes):
            return None
        return np.stack(causes)

    def metrics(self, env) -> dict:
        """Episode metrics (see :func:`voroflock_env.metrics.summarize_episode`)."""
        base = env.unwrapped
        return self.metrics_of(base.scenario, base.controller_params, base.obstacles)

    def metrics_of(self, sc, params, obstacles) -> dict:
        """:meth:`metrics` from the episode's (realised) scenario, controller parameters and
        obstacle union instead of its env (an episode of a vector env's copy)."""
        a = self.arrays()
        m = summarize_episode(
            a["positions"],
            goal=sc.map.goal,
            goal_radius=sc.episode.goal_radius,
            d=params.d,
            R=params.R,
            radius=params.radius,
            u_max=params.u_max,
            obstacles=obstacles,
            bounds=sc.map.bounds,
            f=a["f"],
            collisions_vehicle=a["collisions_vehicle"],
            collisions_obstacle=a["collisions_obstacle"],
            compute_seconds=a["compute_seconds"],
            stall_causes=self.stall_cause_array(),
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
            # car-steps without a move: braked, or a target on the car (a stalled step, or the
            # car-aware step finding no reachable point)
            m["stood_fraction"] = float(np.mean(np.asarray(self.stood)[valid])) if valid.any() else 0.0
            # car-steps whose plan ended the period moving (dynamics.motion: flow)
            m["flowed_fraction"] = (float(np.mean(np.asarray(self.flowed)[valid]))
                                    if valid.any() and len(self.flowed) == len(exc) else 0.0)
            # car-steps the tracker's safety shield stopped short (its stopping arc was leaving W_i)
            m["shielded_fraction"] = (float(np.mean(np.asarray(self.shielded)[valid]))
                                      if valid.any() and len(self.shielded) == len(exc) else 0.0)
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
            before = getattr(policy, "last_step", None)
            t0 = time.perf_counter()
            actions = policy.predict(obs)
            res.compute_seconds.append(time.perf_counter() - t0)
            cause = _stall_cause(policy, before, n)
            obs, rewards, _, _, infos = env.step(actions)
            cv = np.zeros(n, dtype=np.int64)
            co = np.zeros(n, dtype=np.int64)
            rw = np.zeros(n)
            changed = 0
            exc = np.full(n, np.nan)
            brk = np.zeros(n, dtype=bool)
            stood = np.zeros(n, dtype=bool)
            flowed = np.zeros(n, dtype=bool)
            shielded = np.zeros(n, dtype=bool)
            for i, agent in enumerate(base.possible_agents):
                info = infos.get(agent, {})
                cv[i] = info.get("collisions_vehicle", 0)
                co[i] = info.get("collisions_obstacle", 0)
                rw[i] = rewards.get(agent, 0.0)
                changed += int(info.get("filter_changed", False))
                if "excursion" in info:
                    exc[i] = info["excursion"]
                brk[i] = bool(info.get("braked", False))
                stood[i] = "manoeuvre" in info and int(info["manoeuvre"]) in _NO_MOVE
                flowed[i] = float(info.get("end_speed", 0.0)) > 0.0
                shielded[i] = bool(info.get("shielded", False))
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
            res.stood.append(stood)
            res.flowed.append(flowed)
            res.shielded.append(shielded)
            res.stall_causes.append(cause)
            step += 1
            if on_step is not None:
                on_step(step, infos)
    except KeyboardInterrupt:
        res.interrupted = True
    return res


def run_episodes_vector(venv, policy, seed: int, max_steps: int | None = None) -> list:
    """One episode in each copy of a vector env, stepped together: copy ``e`` plays the episode
    that :func:`run_episode` plays on ``parallel_env(...)`` from seed ``seed + e`` (the vector
    env's copies equal ParallelEnvs bit for bit), so the results are the same, in one batched
    step for all copies instead of one env at a time.

    ``policy`` needs ``reset_vector(venv, seed)`` and ``predict_vector(obs (E, N, D), venv,
    copies)`` -> (E, N, 2) (:class:`~baselines.policies.learned.LearnedPolicy` has them), acting
    for ``copies`` only.  A copy whose episode has ended is auto-reset by the env and stepped on
    with zero actions (not computed) until the last copy ends; what it does then is not
    recorded.  Returns [(EpisodeResult, realised Scenario)] per copy (compute_seconds: the
    batched predict's time, shared by the copies).
    """
    obs, infos = venv.reset(seed=int(seed))
    policy.reset_vector(venv, seed=int(seed))
    e_count = venv.num_envs
    scenarios = venv.scenarios
    positions = venv.positions
    results = [EpisodeResult(seed=int(seed) + k) for k in range(e_count)]
    for k, res in enumerate(results):
        res.positions.append(positions[k])
        res.f.append(np.asarray(infos["f"][k], dtype=float))
    live = np.ones(e_count, dtype=bool)
    step = 0
    try:
        while live.any() and (max_steps is None or step < max_steps):
            t0 = time.perf_counter()
            actions = policy.predict_vector(obs, venv, copies=np.flatnonzero(live))
            spent = time.perf_counter() - t0
            obs, rewards, _, _, infos = venv.step(actions)
            done = infos["_final_obs"]
            positions = np.where(done[:, None, None], infos["final_positions"], venv.positions)
            changed = infos.get("filter_changed")
            n = venv.num_agents
            for k in np.flatnonzero(live):
                res = results[k]
                res.compute_seconds.append(spent)
                res.positions.append(positions[k])
                res.f.append(np.asarray(infos["f"][k], dtype=float))
                res.collisions_vehicle.append(np.asarray(infos["collisions_vehicle"][k], dtype=np.int64))
                res.collisions_obstacle.append(np.asarray(infos["collisions_obstacle"][k], dtype=np.int64))
                res.rewards.append(np.asarray(rewards[k], dtype=float))
                res.interventions.append(int(np.sum(changed[k])) if changed is not None else 0)
                res.excursions.append(np.full(n, np.nan))
                res.braked.append(np.zeros(n, dtype=bool))
                res.stood.append(np.zeros(n, dtype=bool))
                res.flowed.append(np.zeros(n, dtype=bool))
                res.shielded.append(np.zeros(n, dtype=bool))
                res.stall_causes.append(None)
            live &= ~done
            step += 1
    except KeyboardInterrupt:
        for res in results:
            res.interrupted = True
    return list(zip(results, scenarios))


def vector_metrics(venv, policy, seed: int, max_steps: int | None = None) -> list:
    """The :meth:`EpisodeResult.metrics` of :func:`run_episodes_vector`'s episodes, one per copy."""
    import shapely

    out = []
    for res, sc in run_episodes_vector(venv, policy, seed, max_steps):
        polygons = sc.map.polygons()
        union = shapely.union_all(polygons) if polygons else shapely.Polygon()
        out.append(res.metrics_of(sc, venv.controller_params, union))
    return out


def _stall_cause(policy, before, n: int):
    """The (N,) stall causes of the step ``policy.predict`` just planned, or None: the policy
    keeps no ``last_step.stall_cause``, did not renew it in this predict, or it has the wrong
    shape."""
    last = getattr(policy, "last_step", None)
    cause = getattr(last, "stall_cause", None)
    if cause is None or last is before:
        return None
    cause = np.array(cause, dtype=np.int8)
    return cause if cause.shape == (n,) else None


def load_with_overrides(spec, overrides=None, max_steps: int | None = None):
    """A scenario (name, path or object) with ``--set``-style overrides and a step limit."""
    sc = load_scenario(spec)
    if overrides:
        sc = sc.with_overrides(dict(overrides))
    if max_steps is not None:
        sc = sc.with_overrides({"episode.max_steps": int(max_steps)})
    return sc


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


def load_scenarios(scenarios, max_steps=None, overrides=None) -> list:
    """[(label, source, Scenario)], validated; labels unique (a repeated name gets ``-2``...)."""
    out, seen = [], {}
    for spec in scenarios:
        sc = load_with_overrides(spec, overrides, max_steps)
        label = sc.name
        seen[label] = seen.get(label, 0) + 1
        if seen[label] > 1:
            label = f"{label}-{seen[label]}"
        out.append((label, str(spec), sc))
    if not out:
        raise ConfigError("scenarios: expected at least one scenario")
    return out


def check_run_arguments(backend, episodes, seed, max_steps=None) -> None:
    """ConfigError (one line, naming the argument) for a bad backend, episode count, seed or step
    limit; shared by every sweep (evaluate, benchmark)."""
    if backend not in ("local", "ray"):
        raise ConfigError(f"backend: expected 'local' or 'ray', got {backend!r}")
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    if max_steps is not None and (isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps <= 0):
        raise ConfigError(f"max_steps: expected a positive integer, got {max_steps!r}")


@dataclass
class EpisodeRecord:
    """What one sweep episode leaves: its metrics and, in memory only, what the plots need.

    Attributes
    ----------
    metrics : dict
        :meth:`EpisodeResult.metrics` plus ``wall_ms_per_step`` (what ``results.json`` and
        ``metrics.json`` hold for the episode).
    start : (N, 2) float array
        The start positions, m.
    trajectory : dict or None
        With ``sample``: ``{"positions": (T+1, N, 2), "view": world view, "seed": env seed}``.
    """

    metrics: dict
    start: np.ndarray
    trajectory: dict | None = None


def run_one(scenario_spec, policy_spec_label, env_seed, max_steps=None, overrides=None, sample=False,
            env=None, policy=None) -> EpisodeRecord:
    """One sweep episode; the per-episode work of both backends (local and Ray).

    Builds the scenario (``load_with_overrides(scenario_spec, overrides, max_steps)``), the env
    (wrapped in the safety filter for a ``+filter`` spec) and the policy (``parse_policy``),
    plays :func:`run_episode` from ``env_seed`` and returns its :class:`EpisodeRecord`.
    ``env``/``policy`` reuse an already-built env and policy instance (the local backend does,
    one per block).  Raises KeyboardInterrupt if the episode was interrupted.
    """
    pol = parse_policy(policy_spec_label)
    if env is None:
        env = pol.wrap_env(parallel_env(load_with_overrides(scenario_spec, overrides, max_steps)))
    if policy is None:
        policy = pol.make(seed=env_seed)
    stamps = []
    res = run_episode(env, policy, env_seed, on_step=lambda k, info: stamps.append(time.perf_counter()))
    if res.interrupted:
        raise KeyboardInterrupt
    m = res.metrics(env)
    gaps = np.diff(stamps)
    m["wall_ms_per_step"] = float(gaps.mean() * 1e3) if gaps.size else None
    trajectory = None
    if sample:
        view = dict(env.unwrapped.world_view())
        view.pop("positions", None)
        trajectory = {"positions": res.arrays()["positions"], "view": view, "seed": env_seed}
    return EpisodeRecord(metrics=m, start=np.asarray(res.positions[0], float), trajectory=trajectory)
