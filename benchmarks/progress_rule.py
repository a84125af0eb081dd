"""The progress rule against the paper's problem (3): success, steps, stalls, collisions, f rises,
and where the flock's steps shrink.

Runs the policies ``voronoi:paper`` (the paper's rule) and ``voronoi:progress`` (``ControllerParams.progress
= "descent"`` with ``step_gain`` = ``voroflock_env.voronoi.PROGRESS_STEP_GAIN``; or any registry names given with
``--policies``) through the evaluation loop, same env seeds, on the fixed stars map of
``benchmarks/stall_diagnosis.py`` (r = 0.1 and 0.25), the ``stars`` family (built-in procedural
template: spiky stars, a new map per seed), ``forest``, ``random`` and ``paper-fig3``, and prints
per map and policy: success (gathered within max_steps), mean steps to gather (over the seeds
every policy gathered), stalls (vehicle-steps with a move below 1e-3 u_max outside the goal
region), collisions, ``nav_increases`` (vehicle-steps where f rose), the spacing error while
travelling, the final mean nearest-neighbour distance, and the step limiter: over the
vehicle-steps outside the goal region, the median step / u_max and the share whose step was cut
by u_max (saturated), by the centroid's distance (the coverage law: the target was nearer than
u_max and the fast path took it), by W_i or the descent constraint (the solver's point), or
replaced by the progress rule.

Usage: ``python benchmarks/progress_rule.py [--seeds 3] [--random-seeds 30] [--jobs 2]
[--policies voronoi:paper,voronoi:progress] [--maps stars-r0.1,stars-r0.25,stars,forest,random,paper-fig3]
[--steps N] [--json out.json]``; the defaults take about 8 minutes on 2 cores, ``--steps 5
--random-seeds 1 --seeds 1`` is a smoke test.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from baselines.evaluation.episode import load_with_overrides, run_episode  # noqa: E402
from baselines.policies.registry import make_policy  # noqa: E402
from voroflock_env.environment import parallel_env  # noqa: E402
from voroflock_env.scenario import parse_scenario  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stall_diagnosis import star_scenario  # noqa: E402


def _scenario(map_name: str, steps):
    if map_name.startswith("stars-r"):
        return parse_scenario(star_scenario(float(map_name[7:]), steps or 1100))
    return load_with_overrides(map_name, None, steps)


LIMITERS = ("saturated", "centroid", "constrained", "progress_rule")


def episode(job):
    map_name, rule, seed, steps = job
    env = parallel_env(_scenario(map_name, steps))
    policy = make_policy(rule)
    base = env.unwrapped
    goal_radius = base.scenario.episode.goal_radius
    limiter = dict.fromkeys(LIMITERS, 0)
    step_fractions = []

    def on_step(k, infos):
        out = policy.last_step
        u_max = base.controller_params.u_max
        travelling = out.f_before > goal_radius
        step = np.linalg.norm(out.steps, axis=1)[travelling]
        step_fractions.extend((step / u_max).tolist())
        saturated = step >= (1 - 1e-6) * u_max
        fast = out.fast_path[travelling]
        replaced = out.progress_rule[travelling]
        limiter["progress_rule"] += int(replaced.sum())
        limiter["saturated"] += int((saturated & ~replaced).sum())
        limiter["centroid"] += int((fast & ~saturated).sum())
        limiter["constrained"] += int((~fast & ~saturated & ~replaced).sum())

    res = run_episode(env, policy, seed, on_step=on_step)
    m = res.metrics(env)
    final = res.arrays()["positions"][-1]
    dist = np.linalg.norm(final[:, None] - final[None], axis=2) + np.eye(len(final)) * 1e9
    return {"map": map_name, "rule": rule, "seed": seed, "gathered": m["gathered"],
            "steps_to_gather": m["steps_to_gather"], "steps": m["steps"], "stalls": m["stalls"],
            "collisions": m["collisions"], "nav_increases": m["nav_increases"],
            "spacing_error": m["spacing_error"], "final_nn": float(dist.min(axis=1).mean()),
            "min_separation": m["min_separation"], "ms_per_step": m["compute_ms_per_step"],
            "step_median": float(np.median(step_fractions)) if step_fractions else None,
            "limiter": limiter}


def summarise(rows, rules):
    maps = list(dict.fromkeys(r["map"] for r in rows))
    print(f"{'map':<12}{'policy':<18}{'eps':>4}{'success':>8}{'steps*':>8}{'stalls':>8}{'coll':>6}"
          f"{'f rises':>8}{'spacing':>8}{'final nn':>9}{'ms/step':>8}{'step/u':>7}  limiter: sat/centroid/cut/rule")
    out = []
    for mp in maps:
        by = {ru: sorted((r for r in rows if r["map"] == mp and r["rule"] == ru), key=lambda r: r["seed"])
              for ru in rules}
        both = set.intersection(*[{r["seed"] for r in by[ru] if r["gathered"]} for ru in rules])
        for ru in rules:
            rs = by[ru]
            if not rs:
                continue
            st = [r["steps_to_gather"] for r in rs if r["seed"] in both]
            sp = [r["spacing_error"] for r in rs if r["spacing_error"] is not None]
            row = {"map": mp, "rule": ru, "episodes": len(rs),
                   "success": float(np.mean([r["gathered"] for r in rs])),
                   "steps_to_gather_common": float(np.mean(st)) if st else None,
                   "stalls": int(sum(r["stalls"] for r in rs)),
                   "collisions": int(sum(r["collisions"] for r in rs)),
                   "nav_increases": int(sum(r["nav_increases"] for r in rs)),
                   "spacing_error": float(np.median(sp)) if sp else None,
                   "final_nn": float(np.mean([r["final_nn"] for r in rs])),
                   "ms_per_step": float(np.mean([r["ms_per_step"] for r in rs]))}
            lim = {k: sum(r["limiter"][k] for r in rs) for k in LIMITERS}
            total = max(sum(lim.values()), 1)
            row["limiter_share"] = {k: v / total for k, v in lim.items()}
            med = [r["step_median"] for r in rs if r["step_median"] is not None]
            row["step_median"] = float(np.median(med)) if med else None
            out.append(row)
            fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
            share = "/".join(f"{row['limiter_share'][k]:.2f}" for k in LIMITERS)
            print(f"{mp:<12}{ru:<18}{len(rs):>4}{row['success']:>8.2f}{fmt(row['steps_to_gather_common'], '.0f'):>8}"
                  f"{row['stalls']:>8}{row['collisions']:>6}{row['nav_increases']:>8}"
                  f"{fmt(row['spacing_error'], '.3f'):>8}{row['final_nn']:>9.3f}{row['ms_per_step']:>8.1f}"
                  f"{fmt(row['step_median'], '.2f'):>7}  {share}")
    print("steps*: mean steps to gather over the seeds every policy gathered; step/u: median step / u_max "
          "outside the goal region; limiter: shares of those vehicle-steps")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="env seeds 0..S-1 on forest and the stars maps")
    ap.add_argument("--random-seeds", type=int, default=30, help="env seeds 0..S-1 on random")
    ap.add_argument("--policies", default="voronoi:paper,voronoi:progress")
    ap.add_argument("--maps", default="stars-r0.1,stars-r0.25,stars,forest,random,paper-fig3")
    ap.add_argument("--steps", type=int, default=None, help="override every map's step limit")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rules = args.policies.split(",")
    jobs = []
    for mp in args.maps.split(","):
        n = args.random_seeds if mp == "random" else (1 if mp == "paper-fig3" else args.seeds)
        jobs += [(mp, ru, s, args.steps) for s in range(n) for ru in rules]
    with ProcessPoolExecutor(args.jobs) as ex:
        rows = list(ex.map(episode, jobs))
    table = summarise(rows, rules)
    if args.json:
        Path(args.json).write_text(json.dumps({"episodes": rows, "table": table}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
