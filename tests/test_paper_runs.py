"""End-to-end runs of the paper's Section V.A set-up (integrator loop), checked step by step."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import shapely

from voroflock_env.controller import ControllerParams, flock_step
from voroflock_env.metrics import connected_groups, min_clearance, min_separation
from voroflock_env.navigation import NavigationFunction

ROOT = Path(__file__).resolve().parents[1]


def _figures_module():
    spec = importlib.util.spec_from_file_location("make_paper_figures", ROOT / "docs" / "make_paper_figures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fig3_split_rejoin_gather_without_collision():
    figs = _figures_module()
    polys = [shapely.Polygon(o) for o in figs.FIG3_OBSTACLES]
    nav = NavigationFunction(figs.FIG3_BOUNDS, figs.FIG3_GOAL, polys, resolution=0.1, inflation=0.1)
    params = ControllerParams(d=1.0, R=3.0, k=1.0, u_max=0.3, radius=0.1, epsilon=1e-16)
    a, b = np.meshgrid(np.arange(5), np.arange(4))
    p = np.stack([a + 0.5 * (b % 2), b * np.sqrt(3) / 2], -1).reshape(-1, 2) * 0.8 + (1.5, 1.5)
    union = shapely.union_all(polys)
    f0_mean = nav.value(p).mean()
    groups = []
    sides = None
    for _ in range(700):
        out = flock_step(p, nav, params)
        q = out.next_positions
        moved = np.any(q != p, axis=1)
        assert np.all(out.f_after[moved] < out.f_before[moved])  # Prop. 4.2
        assert min_separation(q) > 2 * params.radius  # Prop. 4.1
        assert min_clearance(q, union, figs.FIG3_BOUNDS).min() > params.radius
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


def test_benchmark_scripts_run_quickly():
    for script in ("controller_speed.py", "navigation_build.py"):
        args = [sys.executable, str(ROOT / "benchmarks" / script)]
        if script == "controller_speed.py":
            args.append("--quick")
        r = subprocess.run(args, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert "ms" in r.stdout or "us" in r.stdout
