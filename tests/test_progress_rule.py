"""The progress rule (``ControllerParams.progress = "descent"``): Props 4.1 and 4.2 on random
non-convex maps, the stall it removes, the paper's rule unchanged, the scenario field and the
registry name."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import voroflock_env
from voroflock_env.controller import (
    PROGRESS_DROP,
    PROGRESS_RULES,
    STALL_CAUSES,
    STALL_FRACTION,
    ControllerParams,
    _usable,
    flock_step,
    ray_extent,
)
from voroflock_env.errors import ConfigError
from voroflock_env.navigation import NavigationFunction
from voroflock_env.scenario import load_scenario, parse_scenario

from test_controller import hex_patch


def _world(seed: int, scenario: str = "random"):
    env = voroflock_env.parallel_env(scenario)
    env.reset(seed=seed)
    base = env.unwrapped
    return base.positions, base.navigation_function, base.controller_params


def _check_step(out, nav, params):
    """Prop. 4.1 (each move inside W_i, by the controller's own exact ray and margins) and
    Prop. 4.2 (f falls by more than ε, or the vehicle stands still)."""
    safe = out.safe_sets
    p, q = safe.positions, out.next_positions
    step = q - p
    dist = np.linalg.norm(step, axis=1)
    moved = dist > 0
    if moved.any():
        rows = np.flatnonzero(moved)
        dirs = step[rows] / dist[rows, None]
        usable = _usable(ray_extent(safe, rows, dirs[:, None, :], nav, params)[:, 0], params)
        # |(p + t u) - p| may round t up by an ulp; usable is already safety_margin inside W_i
        assert np.all(dist[rows] <= usable * (1 + 1e-12)), "a move leaves W_i"
        assert np.all(dist[rows] <= params.u_max * (1 + 1e-12))
    assert np.all(out.f_after[moved] < out.f_before[moved] - params.epsilon), "f did not fall by ε"
    assert np.array_equal(q[~moved], p[~moved])
    tree = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(len(q)) * 1e9
    assert tree.min() > 2 * params.radius


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(20, 60), k=st.floats(0.0, 4.0),
       u_max=st.floats(0.1, 0.6), gain=st.floats(1.0, 2.0), stars=st.booleans())
def test_descent_rule_keeps_safety_and_descent_on_random_maps(seed, steps, k, u_max, gain, stars):
    # random maps, or the stars family (deep concave notches)
    p, nav, params = _world(seed, "stars" if stars else "random")
    params = dataclasses.replace(params, progress="descent", k=k, u_max=u_max, step_gain=gain)
    for _ in range(steps):
        out = flock_step(p, nav, params)
        _check_step(out, nav, params)
        p = out.next_positions


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), cx=st.floats(4.0, 16.0), cy=st.floats(4.0, 16.0),
       jitter=st.floats(0.0, 0.05))
def test_descent_rule_on_stalled_lattices_among_obstacles(seed, cx, cy, jitter):
    # k = 0: a lattice's vehicles sit at (or near) their centroids, so the paper's rule stalls
    # many of them and the progress rule's fallback carries their steps
    _, nav, params = _world(seed)
    params = dataclasses.replace(params, progress="descent", k=0.0)
    rng = np.random.default_rng(seed)
    p = hex_patch(params.d, 2, (cx, cy)) + rng.normal(0.0, jitter, (19, 2))
    p = p[nav.is_admissible(p)]
    if len(p) >= 2:
        gaps = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
        p = p[gaps.min(axis=1) > 2 * params.radius + 1e-6] if gaps.min() <= 2 * params.radius else p
    for _ in range(12):
        out = flock_step(p, nav, params)
        _check_step(out, nav, params)
        p = out.next_positions


def _first_uphill_stall(scenario, seeds, max_steps):
    """The first configuration (of the paper's rule) where a vehicle stalls with its centroid
    uphill: (positions, nav, params, vehicle)."""
    for seed in seeds:
        p, nav, paper = _world(seed, scenario)
        for _ in range(max_steps):
            a = flock_step(p, nav, paper)
            hit = np.flatnonzero((a.stall_cause == STALL_CAUSES.index("centroid_uphill")))
            if hit.size:
                return p, nav, paper, int(hit[0])
            p = a.next_positions
    raise AssertionError("no centroid_uphill stall found")


def test_descent_rule_removes_a_centroid_uphill_stall():
    # the stars family: the paper's problem (3) returns a point ε below f(p_i) next to p_i
    p, nav, paper, i = _first_uphill_stall("stars", range(5), 600)
    a = flock_step(p, nav, paper)
    descent = dataclasses.replace(paper, progress="descent")
    b = flock_step(p, nav, descent)
    _check_step(b, nav, descent)
    tau = STALL_FRACTION * paper.u_max
    assert np.linalg.norm(a.steps[i]) < tau <= np.linalg.norm(b.steps[i])
    assert b.f_after[i] < b.f_before[i] - PROGRESS_DROP * paper.u_max
    assert b.stall_cause[i] == 0
    assert b.progress_rule[i] and not a.progress_rule.any()
    # every step that lowers f by tau or more is the paper's, bit for bit
    kept = a.f_before - a.f_after >= tau
    assert kept.sum() > 0
    assert np.array_equal(a.next_positions[kept], b.next_positions[kept])


@pytest.mark.parametrize("seed", [0, 3])
def test_default_is_the_paper_rule_bit_for_bit(seed):
    p, nav, params = _world(seed)
    assert params.progress == "paper" == ControllerParams().progress
    explicit = dataclasses.replace(params, progress="paper")
    for _ in range(15):
        a = flock_step(p, nav, params)
        b = flock_step(p, nav, explicit)
        assert np.array_equal(a.next_positions, b.next_positions)
        assert np.array_equal(a.stall_cause, b.stall_cause)
        p = a.next_positions


def test_progress_parameter_is_validated():
    assert PROGRESS_RULES == ("paper", "descent")
    with pytest.raises(ConfigError, match=r"controller.progress: expected one of paper, descent, got 'fast'"):
        ControllerParams(progress="fast")
    with pytest.raises(ConfigError, match="controller.progress"):
        ControllerParams(progress=1)


def _fig3_dict(**controller):
    data = load_scenario("paper-fig3").to_dict()
    data["controller"].update(controller)
    return data


def test_scenario_field_progress():
    sc = load_scenario("paper-fig3")
    assert sc.controller.progress == "paper" and sc.controller_params().progress == "paper"
    assert "progress" not in sc.to_dict()["controller"]          # files round-trip unchanged
    sc2 = parse_scenario(_fig3_dict(progress="descent"))
    assert sc2.controller.progress == "descent" and sc2.controller_params().progress == "descent"
    assert parse_scenario(sc2.to_dict()) == sc2
    assert sc.with_overrides({"controller.progress": "descent"}).controller_params().progress == "descent"
    for bad in ("fast", 3, None, ["descent"]):
        with pytest.raises(ConfigError) as err:
            parse_scenario(_fig3_dict(progress=bad), "x.yaml")
        msg = str(err.value)
        assert "\n" not in msg
        assert msg.startswith("x.yaml: controller.progress: expected one of paper, descent, got"), msg


def test_registry_names():
    from baselines.policies.registry import make_policy, parse_policy, policy_names
    from baselines.policies.scripted import VoronoiPolicy
    from voroflock_env.voronoi import PROGRESS_STEP_GAIN

    assert "voronoi" in policy_names() and "voronoi-progress" not in policy_names()
    paper, prog = make_policy("voronoi", arg="paper"), make_policy("voronoi", arg="progress")
    assert isinstance(prog, VoronoiPolicy) and prog.name == "voronoi:progress"
    assert prog.options.controller_overrides() == {"progress": "descent", "step_gain": PROGRESS_STEP_GAIN}
    assert paper.options.controller_overrides() == {"progress": "paper", "step_gain": 1.0}
    assert paper.name == "voronoi:paper"
    assert parse_policy("voronoi:progress+filter").filtered


def test_voronoi_progress_policy_forces_the_rule_on_any_scenario():
    from baselines.policies.registry import make_policy
    from voroflock_env.voronoi import PROGRESS_STEP_GAIN

    env = voroflock_env.parallel_env("random")
    obs, _ = env.reset(seed=20)
    policy = make_policy("voronoi", arg="progress")
    policy.reset(env, seed=20)
    for _ in range(79):
        actions = policy.predict(obs)
        obs, *_ = env.step(actions)
    base = env.unwrapped
    p = base.positions
    actions = policy.predict(obs)
    params = base.controller_params

    expect = flock_step(p, base.navigation_function,
                        dataclasses.replace(params, progress="descent", step_gain=PROGRESS_STEP_GAIN))
    assert np.array_equal(policy.last_step.next_positions, expect.next_positions)
    assert env.unwrapped.controller_params.progress == "paper"   # the scenario is untouched


def test_progress_rule_benchmark_smoke():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "benchmarks" / "progress_rule.py"), "--steps", "5", "--seeds", "1",
                        "--random-seeds", "1", "--jobs", "1", "--maps", "forest,random"],
                       capture_output=True, text=True, cwd=root, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "voronoi:progress" in r.stdout and "limiter" in r.stdout


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), gain=st.floats(1.0, 2.0))
def test_step_gain_keeps_both_propositions_under_the_paper_rule(seed, gain):
    p, nav, params = _world(seed)
    params = dataclasses.replace(params, step_gain=gain)
    for _ in range(25):
        out = flock_step(p, nav, params)
        _check_step(out, nav, params)
        p = out.next_positions


def test_step_gain_scales_the_unconstrained_step():
    # far from everything, alone: the paper's step is C - p_i; with g it is g (C - p_i) (< u_max)
    nav = NavigationFunction((0, 0, 60, 60), (55.0, 30.0), [], resolution=0.25)
    params = ControllerParams(d=1.0, R=1.0, k=0.3, u_max=0.5)
    p = np.array([[10.0, 30.0]])
    a = flock_step(p, nav, params)
    b = flock_step(p, nav, dataclasses.replace(params, step_gain=1.5))
    assert 0 < np.linalg.norm(a.steps) < 0.3 and np.array_equal(a.centroid, b.centroid)
    assert np.allclose(b.steps, 1.5 * a.steps, rtol=0, atol=1e-12)
    for bad in (0.5, 2.5, float("nan")):
        with pytest.raises(ConfigError, match="controller.step_gain"):
            ControllerParams(step_gain=bad)
    sc = parse_scenario(_fig3_dict(step_gain=1.5))
    assert sc.controller_params().step_gain == 1.5 and parse_scenario(sc.to_dict()) == sc
    with pytest.raises(ConfigError, match=r"x.yaml: controller.step_gain: expected a number in \[1, 2\]"):
        parse_scenario(_fig3_dict(step_gain=3), "x.yaml")
