"""Shared fixtures: small random maps with non-convex obstacles, built once per seed."""

from __future__ import annotations

import functools
import os
import signal

import numpy as np
import pytest

# A shell without job control starts background commands with SIGINT ignored, and Python then
# installs no KeyboardInterrupt handler (nor do the subprocesses it starts): the interrupt tests
# need the default, however the suite was launched.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from voroflock_env.navigation import NavigationFunction  # noqa: E402
from voroflock_env.scenario.procedural import random_obstacles  # noqa: E402


@functools.lru_cache(maxsize=32)
def random_map(seed: int, size: float = 16.0, n_obstacles: int = 4, resolution: float = 0.1, radius: float = 0.1):
    """A seeded ``size``×``size`` m map with non-convex obstacles; returns (nav, obstacles)."""
    rng = np.random.default_rng(seed)
    goal = (size - 2.0, size - 2.0)
    obstacles = random_obstacles(
        rng, (0.0, 0.0, size, size), n_obstacles, size_range=(1.0, 2.5), keep_clear=[goal], clear_radius=1.5, min_gap=0.8
    )
    nav = NavigationFunction((0.0, 0.0, size, size), goal, obstacles, resolution=resolution, inflation=radius)
    return nav, tuple(obstacles)


def random_configuration(rng, nav, n: int, radius: float, region=None, min_dist=None, max_tries=20000):
    """``n`` admissible, reachable positions at least ``min_dist`` apart (default 2.5 radius)."""
    min_dist = 2.5 * radius + 1e-3 if min_dist is None else min_dist
    xmin, ymin, xmax, ymax = region if region is not None else nav.bounds
    pts: list = []
    for _ in range(max_tries):
        if len(pts) == n:
            break
        q = rng.uniform([xmin, ymin], [xmax, ymax])
        if not nav.is_admissible(q) or not np.isfinite(nav.value(q)):
            continue
        if pts and np.min(np.linalg.norm(np.asarray(pts) - q, axis=1)) < min_dist:
            continue
        pts.append(q)
    assert len(pts) == n, "could not place the vehicles"
    return np.asarray(pts)


@pytest.fixture
def open_nav():
    """An obstacle-free 40 m × 40 m map with the goal at the upper right."""
    return NavigationFunction((0.0, 0.0, 40.0, 40.0), (38.0, 38.0), [], resolution=0.1)


def ditch_cars(max_steps: int = 120) -> dict:
    """Two cars (actuator mode); vehicle_0 faces a ditch lying across its straight path to the goal."""
    return {
        "name": "ditch-ahead",
        "map": {"bounds": [0, 0, 14, 8], "goal": [12.0, 4.0],
                "obstacles": [[[6.0, 2.5], [7.0, 2.5], [7.0, 5.5], [6.0, 5.5]]]},
        "vehicles": {"count": 2, "radius": 0.25, "start": {"positions": [[2.0, 4.0], [2.0, 6.8]]}},
        "controller": {"d": 1.0, "R": 3.0, "k": 1.0, "u_max": 0.5},
        "dynamics": {"model": "car", "action": "actuator"},
        "episode": {"max_steps": max_steps, "goal_radius": 1.0},
    }
