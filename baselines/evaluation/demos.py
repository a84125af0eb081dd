"""Expert demonstrations for behaviour cloning: Voronoi-policy rollouts in the env's own
observation layout.

:func:`collect_demos` plays ``episodes`` episodes of ``make_policy("voronoi:paper")`` (the paper's step) on each scenario
(env seeds ``seed + e``, below the benchmark's :data:`baselines.seeds.BENCHMARK_OFFSET`, so
demonstrations never use a benchmark episode) and flattens them to one row per
vehicle-transition, ordered episode by episode (scenario by scenario), then time, then agent
index.  A row is (observation before the step, the action the policy chose, the reward of
the step, whether it ended the vehicle's episode).

Arrays (M rows, D = observation size):

=================  ===========  ==================================================================
key                shape/dtype  meaning
=================  ===========  ==================================================================
observations       (M, D) f32   observation the action was chosen from (env layout)
actions            (M, 2) f32   the Voronoi action (fraction of u_max, norm <= 1), clipped to [-1, 1]
rewards            (M,) f32     the vehicle's reward of that step
episode_starts     (M,) bool    True at the first transition of each vehicle's episode
dones              (M,) bool    terminated or truncated after this transition
truncations        (M,) bool    ended by the step limit (not by gathering / a crash)
agent_ids          (M,) int64   vehicle index i of ``vehicle_i``
episode_ids        (M,) int64   global episode index (0.. over all scenarios)
scenario_ids       (M,) int64   index into ``scenarios``
steps              (M,) int64   time index of the transition within its episode
scenarios          (S,) str     scenario names
episode_seeds      (E·S,) int64 env seed of each global episode
obs_layout         () str       JSON: ``{"size": D, "neighbours": K, "rays": M, "fields":
                                [{"name", "start", "stop", "low", "high"}, ...]}``
=================  ===========  ==================================================================
"""

from __future__ import annotations

import json

import numpy as np

from voroflock_env.environment import parallel_env
from voroflock_env.errors import ConfigError

from ..policies.registry import make_policy
from ..seeds import check_below_benchmark
from .episode import load_with_overrides

__all__ = ["collect_demos", "layout_json", "DEMO_KEYS"]

DEMO_KEYS = ("observations", "actions", "rewards", "episode_starts", "dones", "truncations", "agent_ids",
             "episode_ids", "scenario_ids", "steps", "scenarios", "episode_seeds", "obs_layout")


def layout_json(layout) -> str:
    """The observation layout's fields and slices as a JSON string."""
    low, high = layout.low, layout.high
    fields = []
    for name in layout.names:
        sl = layout.slice(name)
        fields.append({"name": name, "start": sl.start, "stop": sl.stop,
                       "low": float(low[sl.start]), "high": float(high[sl.start])})
    return json.dumps({"size": int(layout.size), "neighbours": int(layout.neighbours), "rays": int(layout.rays),
                       "fields": fields})


def collect_demos(scenarios, episodes: int, seed: int = 0, max_steps: int | None = None,
                  overrides: dict | None = None, progress=None) -> dict:
    """Voronoi rollouts as flat arrays (see the module docstring for the keys).

    Parameters
    ----------
    scenarios : sequence of str, path or Scenario
        All must share one observation layout (same K, M and dynamics model).
    episodes : int
        Episodes per scenario; episode ``e`` uses env seed ``seed + e``.
    max_steps : int, optional
        Overrides ``episode.max_steps``.
    overrides : dict, optional
        Dotted scenario overrides, applied before ``max_steps``.
    progress : callable, optional
        Called with no argument after every episode.
    """
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    check_below_benchmark("seed", int(seed), int(episodes))
    if max_steps is not None and (isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps <= 0):
        raise ConfigError(f"max_steps: expected a positive integer, got {max_steps!r}")
    envs = []
    for spec in scenarios:
        envs.append(parallel_env(load_with_overrides(spec, overrides, max_steps)))
    if not envs:
        raise ConfigError("scenarios: expected at least one scenario")
    layout = envs[0].layout
    for env in envs[1:]:
        if env.layout != layout:
            raise ConfigError(f"scenarios: {env.scenario.name!r} has another observation layout than "
                              f"{envs[0].scenario.name!r} (neighbours, rays or dynamics differ)")

    cols = {k: [] for k in ("observations", "actions", "rewards", "episode_starts", "dones", "truncations",
                            "agent_ids", "episode_ids", "scenario_ids", "steps")}
    episode_seeds = []
    names = []
    eid = 0
    for sid, env in enumerate(envs):
        names.append(env.scenario.name)
        index = {a: i for i, a in enumerate(env.possible_agents)}
        policy = make_policy("voronoi:paper", seed=seed)
        for e in range(int(episodes)):
            s = int(seed) + e
            obs, _ = env.reset(seed=s)
            policy.reset(env, seed=s)
            episode_seeds.append(s)
            t = 0
            while env.agents:
                live = sorted(env.agents, key=index.__getitem__)
                actions = policy.predict({a: obs[a] for a in live})
                nxt, rewards, terms, truncs, _ = env.step(actions)
                for a in live:
                    act = np.clip(np.asarray(actions[a], dtype=np.float64).reshape(2), -1.0, 1.0)
                    cols["observations"].append(np.asarray(obs[a], dtype=np.float32))
                    cols["actions"].append(act.astype(np.float32))
                    cols["rewards"].append(rewards.get(a, 0.0))
                    cols["episode_starts"].append(t == 0)
                    term, trunc = bool(terms.get(a, False)), bool(truncs.get(a, False))
                    cols["dones"].append(term or trunc)
                    cols["truncations"].append(trunc and not term)
                    cols["agent_ids"].append(index[a])
                    cols["episode_ids"].append(eid)
                    cols["scenario_ids"].append(sid)
                    cols["steps"].append(t)
                obs = nxt
                t += 1
            eid += 1
            if progress is not None:
                progress()
    d = layout.size
    out = {
        "observations": np.asarray(cols["observations"], dtype=np.float32).reshape(-1, d),
        "actions": np.asarray(cols["actions"], dtype=np.float32).reshape(-1, 2),
        "rewards": np.asarray(cols["rewards"], dtype=np.float32),
        "episode_starts": np.asarray(cols["episode_starts"], dtype=bool),
        "dones": np.asarray(cols["dones"], dtype=bool),
        "truncations": np.asarray(cols["truncations"], dtype=bool),
        "agent_ids": np.asarray(cols["agent_ids"], dtype=np.int64),
        "episode_ids": np.asarray(cols["episode_ids"], dtype=np.int64),
        "scenario_ids": np.asarray(cols["scenario_ids"], dtype=np.int64),
        "steps": np.asarray(cols["steps"], dtype=np.int64),
        "scenarios": np.asarray(names, dtype=str),
        "episode_seeds": np.asarray(episode_seeds, dtype=np.int64),
        "obs_layout": np.asarray(layout_json(layout)),
    }
    return out
