"""The RLlib training backend (baselines.training.rllib) and the rllib:PATH policy.

Config checks and the env adapter run without Ray workers; the training tests share one local
Ray of 2 CPUs (module fixture) and run a few PPO iterations of the smoke config.  Skipped, with
the reason, when the distributed extra (ray[rllib]) or torch is not installed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

# the slow tier (make test-fast skips it): training runs, Ray clusters, whole paper runs
pytestmark = pytest.mark.slow

pytest.importorskip("torch", reason="needs the train extra (torch)")
pytest.importorskip("ray.rllib", reason="needs the distributed extra (pip install -e .[distributed])")

import ray  # noqa: E402
import yaml  # noqa: E402
from ray.rllib.env.env_context import EnvContext  # noqa: E402

import voroflock_env  # noqa: E402
from baselines.training import rllib as train_rllib  # noqa: E402
from baselines.evaluation.benchmark import run_benchmark  # noqa: E402
from baselines.evaluation.episode import run_episode  # noqa: E402
from baselines.policies.learned import RLlibPolicy  # noqa: E402
from baselines.policies import VoronoiPolicy  # noqa: E402
from baselines.policies.registry import make_policy  # noqa: E402
from baselines.training.launch import load_train_config  # noqa: E402
from baselines.training.sb3 import TrainConfig  # noqa: E402
from baselines.training.rllib import RLlibTrainConfig, VoroflockMultiAgentEnv  # noqa: E402
from baselines.cli import main as cli  # noqa: E402
from voroflock_env.errors import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "train" / "rllib_smoke.yaml"
SMALL = {"procedural": {"size": 10.0, "obstacles": 2}, "vehicles": {"count": 3}, "episode": {"max_steps": 30}}


# ============================================================================ config


def test_train_configs_dispatch_on_backend():
    assert isinstance(load_train_config(SMOKE), RLlibTrainConfig)
    full = load_train_config(ROOT / "configs" / "train" / "rllib_ppo.yaml")
    assert isinstance(full, RLlibTrainConfig) and full.total_timesteps > 100_000
    sb3 = load_train_config(ROOT / "configs" / "train" / "ppo_smoke.yaml")
    assert type(sb3) is TrainConfig and sb3.backend == "sb3"


@pytest.mark.parametrize("data, message", [
    ({"backend": "rllib", "copies": 2}, "unknown key(s) copies"),
    ({"backend": "rllib", "ppo": {"n_steps": 5}}, "ppo: unknown key(s) n_steps"),
    ({"backend": "rllib", "model": {"hidden": [3]}}, "model: unknown key(s) hidden"),
    ({"backend": "rllib", "model": {"fcnet_hiddens": []}}, "model.fcnet_hiddens"),
    ({"backend": "rllib", "model": {"fcnet_activation": "sigmoidish"}}, "model.fcnet_activation"),
    ({"backend": "rllib", "model": {"log_std_init": -1.0}}, "unless model.free_log_std is true"),
    ({"backend": "rllib", "ppo": {"minibatch_size": 512, "train_batch_size_per_learner": 256}}, "minibatch_size"),
    ({"backend": "rllib", "ppo": {"lr": -1}}, "ppo.lr"),
    ({"backend": "rllib", "env_runners": -1}, "env_runners"),
    ({"backend": "rllib", "address": ""}, "address"),
    ({"backend": "rllib", "seed": 999_999, "env_runners": 2}, "seed"),
    ({"backend": "rllib", "mode": "clever"}, "mode"),
    ({"backend": "tensorflow"}, "backend: expected one of sb3, rllib"),
])
def test_bad_rllib_configs_name_the_field(tmp_path, data, message):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_train_config(path)
    assert str(path) in str(err.value) and message in str(err.value)


def test_backend_configs_refuse_the_other_backend(tmp_path):
    from baselines.training.sb3 import load_config as load_sb3_config

    path = tmp_path / "rllib.yaml"
    path.write_text("backend: rllib\n")
    with pytest.raises(ConfigError, match="backend: expected 'sb3'"):
        load_sb3_config(path)
    with pytest.raises(ConfigError, match="backend: expected 'rllib'"):
        RLlibTrainConfig.from_dict({"backend": "sb3"}, source="x.yaml")


# ============================================================================ env adapter


def _ctx(worker, per_runner=1, seed=7, mode="none"):
    return EnvContext({"scenario": "random", "overrides": SMALL, "mode": mode, "seed": seed,
                       "envs_per_env_runner": per_runner}, worker_index=worker)


def test_env_adapter_spaces_and_copy_seeds():
    plain = voroflock_env.parallel_env("random", **SMALL)
    envs = [VoroflockMultiAgentEnv(_ctx(worker=2, per_runner=2)) for _ in range(2)]
    first = []
    for env in envs:
        assert env.observation_space["vehicle_0"] == plain.observation_space("vehicle_0")
        assert env.action_space["vehicle_0"] == plain.action_space("vehicle_0")
        obs, _ = env.reset(seed=12345)  # RLlib's seed is replaced by seed + copy index
        first.append(obs)
    # worker 2 with 2 envs per runner holds copies 2 and 3: env seeds 7 + 2 and 7 + 3
    expected = [plain.reset(seed=s)[0] for s in (9, 10)]
    matches = sorted(next(k for k, e in enumerate(expected) if all(np.array_equal(o[a], e[a]) for a in o))
                     for o in first)
    assert matches == [0, 1]
    # a later reset continues the env's generator (a new map), it does not replay the seed
    again, _ = envs[0].reset(seed=12345)
    assert not all(np.array_equal(again[a], first[0][a]) for a in again)


def test_env_adapter_residual_mode_with_zero_action_is_voronoi():
    env = VoroflockMultiAgentEnv(_ctx(worker=1, mode="residual"))
    ref = voroflock_env.parallel_env("random", **SMALL)
    obs, _ = env.reset()
    ref_obs, _ = ref.reset(seed=7)
    voronoi = VoronoiPolicy("paper")
    voronoi.reset(ref, seed=7)
    for _ in range(5):
        obs, rew, term, trunc, _ = env.step({a: np.zeros(2, np.float32) for a in obs})
        ref_obs, ref_rew, *_ = ref.step(voronoi.predict(ref_obs))
        assert all(np.array_equal(obs[a], ref_obs[a]) for a in ref_obs)
        assert rew == ref_rew
        assert term["__all__"] is False and trunc["__all__"] is False


# ============================================================================ training (local Ray)


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def trained(local_ray, tmp_path_factory):
    out = tmp_path_factory.mktemp("rllib") / "smoke"
    assert cli(["train", str(SMOKE), "--out", str(out)]) == 0
    return out


def test_training_writes_its_outputs(trained):
    cfg = yaml.safe_load((trained / "config.yaml").read_text())
    assert cfg["backend"] == "rllib" and cfg["ppo"]["train_batch_size_per_learner"] == 512
    summary = json.loads((trained / "train_summary.json").read_text())
    assert summary["timesteps"] >= 1536 and summary["iterations"] == 3 and not summary["interrupted"]
    assert summary["final_eval"]["collisions"] == 0  # filter_eval: evaluated through the safety filter
    rows = (trained / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 and rows[0].startswith("iteration,timesteps")
    assert [int(r.split(",")[1]) for r in rows[1:]] == [512, 1024, 1536]  # agent-transitions
    assert (trained / "learning_curve.png").stat().st_size > 0
    assert (trained / "checkpoints" / "step_1024").is_dir() and (trained / "checkpoint").is_dir()
    assert not list(trained.rglob(".*.tmp-*"))  # no half-written checkpoint left behind
    log_std = RLlibPolicy(trained).module.state_dict()["pi.log_std"]
    assert np.allclose(log_std.numpy(), -1.0, atol=0.05)  # model.log_std_init, then three small updates


def test_checkpoint_loads_and_acts(trained):
    env = voroflock_env.parallel_env("random", procedural={"size": 10.0, "obstacles": 2}, vehicles={"count": 4})
    acts = []
    for path in (trained, trained / "checkpoint", trained / "checkpoints" / "step_1024"):
        policy = make_policy("rllib", arg=str(path))
        obs, _ = env.reset(seed=3)
        policy.reset(env, seed=3)
        act = policy.predict(obs)
        assert set(act) == set(obs)
        assert all(a.shape == (2,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1) for a in act.values())
        acts.append(act)
    # the output folder means its final checkpoint; deterministic: the mean action, every time
    assert all(np.array_equal(acts[0][a], acts[1][a]) for a in obs)
    again = make_policy("rllib", arg=str(trained)).predict(obs)
    assert all(np.array_equal(acts[0][a], again[a]) for a in obs)
    assert not all(np.array_equal(acts[0][a], acts[2][a]) for a in obs)  # an earlier checkpoint differs
    res = run_episode(env, policy, seed=4, max_steps=10)
    assert res.steps == 10


def test_checkpoint_is_a_benchmark_policy_and_the_filter_keeps_it_safe(trained, tmp_path):
    records = run_benchmark(["random"], [f"rllib:{trained}+filter", "voronoi"], episodes=2, seed=0,
                            max_steps=25, out=tmp_path,
                            overrides={"procedural.size": "10", "procedural.obstacles": "2", "vehicles.count": "4"})
    rl, vor = records
    assert rl["episodes"] == 2 and rl["seeds"] == vor["seeds"]  # seed for seed
    assert rl["collisions"] == 0
    assert "rllib:" in (tmp_path / "results.md").read_text()


def test_policy_errors_are_config_errors(trained, tmp_path, monkeypatch):
    from baselines.policies import learned

    shipped = make_policy("rllib")  # the shipped checkpoint
    assert shipped.path.is_relative_to(learned.SHIPPED_RLLIB) and shipped.residual  # its config says residual
    monkeypatch.setattr(learned, "SHIPPED_RLLIB", tmp_path / "nothing")
    with pytest.raises(ConfigError, match="train one with"):
        make_policy("rllib")
    with pytest.raises(ConfigError, match="no RLModule 'shared'"):
        make_policy("rllib", arg=str(tmp_path))
    policy = RLlibPolicy(trained)
    other = voroflock_env.parallel_env("random", observation={"neighbours": 2, "rays": 4})
    with pytest.raises(ConfigError, match="observation size"):
        policy.reset(other, seed=0)


def test_ctrl_c_saves_the_checkpoint_so_far(local_ray, tmp_path, monkeypatch, capsys):
    real_build = train_rllib.build_algorithm

    def build_then_interrupt(cfg):
        algo = real_build(cfg)
        real_train, calls = algo.train, []

        def train_once():
            if calls:
                raise KeyboardInterrupt
            calls.append(1)
            return real_train()

        algo.train = train_once
        return algo

    monkeypatch.setattr(train_rllib, "build_algorithm", build_then_interrupt)
    out = tmp_path / "stopped"
    assert cli(["train", str(SMOKE), "--out", str(out)]) == 130
    assert "saved the model so far" in capsys.readouterr().err
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["interrupted"] and summary["iterations"] == 1
    RLlibPolicy(out)  # the checkpoint so far loads


def test_env_adapter_ends_a_crashed_cars_episode_alone(tmp_path):
    from conftest import ditch_cars

    path = tmp_path / "ditch.yaml"
    path.write_text(yaml.safe_dump(ditch_cars(60)))
    env = VoroflockMultiAgentEnv(EnvContext({"scenario": str(path), "seed": 1}, worker_index=1))
    obs, _ = env.reset()
    ended = {}
    for t in range(60):
        obs, rew, term, trunc, _ = env.step({a: np.array([1.0, 0.0], np.float32) for a in obs})  # full throttle
        # a car that ended on an earlier step is gone; on its last step it still reports
        assert set(obs) == {a for a in ("vehicle_0", "vehicle_1") if a not in ended}
        for a, done in term.items():
            if done and a != "__all__":
                ended.setdefault(a, t)
        if term["__all__"] or trunc["__all__"]:
            break
    assert "vehicle_0" in ended and ended["vehicle_0"] < ended.get("vehicle_1", 60)  # into the ditch first


def test_shipped_rllib_policy_with_the_filter_has_zero_collisions():
    from voroflock_env import SafetyFilter

    policy = make_policy("rllib")
    env = SafetyFilter(voroflock_env.parallel_env("u-trap", episode={"max_steps": 150}))
    res = run_episode(env, policy, seed=0)
    arr = res.arrays()
    assert arr["collisions_vehicle"].sum() == 0 and arr["collisions_obstacle"].sum() == 0
    assert arr["f"][-1].mean() < arr["f"][0].mean() - 5.0  # and it makes progress towards the goal
