"""The car-aware high-level step (voroflock_env.dynamics.car_step) and the ``voronoi:car*`` presets.

Properties on random flocks and headings the test does not choose: every chosen target is a
point of W_i ∩ B_{u_max}(p_i) whose f (plus the tracking allowance) is below f(p_i) − ε, the
env's planner finds a manoeuvre to it, a car with no such point stays where it is, and on the
physics cars never leave W_i, crash or touch.
"""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from baselines.evaluation.gap_report import as_dynamics
from baselines.policies.registry import make_policy
from voroflock_env import parallel_env
from voroflock_env.controller import ControllerParams, flock_step
from voroflock_env.dynamics.car_params import CarParams
from voroflock_env.dynamics.car_planner import plan_manoeuvres
from voroflock_env.dynamics.car_step import TRACKING_TOLERANCE, car_aware_targets
from voroflock_env.dynamics.fleet import safe_set_oracle
from voroflock_env.navigation import NavigationFunction


def _flock(rng, nav, n=12, spacing=0.9):
    pts = []
    while len(pts) < n:
        q = rng.uniform(1.0, 1.0 + spacing * np.sqrt(n) * 1.5, 2)
        i, j = nav.cell_index(q[None])
        if nav.clearance_grid[i[0], j[0]] > 0.5 and all(np.linalg.norm(q - x) > spacing * 0.7 for x in pts):
            pts.append(q)
    return np.array(pts)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_targets_are_reachable_descending_points_of_W(seed):
    rng = np.random.default_rng(seed)
    nav = NavigationFunction((0.0, 0.0, 12.0, 12.0), (11.0, 3.0),
                             obstacles=[Polygon([(6.0, 1.0), (7.0, 1.0), (7.0, 5.0), (6.0, 5.0)])])
    car = CarParams()
    params = ControllerParams(radius=round(car.footprint_radius + 0.005, 3), u_max=0.3)
    p = _flock(rng, nav)
    headings = rng.uniform(-np.pi, np.pi, len(p))  # many cars face away from their target
    poses = np.concatenate([p, headings[:, None]], axis=1)
    step = flock_step(p, nav, params)
    inside = safe_set_oracle(step.safe_sets, nav, params)
    out = car_aware_targets(step, poses, np.zeros(len(p)), np.zeros(len(p)), inside, nav, params, car)
    got = out.reachable
    assert got.any()
    q = out.targets
    # stays where nothing fits; otherwise a real move inside W_i and B_umax
    assert np.array_equal(q[~got], p[~got])
    assert np.all(np.linalg.norm(q[got] - p[got], axis=1) <= params.u_max + 1e-12)
    assert inside(np.flatnonzero(got), q[got][:, None, :]).all()
    f, grad = nav.value_and_gradient(q)
    allowance = TRACKING_TOLERANCE * np.linalg.norm(grad, axis=1)
    strict = out.strict
    assert not (strict & ~got).any() and strict.any()
    # first tier: f falls wherever within the tracking tolerance the car stops; second: at q
    assert np.all(f[strict] + allowance[strict] < step.f_before[strict] - params.epsilon)
    assert np.all(f[got] < step.f_before[got] - params.epsilon)
    # the env's planner, asked for the same targets, finds the manoeuvres
    plans = plan_manoeuvres(poses, np.zeros(len(p)), q, inside, car, margin=0.03)
    assert plans.feasible[got].all()
    # the paper's point, when it is reachable, is kept
    paper = plan_manoeuvres(poses, np.zeros(len(p)), step.next_positions, inside, car, margin=0.03)
    f_paper, g_paper = nav.value_and_gradient(step.next_positions)
    descends = f_paper + TRACKING_TOLERANCE * np.linalg.norm(g_paper, axis=1) < step.f_before - params.epsilon
    keep = paper.feasible & descends & step.feasible & (np.linalg.norm(step.next_positions - p, axis=1) > 0.01)
    assert out.paper_reachable[keep].all() and out.strict[keep].all()
    assert np.array_equal(q[keep], step.next_positions[keep])


def test_car_in_contact_has_no_target_and_stays():
    nav = NavigationFunction((0.0, 0.0, 10.0, 10.0), (9.0, 9.0))
    car = CarParams()
    params = ControllerParams(radius=0.3)
    p = np.array([[3.0, 3.0], [3.5, 3.0], [6.0, 6.0]])  # the first two closer than 2r: no W_i
    step = flock_step(p, nav, params, validate=False)
    poses = np.concatenate([p, np.zeros((3, 1))], axis=1)
    out = car_aware_targets(step, poses, np.zeros(3), np.zeros(3), safe_set_oracle(step.safe_sets, nav, params),
                            nav, params, car)
    assert not out.reachable[:2].any()
    assert np.array_equal(out.targets[:2], p[:2])
    assert out.reachable[2]


@pytest.mark.parametrize("name", ["voronoi:car", "voronoi:car-yield", "voronoi:car-queue"])
def test_on_integrators_voronoi_car_is_the_voronoi_policy(name):
    env = parallel_env("paper-fig3")
    obs, _ = env.reset(seed=0)
    a, b = make_policy("voronoi:paper"), make_policy(name)
    a.reset(env, 0)
    b.reset(env, 0)
    pa, pb = a.predict(obs), b.predict(obs)
    assert all(np.array_equal(pa[k], pb[k]) for k in pa)


def test_voronoi_car_on_the_physics_keeps_every_car_inside_its_W():
    """A few control periods of 20 pymunk cars on a random map: no car leaves the W_i it was given
    (checked on the recorded physics trajectory), no crash, no contact, and f never rises by more
    than the tracking allowance."""
    sc = as_dynamics("random", "car")
    env = parallel_env(sc)
    obs, _ = env.reset(seed=3)
    policy = make_policy("voronoi:car")
    policy.reset(env, 3)
    nav = env.unwrapped.navigation_function
    for _ in range(6):
        f_before = nav.value(env.unwrapped.positions)
        obs, rew, term, trunc, info = env.step(policy.predict(obs))
        f_after = nav.value(env.unwrapped.positions)
        for a in env.possible_agents:
            assert not info[a]["left_safe_set"] and not info[a]["crashed"] and info[a]["car_contacts"] == 0
        assert np.all(f_after <= f_before + TRACKING_TOLERANCE + 1e-9)
        assert policy.last_targets.reachable.any()


def _packed_flock(rng, nav, radius, n=14):
    """n cars at least 2r + 1 cm apart, drawn densely into a 3 m square of free ground (a crowd)."""
    pts = []
    while len(pts) < n:
        q = rng.uniform(1.5, 4.5, 2)
        i, j = nav.cell_index(q[None])
        if nav.clearance_grid[i[0], j[0]] > 0.5 and all(np.linalg.norm(q - x) > 2 * radius + 0.01 for x in pts):
            pts.append(q)
    return np.array(pts)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_yielding_cars_make_room_for_downhill_neighbours(seed):
    """Step 5: only cars with no reachable descent yield; a yielding car's target is reachable,
    inside W_i and farther from every downhill neighbour closer than 2r + 2·gap; every other
    car's target is the one without yielding."""
    from voroflock_env.dynamics.car_planner import STAY_RADIUS
    rng = np.random.default_rng(seed)
    nav = NavigationFunction((0.0, 0.0, 12.0, 12.0), (11.0, 3.0),
                             obstacles=[Polygon([(6.0, 1.0), (7.0, 1.0), (7.0, 5.0), (6.0, 5.0)])])
    car = CarParams()
    params = ControllerParams(radius=round(car.footprint_radius + 0.005, 3), u_max=0.3)
    p = _packed_flock(rng, nav, params.radius)
    n = len(p)
    poses = np.concatenate([p, rng.uniform(-np.pi, np.pi, n)[:, None]], axis=1)
    step = flock_step(p, nav, params, validate=False)
    inside = safe_set_oracle(step.safe_sets, nav, params)
    gap = 0.1
    plain = car_aware_targets(step, poses, np.zeros(n), np.zeros(n), inside, nav, params, car)
    out = car_aware_targets(step, poses, np.zeros(n), np.zeros(n), inside, nav, params, car, yield_gap=gap)
    assert not plain.yielded.any()
    assert np.array_equal(out.reachable, plain.reachable)
    assert np.array_equal(out.targets[out.reachable], plain.targets[out.reachable])
    y = out.yielded
    assert not (y & out.reachable).any()
    still = ~out.reachable & ~y
    assert np.array_equal(out.targets[still], p[still])
    if not y.any():
        pytest.skip("no car of this packing is stuck behind a downhill neighbour")
    q = out.targets[y]
    assert inside(np.flatnonzero(y), q[:, None, :]).all()
    plans = plan_manoeuvres(poses[y], np.zeros(y.sum()), q, lambda r, pts: inside(np.flatnonzero(y)[r], pts), car,
                            margin=0.03)
    assert plans.feasible.all()
    for k, i in enumerate(np.flatnonzero(y)):
        d_now = np.linalg.norm(p - p[i], axis=1)
        downhill = (d_now < 2 * params.radius + 2 * gap) & (step.f_before < step.f_before[i])
        downhill[i] = False
        assert downhill.any()
        assert np.all(np.linalg.norm(p[downhill] - q[k], axis=1) > d_now[downhill] + STAY_RADIUS)


def test_yielding_is_used_somewhere_on_packed_flocks():
    """The skip above is not the rule: over these packings some car yields."""
    car = CarParams()
    params = ControllerParams(radius=round(car.footprint_radius + 0.005, 3), u_max=0.3)
    nav = NavigationFunction((0.0, 0.0, 12.0, 12.0), (11.0, 3.0),
                             obstacles=[Polygon([(6.0, 1.0), (7.0, 1.0), (7.0, 5.0), (6.0, 5.0)])])
    total = 0
    for seed in range(4):
        rng = np.random.default_rng(seed)
        p = _packed_flock(rng, nav, params.radius)
        n = len(p)
        poses = np.concatenate([p, rng.uniform(-np.pi, np.pi, n)[:, None]], axis=1)
        step = flock_step(p, nav, params, validate=False)
        out = car_aware_targets(step, poses, np.zeros(n), np.zeros(n), safe_set_oracle(step.safe_sets, nav, params),
                                nav, params, car, yield_gap=0.1)
        total += int(out.yielded.sum())
    assert total > 0


def _holding_crowd(seed):
    """A jam: cars on a hexagonal lattice 2r + 1–3 cm apart (jittered, random headings, random
    rows and columns) in front of a 1.6 m gap in a wall, and the car-aware step's inputs there."""
    rng = np.random.default_rng(seed)
    walls = [Polygon([(6.0, 0.0), (7.0, 0.0), (7.0, 5.2), (6.0, 5.2)]),
             Polygon([(6.0, 6.8), (7.0, 6.8), (7.0, 12.0), (6.0, 12.0)])]
    nav = NavigationFunction((0.0, 0.0, 12.0, 12.0), (10.0, 6.0), obstacles=walls, connectivity=(4, 8)[seed % 2])
    car = CarParams()
    params = ControllerParams(radius=round(car.footprint_radius + 0.005, 3), u_max=0.3)
    pitch = 2 * params.radius + rng.uniform(0.01, 0.03)
    rows, cols = rng.integers(3, 6), rng.integers(3, 5)
    p = np.array([[5.7 - pitch * (c + 0.5 * (r % 2)), 6.0 + pitch * 0.87 * (r - rows // 2)]
                  for r in range(rows) for c in range(cols)]) + rng.uniform(-0.004, 0.004, (rows * cols, 2))
    poses = np.concatenate([p, rng.uniform(-np.pi, np.pi, len(p))[:, None]], axis=1)
    step = flock_step(p, nav, params, validate=False)
    return nav, car, params, p, poses, step, safe_set_oracle(step.safe_sets, nav, params)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_holding_cars_never_close_in_on_a_stuck_downhill_neighbour(seed):
    """Step 4b: a car that moves to a descent never gets closer to a stuck downhill neighbour
    within 2r + 2·gap (stuck: no target in the end, held cars included); its target is still a
    reachable descent inside W_i; a car with no such neighbour keeps the target it had without
    holding; every held or stuck car stands or yields (away from its downhill neighbours)."""
    from voroflock_env.dynamics.car_planner import STAY_RADIUS
    nav, car, params, p, poses, step, inside = _holding_crowd(seed)
    n, gap = len(p), 0.1
    zeros = np.zeros(n)
    free = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, yield_gap=gap)
    out = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, yield_gap=gap, hold=True)
    stuck = ~out.reachable
    assert np.all(stuck >= ~free.reachable)  # holding only ever removes targets
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    guard = (dist < 2 * params.radius + 2 * gap) & (step.f_before[None, :] < step.f_before[:, None]) & stuck[None, :]
    np.fill_diagonal(guard, False)
    movers = np.flatnonzero(out.reachable)
    q = out.targets[movers]
    for k, i in enumerate(movers):
        assert np.all(np.linalg.norm(p[guard[i]] - q[k], axis=1) >= dist[i, guard[i]])
        if not guard[i].any():
            assert np.array_equal(q[k], free.targets[i])
    assert inside(movers, q[:, None, :]).all()
    assert np.all(nav.value(q) < step.f_before[movers] - params.epsilon)
    plans = plan_manoeuvres(poses[movers], zeros[movers], q, lambda r, pts: inside(movers[r], pts), car, margin=0.03)
    assert plans.feasible.all()
    for i in np.flatnonzero(stuck):
        if out.yielded[i]:
            downhill = (dist[i] < 2 * params.radius + 2 * gap) & (step.f_before < step.f_before[i])
            downhill[i] = False
            assert np.all(np.linalg.norm(p[downhill] - out.targets[i], axis=1) > dist[i, downhill] + STAY_RADIUS)
        else:
            assert np.array_equal(out.targets[i], p[i])


def test_holding_happens_in_jams():
    """The hold above is not vacuous: over these jams some car with a descent of its own is held."""
    held = 0
    for seed in range(6):
        nav, car, params, p, poses, step, inside = _holding_crowd(seed)
        zeros = np.zeros(len(p))
        free = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, yield_gap=0.1)
        out = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, yield_gap=0.1, hold=True)
        held += int((free.reachable & ~out.reachable).sum())
    assert held > 0


def _alignment(heading, grad):
    """cos of the angle between a heading (rad) and −∇f, (K,) from (K,) and (K, 2)."""
    g = np.asarray(grad, float)
    return -(np.cos(heading) * g[:, 0] + np.sin(heading) * g[:, 1]) / np.linalg.norm(g, axis=1)


@pytest.mark.parametrize("seed", range(12))
def test_turning_cars_end_better_aligned_with_the_descent(seed):
    """Step 6: only cars that reach none of W_i's descent points (not held ones) and do not
    yield turn; a turning car's target is reachable inside W_i, and the planned end heading
    there points down −∇f better than the car does now by TURN_MIN_GAIN; every other car's
    target is the one without turning."""
    from voroflock_env.controller import Terrain
    from voroflock_env.dynamics.car_step import TURN_MIN_GAIN
    nav, car, params, p, poses, step, inside = _holding_crowd(seed)
    n = len(p)
    zeros = np.zeros(n)
    kw = dict(yield_gap=0.1, hold=True)
    base = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, **kw)
    out = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, turn=True, **kw)
    t = out.turned
    assert not base.turned.any() and not (t & (out.reachable | out.yielded)).any()
    assert np.array_equal(out.targets[~t], base.targets[~t])
    assert np.array_equal(base.targets[t], p[t])  # only cars that would have stood
    plain = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car)
    assert not (t & plain.reachable).any()  # ... and not because they were held
    if not t.any():
        pytest.skip("no car of this jam turns")
    rows = np.flatnonzero(t)
    q = out.targets[t]
    assert inside(rows, q[:, None, :]).all()
    plans = plan_manoeuvres(poses[t], zeros[t], q, lambda r, pts: inside(rows[r], pts), car, margin=0.03)
    assert plans.feasible.all()
    terrain = Terrain(nav, step.safe_sets.maps)
    _, g_end = terrain.value_and_gradient(q, rows)
    _, g_now = terrain.value_and_gradient(p[t], rows)
    end = plans.heading[np.arange(len(rows)), plans.n_points - 1]
    assert np.all(_alignment(end, g_end) > _alignment(poses[t, 2], g_now) + TURN_MIN_GAIN)


def test_turning_happens_in_jams():
    """The skip above is not the rule: over these jams some car turns."""
    turned = 0
    for seed in range(6):
        nav, car, params, p, poses, step, inside = _holding_crowd(seed)
        zeros = np.zeros(len(p))
        out = car_aware_targets(step, poses, zeros, zeros, inside, nav, params, car, yield_gap=0.1, hold=True,
                                turn=True)
        turned += int(out.turned.sum())
    assert turned > 0


@pytest.mark.parametrize("name", ["voronoi:car-yield", "voronoi:car-queue"])
def test_voronoi_car_yield_on_the_physics_keeps_every_car_inside_its_W(name):
    """voronoi-car-yield / -queue on a jam: nine cars packed 2r + 3 cm apart in front of
    car-corridor's gap (within the yielding range).  Cars yield, and on the recorded physics none
    leaves the W_i it was given, crashes or touches another."""
    from voroflock_env.scenario import load_scenario
    base = load_scenario("car-corridor")
    pitch = 2 * base.vehicles.radius + 0.03
    start = [[13.0 - pitch * (c + 0.5 * (r % 2)), 8.0 + pitch * 0.87 * (r - 1)] for r in range(3) for c in range(3)]
    env = parallel_env(base.with_overrides({"vehicles.count": 9, "vehicles.start.region": None,
                                            "vehicles.start.spacing": None, "vehicles.start.positions": start}))
    obs, _ = env.reset(seed=0)
    policy = make_policy(name)
    policy.reset(env, 0)
    yielded = 0
    for _ in range(6):
        obs, rew, term, trunc, info = env.step(policy.predict(obs))
        yielded += int(policy.last_targets.yielded.sum())
        for a in env.possible_agents:
            assert not info[a]["left_safe_set"] and not info[a]["crashed"] and info[a]["car_contacts"] == 0
    assert yielded > 0
