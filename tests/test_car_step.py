"""The car-aware high-level step (voroflock_env.dynamics.car_step) and the ``voronoi-car`` policy.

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


def test_on_integrators_voronoi_car_is_the_voronoi_policy():
    env = parallel_env("paper-fig3")
    obs, _ = env.reset(seed=0)
    a, b = make_policy("voronoi"), make_policy("voronoi-car")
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
    policy = make_policy("voronoi-car")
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
