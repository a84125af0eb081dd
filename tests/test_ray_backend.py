"""The Ray backend of the benchmark (baselines.ray_backend); skipped without ray.

Ray starts once per module (the ``ray_cluster`` fixture, 2 CPUs) and is shut down at the end;
``run_episodes_ray`` reuses an initialised Ray and leaves it running.

Failure injection: a policy registered in the driver's registry only (``monkeypatch`` on
``baselines.registry``) passes the driver-side checks of ``run_benchmark`` but is unknown in the
Ray workers (fresh processes that import the stock registry), so its task raises ConfigError
there, is retried once, fails again and must come back as a failed episode, not an error.
"""

import pytest

ray = pytest.importorskip("ray", reason="needs the distributed extra (pip install -e .[distributed])")

from baselines import registry  # noqa: E402
from baselines.benchmark import run_benchmark  # noqa: E402
from baselines.policies import VoronoiPolicy  # noqa: E402

TIMING = {"wall_ms_per_step", "compute_ms_per_step"}


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _episodes(records):
    out = {}
    for r in records:
        for m in r["episode_metrics"]:
            out[(r["policy"], r["scenario"], m["seed"])] = {k: v for k, v in m.items() if k not in TIMING}
    return out


def test_ray_matches_local(ray_cluster):
    kw = dict(scenarios=["random", "paper-fig4"], policies=["voronoi", "greedy"], episodes=2, seed=3, max_steps=8)
    local = run_benchmark(backend="local", **kw)
    remote = run_benchmark(backend="ray", **kw)
    assert [(r["policy"], r["scenario"]) for r in remote] == [(r["policy"], r["scenario"]) for r in local]
    a, b = _episodes(local), _episodes(remote)
    assert len(a) == 8 and a.keys() == b.keys()
    for key in a:
        assert a[key] == pytest.approx(b[key], nan_ok=True), key
    for lr, rr in zip(local, remote):
        assert rr["failed_episodes"] == []
        assert rr["seeds"] == lr["seeds"]
        assert rr["success_rate"] == lr["success_rate"]
        assert rr["collisions"] == lr["collisions"]
        assert (rr["_trajectory"]["positions"] == lr["_trajectory"]["positions"]).all()
        assert all((x == y).all() for x, y in zip(rr["_starts"], lr["_starts"]))


def test_failing_task_is_reported_not_fatal(ray_cluster, monkeypatch, tmp_path):
    monkeypatch.setitem(registry._FACTORIES, "driver-only", lambda seed=None: VoronoiPolicy())
    ticks = []
    records = run_benchmark(["random"], ["voronoi", "driver-only"], episodes=2, seed=0, max_steps=4,
                            out=tmp_path, backend="ray", progress=lambda: ticks.append(1))
    assert len(ticks) == 4
    ok, bad = records
    assert ok["policy"] == "voronoi" and ok["episodes"] == 2 and ok["failed_episodes"] == []
    assert bad["policy"] == "driver-only" and bad["episodes"] == 0
    assert sorted(f["seed"] for f in bad["failed_episodes"]) == ok["seeds"]
    assert all(f["failed"] and "driver-only" in f["error"] for f in bad["failed_episodes"])
    assert "(2 failed)" in (tmp_path / "results.md").read_text()


def test_cli_backend_ray_without_ray(monkeypatch, capsys):
    import sys

    from voroflock_env.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ModuleNotFoundError
    rc = main(["benchmark", "--scenarios", "random", "--policies", "voronoi", "--episodes", "1", "--steps", "2",
               "--backend", "ray", "--quiet"])
    assert rc == 2
    assert "pip install -e .[distributed]" in capsys.readouterr().err
