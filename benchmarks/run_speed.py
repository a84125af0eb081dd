"""Benchmark of the single env at issue 14's size: ``voroflock run``'s loop, all in, at N = 1000.

Runs ``baselines.evaluation.episode.run_episode`` (the loop of ``voroflock run``: the policy's
``predict``, ``env.step`` with its observations, rewards and infos for every agent, and the
run's per-step bookkeeping) with the ``voronoi`` policy on ``benchmarks/open_field_1000.yaml``
(1000 vehicles, open field), and prints per vehicle-step: the whole loop, the policy (the
controller: ``flock_step``) and the rest (the env and the bookkeeping).  Medians over
``--repeats`` episodes of ``--steps`` steps (after a 3-step warm-up that leaves the start
lattice).  File writing and figures, which ``voroflock run`` does once after the loop, are not
in the clock.

Usage: ``python benchmarks/run_speed.py [--steps 20] [--repeats 3] [--count 1000] [--quick]``
(``--quick``: 100 vehicles, 2 steps, one repetition: the smoke test).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from baselines.evaluation.episode import run_episode  # noqa: E402
from baselines.policies.registry import parse_policy  # noqa: E402
from voroflock_env.environment import parallel_env  # noqa: E402
from voroflock_env.scenario import load_scenario  # noqa: E402

SCENARIO = Path(__file__).with_name("open_field_1000.yaml")


def measure(steps: int, count: int, seed: int) -> tuple[float, float]:
    """(whole loop, policy) in µs per vehicle-step for one episode of ``steps`` steps."""
    sc = load_scenario(SCENARIO)
    if count != sc.vehicles.count:
        sc = sc.with_overrides({"vehicles.count": count})
    spec = parse_policy("voronoi:paper")
    env = spec.wrap_env(parallel_env(sc))
    policy = spec.make(seed=seed)
    run_episode(env, policy, seed, max_steps=3)  # warm-up (kernels compiled, caches built)
    t = time.perf_counter()
    res = run_episode(env, policy, seed, max_steps=steps)
    total = time.perf_counter() - t
    n = len(env.unwrapped.possible_agents) * len(res.compute_seconds)
    env.close()
    return 1e6 * total / n, 1e6 * sum(res.compute_seconds) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--count", type=int, default=1000, help="vehicles (the file has 1000)")
    ap.add_argument("--quick", action="store_true", help="smoke test: 100 vehicles, 2 steps, 1 repetition")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.repeats, args.count = 2, 1, 100
    runs = [measure(args.steps, args.count, seed) for seed in range(args.repeats)]
    whole = statistics.median(r[0] for r in runs)
    policy = statistics.median(r[1] for r in runs)
    print(f"voroflock run's loop, {SCENARIO.name}, N = {args.count}, voronoi, {args.steps} steps, "
          f"median of {args.repeats}:")
    print(f"  all in      {whole:7.1f} us per vehicle-step  (target <= 100)")
    print(f"  controller  {policy:7.1f} us per vehicle-step")
    print(f"  the rest    {whole - policy:7.1f} us per vehicle-step  (target: <= the controller's)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
