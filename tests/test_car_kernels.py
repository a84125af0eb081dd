"""The compiled car loops (voroflock_env.dynamics._car_kernels) equal the numpy code they
replaced, bit for bit: the tyre-force law of a substep and the pure-pursuit tracker, checked
through whole control periods of the physics (forward and reverse segments, cusps, standstill
steering, flowing plans, crashes).  The oracle is tests/numpy_reference.py."""

import numpy as np
import pytest

import numpy_reference as ref
import voroflock_env
from baselines.policies import RandomPolicy, VoronoiPolicy
from voroflock_env.dynamics import car as car_module
from voroflock_env.dynamics.car import CarWorld
from voroflock_env.dynamics.car_params import CarParams
from voroflock_env.dynamics.car_tracker import WaypointTracker


def _numpy_substep(self, thr, delta_cmd):
    out = ref.car_forces(self, thr, delta_cmd)
    if not self._rec_is_prefix:
        self._set_arr[self._rec] = out
    car_module.pb.set_space_bodies(self.space, car_module._SET_FIELDS, self._set_buf)
    self.space.step(self.dt)
    self.time += self.dt
    self._cache = None
    if self._pending:
        self._freeze_pending()


@pytest.fixture
def numpy_cars(monkeypatch):
    """Switch the car simulation to the numpy formulation (for the oracle run)."""
    def use():
        monkeypatch.setattr(CarWorld, "_substep", _numpy_substep)
        monkeypatch.setattr(WaypointTracker, "__call__", ref.tracker_call)
        # drive_to_targets takes CarWorld.step with the tracker as controller without the fused loop
        monkeypatch.delattr(CarWorld, "drive")
    return use


def _world(seed, n=12):
    from shapely.geometry import Polygon

    rng = np.random.default_rng(seed)
    pos = np.stack(np.meshgrid(np.arange(4) * 2.0 + 4, np.arange(3) * 2.0 + 4), -1).reshape(-1, 2)[:n]
    obstacles = [Polygon([(11, 3), (13, 3), (13, 9), (11, 9)])]   # a ditch some cars drive into
    return CarWorld(CarParams(), (0.0, 0.0, 16.0, 14.0), obstacles, pos, rng.uniform(-np.pi, np.pi, n)), rng


def _drive(world, rng, steps):
    out = []
    for k in range(steps):
        if k % 25 == 0:
            thr, st = rng.uniform(-1, 1, (2, world.n))
        world.step(thr, st)
        out.append(np.concatenate([world.positions.ravel(), world.headings, world.speeds, world.steering]))
    return np.array(out), world.crashed, world.contacts_total


def test_tyre_forces_equal_numpy(numpy_cars):
    """Random commands for 400 physics steps (speed governor, skids, crashes into a ditch and
    car contacts included): positions, headings, speeds and steering equal the numpy force law's."""
    got = _drive(*_world(4), 400)
    numpy_cars()
    want = _drive(*_world(4), 400)
    assert np.array_equal(got[0], want[0])
    assert np.array_equal(got[1], want[1]) and got[2] == want[2]
    assert got[1].any() or got[2] > 0  # the run did reach crashes or contacts


def _episode(scenario, policy, steps, motion):
    env = voroflock_env.parallel_env(scenario, **{"dynamics": {"motion": motion}})
    obs, _ = env.reset(seed=3)
    policy.reset(env, seed=3)
    trace = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step(policy.predict(obs))
        base = env.unwrapped
        trace.append(np.concatenate([base.positions.ravel(), base.headings]))
    return np.array(trace)


@pytest.mark.parametrize("scenario, policy, motion", [
    ("paper-fig6", "voronoi", "stop"),
    ("paper-fig6", "random", "stop"),      # random waypoints: reverse segments and cusps
    ("car-two-gaps", "voronoi", "flow"),   # flowing plans: the scheduled last segment
])
def test_tracked_control_periods_equal_numpy(numpy_cars, scenario, policy, motion):
    """Whole control periods (planner, tracker every physics step, physics): the cars' poses
    after every period equal the numpy tracker's and force law's, bit for bit."""
    make = (lambda: VoronoiPolicy("paper")) if policy == "voronoi" else (lambda: RandomPolicy(seed=1))
    got = _episode(scenario, make(), 3, motion)
    numpy_cars()
    want = _episode(scenario, make(), 3, motion)
    assert got.shape == want.shape and len(got) == 3
    if _numpy_trig_is_libm():
        assert np.array_equal(got, want)
    else:  # the fused loop's trigonometry is the C library's: the last bits differ
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


@pytest.mark.parametrize("motion", ["stop", "flow"])
def test_drive_equals_public_batch_api(monkeypatch, motion):
    """CarWorld.drive calls pymunk's C library directly; where it cannot (another pymunk), it
    steps through the public API with the tracker as controller: both give the same episode,
    bit for bit."""
    got = _episode("car-u-trap", RandomPolicy(seed=2), 4, motion)
    monkeypatch.setattr(car_module._DirectBatch, "make", classmethod(lambda cls, *args: None))
    env = voroflock_env.parallel_env("car-u-trap")
    env.reset(seed=0)
    assert env.unwrapped._cars.sim._direct is None  # the fallback is what runs below
    want = _episode("car-u-trap", RandomPolicy(seed=2), 4, motion)
    assert got.shape == want.shape and len(got) == 4
    assert np.array_equal(got, want)


def _numpy_trig_is_libm() -> bool:
    """numpy's float64 atan2/atan/sin/cos are the C library's (true on x86-64 without AVX-512,
    where numpy has no SIMD versions of them): then the compiled kernels that call the C library
    themselves must equal numpy's formulation bit for bit; elsewhere they differ in the last bits."""
    import math

    rng = np.random.default_rng(0)
    x, y = rng.uniform(-10, 10, (2, 4096))
    return (np.array_equal(np.arctan2(y, x), [math.atan2(a, b) for a, b in zip(y, x)])
            and np.array_equal(np.arctan(x), [math.atan(a) for a in x])
            and np.array_equal(np.sin(x), [math.sin(a) for a in x])
            and np.array_equal(np.cos(x), [math.cos(a) for a in x]))


@pytest.mark.parametrize("forward_only", [False, True])
def test_candidate_generation_equals_numpy(forward_only):
    """car_planner._generate (compiled) equals the numpy formulation on random poses and targets
    at every scale (beside, behind, at the car's centre, straight ahead, far away): the same
    kinds, validity, curvatures and lengths, in the same block order."""
    from hypothesis import given, settings, strategies as st

    from voroflock_env.dynamics import car_planner as cp

    params = CarParams()
    b = 0.5 * params.wheelbase
    klim = 0.9 * cp._rear_curvature_limit(params)

    @settings(max_examples=150, deadline=None, derandomize=True)
    @given(st.integers(0, 2**32 - 1), st.integers(1, 24), st.sampled_from([0.005, 0.05, 0.3, 1.0, 5.0]),
           st.sampled_from(["random", "centre", "ahead", "behind"]))
    def check(seed, n, scale, special):
        rng = np.random.default_rng(seed)
        start = np.c_[rng.uniform(-5, 5, (n, 2)), rng.uniform(-4, 4, n)]
        e = np.c_[np.cos(start[:, 2]), np.sin(start[:, 2])]
        target = start[:, :2] + scale * rng.normal(size=(n, 2))
        if special == "centre":  # the target where the centre is: the arc's denominator is 0
            target[0] = start[0, :2] + b * e[0]
        elif special in ("ahead", "behind"):  # on the heading line: straight candidates
            target[0] = start[0, :2] + (b + (1 if special == "ahead" else -1) * scale) * e[0]
        got = cp._generate(start, target, b, klim, forward_only=forward_only)
        car, kind, K, S, ok = ref.generate_candidates(start, target, b, klim, forward_only=forward_only)
        np.testing.assert_array_equal(got.car, car)
        np.testing.assert_array_equal(got.kind, kind)
        np.testing.assert_array_equal(got.ok, ok)
        # the values the planner keeps (it zeroes the invalid rows) ...
        Kg, Sg, Kr, Sr = (np.where(ok[:, None], v, 0.0) for v in (got.K, got.S, K, S))
        assert Kg.tobytes() == Kr.tobytes() and Sg.tobytes() == Sr.tobytes()
        # ... and all the others too (NaN and inf where the closed forms have no solution)
        np.testing.assert_array_equal(got.K, K)
        np.testing.assert_array_equal(got.S, S)

    check()


def test_drive_equals_step_through_crashes_and_contacts():
    """CarWorld.drive against CarWorld.step(controller=tracker) on twin worlds, for plans that
    ignore every safe set (an oracle that accepts all points): cars crash into the ditch and
    into each other, and both loops give the same poses, crashes and contacts every period."""
    from voroflock_env.dynamics.car_planner import plan_manoeuvres

    params = CarParams()
    (fused, rng), (plain, _) = _world(5), _world(5)
    everywhere = lambda rows, pts: np.ones(np.shape(pts)[:2], dtype=bool)  # noqa: E731
    for period in range(4):
        targets = fused.positions + rng.uniform(-2.5, 2.5, (fused.n, 2)) + [1.5, 0.0]
        trajs = []
        for world in (fused, plain):
            poses = np.c_[world.positions, world.headings]
            plans = plan_manoeuvres(poses, world.speeds, targets, everywhere, params, steering=world.steering)
            tracker = WaypointTracker(plans, params)
            if world is fused:
                trajs.append(world.drive(tracker, params.physics_steps_per_control))
            else:
                rec = []
                world.step(None, None, n_physics_steps=params.physics_steps_per_control,
                           controller=lambda w: (rec.append(w.positions), tracker(w))[1])
                trajs.append(np.array(rec + [world.positions]))
        assert np.array_equal(trajs[0], trajs[1])
        for name in ("positions", "headings", "speeds", "steering", "crashed", "contacts_per_car"):
            assert np.array_equal(getattr(fused, name), getattr(plain, name)), (period, name)
        assert np.array_equal(fused.crashed_step, plain.crashed_step)
    assert fused.crashed.any() and fused.contacts_total > 0  # the run reached both


def test_candidate_sampling_and_check_points_equal_numpy():
    """car_planner._sample and _check_points (compiled) equal the numpy formulation on the
    planner's own candidates of random cars, with and without a braking prefix: the same samples,
    headings, curvatures, directions, segments and counts, and the same points and mask."""
    from hypothesis import given, settings, strategies as st

    from voroflock_env.dynamics import car_planner as cp

    params = CarParams()
    b = 0.5 * params.wheelbase
    klim = 0.9 * cp._rear_curvature_limit(params)

    @settings(max_examples=60, deadline=None, derandomize=True)
    @given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.sampled_from([0.02, 0.2, 0.8, 2.0]),
           st.sampled_from([(0.03, 0.1), (0.03, 0.0), (0.0, 0.1)]))
    def check(seed, n, scale, margins):
        rng = np.random.default_rng(seed)
        start = np.c_[rng.uniform(-5, 5, (n, 2)), rng.uniform(-4, 4, n)]
        target = start[:, :2] + scale * rng.normal(size=(n, 2))
        c = cp._generate(start, target, b, klim)
        usable = np.flatnonzero(c.ok & np.isfinite(c.K).all(axis=1) & np.isfinite(c.S).all(axis=1))
        rows = rng.choice(usable, min(40, usable.size), replace=False)
        K, S = c.K[rows].copy(), c.S[rows].copy()
        S[:, 0] = np.where(rng.random(rows.size) < 0.4, rng.uniform(0.0, 0.3, rows.size), 0.0)  # braking slot
        brake = S[:, 0] > 0
        got = cp._sample(start[c.car[rows]], K, S, b, 0.015, brake)
        want = ref.sample_candidates(start[c.car[rows]], K, S, b, 0.015, brake)
        for key in ("dir", "seg", "n"):
            np.testing.assert_array_equal(got[key], want[key])
            assert got[key].dtype == want[key].dtype
        pts, mask = cp._check_points(got, b, *margins)
        pts_ref, mask_ref = ref.check_points(want, b, *margins)
        np.testing.assert_array_equal(mask, mask_ref)
        for a, w in ((got["centre"], want["centre"]), (got["heading"], want["heading"]),
                     (got["kappa"], want["kappa"]), (pts, pts_ref)):
            assert a.shape == w.shape and a.tobytes() == w.tobytes()

    check()


def test_probed_membership_equals_full_check():
    """_all_inside with a sparse probe first gives the same rows as testing every point, on
    the planner's candidates against a real safe set (most fail, some pass)."""
    from voroflock_env.dynamics import car_planner as cp
    from voroflock_env.dynamics.fleet import safe_set_oracle
    from voroflock_env.controller import compute_safe_sets

    env = voroflock_env.parallel_env("car-u-trap")
    env.reset(seed=1)
    base = env.unwrapped
    w = base._world
    safe = compute_safe_sets(base.positions, w.nav, w.params)
    inside = safe_set_oracle(safe, w.nav, w.params)
    params = base._cars.car
    b = 0.5 * params.wheelbase
    rng = np.random.default_rng(0)
    n = len(base.positions)
    start = np.c_[base.positions - b * np.c_[np.cos(base.headings), np.sin(base.headings)], base.headings]
    c = cp._generate(start, base.positions + rng.normal(0, 0.6, (n, 2)), b, 0.9 * cp._rear_curvature_limit(params))
    usable = np.flatnonzero(c.ok & np.isfinite(c.K).all(axis=1) & np.isfinite(c.S).all(axis=1))
    rows = rng.choice(usable, 300, replace=False)
    smp = cp._sample(start[c.car[rows]], c.K[rows], c.S[rows], b, 0.015, np.zeros(rows.size, bool))
    pts, mask = cp._check_points(smp, b, 0.03, 0.1)
    full = cp._all_inside(inside, c.car[rows], pts, mask, probe_stride=1)
    probed = cp._all_inside(inside, c.car[rows], pts, mask, probe_stride=8)
    assert 0 < full.sum() < full.size
    np.testing.assert_array_equal(probed, full)


def test_candidate_durations_equal_numpy():
    """car_planner._durations (compiled) equals the numpy formulation on every candidate of
    random cars, moving (a braking prefix) or not, with random steering: times and lengths."""
    from voroflock_env.dynamics import car_planner as cp

    params = CarParams()
    b = 0.5 * params.wheelbase
    klim = 0.9 * cp._rear_curvature_limit(params)
    a = cp.plan_acceleration(params)
    rng = np.random.default_rng(7)
    for n in (1, 5, 17):
        start = np.c_[rng.uniform(-5, 5, (n, 2)), rng.uniform(-4, 4, n)]
        c = cp._generate(start, start[:, :2] + rng.normal(0, 0.5, (n, 2)), b, klim)
        bad = ~(c.ok & np.isfinite(c.K).all(axis=1) & np.isfinite(c.S).all(axis=1))
        c.K[bad], c.S[bad] = 0.0, 0.0
        v0 = np.where(rng.random(n) < 0.5, rng.uniform(-1.5, 1.5, n), 0.0)
        c.S[:, 0] = (v0 * np.abs(v0) / (2 * a))[c.car]
        steer0 = rng.uniform(-params.max_steer, params.max_steer, n)
        got = cp._durations(c, v0, steer0, params, a)
        want = ref.candidate_durations(c, v0, steer0, params, a)
        for g, w in zip(got, want):
            assert g.tobytes() == w.tobytes()
