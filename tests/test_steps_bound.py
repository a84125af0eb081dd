"""The speed-limit lower bound on the steps to gather (voroflock_env.metrics.steps_lower_bound)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import voroflock_env
from baselines.evaluation.episode import run_episode
from baselines.policies.registry import parse_policy
from voroflock_env.metrics import steps_lower_bound

coords = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coords, coords), min_size=1, max_size=12), st.tuples(coords, coords),
       st.floats(0.0, 10.0), st.floats(0.05, 2.0))
def test_the_farthest_vehicle_on_a_straight_line_needs_exactly_the_bound(points, goal, radius, u_max):
    p = np.array(points, float)
    g = np.array(goal, float)
    k = steps_lower_bound(p, g, radius, u_max)
    far = p[np.argmax(np.linalg.norm(p - g, axis=1))]
    dist = np.linalg.norm(far - g)
    # straight at the goal, u_max per step: inside after k steps, outside after k - 1
    assert max(dist - k * u_max, 0.0) <= radius + 1e-6
    if k > 0:
        assert dist - (k - 1) * u_max > radius - 1e-6
    # every other vehicle is nearer, so it is inside in k steps too
    assert np.all(np.maximum(np.linalg.norm(p - g, axis=1) - k * u_max, 0.0) <= radius + 1e-6)


def test_bound_rejects_a_nonpositive_speed():
    with pytest.raises(ValueError, match="u_max"):
        steps_lower_bound(np.zeros((2, 2)), (1.0, 1.0), 0.5, 0.0)
    assert steps_lower_bound(np.zeros((0, 2)), (1.0, 1.0), 0.5, 0.3) == 0


@pytest.mark.parametrize("policy", ["greedy+filter", "voronoi:progress"])
@pytest.mark.parametrize("seed", [3, 11])
def test_no_episode_gathers_faster_than_the_bound(policy, seed):
    spec = parse_policy(policy)
    env = spec.wrap_env(voroflock_env.parallel_env("random", **{"procedural.size": 12.0, "procedural.obstacles": 2,
                                                                "vehicles.count": 5, "episode.max_steps": 200}))
    res = run_episode(env, spec.make(seed=seed), seed)
    env.reset(seed=seed)
    base = env.unwrapped
    bound = steps_lower_bound(base.positions, base.goal, base.scenario.episode.goal_radius,
                              base.controller_params.u_max)
    assert bound > 0
    metrics = res.metrics(env)
    assert metrics["gathered"], "the case must gather to test the bound"
    assert metrics["steps_to_gather"] >= bound
