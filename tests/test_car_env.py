"""Car dynamics through the env: API in both action modes, determinism, crashes, and the
Voronoi policy driving cars through the waypoint controller without crashing."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import voroflock_env
from baselines.evaluation.episode import run_episode
from conftest import ditch_cars
from baselines.evaluation.gap_report import as_dynamics
from baselines.policies import VoronoiPolicy
from baselines.cli import main


def car_env(action="waypoint", scenario="paper-fig6", **kw):
    return voroflock_env.parallel_env(scenario, dynamics={"action": action}, **kw)


@pytest.mark.parametrize("action", ["actuator", "waypoint"])
def test_parallel_api_in_both_action_modes(action):
    parallel_api_test(car_env(action, episode={"max_steps": 12 if action == "waypoint" else 40}), num_cycles=40)


def test_car_observation_has_heading_speed_and_steering():
    env = car_env("actuator")
    obs, _ = env.reset(seed=0)
    lay = env.unwrapped.layout
    for name in ("heading", "speed", "steering"):
        assert name in lay.names
    h = lay.get(obs["vehicle_0"], "heading")
    assert abs(h[0] ** 2 + h[1] ** 2 - 1) < 1e-5
    for _ in range(5):
        obs, *_ = env.step({a: np.array([1.0, 0.5]) for a in env.agents})
    assert lay.get(obs["vehicle_0"], "speed")[0] > 0 and lay.get(obs["vehicle_0"], "steering")[0] > 0


def _actuator_rollout(seed, steps=200):
    env = car_env("actuator", episode={"max_steps": steps})
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [env.unwrapped.positions]
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, term, trunc, info = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        out.append((env.unwrapped.positions, env.unwrapped.headings, obs, rew))
    return out


def test_car_rollouts_are_deterministic():
    a, b = _actuator_rollout(3), _actuator_rollout(3)
    assert len(a) == len(b)
    assert np.array_equal(a[0], b[0])
    for (pa, ha, oa, ra), (pb, hb, ob, rb) in zip(a[1:], b[1:]):
        assert np.array_equal(pa, pb) and np.array_equal(ha, hb)
        assert oa.keys() == ob.keys() and all(np.array_equal(oa[k], ob[k]) for k in oa)
        assert ra == rb


def test_crashed_car_stops_and_is_terminated():
    # two cars facing a ditch that lies across the straight line to the goal
    sc = ditch_cars(max_steps=200)
    env = voroflock_env.parallel_env(sc)
    env.reset(seed=0)
    crashed_at = None
    for k in range(200):
        if "vehicle_0" not in env.agents:
            break
        _, _, term, _, info = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        if term.get("vehicle_0"):
            assert info["vehicle_0"]["crashed"] and info["vehicle_0"]["collisions_obstacle"] == 1
            crashed_at = env.unwrapped.positions[0]
    assert crashed_at is not None and "vehicle_0" not in env.agents
    assert 5.3 < crashed_at[0] < 6.0  # stopped at the ditch's edge
    for _ in range(10):
        if env.agents:
            env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    assert np.array_equal(env.unwrapped.positions[0], crashed_at)  # never moves again


def test_voronoi_policy_drives_cars_through_the_gap_without_crashing():
    env = car_env("waypoint", episode={"max_steps": 60})
    res = run_episode(env, VoronoiPolicy("paper"), seed=0)
    m = res.metrics(env)
    assert m["crashes"] == 0
    assert m["min_clearance"] > 0
    assert res.arrays()["positions"][-1][:, 0].mean() > res.arrays()["positions"][0][:, 0].mean() + 2.0


@pytest.mark.parametrize("seed", [1, 2])
def test_voronoi_policy_on_random_maps_with_cars_never_crashes(seed):
    sc = as_dynamics("random", "car").with_overrides({"episode.max_steps": 25})
    env = voroflock_env.parallel_env(sc)
    res = run_episode(env, VoronoiPolicy("paper"), seed=seed)
    assert res.metrics(env)["crashes"] == 0


def test_run_command_reports_crashes_and_contacts(tmp_path):
    out = tmp_path / "cars"
    assert main(["run", "paper-fig6", "--steps", "3", "--out", str(out), "--render", "none", "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert "crashes" in m and "car_contacts" in m
    t = np.load(out / "trajectory.npz")
    assert float(t["dt"]) == 2.0 and t["headings"].shape == (4, 20)  # the control period


def test_gap_command_writes_the_table(tmp_path, capsys):
    assert main(["gap", "paper-fig6", "--episodes", "1", "--steps", "4", "--out", str(tmp_path), "--quiet"]) == 0
    text = (tmp_path / "gap_report.md").read_text()
    assert "| paper-fig6 | integrator |" in text and "| paper-fig6 | car |" in text
