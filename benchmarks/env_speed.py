"""Benchmark of the voroflock ParallelEnv: env steps per second, against MPE2 and with the policy.

Prints, all measured in one run (medians over repetitions):

1. voroflock ``env.step`` per second with random actions (uniform in [-1, 1]^2 per agent,
   generated before the clock starts), N = 20 vehicles on ``paper-fig3``, observations,
   rewards and infos included (the full ``env.step``); resets are not timed;
2. MPE2 ``simple_spread_v3`` with 20 agents and continuous random actions (uniform in its
   action space), steps per second, and the ratio voroflock / MPE2.  MPE2 is a benchmark-only
   dependency (``pip install mpe2``); without it the row is skipped with a note;
3. the full evaluation loop with :class:`baselines.policies.VoronoiPolicy`
   (``obs = env.step(policy.predict(obs))``): steps per second with the policy included, at
   N = 20 (``paper-fig3``) and N = 100 (the procedural ``random`` scenario, 100 vehicles on a
   45 m x 45 m map), and the split: mean time per step of ``env.step`` and of ``policy.predict``.

It then says whether the target of >= 1,000 voroflock steps/s at N = 20 (row 1) is met.

Each repetition starts an episode with ``reset(seed=rep)`` and runs ``--steps`` steps, resetting
with a new seed if the episode ends (the reset is not timed); a few untimed warm-up steps
come first.  Only the step calls (and, in row 3, the predict calls) are inside the clock.

Usage::

    python benchmarks/env_speed.py [--repeats 5] [--steps 300] [--profile] [--quick]

``--quick`` runs one repetition of a few steps with N <= 20 (skips N = 100), for the smoke test.
``--profile`` also prints a cProfile of ``env.step`` (random actions, N = 20, ``paper-fig3``):
the functions with the largest own time and the largest cumulative time.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import voroflock_env  # noqa: E402
from baselines.policies import VoronoiPolicy  # noqa: E402

#: The target for row 1 (voroflock env steps/s at N = 20, observations included).
TARGET_STEPS_PER_S = 1000.0
#: Untimed steps before each timed repetition.
WARMUP_STEPS = 5
#: The N = 100 configuration of row 3 (overrides of the ``random`` built-in).
N100_SCENARIO = ("random", {"vehicles": {"count": 100}, "procedural": {"size": 45.0}})


# ---------------------------------------------------------------------------- helpers


def _random_actions(agents, steps, low, high, rng) -> list[dict]:
    """``steps`` pre-built action dicts, uniform in [low, high] per agent (float32)."""
    low = np.asarray(low, dtype=np.float32)
    high = np.asarray(high, dtype=np.float32)
    a = rng.uniform(low, high, size=(steps, len(agents)) + low.shape).astype(np.float32)
    return [{agent: a[t, i] for i, agent in enumerate(agents)} for t in range(steps)]


def time_random_steps(env, actions: list[dict], seed: int) -> float:
    """Seconds spent inside ``env.step`` over ``len(actions)`` steps (resets not timed)."""
    env.reset(seed=seed)
    episode = 0
    total = 0.0
    for act in actions:
        if not env.agents:
            episode += 1
            env.reset(seed=seed + 1000 * episode)
        t0 = time.perf_counter()
        env.step(act)
        total += time.perf_counter() - t0
    return total


def warm_up(env, actions: list[dict], seed: int = 12345) -> None:
    env.reset(seed=seed)
    for act in actions[:WARMUP_STEPS]:
        if not env.agents:
            env.reset(seed=seed)
        env.step(act)


def bench_random(env, agents, low, high, steps: int, repeats: int) -> list[float]:
    """Steps per second of each repetition (random pre-generated actions)."""
    rng = np.random.default_rng(0)
    warm_up(env, _random_actions(agents, WARMUP_STEPS, low, high, rng))
    rates = []
    for rep in range(repeats):
        actions = _random_actions(agents, steps, low, high, rng)
        rates.append(steps / time_random_steps(env, actions, seed=rep))
    return rates


def bench_policy(env, policy, steps: int, repeats: int) -> tuple[list[float], list[float], list[float]]:
    """Per repetition: steps/s of the loop (step + predict), mean step s, mean predict s."""
    # warm-up (untimed)
    obs, _ = env.reset(seed=12345)
    policy.reset(env, seed=12345)
    for _ in range(WARMUP_STEPS):
        if not env.agents:
            break
        obs, *_ = env.step(policy.predict(obs))
    rates, step_means, predict_means = [], [], []
    for rep in range(repeats):
        seed = rep
        obs, _ = env.reset(seed=seed)
        policy.reset(env, seed=seed)
        t_step = t_pred = 0.0
        for _ in range(steps):
            if not env.agents:
                seed += 1000
                obs, _ = env.reset(seed=seed)
                policy.reset(env, seed=seed)
            t0 = time.perf_counter()
            act = policy.predict(obs)
            t1 = time.perf_counter()
            obs, *_ = env.step(act)
            t2 = time.perf_counter()
            t_pred += t1 - t0
            t_step += t2 - t1
        rates.append(steps / (t_step + t_pred))
        step_means.append(t_step / steps)
        predict_means.append(t_pred / steps)
    return rates, step_means, predict_means


def import_mpe2():
    """``(simple_spread_v3 module, version)`` or ``(None, reason)``."""
    try:
        from mpe2 import simple_spread_v3
    except Exception as e:  # noqa: BLE001 - any import failure means: skip the row
        return None, f"{type(e).__name__}: {e}"
    try:
        from importlib.metadata import version

        ver = version("mpe2")
    except Exception:  # noqa: BLE001
        ver = "unknown version"
    return simple_spread_v3, ver


def profile_step(steps: int, top: int = 20) -> str:
    """cProfile of ``env.step`` with random actions, N = 20, paper-fig3: two top-``top`` tables."""
    env = voroflock_env.parallel_env("paper-fig3")
    env.reset(seed=0)
    agents = list(env.possible_agents)
    actions = _random_actions(agents, steps, [-1, -1], [1, 1], np.random.default_rng(1))
    warm_up(env, actions)
    env.reset(seed=0)
    prof = cProfile.Profile()
    for act in actions:
        if not env.agents:
            env.reset(seed=1)
        prof.enable()
        env.step(act)
        prof.disable()
    out = io.StringIO()
    st = pstats.Stats(prof, stream=out)
    st.strip_dirs()
    out.write(f"cProfile of env.step, {steps} steps, N = 20, paper-fig3 (per-call times in s)\n")
    out.write(f"--- top {top} by own time (tottime)\n")
    st.sort_stats("tottime").print_stats(top)
    out.write(f"--- top {top} by cumulative time (cumtime)\n")
    st.sort_stats("cumulative").print_stats(top)
    out.write("--- who calls the ray caster (observation rays vs. the move cut at walls)\n")
    st.print_callers("grid_ray_cast")
    return out.getvalue()


def _fmt_rates(rates: list[float]) -> str:
    return f"{statistics.median(rates):9.1f}  (min {min(rates):.1f}, max {max(rates):.1f})"


# ---------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="repetitions per row (>= 5 unless --quick)")
    ap.add_argument("--steps", type=int, default=300, help="timed steps per repetition")
    ap.add_argument("--quick", action="store_true", help="1 repetition, few steps, N <= 20 (smoke test)")
    ap.add_argument("--profile", action="store_true", help="also print a cProfile of env.step")
    args = ap.parse_args(argv)
    if args.quick:
        repeats, steps = 1, min(args.steps, 20)
    else:
        repeats, steps = max(5, args.repeats), max(1, args.steps)

    print(f"voroflock_env {voroflock_env.__version__}, Python {platform.python_version()}, "
          f"numpy {np.__version__}, {platform.machine()}, {os.cpu_count()} CPUs"
          + (f", load average {os.getloadavg()[0]:.2f} (other work on the machine makes the figures noisy)"
             if hasattr(os, "getloadavg") else ""))
    print(f"median of {repeats} repetition(s) x {steps} steps (after {WARMUP_STEPS} warm-up steps); "
          f"resets not timed")
    print()

    # 1. voroflock, random actions, N = 20, paper-fig3
    env = voroflock_env.parallel_env("paper-fig3")
    env.reset(seed=0)
    agents = list(env.possible_agents)
    vf_rates = bench_random(env, agents, [-1.0, -1.0], [1.0, 1.0], steps, repeats)
    vf = statistics.median(vf_rates)
    print("1. random actions, full env.step (observations included)")
    print(f"   {'voroflock paper-fig3':<28} N = {len(agents):3d}  steps/s {_fmt_rates(vf_rates)}"
          f"   {1e3 / vf:.3f} ms/step")

    # 2. MPE2 simple_spread, 20 agents
    spread, info = import_mpe2()
    print("2. the same with MPE2")
    if spread is None:
        print(f"   MPE2 simple_spread: SKIPPED, mpe2 is not importable ({info}); "
              f"install it with `pip install mpe2` (benchmark-only dependency)")
    else:
        menv = spread.parallel_env(N=20, max_cycles=max(steps, 25), continuous_actions=True)
        menv.reset(seed=0)
        magents = list(menv.possible_agents)
        space = menv.action_space(magents[0])
        mpe_rates = bench_random(menv, magents, space.low, space.high, steps, repeats)
        mpe = statistics.median(mpe_rates)
        print(f"   {'MPE2 ' + info + ' simple_spread_v3':<28} N = {len(magents):3d}  steps/s {_fmt_rates(mpe_rates)}"
              f"   {1e3 / mpe:.3f} ms/step  (actions uniform in its {space})")
        print(f"   ratio voroflock / MPE2: {vf / mpe:.3f}")
        menv.close()
    print()

    # 3. Voronoi policy loop
    print("3. Voronoi policy loop (steps/s with policy.predict included; mean ms per step)")
    print(f"   {'scenario':<34} {'N':>4} {'steps/s':>9}  {'env.step ms':>11} {'predict ms':>10} "
          f"{'predict share':>13}")
    configs = [("paper-fig3", {})]
    if not args.quick:
        configs.append(N100_SCENARIO)
    for name, overrides in configs:
        penv = voroflock_env.parallel_env(name, **overrides)
        penv.reset(seed=0)
        n = len(penv.possible_agents)
        rates, st_means, pr_means = bench_policy(penv, VoronoiPolicy("paper"), steps, repeats)
        st_ms = statistics.median(st_means) * 1e3
        pr_ms = statistics.median(pr_means) * 1e3
        label = name if not overrides else f"{name} {penv.scenario.map.bounds[2]:g} m x {penv.scenario.map.bounds[3]:g} m"
        print(f"   {label:<34} {n:4d} {statistics.median(rates):9.1f}  {st_ms:11.3f} {pr_ms:10.3f} "
              f"{100 * pr_ms / (st_ms + pr_ms):12.1f}%")
        penv.close()
    print()

    met = vf >= TARGET_STEPS_PER_S
    print(f"target >= {TARGET_STEPS_PER_S:,.0f} voroflock env steps/s at N = 20 with observations: "
          f"{'MET' if met else 'NOT MET'} ({vf:.1f} steps/s, {vf / TARGET_STEPS_PER_S:.2f} x target)")
    if args.profile:
        print()
        print(profile_step(max(steps, 50) if not args.quick else steps))
    elif not met:
        print("   (run with --profile for a cProfile of env.step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
