"""The compiled kernels (voroflock_env._kernels) equal the numpy formulations they replaced,
bit for bit, on random and adversarial inputs (ties, rays along the grid lines, origins on cell
boundaries, padding, NaN, inf), and the per-row half-plane cut gives the cells of the full set.
The oracle is tests/numpy_reference.py (the pre-kernel code)."""

import dataclasses

import numpy as np
import shapely
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import numpy_reference as ref
from voroflock_env import controller as ctl
from voroflock_env.controller import cell as ctl_cell
from voroflock_env.controller import ControllerParams, compute_safe_sets, flock_step, ray_extent
from voroflock_env.geometry import (drop_collinear_vertices, fan_centroid, grid_ray_cast,
                                    halfplane_extent)
from voroflock_env.navigation import NavigationStack
from voroflock_env.scenario import load_scenario

# the adversarial inputs (NaN, inf, points off the map) make numpy warn in both formulations
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    # bit for bit, NaN included (the sign of zero too)
    assert np.array_equal(a.view(np.uint8) if a.dtype.kind == "f" else a,
                          b.view(np.uint8) if b.dtype.kind == "f" else b)


def _nav(name, seed):
    scen = load_scenario(name)
    if scen.map is None:  # procedural
        scen = scen.realize(np.random.default_rng(seed))
    return scen.navigation_function()


@pytest.fixture(scope="module")
def navs():
    return [_nav(name, seed) for name, seed in (("random", 3), ("stars", 5), ("paper-fig3", 0))]


def _map_points(nav, rng, n):
    """Points over the map and past it, on grid nodes and cell edges, NaN and inf."""
    x0, y0, x1, y1 = nav.bounds
    h = nav.resolution
    pts = rng.uniform([x0 - 1, y0 - 1], [x1 + 1, y1 + 1], (n, 2))
    on_nodes = nav.goal + h * rng.integers(-60, 60, (n // 4, 2))
    on_edges = on_nodes + np.c_[rng.uniform(0, h, n // 4), np.zeros(n // 4)]
    odd = np.array([[np.nan, 0.0], [0.0, np.inf], [-np.inf, np.nan], [x0, y0], [x1, y1]])
    return np.concatenate([pts, on_nodes, on_edges, odd])


def test_grid_eval_equals_numpy(navs):
    rng = np.random.default_rng(0)
    for nav in navs:
        P = _map_points(nav, rng, 4000)
        want = ref.grid_eval4(P.copy(), nav._corners, 0, nav.goal[0], nav.goal[1], nav.goal_index[0],
                              nav.goal_index[1], nav.shape[0], nav.shape[1], nav.resolution, True)
        f, g = nav.value_and_gradient(P)
        _same(f, want[0])
        _same(g, want[1])
        _same(nav.value(P), want[0])


def test_stacked_grid_eval_equals_numpy(navs):
    rng = np.random.default_rng(1)
    stack = NavigationStack(navs)
    P = np.concatenate([_map_points(nav, rng, 600) for nav in navs])
    maps = rng.integers(0, len(navs), len(P))
    m = maps
    want = ref.grid_eval4(P.copy(), stack._corners.reshape(-1, 4), m * stack._cap, stack.goal[m, 0],
                          stack.goal[m, 1], stack.goal_index[m, 0], stack.goal_index[m, 1],
                          stack.shape[m, 0], stack.shape[m, 1], stack.resolution, True)
    f, g = stack.value_and_gradient(P, maps)
    _same(f, want[0])
    _same(g, want[1])
    # rows of points on one map each
    rows = P[: 60 * 7].reshape(60, 7, 2)
    row_maps = rng.integers(0, len(navs), 60)
    per_point = np.repeat(row_maps, 7)
    _same(stack.value_rows(rows, row_maps), stack.value(rows.reshape(-1, 2), per_point))


def _ray_batch(nav, rng, n):
    x0, y0, x1, y1 = nav.bounds
    h = nav.resolution
    origins = rng.uniform([x0, y0], [x1, y1], (n, 2))
    origins[: n // 5] = nav.origin + h * rng.integers(0, 100, (n // 5, 2))  # on cell corners
    ang = rng.uniform(0, 2 * np.pi, n)
    ang[: n // 4] = rng.integers(0, 8, n // 4) * (np.pi / 4)  # along the axes and diagonals
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    dirs[: n // 8, 1] = 0.0  # exactly axis-aligned: dy = 0
    dirs[: n // 8, 0] = np.sign(dirs[: n // 8, 0]) + (dirs[: n // 8, 0] == 0)
    t_max = rng.uniform(0.0, 4.0, n)
    return origins, dirs, t_max


def test_grid_walk_equals_numpy(navs):
    rng = np.random.default_rng(2)
    for nav in navs:
        o, d, t = _ray_batch(nav, rng, 3000)
        want = ref.grid_ray_cast(o, d, t, nav.valid_cells, nav.origin, nav.resolution)
        _same(grid_ray_cast(o, d, t, nav.valid_cells, nav.origin, nav.resolution), want)
        nx, ny = nav.valid_cells.shape
        padded = (nav._valid_padded.reshape(-1), 0, nx, ny)
        _same(grid_ray_cast(o, d, t, None, nav.origin, nav.resolution, padded=padded), want)


def test_stacked_grid_walk_equals_numpy(navs):
    rng = np.random.default_rng(3)
    stack = NavigationStack(navs)
    batches = [_ray_batch(nav, rng, 500) for nav in navs]
    o, d, t = (np.concatenate(x) for x in zip(*batches))
    maps = np.repeat(np.arange(len(navs)), 500)
    want = np.concatenate([ref.grid_ray_cast(*b, nav.valid_cells, nav.origin, nav.resolution)
                           for b, nav in zip(batches, navs)])
    _same(stack.ray_cast(o, d, t, maps), want)


def _halfplanes(rng, n, k, c):
    directions = rng.normal(size=(n, k, 2))
    directions /= np.linalg.norm(directions, axis=2, keepdims=True)
    normals = rng.normal(size=(n, c, 2))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    offsets = rng.uniform(-0.2, 2.0, (n, c))
    offsets[rng.random((n, c)) < 0.2] = np.inf          # padding
    offsets[rng.random((n, c)) < 0.05] = 0.0            # on the line
    normals[:, 1::3] = normals[:, ::3][:, : normals[:, 1::3].shape[1]]  # coinciding lines: ties
    offsets[:, 1::3] = offsets[:, ::3][:, : offsets[:, 1::3].shape[1]]
    directions[:, : k // 4] = normals[:, :1]            # rays along a normal
    return directions, normals, offsets


@pytest.mark.parametrize("shape", [(50, 64, 1), (40, 16, 9), (30, 1, 24), (5, 3, 40)])
def test_halfplane_extent_equals_numpy(shape):
    rng = np.random.default_rng(sum(shape))
    d, nrm, off = _halfplanes(rng, *shape)
    d[0, 0, 0] = np.nan  # numpy's NaN rule: the first NaN wins the argmax
    nrm[1, 0, 1] = np.nan
    for with_index in (False, True):
        got = halfplane_extent(d, nrm, off, with_index=with_index)
        want = ref.halfplane_extent(d, nrm, off, with_index=with_index)
        for a, b in zip(got if with_index else (got,), want if with_index else (want,)):
            _same(a, b)
    # broadcast (stride-0) directions, as the controller passes its uniform rays
    base = np.broadcast_to(d[:1], d.shape)
    _same(halfplane_extent(base, nrm, off), ref.halfplane_extent(base, nrm, off))


def test_halfplane_columns_read_only_the_first_columns():
    rng = np.random.default_rng(7)
    d, nrm, off = _halfplanes(rng, 40, 20, 12)
    cols = rng.integers(1, 13, 40)
    ext, which = halfplane_extent(d, nrm, off, with_index=True, columns=cols)
    for i in range(40):
        e, w = ref.halfplane_extent(d[i:i + 1], nrm[i:i + 1, :cols[i]], off[i:i + 1, :cols[i]], with_index=True)
        _same(ext[i], e[0])
        _same(which[i], w[0])


def _stars(rng, n, k):
    """Star polygons with repeated vertices (padding), collinear runs and zero-area rows."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, (n, k)), axis=1)
    rad = rng.uniform(0.05, 1.5, (n, k))
    v = np.stack([np.cos(ang), np.sin(ang)], axis=2) * rad[..., None]
    v[:, k // 2:k // 2 + 3] = v[:, k // 2:k // 2 + 1]               # repeats
    t = np.linspace(0, 1, 5)[None, :, None]
    v[:, 2:7] = v[:, 1:2] + t * (v[:, 7:8] - v[:, 1:2])             # a straight edge
    v[:, -3:] = v[:, -4:-3]                                          # padding
    v[0] = 0.0                                                       # an empty cell
    v[1, :, 1] = 0.0                                                 # all on a line
    return v


def test_drop_collinear_equals_numpy():
    rng = np.random.default_rng(4)
    for k in (1, 3, 4, 9, 40):
        v = _stars(rng, 30, k) if k >= 9 else rng.normal(size=(30, k, 2))
        _same(drop_collinear_vertices(v), ref.drop_collinear_vertices(v))


@pytest.mark.parametrize("rule", ["deg1", "deg2", "deg5"])
def test_fan_centroid_equals_numpy(navs, rule):
    rng = np.random.default_rng(5)
    nav = navs[0]
    x0, y0, x1, y1 = nav.bounds
    centres = rng.uniform([x0 + 2, y0 + 2], [x1 - 2, y1 - 2], (60, 2))
    verts = _stars(rng, 60, 40)
    f0 = nav.value(centres)

    def exponent(q, owner, k=3.0):
        # steep (k = 3) and kinked (the grid's min-plus ridges): both refinement triggers
        return k * (nav.value(q) - f0[owner])

    got = fan_centroid(centres, verts, exponent, rule)
    want = ref.fan_centroid(centres, verts, exponent, rule)
    _same(got[0], want[0])
    _same(got[1], want[1])


def test_crossings_equal_numpy():
    rng = np.random.default_rng(6)
    d, nrm, off = _halfplanes(rng, 80, 64, 10)
    ext, which = halfplane_extent(d, nrm, off, with_index=True)
    which = np.where(ext < 1.2, which, -1)
    for a, b in zip(ctl._crossings(which, nrm, off, 1.2), ref._crossings(which, nrm, off, 1.2)):
        _same(a, b)


def _flock(nav, rng, n, spread, radius):
    """A valid flock around an admissible point of the map: admissible positions, more than
    2·radius (+1 mm) apart (greedy thinning), so every drawn example is compared, none skipped."""
    x0, y0, x1, y1 = nav.bounds
    spots = rng.uniform([x0, y0], [x1, y1], (200, 2))
    centre = spots[nav.is_admissible(spots)][0]
    p = np.concatenate([centre[None], centre + rng.normal(scale=spread, size=(4 * n, 2))])
    p = p[nav.is_admissible(p)]
    kept = []
    for q in p:
        if all(np.hypot(*(q - k)) > 2.0 * radius + 1e-3 for k in kept):
            kept.append(q)
        if len(kept) == n:
            break
    return ctl.validate_positions(np.array(kept).reshape(-1, 2), nav, radius)


def _no_column_cut(monkeypatch):
    real = ctl_cell._prune_constraints
    monkeypatch.setattr(ctl_cell, "_prune_constraints", lambda *a: real(*a)[:2] + (None,))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 30), spread=st.floats(0.3, 4.0))
def test_per_row_columns_give_the_full_cells(seed, n, spread):
    """Reading each row's own needed half-planes gives the cells, extents along any ray and
    steps that the flock's widest set gives (the cut is exact, not an approximation)."""
    rng = np.random.default_rng(seed)
    nav = _nav("random", seed % 50)
    params = ControllerParams(d=1.0, R=3.0, radius=0.1)
    p = _flock(nav, rng, n, spread, params.radius)
    assert len(p) >= 1  # the centre at least
    a = compute_safe_sets(p, nav, params)
    step_a = flock_step(p, nav, params)
    with pytest.MonkeyPatch.context() as mp:
        _no_column_cut(mp)
        b = compute_safe_sets(p, nav, params)
        step_b = flock_step(p, nav, params)
    _same(a.extent, b.extent)
    _same(a.angles, b.angles)
    dirs = rng.normal(size=(len(p), 33, 2))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    rows = np.arange(len(p))
    _same(ray_extent(a, rows, dirs, nav, params), ray_extent(b, rows, dirs, nav, params))
    _same(step_a.next_positions, step_b.next_positions)
    _same(step_a.centroid, step_b.centroid)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 25), spread=st.floats(0.3, 3.0),
       descent=st.booleans())
def test_compiled_solver_equals_numpy(seed, n, spread, descent):
    """Problem (3)'s solver (the safety filter's projection): the compiled ray samples and
    bisection give the numpy path's points and feasibility, bit for bit (the numpy path stays
    for 8-connectivity grids)."""
    rng = np.random.default_rng(seed)
    nav = _nav("stars", seed % 40)
    params = ControllerParams(d=1.0, R=3.0, radius=0.1)
    p = _flock(nav, rng, n, spread, params.radius)
    assert len(p) >= 1  # the centre at least
    safe = compute_safe_sets(p, nav, params)
    proposals = p + rng.uniform(-1, 1, p.shape) * params.u_max * 1.5
    got = ctl.nearest_safe_points(safe, proposals, nav, params, descent=descent)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ctl.Terrain, "grid_tables", lambda self, rows: None)
        want = ctl.nearest_safe_points(safe, proposals, nav, params, descent=descent)
    for a, b in zip(got, want):
        _same(a, b)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 20), spread=st.floats(0.3, 3.0))
def test_compiled_pattern_search_equals_numpy(navs, seed, n, spread):
    """The solver's feasible pattern search, compiled (``_kernels.pattern_search``), gives the
    numpy iterations' points bit for bit: two flocks on two maps of a NavigationStack (the
    vector env's case), with the pruned half-plane columns, rows in contact, rows without
    obstacle walks, and start points on the vehicle (a zero-length trial), on the target (a
    zero move towards it), far outside W_i and NaN."""
    rng = np.random.default_rng(seed)
    params = ControllerParams(d=1.0, R=3.0, radius=0.1)
    maps = [navs[seed % 3], _nav("stars", seed % 40)]
    flocks = [_flock(nav, rng, n, spread, params.radius) for nav in maps]
    stack = NavigationStack(maps)
    p = np.concatenate(flocks)
    slots = np.repeat([0, 1], [len(f) for f in flocks])
    groups = slots.copy()
    safe = compute_safe_sets(p, stack, params, maps=slots, groups=groups)
    m = len(p)
    vehicles = rng.permutation(m)[: max(1, m - 1)]
    start = p[vehicles] + rng.uniform(-1, 1, (len(vehicles), 2)) * params.u_max * rng.choice([0.3, 1.0, 4.0])
    target = p[vehicles] + rng.uniform(-1, 1, (len(vehicles), 2)) * params.u_max * 2.0
    start[::5] = p[vehicles[::5]]          # on the vehicle
    target[1::5] = start[1::5]             # on the target
    if len(vehicles) > 3:
        start[3] = np.nan
    d2 = np.sum((start - target) ** 2, axis=1)
    d2[::7] = np.inf
    f_limit = ctl.Terrain(stack, slots).value(p[vehicles], vehicles) - rng.choice([params.epsilon, 0.05])
    offsets = safe.offsets.copy()
    offsets[vehicles[:1]] = np.minimum(offsets[vehicles[:1]], -1e-3)  # in contact
    cases = [safe, dataclasses.replace(safe, offsets=offsets, columns=None)]
    for case in cases:
        want = ctl._pattern_search(vehicles, start, d2, target, f_limit, case, ctl.Terrain(stack, slots), params)
        got = ctl._pattern_search_compiled(vehicles, start, d2, target, f_limit, case, ctl.Terrain(stack, slots),
                                           params)
        _same(got, want)


@pytest.mark.parametrize("k", [1.0, 3.3])
def test_fused_grid_exponent_equals_its_points(navs, k):
    """The controller's density evaluated on the fan in compiled code (GridExponent.on_fan,
    .on_sub_triangles) gives the centroid that evaluating it at the stored points gives, one
    map and a stack of maps, all vehicles and a subset (the fallback's rows)."""
    rng = np.random.default_rng(8)
    stack = NavigationStack(navs)
    for nav, maps in ((navs[1], None), (stack, rng.integers(0, len(navs), 50))):
        terrain = ctl.Terrain(nav, maps)
        mine = navs[1] if maps is None else None
        owners = maps if maps is not None else range(50)
        centres = np.array([(mine or navs[m]).goal + rng.uniform(-6, 6, 2) for m in owners])
        verts = _stars(rng, 50, 30)
        f0 = terrain.value(centres)
        for vehicles in (None, np.sort(rng.choice(50, 20, replace=False))):
            ge = ctl.GridExponent(terrain, f0, k, vehicles)
            c, v = (centres, verts) if vehicles is None else (centres[vehicles], verts[vehicles])
            got = fan_centroid(c, v, ge, "deg5")
            want = fan_centroid(c, v, lambda q, owner: ge(q, owner), "deg5")
            _same(got[0], want[0])
            _same(got[1], want[1])


# ------------------------------------------------------------------ map building: blocking, BFS
def _blocked_both(nav, parts=None):
    """(shapely's blocked set, the compiled one) of ``parts`` (default: the map's own) on nav's grid."""
    parts = nav._inflated_parts if parts is None else parts
    want = nav._blocked_by_frame()
    ref.block_parts(nav, want, parts)
    got = nav._blocked_by_frame()
    nav._block_parts(got, parts)
    return want, got


@pytest.mark.parametrize("name, seeds", [("families", range(16)), ("random", range(4)), ("stars", [0]),
                                         ("u-trap", [0]), ("paper-fig3", [0]), ("paper-fig6", [0]),
                                         ("forest", [0]), ("two-gaps", [0]), ("corridor", [0])])
def test_blocking_and_bfs_equal_shapely_on_maps(name, seeds):
    """The blocked nodes (a node's closed square meets an inflated obstacle) and the BFS levels
    are the shapely/numpy code's on the built-in maps and generated family maps."""
    for seed in seeds:
        nav = _nav(name, seed)
        want, got = _blocked_both(nav)
        assert np.array_equal(want, got), f"{name} seed {seed}: {int((want != got).sum())} nodes differ"
        assert np.array_equal(got, nav._blocked)
        if nav.connectivity == 4:
            _same(ref.bfs4(nav, nav._blocked), nav._F)


def _polygon(rng, centre, size, k, snap):
    """A random simple polygon (star-shaped about ``centre``, non-convex), vertices optionally
    snapped to a lattice of pitch ``snap`` (ties: edges along and through node squares' sides)."""
    from shapely.geometry import Polygon

    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    rad = size * rng.uniform(0.3, 1.0, k)
    pts = centre + np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    if snap:
        pts = np.round(pts / snap) * snap
    poly = Polygon(pts)
    return poly if poly.is_valid and poly.area > 0 else poly.buffer(0)


def _square_truth(nav, parts):
    """The definition, node by node: the node's closed square (its sides at node ± h/2) meets a
    part, by GEOS's exact intersection predicate (a single touching point counts)."""
    import shapely

    h2 = 0.5 * nav.resolution
    X, Y = np.meshgrid(nav.node_x, nav.node_y, indexing="ij")
    boxes = shapely.box(X - h2, Y - h2, X + h2, Y + h2).ravel()
    hit, _ = shapely.STRtree(parts).query(boxes, predicate="intersects")
    truth = nav._blocked_by_frame()
    truth.ravel()[np.unique(hit)] = True
    return truth


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), k=st.integers(3, 14), snap=st.sampled_from([0.0, 0.125, 0.25, 0.5]),
       h=st.sampled_from([0.1, 0.125, 0.25, 0.3, 0.5]), with_hole=st.booleans())
def test_blocking_is_exact_on_drawn_polygons(seed, k, snap, h, with_hole):
    """Random non-convex polygons (with holes, unions of overlapping parts, vertices on the grid's
    half-lattice so that square sides run along edges and touch polygon vertices exactly): the
    compiled blocked set is the definition's, node by node, a touching corner included, wherever
    the arithmetic is exact (dyadic h).  (The shapely union it replaced could miss such a touch:
    its overlay rounds where hulls cross, e.g. seed 0, k 5, snap 0.125, h 0.125: one node.)  Off
    the lattice it is also the union's."""
    from voroflock_env.navigation import NavigationFunction

    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(int(rng.integers(1, 4))):
        p = _polygon(rng, rng.uniform(3, 9, 2), rng.uniform(0.3, 3.0), k, snap)
        if with_hole and p.area > 1.0:
            p = p.difference(p.centroid.buffer(0.2 * np.sqrt(p.area), quad_segs=3))
        polys.append(p)
    nav = NavigationFunction((0.0, 0.0, 12.0, 12.0), (0.5, 0.5), [], resolution=h, inflation=0.0)
    parts = [q for p in polys for q in getattr(p, "geoms", [p]) if not q.is_empty]
    want, got = _blocked_both(nav, parts)
    truth = _square_truth(nav, parts)
    if h in (0.125, 0.25, 0.5):
        # every coordinate and every ± h/2 is exact: the definition has one answer
        assert np.array_equal(got, truth), f"{int((got != truth).sum())} nodes differ from the definition"
    if snap == 0.0:
        assert np.array_equal(want, got), f"{int((want != got).sum())} nodes differ from the union's"
    # a tie on the lattice with an inexact h/2 is decided by rounding, which each formulation does
    # at its own place (node ± h/2, vertex ± h/2, the union's overlay): a node may differ from
    # the definition only where its square just touches (within 1e-9 m) a part
    _differ_only_at_ties(nav, parts, got, truth)


def _differ_only_at_ties(nav, parts, got, truth, tol=1e-9):
    import shapely

    h2 = 0.5 * nav.resolution
    for i, j in np.argwhere(got != truth):
        x, y = nav.node_x[i], nav.node_y[j]
        if got[i, j]:   # blocked, but the rounded square misses: it must miss by less than tol
            near = shapely.box(x - h2, y - h2, x + h2, y + h2)
            assert min(shapely.distance(near, p) for p in parts) < tol, (x, y)
        else:           # free, but the rounded square meets: a square smaller by tol must not
            inner = shapely.box(x - h2 + tol, y - h2 + tol, x + h2 - tol, y + h2 - tol)
            assert not any(shapely.intersects(inner, p) for p in parts), (x, y)


def test_blocking_decides_nodes_on_hull_sides_exactly():
    """Slanted edges whose hull sides pass exactly through grid nodes: the double evaluation
    cannot certify those tests, the rational fallback decides them, as the definition says."""
    from shapely.geometry import Polygon
    from voroflock_env.navigation import NavigationFunction

    h = 0.25
    nav = NavigationFunction((0.0, 0.0, 8.0, 8.0), (0.5, 0.5), [], resolution=h, inflation=0.0)
    # slope-1 and slope-2 edges from vertices a half-node off the grid: the hull's slanted sides
    # run through the corners of node squares, i.e. through nodes
    tri = Polygon([(2.125, 2.125), (5.125, 5.125), (5.125, 2.125)])
    kite = Polygon([(3.0, 1.0), (4.0, 3.0), (3.5, 6.0), (2.0, 3.0)])
    for parts in ([tri], [kite], [tri, kite]):
        want, got = _blocked_both(nav, parts)
        assert np.array_equal(got, _square_truth(nav, parts))
    # and the fallback was needed: the compiled pass alone leaves such tests undecided
    from voroflock_env.navigation import _kernels

    ring = np.asarray(tri.exterior.coords)
    a, c = ring[:-1], ring[1:]
    undecided = np.empty((64, 3), dtype=np.int64)
    n = _kernels.block_edge_hulls(np.zeros(nav.shape, bool), nav.node_x, nav.node_y, a[:, 0].copy(),
                                  a[:, 1].copy(), c[:, 0].copy(), c[:, 1].copy(), 0.5 * h, undecided)
    assert n > 0


def _random_segments(rng, n_short=300, n_long=12, size=20.0):
    """Short staircase-like edges and a few long slanted segments, some far outside the rest."""
    a = rng.uniform(0, size, (n_short, 2))
    step = rng.choice([-1.0, 1.0], (n_short, 1)) * rng.uniform(0.05, 0.3, (n_short, 1))
    axis = rng.integers(0, 2, n_short)
    b = a + np.where(axis[:, None] == 0, np.hstack([step, 0 * step]), np.hstack([0 * step, step]))
    c = rng.uniform(-5, size + 5, (n_long, 2))
    d = c + rng.uniform(-15, 15, (n_long, 2))
    seg = np.concatenate([np.stack([a, b], 1), np.stack([c, d], 1), [[[0.0, 0.0], [0.0, 0.0]]]])  # + a point
    return seg[rng.permutation(len(seg))]


@pytest.mark.parametrize("seed", range(4))
def test_segment_candidates_hold_every_segment_within_reach(seed):
    """The grid's candidates of each origin contain every segment whose exact distance (shapely)
    is within the query distance — origins inside, on segments, at their ends, outside the
    segments' box, far away, NaN — each pair once; and the casts equal the STRtree's."""
    from voroflock_env.geometry import SegmentRayCaster

    rng = np.random.default_rng(seed)
    segs = _random_segments(rng)
    caster = SegmentRayCaster(segs)
    origins = np.concatenate([rng.uniform(-8, 28, (400, 2)), segs[:50, 0], 0.5 * (segs[50:80, 0] + segs[50:80, 1]),
                              [[1e4, -1e4], [np.nan, 3.0]]])
    lines = shapely.linestrings(segs)
    for dist in (0.0, 0.07, 1.0, 3.0, 9.5):
        pts, idx = caster.candidates(origins, dist)
        pairs = set(zip(pts.tolist(), idx.tolist()))
        assert len(pairs) == len(pts)  # each pair once
        d = shapely.distance(shapely.points(origins)[:, None], lines[None, :])
        want = set(zip(*np.nonzero(d <= dist)))
        assert want <= pairs, sorted(want - pairs)[:5]
    ang = np.arange(16) * (2 * np.pi / 16)
    dirs = np.stack([np.cos(ang), np.sin(ang)], 1)
    for rng_m in (0.3, 3.0):
        assert np.array_equal(caster.cast(origins[:-1], dirs, rng_m), ref.tree_cast(segs, origins[:-1], dirs, rng_m))
    one = dirs[rng.integers(0, 16, len(origins) - 1)]
    lengths = rng.uniform(0.0, 2.0, len(origins) - 1)
    assert np.array_equal(caster.cast_each(origins[:-1], one, lengths),
                          ref.tree_cast_each(segs, origins[:-1], one, lengths))


@pytest.mark.parametrize("name", ["paper-fig3", "two-gaps", "u-trap", "forest", "random", "families"])
def test_outline_casts_equal_the_strtree_query(name):
    """On the built-in maps' motion-obstacle outlines (per edge, and merged for the range
    rays): the grid-candidate casts equal the STRtree-candidate casts bit for bit."""
    from voroflock_env.geometry import SegmentRayCaster
    from voroflock_env.scenario import load_scenario

    rng = np.random.default_rng(5)
    s = load_scenario(name)
    s = s.realize(rng) if s.procedural is not None else s
    outline = s.navigation_function().motion_obstacle()
    xmin, ymin, xmax, ymax = s.map.bounds
    origins = rng.uniform([xmin - 1, ymin - 1], [xmax + 1, ymax + 1], (1500, 2))
    ang = np.arange(16) * (2 * np.pi / 16)
    dirs = np.stack([np.cos(ang), np.sin(ang)], 1)
    for geom in (outline, shapely.simplify(outline, 0.0)):
        caster = SegmentRayCaster.from_geometry(geom)
        assert np.array_equal(caster.cast(origins, dirs, 3.0), ref.tree_cast(caster.segments, origins, dirs, 3.0))
        one = dirs[rng.integers(0, 16, len(origins))]
        lengths = rng.uniform(0.0, 0.5, len(origins))
        assert np.array_equal(caster.cast_each(origins, one, lengths),
                              ref.tree_cast_each(caster.segments, origins, one, lengths))


def test_empty_segment_sets_cast_nothing():
    from voroflock_env.geometry import SegmentRayCaster, SegmentStack

    empty = SegmentRayCaster(np.zeros((0, 2, 2)))
    full = SegmentRayCaster(np.array([[[1.0, -1.0], [1.0, 1.0]]]))  # blocked side: x < 1
    o = np.array([[2.0, 0.0], [5.0, 0.0]])
    d = np.array([[-1.0, 0.0]])
    assert np.array_equal(empty.cast(o, d, 3.0), np.full((2, 1), 3.0))
    stack = SegmentStack([empty, full], reach=3.0)
    assert np.array_equal(stack.cast(o, d, 3.0, np.array([0, 1])), [[3.0], [3.0]])
    assert np.array_equal(stack.cast(o, d, 3.0, np.array([1, 1])), [[1.0], [3.0]])
    assert np.array_equal(stack.cast_each(o, d.repeat(2, 0), np.array([2.0, 2.0]), np.array([1, 0])), [1.0, np.inf])


# ---------------------------------------------- neighbour lists, half-planes, polar cells, fan (issue 34):
# the compiled pipeline equals the numpy formulations it replaced (written out below), bit for bit.
from voroflock_env import sensing  # noqa: E402
from voroflock_env.controller import neighbours as ctl_nbr, terrain as ctl_terrain  # noqa: E402
from voroflock_env._lazy import cell_kernels as _cells, controller_kernels as _ckernels  # noqa: E402
from voroflock_env.geometry import (candidate_pairs, near_pairs, neighbour_lists, neighbour_order,  # noqa: E402
                                    star_polygon_area)


def _ref_neighbour_pairs(positions, R, groups=None):
    """sensing.neighbour_pairs' sparse path before the lists: a lexsort of every pair."""
    pairs = candidate_pairs(positions, R, groups)
    src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    dist = np.linalg.norm(positions[dst] - positions[src], axis=1)
    keep = dist < R
    src, dst, dist = src[keep], dst[keep], dist[keep]
    order = np.lexsort((dst, dist, src))
    return src[order], dst[order], dist[order]


def _ref_find_neighbours(positions, R, groups=None):
    n = len(positions)
    src, dst, _ = _ref_neighbour_pairs(positions, R, groups)
    order = np.lexsort((dst, src))  # by index: the table's order
    src, dst = src[order], dst[order]
    count = np.bincount(src, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    out = np.full((n, int(count.max(initial=0))), -1, dtype=np.intp)
    out[src, np.arange(len(src)) - start[src]] = dst
    return out, count


def _ref_halfplanes(positions, params, groups=None):
    nbr, count = _ref_find_neighbours(positions, params.R, groups)
    mask = nbr >= 0
    rel = positions[np.where(mask, nbr, 0)] - positions[:, None, :]
    rel = np.where(mask[..., None], rel, 0.0)
    mirrored = ctl.needs_mirrors(rel, mask) & bool(params.mirror_neighbours)
    dist = np.linalg.norm(rel, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(mask[..., None], rel / dist[..., None], 0.0)
    half = 0.5 * dist - params.radius
    safe_real = np.where(half >= 0.0, np.maximum(half - params.safety_margin, 0.0), half - params.safety_margin)
    mirror_off = np.where(mask & mirrored[:, None], 0.5 * params.d, np.inf)
    normals = np.concatenate([unit, -unit], axis=1)
    safe_off = np.concatenate([np.where(mask, safe_real, np.inf), mirror_off], axis=1)
    point_off = np.concatenate([np.where(mask, 0.5 * dist, np.inf), mirror_off], axis=1)
    return normals, safe_off, point_off, nbr, count, mirrored


def _flocks(rng):
    """Flocks of 70-220: a hexagonal lattice (equal distances: ties everywhere), a jittered one, a
    cloud with two vehicles at one point (a zero distance), a unit square lattice, an edge."""
    i, j = np.meshgrid(np.arange(14), np.arange(12))
    lattice = np.stack([i + 0.5 * (j % 2), j * np.sqrt(3) / 2], axis=-1).reshape(-1, 2) * 0.6
    cloud = rng.uniform(0, 9, (220, 2))
    cloud[5] = cloud[9]
    square = np.stack(np.meshgrid(np.arange(10.0), np.arange(8.0)), axis=-1).reshape(-1, 2)  # |p_j - p_i| = d
    return [lattice, lattice / 0.6 + rng.normal(scale=0.02, size=lattice.shape), cloud, square, lattice[:70] + 20.0]


@pytest.mark.parametrize("R", [3.0, 1.0, 0.7])
def test_neighbour_lists_equal_numpy(R):
    rng = np.random.default_rng(11)
    for p in _flocks(rng):
        src, dst, dist = _ref_neighbour_pairs(p, R)
        for a, b in zip(sensing.neighbour_pairs(p, R), (src, dst, dist)):
            _same(a, b)
        for a, b in zip(ctl.find_neighbours(p, R), _ref_find_neighbours(p, R)):
            _same(a, b)
        start, d2, dist2 = neighbour_lists(p, R)
        order = neighbour_order(start, dist2)
        s2 = np.repeat(np.arange(len(p)), np.diff(start))
        _same(start[s2] + order, np.lexsort((d2, dist2, s2)))  # by distance, ties by index
        assert {tuple(x) for x in candidate_pairs(p, R)} <= {tuple(x) for x in near_pairs(p, R)}
    # groups: a vector env's flocks (large ones: the cKDTree path; small ones: the dense table)
    for size in (80, 30):
        p = np.concatenate([rng.uniform(0, 6, (size, 2)) for _ in range(3)])
        groups = np.repeat(np.arange(3), size)
        for a, b in zip(sensing.neighbour_pairs(p, R, groups), _ref_neighbour_pairs(p, R, groups)):
            _same(a, b)
        for a, b in zip(ctl.find_neighbours(p, R, groups), _ref_find_neighbours(p, R, groups)):
            _same(a, b)


def test_neighbour_terms_equal_numpy():
    rng = np.random.default_rng(12)
    for p in _flocks(rng) + [rng.uniform(0, 4, (40, 2))]:
        for k in (0, 6):
            src, dst, dist = _ref_neighbour_pairs(p, 3.0)
            want = sensing.formation_terms(len(p), src, dist, 1.0) + sensing.nearest_neighbours(p, src, dst, k, 3.0)
            for a, b in zip(sensing.neighbour_terms(p, 3.0, 1.0, k), want):
                _same(a, b)


@pytest.mark.parametrize("radius, margin, mirror", [(0.1, 1e-6, True), (0.0, 0.0, True), (0.25, 0.01, False)])
def test_halfplane_lists_equal_numpy(radius, margin, mirror):
    """The tables, the mirror rule and both sorted offset sets (what _prune_constraints cuts)."""
    rng = np.random.default_rng(13)
    params = ControllerParams(d=1.0, R=3.0, radius=radius, safety_margin=margin, mirror_neighbours=mirror)
    for p in _flocks(rng):
        want = _ref_halfplanes(p, params)
        for a, b in zip(ctl_nbr._halfplanes(p, params), want):
            _same(a, b)
        lists, normals = ctl_nbr.HalfplaneLists(p, params), want[0]
        assert lists.ordered
        for which, offsets in (("safe", want[1]), ("point", want[2])):
            order = np.argsort(offsets, axis=1, kind="stable")
            src = lists.source(which)
            for width in (0, 1, 8, offsets.shape[1]):
                got_n, got_b = src.columns(width)
                _same(got_n, np.take_along_axis(normals, order[:, :width, None], axis=1))
                _same(got_b, np.take_along_axis(offsets, order[:, :width], axis=1))
            bound = rng.uniform(0.0, 2.0, len(p))
            _same(src.count_below(bound), (offsets < bound[:, None]).sum(axis=1))


def test_column_order_equals_argsort():
    rng = np.random.default_rng(14)
    off = rng.choice([0.0, -0.0, 0.5, 0.5 + 1e-16, 1.0, np.inf, np.nan, -np.inf, 2.0], size=(60, 37))
    off[:20] = rng.uniform(-1, 1, (20, 37))
    _same(_cells.column_order(off), np.argsort(off, axis=1, kind="stable"))


def test_pruned_cells_from_lists_equal_the_tables():
    """_prune_constraints from the lists (sorted columns, counts) gives the tables' cut."""
    rng = np.random.default_rng(15)
    params = ControllerParams(d=1.0, R=3.0, radius=0.1)
    for p in _flocks(rng):
        n, k = len(p), params.n_rays
        base = (np.arange(k) + 0.5) * (2 * np.pi / k)
        dirs = np.broadcast_to(np.stack([np.cos(base), np.sin(base)], axis=1), (n, k, 2))
        angles = np.broadcast_to(base, (n, k))
        normals, safe_off, point_off, *_ = _ref_halfplanes(p, params)
        lists = ctl_nbr.HalfplaneLists(p, params)
        for which, offsets, disc in (("safe", safe_off, params.disc_radius), ("point", point_off, 0.5 * params.R)):
            got = ctl_cell._prune_constraints(dirs, angles, None, None, disc, lists.source(which))
            want = ctl_cell._prune_constraints(dirs, angles, normals, offsets, disc)
            # the numpy formulation of the head's bound
            order = np.argsort(offsets, axis=1, kind="stable")
            head_n = np.take_along_axis(normals, order[:, :8, None], axis=1)
            head_b = np.take_along_axis(offsets, order[:, :8], axis=1)
            ext, w = halfplane_extent(dirs, head_n, head_b, with_index=True)
            w = np.where(ext < disc, w, -1)
            rows, cols, theta, radius = ref._crossings(w, head_n, head_b, disc)
            trusted = np.isfinite(radius) & ctl_cell._in_sector(theta, rows, cols, angles)
            bound = np.minimum(ext, disc).max(axis=1)
            np.maximum.at(bound, rows, np.where(trusted, np.minimum(radius, disc), np.inf))
            needed = (offsets < bound[:, None]).sum(axis=1)
            keep = max(8, int(needed.max()))
            _same(want[0], np.take_along_axis(normals, order[:, :keep, None], axis=1))
            _same(want[2], np.maximum(needed, 8))
            for a, b in zip(got, want):
                _same(a, b)


def test_polar_cell_kernels_equal_numpy():
    """The vertex rays (mod, sector test), the head's bound, the rows' extents and the merge
    with gathered directions, against their numpy formulations, NaN (parallel lines) included."""
    rng = np.random.default_rng(16)
    n, k, disc = 80, 64, 1.2
    d, nrm, off = _halfplanes(rng, n, k, 12)
    base = (np.arange(k) + 0.5) * (2 * np.pi / k)
    dirs = np.broadcast_to(np.stack([np.cos(base), np.sin(base)], axis=1), (n, k, 2))
    angles = np.broadcast_to(base, (n, k))
    ext, which = halfplane_extent(dirs, nrm, off, with_index=True)
    which = np.where(ext < disc, which, -1)
    rows, cols, px, py = _ckernels.line_crossings(which, nrm, off, disc)
    real = len(rows)  # (at most one crossing per interval: the merge's input)
    # parallel lines (NaN), a point at infinity, the centre (a signed zero), the last interval
    rows, cols = np.r_[rows, 0, 1, 2, 3], np.r_[cols, 5, k - 1, 0, k - 1]
    px, py = np.r_[px, np.nan, np.inf, 0.0, 1.0], np.r_[py, np.nan, 1.0, -0.0, -1e-3]
    theta, radius = np.mod(np.arctan2(py, px), 2 * np.pi), np.hypot(px, py)
    keep = np.isfinite(theta) & ctl_cell._in_sector(theta, rows, cols, angles)
    for a, b in zip(_cells.vertex_rays(rows, cols, np.arctan2(py, px), angles, 2 * np.pi), (rows, cols, theta)):
        _same(a, b[keep])
    trusted = np.isfinite(radius) & ctl_cell._in_sector(theta, rows, cols, angles)
    bound = np.minimum(ext, disc).max(axis=1)
    np.maximum.at(bound, rows, np.where(trusted, np.minimum(radius, disc), np.inf))
    _same(_cells.crossing_bound(ext, disc, rows, cols, np.arctan2(py, px), px, py, angles, 2 * np.pi), bound)
    keep[real:] = False
    r, c, t = rows[keep], cols[keep], theta[keep]
    vdir = np.stack([np.cos(t), np.sin(t)], axis=1)
    columns = rng.integers(1, 13, n)
    for cut in (None, columns):
        want = halfplane_extent(vdir[:, None, :], nrm[r], off[r], columns=None if cut is None else cut[r])[:, 0]
        _same(_cells.halfplane_rows_extent(vdir, r, nrm, off, np.zeros(0, dtype=np.intp) if cut is None else cut), want)
    vext = halfplane_extent(vdir[:, None, :], nrm[r], off[r])[:, 0]
    extra = np.full((n, k), np.inf)
    extra[r, c] = t
    extra_ext = np.full((n, k), np.inf)
    extra_ext[r, c] = vext
    ang_w, ext_w = _ckernels.merge_vertex_rays(base, ext, extra, extra_ext)
    for cap in (np.inf, 0.9):
        got = _cells.merge_vertex_rays_dirs(base, np.ascontiguousarray(dirs[0]), ext, r, c, t, vdir, vext, cap)
        _same(got[0], ang_w)
        _same(got[1], np.stack([np.cos(ang_w), np.sin(ang_w)], axis=2))
        _same(got[2], np.minimum(ext_w, cap))
    _same(_cells.star_area(got[1], got[2]), star_polygon_area(got[1] * got[2][:, :, None]))


@pytest.mark.parametrize("k", [1.0, 3.3])
def test_live_fan_centroid_equals_fan_centroid(navs, k):
    """The centroid over the live triangles (GridExponent, compiled) equals fan_centroid's over
    all of them, one map and a stack, all vehicles and a subset."""
    rng = np.random.default_rng(17)
    stack = NavigationStack(navs)
    for nav, maps in ((navs[1], None), (stack, rng.integers(0, len(navs), 50))):
        terrain = ctl.Terrain(nav, maps)
        owners = maps if maps is not None else range(50)
        centres = np.array([(navs[1] if maps is None else navs[m]).goal + rng.uniform(-6, 6, 2) for m in owners])
        verts = _stars(rng, 50, 30)
        f0 = terrain.value(centres)
        for vehicles in (None, np.sort(rng.choice(50, 20, replace=False))):
            ge = ctl.GridExponent(terrain, f0, k, vehicles)
            c, v = (centres, verts) if vehicles is None else (centres[vehicles], verts[vehicles])
            for rule in ("deg5", "deg2"):
                got = ctl_terrain.grid_fan_centroid(c, v, ge, rule)
                want = fan_centroid(c, v, ge, rule)
                _same(got[0], want[0])
                _same(got[1], want[1])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(65, 160), spread=st.floats(0.4, 2.5))
def test_flock_step_from_lists_equals_tables(seed, n, spread):
    """A flock beyond the dense table: the step from the neighbour lists (sorted columns) equals
    the one from the padded tables sorted by numpy (the lists' fallback), bit for bit."""
    rng = np.random.default_rng(seed)
    nav = _nav("random", seed % 20)
    params = ControllerParams(d=1.0, R=3.0, radius=0.1)
    p = _flock(nav, rng, n, spread, params.radius)
    a = flock_step(p, nav, params)
    real_init = ctl_nbr.HalfplaneLists.__init__

    def unordered(self, *args, **kwargs):  # the fallback: the padded tables, sorted by column_order
        real_init(self, *args, **kwargs)
        self.ordered = False

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ctl_nbr.HalfplaneLists, "__init__", unordered)
        b = flock_step(p, nav, params)
    for name in ("next_positions", "centroid", "coverage", "area", "mirrored", "feasible"):
        _same(getattr(a, name), getattr(b, name))
    for name in ("normals", "offsets", "extent", "angles", "columns"):
        _same(getattr(a.safe_sets, name), getattr(b.safe_sets, name))
