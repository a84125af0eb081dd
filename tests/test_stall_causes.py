"""Why a vehicle stalls: ``FlockStep.stall_cause`` (voroflock_env.controller.STALL_CAUSES), one
deterministic case per cause, its bookkeeping in the evaluation loop (``stalls_by_cause`` sums to
``stalls``) and the diagnosis script's smoke run."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import random_configuration, random_map
from voroflock_env.controller import (
    STALL_CAUSES,
    STALL_FRACTION,
    ControllerParams,
    compute_safe_sets,
    flock_step,
    stall_causes,
)
from voroflock_env.metrics import stall_breakdown, stall_mask

ROOT = Path(__file__).resolve().parents[1]
DIAG = 1.0 / math.sqrt(2.0)


def code(name: str) -> int:
    return STALL_CAUSES.index(name)


def step_norm(out, i=0) -> float:
    return float(np.linalg.norm(out.steps[i]))


def ring(centre, radius, count, phase=0.0):
    ang = phase + np.arange(count) * (2 * math.pi / count)
    return np.asarray(centre, float) + radius * np.stack([np.cos(ang), np.sin(ang)], 1)


def test_code_table():
    assert STALL_CAUSES[0] == "moving" and len(set(STALL_CAUSES)) == len(STALL_CAUSES)
    for name in ("at_goal", "no_feasible_point", "sliver", "neighbour_saturated", "obstacle_saturated",
                 "centroid_at_vehicle", "centroid_uphill", "other", "env_blocked"):
        assert name in STALL_CAUSES


def test_a_free_vehicle_is_moving(open_nav):
    out = flock_step(np.array([[10.0, 10.0]]), open_nav, ControllerParams(radius=0.1))
    assert out.stall_cause.dtype == np.int8 and out.stall_cause.shape == (1,)
    assert out.stall_cause[0] == code("moving")


def test_at_goal(open_nav):
    out = flock_step(np.array([[38.0, 38.0]]), open_nav, ControllerParams(radius=0.1))  # f = 0
    assert step_norm(out) < STALL_FRACTION * 0.3
    assert out.stall_cause[0] == code("at_goal")


def test_no_feasible_point(open_nav):
    # neighbours packed around the vehicle and a large epsilon: no point of W_i descends enough
    centre = np.array([20.0, 20.0])
    p = np.vstack([centre, ring(centre, 0.3, 6)])
    out = flock_step(p, open_nav, ControllerParams(d=1.0, R=3.0, radius=0.1, epsilon=0.5, u_max=0.3))
    assert not out.feasible[0]
    assert out.stall_cause[0] == code("no_feasible_point")


def test_sliver_boxed_in_by_neighbours(open_nav):
    # six neighbours 0.2003 m away (r = 0.1): the bisectors, moved by r, leave 1.5e-4 m < tau
    centre = np.array([20.0, 20.0])
    p = np.vstack([centre, ring(centre, 0.2003, 6, 0.1)])
    out = flock_step(p, open_nav, ControllerParams(radius=0.1))
    assert out.feasible[0] and step_norm(out) < STALL_FRACTION * 0.3
    assert out.stall_cause[0] == code("sliver")


def test_neighbour_saturated_ahead(open_nav):
    # goal upper right (f ~ L1: gradient (-1, -1), descent = the half-plane x + y > 0); neighbours
    # 0.2003 m to the +x and +y cut every descent ray within 2.2e-4 m < tau, the uphill side is free
    centre = np.array([20.03, 20.02])  # off the grid nodes, where f has a kink
    p = np.vstack([centre, centre + [0.2003, 0.0], centre + [0.0, 0.2003]])
    out = flock_step(p, open_nav, ControllerParams(radius=0.1))
    assert np.allclose(open_nav.gradient(centre), [-1.0, -1.0])
    assert out.feasible[0] and step_norm(out) < STALL_FRACTION * 0.3
    assert out.stall_cause[0] == code("neighbour_saturated")


def test_obstacle_saturated_by_visibility(open_nav):
    # The decision rule on a W_i whose descent rays the visibility cut to 1e-4 m (as a wall right
    # ahead would): the cell (no neighbours) is not what binds, so the obstacle is.
    params = ControllerParams(radius=0.1)
    p = np.array([[20.0, 20.0]])
    safe = compute_safe_sets(p, open_nav, params)
    descent = safe.directions[0] @ np.array([1.0, 1.0]) > 0
    extent = np.where(descent[None], 1e-4, safe.extent)
    cut = dataclasses.replace(safe, extent=extent, visible_limited=np.array([True]))
    c = p + 0.05 * np.array([[-1.0, -1.0]])
    got = stall_causes(cut, p, np.array([True]), c, open_nav.value(p), open_nav, params)
    assert got[0] == code("obstacle_saturated")
    # the neighbours' version of the same cut: see test_neighbour_saturated_ahead


def hex_patch(d, rings, centre):
    pts = []
    for a in range(-rings, rings + 1):
        for b in range(-rings, rings + 1):
            if abs(a + b) <= rings:
                pts.append((d * (a + 0.5 * b), d * (math.sqrt(3) / 2) * b))
    return np.asarray(pts) + np.asarray(centre, float)


def test_centroid_at_vehicle_in_a_lattice(open_nav):
    # k = 0: uniform density; the centre of a perfect hexagonal patch is its cell's centroid
    p = hex_patch(1.0, 2, (15.0, 15.0))
    i = int(np.argmin(np.linalg.norm(p - [15.0, 15.0], axis=1)))
    out = flock_step(p, open_nav, ControllerParams(radius=0.1, k=0.0))
    assert np.linalg.norm(out.centroid[i] - p[i]) < 1e-9
    assert out.stall_cause[i] == code("centroid_at_vehicle")


def test_centroid_uphill_behind_a_neighbour(open_nav):
    # A neighbour 0.5 m straight down the gradient: the cell (its bisector 0.15 m ahead, the
    # mirror's 0.4 m behind) puts C about 0.1 m behind p, exactly uphill; the nearest descent
    # point to it is a step of ~eps.
    centre = np.array([20.0, 20.0])
    p = np.vstack([centre, centre + 0.5 * np.array([DIAG, DIAG])])
    out = flock_step(p, open_nav, ControllerParams(radius=0.1))
    c_rel = out.centroid[0] - centre
    assert np.linalg.norm(c_rel) > 0.05 and open_nav.value(out.centroid[0]) > out.f_before[0]
    assert step_norm(out) < 1e-6
    assert out.stall_cause[0] == code("centroid_uphill")
    assert out.stall_cause[1] == code("moving")


def test_other_when_the_solver_stays_by_p_with_c_downhill(open_nav):
    params = ControllerParams(radius=0.1)
    p = np.array([[20.0, 20.0]])
    safe = compute_safe_sets(p, open_nav, params)
    c = p + 0.2 * np.array([[DIAG, DIAG]])  # downhill, inside W_i: (3) would move there
    got = stall_causes(safe, p, np.array([True]), c, open_nav.value(p), open_nav, params)
    assert got[0] == code("other")


@pytest.mark.parametrize("seed", range(3))
def test_codes_on_random_maps(seed):
    """Code 0 exactly when the step is at least tau; every code a flock_step code; and a
    vehicle's code does not depend on vehicles beyond R."""
    nav, _ = random_map(seed)
    rng = np.random.default_rng(seed)
    p = random_configuration(rng, nav, 30, 0.1, min_dist=0.22)
    params = ControllerParams(d=1.0, R=2.5, radius=0.1)
    out = flock_step(p, nav, params)
    steps = np.linalg.norm(out.steps, axis=1)
    assert np.array_equal(out.stall_cause == 0, steps >= STALL_FRACTION * params.u_max)
    assert set(out.stall_cause.tolist()) <= set(range(len(STALL_CAUSES) - 1))  # never env_blocked
    i = 0
    keep = np.linalg.norm(p - p[i], axis=1) < params.R + 1e-9
    alone = flock_step(p[keep], nav, params)
    assert alone.stall_cause[np.flatnonzero(keep).tolist().index(i)] == out.stall_cause[i]


def test_breakdown_counts_env_blocked_and_sums_to_stalls():
    traj = np.zeros((4, 3, 2))
    traj[1:, 0, 0] = [1.0, 2.0, 3.0]  # vehicle 0 moves, the others stand still
    stalled = stall_mask(traj, goal=(100.0, 100.0), goal_radius=1.0, u_max=0.3)
    causes = np.array([[0, 6, 0], [0, 7, 0], [0, 7, 2]])
    by = stall_breakdown(stalled, causes)
    assert sum(by.values()) == stalled.sum() == 6
    assert by["centroid_at_vehicle"] == 1 and by["centroid_uphill"] == 2
    assert by["env_blocked"] == 2 and by["no_feasible_point"] == 1 and "moving" not in by


def test_episode_metrics_break_the_stalls_down():
    from baselines.evaluation.episode import run_one
    from baselines.evaluation.stats import aggregate

    rec = run_one("corridor", "voronoi", 0, max_steps=60)
    m = rec.metrics
    by = m["stalls_by_cause"]
    assert set(by) == set(STALL_CAUSES) - {"moving"}
    assert sum(by.values()) == m["stalls"]
    assert all(m[f"stalls_{k}"] == v for k, v in by.items())
    agg = aggregate([m, m])
    assert "stalls_by_cause" not in agg and agg["stalls_centroid_uphill"]["mean"] == by["centroid_uphill"]
    greedy = run_one("corridor", "greedy", 0, max_steps=5).metrics  # no controller: no breakdown
    assert "stalls_by_cause" not in greedy and not any(k.startswith("stalls_") for k in greedy)


def test_diagnosis_script_smoke():
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stall_diagnosis.py"), "--steps", "5"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    for word in ("stars-r0.1", "stars-r0.25", "forest", "random", "stall_causes alone"):
        assert word in r.stdout
