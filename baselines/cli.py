"""The ``voroflock`` command line: run, evaluate, gap, benchmark, demos, train, scenarios, policies, check.

User errors (a bad scenario file, a bad flag) exit with status 2 and one readable line, never
a traceback.  Outputs are written atomically; a run interrupted with Ctrl-C keeps a valid
``trajectory.npz`` and ``metrics.json`` of the steps done (and exits with status 130).

Signals: SIGTERM ends a command like Ctrl-C (what was finished is written) with exit status
143 (128 + 15; Ctrl-C: 130 = 128 + 2).  The small outputs that matter (``scenario.yaml``,
``trajectory.npz``, ``metrics.json``, ``results.json``/``.csv``/``.md``, ``gap_report.*``,
demos) are written with SIGINT/SIGTERM deferred (:func:`voroflock_env.io.deferred_signals`):
a second Ctrl-C while they are written takes effect once they are complete.  Figures
(``snapshots.png``, ``animation.gif``, benchmark plots) come after and may be abandoned: an
interrupted figure leaves the previous complete file (if any) and no temporary file.

Output paths: the default folder of ``run`` is ``runs/<scenario>-<policy>-seed<S>`` with the
scenario name and policy spec made into one safe path component
(:func:`voroflock_env.io.safe_component`); an ``--out`` given by the user is used as given.

The top floor of the house: it parses, dispatches and prints, over the library
(``voroflock_env``) and the layers of ``baselines`` (policies < evaluation < training).  Training
(torch, stable-baselines3) and rendering (matplotlib) are imported only by the commands that
use them, so the other commands start fast and work without the ``train`` extra.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from voroflock_env.environment import parallel_env
from voroflock_env.errors import VoroflockError
from voroflock_env.io import (
    deferred_signals,
    interrupt_status,
    safe_component,
    sigterm_as_interrupt,
    write_json_atomic,
    write_npz_atomic,
    write_text_atomic,
)
from voroflock_env.scenario import CAR_PREFIX, builtin_names, car_variant_names, load_scenario

from .distributed import import_ray
from .evaluation.benchmark import BenchmarkInterrupted, run_benchmark
from .evaluation.demos import collect_demos
from .evaluation.episode import headings_from_trajectory, run_episode
from .evaluation.evaluate import EvaluationInterrupted, evaluate
from .evaluation.gap_report import gap_report
from .evaluation.reports import benchmark_table, car_benchmark_table, evaluate_table, gap_table
from .policies.registry import parse_policy, policy_table, safety_filter, spec_help

__all__ = ["main", "build_parser", "UsageError"]


class UsageError(VoroflockError):
    """A bad command-line argument."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, status 2
        raise UsageError(message)


# ------------------------------------------------------------------------------ helpers


def _parse_sets(items) -> dict:
    out = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE, e.g. --set episode.max_steps=100")
        key, value = item.split("=", 1)
        if not key.strip():
            raise UsageError(f"--set {item!r}: empty key")
        out[key.strip()] = value
    return out


def _make_env(scenario, sets, spec, render_mode=None):
    sc = load_scenario(scenario)
    if sets:
        sc = sc.with_overrides(sets)
    return spec.wrap_env(parallel_env(sc, render_mode=render_mode))


def _progress(total, desc, enabled=True, unit="step"):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, leave=False, file=sys.stderr)


#: Printed when a Ctrl-C/SIGTERM arrives while the critical outputs are being written.
_FINISHING = "voroflock: finishing writing the outputs, then stopping"


def default_run_dir(scenario_name, policy, seed) -> Path:
    """``runs/<scenario>-<policy>-seed<seed>``: one folder right under ``runs/``, whatever the
    scenario's ``name:`` or the policy spec hold (separators, ``..``: :func:`safe_component`)."""
    return Path("runs") / safe_component(f"{safe_component(scenario_name)}-{safe_component(policy)}-seed{int(seed)}")


# ------------------------------------------------------------------------------ commands


def cmd_run(args) -> int:
    from voroflock_env.render import save_animation, save_snapshots

    spec = parse_policy(args.policy)
    env = _make_env(args.scenario, _parse_sets(args.set), spec)
    policy = spec.make(seed=args.seed)
    base = env.unwrapped
    max_steps = args.steps if args.steps is not None else base.scenario.episode.max_steps
    if max_steps <= 0:
        raise UsageError(f"--steps: expected a positive integer, got {max_steps}")
    out = Path(args.out) if args.out else default_run_dir(base.scenario.name, args.policy, args.seed)
    out.mkdir(parents=True, exist_ok=True)
    bar = _progress(max_steps, f"{base.scenario.name} / {args.policy}", not args.quiet)
    try:
        res = run_episode(env, policy, args.seed, max_steps=max_steps, on_step=lambda k, info: bar.update(1))
    finally:
        bar.close()
    # everything the run made is written, also after Ctrl-C/SIGTERM; a further Ctrl-C/SIGTERM
    # while these small files are written waits until they are complete
    with deferred_signals(message=_FINISHING):
        base.scenario.save(out / "scenario.yaml")
        arrays = res.arrays()
        metrics = res.metrics(env)
        metrics.update({"scenario": base.scenario.name, "policy": args.policy})
        write_npz_atomic(
            out / "trajectory.npz",
            positions=arrays["positions"],
            headings=np.asarray(res.headings) if res.headings else headings_from_trajectory(arrays["positions"]),
            goal=np.asarray(base.scenario.map.goal, float),
            vehicle_radius=np.float64(base.scenario.vehicles.radius),
            dt=np.float64(base.dt),
            f=arrays["f"],
        )
        write_json_atomic(out / "metrics.json", metrics)
    figures_cut = False
    if not res.interrupted:
        # the figures may be abandoned: an interrupted one leaves no temporary file
        try:
            view = base.world_view()
            save_snapshots(out / "snapshots.png", arrays["positions"], view,
                           title=f"{base.scenario.name}: {args.policy}")
            if args.render == "gif":
                save_animation(out / "animation.gif", arrays["positions"], view, fps=base.metadata["render_fps"],
                               headings=np.asarray(res.headings) if res.headings else None)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (Terminated)
            figures_cut = True
    print(_summary_line(metrics))
    print(f"outputs: {out}")
    if res.interrupted:
        print("interrupted: wrote the steps done", file=sys.stderr)
        return interrupt_status()
    if figures_cut:
        print("interrupted: wrote scenario.yaml, trajectory.npz and metrics.json; the figures were cut",
              file=sys.stderr)
        return interrupt_status()
    return 0


def _metres(value) -> str:
    """``1.234 m``; ``-`` for a missing or non-finite value (one vehicle has no separation)."""
    if value is None or not np.isfinite(value):
        return "-"
    return f"{value:.3f} m"


def _summary_line(m) -> str:
    gather = m["steps_to_gather"] if m["steps_to_gather"] is not None else "-"
    line = (
        f"steps {m['steps']}  gathered {m['gathered']} (at {gather})  goal fraction {m['goal_fraction']:.2f}  "
        f"collisions {m['collisions']}  min separation {_metres(m['min_separation'])}  "
        f"min clearance {_metres(m['min_clearance'])}  f increases {m['nav_increases']}"
    )
    if "crashes" in m:
        line += f"  crashes {m['crashes']}  car contacts {m['car_contacts']}"
    return line


def _check_backend(args) -> None:
    """``--backend``/``--address`` of evaluate and benchmark, checked before any episode runs:
    an address only with the ray backend; without ray installed, exit 2 with the install hint."""
    if args.address and args.backend != "ray":
        raise UsageError("--address: only with --backend ray")
    if args.backend == "ray":
        import_ray()


def cmd_evaluate(args) -> int:
    if args.episodes <= 0:
        raise UsageError(f"--episodes: expected a positive integer, got {args.episodes}")
    if args.seed < 0:
        raise UsageError(f"--seed: expected a non-negative integer, got {args.seed}")
    spec = parse_policy(args.policy)  # an unknown name fails here, before any episode
    if spec.filtered:
        safety_filter()
    _check_backend(args)
    sets = _parse_sets(args.set)
    _check_scenarios(args.scenarios, sets)
    out = Path(args.out) if args.out else None
    bar = _progress(len(args.scenarios) * args.episodes, f"evaluate {args.policy}", not args.quiet, unit="episode")
    try:
        report = evaluate(args.scenarios, args.policy, args.episodes, args.seed, overrides=sets, out=out,
                          progress=lambda: bar.update(1), backend=args.backend, address=args.address)
    except EvaluationInterrupted as stop:
        bar.close()
        print(evaluate_table(stop.report))
        done = sum(len(s["episodes"]) for s in stop.report["scenarios"].values())
        where = f" (written to {out / 'metrics.json'})" if out is not None else ""
        print(f"interrupted: kept the {done} finished episodes{where}", file=sys.stderr)
        return interrupt_status()
    finally:
        bar.close()
    print(evaluate_table(report))
    failed = [(name, f) for name, s in report["scenarios"].items() for f in s["failed_episodes"]]
    if failed:
        seeds = ", ".join(f"{name} seed {f['seed']}" for name, f in failed)
        where = " (failed_episodes in metrics.json)" if out is not None else ""
        print(f"warning: {len(failed)} episode(s) failed twice and are left out{where}: {seeds}; "
              f"first error: {failed[0][1]['error']}", file=sys.stderr)
    return 0


def cmd_gap(args) -> int:
    if args.episodes <= 0:
        raise UsageError(f"--episodes: expected a positive integer, got {args.episodes}")
    total = 2 * args.episodes * len(args.scenarios)
    bar = _progress(total, "guarantee gap", not args.quiet)
    try:
        records = gap_report(args.scenarios, args.episodes, args.seed, args.steps, progress=lambda: bar.update(1))
    finally:
        bar.close()
    table = gap_table(records)
    out = Path(args.out)
    with deferred_signals(message=_FINISHING):
        write_json_atomic(out / "gap_report.json", records)
        write_text_atomic(
            out / "gap_report.md",
            "# Guarantee gap: integrator vs car dynamics\n\n"
            f"Voronoi policy, seeds {args.seed}..{args.seed + args.episodes - 1}, means over episodes.\n\n{table}\n",
        )
    print(table)
    return 0


def _positive(value, flag):
    if value is not None and value <= 0:
        raise UsageError(f"{flag}: expected a positive integer, got {value}")


def _check_scenarios(specs, sets) -> None:
    """Load (and override) every scenario once, so that a bad one fails before any progress bar."""
    for spec in specs:
        sc = load_scenario(spec)
        if sets:
            sc.with_overrides(sets)


def cmd_benchmark(args) -> int:
    _positive(args.episodes, "--episodes")
    _positive(args.steps, "--steps")
    if args.seed < 0:
        raise UsageError(f"--seed: expected a non-negative integer, got {args.seed}")
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    if not policies:
        raise UsageError(f"--policies: expected a comma-separated list of policies, got {args.policies!r}")
    specs = [parse_policy(p) for p in policies]  # unknown names fail here, before any episode
    if any(spec.filtered for spec in specs):
        safety_filter()
    _check_backend(args)
    sets = _parse_sets(args.set)
    _check_scenarios(args.scenarios, sets)
    total = len(args.scenarios) * len(policies) * args.episodes
    bar = _progress(total, "benchmark", not args.quiet, unit="episode")
    out = Path(args.out)
    try:
        records = run_benchmark(args.scenarios, policies, args.episodes, args.seed, out, max_steps=args.steps,
                                overrides=sets, progress=lambda: bar.update(1), backend=args.backend,
                                address=args.address)
    except BenchmarkInterrupted as stop:
        bar.close()
        print(benchmark_table(stop.records))
        done = sum(r["episodes"] for r in stop.records)
        print(f"interrupted: wrote the {done} finished episodes to {out}", file=sys.stderr)
        return interrupt_status()
    finally:
        bar.close()
    print(benchmark_table(records))
    if any(r.get("dynamics") == "car" for r in records):
        print(car_benchmark_table(records))
    failed = sum(len(r.get("failed_episodes", [])) for r in records)
    if failed:
        print(f"warning: {failed} episode(s) failed (see failed_episodes in results.json)", file=sys.stderr)
    print(f"outputs: {out}")
    return 0


def cmd_demos(args) -> int:
    _positive(args.episodes, "--episodes")
    _positive(args.steps, "--steps")
    if args.seed < 0:
        raise UsageError(f"--seed: expected a non-negative integer, got {args.seed}")
    if not args.out.endswith(".npz"):
        raise UsageError(f"--out: expected a .npz file, got {args.out!r}")
    sets = _parse_sets(args.set)
    _check_scenarios(args.scenarios, sets)
    bar = _progress(len(args.scenarios) * args.episodes, "demos", not args.quiet, unit="episode")
    try:
        demos = collect_demos(args.scenarios, args.episodes, args.seed, max_steps=args.steps, overrides=sets,
                              progress=lambda: bar.update(1))
    finally:
        bar.close()
    with deferred_signals(message=_FINISHING):
        write_npz_atomic(args.out, **demos)
    n_ep = len(demos["episode_seeds"])
    print(f"{len(demos['actions'])} transitions, {n_ep} episodes, observation size {demos['observations'].shape[1]}: "
          f"{args.out}")
    return 0


def cmd_train(args) -> int:
    from .training.launch import default_out_dir, load_train_config, train
    from .training.run import TrainingInterrupted

    cfg = load_train_config(args.config)
    if args.seed is not None:
        if args.seed < 0:
            raise UsageError(f"--seed: expected a non-negative integer, got {args.seed}")
        cfg = cfg.replace(seed=args.seed)
    try:
        train(cfg, Path(args.out) if args.out else default_out_dir(args.config, cfg))
    except TrainingInterrupted as exc:
        print(f"interrupted: saved the model so far in {exc.out_dir}", file=sys.stderr)
        return interrupt_status()
    return 0


def cmd_scenarios(args) -> int:
    names = builtin_names()
    width = max(12, *(len(n) for n in names))
    for name in names:
        sc = load_scenario(name)
        kind = "procedural" if sc.procedural is not None else f"{len(sc.map.obstacles)} obstacles"
        print(f"{name:<{width}} {sc.vehicles.count:>4} vehicles  {kind:<14} {sc.description}")
    print(f"car variants ({CAR_PREFIX}NAME: waypoint-mode cars on an integrator built-in's map): "
          f"{', '.join(car_variant_names())}")
    from voroflock_env.scenario.scale import SCALE_COUNTS, SCALE_OBSTACLES

    print(f"scale family (scale-N-O: N vehicles among O random non-convex obstacles, the map growing with N; "
          f"any N, O within the limits; {CAR_PREFIX}scale-N-O on cars): N in "
          f"{', '.join(map(str, SCALE_COUNTS))}, O in {', '.join(map(str, SCALE_OBSTACLES))} "
          f"(python benchmarks/scale.py)")
    return 0


def cmd_policies(args) -> int:
    rows = [("policy", "dynamics", "use it when")] + policy_table()
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    for spec, dyn, use in rows:
        print(f"{spec:<{w0}}  {dyn:<{w1}}  {use}")
    return 0


def cmd_check(args) -> int:
    sc = load_scenario(args.file)
    if sc.procedural is None:
        sc.navigation_function()  # validation builds it too; here it just reports the grid
    print(f"ok: {args.file}: scenario {sc.name!r}, {sc.vehicles.count} vehicles, dynamics {sc.dynamics.model}")
    return 0


def _add_backend_arguments(parser) -> None:
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="local (default) or ray: one Ray task per episode (needs the distributed extra)")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="Ray cluster address for --backend ray (default: start a local Ray)")


def _version() -> str:
    from voroflock_env import __version__

    return __version__


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="voroflock", description="Safe multi-vehicle flocking: run, evaluate and check scenarios.")
    p.add_argument("--version", action="version", version=f"voroflock {_version()}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    r = sub.add_parser("run", help="run one episode and write its outputs")
    r.add_argument("scenario", nargs="?", default="paper-fig3", help="built-in name or YAML path (default paper-fig3)")
    r.add_argument("--policy", default="voronoi", help=spec_help("voronoi"))
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--steps", type=int, default=None, help="step limit (default: the scenario's max_steps)")
    r.add_argument("--out", default=None, help="output folder (default runs/SCENARIO-POLICY-seedS)")
    r.add_argument("--render", choices=["gif", "none"], default="gif")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field, e.g. controller.d=2")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    e = sub.add_parser("evaluate", help="seeded episodes per scenario, aggregate metrics")
    e.add_argument("scenarios", nargs="+", help="built-in names or YAML paths")
    e.add_argument("--policy", default="voronoi", help=spec_help("voronoi"))
    e.add_argument("--episodes", type=int, default=5)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", default=None, help="folder for metrics.json")
    e.add_argument("--set", action="append", metavar="KEY=VALUE")
    e.add_argument("--quiet", action="store_true")
    _add_backend_arguments(e)
    e.set_defaults(func=cmd_evaluate)

    g = sub.add_parser("gap", help="the same scenarios and seeds on integrators and on cars: the guarantee gap")
    g.add_argument("scenarios", nargs="*", default=["paper-fig6", "random"], help="default: paper-fig6 random")
    g.add_argument("--episodes", type=int, default=3)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--steps", type=int, default=None, help="step limit per episode (default: the scenario's)")
    g.add_argument("--out", default="runs/gap", help="folder for gap_report.md and gap_report.json")
    g.add_argument("--quiet", action="store_true")
    g.set_defaults(func=cmd_gap)

    b = sub.add_parser("benchmark", help="seed-matched benchmark of several policies on several scenarios")
    b.add_argument("--scenarios", nargs="+", required=True, metavar="SCENARIO", help="built-in names or YAML paths")
    b.add_argument("--policies", required=True,
                   help="comma-separated policies, e.g. voronoi,greedy+filter; each " + spec_help())
    b.add_argument("--episodes", type=int, default=5, help="episodes per policy and scenario (default 5)")
    b.add_argument("--seed", type=int, default=0, help="episode e uses env seed 1000000 + SEED + e")
    b.add_argument("--out", default="runs/benchmark", help="output folder (default runs/benchmark)")
    b.add_argument("--steps", type=int, default=None, help="step limit per episode (default: the scenario's)")
    b.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_backend_arguments(b)
    b.set_defaults(func=cmd_benchmark)

    dm = sub.add_parser("demos", help="Voronoi-policy demonstrations for behaviour cloning (.npz)")
    dm.add_argument("scenarios", nargs="+", help="built-in names or YAML paths")
    dm.add_argument("--episodes", type=int, default=10, help="episodes per scenario (default 10)")
    dm.add_argument("--seed", type=int, default=0, help="episode e uses env seed SEED + e (< 1000000)")
    dm.add_argument("--out", required=True, help="output .npz file")
    dm.add_argument("--steps", type=int, default=None, help="step limit per episode (default: the scenario's)")
    dm.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field")
    dm.add_argument("--quiet", action="store_true", help="no progress bar")
    dm.set_defaults(func=cmd_demos)

    t = sub.add_parser("train", help="train a PPO policy shared by all vehicles (backend: sb3 or rllib, from the config)")
    t.add_argument("config", help="training config YAML, e.g. configs/train/ppo_families.yaml, ppo_car.yaml or rllib_ppo.yaml")
    t.add_argument("--out", default=None, help="output folder (default runs/ppo|rllib/CONFIG-seedS)")
    t.add_argument("--seed", type=int, default=None, help="override the config's seed")
    t.set_defaults(func=cmd_train)

    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=cmd_scenarios)

    pl = sub.add_parser("policies", help="list the policies and presets, with when to use each")
    pl.set_defaults(func=cmd_policies)

    c = sub.add_parser("check", help="validate a scenario file")
    c.add_argument("file")
    c.set_defaults(func=cmd_check)
    return p


def _silence_stdout() -> None:
    """Point stdout at devnull so that the interpreter's final flush does not raise again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (tests capture it)
        pass


def _one_line_deprecations():
    """Deprecation warnings (an old policy name) shown once each, as one ``voroflock:`` line."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"voroflock: {category.__name__}: {message}", file=sys.stderr)

    ctx = warnings.catch_warnings()
    ctx.__enter__()
    warnings.simplefilter("default", DeprecationWarning)
    warnings.showwarning = show
    return ctx


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 user error, 130 Ctrl-C,
    143 SIGTERM: SIGTERM is handled like Ctrl-C while the command runs)."""
    parser = build_parser()
    warned = _one_line_deprecations()
    try:
        with sigterm_as_interrupt():
            args = parser.parse_args(argv)
            if not getattr(args, "command", None):
                parser.print_help()
                return 2
            return int(args.func(args) or 0)
    except VoroflockError as exc:
        print(f"voroflock: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (voroflock_env.io.Terminated)
        print("voroflock: interrupted", file=sys.stderr)
        return interrupt_status()
    except BrokenPipeError:  # `voroflock scenarios | head`: the reader left, nothing to report
        _silence_stdout()
        return 0
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"voroflock: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # a flock whose safe sets do not fit (e.g. thousands of vehicles within R)
        print(f"voroflock: error: out of memory ({str(exc).splitlines()[0][:200] if str(exc) else 'MemoryError'}); "
              "fewer vehicles, a smaller controller.R or n_rays", file=sys.stderr)
        return 2
    finally:
        warned.__exit__(None, None, None)


if __name__ == "__main__":
    raise SystemExit(main())
