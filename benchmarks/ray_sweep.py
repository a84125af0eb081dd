"""Benchmark of the Ray backend: one benchmark sweep run locally and as Ray tasks, in one run.

The sweep is ``run_benchmark([SCENARIO], [POLICY], EPISODES, seed=0, max_steps=STEPS)`` (default:
``random``, ``voronoi``, 16 episodes of 100 steps).  Printed, wall-clock seconds, medians over
``--repeats`` repetitions (each row's repetitions in turn):

1. ``local``: ``backend="local"``, one process (after an untimed 1-step warm-up);
2. ``ray incl. start-up``: ``backend="ray"`` with ``num_cpus=WORKERS`` and no Ray running, so
   each repetition pays ``ray.init``, the workers' first imports and ``ray.shutdown`` (what one
   ``voroflock benchmark --backend ray`` costs);
3. ``ray.init``: starting the local Ray once (timed alone), then ``worker warm-up``: a
   1-step sweep with one episode per worker (the imports and first calls in the workers);
4. ``ray excl. start-up``: ``backend="ray"`` on that running Ray.

then the speed-ups ``local / ray`` of rows 2 and 4 and whether the target (>= 1.6x excluding
start-up on 2 workers) is met.  It checks that every timed ray sweep gives the per-episode
metrics of the local one (timing keys aside) and exits with status 1 if not.

Usage::

    python benchmarks/ray_sweep.py [--scenario random] [--policy voronoi] [--episodes 16]
                                   [--steps 100] [--repeats 3] [--workers 2]

Without ray installed it prints a note and exits 0 (``make bench`` runs every script).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from baselines.evaluation.benchmark import run_benchmark  # noqa: E402

#: Speed-up target of row 4 over row 1 on 2 workers.
TARGET_SPEEDUP = 1.6
TIMING_KEYS = {"wall_ms_per_step", "compute_ms_per_step"}


def _same_value(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def mismatches(local, remote) -> list[str]:
    """The differences between two runs' per-episode metrics (timing keys aside); [] if none."""
    out = []
    if len(local) != len(remote):
        return [f"{len(local)} records locally, {len(remote)} with ray"]
    for lr, rr in zip(local, remote):
        if rr.get("failed_episodes"):
            out.append(f"{rr['policy']} / {rr['scenario']}: failed episodes {rr['failed_episodes']}")
        if lr["seeds"] != rr["seeds"]:
            out.append(f"{lr['policy']} / {lr['scenario']}: seeds {lr['seeds']} vs {rr['seeds']}")
            continue
        for lm, rm in zip(lr["episode_metrics"], rr["episode_metrics"]):
            keys = (set(lm) | set(rm)) - TIMING_KEYS
            bad = sorted(k for k in keys if not _same_value(lm.get(k), rm.get(k)))
            if bad:
                out.append(f"{lr['policy']} / {lr['scenario']} seed {lm['seed']}: {', '.join(bad)} differ")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="random", help="built-in name or YAML path (default random)")
    ap.add_argument("--policy", default="voronoi", help="policy spec (default voronoi)")
    ap.add_argument("--episodes", type=int, default=16, help="episodes of the sweep (default 16)")
    ap.add_argument("--steps", type=int, default=100, help="steps per episode (default 100)")
    ap.add_argument("--repeats", type=int, default=3, help="repetitions per row, medians printed (default 3)")
    ap.add_argument("--workers", type=int, default=2, help="CPUs of the local Ray (default 2)")
    args = ap.parse_args(argv)
    for flag in ("episodes", "steps", "repeats", "workers"):
        if getattr(args, flag) <= 0:
            ap.error(f"--{flag}: expected a positive integer, got {getattr(args, flag)}")
    try:
        import ray
    except ImportError:
        print("ray is not installed (pip install -e .[distributed]): ray_sweep skipped")
        return 0
    from baselines.distributed import _init_ray

    sweep = dict(scenarios=[args.scenario], policies=[args.policy], episodes=args.episodes, seed=0,
                 max_steps=args.steps)
    print(f"Python {platform.python_version()}, ray {ray.__version__}, {os.cpu_count()} CPUs; sweep: "
          f"{args.scenario} / {args.policy}, {args.episodes} episodes x {args.steps} steps; "
          f"ray on {args.workers} local workers; medians of {args.repeats}")

    records = {}

    def run(key, **kw):
        """Time one sweep; keep its records under ``key`` for the check below."""
        t0 = time.perf_counter()
        records.setdefault(key, []).append(run_benchmark(**dict(sweep, **kw)))
        return time.perf_counter() - t0

    run("local warm-up", backend="local", episodes=1, max_steps=1)  # first imports and calls, untimed
    t_local = [run("local", backend="local") for _ in range(args.repeats)]
    t_incl = [run("ray", backend="ray", num_cpus=args.workers) for _ in range(args.repeats)]
    t0 = time.perf_counter()
    _init_ray(ray, None, args.workers, True)  # the backend's own start-up, once
    t_init = time.perf_counter() - t0
    try:
        t_warm = run("warm-up", backend="ray", episodes=args.workers, max_steps=1)
        t_excl = [run("ray", backend="ray") for _ in range(args.repeats)]
    finally:
        ray.shutdown()
    # every timed ray sweep must have played the local episodes
    bad = [m for remote in records["ray"] for m in mismatches(records["local"][0], remote)]
    if bad:
        print("records differ between the backends:\n  " + "\n  ".join(bad))
        return 1
    print(f"records match: {sum(r['episodes'] for r in records['local'][0])} episodes, per-episode metrics "
          f"identical (timings aside) in all {len(records['ray'])} ray sweeps")

    m_local, m_incl, m_excl = (statistics.median(t) for t in (t_local, t_incl, t_excl))
    print(f"{'':<24}{'median s':>10}  all runs (s)")
    for name, ts in (("local", t_local), ("ray incl. start-up", t_incl), ("ray.init", [t_init]),
                     ("worker warm-up", [t_warm]), ("ray excl. start-up", t_excl)):
        print(f"{name:<24}{statistics.median(ts):>10.2f}  {' '.join(f'{t:.2f}' for t in ts)}")
    print(f"speed-up local / ray incl. start-up: {m_local / m_incl:.2f}x")
    print(f"speed-up local / ray excl. start-up: {m_local / m_excl:.2f}x")
    ok = m_local / m_excl >= TARGET_SPEEDUP
    print(f"target >= {TARGET_SPEEDUP}x excl. start-up on {args.workers} workers: {'met' if ok else 'NOT met'}"
          + ("" if args.workers == 2 else " (the target is stated for 2 workers)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
