"""Reports: the Markdown tables and number formats of every command, the benchmark's files and plots.

One home for how a number is shown: :func:`format_mean` (``"1.23"``), :func:`format_ci`
(``"1.23 [1.01, 1.45]"``, a 95 % interval) and :func:`markdown_table`; the tables of
``voroflock evaluate`` (:func:`evaluate_table`), ``benchmark`` (:func:`benchmark_table`) and
``gap`` (:func:`gap_table`) are built from them.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from voroflock_env.io import atomic_write, deferred_signals, safe_component, write_json_atomic, write_text_atomic

from ..seeds import BENCHMARK_OFFSET

__all__ = ["format_mean", "format_ci", "markdown_table", "evaluate_table", "benchmark_table", "car_benchmark_table",
           "gap_table", "write_outputs"]

# (metric, axis label) of the subplots of bars.png
_BAR_METRICS = (
    ("gathered", "success rate"),
    ("steps_to_gather", "steps to gather"),
    ("collisions", "collisions / episode"),
    ("spacing_error", "spacing error"),
)


# ------------------------------------------------------------------------------ formats


def format_mean(stat, digits: int = 2) -> str:
    """``"1.23"`` from an :func:`~baselines.evaluation.stats.aggregate` entry, ``"-"`` when undefined."""
    if not stat or stat.get("mean") is None:
        return "-"
    return f"{stat['mean']:.{digits}f}"


def format_ci(stat, digits: int = 2, clip=None) -> str:
    """``"mean [lo, hi]"`` (the 95 % interval, clipped to ``clip = (lo, hi)`` if given), ``"-"``
    when undefined."""
    if not stat or stat.get("mean") is None:
        return "-"
    lo, hi = stat["ci95"]
    if clip is not None:
        lo, hi = max(lo, clip[0]), min(hi, clip[1])
    return f"{stat['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def markdown_table(head, rows) -> str:
    """A Markdown table: ``head`` the column titles, ``rows`` lists of cell strings."""
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ tables


def evaluate_table(report) -> str:
    """The table of a :func:`~baselines.evaluation.evaluate.evaluate` report (one row per scenario)."""
    head = ("scenario", "policy", "episodes", "success rate", "steps to gather", "collisions", "min separation (m)",
            "spacing error", "stalls")
    rows = []
    for name, s in report["scenarios"].items():
        a = s["aggregate"]
        rows.append((name, report["policy"], len(s["episodes"]), format_ci(a.get("gathered")),
                     format_ci(a.get("steps_to_gather"), 1), format_ci(a.get("collisions"), 1),
                     format_ci(a.get("min_separation"), 3), format_ci(a.get("spacing_error"), 3),
                     format_ci(a.get("stalls"), 1)))
    return markdown_table(head, rows)


def benchmark_table(records) -> str:
    """The Markdown table of the benchmark records (95 % t-intervals in brackets)."""
    head = ("policy", "scenario", "episodes", "success rate [95 % CI]", "collisions (total, /ep)",
            "min separation (m, mean / worst)", "steps to gather [95 % CI]", "spacing error", "stalls",
            "interventions", "ms/step (policy / wall)")
    rows = []
    for r in records:
        a = r.get("aggregate", {})
        n = f"{r['episodes']}" + (" (interrupted)" if r.get("interrupted") else "")
        if r.get("failed_episodes"):
            n += f" ({len(r['failed_episodes'])} failed)"
        col = a.get("collisions")
        coll = f"{r['collisions']} ({col['mean']:.1f})" if col and col.get("mean") is not None else f"{r['collisions']}"
        sep = a.get("min_separation")
        sep_s = (f"{sep['mean']:.3f} / {r['min_separation_min']:.3f}"
                 if sep and sep.get("mean") is not None and r.get("min_separation_min") is not None else "-")
        rows.append((r["policy"], r["scenario"], n, format_ci(a.get("gathered"), 2, (0.0, 1.0)), coll, sep_s,
                     format_ci(a.get("steps_to_gather"), 1, (0.0, math.inf)), format_mean(a.get("spacing_error"), 3),
                     format_mean(a.get("stalls"), 1), format_mean(a.get("interventions"), 1),
                     f"{format_mean(a.get('compute_ms_per_step'), 2)} / {format_mean(a.get('wall_ms_per_step'), 2)}"))
    return markdown_table(head, rows)


def car_benchmark_table(records) -> str:
    """The car columns of the benchmark records with car dynamics (95 % t-intervals in brackets)."""
    head = ("policy", "scenario", "episodes", "success rate [95 % CI]", "crashes", "car contacts",
            "steps to gather [95 % CI]", "f increases (/ep)", "car-steps braked", "car-steps standing",
            "car-steps flowing", "car-steps outside W_i", "car-steps shielded", "ms/step (policy / wall)")
    rows = []
    for r in records:
        if r.get("dynamics") != "car":
            continue
        a = r.get("aggregate", {})
        n = f"{r['episodes']}" + (" (interrupted)" if r.get("interrupted") else "")
        rows.append((r["policy"], r["scenario"], n, format_ci(a.get("gathered"), 2, (0.0, 1.0)),
                     format_mean(a.get("crashes"), 1), format_mean(a.get("car_contacts"), 1),
                     format_ci(a.get("steps_to_gather"), 1, (0.0, math.inf)), format_mean(a.get("nav_increases"), 1),
                     format_mean(a.get("braked_fraction"), 3), format_mean(a.get("stood_fraction"), 3),
                     format_mean(a.get("flowed_fraction"), 3), format_mean(a.get("left_safe_set_fraction"), 4),
                     format_mean(a.get("shielded_fraction"), 4),
                     f"{format_mean(a.get('compute_ms_per_step'), 1)} / {format_mean(a.get('wall_ms_per_step'), 1)}"))
    return markdown_table(head, rows)


def gap_table(records) -> str:
    """The table of :func:`~baselines.evaluation.gap_report.gap_report` records."""
    head = ("scenario", "dynamics", "episodes", "success rate", "collisions / crashes", "car contacts",
            "min separation (m)", "min clearance (m)", "steps to gather", "f increases", "car-steps braked",
            "car-steps outside W_i", "max excursion (m)")
    rows = []
    for r in records:
        a = r["aggregate"]
        car = r["dynamics"] == "car"

        def cell(key, digits=3, cars_only=False):
            return "-" if cars_only and not car else format_mean(a.get(key), digits)

        rows.append((r["scenario"], r["dynamics"], r["episodes"], cell("gathered", 2),
                     cell("crashes" if car else "collisions", 1), cell("car_contacts", 1, True),
                     cell("min_separation"), cell("min_clearance"), cell("steps_to_gather", 1),
                     cell("nav_increases", 1), cell("braked_fraction", 3, True),
                     cell("left_safe_set_fraction", 4, True), cell("max_excursion", 4, True)))
    return markdown_table(head, rows)


# ------------------------------------------------------------------------------ benchmark files


def _public(record: dict) -> dict:
    return {k: v for k, v in record.items() if not k.startswith("_")}


def _metric_names(records) -> list[str]:
    names: list[str] = []
    for r in records:
        for k in r.get("aggregate", {}):
            if k not in names:
                names.append(k)
    return names


_CSV_HEAD = ("policy", "scenario", "episodes", "episodes_requested", "interrupted", "filter", "seed", "seed_offset",
             "max_steps", "success_rate", "collisions", "collisions_per_episode", "min_separation_min",
             "steps_to_gather_mean", "interventions")


def _csv_text(records) -> str:
    metrics = _metric_names(records)
    cols = list(_CSV_HEAD)
    for m in metrics:
        cols += [f"{m}_mean", f"{m}_ci95_lo", f"{m}_ci95_hi", f"{m}_n"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in records:
        row = ["" if r.get(c) is None else r.get(c) for c in _CSV_HEAD]
        for m in metrics:
            stat = r.get("aggregate", {}).get(m)
            if not stat or stat.get("mean") is None:
                row += ["", "", "", 0 if stat else ""]
            else:
                row += [stat["mean"], stat["ci95"][0], stat["ci95"][1], stat["n"]]
        w.writerow(row)
    return buf.getvalue()


def _markdown_doc(records) -> str:
    seeds = sorted({s for r in records for s in r.get("seeds", [])})
    seed_line = f"env seeds {seeds[0]}..{seeds[-1]}" if seeds else "no finished episodes"
    return (
        "# Benchmark\n\n"
        f"Seed-matched: episode e of every policy starts from env seed {BENCHMARK_OFFSET:_} + seed + e ({seed_line}). "
        "Means over episodes with 95 % t-intervals; steps to gather over the episodes that gathered; "
        "ms/step: the policy's compute time (predict) / the wall time of a whole step (policy, env, filter).\n\n"
        f"{benchmark_table(records)}\n"
        + (f"\n## Cars\n\nCrashes: obstacle contacts (a car that touches one is frozen); braked: no manoeuvre "
           f"fitted W_i and the period; standing: no move planned (braked, a stalled step, or no reachable "
           f"point); flowing: car-steps whose plan ended the period moving (dynamics.motion: flow); outside W_i: "
           f"car-steps whose physics trajectory left the W_i it was given; shielded: car-steps the tracker's "
           f"safety shield stopped short, its stopping arc leaving W_i.\n\n"
           f"{car_benchmark_table(records)}\n" if any(r.get("dynamics") == "car" for r in records) else "")
    )


def _savefig(fig, path):
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))
    finally:
        fig.clear()


def _bars_png(records, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scen = list(dict.fromkeys(r["scenario"] for r in records))
    pols = list(dict.fromkeys(r["policy"] for r in records))
    by = {(r["policy"], r["scenario"]): r for r in records}
    fig = Figure(figsize=(max(8.0, 2.2 * len(scen) * max(1, len(pols)) / 2 + 4), 7.5), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    width = 0.8 / max(1, len(pols))
    x = np.arange(len(scen))
    for k, (metric, title) in enumerate(_BAR_METRICS):
        ax = fig.add_subplot(2, 2, k + 1)
        for j, p in enumerate(pols):
            means, lo, hi = [], [], []
            for s in scen:
                stat = by.get((p, s), {}).get("aggregate", {}).get(metric)
                if not stat or stat.get("mean") is None:
                    means.append(np.nan), lo.append(0.0), hi.append(0.0)
                    continue
                means.append(stat["mean"])
                # every plotted metric is >= 0: the interval is drawn clipped at 0
                lo.append(min(max(stat["mean"] - stat["ci95"][0], 0.0), max(stat["mean"], 0.0)))
                hi.append(max(stat["ci95"][1] - stat["mean"], 0.0))
            ax.bar(x + (j - (len(pols) - 1) / 2) * width, means, width, yerr=[lo, hi], capsize=3, label=p,
                   color=f"C{j % 10}")
        if not any(by.get((p, s), {}).get("aggregate", {}).get(metric, {}).get("mean") is not None
                   for p in pols for s in scen):
            ax.text(0.5, 0.5, "no data" + (" (no episode gathered)" if metric == "steps_to_gather" else ""),
                    transform=ax.transAxes, ha="center", va="center", color="0.4")
            ax.set_yticks([])
        ax.set_xticks(x)
        ax.set_xticklabels(scen, rotation=20 if len(scen) > 3 else 0)
        ax.set_xlim(-0.5, len(scen) - 0.5)
        ax.set_title(title)
        if metric == "gathered":
            ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    fig.axes[0].legend(fontsize=8, loc="best")
    fig.suptitle("Benchmark: means with 95 % intervals")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    _savefig(fig, path)


def _safe_name(name: str) -> str:
    """A scenario label as one safe file-name part (:func:`voroflock_env.io.safe_component`)."""
    return safe_component(name)


def _trajectories_png(scenario, records, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    from voroflock_env.render import _draw_map  # the map drawing of save_snapshots

    recs = [r for r in records if r.get("_trajectory") is not None]
    xmin, ymin, xmax, ymax = (float(v) for v in recs[0]["_trajectory"]["view"]["bounds"])
    aspect = min(max((ymax - ymin) / max(xmax - xmin, 1e-9), 0.3), 2.0)
    fig = Figure(figsize=(4.6 * len(recs), 4.6 * aspect + 1.0), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    for k, r in enumerate(recs):
        sample = r["_trajectory"]
        traj = np.asarray(sample["positions"], float)
        ax = fig.add_subplot(1, len(recs), k + 1)
        _draw_map(ax, sample["view"])
        ax.add_collection(LineCollection(list(np.swapaxes(traj, 0, 1)), colors="tab:blue", linewidths=0.7,
                                         alpha=0.7, zorder=2), autolim=False)
        ax.scatter(traj[0, :, 0], traj[0, :, 1], s=10, color="tab:green", zorder=3, label="start")
        ax.scatter(traj[-1, :, 0], traj[-1, :, 1], s=10, color="tab:red", zorder=3, label="end")
        m = r["episode_metrics"][sample["episode"]]
        got = f"gathered at {m['steps_to_gather']}" if m["gathered"] else f"not gathered in {m['steps']}"
        ax.set_title(f"{r['policy']}\n{got}, {m['collisions']} collisions", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        if k == 0:
            ax.legend(loc="lower right", fontsize=7)
    seed = recs[0]["_trajectory"]["seed"]
    fig.suptitle(f"{scenario}: episode {recs[0]['_trajectory']['episode']} (env seed {seed})")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.45 / (4.6 * aspect + 1.0)))
    _savefig(fig, path)


def write_outputs(records, out, plots: bool = True) -> list[Path]:
    """Write the benchmark outputs into folder ``out`` (atomically); returns the paths.

    * ``results.json``: the list of records.  Each holds ``policy`` (the spec), ``base_policy``,
      ``policy_arg``, ``filter``, ``scenario``, ``source``, ``dynamics``, ``vehicles``,
      ``max_steps``, ``episodes`` (finished), ``episodes_requested``, ``seed`` (the user's),
      ``seed_offset``, ``seeds`` (the env seed of every finished episode), ``success_rate``,
      ``collisions`` (total), ``collisions_per_episode``, ``min_separation_min`` (worst
      episode), ``steps_to_gather_mean``, ``interventions`` (total), ``interrupted``,
      ``aggregate`` (metric -> ``mean``, ``std``, ``ci95`` [lo, hi], ``n``) and
      ``episode_metrics`` (per-episode metrics, each with its ``seed``).
    * ``results.csv``: one row per record, the scalar fields above and, per metric,
      ``<metric>_mean``, ``<metric>_ci95_lo``, ``<metric>_ci95_hi``, ``<metric>_n``.
    * ``results.md``: :func:`markdown_table` with a short header.
    * with ``plots``: ``bars.png`` and one ``trajectories_<scenario>.png`` per scenario (the
      label as a safe file-name part, :func:`voroflock_env.io.safe_component`).
    """
    out = Path(out)
    # the tables are small and what matters: a Ctrl-C/SIGTERM meanwhile waits until they are
    # complete; the plots after them may be abandoned (no temporary file is left)
    with deferred_signals():
        paths = [
            write_json_atomic(out / "results.json", [_public(r) for r in records]),
            write_text_atomic(out / "results.csv", _csv_text(records)),
            write_text_atomic(out / "results.md", _markdown_doc(records)),
        ]
    if plots and records:
        paths.append(out / "bars.png")
        _bars_png(records, out / "bars.png")
        used: set = set()
        for scen in dict.fromkeys(r["scenario"] for r in records):
            recs = [r for r in records if r["scenario"] == scen]
            if any(r.get("_trajectory") is not None for r in recs):
                # labels are unique, their safe names may not be: "a/b" and "a_b" -> "a_b", "a_b-2"
                stem, k = _safe_name(scen), 1
                name = stem
                while name in used:
                    k += 1
                    name = f"{stem}-{k}"
                used.add(name)
                p = out / f"trajectories_{name}.png"
                _trajectories_png(scen, recs, p)
                paths.append(p)
    return paths
