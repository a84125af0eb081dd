"""Tests of voroflock_env.navigation (design notes §1 and §7 T1-T6)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon, box

from voroflock_env.errors import ConfigError, GoalError, VoroflockError
from voroflock_env.navigation import NavigationFunction

SQRT2 = math.sqrt(2.0)


# ---------------------------------------------------------------------------- fixtures
def u_trap(cx, cy, size=3.0, wall=0.6, angle=135.0):
    """U-shaped trap; with angle=135 its cup faces the lower left."""
    outer = box(-size, -size, size, size)
    inner = box(-size + wall, -size + wall, size - wall, size + 1.0)
    u = outer.difference(inner)
    return affinity.translate(affinity.rotate(u, angle, origin=(0, 0)), cx, cy)


def star(cx, cy, n=15, r_out=2.2, r_in=0.9, phase=0.1):
    ang = phase + np.arange(2 * n) * np.pi / n
    rad = np.where(np.arange(2 * n) % 2 == 0, r_out, r_in)
    return Polygon(np.c_[cx + rad * np.cos(ang), cy + rad * np.sin(ang)])


def l_wall(x0, y0, length=6.0, width=0.5):
    return Polygon([(x0, y0), (x0 + length, y0), (x0 + length, y0 + width),
                    (x0 + width, y0 + width), (x0 + width, y0 + length), (x0, y0 + length)])


def standard_obstacles():
    return [u_trap(9.0, 9.0), star(14.0, 5.5), l_wall(2.5, 12.5)]


def mirror_x(geom, xmin, xmax):
    return affinity.affine_transform(geom, [-1, 0, 0, 1, xmin + xmax, 0])


@pytest.fixture(scope="module")
def nf4():
    return NavigationFunction((0, 0, 20, 20), (18.0, 18.0), standard_obstacles(),
                              resolution=0.1, inflation=0.2)


@pytest.fixture(scope="module")
def nf8():
    return NavigationFunction((0, 0, 20, 20), (18.0, 18.0), standard_obstacles(),
                              resolution=0.1, inflation=0.2, connectivity=8)


def saddle_mask(nf):
    F = nf.node_values
    with np.errstate(invalid="ignore"):
        m = (nf.valid_cells & (np.abs(F[:-1, :-1] - F[1:, 1:]) < 1e-9)
             & (np.abs(F[1:, :-1] - F[:-1, 1:]) < 1e-9))
    return m


def cell_points(nf, mask, per_cell, rng):
    i, j = np.nonzero(mask)
    i = np.repeat(i, per_cell)
    j = np.repeat(j, per_cell)
    st_ = rng.uniform(0.0, 1.0, (i.size, 2))
    return np.c_[nf.node_x[i] + st_[:, 0] * nf.resolution, nf.node_y[j] + st_[:, 1] * nf.resolution]


def adjacent_pairs(F):
    a = np.concatenate([F[:-1, :].ravel(), F[:, :-1].ravel()])
    b = np.concatenate([F[1:, :].ravel(), F[:, 1:].ravel()])
    ok = np.isfinite(a) & np.isfinite(b)
    return a[ok], b[ok]


# ---------------------------------------------------------------------------- T1-T3
def test_T1_constant_gradient_norm(nf4):
    rng = np.random.default_rng(1)
    P = rng.uniform(0, 20, (30000, 2))
    P = P[nf4.is_admissible(P)]
    sad = saddle_mask(nf4)
    assert sad.sum() >= 10, "the map should produce saddle cells"
    Ps = cell_points(nf4, sad, 40, rng)
    assert nf4.is_admissible(Ps).all()
    P = np.vstack([P, Ps])
    assert len(P) >= 10_000
    f, g = nf4.value_and_gradient(P)
    assert np.isfinite(f).all()
    assert np.max(np.abs(np.hypot(g[:, 0], g[:, 1]) - SQRT2)) <= 1e-12
    assert np.array_equal(g, nf4.gradient(P))
    assert np.array_equal(f, nf4.value(P))
    # central finite differences (step 1e-4 h), where both probes stay admissible
    e = 1e-4 * nf4.resolution
    errs = []
    for d in range(2):
        off = np.zeros(2)
        off[d] = e
        ok = nf4.is_admissible(P + off) & nf4.is_admissible(P - off)
        fd = (nf4.value(P[ok] + off) - nf4.value(P[ok] - off)) / (2 * e)
        errs.append(np.abs(fd - g[ok, d]))
    errs = np.concatenate(errs)
    assert np.median(errs) <= 1e-8
    # in saddle cells specifically
    fs, gs = nf4.value_and_gradient(Ps)
    assert np.max(np.abs(np.hypot(gs[:, 0], gs[:, 1]) - SQRT2)) <= 1e-12


def test_T2_eight_neighbour_values_can_be_close(nf8):
    a, b = adjacent_pairs(nf8.node_values)
    assert a.size > 1000
    assert np.min(np.abs(a - b)) < 0.05 * nf8.resolution


def test_T3_four_neighbour_adjacent_values_differ_by_h(nf4):
    a, b = adjacent_pairs(nf4.node_values)
    assert a.size > 50_000
    assert np.max(np.abs(np.abs(a - b) - nf4.resolution)) < 1e-9


def test_values_at_nodes_equal_grid_values(nf4, nf8):
    for nf in (nf4, nf8):
        F = nf.node_values
        ii, jj = np.nonzero(np.isfinite(F))
        P = np.c_[nf.node_x[ii], nf.node_y[jj]]
        assert np.max(np.abs(nf.value(P) - F[ii, jj])) < 1e-9


def test_continuity_across_cell_edges(nf4):
    rng = np.random.default_rng(5)
    h = nf4.resolution
    P = rng.uniform(0, 20, (20000, 2))
    # snap x to a grid line: both sides in adjacent cells
    i = np.round((P[:, 0] - nf4.origin[0]) / h)
    P[:, 0] = nf4.origin[0] + i * h
    d = np.array([1e-9, 0.0])
    ok = nf4.is_admissible(P + d) & nf4.is_admissible(P - d)
    assert ok.sum() > 5000
    jump = np.abs(nf4.value(P[ok] + d) - nf4.value(P[ok] - d))
    assert jump.max() < 1e-8


# ---------------------------------------------------------------------------- T4
def _ring_test(nf, P, exclude_goal=True):
    """Return the points of P having no strictly lower admissible point on the h/40 ring."""
    h = nf.resolution
    ang = np.arange(32) * 2 * np.pi / 32
    ring = (h / 40) * np.c_[np.cos(ang), np.sin(ang)]
    Q = (P[:, None, :] + ring[None, :, :]).reshape(-1, 2)
    fq = nf.value(Q)
    fq[~nf.is_admissible(Q)] = np.inf
    fq = fq.reshape(len(P), 32)
    fp = nf.value(P)
    bad = ~(fq.min(axis=1) < fp)
    if exclude_goal:
        bad &= np.hypot(*(P - nf.goal).T) > 2 * h
    return P[bad]


def _small_map(mirror):
    bounds = (0.0, 0.0, 10.0, 10.0)
    goal = Point(9.0, 9.0)
    obs = [u_trap(5.0, 5.0, size=1.8, wall=0.4), star(7.5, 2.5, n=9, r_out=1.3, r_in=0.5),
           l_wall(1.2, 6.5, length=3.0, width=0.3)]
    if mirror:
        obs = [mirror_x(o, 0.0, 10.0) for o in obs]
        goal = mirror_x(goal, 0.0, 10.0)
    return NavigationFunction(bounds, (goal.x, goal.y), obs, resolution=0.1, inflation=0.1)


@pytest.mark.parametrize("mirror", [False, True])
def test_T4_no_local_minimum(mirror):
    nf = _small_map(mirror)
    h = nf.resolution
    s = h / 3.7
    xs = np.arange(0.0 + s / 2, 10.0, s)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    P = np.c_[X.ravel(), Y.ravel()]
    P = P[nf.is_admissible(P)]
    mo = nf.motion_obstacle()
    shapely.prepare(mo)
    P = P[~shapely.dwithin(mo, shapely.points(P), h / 20)]
    assert len(P) > 50_000
    assert len(_ring_test(nf, P)) == 0
    # every saddle-cell centre
    sad = saddle_mask(nf)
    assert sad.sum() >= 5
    i, j = np.nonzero(sad)
    C = np.c_[nf.node_x[i] + h / 2, nf.node_y[j] + h / 2]
    assert len(_ring_test(nf, C, exclude_goal=False)) == 0


def test_T4_descent_from_nodes(nf4):
    """At a node p = c* != goal the BFS predecessor gives descent (ring test at nodes)."""
    F = nf4.node_values
    ii, jj = np.nonzero(np.isfinite(F))
    P = np.c_[nf4.node_x[ii], nf4.node_y[jj]]
    P = P[nf4.is_admissible(P)]
    P = P[np.hypot(*(P - nf4.goal).T) > 1e-12]
    # at nodes the admissible ring may be partial; require a lower admissible ring point
    assert len(_ring_test(nf4, P, exclude_goal=False)) == 0


# ---------------------------------------------------------------------------- T6 / Remark 4.3
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(gx=st.floats(1.0, 19.0), gy=st.floats(1.0, 19.0), h=st.sampled_from([0.1, 0.2, 0.25]),
       seed=st.integers(0, 2**31))
def test_T6_free_map_bounds(gx, gy, h, seed):
    nf = NavigationFunction((0, 0, 20, 20), (gx, gy), resolution=h)
    assert nf.value(nf.goal) == 0.0
    rng = np.random.default_rng(seed)
    P = rng.uniform(0, 20, (2000, 2))
    P = P[nf.is_admissible(P)]
    d = np.hypot(*(P - nf.goal).T)
    f = nf.value(P)
    assert np.all(d <= f + 1e-9)
    assert np.all(f <= SQRT2 * d + 2 * h)


def _convex_geodesic(poly, src, dst):
    """Shortest path length from each src point to dst around one convex polygon."""
    verts = np.asarray(poly.exterior.coords)[:-1]
    nodes = np.vstack([verts, [dst]])
    m = len(nodes)
    shapely.prepare(poly)

    def free(a, b):
        segs = shapely.linestrings(np.stack([a, b], axis=1))
        return ~shapely.relate_pattern(segs, poly, "T********")

    ia, ib = np.triu_indices(m, 1)
    ok = free(nodes[ia], nodes[ib])
    W = np.zeros((m, m))
    W[ia[ok], ib[ok]] = np.hypot(*(nodes[ia[ok]] - nodes[ib[ok]]).T)
    W = np.maximum(W, W.T)
    D = dijkstra(W, directed=False, indices=m - 1)          # node -> dst
    out = np.empty(len(src))
    for k, p in enumerate(src):
        direct = free(np.broadcast_to(p, nodes.shape), nodes)
        dist = np.hypot(*(nodes - p).T)
        out[k] = np.min(np.where(direct, dist + D, np.inf))
    return out


def test_T6_geodesic_lower_bound_convex_obstacle():
    hexagon = Polygon([(10 + 3 * math.cos(a), 10 + 3 * math.sin(a))
                       for a in np.arange(6) * np.pi / 3 + 0.2])
    nf = NavigationFunction((0, 0, 20, 20), (17.3, 16.1), [hexagon], resolution=0.1,
                            inflation=0.3)
    inflated = shapely.union_all([p for p in shapely.get_parts(nf.inflated_obstacles)
                                  if p.intersects(Point(10, 10))])
    inflated = inflated.convex_hull  # the inflated hexagon is convex; hull removes the frame
    assert inflated.area < 60
    rng = np.random.default_rng(3)
    P = rng.uniform(0, 20, (400, 2))
    P = P[nf.is_admissible(P)]
    geo = _convex_geodesic(inflated, P, nf.goal)
    f = nf.value(P)
    assert np.all(f >= geo - 1e-9)
    assert np.all(f <= SQRT2 * geo + 2 * nf.resolution)
    assert (f / geo).max() > 1.2  # some diagonal routes: the bound is not trivially loose


# ---------------------------------------------------------------------------- basic properties
def test_goal_value_exactly_zero():
    for goal in [(18.0, 18.0), (17.33, 12.77), (3.14159, 2.71828)]:
        nf = NavigationFunction((0, 0, 20, 20), goal, standard_obstacles(), resolution=0.1)
        assert nf.value(goal) == 0.0
        assert nf.node_values[nf.goal_index] == 0.0
        i, j = nf.goal_index
        assert abs(nf.origin[0] + i * nf.resolution - goal[0]) < 1e-12
        assert abs(nf.node_x[i] - goal[0]) == 0.0 and abs(nf.node_y[j] - goal[1]) == 0.0
        assert nf.is_admissible(goal)


def test_grid_covers_bounds(nf4):
    x0, y0 = nf4.origin
    nx, ny = nf4.shape
    h = nf4.resolution
    assert x0 <= 0 + 1e-9 * h and y0 <= 0 + 1e-9 * h
    assert x0 + (nx - 1) * h >= 20 - 1e-9 and y0 + (ny - 1) * h >= 20 - 1e-9
    assert nf4.node_values.shape == (nx, ny) and nf4.blocked.shape == (nx, ny)
    assert nf4.valid_cells.shape == (nx - 1, ny - 1)
    assert nf4.clearance_grid.shape == (nx - 1, ny - 1)
    assert nf4.node_values.dtype == np.float64 and nf4.blocked.dtype == bool
    assert nf4.blocked[0, :].all() and nf4.blocked[-1, :].all()
    assert nf4.blocked[:, 0].all() and nf4.blocked[:, -1].all()


def test_inside_obstacles_not_admissible(nf4):
    rng = np.random.default_rng(7)
    P = rng.uniform(-1, 21, (40000, 2))
    O = nf4.inflated_obstacles
    inside = shapely.intersects_xy(O, P[:, 0], P[:, 1])
    assert inside.sum() > 1000
    assert not nf4.is_admissible(P[inside]).any()
    f = nf4.value(P[inside])
    adm = nf4.is_admissible(P[inside])
    assert np.all(np.isinf(f) | ~adm)
    # points in the un-inflated obstacles and near the walls (within r)
    Q = P[shapely.intersects_xy(nf4.obstacles, P[:, 0], P[:, 1])]
    assert len(Q) > 100 and not nf4.is_admissible(Q).any()
    near = (P[:, 0] < 0.2) | (P[:, 0] > 19.8) | (P[:, 1] < 0.2) | (P[:, 1] > 19.8)
    assert not nf4.is_admissible(P[near]).any()
    # outside the grid: infinite value, NaN gradient, not admissible
    out = np.array([[-5.0, 3.0], [30.0, 30.0], [np.nan, 1.0]])
    f, g = nf4.value_and_gradient(out)
    assert np.isinf(f).all() and np.isnan(g).all() and not nf4.is_admissible(out).any()


def test_admissible_matches_motion_obstacle(nf4):
    rng = np.random.default_rng(8)
    P = rng.uniform(-0.35, 20.35, (20000, 2))  # motion obstacle box: bounds + 2h + r
    mo = nf4.motion_obstacle()
    inside_mo = shapely.intersects_xy(mo, P[:, 0], P[:, 1])
    assert np.array_equal(nf4.is_admissible(P), ~inside_mo)
    assert mo.intersection(box(0, 0, 20, 20)).contains(nf4.inflated_obstacles.intersection(
        box(0.3, 0.3, 19.7, 19.7)).buffer(-1e-6))


def test_admissible_closed_on_cell_edges(nf4):
    # a valid cell adjacent to an invalid one: its shared edge points are admissible
    V = nf4.valid_cells
    i, j = np.nonzero(V[:-1, :] & ~V[1:, :])
    k = len(i) // 2
    x = nf4.node_x[i[k] + 1]
    y = nf4.node_y[j[k]] + 0.5 * nf4.resolution
    assert nf4.is_admissible((x, y))
    assert not nf4.is_admissible((x + 1e-9, y))
    assert np.isfinite(nf4.value((x, y)))


def test_clearance_grid_is_a_lower_bound(nf4):
    rng = np.random.default_rng(9)
    P = rng.uniform(0, 20, (4000, 2))
    P = P[nf4.is_admissible(P)]
    i, j = nf4.cell_index(P)
    c = nf4.clearance_grid[i, j]
    assert (c > 0).mean() > 0.5
    mo = nf4.motion_obstacle()
    d = shapely.distance(mo, shapely.points(P))
    assert np.all(d >= c - 1e-9)
    assert np.all(nf4.clearance_grid[~nf4.valid_cells] == 0)
    assert nf4.clearance_grid is nf4.clearance_grid  # cached


def test_cell_index(nf4):
    h = nf4.resolution
    P = np.array([[5.03, 7.77], [-3.0, 50.0], [18.0, 18.0]])
    i, j = nf4.cell_index(P)
    assert i.dtype.kind == "i" and j.dtype.kind == "i"
    x0, y0 = nf4.origin
    assert i[0] == math.floor((5.03 - x0) / h) and j[0] == math.floor((7.77 - y0) / h)
    assert i[1] == 0 and j[1] == nf4.shape[1] - 2
    assert (i[2], j[2]) == nf4.goal_index
    ii, jj = nf4.cell_index(P[0])
    assert np.ndim(ii) == 0 and ii == i[0] and jj == j[0]


def test_single_point_shapes(nf4):
    p = (10.5, 15.2)
    assert np.ndim(nf4.value(p)) == 0
    assert nf4.gradient(p).shape == (2,)
    f, g = nf4.value_and_gradient(p)
    assert np.ndim(f) == 0 and g.shape == (2,)
    assert np.ndim(nf4.is_admissible(p)) == 0
    assert nf4.value(np.array([p])).shape == (1,)
    assert nf4.value(np.zeros((0, 2))).shape == (0,)
    with pytest.raises(ConfigError):
        nf4.value(np.zeros((3, 3)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(h=st.sampled_from([0.1, 0.15, 0.2]), r=st.sampled_from([0.0, 0.25]),
       seed=st.integers(0, 2**31), gx=st.floats(0.5, 5.5), gy=st.floats(0.5, 4.5))
def test_blocking_matches_brute_force(h, r, seed, gx, gy):
    rng = np.random.default_rng(seed)
    obs = []
    for _ in range(3):
        c = rng.uniform(0.5, 5.5, 2)
        n = 9
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.2, 1.2, n)
        p = Polygon(np.c_[c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)]).buffer(0)
        obs.append(p)
    # a polygon with a hole and a thin sliver
    obs.append(box(3.0, 0.7, 4.7, 2.2).difference(box(3.4, 1.1, 4.3, 1.8)))
    obs.append(Polygon([(0.7, 4.1), (2.9, 4.17), (0.7, 4.15)]))
    try:
        nf = NavigationFunction((0, 0, 6, 5), (gx, gy), obs, resolution=h, inflation=r)
    except GoalError:
        return
    X, Y = np.meshgrid(nf.node_x, nf.node_y, indexing="ij")

    def meets(grow):  # the brute force: whether each node's closed h-square, grown by ``grow``, meets an obstacle
        return shapely.intersects(nf.inflated_obstacles, shapely.box(X - h / 2 - grow, Y - h / 2 - grow,
                                                                     X + h / 2 + grow, Y + h / 2 + grow))

    # exact but for ties: an obstacle that only touches a square (a vertex on its corner, here the
    # sliver's) is decided by the last bit of the square's coordinates, so within 1e-9 m either
    # answer is right; everywhere else the blocking equals the brute force
    assert np.all(nf.blocked[meets(-1e-9)]), "a square the obstacles cut is not blocked"
    assert not np.any(nf.blocked[~meets(1e-9)]), "a square 1e-9 m clear of the obstacles is blocked"


def test_blocking_fixed_map_brute_force():
    obs = [u_trap(3.0, 3.0, size=1.5, wall=0.3), star(6.0, 2.0, n=7, r_out=1.0, r_in=0.4),
           box(1.0, 4.0, 7.0, 5.0).difference(box(2.0, 4.3, 3.0, 4.7))]
    for r in (0.0, 0.17):
        nf = NavigationFunction((0, 0, 8, 6), (7.3, 5.6), obs, resolution=0.1, inflation=r)
        h = nf.resolution
        X, Y = np.meshgrid(nf.node_x, nf.node_y, indexing="ij")
        boxes = shapely.box(X - h / 2, Y - h / 2, X + h / 2, Y + h / 2)
        brute = shapely.intersects(nf.inflated_obstacles, boxes)
        assert np.array_equal(nf.blocked, brute)
        # inflation is conservative: the exact r-neighbourhood is inside the inflated set
        if r > 0:
            exact = shapely.union_all(obs).buffer(r - 1e-9, quad_segs=64)
            assert nf.inflated_obstacles.buffer(1e-9).contains(exact.intersection(box(0, 0, 8, 6)))


def test_no_obstacle_value_is_l1_distance():
    nf = NavigationFunction((0, 0, 10, 10), (6.02, 3.97), resolution=0.1)
    rng = np.random.default_rng(2)
    P = rng.uniform(0.3, 9.7, (5000, 2))
    assert nf.is_admissible(P).all()
    assert np.allclose(nf.value(P), np.abs(P - nf.goal).sum(axis=1), atol=1e-9)


# ---------------------------------------------------------------------------- errors
@pytest.mark.parametrize("kwargs, exc, text", [
    (dict(goal=(25.0, 5.0)), GoalError, "25"),
    (dict(goal=(5.0, -1.0)), GoalError, "-1"),
    (dict(goal=(14.0, 5.5)), GoalError, "obstacle"),         # star centre
    (dict(goal=(0.05, 10.0)), GoalError, "0.05"),               # within r of the boundary
    (dict(goal=(np.nan, 3.0)), GoalError, "nan"),
    (dict(resolution=0.0), ConfigError, "resolution"),
    (dict(resolution=-0.1), ConfigError, "-0.1"),
    (dict(resolution=float("inf")), ConfigError, "resolution"),
    (dict(inflation=-0.5), ConfigError, "-0.5"),
    (dict(inflation=float("nan")), ConfigError, "inflation"),
    (dict(connectivity=5), ConfigError, "5"),
    (dict(bounds=(0, 0, float("nan"), 20)), ConfigError, "nan"),
    (dict(bounds=(10, 0, 0, 20)), ConfigError, "bounds"),
    (dict(bounds=(0, 0, 20)), ConfigError, "bounds"),
    (dict(obstacles=[LineString([(1, 1), (2, 2)])]), ConfigError, "LineString"),
    (dict(obstacles=[Polygon([(1, 1), (3, 3), (3, 1), (1, 3)])]), ConfigError, "valid"),
])
def test_errors(kwargs, exc, text):
    args = dict(bounds=(0, 0, 20, 20), goal=(18.0, 18.0), obstacles=standard_obstacles(),
                resolution=0.1, inflation=0.2)
    args.update(kwargs)
    with pytest.raises(exc, match=None) as info:
        NavigationFunction(args.pop("bounds"), args.pop("goal"), args.pop("obstacles"), **args)
    assert text.lower() in str(info.value).lower()
    assert isinstance(info.value, VoroflockError) and isinstance(info.value, ValueError)


def ring_around(c, r_in, r_out):
    return Point(c).buffer(r_out).difference(Point(c).buffer(r_in))


def test_unreachable_start():
    nf = NavigationFunction((0, 0, 20, 20), (10.0, 10.0), [ring_around((10, 10), 2.0, 3.0)],
                            resolution=0.1)
    starts = np.array([[10.5, 10.5], [11.0, 9.0], [17.0, 3.0]])
    assert np.isfinite(nf.value(starts[:2])).all()
    with pytest.raises(GoalError, match="unreachable") as info:
        nf.check_reachable(starts)
    assert "point 2" in str(info.value) and "(17, 3)" in str(info.value)
    nf.check_reachable(starts[:2])
    with pytest.raises(GoalError, match="vehicles"):
        nf.check_reachable((17.0, 3.0), what="vehicles")


# ---------------------------------------------------------------------------- add_obstacles
def test_add_obstacles():
    nf = NavigationFunction((0, 0, 20, 20), (18.0, 10.0), resolution=0.1, inflation=0.2)
    start = np.array([[2.0, 10.0]])
    f0 = nf.value(start)[0]
    mo0 = nf.motion_obstacle()
    c0 = nf.clearance_grid
    nf.add_obstacles([box(9.0, 2.0, 10.0, 18.0)])
    f1 = nf.value(start)[0]
    assert f1 > f0 + 1.0
    assert not nf.motion_obstacle().equals(mo0)
    assert not np.array_equal(nf.clearance_grid, c0)
    assert nf.obstacles.area == pytest.approx(16.0)
    # enclose the goal: everything outside becomes unreachable
    nf.add_obstacles(ring_around((18.0, 10.0), 1.0, 1.5))
    assert np.isinf(nf.value(start)[0])
    assert nf.value(nf.goal) == 0.0
    with pytest.raises(GoalError):
        nf.check_reachable(start)
    # an obstacle on the goal is refused and leaves the object unchanged
    F_before = nf.node_values.copy()
    with pytest.raises(GoalError):
        nf.add_obstacles([Point(18.0, 10.0).buffer(0.3)])
    assert np.array_equal(nf.node_values, F_before)
    assert nf.value(nf.goal) == 0.0


def test_copy_is_independent():
    """copy() shares the read-only grids but not the object: obstacles added to one change its
    values (and its compiled kernels' tables), never the other's; Scenario.navigation_function
    hands out such copies of the validated map's function."""
    nf = NavigationFunction((0, 0, 20, 20), (18.0, 10.0), resolution=0.1, inflation=0.2)
    start = np.array([[2.0, 10.0], [5.0, 5.0]])
    before = nf.value(start)
    twin = nf.copy()
    np.testing.assert_array_equal(twin.value(start), before)
    twin.add_obstacles([box(9.0, 2.0, 10.0, 18.0)])
    assert (twin.value(start)[0] > before[0] + 1.0) and twin.obstacles.area == pytest.approx(16.0)
    np.testing.assert_array_equal(nf.value(start), before)
    assert nf.obstacles.is_empty
    from voroflock_env.scenario import load_scenario

    sc = load_scenario("two-gaps")
    a, b = sc.navigation_function(), sc.navigation_function()
    assert a is not b
    a.add_obstacles([box(1.0, 1.0, 1.5, 1.5)])
    np.testing.assert_array_equal(b.node_values, sc.navigation_function().node_values)
    assert not np.array_equal(a.node_values, b.node_values)


# ---------------------------------------------------------------------------- pickle
def test_pickle_round_trip(nf4):
    _ = nf4.clearance_grid, nf4.motion_obstacle(), nf4.inflated_obstacles
    nf2 = pickle.loads(pickle.dumps(nf4))
    rng = np.random.default_rng(11)
    P = rng.uniform(0, 20, (5000, 2))
    f1, g1 = nf4.value_and_gradient(P)
    f2, g2 = nf2.value_and_gradient(P)
    assert np.array_equal(f1, f2) and np.array_equal(g1, g2, equal_nan=True)
    assert np.array_equal(nf4.is_admissible(P), nf2.is_admissible(P))
    assert np.array_equal(nf4.clearance_grid, nf2.clearance_grid)
    assert nf2.motion_obstacle().equals(nf4.motion_obstacle())
    assert nf2.origin == nf4.origin and nf2.shape == nf4.shape


def test_eight_connectivity_basic(nf8):
    rng = np.random.default_rng(4)
    P = rng.uniform(0, 20, (5000, 2))
    P = P[nf8.is_admissible(P)]
    f, g = nf8.value_and_gradient(P)
    assert np.isfinite(f).all() and np.isfinite(g).all()
    assert nf8.value(nf8.goal) == 0.0
    # finite differences agree with the bilinear gradient
    e = 1e-6
    for d in range(2):
        off = np.zeros(2)
        off[d] = e
        fd = (nf8.value(P + off) - nf8.value(P - off)) / (2 * e)
        assert np.median(np.abs(fd - g[:, d])) < 1e-6


# ---------------------------------------------------------------------------- negative controls
def _fixed_diagonal_value(nf, P):
    """Piecewise-linear interpolation with the fixed diagonal (0,0)-(1,1) (a wrong scheme)."""
    F, h = nf.node_values, nf.resolution
    i, j = nf.cell_index(P)
    s = (P[:, 0] - nf.node_x[i]) / h
    t = (P[:, 1] - nf.node_y[j]) / h
    F00, F10, F01, F11 = F[i, j], F[i + 1, j], F[i, j + 1], F[i + 1, j + 1]
    return np.where(s >= t, F00 + s * (F10 - F00) + t * (F11 - F10),
                    F00 + t * (F01 - F00) + s * (F11 - F01))


def test_T4_ring_test_detects_fixed_diagonal_valleys():
    """The saddle-centre ring test has power: the fixed-diagonal scheme fails it (notes §1.5)."""
    nf = _small_map(mirror=True)
    h = nf.resolution
    i, j = np.nonzero(saddle_mask(nf))
    C = np.c_[nf.node_x[i] + h / 2, nf.node_y[j] + h / 2]
    ang = np.arange(32) * 2 * np.pi / 32
    Q = (C[:, None, :] + (h / 40) * np.c_[np.cos(ang), np.sin(ang)]).reshape(-1, 2)
    fq = _fixed_diagonal_value(nf, Q).reshape(len(C), 32)
    n_min = np.sum(~(fq.min(axis=1) < _fixed_diagonal_value(nf, C)))
    assert n_min > 0
    assert len(_ring_test(nf, C, exclude_goal=False)) == 0   # min-plus: none


def test_T1_bilinear_would_fail_in_saddle_cells(nf4):
    """Control: bilinear interpolation of the same 4-nbr values has a vanishing gradient."""
    F, h = nf4.node_values, nf4.resolution
    i, j = np.nonzero(saddle_mask(nf4))
    # bilinear gradient at the saddle-cell centre (s = t = 1/2)
    gx = ((F[i + 1, j] - F[i, j]) + (F[i + 1, j + 1] - F[i, j + 1])) / (2 * h)
    gy = ((F[i, j + 1] - F[i, j]) + (F[i + 1, j + 1] - F[i + 1, j])) / (2 * h)
    assert np.max(np.hypot(gx, gy)) < 1e-9
    _, g = nf4.value_and_gradient(np.c_[nf4.node_x[i] + h / 2, nf4.node_y[j] + h / 2])
    assert np.allclose(np.hypot(g[:, 0], g[:, 1]), SQRT2, rtol=0, atol=1e-12)
