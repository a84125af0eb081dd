"""The learned policies in the product: `voroflock train`, the shipped PPO model, and learned
rows in the benchmark."""

from __future__ import annotations

import json

import numpy as np

import voroflock_env
from baselines.policies.registry import parse_policy
from baselines.evaluation.episode import run_episode
from baselines.policies.learned import SHIPPED_MODEL
from baselines.policies.registry import make_policy
from voroflock_env import SafetyFilter
from baselines.cli import main


def test_train_command_runs_the_smoke_config(tmp_path):
    out = tmp_path / "smoke"
    assert main(["train", "configs/train/ppo_smoke.yaml", "--out", str(out), "--seed", "3"]) == 0
    for name in ("model.zip", "config.yaml", "progress.csv", "learning_curve.png", "train_summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["timesteps"] >= 4096
    # the trained model acts through the policy interface, and as ppo:PATH
    spec = parse_policy(f"ppo:{out / 'model.zip'}+filter")
    assert spec.filtered and spec.name == "ppo"
    env = SafetyFilter(voroflock_env.parallel_env("random", episode={"max_steps": 10}))
    res = run_episode(env, spec.make(seed=0), seed=1)
    assert res.steps == 10


def test_bad_train_config_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: random\ntotal_timestepz: 10\n")
    assert main(["train", str(bad)]) == 2
    assert "total_timestepz" in capsys.readouterr().err


def test_shipped_model_with_the_filter_has_zero_collisions():
    assert SHIPPED_MODEL.is_file(), "the shipped model is committed"
    policy = make_policy("ppo")
    env = SafetyFilter(voroflock_env.parallel_env("u-trap", episode={"max_steps": 150}))
    res = run_episode(env, policy, seed=0)
    arr = res.arrays()
    assert arr["collisions_vehicle"].sum() == 0 and arr["collisions_obstacle"].sum() == 0
    # and it makes progress towards the goal
    assert arr["f"][-1].mean() < arr["f"][0].mean() - 5.0
    assert np.all(np.isfinite(arr["positions"]))


def test_shipped_car_policy_loads_by_name_and_keeps_the_cars_safe_with_the_filter():
    """``ppo:car`` (the shipped car policy, a guarded residual on voronoi:car-queue) through the
    env's safety filter: the filter changes none of its actions (each is a descending reachable
    point of W_i or the car-aware step's own), no car brakes, crashes or touches another, cars
    stay inside their W_i, f falls on the whole."""
    from baselines.policies.learned import SHIPPED_CAR_MODEL
    from baselines.policies.scripted import _current_safe_sets

    assert SHIPPED_CAR_MODEL.is_file(), "the shipped car model is committed"
    spec = parse_policy("ppo:car+filter")
    policy = spec.make(seed=0)
    assert policy.residual and policy.residual_base == "voronoi:car-queue" and policy.residual_guard
    env = SafetyFilter(voroflock_env.parallel_env("car-random", episode={"max_steps": 12}))
    obs, _ = env.reset(seed=3)
    policy.reset(env, seed=3)
    for _ in range(12):
        acts = policy.predict(obs)
        # the guard reused the base step's W_i (they are the env's: same positions and parameters)
        assert _current_safe_sets(policy._voronoi, env.unwrapped) is policy._voronoi.last_step.safe_sets
        _, changed, _ = env.filter_actions(acts)
        assert not changed.any()
        obs, _, _, _, infos = env.step(acts)
        assert not any(i["braked"] or i["left_safe_set"] for i in infos.values())
    res = run_episode(env, spec.make(seed=0), seed=3)
    m = res.metrics(env)
    assert res.steps == 12 and m["crashes"] == 0 and m["car_contacts"] == 0
    assert m["left_safe_set_fraction"] == 0.0
    arr = res.arrays()
    assert np.all(np.isfinite(arr["positions"]))
    assert arr["f"][-1].mean() < arr["f"][0].mean()
    # it is a car policy: an integrator env has another observation layout
    import pytest
    from voroflock_env.errors import ConfigError

    with pytest.raises(ConfigError, match="observation size"):
        spec.make(seed=0).reset(voroflock_env.parallel_env("random"), seed=0)


def test_learned_policy_acts_with_its_own_torch_threads_whatever_the_callers():
    """A network's outputs depend on torch's thread count; a policy acts with its saved config's
    ``torch_threads`` (the shipped model's: 1), so its episodes are the same whether the caller
    runs torch with 1 or 2 threads (they differ when the policy follows the caller's count), and
    the caller's count is restored."""
    import pytest
    import torch

    from baselines.policies.learned import PPOPolicy
    from voroflock_env.errors import ConfigError

    before = torch.get_num_threads()
    runs, seen = {}, []
    try:
        for caller in (1, 2):
            torch.set_num_threads(caller)
            policy = PPOPolicy(SHIPPED_MODEL)
            assert policy.torch_threads == 1
            act = policy._act
            policy._act = lambda batch: (seen.append(torch.get_num_threads()), act(batch))[1]
            env = voroflock_env.parallel_env("families")
            obs, _ = env.reset(seed=2_000_001)
            policy.reset(env, seed=2_000_001)
            actions = []
            for _ in range(80):
                a = policy.predict(obs)
                assert torch.get_num_threads() == caller
                actions.append(np.stack([a[k] for k in sorted(a)]))
                obs, _, term, trunc, _ = env.step(a)
                if any(term.values()) or any(trunc.values()):
                    break
            runs[caller] = np.array(actions)
        assert set(seen) == {1}
        assert runs[1].shape == runs[2].shape and np.array_equal(runs[1], runs[2])
        assert PPOPolicy(SHIPPED_MODEL, torch_threads=2).torch_threads == 2
        with pytest.raises(ConfigError, match="torch_threads: expected an integer >= 1"):
            PPOPolicy(SHIPPED_MODEL, torch_threads=0)
    finally:
        torch.set_num_threads(before)
