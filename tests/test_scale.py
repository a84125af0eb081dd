"""The scale family (voroflock_env.scenario.scale): N vehicles among O random non-convex
obstacles on maps that grow with N, starts drawn feasibly, the goal disc inside the map; the
benchmark script's table."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import shapely

import voroflock_env
from baselines.evaluation.episode import run_episode
from baselines.policies import VoronoiPolicy
from voroflock_env.errors import ConfigError
from voroflock_env.scenario import load_scenario
from voroflock_env.scenario.scale import SCALE_COUNTS, SCALE_OBSTACLES, parse_scale_name, scale_names

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("count, obstacles", [(16, 0), (16, 128), (64, 32), (256, 128), (1024, 32)])
def test_realised_maps_are_feasible_and_hold_the_flock(count, obstacles):
    template = load_scenario(f"scale-{count}-{obstacles}")
    assert template.procedural is not None and template.vehicles.count == count
    for seed in (0, 1):
        sc = template.realize(np.random.default_rng(seed))
        assert len(sc.map.obstacles) == obstacles  # the map is large enough for all of them
        xmin, ymin, xmax, ymax = sc.map.bounds
        gx, gy = sc.map.goal
        rg = sc.episode.goal_radius
        assert xmin < gx - rg and gx + rg < xmax and ymin < gy - rg and gy + rg < ymax  # the whole disc
        # the disc holds the flock at spacing d with room to spare (a hexagonal cell is 0.87 d^2)
        assert math.pi * rg**2 >= 1.5 * 0.87 * count * sc.controller.d**2
        env = voroflock_env.parallel_env(sc)
        env.reset(seed=seed)
        p = env.unwrapped.positions
        r = sc.vehicles.radius
        dist = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(count, 1)]
        assert dist.min() >= 2 * r
        union = shapely.union_all([shapely.Polygon(o.shell, o.holes) for o in sc.map.obstacles]) if obstacles \
            else None
        if union is not None:
            assert shapely.distance(union, shapely.points(p)).min() >= r


def test_maps_grow_with_the_flock_at_a_fixed_density():
    sizes = [load_scenario(f"scale-{n}-0").procedural.size for n in SCALE_COUNTS[:4]]
    assert sizes == sorted(sizes) and sizes[-1] > 2.5 * sizes[0]
    per_vehicle = [s * s / n for s, n in zip(sizes, SCALE_COUNTS)]
    assert max(per_vehicle[2:]) / min(per_vehicle[2:]) < 1.6  # about constant once the travel is small


def test_names():
    assert len(scale_names()) == len(SCALE_COUNTS) * len(SCALE_OBSTACLES)
    assert scale_names(256) == [n for n in scale_names() if parse_scale_name(n)[0] <= 256]
    assert parse_scale_name("scale-64-32") == (64, 32) and parse_scale_name("scale-x-1") is None
    assert load_scenario("car-scale-16-0").dynamics.model == "car"


@pytest.mark.parametrize("name, match", [("scale-0-5", "at least 1 vehicle"),
                                         ("scale-100000-0", "cap"),
                                         ("scale-16-100000", "cap")])
def test_bad_members_are_config_errors(name, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario(name)


def test_a_small_member_gathers_without_collisions():
    env = voroflock_env.parallel_env("scale-16-32")
    result = run_episode(env, VoronoiPolicy("progress"), seed=3)
    m = result.metrics(env)
    assert m["gathered"] and m["collisions"] == 0 and m["nav_increases"] == 0
    assert m["safe_fraction"] == 1.0 and m["reach_fraction"] == 1.0 and m["success_fraction"] == 1.0


def test_per_vehicle_rates_count_vehicles_not_events():
    from voroflock_env.metrics import summarize_episode

    traj = np.zeros((3, 4, 2))
    traj[:, :, 0] = [0.0, 3.0, 6.0, 30.0]
    hits = np.zeros((2, 4), dtype=int)
    hits[0, 1] = 5  # one vehicle, five events
    m = summarize_episode(traj, goal=(0.0, 0.0), goal_radius=10.0, d=1.0, R=3.0, radius=0.1, u_max=0.3,
                          collisions_vehicle=hits, collisions_obstacle=np.zeros_like(hits))
    assert m["safe_fraction"] == 0.75 and m["reach_fraction"] == 0.75 and m["success_fraction"] == 0.5


def test_benchmark_script_table(tmp_path, capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("scale_bench", ROOT / "benchmarks" / "scale.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| scale-16-0 | `voronoi:progress` | 1 | 1.000 | 1.000 | 1.000 | 1.00 | 0 |" in out
    assert (tmp_path / "scale.json").is_file() and (tmp_path / "scale.md").is_file()
    # a re-run skips the cell that is done (running it again would fail here) and keeps its row
    def no_run(*args, **kwargs):
        raise AssertionError("a finished cell was run again")

    monkeypatch.setattr(mod, "run_cell", no_run)
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    assert "| scale-16-0 | `voronoi:progress` | 1 | 1.000 |" in capsys.readouterr().out
    # ... and a cell that is not done is run
    with pytest.raises(AssertionError, match="run again"):
        mod.main(["--counts", "16", "--obstacles", "0", "--policies", "voronoi:progress", "--episodes", "2",
                  "--out", str(tmp_path)])
