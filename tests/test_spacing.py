"""Spacing d for vehicles with a radius (issue 13, item 4), under both progress rules.

The radius moves W_i's real bisectors by r (safety); the centroid is taken over the paper's cell
of point vehicles (:func:`coverage_cells`), so the open-field formation keeps spacing d instead of
contracting to d - r.  Checked on seeded compact random starts (not a lattice the test built),
with the paper's Fig. 4 sensing ratio R = 1.5 d (< √3 d: with R >= √3 d the mirror rule also mirrors second-ring neighbours).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from voroflock_env.controller import ControllerParams, cell_halfplanes, coverage_cells, flock_step
from voroflock_env.navigation import NavigationFunction

D = 2.0


@pytest.fixture(scope="module")
def long_field():
    return NavigationFunction((0, 0, 260, 60), (255.0, 30.0), [], resolution=0.25)


def compact_start(rng, n, radius):
    """n vehicles jittered on a square block at pitch 0.6 d (well below d), at least 2.5 r apart."""
    side = int(np.ceil(np.sqrt(n)))
    grid = np.array([(i % side, i // side) for i in range(n)], float) * (0.6 * D)
    p = grid + rng.uniform(-0.05, 0.05, grid.shape) * D + [6.0, 25.0]
    dist = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(n) * 1e9
    assert dist.min() > 2.5 * radius
    return p


def transit_spacing(long_field, rd, progress, seed, n=24, steps=450, window=150):
    """NN distances / d over the last `window` steps (the formation has had 300 steps to form
    from the compressed start), the largest group count then, and the closest approach."""
    r = rd * D
    params = ControllerParams(d=D, R=1.5 * D, k=1.0, u_max=0.5, radius=r, progress=progress)
    p = compact_start(np.random.default_rng(seed), n, r)
    nn, groups, closest = [], 0, np.inf
    for t in range(steps):
        p = flock_step(p, long_field, params).next_positions
        tree = cKDTree(p)
        dist, _ = tree.query(p, 2)
        closest = min(closest, float(dist[:, 1].min()))
        if t >= steps - window:
            nn.append(dist[:, 1] / D)
            pairs = tree.query_pairs(params.R, output_type="ndarray")
            graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
            groups = max(groups, connected_components(graph, directed=False)[0])
    assert long_field.value(p).max() > 20.0, "still in transit at the end of the window"
    return np.concatenate(nn), groups, closest


@pytest.mark.parametrize("progress", ["paper", "descent"])
@pytest.mark.parametrize("rd", [0.0, 0.05, 0.1, 0.15])
def test_open_field_transit_spacing_is_d_for_every_radius(long_field, rd, progress):
    seed = int(rd * 100) + (7 if progress == "descent" else 0)
    nn, groups, closest = transit_spacing(long_field, rd, progress, seed)
    assert abs(np.median(nn) - 1.0) <= 0.02, np.median(nn)
    assert np.mean(np.abs(nn - 1.0) <= 0.15) >= 0.90
    assert groups == 1
    assert closest > 2 * rd * D  # and never a contact


def test_coverage_cell_ignores_the_radius_and_w_i_does_not(long_field):
    # the centroid's cell is the paper's (point vehicles, disc R/2); W_i's real bisectors move by r
    rng = np.random.default_rng(3)
    p = rng.uniform(20, 30, (12, 2)) + [0.0, 15.0]
    point = ControllerParams(d=D, R=3.0, radius=0.0, safety_margin=0.0)
    thick = ControllerParams(d=D, R=3.0, radius=0.3)
    assert np.array_equal(coverage_cells(p, long_field, point), coverage_cells(p, long_field, thick))
    _, b_point, *_ = cell_halfplanes(p, thick, point_vehicles=True)
    _, b_w, nbr, *_ = cell_halfplanes(p, thick)
    m = nbr.shape[1]
    real = (nbr >= 0) & (b_point[:, :m] > 0.3 + thick.safety_margin)  # not clamped at 0
    assert real.sum() > 10
    assert np.allclose(b_point[:, :m][real] - b_w[:, :m][real], 0.3 + thick.safety_margin)
    # mirrors are virtual: never moved, in W_i or in the coverage cell
    assert np.array_equal(b_point[:, m:], b_w[:, m:])


def test_centroid_cell_choice_and_its_scenario_default(long_field):
    from voroflock_env.errors import ConfigError
    from voroflock_env.scenario import load_scenario, parse_scenario

    p = compact_start(np.random.default_rng(4), 15, 0.2) + [10.0, 0.0]
    point = ControllerParams(d=D, R=3.0, radius=0.2)
    safe = ControllerParams(d=D, R=3.0, radius=0.2, centroid_cell="safe")
    a, b = flock_step(p, long_field, point), flock_step(p, long_field, safe)
    assert np.array_equal(b.coverage, b.safe_sets.vertices) and not np.array_equal(a.coverage, b.coverage)
    assert np.array_equal(a.coverage, coverage_cells(p, long_field, point))
    # cars take the W_i centroid unless the file says otherwise; integrators the point cell
    assert load_scenario("paper-fig6").controller_params().centroid_cell == "safe"
    assert load_scenario("paper-fig3").controller_params().centroid_cell == "point"
    data = load_scenario("paper-fig6").to_dict()
    assert "centroid_cell" not in data["controller"]
    data["controller"]["centroid_cell"] = "point"
    sc = parse_scenario(data)
    assert sc.controller_params().centroid_cell == "point" and parse_scenario(sc.to_dict()) == sc
    data["controller"]["centroid_cell"] = "hull"
    with pytest.raises(ConfigError, match=r"^c.yaml: controller.centroid_cell: expected one of point, safe, got"):
        parse_scenario(data, "c.yaml")


def test_centroid_stays_inside_w_i_in_a_pressed_crowd(long_field):
    # a steep density (k = 5) over a dense crowd: point-cell centroids would reach past W_i's
    # moved bisectors; those rows take W_i's own centroid, so every target lies inside W_i
    from voroflock_env.controller import ray_extent

    p = compact_start(np.random.default_rng(9), 20, 0.25) + [230.0, 0.0]
    params = ControllerParams(d=1.2, R=3.5, k=5.0, u_max=0.5, radius=0.25)
    out = flock_step(p, long_field, params)
    rel = out.centroid - p
    dist = np.linalg.norm(rel, axis=1)
    ext = ray_extent(out.safe_sets, np.arange(len(p)), (rel / dist[:, None])[:, None, :], long_field, params)[:, 0]
    assert np.all(dist < ext)
    point_cells = coverage_cells(p, long_field, params)
    swapped = [i for i in range(len(p)) if not np.array_equal(out.coverage[i, : point_cells.shape[1]], point_cells[i])]
    assert swapped, "no centroid fell outside W_i: the case does not test the fallback"


def test_integrators_on_the_fig6_map_gather():
    # the crowd at the goal used to jam at 2r with point-cell centroids (gap report, issue 13)
    import voroflock_env
    from baselines.evaluation.episode import run_episode
    from baselines.evaluation.gap_report import as_dynamics
    from baselines.policies.scripted import VoronoiPolicy

    env = voroflock_env.parallel_env(as_dynamics("paper-fig6", "integrator"))
    m = run_episode(env, VoronoiPolicy("paper"), 0).metrics(env)
    assert m["gathered"] and m["collisions"] == 0 and m["nav_increases"] == 0
