"""Car worlds, fleets and car envs pickle and deep-copy at any point of an episode (after reset,
mid-episode, with cars in contact, after crashes), and a copy continues bit for bit like the
original for the same actions: positions, headings, speeds, crash flags, contact counts,
observations, rewards and infos."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from shapely.geometry import Polygon

import voroflock_env
from voroflock_env.dynamics.car import CarWorld
from voroflock_env.dynamics.car_params import CarParams


def assert_same(x, y, where="") -> None:
    """Exact equality of nested dicts / tuples / arrays / scalars (object arrays element-wise)."""
    if isinstance(x, dict):
        assert isinstance(y, dict) and x.keys() == y.keys(), where
        for k in x:
            assert_same(x[k], y[k], f"{where}/{k}")
    elif isinstance(x, (tuple, list)):
        assert type(x) is type(y) and len(x) == len(y), where
        for i, (a, b) in enumerate(zip(x, y)):
            assert_same(a, b, f"{where}[{i}]")
    elif isinstance(x, np.ndarray) and x.dtype == object:
        assert isinstance(y, np.ndarray) and x.shape == y.shape, where
        for a, b in zip(x.ravel(), y.ravel()):
            assert_same(a, b, where)
    elif isinstance(x, np.ndarray):
        np.testing.assert_array_equal(x, y, err_msg=where, strict=True)
    else:
        assert type(x) is type(y) and x == y, f"{where}: {x!r} != {y!r}"


def copies(obj):
    return {"deepcopy": copy.deepcopy(obj), "pickle": pickle.loads(pickle.dumps(obj))}


# --------------------------------------------------------------------------- CarWorld


def crowded_world(n=16, spacing=0.6, size=6.0):
    """Cars packed on a grid with random headings in a small walled map with a ditch: contacts
    between cars from the first steps, crashes into the walls and the ditch later."""
    side = int(np.ceil(np.sqrt(n)))
    g = (np.arange(side) - (side - 1) / 2) * spacing + size / 2
    pos = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)[:n]
    heads = np.random.default_rng(1).uniform(-np.pi, np.pi, n)
    ditch = Polygon([(0.5, 0.5), (1.5, 0.5), (1.0, 1.5)])
    return CarWorld(CarParams(), (0.0, 0.0, size, size), [ditch], pos, heads)


def world_state(w: CarWorld):
    return (
        w.positions,
        w.headings,
        w.velocities,
        w.speeds,
        w.yaw_rates,
        w.steering,
        w.crashed,
        w.crashed_step,
        w.contacts_per_car,
        w.contacts_per_car_step,
        w.contacts_total,
        w.time,
        w.physics_steps,
    )


def world_commands(n, steps, seed=0):
    rng = np.random.default_rng(seed)
    cmds = rng.uniform(-1, 1, (steps, 2, n))
    cmds[:, 0] = np.abs(cmds[:, 0])  # mostly forward: into each other and into the walls
    return cmds


def test_bare_space_pickles():
    """The diagnostic that used to fail: "cannot pickle '_cffi_backend._CDataBase' object"."""
    w = crowded_world()
    w.step(np.ones(w.n), np.zeros(w.n), 5)
    space = pickle.loads(pickle.dumps(w.space))
    assert len(space.bodies) == len(w.space.bodies) and len(space.shapes) == len(w.space.shapes)


def test_world_copy_right_after_construction_is_exact():
    """A world that has not stepped restores exactly: a copy runs like an untouched twin."""
    w, twin = crowded_world(), crowded_world()
    cmds = world_commands(w.n, 80)
    c = copies(w)
    for k in range(80):
        for x in (w, twin, *c.values()):
            x.step(cmds[k, 0], cmds[k, 1])
        ref = world_state(twin)
        for x in (w, *c.values()):
            assert_same(world_state(x), ref, f"step {k}")
    assert w.contacts_total > 0


@pytest.mark.parametrize("k", [1, 50, 170, 260])
def test_world_copies_continue_bit_for_bit(k):
    w = crowded_world()
    cmds = world_commands(w.n, k + 60)
    for i in range(k):
        w.step(cmds[i, 0], cmds[i, 1])
    if k >= 50:  # cars in contact right now (cached arbiters with accumulated impulses)
        assert w.contacts_total > 0 and len(w.space._get_arbiters()) > 0
    if k >= 170:
        assert w.crashed.any()  # crashed (kinematic) cars
    c = copies(w)
    for name, x in c.items():
        assert_same(world_state(x), world_state(w), name)
    for i in range(k, k + 60):
        for x in (w, *c.values()):
            x.step(cmds[i, 0], cmds[i, 1])
        for name, x in c.items():
            assert_same(world_state(x), world_state(w), f"{name}, step {i}")
    # Copying again after stepping rebases the original on its restored copy (see
    # CarWorld.__getstate__): from here on the new copies, and copies of copies, track it.
    c = copies(w)
    c["copy of copy"] = copy.deepcopy(c["pickle"])
    c["second copy at the same step"] = copy.deepcopy(w)
    for i in range(k + 60, k + 60 + 30):
        thr, st = np.full(w.n, 0.7), np.full(w.n, 0.4 if i % 20 < 10 else -0.4)
        for x in (w, *c.values()):
            x.step(thr, st)
        for name, x in c.items():
            assert_same(world_state(x), world_state(w), f"{name}, step {i}")


def test_world_copies_with_a_controller_and_many_physics_steps():
    w = crowded_world()

    def ctrl(world):
        return np.clip(3.0 * (1.0 - world.speeds), -1, 1), np.sin(world.headings * 3.0)

    w.step(n_physics_steps=70, controller=ctrl)
    c = copies(w)
    for _ in range(4):
        for x in (w, *c.values()):
            x.step(n_physics_steps=20, controller=ctrl)
        for name, x in c.items():
            assert_same(world_state(x), world_state(w), name)


# ------------------------------------------------------------------------------ env


def actuator_actions(steps, n, seed=0):
    """Full throttle with random steering (contacts); the left column reverses into the wall."""
    a = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 2))
    a[:, :, 0] = 1.0
    a[:, [0, 5, 10, 15], 0] = -1.0
    return a


def step_all(envs, actions, k):
    outs = []
    for e in envs:
        act = {a: actions[k, i] for i, a in enumerate(e.possible_agents) if a in e.agents}
        outs.append(e.step(act))
    return outs


def env_state(e):
    u = e.unwrapped
    return (u.positions, u.headings, u._cars.speeds, u._cars.steering, u._cars.crashed, u._cars.sim.contacts_per_car)


def check_env_copies(env, actions, ks, more):
    """Copies of ``env`` taken at each step in ``ks`` track it for ``more`` steps (``ks`` spaced by >= more)."""
    env.reset(seed=0)
    live: dict = {}
    for k in range(max(ks) + more):
        if k in ks:
            live = {f"{name}@{k}": (k, c) for name, c in copies(env).items()}
        if not env.agents:
            break
        ref = step_all([env], actions, k)[0]
        for name, (k0, c) in live.items():
            if k < k0 + more:
                out = step_all([c], actions, k)[0]
                assert_same(out, ref, f"{name}, step {k}")  # observations, rewards, terms, truncs, infos
                assert_same(env_state(c), env_state(env), f"{name}, step {k}")
                assert c.agents == env.agents


def test_actuator_env_copies_continue_bit_for_bit_after_crashes_and_contacts():
    env = voroflock_env.parallel_env("paper-fig6", episode={"max_steps": 40}, dynamics={"action": "actuator"})
    actions = actuator_actions(40, 20)
    env.reset(seed=0)
    for k in range(12):
        step_all([env], actions, k)
    assert env.unwrapped._cars.crashed.sum() >= 2 and env.unwrapped._cars.sim.contacts_total > 0
    check_env_copies(env, actions, ks=(0, 12, 24), more=12)


def test_actuator_fleet_copies_continue_bit_for_bit():
    env = voroflock_env.parallel_env("paper-fig6", episode={"max_steps": 40}, dynamics={"action": "actuator"})
    env.reset(seed=0)
    actions = actuator_actions(40, 20)
    for k in range(14):
        step_all([env], actions, k)
    fleet = env.unwrapped._cars
    assert fleet.crashed.any()
    c = copies(fleet)
    live = ~fleet.crashed
    for k in range(14, 30):
        ref = fleet.step(actions[k], live)
        for name, x in c.items():
            assert_same(x.step(actions[k], live), ref, f"{name}, step {k}")
            assert_same(x.positions, fleet.positions, name)
            assert_same(x.crashed, fleet.crashed, name)


def test_waypoint_env_copies_continue_bit_for_bit():
    env = voroflock_env.parallel_env("paper-fig6", episode={"max_steps": 40})
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 20, 2))
    check_env_copies(env, actions, ks=(3,), more=10)
