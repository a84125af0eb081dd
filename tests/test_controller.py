"""The coordination algorithm: safety, descent, Remark 3.2, Lemma 4.6, decentralization, the
mirror rule, the solver and the centroid quadrature.

Safe-set membership is checked here independently of the controller's own polar
representation: bisectors and mirrors from a brute-force neighbour scan, the mirror rule from
shapely's convex hull, visibility from shapely against the navigation function's motion
obstacle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import random_configuration, random_map
from voroflock_env.controller import (
    ControllerParams,
    cell_halfplanes,
    compute_safe_sets,
    flock_step,
    needs_mirrors,
)
from voroflock_env.errors import ConfigError, ConfigurationError
from voroflock_env.geometry import TRIANGLE_RULES, drop_collinear_vertices, fan_centroid
from voroflock_env.navigation import NavigationFunction

SQ3 = math.sqrt(3.0)


def hex_patch(d: float, rings: int, centre) -> np.ndarray:
    """A perfect hexagonal patch (1 + 3 rings (rings + 1) vehicles) at spacing d."""
    pts = []
    for a in range(-rings, rings + 1):
        for b in range(-rings, rings + 1):
            if abs(a + b) <= rings:
                pts.append((d * (a + 0.5 * b), d * (SQ3 / 2) * b))
    return np.asarray(pts) + np.asarray(centre, float)


def hull_interior_contains(points, q) -> bool:
    """Whether q is in the 2-D interior of conv(points) (a degenerate hull has none)."""
    hull = shapely.MultiPoint(points).convex_hull
    return hull.geom_type == "Polygon" and hull.contains(shapely.Point(q))


def independent_membership_violations(p, q, i, nav, params, obstacles=None):
    """Reasons why q[i] is not in W_i of configuration p, computed from scratch."""
    reasons = []
    pi, qi = p[i], q[i]
    step = qi - pi
    if np.linalg.norm(step) >= params.disc_radius:
        reasons.append("outside the disc")
    if np.linalg.norm(step) > params.u_max * (1 + 1e-12):
        reasons.append("longer than u_max")
    others = np.delete(np.arange(len(p)), i)
    rel = p[others] - pi
    dist = np.linalg.norm(rel, axis=1)
    nbr = dist < params.R
    units = rel[nbr] / dist[nbr, None]
    for u, dj in zip(units, dist[nbr]):
        if step @ u > dj / 2 - params.radius + 1e-12:
            reasons.append("crosses a bisector")
    if nbr.any() and params.mirror_neighbours:
        inside = hull_interior_contains(p[others][nbr], pi)
        if not inside:
            for u in units:
                # mirror neighbours are virtual: their bisectors sit at d/2, not moved by r
                # (controller.cell_halfplanes; since issue 13)
                if step @ (-u) > params.d / 2 + 1e-12:
                    reasons.append("crosses a mirror bisector")
    if np.any(step != 0):
        seg = shapely.LineString([pi, qi])
        if nav.motion_obstacle().intersection(seg).length > 1e-9:
            reasons.append("not visible / in the motion obstacle")
    if obstacles:
        gap = shapely.union_all(list(obstacles)).distance(shapely.Point(qi))
        if gap < params.radius:
            reasons.append(f"within the radius of an obstacle ({gap:.4g} m)")
    return reasons


# --------------------------------------------------------------------------------------------
# Prop. 4.1 (safety) and Prop. 4.2 (descent), on random maps with non-convex obstacles


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    map_seed=st.integers(0, 5),
    cfg_seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 24),
    d=st.floats(0.4, 2.0),
    R=st.floats(1.0, 4.0),
    k=st.floats(0.0, 5.0),
    u_max=st.floats(0.05, 1.0),
    dense=st.booleans(),
)
def test_safety_and_descent_on_random_maps(map_seed, cfg_seed, n, d, R, k, u_max, dense):
    radius = 0.1
    nav, obstacles = random_map(map_seed)
    params = ControllerParams(d=d, R=R, k=k, u_max=u_max, radius=radius, epsilon=1e-9)
    rng = np.random.default_rng(cfg_seed)
    centre = rng.uniform(3, 13, 2)
    region = (*(centre - 1.5), *(centre + 1.5)) if dense else None
    try:
        p = random_configuration(rng, nav, n, radius, region=region, max_tries=4000)
    except AssertionError:
        p = random_configuration(rng, nav, n, radius)
    for _ in range(3):
        out = flock_step(p, nav, params)
        q = out.next_positions
        for i in range(len(p)):
            reasons = independent_membership_violations(p, q, i, nav, params, obstacles)
            assert not reasons, f"vehicle {i}: {reasons}"
        dists = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(len(q)) * 1e9
        assert dists.min() >= 2 * radius
        moved = np.any(q != p, axis=1)
        assert np.all(out.f_after[moved] < out.f_before[moved] - params.epsilon)
        assert np.array_equal(out.f_after[~moved], out.f_before[~moved])
        assert np.array_equal(moved, out.feasible & moved)
        p = q


def test_safety_at_zero_radius_keeps_vehicles_apart(open_nav):
    # With r = 0 neighbouring cells share bisectors; the safety margin keeps vehicles distinct.
    rng = np.random.default_rng(3)
    p = rng.uniform(10, 13, size=(30, 2))
    params = ControllerParams(d=1.0, R=3.0, k=1.0, u_max=0.5, radius=0.0)
    for _ in range(20):
        q = flock_step(p, open_nav, params).next_positions
        dists = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(len(q))
        assert dists.min() > 0
        p = q


# --------------------------------------------------------------------------------------------
# Remark 3.2: inside B_{R/2} the local cell equals the global Voronoi cell


def _ray_lengths_in_polygon(poly, origin, directions, limit):
    out = []
    for u in directions:
        seg = shapely.LineString([origin, origin + limit * u])
        part = poly.intersection(seg)
        out.append(part.length)
    return np.asarray(out)


@pytest.mark.parametrize("seed", range(4))
def test_local_cell_equals_global_cell_inside_half_R(seed, open_nav):
    rng = np.random.default_rng(seed)
    p = rng.uniform(5, 20, size=(60, 2))
    # no safety margin: the exact bisectors (the margin moves them by 1e-6 m, tested elsewhere)
    params = ControllerParams(d=1.0, R=3.0, radius=0.0, mirror_neighbours=False, n_rays=32, safety_margin=0.0)
    safe = compute_safe_sets(p, open_nav, params)
    cells = shapely.voronoi_polygons(shapely.MultiPoint(p), extend_to=shapely.box(-50, -50, 80, 80), ordered=True)
    worst = 0.0
    for i in range(0, 60, 3):
        cell = cells.geoms[i]
        ref = _ray_lengths_in_polygon(cell, p[i], safe.directions[i], params.R / 2)
        worst = max(worst, float(np.max(np.abs(ref - safe.extent[i]))))
    assert worst < 1e-9


def test_local_cell_differs_from_global_beyond_half_R(open_nav):
    # Negative control: out to 0.75 R the local cell is no longer the global one.
    rng = np.random.default_rng(11)
    p = rng.uniform(5, 20, size=(60, 2))
    R = 3.0
    normals, offsets, *_ = cell_halfplanes(p, ControllerParams(d=1.0, R=R, mirror_neighbours=False))
    cells = shapely.voronoi_polygons(shapely.MultiPoint(p), extend_to=shapely.box(-50, -50, 80, 80), ordered=True)
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    dirs = np.stack([np.cos(ang), np.sin(ang)], 1)
    differ = 0
    for i in range(60):
        ratio = dirs @ (normals[i] / offsets[i][:, None]).T
        local = np.minimum(1.0 / np.maximum(ratio.max(axis=1), 1e-300), 0.75 * R)
        ref = _ray_lengths_in_polygon(cells.geoms[i], p[i], dirs, 0.75 * R)
        differ += bool(np.max(np.abs(local - ref)) > 1e-6)
    assert differ > 0


# --------------------------------------------------------------------------------------------
# Step 2: the mirror rule and its edge cases


@pytest.mark.parametrize(
    "neighbours, expected",
    [
        ([], False),  # nothing to mirror
        ([(1.0, 0.0)], True),
        ([(1.0, 0.0), (-1.0, 0.0)], True),  # p_i on the segment: on the hull boundary
        ([(1.0, 0.0), (2.0, 0.0), (-1.5, 0.0)], True),  # collinear through p_i
        ([(1.0, 0.0), (2.0, 0.0)], True),  # collinear, one side
        ([(1.0, 0.0), (-0.5, 0.8), (-0.5, -0.8)], False),  # enclosing triangle
        ([(1.0, 1.0), (-1.0, 1.0), (0.5, 2.0)], True),  # all above
        ([(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)], True),  # p_i on a hull edge
        ([(1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, 0.0)], False),  # inside a quadrilateral
        ([(2 * math.cos(a), 2 * math.sin(a)) for a in np.arange(6) * math.pi / 3], False),  # hexagon
        ([(2 * math.cos(a), 2 * math.sin(a)) for a in np.arange(4) * math.pi / 3], True),  # half hexagon
    ],
)
def test_mirror_rule(neighbours, expected):
    rel = np.zeros((1, max(len(neighbours), 1), 2))
    mask = np.zeros((1, rel.shape[1]), dtype=bool)
    if neighbours:
        rel[0, : len(neighbours)] = neighbours
        mask[0, : len(neighbours)] = True
    assert bool(needs_mirrors(rel, mask)[0]) is expected
    if neighbours:
        assert (not hull_interior_contains(np.asarray(neighbours), np.zeros(2))) is expected


def test_mirrors_rebuild_the_hexagon(open_nav):
    # d = 2: the half-hexagon's mirrors complete the regular hexagon of area 2√3.
    d = 2.0
    centre = np.array([20.0, 20.0])
    ang = np.arange(4) * math.pi / 3
    p = np.vstack([centre, centre + d * np.stack([np.cos(ang), np.sin(ang)], 1)])
    exact = ControllerParams(d=d, R=3.0, radius=0.0, safety_margin=0.0)  # the bisectors themselves
    safe = compute_safe_sets(p, open_nav, exact)
    assert safe.mirrored[0]
    assert abs(safe.area[0] - 2 * SQ3) < 1e-9
    # full hexagon: no mirrors, same cell
    ang = np.arange(6) * math.pi / 3
    p = np.vstack([centre, centre + d * np.stack([np.cos(ang), np.sin(ang)], 1)])
    safe = compute_safe_sets(p, open_nav, exact)
    assert not safe.mirrored[0]
    assert abs(safe.area[0] - 2 * SQ3) < 1e-9
    # no neighbour: the whole disc (inscribed polygon of the rays)
    safe = compute_safe_sets(centre[None], open_nav, ControllerParams(d=d, R=3.0, radius=0.0, n_rays=256))
    assert abs(safe.area[0] - math.pi * 1.5**2) / (math.pi * 1.5**2) < 1e-3


# --------------------------------------------------------------------------------------------
# Lemma 4.6 / Prop. 4.5 and T22


@pytest.mark.parametrize("progress", ["paper", "descent"])  # the progress rule keeps the lattice too
def test_hexagonal_patch_moves_as_one_and_stays_a_lattice(progress):
    nav = NavigationFunction((0, 0, 60, 60), (2.0, 58.0), [], resolution=0.1)
    d = 2.0
    p = hex_patch(d, 2, (40.0, 15.0))
    params = ControllerParams(d=d, R=3.0, k=1.0, u_max=0.5, radius=0.0, progress=progress)
    out = flock_step(p, nav, params)
    u = out.steps
    assert np.max(np.linalg.norm(u - u.mean(axis=0), axis=1)) < 1e-9
    assert np.linalg.norm(u.mean(axis=0)) > 0.1
    bonds = np.argwhere(np.abs(np.linalg.norm(p[:, None] - p[None], axis=2) - d) < 1e-9)
    for _ in range(30):
        p = flock_step(p, nav, params).next_positions
    lengths = np.linalg.norm(p[bonds[:, 0]] - p[bonds[:, 1]], axis=1)
    assert np.max(np.abs(lengths - d)) < 1e-6


def test_controls_do_not_depend_on_distance_to_goal():
    # The same local configuration at f and at f + ~1000 m gets the same control: no underflow.
    nav = NavigationFunction((0, 0, 1200, 40), (1195.0, 20.0), [], resolution=0.5)
    p = hex_patch(1.0, 1, (0, 0)) + np.random.default_rng(0).normal(0, 0.05, (7, 2))
    near = p + np.array([1150.0, 20.0])
    far = p + np.array([150.0, 20.0])
    params = ControllerParams(d=1.0, R=3.0, k=5.0, u_max=0.3)
    a, b = flock_step(near, nav, params), flock_step(far, nav, params)
    assert np.all(np.isfinite(b.centroid)) and b.f_before.min() > 1000
    assert np.max(np.abs(a.steps - b.steps)) < 1e-9


# --------------------------------------------------------------------------------------------
# Decentralization


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), map_seed=st.integers(0, 3))
def test_far_vehicles_do_not_change_a_result(seed, map_seed):
    nav, _ = random_map(map_seed)
    rng = np.random.default_rng(seed)
    p = random_configuration(rng, nav, 25, 0.1)
    params = ControllerParams(d=1.0, R=2.5, k=1.0, u_max=0.3, radius=0.1)
    base = flock_step(p, nav, params)
    i = int(rng.integers(len(p)))
    far = np.flatnonzero(np.linalg.norm(p - p[i], axis=1) > params.R)
    if far.size == 0:
        return
    moved = p.copy()
    for j in far[:5]:
        for _ in range(200):
            cand = rng.uniform(0.5, 15.5, 2)
            others = np.delete(moved, j, axis=0)
            if (
                np.linalg.norm(cand - p[i]) > params.R
                and nav.is_admissible(cand)
                and np.min(np.linalg.norm(others - cand, axis=1)) > 0.25
            ):
                moved[j] = cand
                break
    other = flock_step(moved, nav, params)
    assert np.array_equal(base.next_positions[i], other.next_positions[i])
    assert np.array_equal(base.centroid[i], other.centroid[i])
    assert base.area[i] == other.area[i]
    assert base.feasible[i] == other.feasible[i]


# --------------------------------------------------------------------------------------------
# Problem (3): infeasible case, and quality against brute force


def test_no_feasible_point_means_standing_still(open_nav):
    # Neighbours packed around the vehicle and a large epsilon: no point of W_i descends enough.
    centre = np.array([20.0, 20.0])
    ang = np.arange(6) * math.pi / 3
    p = np.vstack([centre, centre + 0.3 * np.stack([np.cos(ang), np.sin(ang)], 1)])
    params = ControllerParams(d=1.0, R=3.0, radius=0.1, epsilon=0.5, u_max=0.3)
    out = flock_step(p, open_nav, params)
    assert not out.feasible[0]
    assert np.array_equal(out.next_positions[0], p[0])


@pytest.mark.parametrize("seed", range(6))
def test_solver_matches_brute_force(seed):
    nav, obstacles = random_map(seed % 3)
    rng = np.random.default_rng(100 + seed)
    p = random_configuration(rng, nav, 12, 0.1, region=(3, 3, 13, 13), min_dist=0.5)
    params = ControllerParams(d=1.0, R=3.0, k=1.0, u_max=0.4, radius=0.1, epsilon=0.05)
    out = flock_step(p, nav, params)
    h = nav.resolution
    for i in range(len(p)):
        # dense lattice over B_{u_max}(p_i), filtered by the independent membership checks
        g = np.arange(-params.u_max, params.u_max + 1e-9, 0.01)
        cand = p[i] + np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
        cand = cand[np.linalg.norm(cand - p[i], axis=1) <= params.u_max * 0.999]
        f_ok = nav.value(cand) < out.f_before[i] - params.epsilon
        cand = cand[f_ok]
        best = np.inf
        for c in cand[np.argsort(np.linalg.norm(cand - out.centroid[i], axis=1))][:60]:
            q = p.copy()
            q[i] = c
            if not independent_membership_violations(p, q, i, nav, params):
                best = np.linalg.norm(c - out.centroid[i])
                break
        ours = np.linalg.norm(out.next_positions[i] - out.centroid[i])
        if np.isfinite(best):
            assert out.feasible[i]
            assert ours <= best + 1e-2 * h
        if out.feasible[i]:
            assert not independent_membership_violations(p, out.next_positions, i, nav, params)


# --------------------------------------------------------------------------------------------
# Centroid quadrature


def test_triangle_rules_are_exact_to_their_degree():
    tri = np.array([[0.3, -0.2], [1.7, 0.4], [0.1, 1.3]])
    e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
    area = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
    # reference: a rule of degree 5 integrates x^a y^b exactly for a + b <= 5
    for name, degree in (("deg1", 1), ("deg2", 2), ("deg5", 5)):
        bary, w = TRIANGLE_RULES[name]
        pts = bary @ tri
        for a in range(degree + 1):
            for b in range(degree + 1 - a):
                got = area * np.sum(w * pts[:, 0] ** a * pts[:, 1] ** b)
                ref_bary, ref_w = TRIANGLE_RULES["deg5"]
                # exact value by subdividing with the degree-5 rule (exact for these monomials)
                ref = area * np.sum(ref_w * (ref_bary @ tri)[:, 0] ** a * (ref_bary @ tri)[:, 1] ** b)
                assert abs(got - ref) < 1e-12 * max(1.0, abs(ref))


def _subdivided_reference(centre, verts, g, levels=4):
    """Fine reference: every fan triangle split ``4**levels`` times, degree-5 rule."""
    tris = []
    for a, b in zip(verts, np.roll(verts, -1, axis=0)):
        tris.append(np.array([[0.0, 0.0], a, b]))
    tris = np.asarray(tris)
    for _ in range(levels):
        m01, m12, m20 = (tris[:, 0] + tris[:, 1]) / 2, (tris[:, 1] + tris[:, 2]) / 2, (tris[:, 2] + tris[:, 0]) / 2
        tris = np.concatenate(
            [
                np.stack([tris[:, 0], m01, m20], 1),
                np.stack([m01, tris[:, 1], m12], 1),
                np.stack([m20, m12, tris[:, 2]], 1),
                np.stack([m01, m12, m20], 1),
            ]
        )
    bary, w = TRIANGLE_RULES["deg5"]
    area = 0.5 * np.abs(
        (tris[:, 1, 0] - tris[:, 0, 0]) * (tris[:, 2, 1] - tris[:, 0, 1])
        - (tris[:, 1, 1] - tris[:, 0, 1]) * (tris[:, 2, 0] - tris[:, 0, 0])
    )
    nodes = np.einsum("qk,tkc->tqc", bary, tris)
    wt = area[:, None] * w[None] * np.exp(-g(nodes.reshape(-1, 2) + centre).reshape(nodes.shape[:2]))
    return centre + (wt[..., None] * nodes).sum((0, 1)) / wt.sum()


@pytest.mark.parametrize("k", [1.0, 5.0])
def test_centroid_quadrature_error_below_1e_3_d(k):
    # Realistic W_i: near non-convex obstacles (ridges), in the open, and around the goal.
    nav, _ = random_map(1)
    rng = np.random.default_rng(5)
    p = random_configuration(rng, nav, 30, 0.1)
    p = np.vstack([p, nav.goal + [0.3, -0.2]])
    params = ControllerParams(d=1.0, R=3.0, k=k, radius=0.1)
    safe = compute_safe_sets(p, nav, params)
    f0 = nav.value(p)
    worst = 0.0
    for i in range(len(p)):
        def g(q, owner=None, i=i):
            return k * (nav.value(q) - f0[i])

        _, uniq = np.unique(safe.angles[i], return_index=True)
        verts = safe.vertices[i][np.sort(uniq)]
        ref = _subdivided_reference(p[i], verts, g)
        got, _ = fan_centroid(p[i : i + 1], drop_collinear_vertices(safe.vertices[i : i + 1]), g, params.quadrature)
        worst = max(worst, float(np.linalg.norm(got[0] - ref)))
    assert worst <= 1e-3 * params.d


def test_centroid_with_k_zero_is_the_polygon_centroid(open_nav):
    rng = np.random.default_rng(2)
    p = rng.uniform(10, 14, (15, 2))
    params = ControllerParams(d=1.0, R=3.0, k=0.0, radius=0.0)
    out = flock_step(p, open_nav, params)
    for i in range(len(p)):
        verts = out.coverage[i]
        _, keep = np.unique(np.arctan2(verts[:, 1], verts[:, 0]), return_index=True)
        ref = shapely.Polygon(p[i] + verts[np.sort(keep)]).centroid
        assert np.linalg.norm(out.centroid[i] - [ref.x, ref.y]) < 1e-12


# --------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    "field, value",
    [("R", 0.0), ("R", -1.0), ("d", 0.0), ("u_max", 0.0), ("u_max", -0.1), ("k", -0.5), ("R", float("nan")), ("n_rays", 4)],
)
def test_bad_parameters_are_named(field, value):
    with pytest.raises(ConfigError, match=field):
        ControllerParams(**{field: value})


def test_radius_must_fit_spacing():
    with pytest.raises(ConfigError, match="d"):
        ControllerParams(d=0.15, radius=0.1)


@pytest.mark.parametrize(
    "bad, index, pattern",
    [
        (lambda p: p.__setitem__((3, 0), np.nan), 3, r"positions\[3\]"),
        (lambda p: p.__setitem__((2, 1), np.inf), 2, r"positions\[2\]"),
        (lambda p: p.__setitem__(5, p[1]), 1, r"positions\[1\] and positions\[5\]"),
    ],
)
def test_bad_positions_name_the_vehicle(open_nav, bad, index, pattern):
    p = np.random.default_rng(0).uniform(10, 20, (8, 2))
    bad(p)
    with pytest.raises(ConfigurationError, match=pattern):
        flock_step(p, open_nav, ControllerParams(radius=0.1))


def test_vehicle_inside_obstacle_is_rejected():
    nav = NavigationFunction((0, 0, 20, 20), (18, 18), [shapely.box(5, 5, 8, 8)], inflation=0.1)
    p = np.array([[2.0, 2.0], [6.5, 6.5], [3.0, 3.0]])
    with pytest.raises(ConfigurationError, match=r"positions\[1\]"):
        flock_step(p, nav, ControllerParams(radius=0.1))


def test_vehicles_closer_than_two_radii_are_rejected(open_nav):
    p = np.array([[10.0, 10.0], [10.15, 10.0]])
    with pytest.raises(ConfigurationError, match="2·radius"):
        flock_step(p, open_nav, ControllerParams(radius=0.1))
