"""Regenerate the figures of the paper's Section V.A (Fig. 1, 3 and 4) and their measurements.

Usage: ``python docs/make_paper_figures.py [--out docs/figures] [--quick]``

Writes PNGs and ``paper_figures.json`` (the measured figures quoted in docs/results/paper-figures.md) into the
output folder, and prints the measurements.  ``--quick`` shortens the runs (smoke test only:
its numbers are not the results page's).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from voroflock_env.io import atomic_write, write_json_atomic  # noqa: E402
from voroflock_env.metrics import (  # noqa: E402
    connected_groups,
    min_clearance,
    min_separation,
    nearest_neighbour_distances,
)
from voroflock_env.metrics import travelling_window  # noqa: E402
from voroflock_env.navigation import NavigationFunction  # noqa: E402
from voroflock_env.scenario import load_scenario  # noqa: E402
from voroflock_env.scenario.procedural import u_shape  # noqa: E402
from voroflock_env.simulate import simulate  # noqa: E402

# The paper's runs use epsilon at machine precision (1e-16); the scenario files' default is 1e-9.
PAPER_EPSILON = {"controller.epsilon": 1e-16}


def draw_obstacles(ax, polys, bounds):
    for poly in polys:
        xs, ys = poly.exterior.xy
        ax.fill(xs, ys, color="0.55", zorder=1)
        for hole in poly.interiors:
            hx, hy = hole.xy
            ax.fill(hx, hy, color="white", zorder=1)
    xmin, ymin, xmax, ymax = bounds
    ax.plot([xmin, xmax, xmax, xmin, xmin], [ymin, ymin, ymax, ymax, ymin], color="k", lw=1.5)
    ax.set_xlim(xmin - 0.5, xmax + 0.5)
    ax.set_ylim(ymin - 0.5, ymax + 0.5)
    ax.set_aspect("equal")


def save_atomic(fig, path: Path):
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=path.suffix[1:], dpi=110, bbox_inches="tight"))
    plt.close(fig)


# ------------------------------------------------------------------------------------ Fig. 1


def figure1(out: Path) -> dict:
    bounds = (0.0, 0.0, 12.0, 10.0)
    goal = (10.5, 5.0)
    cup = u_shape((6.0, 5.0), 5.0, 3.5, 0.6, angle=math.pi)  # opening away from the goal
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    info = {}
    for ax, conn in zip(axes, (8, 4)):
        nav = NavigationFunction(bounds, goal, [cup], resolution=0.1, connectivity=conn)
        xs = np.linspace(0.05, 11.95, 400)
        ys = np.linspace(0.05, 9.95, 340)
        X, Y = np.meshgrid(xs, ys)
        F = nav.value(np.stack([X.ravel(), Y.ravel()], 1)).reshape(X.shape)
        F = np.where(np.isfinite(F), F, np.nan)
        ax.contour(X, Y, F, levels=np.arange(0.5, 20, 0.75), linewidths=0.8, cmap="viridis")
        draw_obstacles(ax, [cup], bounds)
        ax.plot(*goal, "kx", ms=9, mew=2)
        ax.set_title(f"{conn}-neighbourhood")
        node = nav.node_values
        diffs = []
        for a, b in ((node[1:, :], node[:-1, :]), (node[:, 1:], node[:, :-1])):
            ok = np.isfinite(a) & np.isfinite(b)
            diffs.append(np.abs(a - b)[ok])
        dmin = float(np.concatenate(diffs).min())
        info[f"min_adjacent_difference_{conn}nbr_over_h"] = dmin / 0.1
    fig.suptitle("Fig. 1: level curves of the navigation function f around a non-convex obstacle")
    save_atomic(fig, out / "fig1_navigation_function.png")
    return info


# ------------------------------------------------------------------------------------ Fig. 4


def spacing_stats(traj, goal, d, R):
    window = travelling_window(traj, goal, d)
    if not window:
        return {"travelling_steps": 0}
    med = np.array([np.median(nearest_neighbour_distances(traj[k])) for k in window])
    worst = np.array([np.max(np.abs(nearest_neighbour_distances(traj[k]) - d)) / d for k in window])
    return {
        "travelling_steps": len(window),
        "window": [window[0], window[-1]],
        "median_nn_rel_error_max": float(np.max(np.abs(med - d)) / d),
        "every_vehicle_nn_rel_error_max": float(worst.max()),
        "every_vehicle_nn_rel_error_median_over_steps": float(np.median(worst)),
        "groups_max": int(max(connected_groups(traj[k], R) for k in window)),
    }


def figure4(out: Path, quick: bool) -> dict:
    sc = load_scenario("paper-fig4").with_overrides(PAPER_EPSILON)
    bounds, goal = sc.map.bounds, sc.map.goal  # open field, goal in the upper left
    nav = sc.navigation_function()
    params = sc.controller_params()
    d = params.d
    rng = np.random.default_rng(4)
    patch = np.asarray(sc.vehicles.start.positions)  # a hexagonal patch of 20 at spacing d
    start = patch + rng.normal(0, 0.05 * d, patch.shape)
    steps = 60 if quick else 600
    t0 = time.perf_counter()
    ro = simulate(start, nav, params, steps)
    wall = time.perf_counter() - t0
    stats = spacing_stats(ro.positions, goal, d, params.R)
    # report, do not gate: a random dense start and a square grid start
    extra = {}
    for name, p0 in (
        ("random_dense_start", rng.uniform([36, 4], [43, 11], (20, 2))),
        ("grid_start", np.stack(np.meshgrid(np.arange(5), np.arange(4)), -1).reshape(-1, 2) * d + (36.0, 5.0)),
    ):
        if name == "random_dense_start":  # keep the vehicles apart by at least 2r
            while min_separation(p0) < 0.3:
                p0 = rng.uniform([36, 4], [43, 11], (20, 2))
        r2 = simulate(p0, nav, params, 60 if quick else 400)
        extra[name] = spacing_stats(r2.positions, goal, d, params.R)

    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    draw_obstacles(ax, [], bounds)
    traj = ro.positions
    for i in range(traj.shape[1]):
        ax.plot(traj[:, i, 0], traj[:, i, 1], color="0.75", lw=0.6, zorder=2)
    window = stats.get("window", [0, len(traj) - 1])
    snaps = sorted({0, (window[0] + window[1]) // 2, len(traj) - 1})
    for k, c in zip(snaps, ("tab:blue", "tab:orange", "tab:green")):
        ax.scatter(traj[k, :, 0], traj[k, :, 1], s=14, color=c, zorder=3, label=f"step {k}")
    ax.plot(*goal, "kx", ms=9, mew=2)
    ax.legend(loc="lower left")
    ax.set_title("Fig. 4: 20 vehicles in the open field (d = 2, R = 3, k = 1)")
    save_atomic(fig, out / "fig4_open_field.png")
    return {"params": {"d": d, "R": params.R, "k": params.k, "u_max": params.u_max}, "steps": ro.steps,
            "settled_at": ro.settled_at, "seconds": round(wall, 2), **stats, "report_only": extra}


# ------------------------------------------------------------------------------------ Fig. 3


def figure3(out: Path, quick: bool) -> dict:
    sc = load_scenario("paper-fig3").with_overrides(PAPER_EPSILON)
    bounds, goal = sc.map.bounds, sc.map.goal
    polys = sc.map.polygons()
    nav = sc.navigation_function()
    params = sc.controller_params()
    d = params.d
    start = np.asarray(sc.vehicles.start.positions)
    steps = 80 if quick else 900
    t0 = time.perf_counter()
    ro = simulate(start, nav, params, steps)
    wall = time.perf_counter() - t0
    traj = ro.positions
    union = shapely.union_all(polys)
    seps = np.array([min_separation(x) for x in traj])
    clear = np.array([min_clearance(x, union, bounds).min() for x in traj])
    groups = np.array([connected_groups(x, params.R) for x in traj])
    dist_goal = np.linalg.norm(traj - np.asarray(goal), axis=2)
    within = np.flatnonzero(dist_goal.max(axis=1) <= 3 * d)
    f_increase = int(np.sum(np.diff(ro.f, axis=0) > 0))
    collisions = int(np.sum(seps < 2 * params.radius) + np.sum(clear < params.radius))
    split_steps = np.flatnonzero(groups >= 2)
    # which side of the big obstacle each vehicle passed (above or below the diagonal y = x)
    crossing = int(np.argmin(np.abs(traj[:, :, 0] + traj[:, :, 1] - 26.0).mean(axis=1)))
    above = int(np.sum(traj[crossing, :, 1] > traj[crossing, :, 0]))

    fig, ax = plt.subplots(figsize=(6.8, 6.8))
    draw_obstacles(ax, polys, bounds)
    for i in range(traj.shape[1]):
        ax.plot(traj[:, i, 0], traj[:, i, 1], color="0.8", lw=0.6, zorder=2)
    mid_split = int(split_steps[len(split_steps) // 2]) if split_steps.size else len(traj) // 3
    rejoin = int(split_steps[-1] + 1) if split_steps.size else 2 * len(traj) // 3
    snaps = [0, mid_split, min(rejoin, len(traj) - 1), len(traj) - 1]
    markers = ("*", ".", "*", ".")
    colours = ("tab:blue", "tab:orange", "tab:purple", "tab:green")
    for k, m, c in zip(snaps, markers, colours):
        ax.scatter(traj[k, :, 0], traj[k, :, 1], marker=m, s=40 if m == "*" else 30, color=c, zorder=3, label=f"step {k}")
    ax.plot(*goal, "kx", ms=10, mew=2)
    ax.legend(loc="lower right")
    ax.set_title("Fig. 3: 20 vehicles among irregular obstacles (d = 1, R = 3, k = 1)")
    save_atomic(fig, out / "fig3_obstacles.png")

    fig, ax = plt.subplots(figsize=(6.8, 2.4))
    ax.step(np.arange(len(groups)), groups, where="post")
    ax.set_xlabel("step")
    ax.set_ylabel("groups (R-disc graph)")
    ax.set_yticks(range(1, int(groups.max()) + 1))
    save_atomic(fig, out / "fig3_groups.png")
    return {
        "params": {"d": d, "R": params.R, "k": params.k, "u_max": params.u_max, "epsilon": params.epsilon},
        "steps": ro.steps,
        "settled_at": ro.settled_at,
        "seconds": round(wall, 2),
        "collisions": collisions,
        "min_separation": float(seps.min()),
        "min_clearance": float(clear.min()),
        "nav_increases": f_increase,
        "groups_max": int(groups.max()),
        "groups_final": int(groups[-1]),
        "split_steps": [int(split_steps[0]), int(split_steps[-1])] if split_steps.size else None,
        "passed_above_below": [above, int(traj.shape[1] - above)],
        "all_within_3d_at_step": int(within[0]) if within.size else None,
        "final_max_distance_to_goal": float(dist_goal[-1].max()),
        "snapshot_steps": snaps,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "figures"))
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"fig1": figure1(out), "fig4": figure4(out, args.quick), "fig3": figure3(out, args.quick)}
    write_json_atomic(out / "paper_figures.json", results)
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
