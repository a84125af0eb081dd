"""Outputs and signals (issue 12): atomic writes that survive a second Ctrl-C and SIGTERM, strict
JSON (non-finite floats as null), output paths that stay in their folder, and fast drawing of a
huge goal region.

The subprocess tests synchronise on marker files written by patched functions (no sleeps to
guess when the child has reached the critical moment); their time bounds are generous.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from baselines.cli import default_run_dir, main
from voroflock_env.io import (
    Terminated,
    atomic_write,
    deferred_signals,
    dumps_strict,
    interrupt_status,
    safe_component,
    sigterm_as_interrupt,
    write_json_atomic,
    write_text_atomic,
)

POSIX = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")


# ---------------------------------------------------------------------------------- helpers
def strict_loads(text: str):
    """``json.loads`` that refuses NaN, Infinity and -Infinity (not JSON)."""

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def temp_files(folder: Path) -> list:
    return sorted(str(p) for p in Path(folder).rglob("*") if ".tmp" in p.name)


def one_vehicle_yaml(path: Path, name: str = "one", goal_radius: float = 1.0, count: int = 1) -> Path:
    path.write_text(textwrap.dedent(f"""\
        name: "{name}"
        description: "a small open map"
        map:
          bounds: [0.0, 0.0, 10.0, 10.0]
          goal: [8.0, 8.0]
          obstacles: []
        vehicles:
          count: {count}
          radius: 0.1
          start:
            region: [1.0, 1.0, 3.0, 3.0]
            spacing: 0.7
        controller: {{d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}}
        dynamics: {{model: integrator}}
        episode: {{max_steps: 20, goal_radius: {goal_radius!r}}}
        """))
    return path


def check_run_outputs(out: Path, steps=None, no_temp=True) -> dict:
    """The critical outputs of ``voroflock run`` are complete and valid; returns metrics.json."""
    m = strict_loads((out / "metrics.json").read_text())
    with np.load(out / "trajectory.npz") as t:
        positions = t["positions"]
    assert positions.ndim == 3 and positions.shape[2] == 2
    assert positions.shape[0] == m["steps"] + 1
    if steps is not None:
        assert m["steps"] == steps
    assert "name:" in (out / "scenario.yaml").read_text()
    if no_temp:
        assert temp_files(out) == []
    return m


# ---------------------------------------------------------------------------------- atomic writes
@pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit, Terminated, OSError])
def test_atomic_write_removes_the_temp_file_and_keeps_the_old_one(tmp_path, exc):
    target = tmp_path / "metrics.json"
    write_text_atomic(target, "old\n")

    def half_write(tmp):
        Path(tmp).write_text("half")
        raise exc()

    with pytest.raises(exc):
        atomic_write(target, half_write)
    assert target.read_text() == "old\n"
    assert temp_files(tmp_path) == []


@POSIX
def test_deferred_signals_hold_a_sigint_until_the_block_is_done():
    before = signal.getsignal(signal.SIGINT)
    done = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs here, between bytecodes: it only records
                pass
            time.sleep(0.01)
            done.append(True)
    assert done == [True]
    assert signal.getsignal(signal.SIGINT) is before


@POSIX
def test_sigterm_becomes_an_interrupt_and_status_143():
    before_term, before_int = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with sigterm_as_interrupt():
        with pytest.raises(Terminated):
            with deferred_signals():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)
        assert interrupt_status() == 143
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
        assert interrupt_status() == 130
    assert signal.getsignal(signal.SIGTERM) is before_term and signal.getsignal(signal.SIGINT) is before_int


def test_deferred_signals_outside_the_main_thread_is_a_no_op(tmp_path):
    errors = []

    def work():
        try:
            with deferred_signals():
                write_json_atomic(tmp_path / "t.json", {"a": 1})
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join(60)
    assert errors == [] and strict_loads((tmp_path / "t.json").read_text()) == {"a": 1}


# ---------------------------------------------------------------------------------- second Ctrl-C (in-process)
@POSIX
def test_second_ctrl_c_while_writing_keeps_every_critical_output(tmp_path, monkeypatch):
    """First Ctrl-C in the episode loop, the second one (a real SIGINT) while trajectory.npz is
    written: the write finishes, metrics.json is still written, then the run stops with 130."""
    import baselines.cli as cli
    import baselines.policies.registry as registry
    from baselines.policies import VoronoiPolicy

    class Interrupting(VoronoiPolicy):
        calls = 0

        def predict(self, observations):
            Interrupting.calls += 1
            if Interrupting.calls > 3:
                raise KeyboardInterrupt
            return super().predict(observations)

    real_npz = cli.write_npz_atomic
    seen = []

    def npz_with_second_ctrl_c(path, **arrays):
        os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, in the middle of the writes
        time.sleep(0.01)
        seen.append("sent")
        return real_npz(path, **arrays)

    monkeypatch.setitem(registry.POLICIES, "voronoi", registry.PolicyEntry("voronoi", lambda seed=None: Interrupting(), ""))
    monkeypatch.setattr(cli, "write_npz_atomic", npz_with_second_ctrl_c)
    out = tmp_path / "run"
    assert main(["run", "paper-fig3", "--steps", "50", "--out", str(out), "--quiet"]) == 130
    assert seen == ["sent"]
    m = check_run_outputs(out, steps=3)
    assert m["interrupted"] is True


@POSIX
def test_ctrl_c_during_the_figures_keeps_the_metrics_and_no_temp_file(tmp_path, monkeypatch):
    import voroflock_env.render as render

    def interrupted_gif(path, *a, **k):
        def write(tmp):
            Path(tmp).write_bytes(b"GIF89a-partial")
            raise KeyboardInterrupt

        atomic_write(path, write)

    out = tmp_path / "run"
    assert main(["run", "paper-fig3", "--steps", "4", "--out", str(out), "--quiet"]) == 0
    gif = (out / "animation.gif").read_bytes()
    monkeypatch.setattr(render, "save_animation", interrupted_gif)
    assert main(["run", "paper-fig3", "--steps", "6", "--out", str(out), "--quiet"]) == 130
    check_run_outputs(out, steps=6)
    assert (out / "animation.gif").read_bytes() == gif  # the previous complete GIF


# ---------------------------------------------------------------------------------- subprocess signals
_HELPER = r'''
import os, sys, time
from pathlib import Path

marks = Path(sys.argv[1])
mode = sys.argv[2]
argv = sys.argv[3:]

def mark(name):
    (marks / name).write_text("x")

def wait(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.02)

if mode in ("slow_policy", "slow_policy_slow_npz"):
    import baselines.policies.registry as registry
    from baselines.policies import VoronoiPolicy

    class Slow(VoronoiPolicy):
        calls = 0
        def predict(self, observations):
            Slow.calls += 1
            if Slow.calls == 3:
                mark("stepping")
            if Slow.calls >= 3:
                time.sleep(0.05)
            return super().predict(observations)

    registry.POLICIES["voronoi"] = registry.PolicyEntry("voronoi", lambda seed=None: Slow(), "")

if mode == "slow_policy_slow_npz":
    import numpy as np
    real_savez = np.savez
    def slow_savez(fh, **arrays):
        real_savez(fh, **arrays)
        mark("writing")
        wait(3.0)   # the second signal arrives here
    np.savez = slow_savez

if mode == "slow_gif":
    from PIL import Image
    real_save = Image.Image.save
    def slow_save(self, fp, format=None, **params):
        if format == "GIF":
            with open(fp, "wb") as fh:
                fh.write(b"GIF89a-partial")
            mark("gif")
            wait(60.0)   # SIGTERM arrives here
        return real_save(self, fp, format=format, **params)
    Image.Image.save = slow_save

from baselines.cli import main
raise SystemExit(main(argv))
'''


def _start(tmp_path, mode, argv):
    helper = tmp_path / "helper.py"
    helper.write_text(_HELPER)
    marks = tmp_path / "marks"
    marks.mkdir(exist_ok=True)
    for p in marks.iterdir():
        p.unlink()
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, str(helper), str(marks), mode, *argv], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, marks


def _wait_for(proc, path: Path, timeout=180.0):
    end = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the child ended ({proc.returncode}) before {path.name}:\n{out}\n{err}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail(f"no {path.name} after {timeout} s")
        time.sleep(0.02)


@POSIX
def test_subprocess_second_sigint_while_writing(tmp_path):
    out = tmp_path / "run"
    proc, marks = _start(tmp_path, "slow_policy_slow_npz",
                         ["run", "paper-fig3", "--steps", "100000", "--out", str(out), "--quiet"])
    _wait_for(proc, marks / "stepping")
    proc.send_signal(signal.SIGINT)  # first Ctrl-C: ends the episode
    _wait_for(proc, marks / "writing")
    proc.send_signal(signal.SIGINT)  # second Ctrl-C: while trajectory.npz is written
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "finishing writing the outputs" in err
    m = check_run_outputs(out)
    assert m["interrupted"] is True and m["steps"] >= 2
    assert not (out / "animation.gif").exists()


@POSIX
def test_subprocess_sigterm_in_the_episode_ends_like_ctrl_c(tmp_path):
    out = tmp_path / "run"
    proc, marks = _start(tmp_path, "slow_policy", ["run", "paper-fig3", "--steps", "100000", "--out", str(out),
                                                   "--quiet"])
    _wait_for(proc, marks / "stepping")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert check_run_outputs(out)["interrupted"] is True


@POSIX
def test_subprocess_sigterm_during_the_gif(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "paper-fig3", "--steps", "3", "--out", str(out), "--quiet"]) == 0
    previous_gif = (out / "animation.gif").read_bytes()
    proc, marks = _start(tmp_path, "slow_gif", ["run", "paper-fig3", "--steps", "6", "--out", str(out), "--quiet"])
    _wait_for(proc, marks / "gif")
    assert temp_files(out) != []  # the partial GIF is there, under its temporary name
    check_run_outputs(out, steps=6, no_temp=False)  # the metrics are complete before the figures
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert temp_files(out) == []
    assert (out / "animation.gif").read_bytes() == previous_gif
    check_run_outputs(out, steps=6)


# ---------------------------------------------------------------------------------- strict JSON
def test_json_writer_maps_non_finite_to_null(tmp_path):
    data = {
        "inf": math.inf, "ninf": -math.inf, "nan": math.nan, "np_nan": np.float32("nan"),
        "np_inf": np.float64(np.inf), "arr": np.array([1.0, np.inf, np.nan]), "int": np.int64(3),
        "bool": np.bool_(True), "nested": ({"x": [np.inf, 2.5]},), "ok": 1.5,
    }
    write_json_atomic(tmp_path / "a.json", data)
    got = strict_loads((tmp_path / "a.json").read_text())
    assert got == {"inf": None, "ninf": None, "nan": None, "np_nan": None, "np_inf": None,
                   "arr": [1.0, None, None], "int": 3, "bool": True, "nested": [{"x": [None, 2.5]}], "ok": 1.5}
    assert "Infinity" not in dumps_strict({"a": float("inf")})


def test_one_vehicle_outputs_are_strict_json(tmp_path, capsys):
    sc = one_vehicle_yaml(tmp_path / "one.yaml")
    out = tmp_path / "run"
    assert main(["run", str(sc), "--steps", "3", "--out", str(out), "--quiet", "--render", "none"]) == 0
    m = strict_loads((out / "metrics.json").read_text())
    assert m["min_separation"] is None  # one vehicle: no pair, no separation
    assert "min separation -" in capsys.readouterr().out
    assert main(["evaluate", str(sc), "--episodes", "2", "--out", str(tmp_path / "eval"), "--quiet"]) == 0
    assert main(["benchmark", "--scenarios", str(sc), "--policies", "voronoi,greedy", "--episodes", "2",
                 "--steps", "3", "--out", str(tmp_path / "bench"), "--quiet"]) == 0
    written = sorted(tmp_path.rglob("*.json"))
    assert {p.name for p in written} == {"metrics.json", "results.json"} and len(written) == 3
    for p in written:
        strict_loads(p.read_text())
    results = strict_loads((tmp_path / "bench" / "results.json").read_text())
    assert all(r["min_separation_min"] is None for r in results)


# ---------------------------------------------------------------------------------- output paths
def test_safe_component():
    for name in ["../../../x", "..", ".", "a/b", "a\\b", "ppo:../../x", "-rf", "", " ", "x\0y", "é/ü"]:
        s = safe_component(name)
        assert s and "/" not in s and "\\" not in s and ".." not in s and "\0" not in s
        assert not s.startswith((".", "-"))
        assert Path(s).name == s and len(Path(s).parts) == 1
    assert safe_component("paper-fig3") == "paper-fig3"
    assert safe_component("random+filter") == "random+filter"


def test_default_run_dir_is_one_folder_under_runs():
    for scen, pol in [("../../../x", "voronoi"), ("paper-fig3", "ppo:../../x"), ("/etc/passwd", "ppo:/a/b.zip"),
                      ("..", "..")]:
        d = default_run_dir(scen, pol, 0)
        assert d.parent == Path("runs") and ".." not in d.name and not d.name.startswith(".")
    assert default_run_dir("paper-fig3", "voronoi", 3) == Path("runs/paper-fig3-voronoi-seed3")


def test_scenario_name_with_dots_stays_under_runs(tmp_path, monkeypatch):
    work = tmp_path / "a" / "b" / "c" / "work"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    sc = one_vehicle_yaml(work / "evil.yaml", name="../../../x", count=2)
    assert main(["run", str(sc), "--steps", "2", "--quiet", "--render", "none"]) == 0
    made = [p for p in tmp_path.rglob("*") if p.is_file() and p != sc]
    assert made, "the run wrote nothing"
    runs = (work / "runs").resolve()
    for p in made:
        assert p.resolve().parent.parent == runs, p
    strict_loads(next(p for p in made if p.name == "metrics.json").read_text())


def test_benchmark_file_names_from_scenario_names_stay_in_the_folder(tmp_path):
    sc = one_vehicle_yaml(tmp_path / "evil.yaml", name="../../../x", count=2)
    out = tmp_path / "deep" / "bench"
    assert main(["benchmark", "--scenarios", str(sc), "--policies", "voronoi", "--episodes", "1", "--steps", "2",
                 "--out", str(out), "--quiet"]) == 0
    made = [p for p in tmp_path.rglob("*") if p.is_file() and p != sc]
    assert all(p.parent == out for p in made), made
    assert any(p.name.startswith("trajectories_") for p in made)


# ---------------------------------------------------------------------------------- huge goal region
def _view(goal_radius, goal=(8.0, 8.0)):
    return {"bounds": (0.0, 0.0, 10.0, 10.0), "goal": np.asarray(goal, float), "goal_radius": goal_radius,
            "obstacles": [], "radius": 0.1}


def test_circle_in_box_is_clipped():
    from voroflock_env.render import circle_in_box

    box = (0.0, 0.0, 10.0, 10.0)
    assert circle_in_box((5, 5), 1e9, box) == []  # encloses the box
    assert circle_in_box((50, 50), 1.0, box) == []  # misses it
    assert circle_in_box((5, 5), float("inf"), box) == []
    (full,) = circle_in_box((5, 5), 2.0, box)
    assert np.allclose(np.hypot(full[:, 0] - 5, full[:, 1] - 5), 2.0)
    for centre, r in [((8, 8), 5.0), ((1e6, 5), 1e6 - 5), ((8, 8), 11.0)]:
        arcs = circle_in_box(centre, r, box)
        assert arcs
        for a in arcs:
            assert len(a) <= 2000
            assert np.allclose(np.hypot(a[:, 0] - centre[0], a[:, 1] - centre[1]), r, rtol=1e-9)
            assert (a >= -1e-6).all() and (a <= 10 + 1e-6).all()


@pytest.mark.parametrize("goal_radius", [1e9, 1e12])
def test_huge_goal_radius_draws_fast(tmp_path, goal_radius):
    from voroflock_env.render import Renderer, save_animation, save_snapshots

    traj = np.tile(np.array([[[2.0, 2.0], [3.0, 3.0]]]), (5, 1, 1))
    t0 = time.monotonic()
    save_snapshots(tmp_path / "s.png", traj, _view(goal_radius))
    save_animation(tmp_path / "a.gif", traj, _view(goal_radius), max_frames=3, size_px=64)
    r = Renderer(size_px=64)
    try:
        frame = r.draw(dict(_view(goal_radius), positions=traj[0]))
    finally:
        r.close()
    assert frame.shape == (64, 64, 3)
    assert time.monotonic() - t0 < 60.0  # was minutes (Agg rasterizing a giant circle)
    assert (tmp_path / "s.png").stat().st_size > 0 and (tmp_path / "a.gif").stat().st_size > 0


def test_run_with_huge_goal_radius_finishes(tmp_path, capsys):
    # the scenario limits refuse a goal radius beyond the map's diagonal at once (one line) ...
    sc = one_vehicle_yaml(tmp_path / "big.yaml", goal_radius=1e9, count=2)
    t0 = time.monotonic()
    assert main(["run", str(sc), "--steps", "3", "--out", str(tmp_path / "no"), "--quiet"]) == 2
    assert time.monotonic() - t0 < 60.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "goal_radius" in err[0]
    # ... and the largest one they accept (the whole map) runs and draws
    sc = one_vehicle_yaml(tmp_path / "whole.yaml", goal_radius=14.0, count=2)
    out = tmp_path / "run"
    t0 = time.monotonic()
    assert main(["run", str(sc), "--steps", "3", "--out", str(out), "--quiet"]) == 0
    assert time.monotonic() - t0 < 120.0
    assert (out / "snapshots.png").exists() and (out / "animation.gif").exists()
    check_run_outputs(out)
