"""Benchmark of the vector env: env-steps/s and agent-steps/s against E copies, VMAS in the same run.

Prints, measured in one run (medians over ``--repeats`` repetitions; every clock covers only the
calls named, actions drawn before it starts):

1. **Random actions**, N = 20 vehicles: ``VectorEnv.step`` for E in ``--copies`` (default
   1, 32, 256, 1024) on ``paper-fig3`` (one map) and on ``random`` (a map per copy, redrawn at
   each auto-reset; the auto-resets inside the clock are counted, the first reset is not);
   beside them VMAS's ``flocking`` scenario (20 agents, CPU, its random actions, torch with
   the machine's threads) at the same E when ``vmas`` is installed (``pip install vmas``, a
   benchmark-only dependency like ``mpe2``), and the ratio voroflock / VMAS.
2. **Voronoi policy and safety filter**, batched: ``voronoi_actions("paper")`` + ``step`` and
   ``step`` through ``filter="safe"`` (random actions), on ``random`` with N = 10 (the training
   scenario) and ``paper-fig3`` with N = 20, E in 1, 64, 256: vehicle-steps/s and µs per
   vehicle-step (the E = 1 row is the single env's cost: the vector env's copy is the
   ParallelEnv, bit for bit).
3. **PPO training throughput** (stable-baselines3, one torch thread) per mode (none, filter,
   residual): agent-transitions/s of ``model.learn`` without evaluation, on ``random`` (10
   vehicles), the vector env's adapter with ``--ppo-copies`` copies beside the per-copy adapter
   with 2 copies (the shipped config before the vector env).
4. **Cars** (``LoopVectorEnv``: one pymunk space per copy, stepped in a loop): control steps/s
   of ``paper-fig6`` (20 cars, waypoint mode, the Voronoi policy) for E in 1, 4, against one
   ParallelEnv.
5. ``--memory``: RSS (MiB) while stepping ``--memory-steps`` env-steps (E = 256, ``paper-fig3``,
   random actions), sampled ten times: flat means no leak.

Usage::

    python benchmarks/vector_speed.py [--repeats 3] [--copies 1 32 256 1024] [--memory] [--quick]

``--quick``: one repetition, tiny E and step counts, no PPO and no VMAS (the smoke test).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from voroflock_env.vector import vector_env  # noqa: E402

N20 = {"vehicles.count": 20}
N10 = {"vehicles.count": 10}


def _median_rate(fn, repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def voroflock_random(scenario, copies, steps, repeats, overrides) -> tuple[float, float]:
    """(env-steps/s, first-reset seconds) with random actions."""
    venv = vector_env(scenario, copies, **overrides)
    t0 = time.perf_counter()
    venv.reset(seed=0)
    reset_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, copies, venv.num_agents, 2)).astype(np.float32)
    venv.step(actions[0])  # warm-up

    def once():
        t = time.perf_counter()
        for a in actions:
            venv.step(a)
        return copies * steps / (time.perf_counter() - t)

    rate = _median_rate(once, repeats)
    venv.close()
    return rate, reset_s


def vmas_random(copies, steps, repeats) -> float | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    env = vmas.make_env("flocking", num_envs=copies, device="cpu", continuous_actions=True, n_agents=20, seed=0)
    env.reset()
    acts = [[env.get_random_action(a) for a in env.agents] for _ in range(steps)]
    env.step(acts[0])

    def once():
        t = time.perf_counter()
        with torch.no_grad():
            for a in acts:
                env.step(a)
        return copies * steps / (time.perf_counter() - t)

    return _median_rate(once, repeats)


def voroflock_policy(scenario, copies, steps, repeats, overrides, mode) -> float:
    """Vehicle-steps/s of the batched Voronoi policy (``voronoi``) or the filter (``filter``)."""
    venv = vector_env(scenario, copies, filter="safe" if mode == "filter" else None, **overrides)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    n = venv.num_agents
    actions = rng.uniform(-1, 1, (steps, copies, n, 2)).astype(np.float32)
    for _ in range(3):  # warm-up: leave the start block
        venv.step(venv.voronoi_actions("paper"))

    def once():
        t = time.perf_counter()
        for a in actions:
            venv.step(venv.voronoi_actions("paper") if mode == "voronoi" else a)
        return copies * n * steps / (time.perf_counter() - t)

    rate = _median_rate(once, repeats)
    venv.close()
    return rate


def ppo_throughput(mode, vector: bool, copies: int, timesteps: int) -> float:
    import torch
    from stable_baselines3 import PPO

    from baselines.training.sb3_vec_env import make_vec_env
    from baselines.training.sb3_vector import make_vector_vec_env

    torch.set_num_threads(1)
    make = make_vector_vec_env if vector else make_vec_env
    venv = make("random", copies=copies, overrides={}, mode=mode, filter_penalty=1.0)
    n_steps = max(8, 5120 // venv.num_envs)  # ~5120 transitions per PPO iteration, as shipped
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=512, n_epochs=5, seed=0, device="cpu")
    model.learn(total_timesteps=n_steps * venv.num_envs)  # warm-up iteration
    t = time.perf_counter()
    model.learn(total_timesteps=timesteps, reset_num_timesteps=False)
    rate = (model.num_timesteps - n_steps * venv.num_envs) / (time.perf_counter() - t)
    venv.close()
    return rate


def rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def memory_run(env_steps: int, copies: int = 256) -> list[tuple[int, float]]:
    venv = vector_env("paper-fig3", copies, **N20)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = max(10, env_steps // copies)
    out = []
    for k in range(steps):
        venv.step(rng.uniform(-1, 1, (copies, venv.num_agents, 2)).astype(np.float32))
        if k % max(1, steps // 10) == 0 or k == steps - 1:
            out.append(((k + 1) * copies, rss_mib()))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--copies", type=int, nargs="+", default=[1, 32, 256, 1024])
    ap.add_argument("--policy-copies", type=int, nargs="+", default=[1, 64, 256])
    ap.add_argument("--ppo-copies", type=int, default=32)
    ap.add_argument("--ppo-timesteps", type=int, default=30720)
    ap.add_argument("--memory", action="store_true", help="also the RSS run (section 5)")
    ap.add_argument("--memory-steps", type=int, default=1_000_000, help="env-steps of the RSS run")
    ap.add_argument("--memory-only", action="store_true", help=argparse.SUPPRESS)  # the RSS run's own process
    ap.add_argument("--quick", action="store_true", help="smoke test: tiny sizes, no PPO, no VMAS")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, args.copies, args.policy_copies = 1, [1, 4], [1, 4]
    if args.memory_only:
        for done, mib in memory_run(args.memory_steps):
            print(f"{done:>12,} env-steps  {mib:8.1f} MiB")
        return 0
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, numpy {np.__version__}")

    print("\n1. random actions, N = 20: env-steps/s (agent-steps/s = 20x)")
    print(f"{'E':>6} {'paper-fig3':>12} {'random':>10} {'random 1st reset':>17} {'VMAS flocking':>14} "
          f"{'fig3/VMAS':>10}")
    for e in args.copies:
        steps = 3 if args.quick else max(10, min(400, 8000 // e))
        fig3, _ = voroflock_random("paper-fig3", e, steps, args.repeats, N20)
        rnd, reset_s = voroflock_random("random", e, steps, args.repeats, N20)
        vm = None if args.quick else vmas_random(e, steps, args.repeats)
        vm_txt = f"{vm:14.0f}" if vm else f"{'(not installed)':>14}" if not args.quick else f"{'-':>14}"
        ratio = f"{fig3 / vm:9.2f}x" if vm else f"{'-':>10}"
        print(f"{e:6d} {fig3:12.0f} {rnd:10.0f} {reset_s:15.2f} s {vm_txt} {ratio}")

    print("\n2. Voronoi policy and safety filter, batched: vehicle-steps/s (us per vehicle-step)")
    print(f"{'E':>6} {'random N=10 voronoi':>22} {'random N=10 filter':>22} {'fig3 N=20 voronoi':>22} "
          f"{'fig3 N=20 filter':>22}")
    for e in args.policy_copies:
        steps = 2 if args.quick else max(5, min(60, 1200 // e))
        cells = []
        for scen, over in (("random", N10), ("paper-fig3", N20)):
            for mode in ("voronoi", "filter"):
                r = voroflock_policy(scen, e, steps, args.repeats, over, mode)
                cells.append(f"{r:10.0f} ({1e6 / r:6.1f} us)")
        print(f"{e:6d} " + " ".join(f"{c:>22}" for c in cells))

    if not args.quick:
        print("\n3. PPO training throughput (SB3, random, 10 vehicles, 1 torch thread, no evaluation): "
              "agent-transitions/s")
        print(f"{'mode':>9} {'per-copy adapter, 2 copies':>28} {f'vector env, {args.ppo_copies} copies':>24}")
        for mode in ("none", "filter", "residual"):
            old = ppo_throughput(mode, False, 2, args.ppo_timesteps // 2)
            new = ppo_throughput(mode, True, args.ppo_copies, args.ppo_timesteps)
            print(f"{mode:>9} {old:28.0f} {new:24.0f}")

    print("\n4. cars, LoopVectorEnv (paper-fig6, 20 cars, waypoint mode, Voronoi actions): env-steps/s")
    for e in (1, 4) if not args.quick else (1,):
        steps = 2 if args.quick else 6
        venv = vector_env("paper-fig6", e)
        venv.reset(seed=0)
        venv.step(venv.voronoi_actions("paper"))

        def once(venv=venv, e=e, steps=steps):
            t = time.perf_counter()
            for _ in range(steps):
                venv.step(venv.voronoi_actions("paper"))
            return e * steps / (time.perf_counter() - t)

        rate = _median_rate(once, args.repeats)
        print(f"{e:6d} {rate:10.2f} env-steps/s ({1e3 / rate:.0f} ms per env-step)")
        venv.close()

    if args.memory:
        total = args.memory_steps if not args.quick else 2000
        print(f"\n5. RSS while stepping {total:,} env-steps (E = 256, paper-fig3, N = 20, random actions; "
              "a fresh process)", flush=True)
        import subprocess

        subprocess.run([sys.executable, __file__, "--memory-only", "--memory-steps", str(total)], check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
