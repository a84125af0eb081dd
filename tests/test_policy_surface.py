"""The policy surface: one ``voronoi`` policy with presets, adaptive defaults, deprecated aliases,
the ``+filter[:MODE]`` suffix, the ``policies`` table and the namespaced env id."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import voroflock_env
from baselines.cli import build_parser, main
from baselines.policies.registry import (
    DEPRECATED,
    POLICIES,
    make_policy,
    parse_policy,
    policy_names,
    policy_table,
)
from baselines.policies.scripted import VoronoiPolicy
from voroflock_env.errors import ConfigError
from voroflock_env.voronoi import ADAPTIVE, PRESETS, VoronoiOptions

ROOT = Path(__file__).resolve().parents[1]
SMALL_CARS = {"procedural": {"size": 14.0, "obstacles": 2}, "vehicles": {"count": 4}}


def _rollout(scenario, policy, seed, steps, **over):
    """The (steps+1, N, 2) positions of ``policy`` driving ``scenario`` from ``seed``."""
    env = voroflock_env.parallel_env(scenario, **over)
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed=seed)
    out = [env.unwrapped.positions]
    for _ in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step(policy.predict(obs))
        out.append(env.unwrapped.positions)
    return np.stack(out)


def test_at_most_six_base_names_and_help_names_them_all():
    assert len(policy_names()) <= 6
    assert not set(policy_names()) & set(DEPRECATED)
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for command in ("run", "evaluate", "benchmark"):
        text = sub.choices[command].format_help().replace("\n", " ")
        text = " ".join(text.split())
        for name in policy_names():
            assert name in text, (command, name)
        for preset in PRESETS:
            assert preset in text, (command, preset)


def test_policies_command_prints_the_registry_table(capsys):
    assert main(["policies"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split()[:2] == ["policy", "dynamics"]
    for spec, dyn, use in policy_table():
        assert any(line.startswith(spec) and use in line for line in lines), spec
    for old, new in DEPRECATED.items():
        assert any(line.startswith(old) and "deprecated" in line and new in line for line in lines)
    for preset in PRESETS:
        assert any(line.startswith(f"voronoi:{preset} ") for line in lines)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_makes_the_voronoi_policy_with_its_options(preset):
    pol = make_policy("voronoi", arg=preset)
    assert isinstance(pol, VoronoiPolicy) and pol.name == f"voronoi:{preset}"
    assert pol.options == PRESETS[preset].options
    assert make_policy(f"voronoi:{preset}").options == PRESETS[preset].options


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ConfigError) as err:
        parse_policy("voronoi:fast").make()
    msg = str(err.value)
    assert "'fast'" in msg and all(p in msg for p in PRESETS) and "\n" not in msg


@pytest.mark.parametrize("old", sorted(n for n in DEPRECATED if n.startswith("voronoi")))
def test_deprecated_voronoi_names_warn_and_run_their_preset(old):
    new = DEPRECATED[old]
    with pytest.warns(DeprecationWarning, match=f"'{old}' is deprecated: use '{new}'"):
        spec = parse_policy(old)
    assert (spec.name, spec.arg) == tuple(new.split(":"))
    car = "car" in old
    scenario = "car-random" if car else "forest"
    over = SMALL_CARS if car else {}
    with pytest.warns(DeprecationWarning):
        alias = make_policy(old)
    a = _rollout(scenario, alias, 3, 3 if car else 25, **over)
    b = _rollout(scenario, make_policy(new), 3, 3 if car else 25, **over)
    assert np.array_equal(a, b)


def test_deprecated_ppo_car_and_reach_suffix_warn():
    with pytest.warns(DeprecationWarning, match="'ppo-car' is deprecated: use 'ppo:car'"):
        spec = parse_policy("ppo-car")
    assert (spec.name, spec.arg, spec.filtered) == ("ppo", "car", False)
    with pytest.warns(DeprecationWarning, match=r"'\+reach' suffix is deprecated: use '\+filter:reach'"):
        spec = parse_policy("greedy+reach")
    assert spec.filtered and spec.filter_mode == "safe+reachable"
    with pytest.raises(ConfigError, match="deprecated and takes no argument"):
        parse_policy("voronoi-car:x")


def test_cli_prints_one_deprecation_line(tmp_path, capsys):
    rc = main(["run", "paper-fig3", "--policy", "voronoi-progress", "--steps", "2", "--render", "none",
               "--out", str(tmp_path / "r"), "--quiet"])
    assert rc == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "Deprecation" in line]
    assert lines == ["voroflock: DeprecationWarning: policy 'voronoi-progress' is deprecated: use 'voronoi:progress'"]


@pytest.mark.parametrize("scenario, over", [("forest", {}), ("car-random", SMALL_CARS)])
def test_bare_voronoi_adapts_to_the_dynamics(scenario, over):
    dyn = voroflock_env.parallel_env(scenario, **over).unwrapped.scenario.dynamics.model
    expect = ADAPTIVE[dyn]
    steps = 3 if dyn == "car" else 25
    bare = make_policy("voronoi")
    a = _rollout(scenario, bare, 11, steps, **over)
    assert bare.name == f"voronoi:{expect}" and bare.options == PRESETS[expect].options
    assert np.array_equal(a, _rollout(scenario, make_policy(f"voronoi:{expect}"), 11, steps, **over))
    # the same instance re-adapts when reused on the other dynamics
    other = "forest" if dyn == "car" else "car-random"
    _rollout(other, bare, 0, 1, **({} if other == "forest" else SMALL_CARS))
    assert bare.name == f"voronoi:{ADAPTIVE['integrator' if dyn == 'car' else 'car']}"


def test_bare_ppo_picks_the_shipped_model_by_dynamics():
    from baselines.policies.learned import SHIPPED_PPO

    pol = make_policy("ppo")
    for scenario, dyn in (("random", "integrator"), ("car-random", "car")):
        env = voroflock_env.parallel_env(scenario)
        obs, _ = env.reset(seed=0)
        pol.reset(env, seed=0)
        assert pol.active.path == SHIPPED_PPO[dyn][0] and pol.name == f"ppo:{dyn}"
        named = make_policy(f"ppo:{dyn}")
        named.reset(env, seed=0)
        a, b = pol.predict(obs), named.predict(obs)
        assert all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("suffix, scenario, mode", [
    ("+filter", "forest", "safe"), ("+filter", "car-forest", "safe+reachable"),
    ("+filter:safe", "car-forest", "safe"), ("+filter:reach", "forest", "safe+reachable"),
    ("+filter:progress", "forest", "safe+progress"),
])
def test_filter_suffix_adapts_or_chooses(suffix, scenario, mode):
    spec = parse_policy("greedy" + suffix)
    assert spec.filtered and spec.name == "greedy"
    env = spec.wrap_env(voroflock_env.parallel_env(scenario))
    assert isinstance(env, voroflock_env.SafetyFilter) and env.mode == mode
    assert spec.filter_mode_for(env.unwrapped.scenario) == mode


def test_bad_filter_mode_and_unknown_names():
    with pytest.raises(ConfigError, match="MODE one of safe, reach, progress"):
        parse_policy("greedy+filter:shield")
    with pytest.raises(ConfigError, match="voroflock policies"):
        parse_policy("nobody")
    with pytest.raises(ConfigError, match="takes no argument"):
        parse_policy("greedy:3")
    # '+filter' inside a model path is not a suffix
    assert not parse_policy("ppo:runs/a+filter_b/model.zip").filtered


def test_voronoi_options_are_validated():
    for bad in (dict(step_gain=3.0), dict(progress="fast"), dict(yield_gap=-1.0), dict(hold=True),
                dict(car_aware=True, hold=True), dict(turn=True), dict(car_aware="yes")):
        with pytest.raises(ConfigError, match="VoronoiOptions"):
            VoronoiOptions(**bad)
    with pytest.raises(ConfigError, match="preset or options"):
        VoronoiPolicy("paper", options=VoronoiOptions())


def test_vector_env_voronoi_actions_take_the_presets():
    venv = voroflock_env.vector_env("random", num_envs=2)
    venv.reset(seed=4)
    envs = [voroflock_env.parallel_env("random") for _ in range(2)]
    for preset in ("paper", "progress", None):
        got = venv.voronoi_actions(preset)
        for k, env in enumerate(envs):
            obs, _ = env.reset(seed=4 + k)
            pol = VoronoiPolicy(preset)
            pol.reset(env, seed=4 + k)
            act = pol.predict(obs)
            assert np.array_equal(got[k], np.stack([act[a] for a in env.possible_agents]))
    with pytest.warns(DeprecationWarning, match="voronoi_actions"):
        old = venv.voronoi_actions(progress="descent", step_gain=1.5)
    assert np.array_equal(old, venv.voronoi_actions("progress"))


def test_namespaced_id_passes_the_parallel_api_test_and_the_old_id_warns():
    import pettingzoo
    from pettingzoo.test import parallel_api_test

    assert voroflock_env.ENV_ID == "voroflock/VoronoiFlock-v1"
    env = pettingzoo.make("parallel", voroflock_env.ENV_ID, scenario="random", max_cycles=5)
    assert env.metadata["name"] == voroflock_env.ENV_ID
    parallel_api_test(env, num_cycles=5)
    with pytest.warns(DeprecationWarning, match="'voroflock_v0' is deprecated"):
        old = pettingzoo.make("parallel", "voroflock_v0", scenario="random", max_cycles=5)
    a, _ = env.reset(seed=2)
    b, _ = old.reset(seed=2)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    with pytest.warns(DeprecationWarning):
        aec = pettingzoo.make("aec", "voroflock_v0", scenario="random")
    aec.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        pettingzoo.make("aec", voroflock_env.ENV_ID, scenario="random").reset(seed=0)


def test_no_source_file_over_800_lines():
    long = [(str(p.relative_to(ROOT)), n) for d in ("voroflock_env", "baselines") for p in (ROOT / d).rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 800]
    assert not long, long


def test_the_registry_holds_entries_with_a_use_when_line():
    for entry in POLICIES.values():
        assert entry.use_when and set(entry.dynamics) <= {"integrator", "car"}
