"""The stable-baselines3 path: the VecEnv adapter against SB3's conventions, the training
script (config validation, a smoke run, determinism) and the learned-policy wrapper."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

# the slow tier (make test-fast skips it): training runs, Ray clusters, whole paper runs
pytestmark = pytest.mark.slow

pytest.importorskip("stable_baselines3")

import voroflock_env  # noqa: E402
from baselines.policies import learned  # noqa: E402
from baselines.evaluation.episode import run_episode  # noqa: E402
from conftest import ditch_cars  # noqa: E402
from baselines.policies.learned import PPOPolicy, make_ppo_policy  # noqa: E402
from baselines.policies import VoronoiPolicy  # noqa: E402
from baselines.policies.scripted import residual_actions  # noqa: E402
from baselines.training.sb3_vec_env import VoroflockVecEnv, make_vec_env  # noqa: E402
from baselines.cli import main as cli  # noqa: E402
from baselines.training.sb3 import TrainConfig, load_config, train  # noqa: E402
from voroflock_env.errors import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "train" / "ppo_smoke.yaml"
SMALL = {"procedural": {"size": 10.0, "obstacles": 2}, "vehicles": {"count": 3}}


def small_vec(copies=2, max_steps=30, **kw):
    return make_vec_env("random", copies=copies, overrides={**SMALL, "episode": {"max_steps": max_steps}}, **kw)


def gathered_at_once():
    """Two integrator vehicles already inside the goal region: the first step terminates."""
    return {
        "name": "at-goal",
        "map": {"bounds": [0, 0, 10, 10], "goal": [5.0, 5.0], "obstacles": []},
        "vehicles": {"count": 2, "radius": 0.1, "start": {"positions": [[4.5, 5.0], [5.5, 5.0]]}},
        "controller": {"d": 1.0, "R": 3.0, "k": 1.0, "u_max": 0.3},
        "dynamics": {"model": "integrator"},
        "episode": {"max_steps": 50, "goal_radius": 2.0},
    }


# ============================================================================ adapter


def test_spaces_and_reset():
    v = small_vec(copies=2)
    env = voroflock_env.parallel_env("random", **SMALL)
    assert v.num_envs == 2 * 3 and v.copies == 2 and v.vehicles == 3
    assert v.observation_space == env.observation_space("vehicle_0")
    assert v.observation_space.dtype == np.float32
    assert v.action_space.shape == (2,) and np.all(v.action_space.low == -1) and np.all(v.action_space.high == 1)
    v.seed(0)
    obs = v.reset()
    assert obs.shape == (6, v.observation_space.shape[0]) and obs.dtype == np.float32
    assert all(v.observation_space.contains(o) for o in obs)
    assert len(v.reset_infos) == 6
    v.close()


def test_step_shapes_and_rewards_per_vehicle():
    v = small_vec(copies=2)
    v.seed(1)
    v.reset()
    rng = np.random.default_rng(0)
    obs, rew, dones, infos = v.step(rng.uniform(-1, 1, (v.num_envs, 2)).astype(np.float32))
    assert obs.shape == (6, v.observation_space.shape[0]) and obs.dtype == np.float32
    assert rew.shape == (6,) and rew.dtype == np.float32 and np.all(np.isfinite(rew))
    assert dones.shape == (6,) and dones.dtype == bool and not dones.any()
    assert len(infos) == 6 and all("reward_goal" in i for i in infos)
    assert all(v.observation_space.contains(o) for o in obs)
    v.close()


def test_truncation_terminal_observation_and_auto_reset():
    v = small_vec(copies=2, max_steps=5)
    v.seed(3)
    v.reset()
    zero = np.zeros((v.num_envs, 2), dtype=np.float32)
    for k in range(4):
        obs, rew, dones, infos = v.step(zero + 0.5)
        assert not dones.any()
        assert v.get_attr("step_count") == [k + 1] * 6
    obs, rew, dones, infos = v.step(zero + 0.5)
    assert dones.all()
    for i, info in enumerate(infos):
        term = info["terminal_observation"]
        assert term.shape == v.observation_space.shape and term.dtype == np.float32
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == 5 and np.isfinite(info["episode"]["r"])
        assert v.observation_space.contains(obs[i])
        assert not np.array_equal(term, obs[i])  # the returned observation is the new episode's
    assert v.get_attr("step_count") == [0] * 6  # auto-reset
    obs2, _, dones2, _ = v.step(zero)
    assert not dones2.any()
    v.close()


def test_termination_is_not_a_truncation():
    v = VoroflockVecEnv([voroflock_env.parallel_env(gathered_at_once())])
    v.seed(0)
    v.reset()
    _, _, dones, infos = v.step(np.zeros((2, 2), dtype=np.float32))
    assert dones.all()
    assert all(i["TimeLimit.truncated"] is False and "terminal_observation" in i for i in infos)
    assert all(i["reward_goal"] == 1.0 for i in infos)
    v.close()


def _rollout(v, steps, seed=0):
    rng = np.random.default_rng(seed)
    out = [v.reset()]
    dones = []
    for _ in range(steps):
        obs, rew, d, infos = v.step(rng.uniform(-1, 1, (v.num_envs, 2)).astype(np.float32))
        out.append((obs, rew))
        dones.append(d)
    return out, np.array(dones)


def test_seeding_is_deterministic_and_auto_resets_continue_the_generator():
    runs = []
    for _ in range(2):
        v = small_vec(copies=2, max_steps=6)
        assert v.seed(11) == [11, 11, 11, 12, 12, 12]
        runs.append(_rollout(v, 14))
        v.close()
    (a, da), (b, db) = runs
    assert np.array_equal(a[0], b[0])
    for (oa, ra), (ob, rb) in zip(a[1:], b[1:]):
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
    assert np.array_equal(da, db) and da[5].all() and da[11].all()
    # episode starts: the second and third are new episodes (the copy's generator goes on)
    starts = [a[0], a[6][0], a[12][0]]
    assert not np.array_equal(starts[0], starts[1]) and not np.array_equal(starts[1], starts[2])
    # another seed, another stream
    v = small_vec(copies=2, max_steps=6)
    v.seed(12)
    other = v.reset()
    v.close()
    assert not np.array_equal(other, a[0])
    assert np.array_equal(other[:3], a[0][3:])  # copy 0 with seed 12 == copy 1 with seed 11


def test_copy_c_resets_with_seed_s_plus_c():
    v = small_vec(copies=2)
    v.seed(40)
    obs = v.reset()
    env = voroflock_env.parallel_env("random", **{**SMALL, "episode": {"max_steps": 30}})
    ref, _ = env.reset(seed=41)
    assert np.array_equal(obs[3:], np.stack([ref[a] for a in env.possible_agents]))
    v.close()


def test_black_death_for_a_crashed_car():
    v = VoroflockVecEnv([voroflock_env.parallel_env(ditch_cars(max_steps=120))])
    v.seed(0)
    v.reset()
    full = np.array([[1.0, 0.0], [1.0, 0.0]], dtype=np.float32)
    crash_step = None
    for k in range(120):
        obs, rew, dones, infos = v.step(full)
        if dones[0]:
            crash_step = k
            break
    assert crash_step is not None, "vehicle_0 should crash into the ditch"
    assert infos[0]["crashed"] and infos[0]["TimeLimit.truncated"] is False
    assert np.any(infos[0]["terminal_observation"] != 0) and np.all(obs[0] == 0)
    crashed_at = v.copy_envs[0].unwrapped.positions[0]
    after = 0
    while True:
        obs, rew, dones, infos = v.step(full * 5)  # the dead car's actions are ignored
        if dones[1]:
            break
        assert not dones[0] and rew[0] == 0.0 and np.all(obs[0] == 0) and infos[0] == {}
        assert np.array_equal(v.copy_envs[0].unwrapped.positions[0], crashed_at)
        after += 1
    assert after > 0
    # the copy reset: the survivor ends its episode, the dead car's afterlife ends as a termination
    assert dones.all()
    assert infos[0]["TimeLimit.truncated"] is False and "episode" not in infos[0]
    assert np.all(infos[0]["terminal_observation"] == 0)
    assert "episode" in infos[1]
    assert np.any(obs[0] != 0) and v.get_attr("step_count") == [0, 0]  # both alive again
    v.close()


def test_filter_mode_penalises_the_correction():
    rewards, corrections = [], []
    for penalty in (0.0, 2.0):
        v = small_vec(copies=1, mode="filter", filter_penalty=penalty)
        v.seed(5)
        v.reset()
        rng = np.random.default_rng(2)
        r_all, c_all = [], []
        for _ in range(6):
            _, rew, _, infos = v.step(rng.uniform(-1, 1, (v.num_envs, 2)).astype(np.float32))
            assert all("filter_changed" in i and "filter_correction" in i for i in infos)
            r_all.append(rew)
            c_all.append([i["filter_correction"] for i in infos])
        assert v.env_is_wrapped(voroflock_env.SafetyFilter) == [True] * 3
        v.close()
        rewards.append(np.array(r_all))
        corrections.append(np.array(c_all))
    assert np.array_equal(corrections[0], corrections[1]) and corrections[0].max() > 0
    u_max = 0.3
    assert np.allclose(rewards[0] - rewards[1], 2.0 * corrections[0] / u_max, atol=1e-5)


def test_residual_mode_with_zero_action_is_the_voronoi_policy():
    overrides = {**SMALL, "episode": {"max_steps": 30}}
    v = make_vec_env("random", copies=1, overrides=overrides, mode="residual")
    v.seed(8)
    v.reset()
    env = voroflock_env.parallel_env("random", **overrides)
    obs, _ = env.reset(seed=8)
    pol = VoronoiPolicy("paper")
    pol.reset(env, seed=8)
    for _ in range(4):
        vobs, _, _, _ = v.step(np.zeros((3, 2), dtype=np.float32))
        obs, *_ = env.step(pol.predict(obs))
        assert np.array_equal(v.copy_envs[0].unwrapped.positions, env.positions)
        assert np.array_equal(vobs, np.stack([obs[a] for a in env.possible_agents]))
    v.close()


@pytest.mark.parametrize("scenario", ["random", "car-random"])
def test_residual_on_the_car_aware_step_with_zero_action_is_voronoi_car(scenario):
    """``residual_base="voronoi:car"``: a zero residual drives the copy exactly as the
    ``voronoi:car`` policy (on cars, the car-aware step; on integrators, the Voronoi step)."""
    overrides = {**SMALL, "episode": {"max_steps": 30}}
    v = make_vec_env(scenario, copies=1, overrides=overrides, mode="residual", residual_base="voronoi:car")
    v.seed(5)
    v.reset()
    assert v.copy_envs[0].voronoi.name == "voronoi:car"
    env = voroflock_env.parallel_env(scenario, **overrides)
    obs, _ = env.reset(seed=5)
    pol = VoronoiPolicy("car")
    pol.reset(env, seed=5)
    ref = VoronoiPolicy("paper")
    ref.reset(env, seed=5)
    moved = False
    for _ in range(3):
        paper = ref.predict(obs)
        act = pol.predict(obs)
        moved |= any(not np.array_equal(paper[a], act[a]) for a in act)
        v.step(np.zeros((3, 2), dtype=np.float32))
        obs, *_ = env.step(act)
        assert np.array_equal(v.copy_envs[0].unwrapped.positions, env.positions)
    # on cars the car-aware targets differ from the paper's somewhere; on integrators never
    assert moved == (scenario == "car-random")
    v.close()


CAR_SMALL = {"procedural": {"size": 14.0, "obstacles": 2}, "vehicles": {"count": 4}, "episode": {"max_steps": 30}}


def _zero_residual_drives_as_voronoi_car_yield(seed, **vec_kw):
    """A one-copy residual VecEnv on ``voronoi:car-yield`` (``vec_kw``: mode, filter, guard), given
    zero residuals for 3 steps beside a ParallelEnv driven by that policy: the same positions
    after every step.  Returns the VecEnv (the caller closes it)."""
    env = voroflock_env.parallel_env("car-random", **CAR_SMALL)
    obs, _ = env.reset(seed=seed)
    pol = VoronoiPolicy("car-yield")
    pol.reset(env, seed=seed)
    v = make_vec_env("car-random", copies=1, overrides=CAR_SMALL, residual_base="voronoi:car-yield", **vec_kw)
    v.seed(seed)
    v.reset()
    for _ in range(3):
        v.step(np.zeros((4, 2), dtype=np.float32))
        obs, *_ = env.step(pol.predict(obs))
        assert np.array_equal(v.copy_envs[0].unwrapped.positions, env.positions)
    return v


def test_filtered_residual_is_the_sum_through_the_reachable_filter():
    """``residual+filter`` (``residual_filtered: true``): the executed waypoint is the filter's
    projection of base + residual.  A zero residual on ``voronoi:car-yield`` drives the copy as
    that policy does (its targets are reachable: the filter keeps them); a large one is
    projected to reachable points (no car brakes), and the reward pays the penalty on the
    correction."""
    v = _zero_residual_drives_as_voronoi_car_yield(4, mode="residual+filter", filter_mode="safe+reachable",
                                                   filter_penalty=0.0)
    assert v.env_is_wrapped(voroflock_env.SafetyFilter) == [True] * 4
    v.close()
    rewards, corrections = [], []
    for penalty in (0.0, 3.0):
        v = make_vec_env("car-random", copies=1, overrides=CAR_SMALL, mode="residual+filter",
                         residual_base="voronoi:car-yield", filter_mode="safe+reachable", filter_penalty=penalty)
        v.seed(6)
        v.reset()
        rng = np.random.default_rng(1)
        r_all, c_all = [], []
        for _ in range(3):
            _, rew, _, infos = v.step(rng.uniform(-1, 1, (4, 2)).astype(np.float32))
            assert all("braked" in i for i in infos) and not any(i["braked"] for i in infos)
            r_all.append(rew)
            c_all.append([i["filter_correction"] for i in infos])
        v.close()
        rewards.append(np.array(r_all))
        corrections.append(np.array(c_all))
    assert np.array_equal(corrections[0], corrections[1]) and corrections[0].max() > 0
    u_max = voroflock_env.parallel_env("car-random", **CAR_SMALL).controller_params.u_max
    assert np.allclose(rewards[0] - rewards[1], 3.0 * corrections[0] / u_max, atol=1e-5)


def test_guarded_residual_with_zero_action_is_its_base_and_never_brakes():
    """``residual_guard``: a zero residual on ``voronoi:car-yield`` drives as that policy (its
    targets descend and are reachable, or it yields/stands: then the base is taken anyway);
    random residuals are executed only where they descend and the car reaches them, so no car
    brakes and f falls at every kept move."""
    _zero_residual_drives_as_voronoi_car_yield(3, mode="residual", residual_guard=True).close()
    v = make_vec_env("car-random", copies=1, overrides=CAR_SMALL, mode="residual",
                     residual_base="voronoi:car-yield", residual_guard=True)
    v.seed(5)
    v.reset()
    rng = np.random.default_rng(5)
    for _ in range(4):
        _, _, _, infos = v.step(rng.uniform(-1, 1, (4, 2)).astype(np.float32))
        assert not any(i["braked"] or i["left_safe_set"] for i in infos)
    sim = v.copy_envs[0].unwrapped._cars.sim
    assert not sim.crashed.any() and sim.contacts_total == 0
    v.close()


def test_vec_env_methods_and_render():
    v = make_vec_env("random", copies=2, overrides=SMALL, render_mode="rgb_array")
    v.seed(0)
    v.reset()
    assert v.get_attr("render_mode") == ["rgb_array"] * 6
    assert v.get_attr("step_count", indices=[0, 5]) == [0, 0]
    v.set_attr("render_overlays", ("links",), indices=[4])
    assert v.get_attr("render_overlays") == [()] * 3 + [("links",)] * 3
    assert v.env_method("observation_space", "vehicle_0", indices=0)[0] == v.observation_space
    assert v.env_is_wrapped(voroflock_env.SafetyFilter) == [False] * 6
    frame = v.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    v.close()


def test_subprocess_copies_match_in_process_copies():
    a = small_vec(copies=2)
    b = small_vec(copies=2, subprocess=True)
    try:
        for v in (a, b):
            v.seed(21)
        ra, _ = _rollout(a, 5)
        rb, _ = _rollout(b, 5)
        assert np.array_equal(ra[0], rb[0])
        for (oa, wa), (ob, wb) in zip(ra[1:], rb[1:]):
            assert np.array_equal(oa, ob) and np.array_equal(wa, wb)
        assert b.get_attr("step_count") == [5] * 6
    finally:
        a.close()
        b.close()


def test_bad_mode_is_a_config_error():
    with pytest.raises(ConfigError, match="mode"):
        small_vec(mode="shield")


# ============================================================================ training


def test_config_rejects_unknown_keys(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("scenario: random\ntotal_timestep: 10\nlearning_rate: 0.1\n")
    with pytest.raises(ConfigError, match="learning_rate, total_timestep"):
        load_config(p)
    p.write_text("ppo: {n_step: 128}\n")
    with pytest.raises(ConfigError, match="ppo: unknown key.*n_step"):
        load_config(p)
    p.write_text("mode: shield\n")
    with pytest.raises(ConfigError, match="mode"):
        load_config(p)
    p.write_text("mode: residual\nresidual_base: olfati-saber\n")
    with pytest.raises(ConfigError, match="residual_base: expected one of voronoi:paper, voronoi:progress"):
        load_config(p)
    for held_out in ("heldout-gaps", "car-heldout-trap"):  # evaluation maps are not training maps
        p.write_text(f"scenario: {held_out}\n")
        with pytest.raises(ConfigError, match="scenario: .*evaluation only"):
            load_config(p)
    p.write_text("mode: filter\nresidual_filtered: true\n")
    with pytest.raises(ConfigError, match="residual_filtered: expected false unless mode is residual"):
        load_config(p)
    p.write_text("mode: residual\nfilter_mode: shield\n")
    with pytest.raises(ConfigError, match="filter_mode: expected one of safe, safe\\+progress, safe\\+reachable"):
        load_config(p)
    p.write_text("mode: residual\nresidual_filtered: true\nfilter_mode: safe+reachable\n")
    cfg = load_config(p)
    assert cfg.env_mode == "residual+filter" and cfg.eval_filter
    p.write_text("scenario: families\n")
    assert load_config(p).scenario == "families"
    p.write_text("seed: 999999\ncopies: 2\n")
    with pytest.raises(ConfigError, match="seed"):
        load_config(p)
    assert cli(["train", str(p)]) == 2
    assert cli(["train", str(tmp_path / "missing.yaml")]) == 2


def test_smoke_training_saves_a_model_that_acts(tmp_path):
    cfg = load_config(SMOKE)
    out = train(cfg, tmp_path / "run")
    for name in ("config.yaml", "model.zip", "progress.csv", "learning_curve.png", "train_summary.json"):
        assert (out / name).is_file(), name
    assert (out / "checkpoints" / "model_2048.zip").is_file()
    assert any(out.glob("events.out.tfevents.*"))
    s = json.loads((out / "train_summary.json").read_text())
    assert s["timesteps"] >= cfg.total_timesteps and s["agent_transitions_per_s"] > 0
    assert [h["timesteps"] for h in s["eval_history"]][-1] == s["timesteps"]
    header = (out / "progress.csv").read_text().splitlines()[0]
    assert "eval/success" in header and "eval/return_mean" in header

    env = voroflock_env.parallel_env(cfg.scenario, **cfg.overrides)
    policy = PPOPolicy(out)
    res = run_episode(env, policy, seed=2_000_000, max_steps=10)
    assert res.steps == 10
    actions = policy.predict(env.reset(seed=1)[0])
    assert set(actions) == set(env.possible_agents)
    assert all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in actions.values())
    # registry factory and filter option
    assert isinstance(make_ppo_policy(seed=0, arg=str(out / "model.zip")), PPOPolicy)
    assert isinstance(make_ppo_policy(seed=0, arg=str(out)), PPOPolicy)
    res = run_episode(voroflock_env.parallel_env(cfg.scenario, **cfg.overrides), PPOPolicy(out, use_filter=True),
                      seed=2_000_001, max_steps=10)
    assert res.metrics(env)["collisions"] == 0
    # observation size mismatch is a clear error
    with pytest.raises(ConfigError, match="observation size"):
        PPOPolicy(out).reset(voroflock_env.parallel_env("random", observation={"rays": 8}))


def test_training_is_deterministic_given_the_seed(tmp_path):
    import torch

    cfg = TrainConfig(scenario="random", overrides={**SMALL, "episode": {"max_steps": 40}}, copies=1,
                      total_timesteps=1536, eval_episodes=0, seed=3,
                      ppo={"n_steps": 128, "batch_size": 128, "n_epochs": 2, "policy_kwargs": {"net_arch": [16]}})
    params = []
    for k in range(2):
        out = train(cfg, tmp_path / f"run{k}")
        params.append(PPOPolicy(out).model.policy.state_dict())
    assert params[0].keys() == params[1].keys()
    assert all(torch.equal(params[0][k], params[1][k]) for k in params[0])


def test_residual_and_filter_modes_train_and_bc_warm_start(tmp_path):
    base = dict(scenario="random", overrides={**SMALL, "episode": {"max_steps": 20}}, copies=1,
                total_timesteps=256, eval_episodes=1, eval_max_steps=5,
                ppo={"n_steps": 64, "batch_size": 64, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}})
    out = train(TrainConfig(mode="residual", **base), tmp_path / "res")
    pol = PPOPolicy(out)
    assert pol.residual and pol.residual_base == "voronoi:paper" and pol._voronoi.name == "voronoi:paper"
    # the residual's base is saved with the model and read back when it acts
    out = train(TrainConfig(mode="residual", residual_base="voronoi:car", **base), tmp_path / "res-car")
    pol = PPOPolicy(out)
    assert pol.residual_base == "voronoi:car" and pol._voronoi.options.car_aware
    with pytest.warns(DeprecationWarning, match="'voronoi' is deprecated: write 'voronoi:paper'"):
        assert PPOPolicy(out, residual_base="voronoi").residual_base == "voronoi:paper"
    with pytest.raises(ConfigError, match="residual_base"):
        PPOPolicy(out, residual_base="greedy")
    # the guard too (per-copy envs only); it acts as residual_actions(guard=True) says
    with pytest.raises(ConfigError, match="residual_guard"):
        train(TrainConfig(mode="residual", residual_guard=True, **base), tmp_path / "guard-vector")
    out = train(TrainConfig(mode="residual", residual_guard=True, vector_env=False, **base), tmp_path / "guard")
    pol = PPOPolicy(out)
    assert pol.residual_guard and not PPOPolicy(out, residual_guard=False).residual_guard
    genv = voroflock_env.parallel_env("random", **base["overrides"])
    gobs, _ = genv.reset(seed=1)
    pol.reset(genv, seed=1)
    ref = VoronoiPolicy("paper")
    ref.reset(genv, seed=1)
    got = pol.predict(gobs)
    agents = list(gobs)
    net = np.clip(pol._forward(np.stack([gobs[a] for a in agents])), -1, 1)
    want = residual_actions(genv, net, np.stack([ref.predict(gobs)[a] for a in agents]), agents, guard=True)
    assert np.array_equal(np.stack([got[a] for a in agents]), want)
    # demos for behaviour cloning (the `voroflock demos` keys used): Voronoi actions, env layout
    env = voroflock_env.parallel_env("random", **base["overrides"])
    obs, _ = env.reset(seed=0)
    voronoi = VoronoiPolicy("paper")
    voronoi.reset(env, seed=0)
    rows, acts = [], []
    while env.agents:
        a = voronoi.predict(obs)
        rows.extend(obs[k] for k in obs)
        acts.extend(a[k] for k in obs)
        obs, *_ = env.step(a)
    path = tmp_path / "demos.npz"
    np.savez(path, observations=np.asarray(rows, np.float32), actions=np.asarray(acts, np.float32))
    out = train(TrainConfig(mode="filter", bc_demos=str(path), bc_epochs=3, **base), tmp_path / "flt")
    s = json.loads((out / "train_summary.json").read_text())
    mse = s["behaviour_cloning"]["mse"]
    assert len(mse) == 3 and mse[-1] < mse[0]
    assert not PPOPolicy(out).residual


def test_make_ppo_policy_without_a_shipped_model_says_how_to_train(monkeypatch, tmp_path):
    shipped = {k: (tmp_path / "models" / k / "model.zip", cmd) for k, (_, cmd) in learned.SHIPPED_PPO.items()}
    monkeypatch.setattr(learned, "SHIPPED_PPO", shipped)
    with pytest.raises(ConfigError, match="voroflock train configs/train/ppo_families.yaml"):
        make_ppo_policy(arg="integrator")
    with pytest.raises(ConfigError, match="voroflock train configs/train/ppo_families.yaml"):
        make_ppo_policy().reset(voroflock_env.parallel_env("random"))  # bare ppo: chosen by the env
    with pytest.raises(ConfigError, match="no such file"):
        make_ppo_policy(arg=str(tmp_path / "nothing.zip"))
    with pytest.raises(ConfigError, match="voroflock train configs/train/ppo_car.yaml"):
        make_ppo_policy(arg="car")


def test_keep_best_ships_the_best_evaluation_and_eval_with_filter(tmp_path):
    """``keep_best``: model.zip is the model of the best evaluation (success, then return), the
    last one is final_model.zip; ``eval_with_filter`` overrides the mode's choice of filtered
    evaluations (either way)."""
    from stable_baselines3 import PPO

    base = dict(scenario="random", overrides={**SMALL, "episode": {"max_steps": 40}}, copies=1,
                total_timesteps=960, eval_every=192, checkpoint_every=192, eval_episodes=2, eval_max_steps=12,
                ppo={"n_steps": 64, "batch_size": 64, "n_epochs": 2, "learning_rate": 3e-3,
                     "policy_kwargs": {"net_arch": [16], "log_std_init": 0.0}})
    out = train(TrainConfig(mode="none", keep_best=True, eval_with_filter=True, **base), tmp_path / "best")
    s = json.loads((out / "train_summary.json").read_text())
    hist = s["eval_history"]
    assert len(hist) >= 4
    key = [(h["success"], h["return_mean"]) for h in hist]
    best = hist[key.index(max(key))]
    assert s["best_eval"] == best
    saved = "final_model.zip" if best["timesteps"] == s["timesteps"] else f"checkpoints/model_{best['timesteps']}.zip"
    a, b = PPO.load(str(out / "model.zip")).policy.state_dict(), PPO.load(str(out / saved)).policy.state_dict()
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert (out / "final_model.zip").is_file()
    # without keep_best: model.zip is the last model, no final_model.zip; filter_eval unfiltered
    out = train(TrainConfig(mode="filter_eval", eval_with_filter=False, **base), tmp_path / "last")
    s = json.loads((out / "train_summary.json").read_text())
    assert s["best_eval"] is None and not (out / "final_model.zip").exists()
    from baselines.training.run import eval_envs

    layout = voroflock_env.parallel_env("random", **base["overrides"]).layout
    for mode, flag, filtered in (("none", True, True), ("filter_eval", False, False), ("filter_eval", None, True),
                                 ("residual", None, False), ("residual", True, True)):
        (_, env), = eval_envs(TrainConfig(mode=mode, eval_with_filter=flag, **base), layout)
        assert isinstance(env, voroflock_env.SafetyFilter) == filtered, (mode, flag)
    with pytest.raises(ConfigError, match="keep_best: expected false without periodic evaluations"):
        TrainConfig.from_dict({"keep_best": True, "eval_every": 0})
    with pytest.raises(ConfigError, match="keep_best: expected true or false"):
        TrainConfig.from_dict({"keep_best": "yes"})
    with pytest.raises(ConfigError, match="eval_with_filter: expected true, false or null"):
        TrainConfig.from_dict({"eval_with_filter": "yes"})


@pytest.mark.parametrize("mode, scenario", [("residual", "families"), ("filter_eval", "random")])
def test_vector_evaluation_is_the_per_env_evaluation(mode, scenario):
    """Training-time evaluation in one vector env (all episodes stepped together, finished
    copies no longer computed) gives the metrics of one ParallelEnv at a time, exactly: episodes
    of different lengths, a procedural map per episode, with and without the filter."""
    import torch
    from stable_baselines3 import PPO

    from baselines.training.run import eval_envs, evaluate_policy
    from voroflock_env.vector import VectorEnv

    torch.set_num_threads(1)
    over = {"vehicles": {"count": 4}, "procedural": {"size": 14.0}} if scenario == "families" else SMALL
    cfg = TrainConfig(scenario=scenario, overrides=over, mode=mode, eval_episodes=4, eval_max_steps=70)
    venv = make_vec_env(scenario, copies=1, overrides=over, mode=cfg.env_mode)
    model = PPO("MlpPolicy", venv, seed=5, device="cpu",
                policy_kwargs={"net_arch": [16], "log_std_init": 0.0})
    layout = voroflock_env.parallel_env(scenario, **over).layout
    policy = PPOPolicy(model, residual=mode == "residual")
    vec = eval_envs(cfg, layout, vector=True)
    assert isinstance(vec[0][1], VectorEnv) and (vec[0][1].filter == "safe") == (mode == "filter_eval")
    got = evaluate_policy(policy, cfg, vec)
    want = evaluate_policy(policy, cfg, eval_envs(cfg, layout, vector=False))
    assert got == want
    steps = got["steps"]
    assert 0 < steps <= 70


def test_background_evaluation_is_the_in_line_evaluation(tmp_path):
    """``eval_in_background``: the evaluations run in a worker process on policy snapshots; the
    history, the best evaluation and model.zip's weights are those of in-line evaluation."""
    from stable_baselines3 import PPO

    base = dict(scenario="random", overrides={**SMALL, "episode": {"max_steps": 40}}, copies=2,
                total_timesteps=1152, eval_every=384, eval_episodes=2, eval_max_steps=20, keep_best=True,
                mode="residual", ppo={"n_steps": 64, "batch_size": 64, "n_epochs": 2, "learning_rate": 3e-3,
                                      "policy_kwargs": {"net_arch": [16], "log_std_init": 0.0}})
    runs = {}
    for flag in (False, True):
        out = train(TrainConfig(eval_in_background=flag, **base), tmp_path / f"bg{flag}")
        s = json.loads((out / "train_summary.json").read_text())
        runs[flag] = (s, PPO.load(str(out / "model.zip")).policy.state_dict())
        assert s["eval_in_background"] is flag
    (s0, w0), (s1, w1) = runs[False], runs[True]
    assert len(s0["eval_history"]) == 3 and s1["eval_history"] == s0["eval_history"]
    assert s1["best_eval"] == s0["best_eval"]
    assert all(np.array_equal(w0[k].numpy(), w1[k].numpy()) for k in w0)
    assert s1["eval_worker_time_s"] > 0
    with pytest.raises(ConfigError, match="eval_in_background: expected true or false"):
        TrainConfig.from_dict({"eval_in_background": 1})


def test_vector_workers_train_the_one_process_model(tmp_path):
    """``vector_workers: 2``: the copies step in two worker processes; the same history and
    model.zip weights as one process; refused where there is no vector env to split."""
    from stable_baselines3 import PPO

    base = dict(scenario="random", overrides={**SMALL, "episode": {"max_steps": 30}}, copies=3,
                total_timesteps=1152, eval_every=576, eval_episodes=1, eval_max_steps=10, mode="residual",
                ppo={"n_steps": 64, "batch_size": 96, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}})
    runs = []
    for workers in (1, 2):
        out = train(TrainConfig(vector_workers=workers, **base), tmp_path / f"w{workers}")
        s = json.loads((out / "train_summary.json").read_text())
        assert s["vector_workers"] == workers and s["vector_env"] is True
        runs.append((s["eval_history"], PPO.load(str(out / "model.zip")).policy.state_dict()))
    (h1, w1), (h2, w2) = runs
    assert len(h1) == 2 and h2 == h1
    assert all(np.array_equal(w1[k].numpy(), w2[k].numpy()) for k in w1)

    for bad, match in (({"vector_workers": 0}, "vector_workers: expected an integer >= 1"),
                       ({"vector_workers": 4, "copies": 3}, "vector_workers: expected at most copies = 3"),
                       ({"vector_workers": 2, "copies": 2, "vector_env": False}, "vector_workers: expected 1 unless"),
                       ({"vector_workers": 2, "copies": 2, "vector_env": None, "subprocess": True},
                        "vector_workers: expected 1 unless")):
        with pytest.raises(ConfigError, match=match):
            TrainConfig.from_dict(bad)
    with pytest.raises(ConfigError, match="vector_workers: 2, but 'paper-fig6' steps per copy"):
        train(TrainConfig(scenario="paper-fig6", copies=2, vector_workers=2, total_timesteps=64), tmp_path / "car")
