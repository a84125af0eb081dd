"""The seed-matched benchmark and the expert-demos export, with tiny budgets."""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pytest

from baselines.policies import registry
from baselines.evaluation.benchmark import BenchmarkInterrupted, run_benchmark
from baselines.seeds import BENCHMARK_OFFSET as SEED_OFFSET
from baselines.evaluation.demos import collect_demos
from baselines.policies import GreedyPolicy, Policy
from baselines.cli import main
from voroflock_env.environment import parallel_env

ROOT = Path(__file__).resolve().parents[1]
HAS_SAFETY = importlib.util.find_spec("voroflock_env.safety") is not None
REQUIRED = ("policy", "scenario", "episodes", "success_rate", "collisions", "steps_to_gather_mean", "aggregate",
            "episode_metrics", "seeds", "interrupted")
METRICS = ("gathered", "collisions", "min_separation", "steps_to_gather", "spacing_error", "stalls", "interventions",
           "compute_ms_per_step")


def _main(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    return rc, buf.getvalue()


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    rc, text = _main(["benchmark", "--scenarios", "corridor", "random", "--policies", "voronoi,greedy,random",
                      "--episodes", "2", "--seed", "4", "--steps", "15", "--out", str(out), "--quiet"])
    return rc, text, out


def test_benchmark_writes_all_outputs(smoke):
    rc, text, out = smoke
    assert rc == 0
    for name in ("results.json", "results.csv", "results.md", "bars.png", "trajectories_corridor.png",
                 "trajectories_random.png"):
        assert (out / name).stat().st_size > 0, name
    records = json.loads((out / "results.json").read_text())
    assert [(r["policy"], r["scenario"]) for r in records] == [
        (p, s) for s in ("corridor", "random") for p in ("voronoi", "greedy", "random")]
    for r in records:
        for key in REQUIRED:
            assert key in r, key
        assert r["episodes"] == 2 and not r["interrupted"] and r["max_steps"] == 15
        assert r["seeds"] == [SEED_OFFSET + 4, SEED_OFFSET + 5]
        assert [m["seed"] for m in r["episode_metrics"]] == r["seeds"]
        assert all(m["steps"] <= 15 for m in r["episode_metrics"])
        assert r["collisions"] == sum(m["collisions"] for m in r["episode_metrics"])
        for m in METRICS:
            stat = r["aggregate"][m]
            assert set(stat) == {"mean", "std", "ci95", "n"}, m
        assert 0.0 <= r["success_rate"] <= 1.0
    rows = list(csv.DictReader(io.StringIO((out / "results.csv").read_text())))
    assert len(rows) == len(records)
    for col in ("policy", "scenario", "success_rate", "collisions", "min_separation_mean", "min_separation_ci95_lo",
                "min_separation_ci95_hi", "gathered_mean", "interventions_mean", "compute_ms_per_step_mean"):
        assert col in rows[0], col
    assert float(rows[0]["min_separation_ci95_lo"]) <= float(rows[0]["min_separation_mean"])
    md = (out / "results.md").read_text()
    assert "| policy | scenario | episodes | success rate" in md and md.count("\n| ") >= 7
    assert "| policy | scenario |" in text  # the table is printed


def test_benchmark_is_seed_matched():
    records = run_benchmark(["random", "corridor"], ["voronoi", "greedy", "random"], episodes=2, seed=11,
                            max_steps=3)
    for scen in ("random", "corridor"):
        recs = [r for r in records if r["scenario"] == scen]
        assert len(recs) == 3
        for r in recs:
            assert r["seeds"] == [SEED_OFFSET + 11, SEED_OFFSET + 12]
            for e in range(2):  # the same start for every policy at the same episode index
                np.testing.assert_array_equal(r["_starts"][e], recs[0]["_starts"][e])
        # same map too (procedural: drawn from the same seed)
        maps = {tuple(p.wkt for p in r["_trajectory"]["view"]["obstacles"]) for r in recs}
        assert len(maps) == 1
    rnd = next(r for r in records if r["scenario"] == "random")
    assert not np.allclose(rnd["_starts"][0], rnd["_starts"][1])  # a new episode, a new start (and map)


def test_interrupted_benchmark_keeps_finished_episodes(tmp_path, monkeypatch):
    calls = {"n": 0}
    original = GreedyPolicy.predict

    def predict(self, observations):
        calls["n"] += 1
        if calls["n"] > 15 + 4:  # greedy's second episode, mid-run
            raise KeyboardInterrupt
        return original(self, observations)

    monkeypatch.setattr(GreedyPolicy, "predict", predict)
    rc, text = _main(["benchmark", "--scenarios", "corridor", "--policies", "voronoi,greedy,random", "--episodes",
                      "2", "--set", "episode.max_steps=15", "--out", str(tmp_path), "--quiet"])
    assert rc == 130
    records = json.loads((tmp_path / "results.json").read_text())
    assert [(r["policy"], r["episodes"], r["interrupted"]) for r in records] == [("voronoi", 2, False),
                                                                                 ("greedy", 1, True)]
    assert records[1]["seeds"] == [SEED_OFFSET]
    assert records[1]["episode_metrics"][0]["steps"] == 15
    assert (tmp_path / "results.csv").exists() and (tmp_path / "results.md").exists()
    assert "(interrupted)" in text


def test_run_benchmark_raises_benchmark_interrupted(monkeypatch):
    def predict(self, observations):
        raise KeyboardInterrupt

    monkeypatch.setattr(GreedyPolicy, "predict", predict)
    with pytest.raises(BenchmarkInterrupted) as info:
        run_benchmark(["corridor"], ["greedy"], episodes=1, seed=0, max_steps=3)
    assert info.value.records[0]["interrupted"] and info.value.records[0]["episodes"] == 0


class _Constant(Policy):
    name = "constant"

    def __init__(self, arg):
        self.action = np.array([float(v) for v in arg.split("/")], dtype=np.float32)

    def predict(self, observations):
        return {a: self.action for a in observations}


def test_policy_with_argument_from_the_registry(monkeypatch):
    monkeypatch.setitem(registry.POLICIES, "constant", registry.PolicyEntry("constant", lambda seed=None, arg="0/0": _Constant(arg), ""))
    records = run_benchmark(["corridor"], ["constant:0.5/0"], episodes=1, seed=0, max_steps=2)
    assert records[0]["policy"] == "constant:0.5/0" and records[0]["policy_arg"] == "0.5/0"
    traj = records[0]["_trajectory"]["positions"]
    u_max = parallel_env("corridor").controller_params.u_max
    np.testing.assert_allclose(traj[1] - traj[0], np.tile([0.5 * u_max, 0.0], (len(traj[0]), 1)), atol=1e-6)


def test_demos_export(tmp_path):
    path = tmp_path / "demos.npz"
    rc, text = _main(["demos", "corridor", "random", "--episodes", "2", "--seed", "3", "--steps", "12", "--out",
                      str(path), "--quiet"])
    assert rc == 0 and path.stat().st_size > 0
    d = np.load(path)  # no pickles
    m = len(d["actions"])
    envs = [parallel_env("corridor"), parallel_env("random")]
    space = envs[0].observation_space("vehicle_0")
    assert d["observations"].shape == (m, space.shape[0]) and d["observations"].dtype == np.float32
    assert d["actions"].shape == (m, 2) and d["actions"].dtype == np.float32
    assert d["rewards"].shape == (m,) and d["rewards"].dtype == np.float32
    for key in ("episode_starts", "dones"):
        assert d[key].shape == (m,) and d[key].dtype == bool
    for key in ("agent_ids", "episode_ids", "scenario_ids"):
        assert d[key].shape == (m,) and np.issubdtype(d[key].dtype, np.integer)
    assert list(d["scenarios"]) == ["corridor", "random"]
    vehicles = sum(len(e.possible_agents) for e in envs)
    assert d["episode_starts"].sum() == 2 * vehicles and d["dones"].sum() == 2 * vehicles
    assert np.all(d["observations"] >= space.low) and np.all(d["observations"] <= space.high)
    assert np.all(np.abs(d["actions"]) <= 1.0) and np.isfinite(d["rewards"]).all()
    # order: episode, then time, then agent index
    key = np.stack([d["episode_ids"], d["steps"], d["agent_ids"]], 1)
    assert all(tuple(a) < tuple(b) for a, b in zip(key[:-1], key[1:]))
    assert list(np.unique(d["episode_ids"])) == [0, 1, 2, 3] and list(d["episode_seeds"]) == [3, 4, 3, 4]
    assert np.array_equal(d["scenario_ids"][d["episode_starts"]], np.repeat([0, 0, 1, 1], [16, 16, 10, 10]))
    layout = json.loads(str(d["obs_layout"]))
    assert layout["size"] == space.shape[0] and layout["fields"][0]["name"] == "velocity"
    # the first observations are the env's own, from the same seed
    obs, _ = envs[1].reset(seed=4)
    first = (d["episode_ids"] == 3) & d["episode_starts"]
    np.testing.assert_array_equal(d["observations"][first], np.stack([obs[a] for a in envs[1].possible_agents]))


def test_demos_refuse_benchmark_seeds():
    with pytest.raises(ValueError, match="below"):
        collect_demos(["corridor"], episodes=2, seed=SEED_OFFSET - 1, max_steps=2)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["benchmark", "--scenarios", "corridor", "--policies", "voronoi,nope"], "nope"),
        (["benchmark", "--scenarios", "corridor", "--policies", "voronoi", "--episodes", "0"], "--episodes"),
        (["benchmark", "--scenarios", "corridor", "--policies", "voronoi", "--steps", "0"], "--steps"),
        (["benchmark", "--scenarios", "no-such-map", "--policies", "voronoi"], "no-such-map"),
        (["benchmark", "--scenarios", "corridor", "--policies", ","], "--policies"),
        (["benchmark", "--scenarios", "corridor", "--policies", "voronoi:x"], "unknown preset 'x'"),
        (["benchmark", "--scenarios", "corridor", "--policies", "greedy:x"], "argument"),
        (["demos", "corridor", "--episodes", "0", "--out", "x.npz"], "--episodes"),
        (["demos", "corridor", "--out", "x.txt"], ".npz"),
    ],
)
def test_user_errors_exit_2_with_one_line(argv, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert not any(tmp_path.iterdir())


def test_filter_unavailable_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "voroflock_env.safety", None)
    assert main(["benchmark", "--scenarios", "corridor", "--policies", "voronoi+filter", "--out",
                 str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the safety filter is not available" in err


@pytest.mark.skipif(not HAS_SAFETY, reason="voroflock_env.safety (SafetyFilter) is not in this checkout yet")
def test_benchmark_with_safety_filter(tmp_path):
    rc, _ = _main(["benchmark", "--scenarios", "corridor", "--policies", "voronoi+filter,random+filter", "--episodes",
                   "1", "--steps", "15", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    records = {r["policy"]: r for r in json.loads((tmp_path / "results.json").read_text())}
    assert records["voronoi+filter"]["filter"] and records["voronoi+filter"]["base_policy"] == "voronoi"
    assert records["random+filter"]["interventions"] > 0  # random actions leave W_i: the filter acts
    assert records["random+filter"]["collisions"] == 0  # Prop. 4.1 for any policy (integrators)


def _learned_tables():
    spec = importlib.util.spec_from_file_location("learned_tables", ROOT / "docs" / "learned_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_learned_tables_script_reads_a_benchmark_and_judges_the_targets(smoke, tmp_path, capsys):
    """docs/learned_tables.py (the learned-vs-analytic table of docs/results/learned.md) on a real benchmark output,
    and its target verdicts on records made to sit on either side of each target."""
    mod = _learned_tables()
    _, _, out = smoke
    assert mod.main([str(out / "results.json"), "--learned", "greedy", "--analytic", "voronoi"]) == 0
    text = capsys.readouterr().out
    rows = [line for line in text.splitlines() if line.startswith("| corridor") or line.startswith("| random")]
    assert len(rows) == 2 and all(r.count("|") == 5 for r in rows)

    def rec(policy, success, steps, collisions):
        ci = None if steps is None else [steps - 5.0, steps + 5.0]
        return {"policy": policy, "scenario": "s", "success_rate": success, "collisions": collisions,
                "collisions_per_episode": collisions / 10, "steps_to_gather_mean": steps,
                "aggregate": {"steps_to_gather": {"mean": steps, "ci95": ci, "n": 10}}}

    cases = [  # (learned record, expected verdict)
        (rec("ppo+filter", 1.0, 59.0, 0), "success yes, collisions 0, steps 0.59× yes"),
        (rec("ppo+filter", 0.9, 59.0, 0), "success no (best 1.00), collisions 0, steps 0.59× yes"),
        (rec("ppo+filter", 1.0, 61.0, 0), "success yes, collisions 0, steps 0.61× no"),
        (rec("ppo+filter", 1.0, 50.0, 3), "success yes, collisions no, steps 0.50× yes"),
        (rec("ppo+filter", 0.0, None, 0), "success no (best 1.00), collisions 0, steps – no"),
    ]
    for learned, verdict in cases:
        path = tmp_path / "r.json"
        path.write_text(json.dumps([rec("voronoi:paper", 1.0, 100.0, 0), rec("voronoi:progress", 0.8, 70.0, 0),
                                    learned]))
        assert mod.main([str(path)]) == 0
        assert capsys.readouterr().out.splitlines()[-1].endswith(f"| {verdict} |"), verdict
    assert mod.main([str(tmp_path / "missing.json")]) == 2
    # --bounds: the speed-limit bound of each row (no episode gathers faster) and the verdict
    # when the steps target lies below it: paper-fig4's farthest vehicle is 51.1 m outside the
    # goal disc, u_max 0.5 m: 103 steps = 0.71x a 146-step reference
    assert mod.main([str(out / "results.json"), "--learned", "greedy", "--analytic", "voronoi", "--bounds"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("| corridor", "| random"))]
    assert len(rows) == 2 and all(r.count("|") == 6 for r in rows)
    fig4 = {"source": "paper-fig4", "seeds": [1_000_000], "episode_metrics": [{"gathered": True}]}
    path = tmp_path / "r.json"
    path.write_text(json.dumps([{**rec("voronoi:paper", 1.0, 146.0, 0), **fig4}, {**rec("ppo+filter", 1.0, 110.0, 0), **fig4}]))
    assert mod.main([str(path), "--bounds"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert "| 103 (0.71×) |" in last
    assert last.endswith("| success yes, collisions 0, steps 0.75× no (out of reach: the bound is 0.71×) |")
