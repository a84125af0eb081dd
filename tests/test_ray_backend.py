"""The Ray backend (baselines.distributed) of benchmark and evaluate; skipped without ray.

Ray starts once per module (the ``ray_cluster`` fixture, 2 CPUs) and is shut down at the end;
``run_tasks`` reuses an initialised Ray and leaves it running.  The cluster tests start
their own head node (``ray_head``, ``ray start --head`` in a subprocess with its own temp dir)
and talk to it from driver *subprocesses*, so the two never meet in one process.

Failure injection:

* a policy registered in the driver's registry only (``monkeypatch`` on ``baselines.policies.registry``)
  passes the driver-side checks of ``run_benchmark`` but is unknown in the Ray workers (fresh
  processes that import the stock registry), so its task raises ConfigError there, is retried
  once, fails again and must come back as a failed episode, not an error;
* ``_flaky`` (a task for ``run_tasks``) kills its worker with ``os._exit`` or raises,
  on the first attempt or always, counting its attempts in a marker file.  This module is
  registered for pickling by value, so the workers get the function without importing it.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

# the slow tier (make test-fast skips it): training runs, Ray clusters, whole paper runs
pytestmark = pytest.mark.slow

ray = pytest.importorskip("ray", reason="needs the distributed extra (pip install -e .[distributed])")
from ray import cloudpickle  # noqa: E402

from baselines.policies import registry  # noqa: E402
from baselines.evaluation.benchmark import run_benchmark  # noqa: E402
from baselines.evaluation.episode import EpisodeRecord, run_one  # noqa: E402
from baselines.policies import VoronoiPolicy  # noqa: E402
from baselines.distributed import TaskFailure, run_tasks  # noqa: E402
from baselines import cli  # noqa: E402
from baselines.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TIMING = {"wall_ms_per_step", "compute_ms_per_step"}
# the workers cannot import this test module (tests/ is not on their path): ship it by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


# ------------------------------------------------------------------------------ helpers


def _episodes(records):
    out = {}
    for r in records:
        for m in r["episode_metrics"]:
            out[(r["policy"], r["scenario"], m["seed"])] = _without_timing(m)
    return out


def _flaky(marker, mode, *job):
    """``run_one(*job)``, after failing as ``mode`` says; every attempt appends a line to ``marker``.

    ``mode``: ``"none"``, ``"exit-once"`` / ``"exit-always"`` (the worker process dies: a system
    failure for Ray, not an exception) or ``"raise-once"`` (a Python exception).
    """
    with open(marker, "a") as fh:
        fh.write("attempt\n")
    first = Path(marker).read_text().count("attempt") == 1
    if mode == "exit-always" or (mode == "exit-once" and first):
        os._exit(1)
    if mode == "raise-once" and first:
        raise RuntimeError("transient failure")
    return run_one(*job)


def _attempts(marker) -> int:
    return Path(marker).read_text().count("attempt")


def _assert_same_episode(got, want):
    """Two run_one results: equal metrics (timings aside) and start positions."""
    assert isinstance(got, EpisodeRecord), got
    assert np.array_equal(got.start, want.start)
    assert _without_timing(got.metrics) == pytest.approx(_without_timing(want.metrics), nan_ok=True)


def _without_timing(stats: dict) -> dict:
    """Metrics minus the timings, nested dicts (``stalls_by_cause``) flattened for pytest.approx."""
    out = {}
    for k, v in stats.items():
        if k in TIMING:
            continue
        if isinstance(v, dict):
            out.update({f"{k}.{sub}": x for sub, x in v.items()})
        else:
            out[k] = v
    return out


def _assert_same_reports(local, remote):
    """Two evaluate metrics.json reports: the same scenarios, seeds and per-episode metrics."""
    assert local["backend"] == "local" and remote["backend"] == "ray"
    assert list(remote["scenarios"]) == list(local["scenarios"])
    for name, lo in local["scenarios"].items():
        re = remote["scenarios"][name]
        assert re["failed_episodes"] == [] and re["interrupted"] is False, name
        assert [m["seed"] for m in re["episodes"]] == [m["seed"] for m in lo["episodes"]], name
        for lm, rm in zip(lo["episodes"], re["episodes"]):
            assert _without_timing(rm) == pytest.approx(_without_timing(lm), nan_ok=True), (name, lm["seed"])
        assert _without_timing(re["aggregate"]) == _without_timing(lo["aggregate"]), name


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pythonpath(*first) -> str:
    rest = [os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []
    return os.pathsep.join([str(p) for p in first] + rest)


# ------------------------------------------------------------------------------ benchmark backend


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
    monkeypatch.setitem(registry.POLICIES, "driver-only", registry.PolicyEntry("driver-only", lambda seed=None: VoronoiPolicy("paper"), ""))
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


def test_benchmark_writes_blocks_as_they_finish_and_on_error(ray_cluster, tmp_path):
    """2 blocks x 2 episodes; the driver 'crashes' (RuntimeError from progress) at the 3rd result.

    Any 3 of the 4 results complete exactly one block (pigeonhole), whatever the order.
    """
    path = tmp_path / "results.json"
    seen = []

    def progress():
        seen.append(json.loads(path.read_text()) if path.exists() else None)
        if len(seen) == 3:
            raise RuntimeError("driver crashed")

    with pytest.raises(RuntimeError, match="driver crashed"):
        run_benchmark(["random", "paper-fig4"], ["voronoi"], episodes=2, seed=1, max_steps=5, out=tmp_path,
                      backend="ray", progress=progress)
    assert seen[0] is None  # one episode finishes no block
    # written when the block's last episode came back, before the crash
    assert len(seen[2]) == 1 and seen[2][0]["episodes"] == 2 and seen[2][0]["interrupted"] is False
    assert json.loads(path.read_text()) == seen[2]  # the error path kept exactly the finished block


# ------------------------------------------------------------------------------ retries and failures


def test_worker_crash_is_retried_and_matches_local(ray_cluster, tmp_path):
    job = ("random", "voronoi", 1_000_005, 6)
    seen = []
    [got] = run_tasks(_flaky, [(str(tmp_path / "m"), "exit-once", *job)], on_result=lambda i, r: seen.append(i))
    assert _attempts(tmp_path / "m") == 2  # the crashed attempt and the retry
    assert seen == [0]
    _assert_same_episode(got, run_one(*job))


def test_always_crashing_task_fails_the_others_finish(ray_cluster, tmp_path):
    jobs = [(str(tmp_path / f"m{k}"), "exit-always" if k == 1 else "none", "random", "voronoi", 1_000_000 + k, 4)
            for k in range(3)]
    ticks, seen = [], []
    results = run_tasks(_flaky, jobs, progress=lambda: ticks.append(1), on_result=lambda i, r: seen.append(i))
    assert len(ticks) == 3 and sorted(seen) == [0, 1, 2]
    assert isinstance(results[1], TaskFailure) and "Worker" in results[1].error, results[1]
    assert _attempts(tmp_path / "m1") == 2  # retried once, then given up
    for k in (0, 2):
        _assert_same_episode(results[k], run_one(*jobs[k][2:]))


def test_exception_on_first_attempt_is_retried(ray_cluster, tmp_path):
    job = ("paper-fig4", "greedy", 1_000_002, 5)
    [got] = run_tasks(_flaky, [(str(tmp_path / "m"), "raise-once", *job)])
    assert _attempts(tmp_path / "m") == 2
    _assert_same_episode(got, run_one(*job))


# ------------------------------------------------------------------------------ evaluate --backend ray

EVAL = ["evaluate", "random", "paper-fig4", "--episodes", "2", "--seed", "4", "--set", "episode.max_steps=6",
        "--quiet"]


def test_cli_evaluate_ray_matches_local(ray_cluster, tmp_path):
    assert main(EVAL + ["--out", str(tmp_path / "local")]) == 0
    assert main(EVAL + ["--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    local = json.loads((tmp_path / "local" / "metrics.json").read_text())
    remote = json.loads((tmp_path / "ray" / "metrics.json").read_text())
    assert [m["seed"] for m in local["scenarios"]["random"]["episodes"]] == [4, 5]
    _assert_same_reports(local, remote)


def test_cli_evaluate_failed_episodes_are_listed_not_fatal(ray_cluster, monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(registry.POLICIES, "driver-only", registry.PolicyEntry("driver-only", lambda seed=None: VoronoiPolicy("paper"), ""))
    rc = main(["evaluate", "random", "--policy", "driver-only", "--episodes", "2", "--seed", "3",
               "--set", "episode.max_steps=4", "--backend", "ray", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    entry = json.loads((tmp_path / "metrics.json").read_text())["scenarios"]["random"]
    assert entry["episodes"] == [] and entry["interrupted"] is False
    assert [(f["seed"], f["episode"]) for f in entry["failed_episodes"]] == [(3, 0), (4, 1)]
    assert all(f["failed"] is True and "driver-only" in f["error"] for f in entry["failed_episodes"])
    warning = [x for x in capsys.readouterr().err.splitlines() if x.startswith("warning:")]
    assert len(warning) == 1 and "2 episode(s) failed" in warning[0] and "random seed 3, random seed 4" in warning[0]


class _CtrlCBar:
    """A progress bar that presses Ctrl-C at its ``stop_at``-th tick, after reading metrics.json."""

    def __init__(self, path, stop_at):
        self.path, self.stop_at, self.seen = path, stop_at, []

    def update(self, n=1):
        self.seen.append(json.loads(self.path.read_text()) if self.path.exists() else None)
        if len(self.seen) == self.stop_at:
            raise KeyboardInterrupt

    def close(self):
        pass


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_cli_evaluate_interrupt_keeps_finished_episodes(backend, request, tmp_path, monkeypatch, capsys):
    """2 scenarios x 2 episodes, Ctrl-C at the 3rd finished episode: one scenario is complete
    (pigeonhole, whatever the completion order), the other has one episode."""
    if backend == "ray":
        request.getfixturevalue("ray_cluster")
    assert main(EVAL + ["--out", str(tmp_path / "ref")]) == 0
    ref = json.loads((tmp_path / "ref" / "metrics.json").read_text())["scenarios"]
    out = tmp_path / "cut"
    bar = _CtrlCBar(out / "metrics.json", stop_at=3)
    monkeypatch.setattr(cli, "_progress", lambda *a, **k: bar)
    assert main(EVAL + ["--out", str(out), "--backend", backend]) == 130
    assert "interrupted: kept the 3 finished episodes" in capsys.readouterr().err
    # metrics.json was written when the first scenario completed, before the Ctrl-C
    [(done_name, done)] = bar.seen[2]["scenarios"].items()
    assert len(done["episodes"]) == 2 and done["interrupted"] is False
    report = json.loads((out / "metrics.json").read_text())["scenarios"]
    assert sorted(report) == ["paper-fig4", "random"]
    assert report[done_name] == done
    [cut] = [v for k, v in report.items() if k != done_name]
    assert len(cut["episodes"]) == 1 and cut["interrupted"] is True
    for name, entry in report.items():  # the kept episodes are the ones a full run plays
        by_seed = {m["seed"]: m for m in ref[name]["episodes"]}
        for m in entry["episodes"]:
            assert _without_timing(m) == pytest.approx(_without_timing(by_seed[m["seed"]]), nan_ok=True)


@pytest.mark.parametrize("command", [
    ["benchmark", "--scenarios", "random", "--policies", "voronoi", "--episodes", "1", "--steps", "2"],
    ["evaluate", "random", "--episodes", "1", "--set", "episode.max_steps=2"],
])
def test_cli_backend_ray_without_ray(command, monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ModuleNotFoundError
    rc = main(command + ["--backend", "ray", "--quiet", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "pip install -e .[distributed]" in err and len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # before any episode


def test_cli_evaluate_address_needs_backend_ray(capsys):
    assert main(["evaluate", "random", "--address", "127.0.0.1:6379", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--address: only with --backend ray" in err and len(err.splitlines()) == 1


# ------------------------------------------------------------------------------ joining a cluster


@pytest.fixture(scope="module")
def ray_head():
    """A head node of its own: ``(address, env for drivers, temp dir)``.

    Own temp dir (short: Ray's socket paths must stay under 108 characters) and own auth token
    (neither the user's ``~/.ray/auth_token`` nor authentication turned off); no PYTHONPATH, so
    its workers import only what is installed or shipped.
    """
    exe = Path(sys.executable).with_name("ray")
    if not exe.exists():
        pytest.skip(f"no ray executable next to {sys.executable}")
    temp = Path(tempfile.mkdtemp(prefix="vfray", dir="/tmp"))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAY_ADDRESS")}
    env.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(32))
    port = _free_port()
    log = temp / "head.log"
    with open(log, "w") as fh:
        head = subprocess.Popen(
            [str(exe), "start", "--head", "--block", "--num-cpus", "2", "--port", str(port),
             "--node-ip-address", "127.0.0.1", "--include-dashboard=false", "--disable-usage-stats",
             "--temp-dir", str(temp)],
            cwd=temp, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while "Ray runtime started" not in log.read_text():
            if head.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start --head did not come up:\n{log.read_text()[-3000:]}")
            time.sleep(0.2)
        yield f"127.0.0.1:{port}", env, temp
    finally:
        # not `ray stop`: it stops every Ray on the machine (the ray_cluster fixture's too).
        # SIGTERM to the --block command makes it stop the processes it started.
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait(10)
        shutil.rmtree(temp, ignore_errors=True)


def test_cli_evaluate_joins_cluster(ray_head, tmp_path):
    address, env, _ = ray_head
    assert main(EVAL + ["--out", str(tmp_path / "local")]) == 0
    driver = tmp_path / "driver"
    driver.mkdir()
    # from an empty folder, the package found through PYTHONPATH: the cluster's workers get
    # neither (only the driver's cwd), so they run the shipped copy or the nodes' installed one
    r = subprocess.run([sys.executable, "-m", "baselines.cli", *EVAL, "--backend", "ray", "--address", address,
                        "--out", str(tmp_path / "ray")],
                       cwd=driver, env=dict(env, PYTHONPATH=_pythonpath(ROOT)), capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    local = json.loads((tmp_path / "local" / "metrics.json").read_text())
    remote = json.loads((tmp_path / "ray" / "metrics.json").read_text())
    _assert_same_reports(local, remote)


def test_rllib_training_joins_cluster(ray_head, tmp_path):
    """`voroflock train` with an rllib config naming the cluster: its env runner is a worker of
    that cluster, the run finishes and its checkpoint loads and acts."""
    pytest.importorskip("ray.rllib", reason="needs ray[rllib] (the distributed extra)")
    pytest.importorskip("torch", reason="needs the train extra (torch)")
    import yaml

    address, env, _ = ray_head
    cfg = yaml.safe_load((ROOT / "configs" / "train" / "rllib_smoke.yaml").read_text())
    cfg.update(address=address, total_timesteps=1024, eval_episodes=0, checkpoint_every=0)
    path = tmp_path / "cluster.yaml"
    path.write_text(yaml.safe_dump(cfg))
    driver = tmp_path / "driver"
    driver.mkdir()
    r = subprocess.run([sys.executable, "-m", "baselines.cli", "train", str(path), "--out", str(tmp_path / "run")],
                       cwd=driver, env=dict(env, PYTHONPATH=_pythonpath(ROOT)), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "train_summary.json").read_text())
    assert summary["ray_address"] == address and summary["timesteps"] >= 1024 and not summary["interrupted"]
    import voroflock_env
    from baselines.policies.registry import make_policy

    policy = make_policy("rllib", arg=str(tmp_path / "run"))
    env_ = voroflock_env.parallel_env("random", procedural={"size": 10.0, "obstacles": 2}, vehicles={"count": 4})
    obs, _ = env_.reset(seed=0)
    policy.reset(env_, seed=0)
    assert all(np.all(np.isfinite(a)) for a in policy.predict(obs).values())


def test_cli_cannot_join_is_one_line(ray_head, tmp_path):
    """Joining without the cluster's token fails: exit 2, one readable line, nothing written."""
    address, env, _ = ray_head
    bad = {k: v for k, v in env.items() if not k.startswith("RAY_AUTH")}
    bad["RAY_gcs_server_port_wait_time_s"] = "1"  # one connection attempt, not Ray's ~20 s of retries
    r = subprocess.run([sys.executable, "-m", "baselines.cli", *EVAL, "--backend", "ray", "--address", address,
                        "--out", str(tmp_path / "o")],
                       cwd=tmp_path, env=dict(bad, PYTHONPATH=_pythonpath(ROOT)), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]  # Ray's own log lines come before it
    assert last.startswith(f"voroflock: error: cannot join the Ray cluster at {address}: "), last
    assert not (tmp_path / "o").exists()  # nothing finished, nothing written


_WHERE_DRIVER = """
import json, sys
import voroflock_env
from baselines.distributed import run_tasks

def where():  # runs on a worker (defined in __main__: pickled by value)
    import baselines, voroflock_env
    return {"mark": getattr(voroflock_env, "SHIP_MARK", None), "files": [voroflock_env.__file__, baselines.__file__]}

out = {"driver": voroflock_env.__file__}
for ship in (True, False):
    out[str(ship)] = run_tasks(where, [()], address=sys.argv[1], ship_code=ship)[0]
print(json.dumps(out))
"""


def test_editable_install_is_shipped_to_the_cluster(ray_head, tmp_path):
    """A driver whose packages are an editable install of another checkout (a copy of this one
    with a marker added) joins the cluster: the workers run the copy, taken from Ray's
    runtime_resources, and without shipping they do not."""
    pytest.importorskip("setuptools", reason="the editable install builds with this venv's setuptools")
    address, env, temp = ray_head
    copy = tmp_path / "checkout"
    for name in ("voroflock_env", "baselines"):
        shutil.copytree(ROOT / name, copy / name, ignore=shutil.ignore_patterns("__pycache__", "checkpoints"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, copy / name)
    mark = secrets.token_hex(8)
    with open(copy / "voroflock_env" / "__init__.py", "a") as fh:
        fh.write(f"\nSHIP_MARK = {mark!r}\n")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    # the new venv sees this one's packages (ray, numpy, pip, setuptools, ...) through a plain
    # .pth line; .pth files in there (this venv's own editable install) are not run, so
    # voroflock_env can only come from the copy
    parents = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    Path(site, "_parent_venv.pth").write_text("\n".join(parents) + "\n")
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                        "--ignore-installed", "-e", str(copy)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    driver = tmp_path / "driver"
    driver.mkdir()
    denv = {k: v for k, v in env.items() if k != "PYTHONPATH"}
    r = subprocess.run([str(py), "-c", _WHERE_DRIVER, address], cwd=driver, env=denv, capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(out["driver"]).resolve() == (copy / "voroflock_env" / "__init__.py").resolve()  # editable
    shipped = out["True"]
    assert shipped.get("mark") == mark, shipped
    for f in shipped["files"]:  # unpacked by Ray on the node, not read from the copy
        assert Path(f).resolve().is_relative_to(temp.resolve()) and "runtime_resources" in f, f
    # ship_code=False: the node's own copy (no marker) or none at all (a failed episode)
    assert out["False"].get("mark") is None, out["False"]


_PROBE_DRIVER = """
import sys
sys.path.insert(0, sys.argv[1])  # what benchmarks/*.py do: the checkout put on sys.path at run time
import voroflock_env
from baselines.distributed import _local_workers_import_driver_code
print(voroflock_env.__file__)
print(_local_workers_import_driver_code())
"""


@pytest.mark.parametrize("on_pythonpath", [False, True])
def test_local_shipping_decision(on_pythonpath, tmp_path):
    """A local Ray gets the code-shipping runtime_env only if its workers would not import the
    driver's files: a checkout put on sys.path at run time is not seen by them (whether or not
    another copy is installed), the same checkout on PYTHONPATH is."""
    src = tmp_path / "src"
    for name in ("voroflock_env", "baselines"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "models"))
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if on_pythonpath:
        env["PYTHONPATH"] = str(src)
    r = subprocess.run([sys.executable, "-c", _PROBE_DRIVER, str(src)], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    driver_file, decision = r.stdout.split()
    assert Path(driver_file).resolve() == (src / "voroflock_env" / "__init__.py").resolve()
    assert decision == str(on_pythonpath)


# ------------------------------------------------------------------------------ benchmark script


def test_ray_sweep_script_smoke(tmp_path):
    # run from another folder: the script puts the repository on sys.path itself, which local
    # workers do not inherit; the backend must notice and ship the code (or find it installed)
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "ray_sweep.py"), "--episodes", "2", "--steps", "3",
                        "--repeats", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "records match: 2 episodes" in r.stdout
    for row in ("local", "ray incl. start-up", "ray.init", "worker warm-up", "ray excl. start-up"):
        assert any(line.startswith(row) and math.isfinite(float(line[24:34])) for line in r.stdout.splitlines()), row
    assert "speed-up local / ray excl. start-up:" in r.stdout
