"""Low-level car controller (the paper's Fig. 5(b)): plans inside W_i, tracked by the pymunk cars.

Tolerances: the tracker stops within ``REACH`` (3 cm) of the target; the planner checks every
sample and the points ±3 cm (``margin``) across the path, so the executed centre stays inside
W as long as the physics tracks the plan within 3 cm (measured: ≤ 1.5 cm, see
``test_batch_of_random_cases``).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon, box

from voroflock_env.dynamics.car import CarWorld
from voroflock_env.dynamics.car_kinematic import KinematicCars
from voroflock_env.dynamics.car_params import CarParams
from voroflock_env.dynamics.car_planner import KIND_CODES, KIND_NAMES, plan_acceleration, plan_manoeuvres
from voroflock_env.dynamics.car_tracker import drive_to_targets

BOUNDS = (-10.0, -10.0, 30.0, 30.0)
REACH = 0.03
#: Largest distance (m) of the executed centre from the planned path.
TRACK_TOL = 0.03


def oracle(polys):
    """``inside(rows, points)`` for one shapely polygon per car."""

    def inside(rows, points):
        return np.stack([shapely.contains_xy(polys[r], points[k, :, 0], points[k, :, 1]) for k, r in enumerate(rows)])

    return inside


def world_at(params, positions, headings):
    return CarWorld(params, BOUNDS, [], np.asarray(positions, float), np.asarray(headings, float))


def run_case(params, target, W, pose=(0.0, 0.0, 0.0)):
    w = world_at(params, [pose[:2]], [pose[2]])
    res = drive_to_targets(w, np.array([target]), oracle([W]), params)
    return w, res


def deviation(res, i=0):
    """Largest distance of the executed centre from the planned path (m)."""
    pl = res["plans"]
    path = pl.path[i, : pl.n_points[i]]
    traj = res["trajectory"][:, i]
    return float(np.max(np.min(np.linalg.norm(traj[:, None] - path[None], axis=2), axis=1)))


def assert_inside_throughout(res, W, i=0):
    traj = res["trajectory"][:, i]
    assert shapely.contains_xy(W, traj[:, 0], traj[:, 1]).all()
    assert res["steps_outside"][i] == 0 and res["excursion"][i] == 0.0


# ------------------------------------------------------------------------------ Fig. 5(b)


def test_case_a_room_to_turn_single_arc():
    """(a) Target ahead-left with room: one forward arc, reached within 5 cm, inside W at every step."""
    p = CarParams(control_period=1.0)
    W = box(-0.4, -0.4, 1.2, 1.0)
    target = (0.6, 0.3)
    w, res = run_case(p, target, W)
    assert KIND_NAMES[res["kind"][0]] == "arc" and res["feasible"][0]
    assert res["error"][0] < 0.05
    assert res["error"][0] < REACH
    assert_inside_throughout(res, W)
    assert deviation(res) < TRACK_TOL
    assert abs(w.speeds[0]) < 0.05


def test_case_b_arc_would_leave_W():
    """(b) The natural arc leaves the narrow W: it is rejected, a turn-first path stays inside."""
    p = CarParams(control_period=2.0)
    target = (1.0, 0.45)
    W = LineString([(-0.1, 0.0), (0.1, 0.01), (0.25, 0.07), (0.4, 0.17), (1.05, 0.48)]).buffer(0.075)
    # in open space the arc is the plan, and it crosses W's boundary
    open_plan = plan_manoeuvres(np.zeros((1, 3)), [0.0], [target], oracle([Point(0, 0).buffer(3.0)]), p)
    assert open_plan.kind[0] == KIND_CODES["arc"]
    arc = open_plan.path[0, : open_plan.n_points[0]]
    assert not shapely.contains_xy(W, arc[:, 0], arc[:, 1]).all()
    w, res = run_case(p, target, W)
    assert res["feasible"][0] and KIND_NAMES[res["kind"][0]] in ("turn-straight", "straight-turn")
    assert res["error"][0] < REACH
    assert_inside_throughout(res, W)
    assert deviation(res) < TRACK_TOL


def test_case_c_too_close_reverses_then_drives_ahead():
    """(c) Target 0.3 m left, 0.05 m ahead: no forward path fits the turning radius; reverse first."""
    p = CarParams(control_period=2.0)
    target = (0.05, 0.3)
    W = Point(0.0, 0.05).buffer(0.6)
    w, res = run_case(p, target, W)
    pl = res["plans"]
    assert res["feasible"][0] and KIND_NAMES[res["kind"][0]] == "reverse"
    d = pl.segment_dir[0, : pl.n_points[0]]
    assert d[1] == -1 and d[-1] == 1  # reverses, then forward
    # the executed motion reverses too: the centre first moves backwards along the heading
    traj = res["trajectory"][:, 0]
    assert traj[:, 0].min() < -0.05
    assert res["error"][0] < REACH
    assert_inside_throughout(res, W)
    assert deviation(res) < TRACK_TOL


def test_forward_candidates_fail_on_curvature_for_case_c():
    """Without the reverse candidates nothing reaches the close target: it is a curvature problem."""
    p = CarParams(control_period=2.0)
    # a W that forbids any point behind the start line: only forward candidates remain
    W = box(-0.02, -0.6, 0.6, 0.6)
    pl = plan_manoeuvres(np.zeros((1, 3)), [0.0], [(0.05, 0.3)], oracle([W]), p)
    assert not pl.feasible[0] and pl.kind[0] == KIND_CODES["none"]


# ----------------------------------------------------------------------------- infeasible


def test_target_outside_W_brakes_and_stays():
    p = CarParams(control_period=1.0)
    W = box(-0.3, -0.3, 0.3, 0.3)
    w, res = run_case(p, (0.5, 0.0), W)
    assert not res["feasible"][0] and res["kind"][0] == KIND_CODES["none"]
    assert_inside_throughout(res, W)
    assert np.linalg.norm(w.positions[0]) < 1e-3


def test_unreachable_in_period_is_infeasible():
    p = CarParams(control_period=1.0)
    W = box(-0.5, -0.5, 2.0, 0.5)
    w, res = run_case(p, (1.2, 0.0), W)  # > 0.8 m: beyond one period's stop-to-stop range
    assert not res["feasible"][0]
    assert np.linalg.norm(w.positions[0]) < 1e-3


def test_moving_car_brakes_first_and_stays_inside():
    """A car moving at planning time: an infeasible target makes it brake to a stop inside W."""
    p = CarParams(control_period=1.0)
    w = world_at(p, [[0.0, 0.0]], [0.0])
    w.step([1.0], [0.0], n_physics_steps=15)  # ~0.7 m/s
    v0 = float(w.speeds[0])
    assert v0 > 0.5
    x0 = float(w.positions[0, 0])
    W = box(x0 - 0.3, -0.3, x0 + 0.6, 0.3)
    res = drive_to_targets(w, np.array([[x0 + 2.0, 0.0]]), oracle([W]), p)
    assert not res["feasible"][0]
    assert abs(w.speeds[0]) < 0.02
    assert_inside_throughout(res, W)
    # stopping distance close to the braking at the plan's deceleration or better
    assert w.positions[0, 0] - x0 < v0**2 / (2 * plan_acceleration(p)) + 0.02
    # ... and a feasible target while moving: brake, then go
    w2 = world_at(p, [[0.0, 0.0]], [0.0])
    w2.step([1.0], [0.0], n_physics_steps=10)
    x0 = float(w2.positions[0, 0])
    W2 = box(x0 - 0.3, -0.4, x0 + 0.9, 0.5)
    res = drive_to_targets(w2, np.array([[x0 + 0.5, 0.2]]), oracle([W2]), p)
    assert res["feasible"][0] and res["error"][0] < REACH
    assert_inside_throughout(res, W2)


def test_stay_when_target_is_the_position():
    p = CarParams(control_period=1.0)
    W = box(-0.3, -0.3, 0.3, 0.3)
    w, res = run_case(p, (0.005, 0.0), W)
    assert res["feasible"][0] and KIND_NAMES[res["kind"][0]] == "stay"
    assert np.linalg.norm(w.positions[0]) < 1e-3


# --------------------------------------------------------------------------------- batch


def random_cases(rng, n, spacing=3.0):
    """n cars on a grid with random headings; targets at 0.1–0.75 m, bearing ±100°; W: a random
    star-shaped polygon around the car containing the target (radius 0.35–1.0 m per ray)."""
    cols = int(np.ceil(np.sqrt(n)))
    pos = np.array([[spacing * (i % cols), spacing * (i // cols)] for i in range(n)], float)
    head = rng.uniform(-np.pi, np.pi, n)
    dist = rng.uniform(0.1, 0.75, n)
    bear = rng.uniform(-1.75, 1.75, n)
    tgt = pos + dist[:, None] * np.stack([np.cos(head + bear), np.sin(head + bear)], axis=1)
    polys = []
    for i in range(n):
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        r = rng.uniform(0.35, 1.0, ang.size)
        poly = Polygon(pos[i] + r[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1))
        if not poly.is_valid:
            poly = poly.buffer(0)
        polys.append(poly.union(Point(*tgt[i]).buffer(0.08)).union(Point(*pos[i]).buffer(0.15)))
    return pos, head, tgt, polys


def test_batch_of_random_cases():
    """20 random cases in one CarWorld: every feasible plan's execution stays inside W, reaches
    its target within 3 cm and deviates < 3 cm from the plan; infeasible cars stay put."""
    rng = np.random.default_rng(7)
    p = CarParams(control_period=1.0)
    n = 20
    pos, head, tgt, polys = random_cases(rng, n)
    w = world_at(p, pos, head)
    res = drive_to_targets(w, tgt, oracle(polys), p)
    feas = res["feasible"]
    assert feas.sum() >= 8, KIND_NAMES  # most random targets are reachable in one period
    for i in range(n):
        assert_inside_throughout(res, polys[i], i)
        if feas[i]:
            assert res["error"][i] < REACH, (i, KIND_NAMES[res["kind"][i]], res["error"][i])
            assert deviation(res, i) < TRACK_TOL
        else:
            assert np.linalg.norm(w.positions[i] - pos[i]) < 1e-3
    assert not w.crashed.any()


def test_kinematic_cars_track_plans_closely():
    """The exact kinematic bicycle follows the plans within 1.5 cm (planner geometry is exact)."""
    rng = np.random.default_rng(3)
    p = CarParams(control_period=1.0)
    pos, head, tgt, polys = random_cases(rng, 12)
    w = KinematicCars(p, pos, head)
    res = drive_to_targets(w, tgt, oracle(polys), p)
    for i in np.flatnonzero(res["feasible"]):
        assert deviation(res, i) < 0.015
        assert res["error"][i] < 0.015
        assert res["steps_outside"][i] == 0


def test_plans_are_dense_and_consistent():
    rng = np.random.default_rng(11)
    p = CarParams(control_period=1.0)
    pos, head, tgt, polys = random_cases(rng, 16)
    poses = np.concatenate([pos, head[:, None]], axis=1)
    pl = plan_manoeuvres(poses, np.zeros(16), tgt, oracle(polys), p)
    for i in np.flatnonzero(pl.feasible):
        q = pl.path[i, : pl.n_points[i]]
        assert np.allclose(q[0], pos[i]) and np.allclose(q[-1], tgt[i], atol=1e-6)
        assert np.max(np.linalg.norm(np.diff(q, axis=0), axis=1)) <= 0.02
        assert pl.duration[i] <= p.control_period + 1e-9
        assert shapely.contains_xy(polys[i], q[1:, 0], q[1:, 1]).all()
        assert set(np.unique(pl.segment_dir[i])) <= {-1, 1}
    # shapes
    assert pl.path.shape[:2] == pl.segment_dir.shape == pl.heading.shape
