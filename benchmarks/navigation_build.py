"""Benchmark of voroflock_env.navigation: build time and evaluation cost.

Builds the navigation function of a 100 m x 100 m map at h = 0.1 m (1002 x 1002 nodes) with
20 random non-convex obstacles (seeded), prints the median of 5 build times, and the per-point
cost of ``value_and_gradient`` for 1e5 random points.

Usage: ``python benchmarks/navigation_build.py [--inflation R] [--connectivity 4|8]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from voroflock_env.navigation import NavigationFunction  # noqa: E402


def random_obstacles(rng: np.random.Generator, n: int = 20, size: float = 100.0) -> list:
    """Random star-shaped (generally non-convex) polygons of radius 2-6 m."""
    obs = []
    while len(obs) < n:
        c = rng.uniform(10.0, size - 10.0, 2)
        m = 14
        ang = np.sort(rng.uniform(0.0, 2 * np.pi, m))
        rad = rng.uniform(2.0, 6.0) * rng.uniform(0.3, 1.0, m)
        p = Polygon(np.c_[c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)]).buffer(0)
        if p.geom_type == "Polygon" and p.distance(Polygon([(95, 95), (95, 96), (96, 96)])) > 1:
            obs.append(p)
    return obs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inflation", type=float, default=0.3)
    ap.add_argument("--connectivity", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(12345)
    obstacles = random_obstacles(rng)
    goal = (95.0, 95.0)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        nf = NavigationFunction((0.0, 0.0, 100.0, 100.0), goal, obstacles, resolution=0.1,
                                inflation=args.inflation, connectivity=args.connectivity)
        times.append(time.perf_counter() - t0)
    print(f"grid {nf.shape[0]} x {nf.shape[1]} nodes, {len(obstacles)} obstacles, "
          f"inflation {args.inflation} m, connectivity {args.connectivity}")
    print(f"build time: median {statistics.median(times) * 1e3:.1f} ms over {args.repeats} "
          f"(min {min(times) * 1e3:.1f}, max {max(times) * 1e3:.1f})")
    P = rng.uniform(0.0, 100.0, (100_000, 2))
    nf.value_and_gradient(P)
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        nf.value_and_gradient(P)
    dt = (time.perf_counter() - t0) / reps
    print(f"value_and_gradient: {dt * 1e3:.2f} ms per 1e5 points = {dt / 1e5 * 1e6:.4f} us/point")
    t0 = time.perf_counter()
    for _ in range(reps):
        nf.is_admissible(P)
    dt = (time.perf_counter() - t0) / reps
    print(f"is_admissible:      {dt * 1e3:.2f} ms per 1e5 points = {dt / 1e5 * 1e6:.4f} us/point")
    t0 = time.perf_counter()
    nf.motion_obstacle()
    t1 = time.perf_counter()
    _ = nf.clearance_grid
    t2 = time.perf_counter()
    print(f"motion_obstacle (first call): {(t1 - t0) * 1e3:.1f} ms; "
          f"clearance_grid (first call): {(t2 - t1) * 1e3:.1f} ms")
    print(f"reachable fraction of sample points: {np.isfinite(nf.value(P)).mean():.3f}")


if __name__ == "__main__":
    main()
