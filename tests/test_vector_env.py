"""The vector env (voroflock_env.vector) and the controller batched across flocks.

The property that matters: copy e of a vector env *is* a ParallelEnv seeded with seed + e, bit
for bit, through episode ends and auto-resets, with and without the filter, on procedural maps
and maps with non-convex obstacles; the batched controller gives every flock the step it gets
alone; the SB3 adapter feeds PPO the same transitions as the per-copy adapter.
"""

from __future__ import annotations

import numpy as np
import pytest

import voroflock_env
from voroflock_env.actions import ActionError
from voroflock_env.controller import compute_safe_sets, flock_step
from voroflock_env.errors import ConfigError, EnvStateError
from voroflock_env.navigation import NavigationStack
from voroflock_env.safety import SafetyFilter
from voroflock_env.scenario import load_scenario
from voroflock_env.vector import LoopVectorEnv, VectorEnv, vector_env

E = 3


def _assert_copy_equals(venv, k, obs_dict, info_dict, obs, infos, what):
    for i, agent in enumerate(venv.possible_agents):
        assert np.array_equal(obs_dict[agent], obs[k, i]), f"{what}: copy {k} {agent} observation"
        for key in venv.info_keys:
            assert info_dict[agent][key] == infos[key][k, i], f"{what}: copy {k} {agent} info {key}"


@pytest.mark.parametrize("scenario, filt, policy", [
    ("paper-fig3", None, "random"),   # fixed map, non-convex obstacles
    ("random", None, "voronoi"),      # a procedural map per copy and per episode
    ("random", "safe", "random"),
    ("stars", "safe+progress", "random"),  # spiky non-convex obstacles, the descent filter
    ("two-gaps", "safe", "voronoi"),
])
def test_each_copy_is_its_parallel_env(scenario, filt, policy):
    """Observations, rewards, terminations, truncations, infos and positions of every copy equal
    a ParallelEnv seeded with seed + e, bit for bit, across auto-resets (episodes of 12 steps)."""
    over = {"max_cycles": 12}
    venv = vector_env(scenario, E, filter=filt, **over)
    envs = [voroflock_env.parallel_env(scenario, **over) for _ in range(E)]
    if filt:
        envs = [SafetyFilter(env, filt) for env in envs]
    obs, infos = venv.reset(seed=11)
    assert obs.shape == (E, venv.num_agents, venv.layout.size) and obs.dtype == np.float32
    assert venv.observation_space.contains(obs)
    for k, env in enumerate(envs):
        o, i = env.reset(seed=11 + k)
        _assert_copy_equals(venv, k, o, i, obs, infos, "reset")
    rng = np.random.default_rng(3)
    agents = venv.possible_agents
    resets = 0
    for t in range(30):
        if policy == "random":
            act = rng.uniform(-1.2, 1.2, (E, len(agents), 2)).astype(np.float32)
        else:
            act = venv.voronoi_actions()
            some = [k for k in range(E) if (k + t) % 2]   # a changing subset of the copies
            part = venv.voronoi_actions(copies=some)
            for k in range(E):
                assert np.array_equal(part[k], act[k] if k in some else np.zeros_like(act[k])), "copies="
        obs, rew, term, trunc, infos = venv.step(act)
        assert rew.shape == term.shape == trunc.shape == (E, len(agents))
        for k, env in enumerate(envs):
            base = env.unwrapped
            o, r, te, tr, inf = env.step({a: act[k, i] for i, a in enumerate(agents)})
            ended = not base.agents
            assert bool(infos["_final_obs"][k]) == ended
            _assert_copy_equals(venv, k, o, inf, infos["final_obs"] if ended else obs, infos, f"step {t}")
            for i, a in enumerate(agents):
                assert r[a] == rew[k, i] and te[a] == term[k, i] and tr[a] == trunc[k, i]
            if ended:
                resets += 1
                assert infos["episode_length"][k] == base.step_count
                assert np.array_equal(infos["final_positions"][k], base.positions)
                o, _ = env.reset()
                for i, a in enumerate(agents):
                    assert np.array_equal(o[a], obs[k, i]), "the auto-reset observation"
            assert np.array_equal(base.positions, venv.positions[k])
    assert resets >= E  # every copy went through at least one auto-reset


def test_batched_controller_is_each_flocks_own_step():
    """flock_step over a NavigationStack with groups: each flock's next positions, centroids and
    diagnostics equal its own flock_step, bit for bit, for 25 steps on random maps (both rules)."""
    for progress in ("paper", "descent"):
        tpl = load_scenario("random").with_overrides({"controller.progress": progress})
        worlds, starts = [], []
        for k in range(E):
            rng = np.random.default_rng(100 + k)
            s = tpl.realize(rng)
            worlds.append(s)
            starts.append(np.asarray(s.sample_start(rng), float))
        navs = [s.navigation_function() for s in worlds]
        params = worlds[0].controller_params()
        n = len(starts[0])
        maps = np.repeat(np.arange(E), n)
        stack = NavigationStack(navs)
        batch, alone = np.concatenate(starts), [p.copy() for p in starts]
        for _ in range(25):
            b = flock_step(batch, stack, params, maps=maps, groups=maps)
            for k in range(E):
                s = flock_step(alone[k], navs[k], params)
                rows = slice(k * n, (k + 1) * n)
                for field in ("next_positions", "centroid", "feasible", "f_after", "stall_cause", "progress_rule"):
                    assert np.array_equal(getattr(b, field)[rows], getattr(s, field)), field
                alone[k] = s.next_positions
            batch = b.next_positions


def test_flocks_on_one_map_never_see_each_other():
    """Two flocks on the same map at the same place (groups 0 and 1): each gets the safe sets
    it has alone, though the vehicles overlap across groups."""
    s = load_scenario("paper-fig3")
    nav, params = s.navigation_function(), s.controller_params()
    p = np.asarray(s.sample_start(np.random.default_rng(0)), float)
    both = np.concatenate([p, p + 1e-3])
    groups = np.repeat([0, 1], len(p))
    safe = compute_safe_sets(both, nav, params, groups=groups)
    alone = compute_safe_sets(p, nav, params)
    assert np.array_equal(safe.neighbour_count[: len(p)], alone.neighbour_count)
    assert np.array_equal(safe.extent[: len(p), : alone.extent.shape[1]], alone.extent)


def test_vector_env_is_deterministic():
    a, b = vector_env("random", 2), vector_env("random", 2)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    for _ in range(5):
        oa, ra, *_ = a.step(a.voronoi_actions())
        ob, rb, *_ = b.step(b.voronoi_actions())
    assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
    assert np.array_equal(a.positions, b.positions)


def _rollout(venv, steps, seed, between=None):
    """Observations, rewards, dones, final observations and positions of ``steps`` steps of
    random actions (their own generator); ``between(k)`` runs before step k."""
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, venv.num_envs, venv.num_agents, 2))
    out = []
    for k in range(steps):
        if between is not None:
            between(k)
        obs, rew, term, trunc, infos = venv.step(actions[k])
        out.append((obs, rew, term, trunc, infos["final_obs"], venv.positions))
    return out


def test_maps_drawn_ahead_change_nothing():
    """prepare_next_map draws a copy's next map before its reset: every map, start and step
    stays the one drawn at the reset, through auto-resets, a reset without a seed (the
    generators continue: the drawn maps are used) and one with a seed (they are dropped)."""
    over = {"vehicles": {"count": 4}, "max_cycles": 5}
    plain, ahead = vector_env("random", E, **over), vector_env("random", E, **over)
    assert not ahead.prepare_next_map()  # before the first reset: nothing to draw from
    picks = np.random.default_rng(1)

    def draw_some(_k):
        for _ in range(picks.integers(0, E + 2)):
            ahead.prepare_next_map()

    for seed in (3, None, 11):
        a0, _ = plain.reset(seed=seed)
        if seed == 11:
            draw_some(0)
        b0, _ = ahead.reset(seed=seed)
        assert np.array_equal(a0, b0), seed
        want, got = _rollout(plain, 14, 0), _rollout(ahead, 14, 0, draw_some)
        for k, (x, y) in enumerate(zip(want, got)):
            for a, b in zip(x, y):
                assert np.array_equal(a, b), (seed, k)
        assert [s.map for s in plain.scenarios] == [s.map for s in ahead.scenarios]
        draw_some(0)  # the reset without a seed, next, uses what is drawn here
    while ahead.prepare_next_map():
        pass
    assert len(ahead._prepared) == E and not ahead.prepare_next_map()  # one map ahead per copy at most
    fixed = vector_env("paper-fig3", 2)
    fixed.reset(seed=0)
    assert not fixed.prepare_next_map()


def test_split_adapter_draws_maps_between_rollouts_with_the_same_transitions():
    """SplitVectorVecEnv.prepare_maps (what ``voroflock train`` calls at each rollout's end):
    the blocks draw their next maps in the background; the transitions stay one vector env's."""
    import time

    from baselines.training.sb3_vector import SplitVectorVecEnv, make_vector_vec_env

    over = {"vehicles": {"count": 4}, "max_cycles": 4}
    one = make_vector_vec_env("random", copies=3, overrides=over, mode="residual")
    split = SplitVectorVecEnv("random", copies=3, workers=2, overrides=over, mode="residual")
    try:
        one.seed(5), split.seed(5)
        assert np.array_equal(one.reset(), split.reset())
        actions = np.random.default_rng(2).uniform(-1, 1, (18, one.num_envs, 2))
        for k in range(18):
            if k % 3 == 0:
                split.prepare_maps()
                time.sleep(0.05)  # the workers draw while the parent is away
            a, b = one.step(actions[k]), split.step(actions[k])
            for x, y in zip(a[:3], b[:3]):
                assert np.array_equal(x, y), k
        split.prepare_maps()
        time.sleep(0.3)
        drawn = split.blocks[0].request("get_attr", "_prepared")
        assert sorted(drawn) == [0, 1], "the worker's two copies should have their next maps by now"
    finally:
        one.close()
        split.close()


def test_bad_input_is_refused():
    with pytest.raises(ConfigError, match="num_envs"):
        vector_env("paper-fig3", 0)
    with pytest.raises(ConfigError, match="filter"):
        vector_env("paper-fig3", 2, filter="unsafe")
    venv = vector_env("paper-fig3", 2)
    n = venv.num_agents
    with pytest.raises(EnvStateError):
        venv.step(np.zeros((2, n, 2), np.float32))
    with pytest.raises(EnvStateError):
        _ = venv.positions
    venv.reset(seed=0)
    with pytest.raises(ActionError, match="shape"):
        venv.step(np.zeros((2, n), np.float32))
    with pytest.raises(ActionError, match="floats"):
        venv.step(np.zeros((2, n, 2), np.int64))
    bad = np.zeros((2, n, 2), np.float32)
    bad[1, 3, 0] = np.nan
    with pytest.raises(ActionError, match="copy 1, vehicle_3"):
        venv.step(bad)
    venv.close()
    with pytest.raises(EnvStateError, match="close"):
        venv.reset()


def test_cars_get_the_looped_vector_env():
    venv = vector_env("paper-fig6", 2, max_cycles=3)
    assert isinstance(venv, LoopVectorEnv)
    env = voroflock_env.parallel_env("paper-fig6", max_cycles=3)
    obs, _ = venv.reset(seed=4)
    o, _ = env.reset(seed=5)
    assert np.array_equal(obs[1, 0], o["vehicle_0"])
    act = venv.voronoi_actions()
    part = venv.voronoi_actions(copies=[1])
    assert np.array_equal(part[1], act[1]) and not part[0].any()
    obs, rew, term, trunc, infos = venv.step(act)
    o, r, *_ = env.step({a: act[1, i] for i, a in enumerate(env.possible_agents)})
    assert np.array_equal(obs[1, 0], o["vehicle_0"]) and rew[1, 0] == r["vehicle_0"]
    for _ in range(3):   # to the episode end (max_cycles 3): the last positions before the reset
        obs, rew, term, trunc, infos = venv.step(np.zeros_like(act))
        if infos["_final_obs"].all():
            break
    assert infos["_final_obs"].all()
    assert infos["final_positions"].shape == (2, venv.num_agents, 2)
    assert not np.array_equal(infos["final_positions"], venv.positions)   # the new episode's starts


def test_integrators_get_the_array_program():
    assert isinstance(vector_env("random", 2), VectorEnv)


@pytest.mark.parametrize("mode", ["none", "filter", "residual", "residual+filter"])
def test_sb3_adapter_trains_like_the_per_copy_adapter(mode):
    """PPO on the vector env's SB3 adapter and on the per-copy adapter, same seeds: the same
    weights after two updates (the same transitions, bit for bit), episode ends included."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from baselines.training.sb3_vec_env import make_vec_env
    from baselines.training.sb3_vector import make_vector_vec_env

    over = {"vehicles": {"count": 4}, "max_cycles": 10}
    weights = []
    for make in (make_vec_env, make_vector_vec_env):
        venv = make("random", copies=2, overrides=over, mode=mode, filter_penalty=0.5)
        torch.manual_seed(0)
        model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=2 * 16 * venv.num_envs)
        weights.append([p.detach().clone() for p in model.policy.parameters()])
        venv.close()
    for a, b in zip(*weights):
        assert torch.equal(a, b)


@pytest.mark.parametrize("mode", ["filter", "residual"])
def test_split_adapter_trains_like_one_vector_env(mode):
    """The copies split over two worker processes (blocks of 2 and 1 copies): the same PPO
    weights, the same joined per-vehicle infos, seeds and attributes as one vector env."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from baselines.training.sb3_vector import SplitVectorVecEnv, make_vector_vec_env

    over = {"vehicles": {"count": 4}, "max_cycles": 10}
    runs = []
    for make in (make_vector_vec_env, lambda *a, **kw: SplitVectorVecEnv(*a, workers=2, **kw)):
        venv = make("random", copies=3, overrides=over, mode=mode, filter_penalty=0.5)
        try:
            assert venv.num_envs == 12 and venv.seed(7) == [7 + i // 4 for i in range(12)]
            assert venv.get_attr("num_agents", indices=[0, 11]) == [4, 4]
            torch.manual_seed(0)
            model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
            model.learn(total_timesteps=2 * 16 * venv.num_envs)  # 32 steps: episodes end and restart
            runs.append(([p.detach().clone() for p in model.policy.parameters()], dict(venv.last_infos)))
        finally:
            venv.close()
    (w0, i0), (w1, i1) = runs
    for a, b in zip(w0, w1):
        assert torch.equal(a, b)
    assert i0.keys() == i1.keys() and ("filter_correction" in i0) == (mode == "filter")
    for key in i0:
        assert np.array_equal(i0[key], i1[key], equal_nan=True), key


def test_split_adapter_refuses_bad_actions_and_keeps_its_blocks_in_step():
    from baselines.training.sb3_vector import SplitVectorVecEnv, make_vector_vec_env

    over = {"vehicles": {"count": 4}, "max_cycles": 5}
    ref = make_vector_vec_env("random", copies=3, overrides=over)
    venv = SplitVectorVecEnv("random", copies=3, workers=2, overrides=over)
    try:
        for v in (ref, venv):
            v.seed(5)
        assert np.array_equal(ref.reset(), venv.reset())
        bad = np.zeros((12, 2))
        bad[9, 1] = np.nan  # copy 2 (the second block's), vehicle 1
        with pytest.raises(ActionError, match="copy 2, vehicle 1"):
            venv.step(bad)
        with pytest.raises(ActionError, match="expected 12 actions"):
            venv.step(np.zeros((3, 2)))
        with pytest.raises(AttributeError):  # a worker's error comes back and the worker goes on
            venv.env_method("no_such_method", indices=[11])
        rng = np.random.default_rng(0)
        for _ in range(12):  # episodes of 5 steps: auto-resets in both blocks
            a = rng.uniform(-1, 1, (12, 2))
            want, got = ref.step(a), venv.step(a)
            for x, y in zip(want[:3], got[:3]):
                assert np.array_equal(x, y)
            assert [sorted(i) for i in want[3]] == [sorted(i) for i in got[3]]
    finally:
        ref.close()
        venv.close()


def test_split_adapter_refuses_bad_workers():
    from baselines.training.sb3_vector import SplitVectorVecEnv

    for workers in (0, 4, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="workers: expected an integer from 1 to copies = 3"):
            SplitVectorVecEnv("random", copies=3, workers=workers)
    with pytest.raises(ConfigError, match="mode"):
        SplitVectorVecEnv("random", copies=2, workers=2, mode="shield")


@pytest.mark.parametrize("scenario", ["stars", "random", "paper-fig3"])
def test_culled_range_cast_equals_testing_every_direction(scenario):
    """The range sensor tests each (origin, segment) pair only against the directions inside
    the segment's angle: the distances equal those of testing every direction, bit for bit,
    for origins anywhere, on segments, at their end points and 1e-13 m off them, and for
    uniform, axis and random direction sets."""
    import shapely

    from voroflock_env.geometry import SegmentRayCaster, _entering_hits

    rng = np.random.default_rng(7)
    s = load_scenario(scenario)
    s = s.realize(rng) if s.procedural is not None else s
    caster = SegmentRayCaster.from_geometry(s.navigation_function().motion_obstacle())
    segs = caster.segments[rng.choice(len(caster.segments), 300)]
    xmin, ymin, xmax, ymax = s.map.bounds
    origins = np.concatenate([segs[:, 0], 0.5 * (segs[:, 0] + segs[:, 1]),
                              segs[:, 1] + 1e-13 * rng.normal(size=(len(segs), 2)),
                              rng.uniform([xmin, ymin], [xmax, ymax], (600, 2))])
    ang16 = np.arange(16) * (2 * np.pi / 16)
    random_dirs = rng.normal(size=(9, 2))
    for dirs in (np.stack([np.cos(ang16), np.sin(ang16)], 1), np.array([[1.0, 0], [0, 1], [-1, 0], [0, -1]]),
                 random_dirs / np.linalg.norm(random_dirs, axis=1, keepdims=True)):
        got = caster.cast(origins, dirs, 3.0)
        want = np.full((len(origins), len(dirs)), 3.0)
        pts, idx = shapely.STRtree(shapely.linestrings(caster.segments)).query(
            shapely.points(origins), predicate="dwithin", distance=3.0)
        np.minimum.at(want, pts, _entering_hits(caster.segments[idx], origins[pts], dirs[None]))
        assert np.array_equal(got, np.minimum(want, 3.0))


@pytest.mark.parametrize("scenario", ["stars", "random", "two-gaps", "paper-fig3"])
def test_range_sensor_on_merged_outline_reads_the_per_edge_outline(scenario):
    """The range rays are cast against the motion obstacle's outline with collinear grid edges
    merged: the same region (no area between the two), fewer segments, and every distance
    within 1e-12 m of the per-edge outline's, for origins anywhere, on the merged-away
    vertices and next to them; contacts keep the per-edge outline."""
    import shapely

    from voroflock_env.environment import _World
    from voroflock_env.geometry import SegmentRayCaster

    rng = np.random.default_rng(11)
    s = load_scenario(scenario)
    s = s.realize(rng) if s.procedural is not None else s
    world = _World(s)
    outline = world.nav.motion_obstacle()
    per_edge = SegmentRayCaster.from_geometry(outline)
    assert np.array_equal(world.walls.caster.segments, per_edge.segments)
    merged = world.range_sensor
    assert len(merged.segments) < len(per_edge.segments)
    assert shapely.symmetric_difference(outline, shapely.simplify(outline, 0.0)).area == 0.0
    segs = per_edge.segments[rng.choice(len(per_edge.segments), 300)]
    xmin, ymin, xmax, ymax = s.map.bounds
    # next to the edges' end points and mid-points (merged-away vertices among them) and
    # anywhere; an origin exactly on the outline (distance 0) has a t = 0 tie that rounding may
    # break either way, and no vehicle is ever there (contacts stop 1e-9 m short of it)
    origins = np.concatenate([segs[:, 0] + 1e-9 * rng.normal(size=(len(segs), 2)),
                              0.5 * (segs[:, 0] + segs[:, 1]) + 1e-9 * rng.normal(size=(len(segs), 2)),
                              rng.uniform([xmin, ymin], [xmax, ymax], (600, 2))])
    origins = origins[shapely.distance(shapely.points(origins), outline.boundary) > 1e-10]
    assert len(origins) > 900
    for m in (16, 7):
        ang = np.arange(m) * (2 * np.pi / m)
        dirs = np.stack([np.cos(ang), np.sin(ang)], 1)
        got, want = merged.cast(origins, dirs, 3.0), per_edge.cast(origins, dirs, 3.0)
        assert np.abs(got - want).max() <= 1e-12


@pytest.mark.parametrize("connectivity", [4, 8])
def test_navigation_stack_evaluates_like_each_map(connectivity):
    """f, ∇f, admissibility, clearance and visibility rays of a NavigationStack equal each map's
    own NavigationFunction, bit for bit, for maps of different grid shapes and goals, and slots
    replaced after construction."""
    from voroflock_env.geometry import grid_ray_cast

    rng = np.random.default_rng(2)
    tpl = load_scenario("random")
    navs = []
    for k in range(4):
        s = tpl.with_overrides({"procedural.size": 14.0 + 3 * k}).realize(rng)
        navs.append(voroflock_env.NavigationFunction(s.map.bounds, s.map.goal, s.map.polygons(), resolution=0.1,
                                                     inflation=0.1, connectivity=connectivity))
    assert len({nav.shape for nav in navs}) > 1
    stack = NavigationStack(navs[:2])
    stack.set(0, navs[2])  # a bigger map into a smaller slot: the tables grow
    stack.set(1, navs[3])
    on = [navs[2], navs[3]]
    maps = rng.integers(0, 2, 4000)
    pts = rng.uniform(-1, 25, (4000, 2))
    dirs = rng.normal(size=(4000, 2))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    f, g = stack.value_and_gradient(pts, maps)
    rows_f = stack.value_rows(pts.reshape(400, 10, 2), maps[::10])
    ray = stack.ray_cast(pts, dirs, np.full(4000, 2.0), maps)
    for k, nav in enumerate(on):
        sel = maps == k
        fk, gk = nav.value_and_gradient(pts[sel])
        assert np.array_equal(f[sel], fk)
        assert np.array_equal(g[sel], gk, equal_nan=True)
        assert np.array_equal(stack.is_admissible(pts[sel], maps[sel]), nav.is_admissible(pts[sel]))
        i, j = nav.cell_index(pts[sel])
        assert np.array_equal(stack.clearance(pts[sel], maps[sel]), nav.clearance_grid[i, j])
        want = grid_ray_cast(pts[sel], dirs[sel], np.full(int(sel.sum()), 2.0), nav.valid_cells, nav.origin,
                             nav.resolution)
        assert np.array_equal(ray[sel], want)
        row_sel = maps[::10] == k
        assert np.array_equal(rows_f.reshape(400, 10)[row_sel], nav.value(pts.reshape(400, 10, 2)[row_sel].reshape(-1, 2)).reshape(-1, 10))


def test_dense_and_tree_pair_queries_agree(monkeypatch):
    """Small flocks take a dense distance table, big ones a cKDTree: the same pairs, distances
    and order (nearest first, ties by index), exact ties included, one flock or many."""
    from voroflock_env import geometry, sensing

    rng = np.random.default_rng(1)
    cases = []
    for trial in range(30):
        g, s = int(rng.integers(1, 30)), int(rng.integers(2, 25))
        p = rng.uniform(0, rng.uniform(1, 8), (g * s, 2))
        if trial % 3 == 0:
            p = np.round(p * 2) / 2  # lattice points: many equal distances
        cases.append((p, np.repeat(np.arange(g), s) if g > 1 else None))
    dense = [sensing.neighbour_pairs(p, 1.5, groups) for p, groups in cases]
    dense_c = [geometry.candidate_pairs(p, 1.5, groups) for p, groups in cases]
    monkeypatch.setattr(sensing, "DENSE_PAIRS_MAX", 0)
    monkeypatch.setattr(geometry, "DENSE_PAIRS_MAX", 0)
    for (p, groups), want, cand in zip(cases, dense, dense_c):
        got = sensing.neighbour_pairs(p, 1.5, groups)
        assert all(np.array_equal(a, b) for a, b in zip(got, want))
        tree = geometry.candidate_pairs(p, 1.5, groups)
        exact = lambda c: {(int(i), int(j)) for i, j in c if np.linalg.norm(p[i] - p[j]) < 1.5}
        assert exact(tree) == exact(cand)


@pytest.mark.parametrize("sizes", [(20,) * 12, (7, 20, 3, 20, 11)])
def test_grouped_contacts_equal_each_flock_alone(sizes):
    """resolve_moves over many flocks in one call (later passes re-check only the flocks where
    a move was cancelled): each flock's executed moves and contact flags equal its own call's,
    bit for bit, on crowded flocks whose cancelled moves chain over several passes; no two
    vehicles overlap afterwards."""
    from voroflock_env.dynamics.integrator import Walls, resolve_moves
    from voroflock_env.navigation import NavigationFunction

    nav = NavigationFunction((0.0, 0.0, 12.0, 12.0), (11.0, 11.0), resolution=0.1)
    walls = Walls(nav)
    rng = np.random.default_rng(5)
    radius = 0.2
    for trial in range(6):
        flocks, moves = [], []
        for s in sizes:
            pts = []
            while len(pts) < s:  # a crowd: neighbours 2r-2.6r apart
                q = rng.uniform(3.0, 3.0 + 0.55 * np.sqrt(s) + 0.5, 2)
                if all(np.linalg.norm(q - x) > 2 * radius + 1e-6 for x in pts):
                    pts.append(q)
            flocks.append(np.array(pts))
            moves.append(rng.uniform(-0.3, 0.3, (s, 2)))
        p, u = np.concatenate(flocks), np.concatenate(moves)
        groups = np.repeat(np.arange(len(sizes)), sizes)
        got = resolve_moves(p, u, radius, walls, groups=groups)
        alone = [resolve_moves(f, m, radius, walls) for f, m in zip(flocks, moves)]
        for k in range(3):
            assert np.array_equal(got[k], np.concatenate([a[k] for a in alone]))
        assert got[2].sum() > 0  # contacts happened
        q = p + got[0]
        for g in range(len(sizes)):
            qg = q[groups == g]
            d = np.linalg.norm(qg[:, None] - qg[None], axis=2) + np.eye(len(qg)) * 1e9
            assert d.min() >= 2 * radius - 1e-9


def test_segment_stack_casts_each_slot_as_its_own_caster_through_replacements():
    """SegmentStack (every slot's candidate grid in one pool, read by one compiled pass): after
    every replacement — one slot, several, all (the pool compacts), a map wider than all before
    — every origin's rays give the distances its own map's SegmentRayCaster gives, bit for bit."""
    from shapely.geometry import box

    from voroflock_env.geometry import SegmentRayCaster, SegmentStack

    rng = np.random.default_rng(8)

    def outline(width):
        holes = [box(*(c - 0.5), *(c + 0.5)) for c in rng.uniform(1.5, width - 1.5, (3, 2))]
        return SegmentRayCaster.from_geometry(box(0, 0, width, width).difference(box(1, 1, width - 1, width - 1))
                                              .union(holes[0]).union(holes[1]).union(holes[2]))

    e = 12
    casters = [outline(8.0) for _ in range(e)]
    stack = SegmentStack(casters, reach=3.0)
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    dirs = np.stack([np.cos(ang), np.sin(ang)], 1)

    def check():
        maps = np.repeat(np.arange(e), 20)
        pts = np.concatenate([rng.uniform(0.5, 7.5, (20, 2)) for _ in range(e)])
        got = stack.cast(pts, dirs, 3.0, maps)
        lengths = rng.uniform(0.1, 3.0, len(pts))
        one = dirs[rng.integers(0, 16, len(pts))]
        each = stack.cast_each(pts, one, lengths, maps)
        for k in range(e):
            rows = maps == k
            assert np.array_equal(got[rows], casters[k].cast(pts[rows], dirs, 3.0)), k
            assert np.array_equal(each[rows], casters[k].cast_each(pts[rows], one[rows], lengths[rows])), k

    check()
    every = list(range(e))  # the pool of segments fills up and is compacted
    for slots, width in (([3], 8.0), ([5, 7], 8.0), ([0, 1, 2, 4], 8.0), ([6], 11.0), ([9, 10], 8.0),
                         (every, 8.0), (every, 9.0), ([11], 5.0)):
        new = [outline(width) for _ in slots]
        for k, c in zip(slots, new):
            casters[k] = c
        stack.replace(list(zip(slots, new)))
        check()
