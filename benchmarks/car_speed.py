"""Benchmark of the pymunk car physics: physics steps per second, against bare pymunk stepping.

For N = 20 and N = 200 cars on a grid in an open 60 m x 60 m map with a few obstacles, random
actuator commands (throttle, steer uniform in [-1, 1], held 10 physics steps) drive
:meth:`CarWorld.step`.  Right after each timed run, the *same* space (same bodies and shapes,
in the state the run left it) is stepped bare: ``space.step(dt)`` the same number of substeps,
without force updates.  Prints medians over repetitions of physics steps/s for both, their ratio,
and the Python overhead per car per substep, (t_world - t_bare) / (N x substeps x steps).

Usage: ``python benchmarks/car_speed.py [--repeats 7] [--steps 400] [--quick]``
(``--quick``: one repetition of a few steps, for the smoke test).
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
from voroflock_env.dynamics.car import CarWorld  # noqa: E402
from voroflock_env.dynamics.car_params import CarParams  # noqa: E402

SIZE = 60.0
OBSTACLES = [
    Polygon([(5, 5), (12, 5), (12, 7), (7, 7), (7, 12), (5, 12)]),  # L
    Polygon([(45, 8), (52, 10), (48, 15)]),
    Polygon([(8, 46), (14, 46), (14, 54), (8, 54), (8, 52), (12, 52), (12, 48), (8, 48)]),  # U
    Polygon([(48, 48), (54, 50), (52, 55), (46, 53)]),
]


def make_world(n: int, params: CarParams, seed: int) -> CarWorld:
    side = int(np.ceil(np.sqrt(n)))
    spacing = 2.0
    g = (np.arange(side) - (side - 1) / 2) * spacing + SIZE / 2
    pos = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)[:n]
    heads = np.random.default_rng(seed).uniform(-np.pi, np.pi, n)
    return CarWorld(params, (0.0, 0.0, SIZE, SIZE), OBSTACLES, pos, heads)


def run_once(n: int, steps: int, params: CarParams, seed: int):
    world = make_world(n, params, seed)
    rng = np.random.default_rng(seed)
    cmds = rng.uniform(-1, 1, (steps // 10 + 1, 2, n))
    world.step(cmds[0, 0], cmds[0, 1], 2)  # warm-up
    t0 = time.perf_counter()
    for k in range(steps):
        if k % 10 == 0:
            thr, st = cmds[k // 10]
        world.step(thr, st)
    t_world = time.perf_counter() - t0
    space, dt, sub = world.space, world.dt, params.substeps
    t0 = time.perf_counter()
    for _ in range(steps * sub):
        space.step(dt)
    t_bare = time.perf_counter() - t0
    return t_world, t_bare, int(world.crashed.sum()), world.contacts_total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=400, help="physics steps per repetition")
    ap.add_argument("--quick", action="store_true", help="tiny run for smoke tests")
    args = ap.parse_args(argv)
    repeats, steps = (1, 20) if args.quick else (max(args.repeats, 5), args.steps)
    params = CarParams()
    print(
        f"car physics: physics_dt {params.physics_dt} s, {params.substeps} substeps, "
        f"{steps} physics steps x {repeats} repetitions (medians)"
    )
    print(f"{'N':>5} {'steps/s':>10} {'bare steps/s':>13} {'ratio':>6} {'us/car/substep':>15} {'crashed':>8} {'contacts':>9}")
    for n in (20, 200):
        runs = [run_once(n, steps, params, seed) for seed in range(repeats)]
        t_world = statistics.median(r[0] for r in runs)
        t_bare = statistics.median(r[1] for r in runs)
        overhead = statistics.median((r[0] - r[1]) / (n * params.substeps * steps) for r in runs)
        crashed = statistics.median(r[2] for r in runs)
        contacts = statistics.median(r[3] for r in runs)
        print(
            f"{n:>5} {steps / t_world:>10.0f} {steps / t_bare:>13.0f} {t_bare / t_world:>6.2f} "
            f"{overhead * 1e6:>15.2f} {crashed:>8g} {contacts:>9g}"
        )
    control_steps(args.quick)
    return 0


def control_steps(quick: bool) -> None:
    """Env control steps per second in waypoint mode (one step = one control period of
    physics with the low-level tracker), with random waypoints and with the Voronoi policy."""
    import voroflock_env
    from baselines.evaluation.gap_report import as_dynamics
    from baselines.policies import RandomPolicy, VoronoiPolicy
    from voroflock_env.scenario import load_scenario

    scenarios = [("paper-fig6", load_scenario("paper-fig6"))]
    if not quick:
        big = as_dynamics("random", "car").with_overrides({"vehicles.count": 200, "procedural.size": 60.0})
        scenarios.append(("random 60 m x 60 m", big))
    steps = 2 if quick else 6
    print(f"\nenv control steps (waypoint mode, control period {CarParams().control_period} s), "
          f"median of {steps} steps after one warm-up step; motion: dynamics.motion (stop / flow)")
    print(f"{'scenario':<22} {'N':>5} {'motion':>6} {'policy':>11} {'control steps/s':>16} {'physics steps/s':>16}")
    for (name, sc), motion in ((case, motion) for case in scenarios for motion in ("stop", "flow")):
        env = voroflock_env.parallel_env(sc.with_overrides({"dynamics.motion": motion}))
        for policy in (RandomPolicy(seed=0), VoronoiPolicy("paper"), VoronoiPolicy("car")):
            if motion == "flow" and isinstance(policy, RandomPolicy):
                continue  # random waypoints mostly stop either way
            obs, _ = env.reset(seed=0)
            policy.reset(env, seed=0)
            times = []
            for k in range(steps + 1):
                if not env.agents:
                    break
                t0 = time.perf_counter()
                obs, *_ = env.step(policy.predict(obs))
                if k:
                    times.append(time.perf_counter() - t0)
            t = statistics.median(times)
            per = env.unwrapped.scenario.dynamics.car.physics_steps_per_control
            print(f"{name:<22} {len(env.possible_agents):>5} {motion:>6} {policy.name:>11} {1 / t:>16.2f} "
                  f"{per / t:>16.0f}")


if __name__ == "__main__":
    raise SystemExit(main())
