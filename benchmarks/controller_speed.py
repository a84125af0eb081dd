"""Benchmark of the coordination algorithm: cost per vehicle per step.

For N = 20, 100 and 1000 vehicles on a perturbed hexagonal lattice (d = 1, R = 3, k = 1,
u_max = 0.3, r = 0.1, the defaults), in the open field and on a map where irregular non-convex
obstacles are among the vehicles, prints the median over repetitions of one ``flock_step``
divided by N, and the growth of that figure from N = 20 to N = 1000.  Also prints the build
time of the navigation function for a 100 m x 100 m map at 0.1 m.

Usage: ``python benchmarks/controller_speed.py [--repeats 7] [--quick]``
(``--quick`` runs one repetition with N <= 100, for the smoke test).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from voroflock_env.controller import ControllerParams, flock_step  # noqa: E402
from voroflock_env.navigation import NavigationFunction  # noqa: E402
from voroflock_env.scenario.procedural import random_obstacles  # noqa: E402


def lattice(n: int, d: float, origin, rng) -> np.ndarray:
    """A roughly square patch of a hexagonal lattice with ~n sites (more than n returned)."""
    side = int(np.ceil(np.sqrt(n * 1.6))) + 2
    a, b = np.meshgrid(np.arange(side), np.arange(side))
    pts = np.stack([a + 0.5 * (b % 2), b * np.sqrt(3) / 2], -1).reshape(-1, 2) * d
    return pts + np.asarray(origin) + rng.normal(0, 0.03 * d, pts.shape)


def place(nav, n, d, origin, rng):
    pts = lattice(n, d, origin, rng)
    pts = pts[nav.is_admissible(pts)]
    if len(pts) < n:
        raise SystemExit(f"could not place {n} vehicles")
    centre = pts.mean(axis=0)
    return pts[np.argsort(np.linalg.norm(pts - centre, axis=1))[:n]]


def time_step(p, nav, params, repeats):
    flock_step(p, nav, params)  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        flock_step(p, nav, params)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="tiny run for smoke tests")
    args = ap.parse_args(argv)
    repeats = 1 if args.quick else max(5, args.repeats)
    sizes = (20, 100) if args.quick else (20, 100, 1000)
    params = ControllerParams(radius=0.1)  # the scenarios' vehicle radius
    rng = np.random.default_rng(0)
    size = 70.0
    open_nav = NavigationFunction((0, 0, size, size), (size - 3, size - 3), [], resolution=0.1, inflation=params.radius)
    obstacles = random_obstacles(
        np.random.default_rng(1), (0, 0, size, size), 60, size_range=(0.8, 2.0), keep_clear=[(size - 3, size - 3)],
        clear_radius=2.0, min_gap=1.2,
    )
    obst_nav = NavigationFunction((0, 0, size, size), (size - 3, size - 3), obstacles, resolution=0.1, inflation=params.radius)
    print(f"controller cost per vehicle-step (median of {repeats}), defaults {params}")
    print(f"{'N':>6} {'open field (us)':>16} {'obstacles near (us)':>20} {'fast path':>10} {'W_i near obstacles':>19}")
    results = {}
    for n in sizes:
        row = []
        for nav in (open_nav, obst_nav):
            p = place(nav, n, params.d, (8.0, 8.0), rng)
            t = time_step(p, nav, params, repeats)
            out = flock_step(p, nav, params)
            row.append((t / n * 1e6, out.fast_path.mean(), out.safe_sets.visible_limited.mean()))
        results[n] = row
        print(f"{n:>6} {row[0][0]:>16.1f} {row[1][0]:>20.1f} {row[1][1]:>10.2f} {row[1][2]:>19.2f}")
    if 1000 in results:
        for k, name in ((0, "open field"), (1, "obstacles near")):
            print(f"growth of cost per vehicle from N=20 to N=1000 ({name}): {results[1000][k][0] / results[20][k][0]:.2f}x")
    # navigation function build, 100 m x 100 m at 0.1 m
    big_obs = random_obstacles(np.random.default_rng(2), (0, 0, 100, 100), 20, size_range=(2.0, 6.0), keep_clear=[(95, 95)], clear_radius=3)
    ts = []
    for _ in range(1 if args.quick else 5):
        t0 = time.perf_counter()
        NavigationFunction((0, 0, 100, 100), (95.0, 95.0), big_obs, resolution=0.1, inflation=0.1)
        ts.append(time.perf_counter() - t0)
    print(f"navigation function build, 100 m x 100 m at 0.1 m, {len(big_obs)} obstacles: median {statistics.median(ts) * 1e3:.0f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
