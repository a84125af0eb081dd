"""The ParallelEnv: API compliance, determinism, pickling, rendering, contact handling, and the
Voronoi policy's safety on random maps."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test

import voroflock_env
from baselines.policies import GreedyPolicy, RandomPolicy, VoronoiPolicy
from baselines.evaluation.episode import run_episode
from voroflock_env.environment import VoroflockEnv
from voroflock_env.metrics import min_clearance, min_separation


def small(name="paper-fig3", **kw):
    return voroflock_env.parallel_env(name, **kw)


@pytest.mark.parametrize("scenario", ["paper-fig3", "random", "corridor"])
def test_parallel_api(scenario):
    env = small(scenario, episode={"max_steps": 60})
    parallel_api_test(env, num_cycles=60)


def test_aec_api():
    api_test(voroflock_env.env("random", episode={"max_steps": 30}), num_cycles=30)


def test_max_cycles():
    max_cycles_test(voroflock_env)  # module-level parallel_env(max_cycles=...) and env(...)


def test_registered_with_pettingzoo():
    import pettingzoo

    env = pettingzoo.make("parallel", "voroflock/VoronoiFlock-v1", scenario="random", max_cycles=5)
    obs, _ = env.reset(seed=1)
    assert set(obs) == set(env.possible_agents)


def test_spaces_are_float32_with_finite_bounds():
    env = small()
    for a in env.possible_agents:
        space = env.observation_space(a)
        assert space.dtype == np.float32 and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        act = env.action_space(a)
        assert act.shape == (2,) and act.dtype == np.float32 and act.low.min() == -1 and act.high.max() == 1
    assert env.observation_space("vehicle_0") is env.observation_space("vehicle_0")  # built once
    # one object per agent: equal spaces, but seeding one agent's space leaves the others alone
    a0, a1 = env.action_space("vehicle_0"), env.action_space("vehicle_1")
    assert a0 == a1 and a0 is not a1
    assert env.observation_space("vehicle_0") is not env.observation_space("vehicle_1")
    a1.seed(5)
    first = a1.sample()
    a1.seed(5)
    a0.seed(99)
    assert np.array_equal(a1.sample(), first)


def _rollout(seed, steps=200, scenario="random"):
    env = small(scenario, episode={"max_steps": steps})
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = [(obs, None, infos)]
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(actions)
        trace.append((obs, rew, infos))
    return trace


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_determinism_200_steps():
    t1, t2 = _rollout(7), _rollout(7)
    assert len(t1) == len(t2)
    for (o1, r1, i1), (o2, r2, i2) in zip(t1, t2):
        assert _same(o1, o2) and _same(r1, r2) and _same(i1, i2)
    t3 = _rollout(8)
    assert not all(_same(a[0], b[0]) for a, b in zip(t1, t3))


def test_pickle_round_trip_continues_identically():
    env = small("corridor")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.positions, env.positions)
    acts = {a: rng.uniform(-1, 1, 2) for a in env.agents}
    o1 = env.step(acts)
    o2 = clone.step(acts)
    assert _same(o1[0], o2[0]) and _same(o1[1], o2[1])


def test_render_rgb_array_headless():
    env = small("paper-fig3", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env.step({a: np.array([1.0, 1.0]) for a in env.agents})
    assert not np.array_equal(frame, env.render())
    env.close()


def test_positions_accessor_is_a_copy():
    env = small()
    env.reset(seed=0)
    p = env.unwrapped.positions
    p += 100.0
    assert not np.array_equal(p, env.unwrapped.positions)
    assert env.unwrapped.positions.dtype == np.float64 and env.unwrapped.positions.shape == (20, 2)


def test_actions_are_clipped_to_the_unit_disc():
    env = small("paper-fig4")
    env.reset(seed=0)
    before = env.unwrapped.positions
    env.step({a: np.array([30.0, 40.0]) for a in env.agents})
    moved = np.linalg.norm(env.unwrapped.positions - before, axis=1)
    assert np.all(moved <= env.unwrapped.controller_params.u_max * (1 + 1e-12))


@pytest.mark.parametrize("policy_cls", [GreedyPolicy, RandomPolicy])
def test_env_never_lets_vehicles_overlap(policy_cls):
    # policies with no safety of their own: the env cuts or cancels the moves and counts them
    env = small("corridor", episode={"max_steps": 150})
    pol = policy_cls() if policy_cls is GreedyPolicy else policy_cls(seed=1)
    res = run_episode(env, pol, seed=2)
    arr = res.arrays()
    r = env.unwrapped.scenario.vehicles.radius
    for x in arr["positions"]:
        assert min_separation(x) >= 2 * r
        assert min_clearance(x, env.unwrapped.obstacles, env.unwrapped.scenario.map.bounds).min() >= r - 1e-9
    if policy_cls is GreedyPolicy:
        assert arr["collisions_vehicle"].sum() + arr["collisions_obstacle"].sum() > 0


def test_info_and_reward_terms():
    env = small("paper-fig3")
    env.reset(seed=0)
    obs, rew, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
    info = infos["vehicle_0"]
    terms = {k.removeprefix("reward_"): v for k, v in info.items() if k.startswith("reward_")}
    assert set(terms) == {"progress", "formation", "collision", "goal", "effort"}
    for key in ("collisions", "collisions_total", "f", "neighbours"):
        assert key in info
    w = env.unwrapped.scenario.reward
    expected = sum(getattr(w, k) * v for k, v in terms.items())
    assert rew["vehicle_0"] == pytest.approx(expected)


def test_observation_layout_is_consistent():
    env = small("paper-fig3")
    obs, _ = env.reset(seed=0)
    lay = env.unwrapped.layout
    o = obs["vehicle_0"]
    assert o.shape == (lay.size,)
    d = lay.get(o, "goal_direction")
    assert abs(np.linalg.norm(d) - 1) < 1e-5
    base = env.unwrapped
    to_goal = base.goal - base.positions[0]
    assert np.allclose(d, to_goal / np.linalg.norm(to_goal), atol=1e-6)
    mask = lay.get(o, "neighbour_mask")
    nb = lay.get(o, "neighbours")
    assert np.all(np.linalg.norm(nb[mask > 0], axis=1) < 1.0)


def test_episode_ends_when_gathered_or_truncated():
    env = small("paper-fig4", episode={"max_steps": 3})
    env.reset(seed=0)
    for _ in range(3):
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(trunc.values()) and not any(term.values()) and env.agents == []


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_voronoi_policy_has_zero_collisions_on_random_maps(seed):
    env = small("random", episode={"max_steps": 80})
    res = run_episode(env, VoronoiPolicy("paper"), seed=seed)
    arr = res.arrays()
    assert arr["collisions_vehicle"].sum() == 0 and arr["collisions_obstacle"].sum() == 0
    r = env.unwrapped.scenario.vehicles.radius
    assert min(min_separation(x) for x in arr["positions"]) >= 2 * r
    assert np.all(np.diff(arr["f"], axis=0) <= 0)  # Prop. 4.2 through the env


def test_bad_render_mode_is_rejected():
    with pytest.raises(voroflock_env.ConfigError, match="render_mode"):
        VoroflockEnv("paper-fig3", render_mode="bogus")
