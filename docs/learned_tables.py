"""Print the learned-vs-analytic table (docs/results/learned.md) from a benchmark's ``results.json``.

    python docs/learned_tables.py runs/results/learned/fixed/results.json ... \
        [--learned ppo+filter] [--analytic voronoi:paper,voronoi:progress] [--steps-ratio 0.6] [--bounds]

One row per scenario (in the order they first appear; several files are concatenated, a later
file's record replacing an earlier one of the same policy and scenario): for each policy,
success rate / mean steps to gather [95 % interval] / collisions per episode; then whether the
learned policy meets issue 16's targets on that row: success at least the best analytic row's,
zero collisions, and mean steps at most ``--steps-ratio`` times the reference analytic
policy's (the first of ``--analytic``).

``--bounds`` adds the speed limit's lower bound on the steps to gather
(:func:`voroflock_env.metrics.steps_lower_bound` of each episode's start, the env reset with the
record's seeds): its mean over the episodes the learned policy gathered in, and its ratio to the
reference's steps.  Where that ratio exceeds ``--steps-ratio`` the steps target is out of reach
for any policy, and the verdict says so.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _cell(rec) -> str:
    agg = rec["aggregate"]["steps_to_gather"]
    steps = "–" if agg.get("mean") is None else (
        f"{agg['mean']:.0f}" + ("" if agg.get("ci95") is None or agg["n"] < 2 else
                               f" [{agg['ci95'][0]:.0f}, {agg['ci95'][1]:.0f}]"))
    coll = rec["collisions_per_episode"]
    return f"{rec['success_rate']:.2f} / {steps} / " + (f"{coll:,.0f}" if coll >= 100 else f"{coll:.3g}")


def episode_bounds(rec) -> list[int]:
    """The speed-limit bound of each of ``rec``'s episodes (the env reset with its seeds)."""
    from voroflock_env import parallel_env
    from voroflock_env.metrics import steps_lower_bound

    env = parallel_env(rec["source"])
    out = []
    for seed in rec["seeds"]:
        env.reset(seed=int(seed))
        base = env.unwrapped
        out.append(steps_lower_bound(base.positions, base.goal, base.scenario.episode.goal_radius,
                                     base.controller_params.u_max))
    env.close()
    return out


def _gathered_bound(rec) -> float | None:
    ok = [b for b, m in zip(episode_bounds(rec), rec["episode_metrics"]) if m.get("gathered")]
    return sum(ok) / len(ok) if ok else None


def table(records, learned: str, analytic: list[str], steps_ratio: float, bounds: bool = False) -> str:
    by = {(r["policy"], r["scenario"]): r for r in records}
    scenarios = list(dict.fromkeys(r["scenario"] for r in records))
    policies = [p for p in analytic + [learned.removesuffix("+filter"), learned]
                if any((p, s) in by for s in scenarios)]
    policies = list(dict.fromkeys(policies))
    head = ("| scenario | " + " | ".join(f"`{p}`" for p in policies)
            + (" | speed-limit bound (steps, × ref) |" if bounds else " |") + f" `{learned}` meets the targets? |")
    lines = [head, "|" + "---|" * (len(policies) + 2 + int(bounds))]
    for s in scenarios:
        cells = [_cell(by[(p, s)]) if (p, s) in by else "" for p in policies]
        verdict = ""
        bound_cell = ""
        if (learned, s) in by:
            lr = by[(learned, s)]
            best = max((by[(p, s)]["success_rate"] for p in analytic if (p, s) in by), default=0.0)
            ref = by.get((analytic[0], s))
            ok_success = lr["success_rate"] >= best - 1e-9
            ok_coll = lr["collisions"] == 0
            lr_steps = lr["steps_to_gather_mean"]
            ref_steps = None if ref is None else ref["steps_to_gather_mean"]
            if lr_steps is None or ref_steps is None:
                ratio = "–"
                ok_steps = False
            else:
                ratio = f"{lr_steps / ref_steps:.2f}×"
                ok_steps = lr_steps <= steps_ratio * ref_steps
            out_of_reach = ""
            if bounds:
                bound = _gathered_bound(lr)
                if bound is not None and ref_steps is not None:
                    bound_cell = f"{bound:.0f} ({bound / ref_steps:.2f}×)"
                    if not ok_steps and bound > steps_ratio * ref_steps:
                        out_of_reach = f" (out of reach: the bound is {bound / ref_steps:.2f}×)"
                elif bound is not None:
                    bound_cell = f"{bound:.0f}"
            verdict = ("success " + ("yes" if ok_success else f"no (best {best:.2f})") + ", collisions "
                       + ("0" if ok_coll else "no") + f", steps {ratio} " + ("yes" if ok_steps else "no")
                       + out_of_reach)
        lines.append(f"| {s} | " + " | ".join(cells) + (f" | {bound_cell}" if bounds else "") + f" | {verdict} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+",
                    help="results.json files (records concatenated; a later file's record replaces an earlier "
                         "one of the same policy and scenario)")
    ap.add_argument("--learned", default="ppo+filter")
    ap.add_argument("--analytic", default="voronoi:paper,voronoi:progress",
                    help="comma-separated; the first is the steps reference")
    ap.add_argument("--steps-ratio", type=float, default=0.6)
    ap.add_argument("--bounds", action="store_true",
                    help="add the speed-limit lower bound on the steps (resets the env with each record's seeds)")
    args = ap.parse_args(argv)
    records = []
    for path in args.results:
        p = Path(path)
        if not p.is_file():
            print(f"learned_tables: {p}: no such file", file=sys.stderr)
            return 2
        records.extend(json.loads(p.read_text()))
    try:
        print(table(records, args.learned, [a for a in args.analytic.split(",") if a], args.steps_ratio,
                    bounds=args.bounds))
        sys.stdout.flush()
    except BrokenPipeError:  # `| head`: the reader has gone, nothing left to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())
