"""Seed-matched benchmark: every policy on every scenario with the same episodes.

:func:`run_benchmark` plays ``episodes`` episodes of each (policy, scenario) pair through
:func:`baselines.evaluation.run_episode` and aggregates their metrics with
:func:`baselines.evaluation.aggregate` (mean, std, 95 % t-interval), so the numbers mean what
they mean in ``voroflock evaluate``; :func:`write_outputs` writes ``results.json``,
``results.csv``, ``results.md``, ``bars.png`` and ``trajectories_<scenario>.png``.

Seeds
-----
Episode ``e`` of every policy is played from ``env.reset(seed=SEED_OFFSET + seed + e)``: the
same start positions and, for procedural scenarios (``random``), the same map for all policies.
Training and expert demonstrations use env seeds below ``SEED_OFFSET`` (1 000 000), the
benchmark always adds it (on every scenario, procedural or not), so a benchmark episode is never
one a learned policy was trained on.  The resolved env seeds are stored in every record.

Policies
--------
A policy spec is ``NAME[:ARG][+filter]``.  ``NAME`` is looked up in
:mod:`baselines.registry`; with ``:ARG`` the factory is called as ``factory(seed=..., arg=ARG)``
(e.g. a learned policy ``ppo:runs/ppo/model.zip`` registered later), so a new policy needs a
registration only.  ``+filter`` wraps the env in
``voroflock_env.safety.SafetyFilter(env, mode="safe")``; its interventions (vehicle-steps whose
action it changed, ``info["filter_changed"]``) are the ``interventions`` metric.
"""

from __future__ import annotations

import csv
import io
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from voroflock_env.environment import parallel_env
from voroflock_env.errors import ConfigError
from voroflock_env.io import atomic_write, write_json_atomic, write_text_atomic

from . import registry
from .evaluation import aggregate, format_mean, load_with_overrides, run_episode

__all__ = [
    "SEED_OFFSET",
    "PolicySpec",
    "FilterUnavailableError",
    "BenchmarkInterrupted",
    "parse_policy",
    "safety_filter",
    "env_seeds",
    "run_one",
    "run_benchmark",
    "write_outputs",
    "markdown_table",
]

#: Added to the user's seed: benchmark env seeds are >= SEED_OFFSET, training seeds below it.
SEED_OFFSET = 1_000_000
#: The episode index whose trajectories ``trajectories_<scenario>.png`` shows (same for all).
TRAJECTORY_EPISODE = 0
FILTER_SUFFIX = "+filter"

# (metric, axis label) of the subplots of bars.png
_BAR_METRICS = (
    ("gathered", "success rate"),
    ("steps_to_gather", "steps to gather"),
    ("collisions", "collisions / episode"),
    ("spacing_error", "spacing error"),
)


class FilterUnavailableError(ConfigError):
    """A ``+filter`` policy was asked for but ``voroflock_env.safety`` is missing."""


class BenchmarkInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_benchmark`; ``records`` holds what was finished (the
    interrupted block is marked ``"interrupted": true``).  The outputs were written."""

    def __init__(self, records):
        super().__init__("benchmark interrupted")
        self.records = records


@dataclass(frozen=True)
class PolicySpec:
    """A parsed ``NAME[:ARG][+filter]``."""

    label: str
    name: str
    arg: str | None = None
    filtered: bool = False

    def make(self, seed: int | None = None):
        """A fresh policy from the registry."""
        return registry.make_policy(self.name, seed=seed, arg=self.arg)


def parse_policy(spec: str) -> PolicySpec:
    """``"voronoi+filter"`` -> PolicySpec("voronoi+filter", "voronoi", None, True).

    Raises ConfigError for an unknown name, or an argument given to a factory without ``arg``.
    """
    label = str(spec).strip()
    body = label
    filtered = body.endswith(FILTER_SUFFIX)
    if filtered:
        body = body[: -len(FILTER_SUFFIX)]
    name, sep, arg = body.partition(":")
    name = name.strip()
    if not name:
        raise ConfigError(f"policy {label!r}: empty name; expected NAME[:ARG][+filter]")
    if name not in registry.policy_names():
        raise ConfigError(f"policy: expected one of {', '.join(registry.policy_names())} "
                          f"(optionally NAME{FILTER_SUFFIX}), got {label!r}")
    if sep:
        if not arg:
            raise ConfigError(f"policy {label!r}: empty argument after ':'")
        if not registry.takes_argument(name):
            raise ConfigError(f"policy {label!r}: {name!r} takes no argument (NAME:ARG)")
    return PolicySpec(label=label, name=name, arg=arg if sep else None, filtered=filtered)


def safety_filter():
    """The ``SafetyFilter`` class; FilterUnavailableError if ``voroflock_env.safety`` is missing."""
    try:
        from voroflock_env.safety import SafetyFilter
    except ModuleNotFoundError as exc:
        if exc.name in ("voroflock_env.safety",):
            raise FilterUnavailableError(
                "the safety filter is not available (voroflock_env.safety is missing): "
                "drop the +filter policies") from None
        raise
    return SafetyFilter


def env_seeds(seed: int, episodes: int) -> list[int]:
    """The env seeds of episodes 0..episodes-1: ``SEED_OFFSET + seed + e``."""
    return [SEED_OFFSET + int(seed) + e for e in range(int(episodes))]


def _load_scenarios(scenarios, max_steps, overrides):
    """[(label, source, Scenario)], validated; labels unique (a repeated name gets ``-2``...)."""
    out, seen = [], {}
    for spec in scenarios:
        sc = load_with_overrides(spec, overrides, max_steps)
        label = sc.name
        seen[label] = seen.get(label, 0) + 1
        if seen[label] > 1:
            label = f"{label}-{seen[label]}"
        out.append((label, str(spec), sc))
    return out


def run_one(scenario_spec, policy_spec_label, env_seed, max_steps=None, overrides=None, sample=False,
            env=None, policy=None) -> dict:
    """One benchmark episode; the per-episode work of both backends (local and Ray).

    Builds the scenario (``load_with_overrides(scenario_spec, overrides, max_steps)``), the env
    (wrapped in the safety filter for a ``+filter`` spec) and the policy (:func:`parse_policy`),
    plays ``run_episode`` from ``env_seed`` and returns ``res.metrics(env)`` plus
    ``wall_ms_per_step``.  In-memory extras: ``_start`` (the (N, 2) start positions) and, with
    ``sample``, ``_trajectory`` (positions and world view).  ``env``/``policy`` reuse an
    already-built env and policy instance (the local backend does, one per block).
    Raises KeyboardInterrupt if the episode was interrupted.
    """
    pol = parse_policy(policy_spec_label)
    if env is None:
        sc = load_with_overrides(scenario_spec, overrides, max_steps)
        env = parallel_env(sc)
        if pol.filtered:
            env = safety_filter()(env, mode="safe")
    if policy is None:
        policy = pol.make(seed=env_seed)
    stamps = []
    res = run_episode(env, policy, env_seed, on_step=lambda k, info: stamps.append(time.perf_counter()))
    if res.interrupted:
        raise KeyboardInterrupt
    m = res.metrics(env)
    gaps = np.diff(stamps)
    m["wall_ms_per_step"] = float(gaps.mean() * 1e3) if gaps.size else None
    m["_start"] = np.asarray(res.positions[0], float)
    if sample:
        view = dict(env.unwrapped.world_view())
        view.pop("positions", None)
        m["_trajectory"] = {"positions": res.arrays()["positions"], "view": view, "seed": env_seed}
    return m


def _record(pol: PolicySpec, label, source, sc, seed, requested, metrics, starts, sample, interrupted,
            failed_episodes=None):
    agg = aggregate(metrics)

    def mean(key):
        stat = agg.get(key)
        return None if not stat else stat["mean"]

    seps = [m["min_separation"] for m in metrics if m.get("min_separation") is not None]
    rec = {
        "policy": pol.label,
        "base_policy": pol.name,
        "policy_arg": pol.arg,
        "filter": pol.filtered,
        "scenario": label,
        "source": source,
        "dynamics": sc.dynamics.model,
        "vehicles": int(sc.vehicles.count),
        "max_steps": int(sc.episode.max_steps),
        "episodes": len(metrics),
        "episodes_requested": int(requested),
        "seed": int(seed),
        "seed_offset": SEED_OFFSET,
        "seeds": [m["seed"] for m in metrics],
        "success_rate": mean("gathered"),
        "collisions": int(sum(m["collisions"] for m in metrics)),
        "collisions_per_episode": mean("collisions"),
        "min_separation_min": float(min(seps)) if seps else None,
        "steps_to_gather_mean": mean("steps_to_gather"),
        "interventions": int(sum(m.get("interventions", 0) for m in metrics)),
        "interrupted": bool(interrupted),
        "failed_episodes": list(failed_episodes or []),
        "aggregate": agg,
        "episode_metrics": metrics,
        # in memory only (not in results.json): for the plots and the tests
        "_starts": starts,
        "_trajectory": sample,
    }
    return rec


def check_run_arguments(backend, episodes, seed, max_steps=None) -> None:
    """ConfigError (one line, naming the argument) for a bad backend, episode count, seed or step
    limit; shared by :func:`run_benchmark` and :func:`baselines.evaluation.evaluate`."""
    if backend not in ("local", "ray"):
        raise ConfigError(f"backend: expected 'local' or 'ray', got {backend!r}")
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
    if max_steps is not None and (isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps <= 0):
        raise ConfigError(f"max_steps: expected a positive integer, got {max_steps!r}")


def run_benchmark(scenarios, policies, episodes: int, seed: int, out=None, max_steps: int | None = None,
                  overrides: dict | None = None, progress=None, backend: str = "local",
                  address: str | None = None, num_cpus: int | None = None) -> list[dict]:
    """Play every policy on every scenario, seed-matched; one record per (policy, scenario).

    Parameters
    ----------
    scenarios : sequence of str, path or Scenario
        Built-in names or YAML paths.
    policies : sequence of str
        Policy specs ``NAME[:ARG][+filter]`` (see the module docstring).
    episodes : int
        Episodes per (policy, scenario); episode ``e`` uses env seed ``SEED_OFFSET + seed + e``.
    out : path, optional
        Output folder: :func:`write_outputs` is called after every (policy, scenario) block
        (tables only; with the ray backend as each block's last episode finishes) and at the end
        (with plots), also after Ctrl-C or an error.
    max_steps : int, optional
        Overrides ``episode.max_steps`` of every scenario.
    overrides : dict, optional
        Dotted scenario overrides (``{"controller.d": "1.2"}``), applied before ``max_steps``.
    progress : callable, optional
        Called with no argument after every finished episode.
    backend : {"local", "ray"}
        ``"ray"`` plays the episodes as Ray tasks (:mod:`baselines.ray_backend`; needs the
        ``distributed`` extra); an episode whose task fails twice is left out of the metrics and
        listed in the record's ``failed_episodes`` (``{"failed": true, "error": ..., "seed": ...}``).
    address, num_cpus : optional
        Ray cluster address (``ray.init(address=...)``), or the CPUs of a local Ray.

    Returns
    -------
    list of dict
        The records (see :func:`write_outputs` for their keys; keys starting with ``_`` hold
        in-memory extras: ``_starts``, the (N, 2) start positions of every episode, and
        ``_trajectory``, positions and world view of episode ``TRAJECTORY_EPISODE``).

    Raises
    ------
    ConfigError
        Bad scenario, policy, seed or episode count (before anything runs);
        :class:`FilterUnavailableError` if a ``+filter`` policy is asked for without
        ``voroflock_env.safety``.
    BenchmarkInterrupted
        On Ctrl-C, after writing the finished episodes.
    """
    check_run_arguments(backend, episodes, seed, max_steps)
    if isinstance(policies, str):
        policies = [p for p in policies.split(",") if p.strip()]
    specs = [parse_policy(p) for p in policies]
    if not specs:
        raise ConfigError("policies: expected at least one policy")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"policies: listed twice: {sorted({x for x in labels if labels.count(x) > 1})}")
    wrapper = safety_filter() if any(s.filtered for s in specs) else None
    loaded = _load_scenarios(scenarios, max_steps, overrides)
    if not loaded:
        raise ConfigError("scenarios: expected at least one scenario")
    seeds = env_seeds(seed, episodes)
    # one instance per policy, made before anything runs (a learned policy loads its file once,
    # and a bad path fails here); reset(env, seed) rebinds and reseeds it at every episode
    instances = {s.label: s.make(seed=seeds[0]) for s in specs}
    if backend == "ray":
        return _run_benchmark_ray(loaded, specs, seeds, seed, episodes, out, progress, address, num_cpus)

    records: list[dict] = []
    block = None  # the (policy, scenario) block in progress
    interrupted = False
    failed = True
    try:
        for label, source, sc in loaded:
            for pol in specs:
                env = parallel_env(sc)
                if pol.filtered:
                    env = wrapper(env, mode="safe")
                block = {"pol": pol, "label": label, "source": source, "sc": sc, "metrics": [], "starts": [],
                         "sample": None}
                policy = instances[pol.label]
                for e, s in enumerate(seeds):
                    m = run_one(sc, pol.label, s, sample=e == TRAJECTORY_EPISODE, env=env, policy=policy)
                    _add_episode(block, e, m)
                    if progress is not None:
                        progress()
                records.append(_record(pol, label, source, sc, seed, episodes, block["metrics"], block["starts"],
                                       block["sample"], False))
                block = None
                if out is not None:
                    write_outputs(records, out, plots=False)
        failed = False
    except KeyboardInterrupt:
        interrupted = True
        failed = False
        if block is not None:
            b = block
            records.append(_record(b["pol"], b["label"], b["source"], b["sc"], seed, episodes, b["metrics"],
                                   b["starts"], b["sample"], True))
    finally:
        if out is not None:
            if failed:  # an error is on its way up: write what we have, never mask it
                try:
                    write_outputs(records, out, plots=False)
                except Exception:  # noqa: BLE001
                    pass
            else:
                write_outputs(records, out, plots=True)
    if interrupted:
        raise BenchmarkInterrupted(records)
    return records


def _add_episode(block, e, m):
    """Put run_one's result ``m`` of episode ``e`` into the block (metrics, start, sample)."""
    block["starts"].append(m.pop("_start"))
    sample = m.pop("_trajectory", None)
    if sample is not None:
        block["sample"] = dict(sample, episode=e)
    block["metrics"].append(m)


def _run_benchmark_ray(loaded, specs, seeds, seed, episodes, out, progress, address, num_cpus):
    """The ``backend="ray"`` branch of :func:`run_benchmark`: one Ray task per episode.

    A (policy, scenario) block's record is made as soon as its last episode comes back, and with
    ``out`` the outputs (tables) are rewritten then, so a driver killed mid-sweep leaves the
    finished blocks on disk.
    """
    from .ray_backend import RayInterrupted, block_collector, run_episodes_ray

    blocks = [(label, source, sc, pol) for label, source, sc in loaded for pol in specs]
    n = len(seeds)
    jobs = [(sc, pol.label, s, None, None, e == TRAJECTORY_EPISODE)
            for _, _, sc, pol in blocks for e, s in enumerate(seeds)]  # job b * n + e: block b, episode e
    results: list = [None] * len(jobs)
    done: dict[int, dict] = {}  # block index -> record, filled as blocks finish

    def record(b, interrupted=False):
        label, source, sc, pol = blocks[b]
        block = {"metrics": [], "starts": [], "sample": None}
        failed, missing = [], False
        for e, s in enumerate(seeds):
            m = results[b * n + e]
            if m is None:
                missing = True
            elif m.get("failed"):
                failed.append(dict(m, seed=s, episode=e))
            else:
                _add_episode(block, e, dict(m))  # a copy: _add_episode pops the in-memory extras
        return _record(pol, label, source, sc, seed, episodes, block["metrics"], block["starts"], block["sample"],
                       interrupted and missing, failed)

    def finished():
        return [done[b] for b in sorted(done)]

    def on_block(b):
        done[b] = record(b)
        if out is not None:
            write_outputs(finished(), out, plots=False)

    interrupted = False
    try:
        run_episodes_ray(jobs, address=address, num_cpus=num_cpus, progress=progress,
                         on_result=block_collector(results, n, on_block))
    except RayInterrupted:
        interrupted = True
    except Exception:
        if out is not None and done:  # an error is on its way up: write the finished blocks, never mask it
            try:
                write_outputs(finished(), out, plots=False)
            except Exception:  # noqa: BLE001
                pass
        raise
    records = []
    for b in range(len(blocks)):
        if b in done:
            records.append(done[b])
        elif interrupted and any(r is not None for r in results[b * n:(b + 1) * n]):
            records.append(record(b, interrupted=True))
    if out is not None:
        write_outputs(records, out, plots=True)
    if interrupted:
        raise BenchmarkInterrupted(records)
    return records


# ------------------------------------------------------------------------------ outputs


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


def _ci(stat, digits=2, clip=None):
    if not stat or stat.get("mean") is None:
        return "-"
    lo, hi = stat["ci95"]
    if clip is not None:
        lo, hi = max(lo, clip[0]), min(hi, clip[1])
    return f"{stat['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def markdown_table(records) -> str:
    """The Markdown table of the records (95 % t-intervals in brackets)."""
    head = ("| policy | scenario | episodes | success rate [95 % CI] | collisions (total, /ep) | "
            "min separation (m, mean / worst) | steps to gather [95 % CI] | spacing error | stalls | "
            "interventions | ms/step (policy / wall) |")
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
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
        lines.append(
            f"| {r['policy']} | {r['scenario']} | {n} | {_ci(a.get('gathered'), 2, (0.0, 1.0))} | {coll} | {sep_s} | "
            f"{_ci(a.get('steps_to_gather'), 1, (0.0, math.inf))} | {format_mean(a.get('spacing_error'), 3)} | "
            f"{format_mean(a.get('stalls'), 1)} | {format_mean(a.get('interventions'), 1)} | "
            f"{format_mean(a.get('compute_ms_per_step'), 2)} / {format_mean(a.get('wall_ms_per_step'), 2)} |"
        )
    return "\n".join(lines)


def _markdown_doc(records) -> str:
    seeds = sorted({s for r in records for s in r.get("seeds", [])})
    seed_line = f"env seeds {seeds[0]}..{seeds[-1]}" if seeds else "no finished episodes"
    return (
        "# Benchmark\n\n"
        f"Seed-matched: episode e of every policy starts from env seed {SEED_OFFSET:_} + seed + e ({seed_line}). "
        "Means over episodes with 95 % t-intervals; steps to gather over the episodes that gathered; "
        "ms/step: the policy's compute time (predict) / the wall time of a whole step (policy, env, filter).\n\n"
        f"{markdown_table(records)}\n"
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
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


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
    * with ``plots``: ``bars.png`` and one ``trajectories_<scenario>.png`` per scenario.
    """
    out = Path(out)
    paths = [
        write_json_atomic(out / "results.json", [_public(r) for r in records]),
        write_text_atomic(out / "results.csv", _csv_text(records)),
        write_text_atomic(out / "results.md", _markdown_doc(records)),
    ]
    if plots and records:
        paths.append(out / "bars.png")
        _bars_png(records, out / "bars.png")
        for scen in dict.fromkeys(r["scenario"] for r in records):
            recs = [r for r in records if r["scenario"] == scen]
            if any(r.get("_trajectory") is not None for r in recs):
                p = out / f"trajectories_{_safe_name(scen)}.png"
                _trajectories_png(scen, recs, p)
                paths.append(p)
    return paths
