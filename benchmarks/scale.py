"""The scale benchmark: a per-agent safety table over the ``scale`` family (GCBF+'s columns).

For every cell (N vehicles, O obstacles, policy) of :mod:`voroflock_env.scenario.scale`'s family
it runs ``voroflock benchmark --scenarios scale-N-O --policies P --episodes E`` in a fresh
process (so that its peak RSS is the cell's own: ``os.wait4``), seed-matched like every
benchmark (episode e starts from env seed 1,000,000 + e for every policy), and prints one row:

* safety rate: the share of vehicles with no collision event in the episode (mean over episodes);
* reach rate: the share of vehicles within the goal radius at the end;
* success rate: the share of vehicles that are both (GCBF+'s per-agent success);
* gathered: the share of episodes in which every vehicle was in the goal region at once;
* steps to gather: median over the episodes that gathered, and the 2.5-97.5 % range of them;
* ms per step: the wall time of a whole step (policy, env, filter) per episode, median;
* peak RSS of the cell's process (MiB).

Cells are written to ``OUT/cells/N-O-POLICY/`` (the benchmark's own outputs) and the table to
``OUT/scale.json`` and ``OUT/scale.md`` (atomically, after every cell); a re-run skips the cells
whose results are there (``--fresh`` redoes them), so a run cut short loses only the cell it was in.

Usage::

    python benchmarks/scale.py [--counts 16 64 256 1024 4096] [--obstacles 0 32 128]
        [--policies voronoi:progress voronoi:paper ppo+filter greedy+filter] [--episodes 5]
        [--out runs/scale] [--cars] [--fresh] [--quick]

``--cars`` runs the car variants (``car-scale-N-O``, the ``voronoi:car-queue`` preset by
default). ``--quick``: N = 16, no obstacles, one episode of the progress preset (the smoke test).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from voroflock_env.io import write_json_atomic, write_text_atomic  # noqa: E402
from voroflock_env.scenario.scale import SCALE_COUNTS, SCALE_OBSTACLES, scale_name  # noqa: E402

POLICIES = ("voronoi:progress", "voronoi:paper", "ppo+filter", "greedy+filter")
CAR_POLICIES = ("voronoi:car-queue",)


def _cell_dir(out: Path, scenario: str, policy: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in policy)
    return out / "cells" / f"{scenario}-{safe}"


def run_cell(scenario: str, policy: str, episodes: int, out: Path, steps: int | None) -> dict:
    """Run one cell in a child process; its record (results.json) and peak RSS (MiB)."""
    cell = _cell_dir(out, scenario, policy)
    cmd = [sys.executable, "-m", "baselines.cli", "benchmark", "--scenarios", scenario, "--policies", policy,
           "--episodes", str(episodes), "--out", str(cell), "--quiet"]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    cell.mkdir(parents=True, exist_ok=True)
    with open(cell / "benchmark.log", "w") as log:  # the child's own table and messages
        proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"}, stdout=log,
                                stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"scale: {scenario} {policy}: voroflock benchmark exited with status {code} "
                         f"(see {cell / 'benchmark.log'})")
    records = json.loads((cell / "results.json").read_text())
    rec = records[0]
    rec["_peak_rss_mib"] = usage.ru_maxrss / 1024.0  # kilobytes on Linux
    return rec


def row(rec: dict) -> dict:
    """The table's numbers of one benchmark record."""
    eps = rec["episode_metrics"]

    def mean(key):
        vals = [m[key] for m in eps if m.get(key) is not None]
        return statistics.fmean(vals) if vals else None

    steps = sorted(m["steps_to_gather"] for m in eps if m.get("steps_to_gather") is not None)
    wall = [m["wall_ms_per_step"] for m in eps if m.get("wall_ms_per_step") is not None]

    def quantile(q):
        if not steps:
            return None
        k = q * (len(steps) - 1)
        lo, hi = int(k), min(int(k) + 1, len(steps) - 1)
        return steps[lo] + (steps[hi] - steps[lo]) * (k - lo)

    return {
        "scenario": rec["scenario"], "policy": rec["policy"], "vehicles": rec["vehicles"],
        "episodes": rec["episodes"], "safety": mean("safe_fraction"), "reach": mean("reach_fraction"),
        "success": mean("success_fraction"), "gathered": rec["success_rate"],
        "collisions": rec["collisions"],
        "steps_median": statistics.median(steps) if steps else None,
        "steps_range": [quantile(0.025), quantile(0.975)] if steps else None,
        "ms_per_step": statistics.median(wall) if wall else None,
        "peak_rss_mib": rec.get("_peak_rss_mib"),
    }


def _fmt(v, spec=".2f"):
    return "–" if v is None else format(v, spec)


def table(rows: list[dict]) -> str:
    lines = ["| scenario | policy | episodes | safety rate | reach rate | success rate | gathered | "
             "collisions | steps to gather (median [2.5, 97.5 %]) | ms / step | peak RSS (MiB) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rng = r["steps_range"]
        steps = "–" if r["steps_median"] is None else (
            f"{r['steps_median']:.0f} [{rng[0]:.0f}, {rng[1]:.0f}]")
        lines.append(f"| {r['scenario']} | `{r['policy']}` | {r['episodes']} | {_fmt(r['safety'], '.3f')} | "
                     f"{_fmt(r['reach'], '.3f')} | {_fmt(r['success'], '.3f')} | {_fmt(r['gathered'])} | "
                     f"{r['collisions']} | {steps} | {_fmt(r['ms_per_step'], '.1f')} | {_fmt(r['peak_rss_mib'], '.0f')} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--counts", type=int, nargs="+", default=list(SCALE_COUNTS))
    ap.add_argument("--obstacles", type=int, nargs="+", default=list(SCALE_OBSTACLES))
    ap.add_argument("--policies", nargs="+", default=None)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--steps", type=int, default=None, help="step limit per episode (default: the scenario's)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "scale")
    ap.add_argument("--cars", action="store_true", help="the car variants car-scale-N-O")
    ap.add_argument("--fresh", action="store_true", help="redo cells whose results exist")
    ap.add_argument("--quick", action="store_true", help="smoke test: N = 16, no obstacles, 1 episode")
    args = ap.parse_args(argv)
    if args.quick:
        args.counts, args.obstacles, args.episodes = [16], [0], 1
        args.policies = args.policies or ["voronoi:progress"]
    policies = args.policies or list(CAR_POLICIES if args.cars else POLICIES)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    table_path = out / "scale.json"
    done = {} if args.fresh or not table_path.exists() else {
        (r["scenario"], r["policy"]): r for r in json.loads(table_path.read_text())}
    rows = []
    for n in args.counts:
        for o in args.obstacles:
            scenario = ("car-" if args.cars else "") + scale_name(n, o)
            for policy in policies:
                if (scenario, policy) in done and done[(scenario, policy)]["episodes"] >= args.episodes:
                    rows.append(done[(scenario, policy)])
                    continue
                rows.append(row(run_cell(scenario, policy, args.episodes, out, args.steps)))
                write_json_atomic(table_path, rows)
                write_text_atomic(out / "scale.md", table(rows))
                print(table([rows[-1]]).splitlines()[-1], flush=True)
    write_json_atomic(table_path, rows)
    write_text_atomic(out / "scale.md", table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
