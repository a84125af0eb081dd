"""Smoke tests of every CLI command with a tiny budget, and its error handling."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from baselines.cli import main


def test_run_writes_all_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "paper-fig3", "--steps", "6", "--out", str(out), "--quiet"])
    assert rc == 0
    for name in ("metrics.json", "trajectory.npz", "scenario.yaml", "snapshots.png", "animation.gif"):
        assert (out / name).stat().st_size > 0, name
    m = json.loads((out / "metrics.json").read_text())
    for key in ("collisions", "min_separation", "min_clearance", "goal_fraction", "gathered", "steps", "steps_to_gather", "nav_increases"):
        assert key in m
    assert m["steps"] == 6 and m["collisions"] == 0
    t = np.load(out / "trajectory.npz")
    assert t["positions"].shape == (7, 20, 2) and t["positions"].dtype == np.float64
    assert t["headings"].shape == (7, 20) and t["goal"].shape == (2,)
    assert float(t["vehicle_radius"]) == 0.1 and float(t["dt"]) == 1.0
    # the resolved scenario reloads and validates
    assert main(["check", str(out / "scenario.yaml")]) == 0
    assert "steps 6" in capsys.readouterr().out


def test_run_without_render_and_with_overrides(tmp_path):
    out = tmp_path / "r"
    rc = main(["run", "corridor", "--policy", "greedy", "--seed", "3", "--steps", "4", "--render", "none",
               "--set", "controller.u_max=0.2", "--out", str(out), "--quiet"])
    assert rc == 0
    assert not (out / "animation.gif").exists()
    assert "u_max: 0.2" in (out / "scenario.yaml").read_text()


def test_evaluate_writes_metrics_and_table(tmp_path, capsys):
    rc = main(["evaluate", "paper-fig4", "random", "--policy", "voronoi", "--episodes", "2", "--seed", "5",
               "--set", "episode.max_steps=8", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    report = json.loads((tmp_path / "metrics.json").read_text())
    assert set(report["scenarios"]) == {"paper-fig4", "random"}
    agg = report["scenarios"]["random"]["aggregate"]
    assert agg["collisions"]["n"] == 2 and len(agg["collisions"]["ci95"]) == 2
    table = capsys.readouterr().out
    assert table.startswith("| scenario |") and "paper-fig4" in table


def test_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    text = capsys.readouterr().out
    for name in ("paper-fig3", "paper-fig4", "corridor", "two-gaps", "u-trap", "forest", "random"):
        assert name in text
    assert "car-random" in text and "car-paper-fig6" not in text
    assert "families" in text and "heldout-gaps" in text and "car-heldout-trap" in text


def test_listing_into_a_closed_pipe_is_quiet():
    """``voroflock scenarios | head -1``: the reader leaves early; no traceback, status 0."""
    code = "import sys; from baselines.cli import main; sys.exit(main(['scenarios']))"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_benchmark_on_a_car_variant_writes_the_car_table(tmp_path, capsys):
    rc = main(["benchmark", "--scenarios", "car-paper-fig4", "--policies", "voronoi:paper,voronoi:car,voronoi:car-queue",
               "--episodes", "1", "--steps", "2", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    doc = (tmp_path / "results.md").read_text()
    assert "## Cars" in doc and "| voronoi:car | car-paper-fig4 |" in doc
    assert "| voronoi:car-queue | car-paper-fig4 |" in doc
    records = json.loads((tmp_path / "results.json").read_text())
    records = records["records"] if isinstance(records, dict) else records
    for r in records:
        m = r["episode_metrics"][0]
        assert r["dynamics"] == "car" and m["crashes"] == 0 and m["car_contacts"] == 0
        assert 0.0 <= m["stood_fraction"] <= 1.0 and m["left_safe_set_fraction"] == 0.0
    assert "car-steps standing" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["check", "/nonexistent/file.yaml"], "no such"),
        (["run", "no-such-scenario", "--steps", "2"], "no-such-scenario"),
        (["run", "--policy", "nope", "--steps", "2"], "policy"),
        (["run", "--steps", "0"], "--steps"),
        (["run", "--set", "controller.d"], "KEY=VALUE"),
        (["run", "--set", "controller.d=-1", "--steps", "2"], "controller.d"),
        (["evaluate", "paper-fig3", "--episodes", "0"], "--episodes"),
        (["run", "--bogus-flag"], "bogus"),
    ],
)
def test_user_errors_exit_2_with_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err


def test_bad_scenario_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nmap: {bounds: [0, 0, 10], goal: [1, 1]}\n")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(bad) in err and len(err.splitlines()) == 1


def test_interrupted_run_keeps_valid_outputs(tmp_path, monkeypatch):
    import baselines.policies.registry as registry
    from baselines.policies import VoronoiPolicy

    class Interrupting(VoronoiPolicy):
        calls = 0

        def predict(self, observations):
            Interrupting.calls += 1
            if Interrupting.calls > 3:
                raise KeyboardInterrupt
            return super().predict(observations)

    monkeypatch.setitem(registry.POLICIES, "voronoi", registry.PolicyEntry("voronoi", lambda seed=None: Interrupting(), ""))
    out = tmp_path / "int"
    assert main(["run", "paper-fig3", "--steps", "50", "--out", str(out), "--quiet"]) == 130
    t = np.load(out / "trajectory.npz")
    assert t["positions"].shape[0] == 4  # the start and the 3 steps done
    m = json.loads((out / "metrics.json").read_text())
    assert m["interrupted"] is True and m["steps"] == 3


def test_console_entry_point_runs():
    r = subprocess.run([sys.executable, "-m", "baselines.cli", "scenarios"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "paper-fig3" in r.stdout
    r = subprocess.run([sys.executable, "-m", "baselines.cli", "check", "/no/such.yaml"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_version_prints_the_package_version(capsys):
    from voroflock_env import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"voroflock {__version__}"
