"""The safety filter: zero collisions whatever the policy does (integrators), unchanged safe
actions, the descent mode, spaces kept, and its use with cars."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import voroflock_env
from baselines.evaluation.episode import run_episode
from baselines.policies import Policy, RandomPolicy, VoronoiPolicy
from voroflock_env import SafetyFilter
from voroflock_env.errors import ConfigError
from voroflock_env.metrics import min_clearance, min_separation


class Adversary(Policy):
    """Full speed at the nearest vehicle, the flock's centre, the nearest obstacle or the nearest wall."""

    def __init__(self, target: str) -> None:
        self.target = target
        self.name = f"adversary-{target}"

    def predict(self, observations):
        env = self.env
        p = env.positions
        idx = {a: i for i, a in enumerate(env.possible_agents)}
        out = {}
        xmin, ymin, xmax, ymax = env.scenario.map.bounds
        for agent, obs in observations.items():
            i = idx[agent]
            if self.target == "neighbour":
                d = np.linalg.norm(p - p[i], axis=1)
                d[i] = np.inf
                v = p[int(np.argmin(d))] - p[i]
            elif self.target == "centre":
                v = p.mean(axis=0) - p[i]
            elif self.target == "obstacle":
                ranges = env.layout.get(obs, "ranges")
                k = int(np.argmin(ranges))
                ang = 2 * np.pi * k / len(ranges)
                v = np.array([np.cos(ang), np.sin(ang)])
            else:  # wall
                gaps = np.array([p[i, 0] - xmin, xmax - p[i, 0], p[i, 1] - ymin, ymax - p[i, 1]])
                v = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]][int(np.argmin(gaps))], float)
            n = np.linalg.norm(v)
            out[agent] = v / n if n > 0 else np.zeros(2)
        return out


POLICIES = ["random", "neighbour", "centre", "obstacle", "wall"]


def _policy(name, seed):
    return RandomPolicy(seed=seed) if name == "random" else Adversary(name)


def _episode(env, policy, seed):
    res = run_episode(env, policy, seed=seed)
    arr = res.arrays()
    return res, arr, int(arr["collisions_vehicle"].sum() + arr["collisions_obstacle"].sum())


def _assert_no_collision(env, arr, collisions):
    """No collision event, and no overlap with a vehicle or an obstacle at any step."""
    assert collisions == 0
    base = env.unwrapped
    r = base.scenario.vehicles.radius
    for x in arr["positions"]:
        assert min_separation(x) >= 2 * r
        assert min_clearance(x, base.obstacles, base.scenario.map.bounds).min() >= r


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), policy=st.sampled_from(POLICIES), mode=st.sampled_from(["safe", "safe+progress"]))
def test_filter_gives_zero_collisions_for_any_policy_on_random_maps(seed, policy, mode):
    env = SafetyFilter(voroflock_env.parallel_env("random", episode={"max_steps": 40}), mode=mode)
    res, arr, collisions = _episode(env, _policy(policy, seed), seed)
    _assert_no_collision(env, arr, collisions)
    if mode == "safe+progress":
        moved = np.linalg.norm(np.diff(arr["positions"], axis=0), axis=2) > 0
        assert np.all(np.diff(arr["f"], axis=0)[moved] < 0)


def _narrow_gap_env(rng, mode):
    """two-gaps' 16-vehicle start (7 m wide) before a wall with ONE gap far narrower than the
    flock, of random width and place: the flock must squeeze through single file."""
    width = float(rng.uniform(0.5, 1.4))
    x0 = float(rng.uniform(3.0, 30.0 - 3.0 - width))
    wall = [[[0.0, 12.0], [x0, 12.0], [x0, 13.0], [0.0, 13.0]],
            [[x0 + width, 12.0], [30.0, 12.0], [30.0, 13.0], [x0 + width, 13.0]]]
    env = voroflock_env.parallel_env("two-gaps", map={"obstacles": wall}, episode={"max_steps": 300})
    return SafetyFilter(env, mode=mode)


@pytest.mark.parametrize("mode", ["safe", "safe+progress"])
@pytest.mark.parametrize("policy", POLICIES)
def test_filter_gives_zero_collision_events_through_a_narrow_gap(policy, mode):
    """300 steps of every adversary, both modes: not one collision *event* (a move the env had
    to cut or cancel), not only no overlap.  Before the margin fix, vehicles slid along a shared
    bisector to 2r + 1e-14 m and every later move was cancelled by the env's contact rule."""
    seed = POLICIES.index(policy) * 2 + (mode == "safe+progress")
    env = _narrow_gap_env(np.random.default_rng([seed, 12]), mode)
    res, arr, collisions = _episode(env, _policy(policy, seed), seed)
    assert res.steps == 300 or not env.agents
    _assert_no_collision(env, arr, collisions)


@pytest.mark.parametrize("policy", ["neighbour", "centre", "wall"])
def test_without_the_filter_the_adversaries_do_collide(policy):
    # the control experiment: the same adversaries, unfiltered, are stopped by the env's contacts
    env = voroflock_env.parallel_env("random", episode={"max_steps": 40})
    _, _, collisions = _episode(env, _policy(policy, 0), 0)
    assert collisions > 0


def test_safe_actions_pass_unchanged():
    env = SafetyFilter(voroflock_env.parallel_env("paper-fig3"))
    obs, _ = env.reset(seed=0)
    pol = VoronoiPolicy("paper")
    pol.reset(env, seed=0)
    for _ in range(5):
        acts = pol.predict(obs)
        filtered, changed, correction = env.filter_actions(acts)
        assert not changed.any() and all(filtered[a] is acts[a] for a in acts)
        obs, _, _, _, infos = env.step(acts)
        assert not any(i["filter_changed"] for i in infos.values())
    tiny = {a: np.array([1e-3, 0.0], dtype=np.float32) for a in env.agents}
    filtered, changed, _ = env.filter_actions(tiny)
    assert not changed.any() and all(filtered[a] is tiny[a] for a in tiny)


def test_filter_reports_changes_and_keeps_spaces():
    base = voroflock_env.parallel_env("corridor")
    env = SafetyFilter(base)
    assert env.observation_space("vehicle_0") is base.observation_space("vehicle_0")
    assert env.action_space("vehicle_0") is base.action_space("vehicle_0")
    env.reset(seed=1)
    _, _, _, _, infos = env.step({a: np.array([-1.0, -1.0]) for a in env.agents})  # into the walls
    assert any(i["filter_changed"] for i in infos.values())
    assert all(i["filter_correction"] >= 0 for i in infos.values())
    assert max(i["filter_correction"] for i in infos.values()) <= 2 * env.unwrapped.controller_params.u_max


def test_filter_with_cars():
    env = SafetyFilter(voroflock_env.parallel_env("paper-fig6", episode={"max_steps": 3}))
    res = run_episode(env, RandomPolicy(seed=0), seed=0)
    assert res.metrics(env)["steps"] == 3
    with pytest.raises(ConfigError, match="actuator"):
        SafetyFilter(voroflock_env.parallel_env("paper-fig6", dynamics={"action": "actuator"}))


def test_bad_mode_is_rejected():
    with pytest.raises(ConfigError, match="mode"):
        SafetyFilter(voroflock_env.parallel_env("paper-fig3"), mode="yolo")


@pytest.mark.parametrize("scenario, motion, policy", [
    ("car-u-trap", "stop", "greedy"),   # heading-blind waypoints: the plain filter brakes most cars
    ("car-random", "flow", "random"),   # random waypoints on a random map, moving cars
])
def test_reachable_filter_cars_always_drive(scenario, motion, policy):
    """``safe+reachable`` on cars: a car is given the proposal when the planner reaches it and
    otherwise a reachable point of W_i (or its own position), so no car-step brakes, none leaves
    its W_i, crashes or touches another; the plain filter on the same runs does brake, and every
    proposal the filter keeps is passed on as the same object."""
    from baselines.policies.registry import make_policy

    braked = {}
    for mode in ("safe", "safe+reachable"):
        env = SafetyFilter(voroflock_env.parallel_env(scenario, dynamics={"motion": motion}), mode=mode)
        obs, _ = env.reset(seed=4)
        pol = make_policy(policy, seed=4)
        pol.reset(env, seed=4)
        braked[mode] = 0
        for _ in range(5):
            acts = pol.predict(obs)
            filtered, changed, _ = env.filter_actions(acts)
            assert all(filtered[a] is acts[a] for a in acts if not changed[env.unwrapped._index[a]])
            obs, _, _, _, infos = env.step(acts)
            braked[mode] += sum(bool(i["braked"]) for i in infos.values())
            assert not any(i["left_safe_set"] for i in infos.values())
            sim = env.unwrapped._cars.sim
            assert not sim.crashed.any() and sim.contacts_total == 0
    assert braked["safe+reachable"] == 0 and braked["safe"] > 0


def test_reachable_filter_is_the_safe_filter_on_integrators():
    """Every point of W_i is reachable for an integrator: ``safe+reachable`` filters exactly as ``safe``."""
    outs = []
    for mode in ("safe", "safe+reachable"):
        env = SafetyFilter(voroflock_env.parallel_env("corridor"), mode=mode)
        obs, _ = env.reset(seed=2)
        pol = RandomPolicy(seed=2)
        pol.reset(env, seed=2)
        trace = []
        for _ in range(6):
            filtered, changed, correction = env.filter_actions(pol.predict(obs))
            obs, *_ = env.step(filtered)
            trace.append(np.concatenate([env.unwrapped.positions.ravel(), correction]))
        outs.append(np.array(trace))
    assert np.array_equal(outs[0], outs[1])


def test_reach_suffix_selects_the_reachable_filter():
    from baselines.policies.registry import parse_policy

    spec = parse_policy("greedy+filter:reach")
    assert spec.filtered and spec.filter_mode == "safe+reachable" and spec.name == "greedy"
    assert parse_policy("greedy+filter:safe").filter_mode == "safe" and parse_policy("greedy").filter_mode is None
    env = spec.wrap_env(voroflock_env.parallel_env("car-paper-fig3"))
    assert isinstance(env, SafetyFilter) and env.mode == "safe+reachable"
    with pytest.raises(ConfigError, match="nobody"):
        parse_policy("nobody+filter:reach")


@pytest.mark.parametrize("scenario, motion", [("car-u-trap", "stop"), ("car-random", "flow"), ("u-trap", "stop")])
def test_descent_guard_keeps_only_descending_reachable_moves(scenario, motion):
    """``descent_guard``: a kept action's target lies in W_i ∩ B_{u_max}, lowers f by more than ε
    and (cars) the planner reaches it; every other row is the fallback, bit for bit; a proposal
    already allowed passes as it is.  Driven for a few steps with random proposals and the
    car-aware step as the fallback, no car brakes, leaves its W_i, crashes or touches."""
    from baselines.policies import VoronoiPolicy
    from voroflock_env.controller import compute_safe_sets
    from voroflock_env.dynamics.car_planner import plan_manoeuvres
    from voroflock_env.dynamics.fleet import safe_set_oracle
    from voroflock_env.safety import descent_guard

    over = {"dynamics": {"motion": motion}} if scenario.startswith("car-") else {}
    env = voroflock_env.parallel_env(scenario, **over)
    obs, _ = env.reset(seed=6)
    base = VoronoiPolicy("car")
    base.reset(env, seed=6)
    rng = np.random.default_rng(6)
    car = env.scenario.dynamics.model == "car"
    kept_total = dropped_total = 0
    for _ in range(4):
        u = env.unwrapped
        p, params, nav = u.positions, u.controller_params, u.navigation_function
        fallback = np.stack([base.predict(obs)[a] for a in env.possible_agents]).astype(float)
        # half the proposals near the base's (often allowed), half anywhere in the unit disc
        prop = np.where(rng.random((len(p), 1)) < 0.5, fallback + rng.normal(0, 0.05, p.shape),
                        rng.uniform(-1, 1, p.shape))
        out, kept = descent_guard(env, prop, fallback)
        assert np.array_equal(out[~kept], fallback[~kept])
        safe = compute_safe_sets(p, nav, params)
        target = p + params.u_max * out
        f0, f1 = nav.value(p), nav.value(target)
        assert np.all(f1[kept] < f0[kept] - params.epsilon)
        assert np.all(np.linalg.norm(target - p, axis=1)[kept] <= params.u_max + 1e-9)
        # integrators: a projection may end on W_i's boundary (the oracle's test is strict)
        inside = safe_set_oracle(safe, nav, params, margin=0.0 if car else -1e-9)
        rows = np.flatnonzero(kept)
        assert np.all(inside(rows, target[rows][:, None, :]))
        if car and rows.size:
            plans = plan_manoeuvres(np.concatenate([p, u.headings[:, None]], axis=1)[rows], u.speeds[rows],
                                    target[rows], lambda r, pts: inside(rows[np.asarray(r, dtype=np.intp)], pts),
                                    u.scenario.dynamics.car, steering=u.steering[rows])
            assert plans.feasible.all()
        same = np.all(prop == out, axis=1)
        assert np.all(kept[same] | np.all(prop[same] == fallback[same], axis=1))
        kept_total += int(kept.sum())
        dropped_total += int((~kept).sum())
        obs, _, _, _, infos = env.step({a: out[k] for k, a in enumerate(env.possible_agents)})
        if car:
            assert not any(i["braked"] or i["left_safe_set"] for i in infos.values())
            assert not u._cars.sim.crashed.any() and u._cars.sim.contacts_total == 0
    # both branches exercised on cars (integrators reach every point: only a vehicle with no
    # descending point of W_i falls back there)
    assert kept_total > 0 and (dropped_total > 0 or not car)
