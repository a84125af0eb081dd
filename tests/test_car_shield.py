"""The tracker's safety shield: a car whose stopping arc is about to leave W_i brakes, so the
physics never carries a centre outside W_i even where the tracking error exceeds the planner's
margin (the case it exists for: a max-curvature reverse-then-forward manoeuvre that drifted 4 cm
off its plan, 3 cm being the margin).

The planner is run with ``margin=0`` here: its plans touch W_i's boundary, so any tracking
error towards it would leave W_i without the shield (the same test drives them without it too)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import MultiPoint, Point, Polygon, box

from voroflock_env.dynamics.car import CarWorld
from voroflock_env.dynamics.car_params import CarParams
from voroflock_env.dynamics.car_tracker import SHIELD_DIRECTIONS, drive_to_targets, shield_tables

BOUNDS = (-10.0, -10.0, 40.0, 40.0)
SEEDS = range(40)  # 800 manoeuvres per tyre


def _oracle(polys):
    def inside(rows, points):
        return np.stack([shapely.contains_xy(polys[r], points[k, :, 0], points[k, :, 1]) for k, r in enumerate(rows)])

    return inside


def _extent(polys, centres):
    """Distance along each ray from centres[r] to the first crossing of polys[r]'s boundary."""

    def extent(rows, dirs):
        out = np.empty(dirs.shape[:2])
        for k, r in enumerate(rows):
            xy = np.asarray(polys[r].exterior.coords)
            a, e = xy[:-1], np.diff(xy, axis=0)  # edges a + s·e, s in [0, 1]
            c, u = centres[r], dirs[k]
            den = u[:, None, 0] * e[None, :, 1] - u[:, None, 1] * e[None, :, 0]
            w = a[None] - c
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
                s = (w[..., 0] * u[:, None, 1] - w[..., 1] * u[:, None, 0]) / den
            hit = (den != 0) & (t > 0) & (s >= 0) & (s <= 1)
            out[k] = np.where(hit, t, np.inf).min(axis=1)
        return out

    return extent


def _tight_cases(rng, n):
    """n cars 3 m apart, random headings, each with a W like the env's: a random convex polygon
    (0.3–0.9 m around the car), for half of them less a rotated box obstacle whose corner or face
    reaches into it; a target near W's boundary, ahead, beside or behind the car."""
    pos = np.array([[3.0 * (i % 5), 3.0 * (i // 5)] for i in range(n)], float)
    head = rng.uniform(-np.pi, np.pi, n)
    polys, tgt = [], np.empty((n, 2))
    for i in range(n):
        ang = rng.uniform(0, 2 * np.pi, 12)
        r = rng.uniform(0.3, 0.9, ang.size)
        poly = MultiPoint(pos[i] + r[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)).convex_hull
        poly = poly.union(Point(*pos[i]).buffer(0.25))  # room for the car
        if rng.random() < 0.5:
            while True:
                a = rng.uniform(0, 2 * np.pi)
                box_ = affinity.rotate(box(0, -0.3, 0.6, 0.3), rng.uniform(0, 360), origin=(0, 0))
                box_ = affinity.translate(box_, *(pos[i] + rng.uniform(0.3, 0.7) * np.array([np.cos(a), np.sin(a)])))
                if box_.distance(Point(*pos[i])) >= 0.2:
                    break
            poly = poly.difference(box_)
            if poly.geom_type != "Polygon":
                poly = next(g for g in poly.geoms if g.contains(Point(*pos[i])))
        polys.append(poly)
        bear = head[i] + rng.uniform(-2.5, 2.5)
        reach = _extent([poly], pos[i:i + 1])(np.array([0]), np.array([[[np.cos(bear), np.sin(bear)]]]))[0, 0]
        tgt[i] = pos[i] + rng.uniform(0.6, 0.95) * reach * np.array([np.cos(bear), np.sin(bear)])
    return pos, head, tgt, polys


def _drive(seed, shield, n=20, stiffness=40.0):
    rng = np.random.default_rng(seed)
    p = CarParams(control_period=2.0, cornering_stiffness=stiffness)
    pos, head, tgt, polys = _tight_cases(rng, n)
    w = CarWorld(p, BOUNDS, [], pos, head)
    res = drive_to_targets(w, tgt, _oracle(polys), p, margin=0.0,
                           shield_table=shield_tables(pos, _extent(polys, pos)) if shield else None)
    traj = res["trajectory"]  # (T+1, N, 2)
    outside = np.array([(~shapely.contains_xy(polys[i], traj[:, i, 0], traj[:, i, 1])).sum() for i in range(n)])
    return res, outside


@pytest.mark.parametrize("stiffness", [40.0, 20.0])  # the default tyres, and tyres that slide twice as far
def test_shield_keeps_every_centre_inside_w(stiffness):
    """Plans without a tracking margin, driven by the physics with the shield: no recorded
    centre of any car ever leaves its W (exact polygon test at every physics step), and the
    env's own excursion measure agrees; without the shield the same plans do leave W (the
    physics' tracking error), and the shield halted at least those cars, short of their targets."""
    left = halted = feasible = 0
    for seed in SEEDS:
        res, outside = _drive(seed, shield=True, stiffness=stiffness)
        assert outside.sum() == 0, (seed, np.flatnonzero(outside))
        assert (res["steps_outside"] == 0).all() and (res["excursion"] == 0).all()
        assert (res["error"][res["shielded"]] > 0).all()
        halted += int(res["shielded"].sum())
        feasible += int(res["feasible"].sum())
        _, outside = _drive(seed, shield=False, stiffness=stiffness)
        left += int((outside > 0).sum())
    assert feasible >= 0.8 * 20 * len(SEEDS)  # most cars did drive a plan
    assert left >= 3 and halted >= left


def test_shield_tables_are_conservative():
    """Every point the shield's rule accepts (nearer the centre than its sector's bound, the
    kernel's test) lies inside W, for random convex W (``shield_tables`` is exact there: the
    chord between two rays; W_i is convex but where obstacles cut it), and the bound is tight."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        ang = np.linspace(0, 2 * np.pi, int(rng.integers(3, 30)), endpoint=False) + rng.uniform(0, 1)
        r = rng.uniform(0.2, 1.0, ang.size)
        poly = Polygon(r[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1))
        if not poly.is_valid or not poly.contains(Point(0, 0)):
            continue
        poly = poly.convex_hull
        table = shield_tables(np.zeros((1, 2)), _extent([poly], np.zeros((1, 2))))
        q = rng.uniform(-1, 1, (4000, 2))
        d = np.linalg.norm(q, axis=1)
        j = np.floor(np.arctan2(q[:, 1], q[:, 0]) * (SHIELD_DIRECTIONS / (2 * np.pi))).astype(int) % SHIELD_DIRECTIONS
        accepted = d < table[0, j]
        assert shapely.contains_xy(poly, q[accepted, 0], q[accepted, 1]).all()
        assert accepted.sum() > 0.9 * shapely.contains_xy(poly, q[:, 0], q[:, 1]).sum()  # and not much smaller


@pytest.mark.parametrize("scenario", ["car-forest", "car-u-trap", "car-random"])
def test_env_shield_table_is_inside_the_safe_sets(scenario):
    """The env's table (``fleet.shield_table``: exact sector bounds of the half-planes and the
    disc, visibility rays across each sector where obstacles cut W_i): every point it accepts,
    at random directions and distances in every sector, is inside W_i by the env's own oracle,
    on random flocks (the cars pushed together so that the Voronoi cells are tight and some
    cars are near obstacles)."""
    import voroflock_env
    from voroflock_env.controller import compute_safe_sets
    from voroflock_env.dynamics.car_tracker import SHIELD_DIRECTIONS
    from voroflock_env.dynamics.fleet import safe_set_oracle, shield_table

    rng = np.random.default_rng(11)
    near_rows = 0
    for seed in range(3):
        env = voroflock_env.parallel_env(scenario)
        env.reset(seed=seed)
        base = env.unwrapped
        w = base._world
        p = base.positions
        p = p.mean(axis=0) + 0.8 * (p - p.mean(axis=0)) + rng.normal(0, 0.05, p.shape)  # tighter, jittered
        p = p[w.nav.value(p) < np.inf]
        safe = compute_safe_sets(p, w.nav, w.params)
        table = shield_table(safe, w.nav, w.params)
        inside = safe_set_oracle(safe, w.nav, w.params)
        n = len(p)
        th = rng.uniform(0, 2 * np.pi, (n, 4000))
        j = np.floor(th * (SHIELD_DIRECTIONS / (2 * np.pi))).astype(int) % SHIELD_DIRECTIONS
        d = rng.uniform(0, 1, th.shape) * np.take_along_axis(table, j, axis=1)
        q = p[:, None, :] + d[..., None] * np.stack([np.cos(th), np.sin(th)], axis=-1)
        ok = np.take_along_axis(table, j, axis=1) > 0
        got = inside(np.arange(n), q)
        assert got[ok].all(), np.flatnonzero(~got.all(axis=1))
        near_rows += int(safe.visible_limited.sum())
    if scenario == "car-forest":
        assert near_rows > 0  # obstacle-cut safe sets were among them


def test_shield_on_kinematic_cars():
    """The kinematic reference cars have no velocity or yaw-rate records: the shield predicts
    from the bicycle model (centre velocity and yaw rate at the wheel angle), which matches the
    cars' own motion over one physics step; with the shield, margin-free plans stay inside W."""
    from voroflock_env.dynamics.car_kinematic import KinematicCars
    from voroflock_env.dynamics.car_planner import plan_manoeuvres
    from voroflock_env.dynamics.car_tracker import WaypointTracker

    p = CarParams(control_period=2.0)
    rng = np.random.default_rng(3)
    n = 20
    pos, head, tgt, polys = _tight_cases(rng, n)
    w = KinematicCars(p, pos, head)
    w._v[:] = rng.uniform(-1.0, 1.0, n)
    w._steer[:] = rng.uniform(-0.5, 0.5, n)
    pl = plan_manoeuvres(np.c_[pos, head], np.zeros(n), tgt, _oracle(polys), p)
    tr = WaypointTracker(pl, p)
    th = w.headings
    vel, yaw = tr._motion(w, np.cos(th), np.sin(th), w.speeds, w.steering)
    x0, th0 = w.positions, w.headings
    w.step(np.zeros(n), w.steering / p.max_steer, n_physics_steps=1)  # coast, wheels held
    np.testing.assert_allclose((w.positions - x0) / p.physics_dt, vel, atol=0.02)
    np.testing.assert_allclose(np.angle(np.exp(1j * (w.headings - th0))) / p.physics_dt, yaw, atol=0.02)
    for seed in range(10):
        rng = np.random.default_rng(seed)
        pos, head, tgt, polys = _tight_cases(rng, n)
        w = KinematicCars(p, pos, head)
        res = drive_to_targets(w, tgt, _oracle(polys), p, margin=0.0,
                               shield_table=shield_tables(pos, _extent(polys, pos)))
        traj = res["trajectory"]
        assert all(shapely.contains_xy(polys[i], traj[:, i, 0], traj[:, i, 1]).all() for i in range(n))
