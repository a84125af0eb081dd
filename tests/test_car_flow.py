"""Flowing car motion (``dynamics.motion: flow``): plans that end a period moving, and launches.

The guarantee under test: a car may carry speed into the next period only where its braking
path lies inside this period's W_i and within the braking room of its end point, the radius of
a disc that lies in the *next* period's W_i whatever the other cars do inside their own W_j.
So the next period can always stop inside its new safe set.  Tested on random flocks the test
does not choose (the room's disc against W_i(k+1) computed at random end points), on the planner
and tracker (kinematic and pymunk), and on the env's physics.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from baselines.evaluation.gap_report import as_dynamics
from baselines.policies.registry import make_policy
from voroflock_env import ConfigError, parallel_env
from voroflock_env.scenario import load_scenario
from voroflock_env.controller import ControllerParams, compute_safe_sets, ray_extent
from voroflock_env.dynamics.car import CarWorld
from voroflock_env.dynamics.car_kinematic import KinematicCars
from voroflock_env.dynamics.car_params import CarParams
from voroflock_env.dynamics.car_planner import plan_acceleration, plan_manoeuvres
from voroflock_env.dynamics.car_step import TRACKING_TOLERANCE
from voroflock_env.dynamics.car_tracker import drive_to_targets
from voroflock_env.dynamics.fleet import braking_room_oracle
from voroflock_env.navigation import NavigationFunction

CAR = CarParams(control_period=1.0)


def _open_nav():
    return NavigationFunction((-20.0, -20.0, 20.0, 20.0), (15.0, 15.0), obstacles=[])


@pytest.mark.parametrize("seed", range(4))
def test_braking_room_disc_lies_in_the_next_safe_set(seed):
    """Every car ends the period at a random point of its W_i(k) (on the boundary or deep inside);
    at the new positions, W_i(k+1) contains the disc of radius room_i(q_i) around q_i."""
    rng = np.random.default_rng(seed)
    nav = _open_nav()
    params = ControllerParams(d=rng.uniform(0.6, 1.2), R=rng.uniform(1.5, 3.0), radius=rng.uniform(0.1, 0.25),
                              u_max=1.0, safety_margin=rng.choice([1e-6, 0.01]))
    n = 25
    spread = rng.uniform(2.0, 5.0)
    p = rng.uniform(-spread, spread, (n, 2))
    keep = [0]
    for i in range(1, n):  # no two cars in contact
        if np.min(np.linalg.norm(p[keep] - p[i], axis=1)) > 2 * params.radius + 0.05:
            keep.append(i)
    p = p[keep]
    n = len(p)
    safe = compute_safe_sets(p, nav, params)
    room = braking_room_oracle(safe, params)
    for trial in range(6):
        ang = rng.uniform(-np.pi, np.pi, n)
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        ext = ray_extent(safe, np.arange(n), dirs[:, None, :], nav, params)[:, 0]
        frac = rng.choice([0.999, 0.9, rng.uniform(0.0, 1.0)], size=n)
        q = p + (np.maximum(ext - 2 * params.safety_margin, 0.0) * frac)[:, None] * dirs
        rho = room(np.arange(n), q[:, None, :])[:, 0]
        assert np.all(rho >= 0.0)
        nxt = compute_safe_sets(q, nav, params)
        probe = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
        pd = np.broadcast_to(np.stack([np.cos(probe), np.sin(probe)], axis=1), (n, probe.size, 2))
        ext_next = ray_extent(nxt, np.arange(n), pd, nav, params)
        assert np.all(ext_next >= rho[:, None] - 1e-9), (trial, np.min(ext_next - rho[:, None]))
    # the room is not vacuous: cars deep inside their cells may carry speed
    assert np.mean(room(np.arange(n), p[:, None, :])[:, 0] > 0.05) > 0.3


def _straight_case(world_cls, wall_x=None):
    w = world_cls(CAR, [[0.0, 0.0]], [0.0]) if world_cls is KinematicCars else \
        CarWorld(CAR, (-10.0, -10.0, 30.0, 30.0), [], np.array([[0.0, 0.0]]), np.array([0.0]))
    W = box(-0.5, -0.6, 3.0 if wall_x is None else wall_x, 0.6)
    inside = (lambda rows, pts: np.stack([shapely.contains_xy(W, pts[k, :, 0], pts[k, :, 1])
                                          for k in range(len(rows))]))
    return w, W, inside


@pytest.mark.parametrize("world_cls", [KinematicCars, CarWorld])
def test_flowing_plan_ends_moving_and_the_next_plan_launches(world_cls):
    """Two periods towards targets ahead: the first ends moving near its target (the profile
    arrives at the period's end), the second starts from the moving state (a launch), and the
    executed centre stays inside W throughout."""
    w, W, inside = _straight_case(world_cls)
    room = lambda rows, pts: np.full(pts.shape[:2], 1.0)  # noqa: E731 - plenty of room
    res = drive_to_targets(w, np.array([[0.6, 0.1]]), inside, CAR, braking_room=room)
    pl = res["plans"]
    assert pl.feasible[0] and pl.end_speed[0] > 0.0 and not pl.launch[0]
    assert pl.duration[0] == pytest.approx(CAR.control_period)
    v1 = float(w.speeds[0])
    assert v1 > 0.5 * pl.end_speed[0]  # still moving at the period's end
    assert res["error"][0] < TRACKING_TOLERANCE and res["steps_outside"][0] == 0
    res2 = drive_to_targets(w, np.array([[1.2, 0.15]]), inside, CAR, braking_room=room)
    pl2 = res2["plans"]
    assert pl2.feasible[0] and pl2.launch[0]
    assert res2["error"][0] < TRACKING_TOLERANCE and res2["steps_outside"][0] == 0
    traj = np.concatenate([res["trajectory"][:, 0], res2["trajectory"][:, 0]])
    assert shapely.contains_xy(W, traj[:, 0], traj[:, 1]).all()


def test_flow_end_speed_respects_the_wall_and_the_room():
    """The braking path must fit inside W along the end tangent and within the room: a wall
    just past the target or a small room lowers the end speed (or stops the plan)."""
    a = plan_acceleration(CAR)
    pose = np.zeros((1, 3))
    target = np.array([[0.7, 0.0]])  # feasible stop to stop in the 1 s period (0.94 s)
    margin = 0.03
    free = plan_manoeuvres(pose, [0.0], target, _straight_case(KinematicCars)[2], CAR,
                           braking_room=lambda r, q: np.full(q.shape[:2], 1.0))
    v_free = free.end_speed[0]
    assert v_free > 0.5  # 0.7 m in 1 s: a brisk cruise
    ends = []
    for wall in (0.72 + margin, 0.75 + margin, 0.9):
        _, _, inside = _straight_case(KinematicCars, wall_x=wall)
        pl = plan_manoeuvres(pose, [0.0], target, inside, CAR, braking_room=lambda r, q: np.full(q.shape[:2], 1.0))
        assert pl.feasible[0]
        # the braking path plus the margin ends before the wall
        assert 0.7 + pl.end_speed[0] ** 2 / (2 * a) + margin <= wall + 1e-9
        assert pl.end_speed[0] <= v_free + 1e-12
        ends.append(pl.end_speed[0])
    assert 0.0 < ends[0] < ends[1] < ends[2] == v_free  # slower where the wall is nearer
    for rho in (0.0, 0.035, 0.06):
        pl = plan_manoeuvres(pose, [0.0], target, _straight_case(KinematicCars)[2], CAR,
                             braking_room=lambda r, q, rho=rho: np.full(q.shape[:2], rho))
        assert pl.end_speed[0] == 0.0 or pl.end_speed[0] ** 2 / (2 * a) + margin <= rho + 1e-9
        if rho <= margin:
            assert pl.end_speed[0] == 0.0 and pl.duration[0] < CAR.control_period
    # without the room oracle the plan stops, as the paper's hierarchy does
    stop = plan_manoeuvres(pose, [0.0], target, _straight_case(KinematicCars)[2], CAR)
    assert stop.end_speed[0] == 0.0 and not stop.launch[0]


def test_moving_car_without_a_fitting_plan_brakes_inside_W():
    """A car launched fast towards a target that W does not allow: it brakes straight and stops
    inside W (the next period's fallback the room guarantees)."""
    w, W, inside = _straight_case(CarWorld, wall_x=1.6)
    room = lambda rows, pts: np.full(pts.shape[:2], 1.0)  # noqa: E731
    drive_to_targets(w, np.array([[0.7, 0.0]]), inside, CAR, braking_room=room)
    assert w.speeds[0] > 0.1
    res = drive_to_targets(w, np.array([[1.0, 1.5]]), inside, CAR, braking_room=room)  # outside W
    assert not res["feasible"][0]
    assert abs(w.speeds[0]) < 0.02 and res["steps_outside"][0] == 0


@pytest.mark.parametrize("policy_name", ["voronoi:car", "voronoi:paper"])
def test_flowing_cars_on_the_physics_stay_inside_their_W(policy_name):
    """20 pymunk cars on a random map with ``dynamics.motion: flow``: no car leaves the W_i it was
    given, none crashes or touches another, and cars carry speed across periods."""
    sc = as_dynamics("random", "car").with_overrides({"dynamics.motion": "flow"})
    env = parallel_env(sc)
    obs, _ = env.reset(seed=5)
    policy = make_policy(policy_name)
    policy.reset(env, 5)
    nav = env.unwrapped.navigation_function
    moving = 0
    for _ in range(7):
        f_before = nav.value(env.unwrapped.positions)
        obs, rew, term, trunc, info = env.step(policy.predict(obs))
        for a in env.possible_agents:
            assert not info[a]["left_safe_set"] and not info[a]["crashed"] and info[a]["car_contacts"] == 0
        if policy_name == "voronoi:car":
            assert np.all(nav.value(env.unwrapped.positions) <= f_before + TRACKING_TOLERANCE + 1e-9)
        moving += int(np.sum(np.abs(env.unwrapped.speeds) > 0.01))
    assert moving > 0


def test_motion_field_is_validated_and_round_trips():
    sc = load_scenario("car-random")
    assert sc.dynamics.motion == "stop"
    flow = sc.with_overrides({"dynamics.motion": "flow"})
    assert flow.dynamics.motion == "flow" and flow.to_dict()["dynamics"]["motion"] == "flow"
    with pytest.raises(ConfigError, match="dynamics.motion"):
        sc.with_overrides({"dynamics.motion": "glide"})
