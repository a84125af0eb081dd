"""The env at its boundary, tried as a hostile user and as the RL libraries would: action
validation (parallel and AEC, with and without the filter), out-of-order calls, flat infos with
the same keys at reset and at every step, ``state()``, and pickling."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, state_test

import voroflock_env
from voroflock_env import SafetyFilter
from voroflock_env.actions import ActionError, clip_to_unit_disc
from voroflock_env.environment import CAR_INFO_KEYS, INFO_KEYS, WAYPOINT_INFO_KEYS
from voroflock_env.errors import EnvStateError

SMALL = {"procedural": {"size": 10.0, "obstacles": 2}, "vehicles": {"count": 4}, "episode": {"max_steps": 30}}


def small(**extra):
    return voroflock_env.parallel_env("random", **SMALL, **extra)


def zeros(env):
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


# ------------------------------------------------------------------------------ actions


@pytest.mark.parametrize("wrap", [lambda e: e, lambda e: SafetyFilter(e)], ids=["env", "filter"])
@pytest.mark.parametrize("bad, match", [
    (np.array([np.nan, 0.0]), "vehicle_1.*finite"),
    (np.array([np.inf, 0.0]), "vehicle_1.*finite"),
    (np.array([0.0, -np.inf], dtype=np.float32), "vehicle_1.*finite"),
    (np.array([1, 0]), "vehicle_1.*dtype int64"),
    (np.array([True, False]), "vehicle_1.*dtype bool"),
    (np.array([1 + 1j, 0]), "vehicle_1.*dtype complex"),
    (["a", "b"], "vehicle_1.*dtype <U1"),
    (np.zeros(3), "vehicle_1.*shape"),
    (object(), "vehicle_1"),
])
def test_bad_actions_raise_naming_the_agent(wrap, bad, match):
    env = wrap(small())
    env.reset(seed=0)
    acts = zeros(env)
    acts["vehicle_1"] = bad
    with pytest.raises(ActionError, match=match):
        env.step(acts)


@pytest.mark.parametrize("wrap", [lambda e: e, lambda e: SafetyFilter(e)], ids=["env", "filter"])
def test_unknown_and_missing_agents_raise(wrap):
    env = wrap(small())
    env.reset(seed=0)
    for key in ("vehicle_999", "Vehicle_0", 0):
        acts = zeros(env)
        acts[key] = np.zeros(2)
        with pytest.raises(ActionError, match="unknown agent"):
            env.step(acts)
    acts = zeros(env)
    del acts["vehicle_2"]
    with pytest.raises(ActionError, match="no action for live agent.*vehicle_2"):
        env.step(acts)
    acts = zeros(env)
    acts["vehicle_3"] = None
    with pytest.raises(ActionError, match="vehicle_3"):
        env.step(acts)
    with pytest.raises(ActionError, match="dict"):
        env.step([np.zeros(2)] * 4)
    env.step(zeros(env))  # the env is still usable after a refused step


def test_huge_finite_actions_clip_exactly_to_the_unit_disc():
    for v in ([1e30, 1e30], [1e154, 1e154], [1e300, -1e300], [-1e308, 0.0], [3.0, 4.0]):
        c = clip_to_unit_disc(np.array(v))
        assert np.linalg.norm(c) == pytest.approx(1.0, abs=1e-15)
        assert np.allclose(c, np.array(v) / np.max(np.abs(v)) / np.linalg.norm(np.array(v) / np.max(np.abs(v))))
    inside = np.array([[0.3, -0.4], [0.0, 0.0], [1.0, 0.0]])
    assert np.array_equal(clip_to_unit_disc(inside), inside)  # bit for bit inside the disc
    env = small()
    env.reset(seed=0)
    p0 = env.unwrapped.positions
    u_max = env.unwrapped.controller_params.u_max
    acts = zeros(env)
    acts["vehicle_0"] = np.array([1e154, 1e154])
    env.step(acts)
    moved = np.linalg.norm(env.unwrapped.positions[0] - p0[0])
    assert moved == pytest.approx(u_max, rel=1e-9) or env.unwrapped.step_count == 1 and moved <= u_max


def test_out_of_order_calls_say_what_to_do():
    env = small()
    with pytest.raises(EnvStateError, match="before reset"):
        env.step({})
    env.reset(seed=0)
    env.close()
    with pytest.raises(EnvStateError, match="after close"):
        env.step(zeros(env))
    with pytest.raises(EnvStateError, match="after close"):
        env.reset(seed=0)


def test_aec_form_checks_actions_and_done_agents():
    aec = voroflock_env.env("random", **SMALL)
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    layers, e = 0, aec
    while hasattr(e, "env"):  # the order enforcer is applied once
        layers += isinstance(e, OrderEnforcingWrapper)
        e = e.env
    assert layers == 1
    aec.reset(seed=0)
    assert pickle.loads(pickle.dumps(aec)).agent_selection == aec.agent_selection  # the AEC form pickles
    with pytest.raises(ActionError, match=f"{aec.agent_selection}.*finite"):
        aec.step(np.array([np.nan, 0.0]))
    # run to the end of the episode, then give a done agent an action
    for agent in aec.agent_iter():
        _, _, term, trunc, _ = aec.last()
        if term or trunc:
            with pytest.raises(ActionError, match=f"{agent} is done"):
                aec.step(np.zeros(2))
            aec.step(None)
            break
        aec.step(np.zeros(2, dtype=np.float32))


# ------------------------------------------------------------------------------ infos and state


def _check_info_keys(infos, expected):
    for agent, info in infos.items():
        assert set(info) == set(expected), agent
        for key, kind in expected.items():
            assert type(info[key]) is kind, (key, type(info[key]))


@pytest.mark.parametrize("scenario, extra", [
    ("random", {}), ("paper-fig6", {"dynamics": {"action": "waypoint"}}), ("paper-fig6", {"dynamics": {"action": "actuator"}}),
])
@pytest.mark.parametrize("filtered", [False, True])
def test_infos_are_flat_with_the_same_keys_at_reset_and_every_step(scenario, extra, filtered):
    actuator = extra.get("dynamics", {}).get("action") == "actuator"
    if filtered and actuator:
        pytest.skip("the filter has no target to filter in actuator mode")
    env = voroflock_env.parallel_env(scenario, episode={"max_steps": 4}, **extra)
    expected = dict(INFO_KEYS)
    if scenario == "paper-fig6":
        expected.update(CAR_INFO_KEYS)
        if not actuator:
            expected.update(WAYPOINT_INFO_KEYS)
    if filtered:
        env = SafetyFilter(env)
        expected.update(filter_changed=bool, filter_correction=float)
    _, infos = env.reset(seed=0)
    _check_info_keys(infos, expected)
    rng = np.random.default_rng(0)
    while env.agents:
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        _check_info_keys(infos, expected)


@pytest.mark.parametrize("scenario", ["random", "paper-fig6"])
def test_state_is_the_whole_flock_in_its_space(scenario):
    env = voroflock_env.parallel_env(scenario, episode={"max_steps": 20})
    env.reset(seed=3)
    base = env.unwrapped
    n = len(base.possible_agents)
    per = sum(size for _, size in base.state_fields)
    assert env.state_space.shape == (2 + per * n,) and env.state_space.dtype == np.float32
    rng = np.random.default_rng(1)
    while env.agents:
        s = env.state()
        assert s.dtype == np.float32 and env.state_space.contains(s)
        blocks = s[2:].reshape(n, per)
        xmin, ymin, xmax, ymax = base.scenario.map.bounds
        pos = (blocks[:, :2] + 1) / 2 * [xmax - xmin, ymax - ymin] + [xmin, ymin]
        np.testing.assert_allclose(pos, base.positions, atol=1e-4 * max(xmax - xmin, ymax - ymin))
        env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})


def test_pettingzoo_state_and_api_tests_pass():
    state_test(voroflock_env.env("random", **SMALL), voroflock_env.parallel_env("random", **SMALL))
    parallel_api_test(small(), num_cycles=30)


def test_env_pickles_and_deep_copies_mid_episode():
    env = small()
    env.reset(seed=4)
    for _ in range(3):
        env.step(zeros(env))
    clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    rng = np.random.default_rng(0)
    for _ in range(5):
        acts = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        want = env.step(acts)
        for clone in clones:
            got = clone.step(acts)
            for a in want[0]:
                np.testing.assert_array_equal(got[0][a], want[0][a])
            assert got[1:] == want[1:]
            np.testing.assert_array_equal(clone.unwrapped.positions, env.unwrapped.positions)
