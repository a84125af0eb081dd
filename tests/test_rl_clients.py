"""Real RL clients on the env: TorchRL's PettingZooWrapper (integrators and cars), SuperSuit's
vector route into stable-baselines3 (integrators), PettingZoo's own state test lives in
test_env_interop.py.  Each needs the ``dev`` extra (torchrl, supersuit) and is skipped without it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import voroflock_env

# the slow tier (make test-fast skips it): training runs, Ray clusters, whole paper runs
pytestmark = pytest.mark.slow

SMALL = {"procedural": {"size": 10.0, "obstacles": 2}, "vehicles": {"count": 4}, "episode": {"max_steps": 20}}


@pytest.mark.parametrize("scenario, overrides", [("random", SMALL), ("paper-fig6", {"episode": {"max_steps": 15}})],
                         ids=["integrator", "car"])
def test_torchrl_pettingzoo_wrapper_specs_and_rollout(scenario, overrides):
    pytest.importorskip("torchrl", reason="needs the dev extra (torchrl)")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchRL warns that it is tested with an older PettingZoo
        env = PettingZooWrapper(voroflock_env.parallel_env(scenario, **overrides), return_state=True, use_mask=True,
                                categorical_actions=False, seed=0)
    check_env_specs(env)
    td = env.rollout(40, break_when_any_done=False)  # across an episode end (auto-reset)
    n = len(env.possible_agents)
    assert td["vehicle", "observation"].shape[:2] == (40, n)
    assert td["state"].shape[-1] == env._env.state_space.shape[0]
    info = td["next", "vehicle", "info"]
    assert info["collisions"].shape == (40, n) and info["reward_progress"].dtype.is_floating_point
    if scenario == "paper-fig6":  # the car keys, numeric (TorchRL stores every info as float32)
        assert {"manoeuvre", "braked", "crashed", "excursion"} <= set(info.keys())


def test_supersuit_vector_route_trains_with_sb3():
    ss = pytest.importorskip("supersuit", reason="needs the dev extra (supersuit)")
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(voroflock_env.parallel_env("random", **SMALL)), 2,
                                num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 2 * 4
    # SuperSuit's ConcatVecEnv has no seed(): SB3's seed= would fail there, so seed the reset instead
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=64, n_epochs=1, verbose=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256
    obs = vec.reset()
    assert obs.shape == (8, voroflock_env.parallel_env("random", **SMALL).layout.size) and np.isfinite(obs).all()
    vec.close()
