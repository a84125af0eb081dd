"""Olfati-Saber's flocking (Algorithm 3) as a baseline policy: lattice, travel, sanity, registry."""

from __future__ import annotations

import numpy as np
import pytest

import voroflock_env
from baselines.evaluation.episode import run_episode
from baselines.policies.olfati_saber import (
    OlfatiSaberPolicy,
    bump,
    phi_alpha,
    phi_beta,
    sigma_norm,
    sigma_norm_scalar,
)
from baselines.policies.registry import make_policy
from voroflock_env.metrics import connected_groups, nearest_neighbour_distances, travelling_window


class _Recorder:
    """Wraps a policy and keeps every action it returned."""

    def __init__(self, policy):
        self.policy = policy
        self.actions = []

    def reset(self, env, seed=None):
        self.policy.reset(env, seed)

    def predict(self, observations):
        out = self.policy.predict(observations)
        self.actions.append(np.array([out[a] for a in observations]))
        return out


def test_paper_functions():
    eps = 0.1
    z = np.array([[3.0, 4.0]])
    assert sigma_norm(z, eps)[0] == pytest.approx((np.sqrt(1 + eps * 25) - 1) / eps)
    assert bump(np.array([0.0, 0.1, 0.2, 0.6, 1.0, 1.5]), 0.2).tolist() == pytest.approx([1, 1, 1, 0.5, 0, 0])
    d_a, r_a = sigma_norm_scalar(7.0), sigma_norm_scalar(8.4)
    # φ_α vanishes at the lattice spacing, repels closer, attracts farther, is 0 beyond r
    assert phi_alpha(d_a, r_a, d_a) == pytest.approx(0.0, abs=1e-12)
    assert phi_alpha(0.5 * d_a, r_a, d_a) < 0 < phi_alpha(1.1 * d_a, r_a, d_a)
    assert phi_alpha(1.01 * r_a, r_a, d_a) == 0.0
    d_b = sigma_norm_scalar(4.2)
    assert phi_beta(0.5 * d_b, d_b) < 0 and phi_beta(1.01 * d_b, d_b) == 0.0


def test_open_field_keeps_lattice_and_travels():
    env = voroflock_env.parallel_env("paper-fig4")
    rec = _Recorder(OlfatiSaberPolicy())
    res = run_episode(env, rec, seed=0, max_steps=150)
    a = res.arrays()
    traj = a["positions"]
    params = env.controller_params
    d = params.d
    window = travelling_window(traj, env.goal, d)
    assert len(window) > 60
    # measured (seed 0): max over the window of |mean nn − d|/d = 0.015; threshold 5 %
    nn_err = [abs(np.mean(nearest_neighbour_distances(traj[k])) - d) / d for k in window]
    assert max(nn_err) < 0.05
    # one connected group for both link radii (measured: 1 at every step)
    assert all(connected_groups(traj[k], params.R) == 1 for k in range(len(traj)))
    assert all(connected_groups(traj[k], 1.2 * d) == 1 for k in window)
    assert int(a["collisions_vehicle"].sum() + a["collisions_obstacle"].sum()) == 0
    # it travels: mean f 74.3 m -> 14.5 m in 150 steps (measured)
    assert a["f"][-1].mean() < 0.4 * a["f"][0].mean()
    acts = np.concatenate(rec.actions)
    assert np.all(np.isfinite(acts)) and np.linalg.norm(acts, axis=1).max() <= 1.0 + 1e-12


@pytest.mark.parametrize("scenario", ["corridor", "forest"])
def test_obstacles_finite_actions_in_unit_disc(scenario):
    env = voroflock_env.parallel_env(scenario)
    rec = _Recorder(OlfatiSaberPolicy())
    res = run_episode(env, rec, seed=0, max_steps=120)
    acts = np.concatenate(rec.actions)
    assert acts.dtype == np.float64
    assert np.all(np.isfinite(acts))
    assert np.linalg.norm(acts, axis=1).max() <= 1.0 + 1e-12
    assert np.all(np.isfinite(res.arrays()["positions"]))
    f = res.arrays()["f"]
    assert f[-1].mean() < f[0].mean()  # it heads for the goal


def test_nav_gamma_option_runs():
    env = voroflock_env.parallel_env("u-trap")
    rec = _Recorder(OlfatiSaberPolicy(nav_gamma=True))
    res = run_episode(env, rec, seed=0, max_steps=40)
    acts = np.concatenate(rec.actions)
    assert np.all(np.isfinite(acts)) and np.linalg.norm(acts, axis=1).max() <= 1.0 + 1e-12
    assert res.arrays()["f"][-1].mean() < res.arrays()["f"][0].mean()


def test_predict_only_for_given_agents_and_reset_zeroes_velocity():
    env = voroflock_env.parallel_env("paper-fig4")
    obs, _ = env.reset(seed=0)
    pol = OlfatiSaberPolicy()
    pol.reset(env, seed=0)
    assert np.all(pol.p == 0)
    some = {a: obs[a] for a in list(obs)[:3]}
    out = pol.predict(some)
    assert set(out) == set(some)
    pol.reset(env, seed=0)
    assert np.all(pol.p == 0)


def test_registry():
    policy = make_policy("olfati-saber")
    assert isinstance(policy, OlfatiSaberPolicy)
    assert policy.name == "olfati-saber"
