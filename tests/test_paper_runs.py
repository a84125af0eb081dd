"""End-to-end runs of the paper's Section V.A set-up (integrator loop), checked step by step."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import shapely

from voroflock_env.controller import flock_step
from voroflock_env.metrics import connected_groups, min_clearance, min_separation
from voroflock_env.scenario import load_scenario
import pytest

# the slow tier (make test-fast skips it): training runs, Ray clusters, whole paper runs
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def test_fig3_split_rejoin_gather_without_collision():
    sc = load_scenario("paper-fig3").with_overrides({"controller.epsilon": 1e-16})
    nav = sc.navigation_function()
    params = sc.controller_params()
    p = np.asarray(sc.vehicles.start.positions)
    union = shapely.union_all(sc.map.polygons())
    bounds = sc.map.bounds
    f0_mean = nav.value(p).mean()
    groups = []
    sides = None
    for _ in range(700):
        out = flock_step(p, nav, params)
        q = out.next_positions
        moved = np.any(q != p, axis=1)
        assert np.all(out.f_after[moved] < out.f_before[moved])  # Prop. 4.2
        assert min_separation(q) > 2 * params.radius  # Prop. 4.1
        assert min_clearance(q, union, bounds).min() > params.radius
        p = q
        groups.append(connected_groups(p, params.R))
        if sides is None and abs((p[:, 0] + p[:, 1]).mean() - 26.0) < 0.5:
            sides = int(np.sum(p[:, 1] > p[:, 0]))
    assert max(groups) >= 2 and groups[-1] == 1  # split, then rejoin
    assert sides is not None and 3 <= sides <= 17  # both sides of the big obstacle were used
    assert np.linalg.norm(p - nav.goal, axis=1).max() <= 3 * params.d  # gathered around the goal
    assert nav.value(p).max() < 0.1 * f0_mean


def test_figure_script_runs_quickly(tmp_path):
    r = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "make_paper_figures.py"), "--quick", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )
    assert r.returncode == 0, r.stderr
    for name in ("fig1_navigation_function.png", "fig3_obstacles.png", "fig4_open_field.png", "paper_figures.json"):
        assert (tmp_path / name).stat().st_size > 0


def test_fig5_script_runs(tmp_path):
    out = tmp_path / "fig5.png"
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "make_fig5.py"), str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 0


def test_benchmark_scripts_run_quickly():
    for script in ("controller_speed.py", "navigation_build.py", "env_speed.py", "car_speed.py", "vector_speed.py",
                   "run_speed.py"):
        args = [sys.executable, str(ROOT / "benchmarks" / script)]
        if script != "navigation_build.py":
            args.append("--quick")
        r = subprocess.run(args, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert "ms" in r.stdout or "us" in r.stdout
