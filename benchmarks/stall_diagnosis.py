"""Why the Voronoi controller stalls: the stall breakdown per cause, on concave obstacles.

Runs the paper's controller (the ``voronoi`` policy) through the evaluation loop and prints, per
map, ``stalls`` (vehicle-steps with a move below 1e-3 u_max outside the goal region) split by
``FlockStep.stall_cause`` (:data:`voroflock_env.controller.STALL_CAUSES`), with, per cause, the
median executed step of those vehicle-steps and the share of them with an obstacle within reach
of W_i.  Maps:

* ``stars``: 30 m x 30 m, five spiky star-shaped obstacles
  (:func:`voroflock_env.scenario.procedural.star_polygon`, 16 vertices, size 4.5 m, map seed 0),
  20 vehicles starting lower left, goal upper right, vehicle radius 0.1 m and 0.25 m;
* the built-ins ``forest`` and ``random`` (procedural), a few env seeds each.

Then the cost of the diagnostics: the median of repeated ``flock_step`` calls with and without
:func:`~voroflock_env.controller.stall_causes` (interleaved, same process), at N = 20 and 200 on
an obstacle map, on the stars map's final (stalled) flock and on a flock that stalls entirely.

Usage: ``python benchmarks/stall_diagnosis.py [--steps 1100] [--map-seed 0] [--seeds 3]
[--stars-only] [--repeats 15] [--no-cost] [--json out.json]``; ``--steps 5`` is the smoke test
(about 2 s; the full run takes about 4 minutes on one core).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from baselines.evaluation.episode import load_with_overrides, run_episode  # noqa: E402
from baselines.policies.scripted import VoronoiPolicy  # noqa: E402
from voroflock_env.controller import step as ctl  # noqa: E402  (flock_step looks stall_causes up there)
from voroflock_env.controller import STALL_CAUSES, STALL_FRACTION, ControllerParams, flock_step  # noqa: E402
from voroflock_env.environment import parallel_env  # noqa: E402
from voroflock_env.metrics import stall_mask  # noqa: E402
from voroflock_env.navigation import NavigationFunction  # noqa: E402
from voroflock_env.scenario import parse_scenario  # noqa: E402
from voroflock_env.scenario.procedural import random_obstacles, star_polygon  # noqa: E402

STAR_CENTRES = ((10.0, 10.0), (16.0, 16.0), (22.0, 21.0), (10.0, 19.0), (19.0, 10.0))
CAUSES = [c for c in STALL_CAUSES if c != "moving"]


def star_scenario(radius: float = 0.1, steps: int = 1100, map_seed: int = 0, size: float = 4.5,
                  vertices: int = 16) -> dict:
    """The stars map as a scenario dict (for :func:`parse_scenario`)."""
    rng = np.random.default_rng(map_seed)
    obstacles = []
    for c in STAR_CENTRES:
        poly = star_polygon(rng, c, size, n_vertices=vertices)
        obstacles.append([[round(float(x), 3), round(float(y), 3)] for x, y in list(poly.exterior.coords)[:-1]])
    return {
        "name": f"stars-r{radius:g}",
        "description": "five spiky star obstacles on 30 m x 30 m; start lower left, goal upper right",
        "map": {"bounds": [0.0, 0.0, 30.0, 30.0], "goal": [27.0, 27.0], "obstacles": obstacles},
        "vehicles": {"count": 20, "radius": radius, "start": {"region": [1.0, 1.0, 6.5, 6.5], "spacing": 0.7}},
        "controller": {"d": 1.0, "R": 3.0, "k": 1.0, "u_max": 0.3},
        "dynamics": {"model": "integrator"},
        "episode": {"max_steps": int(steps), "goal_radius": 3.0},
    }


def diagnose(scenario, seed: int) -> dict:
    """One Voronoi episode; its metrics and a per-cause table of the stalled vehicle-steps."""
    env = parallel_env(scenario)
    policy = VoronoiPolicy("paper")
    near = []
    res = run_episode(env, policy, seed,
                      on_step=lambda k, info: near.append(policy.last_step.safe_sets.visible_limited))
    m = res.metrics(env)
    base = env.unwrapped
    sc = base.scenario
    params = base.controller_params
    traj = res.arrays()["positions"]
    stalled = stall_mask(traj, sc.map.goal, sc.episode.goal_radius, params.u_max)
    causes = res.stall_cause_array()
    causes = np.where(causes == 0, STALL_CAUSES.index("env_blocked"), causes)  # as stall_breakdown does
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=2)
    near = np.asarray(near, bool)
    table = {}
    for name in CAUSES:
        sel = stalled & (causes == STALL_CAUSES.index(name))
        if sel.any():
            table[name] = {"count": int(sel.sum()), "median_step_m": float(np.median(moves[sel])),
                           "obstacle_near": float(near[sel].mean())}
    # stuck at the end: outside the goal region and stalled in each of the last 100 steps
    tail = stalled[-100:]
    stuck = np.flatnonzero(tail.all(axis=0)) if len(tail) >= 100 else np.zeros(0, int)
    final = {int(i): STALL_CAUSES[int(res.stall_cause_array()[-1, i])] for i in stuck}
    return {"scenario": sc.name, "seed": seed, "steps": m["steps"], "stalls": m["stalls"],
            "stalls_by_cause": m.get("stalls_by_cause"), "goal_fraction": m["goal_fraction"],
            "gathered": m["gathered"], "stuck_last_100": final, "table": table,
            "final_positions": traj[-1].tolist(), "_world": (base.navigation_function, params)}


def print_run(r: dict) -> None:
    by = r["stalls_by_cause"] or {}
    assert sum(by.values()) == r["stalls"], "the causes must sum to stalls"
    print(f"\n{r['scenario']} (env seed {r['seed']}): {r['steps']} steps, goal fraction {r['goal_fraction']:.2f}, "
          f"stalls {r['stalls']}, stuck for the last 100 steps: {len(r['stuck_last_100'])}"
          + (f" {r['stuck_last_100']}" if r["stuck_last_100"] else ""))
    if not r["table"]:
        return
    print(f"  {'cause':<22}{'vehicle-steps':>14}{'share':>8}{'median step (m)':>17}{'obstacle near':>15}")
    for name, row in r["table"].items():
        print(f"  {name:<22}{row['count']:>14}{row['count'] / max(r['stalls'], 1):>8.1%}"
              f"{row['median_step_m']:>17.2e}{row['obstacle_near']:>15.0%}")


def print_totals(label: str, runs: list) -> None:
    total = {c: sum((r["stalls_by_cause"] or {}).get(c, 0) for r in runs) for c in CAUSES}
    stalls = sum(r["stalls"] for r in runs)
    shown = ", ".join(f"{c} {v}" for c, v in total.items() if v)
    print(f"\n{label}: {len(runs)} episodes, stalls {stalls}" + (f" = {shown}" if shown else ""))


# ------------------------------------------------------------------------------ cost


def _lattice(n, d, origin, rng=None):
    """A hexagonal lattice patch of more than n sites at spacing d; jittered by 0.03 d with rng."""
    side = int(np.ceil(np.sqrt(n * 1.6))) + 2
    a, b = np.meshgrid(np.arange(side), np.arange(side))
    pts = np.stack([a + 0.5 * (b % 2), b * np.sqrt(3) / 2], -1).reshape(-1, 2) * d + np.asarray(origin)
    return pts if rng is None else pts + rng.normal(0, 0.03 * d, pts.shape)


def _place(nav, n, d, origin, rng=None):
    """The n admissible lattice sites nearest the patch's centre."""
    pts = _lattice(n, d, origin, rng)
    pts = pts[nav.is_admissible(pts)]
    centre = pts.mean(axis=0)
    return pts[np.argsort(np.linalg.norm(pts - centre, axis=1))[:n]]


def _zero_causes(safe, *args, **kwargs):
    return np.zeros(len(safe.positions), dtype=np.int8)


def time_pair(p, nav, params, repeats):
    """Median seconds of flock_step with and without the stall diagnostics (interleaved)."""
    real = ctl.stall_causes
    with_d, without = [], []
    flock_step(p, nav, params)
    try:
        for _ in range(repeats):
            ctl.stall_causes = _zero_causes
            t0 = time.perf_counter()
            flock_step(p, nav, params)
            without.append(time.perf_counter() - t0)
            ctl.stall_causes = real
            t0 = time.perf_counter()
            out = flock_step(p, nav, params)
            with_d.append(time.perf_counter() - t0)
    finally:
        ctl.stall_causes = real
    stalled = int(np.sum(out.stall_cause != 0))
    args = (out.safe_sets, out.next_positions, out.feasible, out.centroid, out.f_before, nav, params)
    alone = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        real(*args)
        alone.append(time.perf_counter() - t0)
    return statistics.median(without), statistics.median(with_d), statistics.median(alone), stalled


def cost(repeats: int, stars_final=None, quick: bool = False) -> list:
    params = ControllerParams(radius=0.1)
    rng = np.random.default_rng(0)
    size = 70.0
    obstacles = random_obstacles(np.random.default_rng(1), (0, 0, size, size), 60, size_range=(0.8, 2.0),
                                 keep_clear=[(size - 3, size - 3)], clear_radius=2.0, min_gap=1.2)
    nav = NavigationFunction((0, 0, size, size), (size - 3, size - 3), obstacles, resolution=0.1,
                             inflation=params.radius)
    open_nav = NavigationFunction((0, 0, 40, 40), (37, 37), [], resolution=0.1, inflation=params.radius)
    cases = []
    for n in (20,) if quick else (20, 200):
        cases.append((f"obstacle map, N = {n}", _place(nav, n, params.d, (8.0, 8.0), rng), nav, params))
    if stars_final is not None:
        cases.append(("stars map, final flock (N = 20)", *stars_final))
    # a perfect lattice with k = 0: the interior vehicles sit at their centroids and all stall
    flat = ControllerParams(radius=0.1, k=0.0)
    for n in (20,) if quick else (20, 200):
        cases.append((f"k = 0 lattice (interior at C), N = {n}", _place(open_nav, n, 1.0, (10.0, 10.0)),
                      open_nav, flat))
    print(f"\ncost of the stall diagnostics: medians of {repeats} calls; flock_step without / with them "
          "(interleaved), stall_causes alone, and its share of flock_step")
    print(f"  {'case':<38}{'stalled':>8}{'without (ms)':>14}{'with (ms)':>11}{'alone (ms)':>12}{'share':>8}")
    rows = []
    for label, p, nv, prm in cases:
        t0, t1, ta, stalled = time_pair(np.asarray(p, float), nv, prm, repeats)
        rows.append({"case": label, "stalled": stalled, "without_ms": t0 * 1e3, "with_ms": t1 * 1e3,
                     "alone_ms": ta * 1e3, "share": ta / t0})
        print(f"  {label:<38}{stalled:>8}{t0 * 1e3:>14.2f}{t1 * 1e3:>11.2f}{ta * 1e3:>12.3f}{ta / t0:>8.1%}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=None,
                    help="step limit of every episode (default: 1100 on stars, the scenario's own on the built-ins)")
    ap.add_argument("--map-seed", type=int, default=0, help="seed of the stars map's obstacles")
    ap.add_argument("--seeds", type=int, default=3, help="env seeds 0..S-1 on forest and random")
    ap.add_argument("--stars-only", action="store_true", help="skip forest and random")
    ap.add_argument("--repeats", type=int, default=15, help="flock_step repetitions per timing")
    ap.add_argument("--no-cost", action="store_true", help="skip the timing")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    quick = args.steps is not None and args.steps < 50
    report = {"causes": list(STALL_CAUSES), "stall_threshold": f"{STALL_FRACTION:g} u_max", "runs": []}
    stars_final = None
    for radius in (0.1, 0.25):
        sc = parse_scenario(star_scenario(radius, args.steps or 1100, map_seed=args.map_seed))
        r = diagnose(sc, 0)
        print_run(r)
        report["runs"].append(r)
        if radius == 0.1:
            stars_final = (np.asarray(r["final_positions"]), *r["_world"])
    for name in () if args.stars_only else ("forest", "random"):
        sc = load_with_overrides(name, None, args.steps)
        runs = [diagnose(sc, seed) for seed in range(1 if quick else args.seeds)]
        for r in runs:
            print_run(r)
        print_totals(name, runs)
        report["runs"] += runs
    if not args.no_cost:
        report["cost"] = cost(2 if quick else max(3, args.repeats), stars_final, quick)
    for r in report["runs"]:
        r.pop("final_positions", None)
        r.pop("_world", None)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
