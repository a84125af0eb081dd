"""Car physics (pymunk bicycle model with tyre forces): speed limit, turning, skid, crashes, contacts."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from voroflock_env.dynamics.car import CarWorld, collision_slop
from voroflock_env.dynamics.car_params import CarParams

BOUNDS = (0.0, 0.0, 60.0, 60.0)
#: Penetration allowed beyond the space's collision slop (m).
PEN_TOL = 1e-3


def speed_controller(v_target, steer, gain=5.0):
    """Batched P speed controller with a fixed steering command (a stand-in for the tracker)."""

    def ctrl(world):
        thr = np.clip(gain * (v_target - world.speeds), -1.0, 1.0)
        return thr, np.full(world.n, float(steer))

    return ctrl


def test_straight_reaches_max_speed_and_no_more():
    p = CarParams()
    w = CarWorld(p, BOUNDS, [], [[5.0, 30.0]], [0.3])
    top = 0.0
    for _ in range(300):  # 3 s
        w.step([1.0], [0.0])
        top = max(top, float(w.speeds[0]))
        assert w.headings[0] == pytest.approx(0.3, abs=1e-9)
    assert top <= p.max_speed + 1e-9
    assert w.speeds[0] == pytest.approx(p.max_speed, rel=0.01)
    v = w.velocities[0]
    assert np.arctan2(v[1], v[0]) == pytest.approx(0.3, abs=1e-9)
    assert abs(w.yaw_rates[0]) < 1e-9
    # Full reverse throttle brakes, then reverses, to the same limit.
    w.step([-1.0], [0.0], 300)
    assert w.speeds[0] == pytest.approx(-p.max_speed, rel=0.01)


def test_low_speed_circle_has_min_turn_radius():
    """At 0.3 m/s (lateral acceleration 0.18 m/s² ≪ grip) the car follows the kinematic circle: R within 2 %."""
    p = CarParams()
    w = CarWorld(p, BOUNDS, [], [[30.0, 30.0]], [0.0])
    ctrl = speed_controller(0.3, 1.0)
    w.step(n_physics_steps=300, controller=ctrl)  # settle
    assert w.steering[0] == pytest.approx(p.max_steer)
    xs = []
    for _ in range(1200):  # > one lap (2π·0.49 / 0.3 ≈ 10 s)
        w.step(controller=ctrl)
        xs.append(w.positions[0])
    xs = np.array(xs)
    centre = 0.5 * (xs.min(axis=0) + xs.max(axis=0))
    r = np.linalg.norm(xs - centre, axis=1)
    assert r.mean() == pytest.approx(p.min_turn_radius, rel=0.02)
    assert r.std() < 0.01 * p.min_turn_radius
    # ω = |v| / R: the centre's velocity has the kinematic sideslip atan(a / r_rear) ≈ 15°.
    assert w.yaw_rates[0] == pytest.approx(np.linalg.norm(w.velocities[0]) / p.min_turn_radius, rel=0.02)


def test_high_speed_low_grip_skids():
    p = CarParams(tyre_grip=0.2)
    w = CarWorld(p, BOUNDS, [], [[5.0, 30.0]], [0.0])
    w.step([1.0], [0.0], 150)
    assert w.speeds[0] == pytest.approx(p.max_speed, rel=0.01)
    w.step([1.0], [1.0], 100)
    kinematic = np.linalg.norm(w.velocities[0]) / p.min_turn_radius
    assert w.yaw_rates[0] < 0.6 * kinematic
    # Sideslip: the velocity is no longer along the heading.
    v = w.velocities[0]
    slip = np.arctan2(v[1], v[0]) - w.headings[0]
    assert abs((slip + np.pi) % (2 * np.pi) - np.pi) > 0.05
    # The same manoeuvre with the default grip does not skid.
    q = CarParams()
    w = CarWorld(q, BOUNDS, [], [[5.0, 30.0]], [0.0])
    w.step([1.0], [0.0], 150)
    w.step([1.0], [1.0], 100)
    assert w.yaw_rates[0] == pytest.approx(np.linalg.norm(w.velocities[0]) / q.min_turn_radius, rel=0.03)


def test_crash_at_inner_corner_of_non_convex_obstacle():
    p = CarParams()
    slop = collision_slop(p)
    l_shape = Polygon([(20, 20), (24, 20), (24, 21), (21, 21), (21, 24), (20, 24)])
    start = np.array([22.0, 22.0])  # inside the convex hull (x + y < 45), outside the L
    assert l_shape.convex_hull.contains(Point(start)) and not l_shape.intersects(Point(start).buffer(CarParams().footprint_radius))
    w = CarWorld(p, BOUNDS, [l_shape], [start], [-3 * np.pi / 4])  # towards the inner corner
    w.step([0.0], [0.0], 50)
    assert not w.crashed[0] and np.allclose(w.positions[0], start)
    crashed_at = None
    for k in range(300):
        w.step([1.0], [0.0])
        assert w.penetration()[0] <= slop + PEN_TOL
        if w.crashed_step[0]:
            assert crashed_at is None
            crashed_at = k
        if crashed_at is not None:
            assert w.crashed[0]
    assert crashed_at is not None
    # It reached the notch: its nose is at the corner (21, 21), far inside the hull.
    assert np.all(w.positions[0] < 21.3)
    frozen = (w.positions, w.headings)
    assert np.all(w.velocities == 0) and w.yaw_rates[0] == 0
    w.step([1.0], [1.0], 100)
    assert np.array_equal(w.positions, frozen[0]) and np.array_equal(w.headings, frozen[1])
    assert w.crashed[0] and not w.crashed_step[0]
    assert w.contacts_total == 0


def test_two_cars_collide_without_crash():
    p = CarParams()
    slop = collision_slop(p)
    w = CarWorld(p, BOUNDS, [], [[20.0, 30.0], [24.0, 30.1]], [0.0, np.pi])
    first = None
    for k in range(300):  # head-on at full speed, then both keep pushing
        w.step([1.0, 1.0], [0.0, 0.0])
        assert w.penetration().max() <= slop + PEN_TOL
        if w.contacts_step and first is None:
            first = k
            assert np.array_equal(w.contacts_per_car_step, [1, 1])
    assert first is not None and w.contacts_total >= 1
    assert not w.crashed.any()
    assert np.all(np.abs(w.speeds) < 0.05)


def test_car_hitting_crashed_car_counts_contact():
    p = CarParams()
    w = CarWorld(p, BOUNDS, [], [[58.0, 30.0], [57.0, 30.0]], [0.0, 0.0])
    w.step([1.0, 0.0], [0.0, 0.0], 200)
    assert list(w.crashed) == [True, False]
    parked = w.positions[0]
    w.step([0.0, 1.0], [0.0, 0.0], 300)
    assert w.contacts_total >= 1 and not w.crashed[1]
    assert np.array_equal(w.positions[0], parked)


@pytest.mark.parametrize("heading,start", [(0.0, (58.0, 30.0)), (np.pi / 2, (30.0, 58.0)), (np.pi, (2.0, 30.0))])
def test_wall_crash(heading, start):
    p = CarParams()
    w = CarWorld(p, BOUNDS, [], [start], [heading])
    hits = 0
    for _ in range(300):
        w.step([1.0], [0.0])
        hits += int(w.crashed_step[0])
        assert w.penetration()[0] <= collision_slop(p) + PEN_TOL
    assert hits == 1 and w.crashed[0]
    assert np.all(w.velocities == 0)
    xy = w.positions[0]
    assert 0.0 < xy[0] < 60.0 and 0.0 < xy[1] < 60.0


def _random_run(seed, steps=200, force_permuted_path=False):
    p = CarParams()
    obstacles = [Polygon([(20, 20), (24, 20), (24, 21), (21, 21), (21, 24), (20, 24)]), Polygon([(8, 8), (10, 8), (9, 10)]),
        Polygon([(15.6, 10), (18, 10), (18, 17), (16.2, 17), (16.2, 12.4), (15.6, 12.4)])]
    g = np.arange(4) * 1.0
    pos = np.stack(np.meshgrid(g + 12.0, g + 12.0), -1).reshape(-1, 2)
    heads = np.random.default_rng(0).uniform(-np.pi, np.pi, len(pos))
    w = CarWorld(p, (10.8, 10.8, 17.0, 17.0), obstacles, pos, heads)
    if force_permuted_path:  # the fancy-indexing path used when cars are not the first records
        w._rec_is_prefix = False
    rng = np.random.default_rng(seed)
    for k in range(steps):
        if k % 10 == 0:
            thr, st = rng.uniform(-0.2, 1, len(pos)), rng.uniform(-1, 1, len(pos))
        w.step(thr, st)
    return w


def test_determinism():
    a, b = _random_run(7), _random_run(7)
    for name in ("positions", "headings", "velocities", "yaw_rates", "steering", "crashed"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.contacts_total == b.contacts_total
    assert a.contacts_total > 0 and a.crashed.any()  # the run did exercise contacts and crashes
    c = _random_run(7, force_permuted_path=True)
    assert np.array_equal(a.positions, c.positions) and np.array_equal(a.velocities, c.velocities)
    d = _random_run(8)
    assert not np.array_equal(a.positions, d.positions)


def test_body_order_and_polygons():
    p = CarParams()
    pos = np.array([[10.0, 10.0], [12.0, 11.0], [14.0, 13.0]])
    heads = np.array([0.0, 1.0, -2.0])
    w = CarWorld(p, BOUNDS, [], pos, heads)
    assert np.array_equal(w.positions, pos) and np.array_equal(w.headings, heads)
    poly = w.car_polygons()
    assert poly.shape == (3, 4, 2)
    assert np.allclose(poly.mean(axis=1), pos)
    assert np.allclose(np.linalg.norm(poly - pos[:, None], axis=2), p.footprint_radius)
    for i, body in enumerate(w.bodies):
        assert tuple(body.position) == tuple(pos[i])


def test_controller_called_every_physics_step():
    p = CarParams()
    w = CarWorld(p, BOUNDS, [], [[10.0, 10.0], [20.0, 20.0]], [0.0, 0.0])
    calls = []

    def ctrl(world):
        calls.append(world.positions.copy())
        return np.ones(world.n), np.zeros(world.n)

    w.step([-1.0, -1.0], [1.0, 1.0], n_physics_steps=7, controller=ctrl)
    assert len(calls) == 7
    assert np.all(w.speeds > 0) and np.allclose(w.steering, 0.0)
