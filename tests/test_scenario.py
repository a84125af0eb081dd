"""Scenario files: loading, validation messages, round trips, start sampling, random maps."""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

from voroflock_env.errors import ConfigError
from voroflock_env.scenario import (
    DYNAMICS_MODELS,
    ControllerSpec,
    Scenario,
    builtin_names,
    builtin_path,
    generate_random_scenario,
    load_scenario,
    parse_scenario,
)

ROOT = Path(__file__).resolve().parents[1]
BUILTINS = ["paper-fig3", "paper-fig4", "paper-fig6", "corridor", "two-gaps", "u-trap", "forest", "random", "stars",
            "families", "heldout-gaps", "heldout-corridor", "heldout-trap", "heldout-forest", "heldout-mixed"]

# A small valid scenario to break in the negative tests.
BASE = {
    "name": "t",
    "map": {
        "bounds": [0.0, 0.0, 10.0, 10.0],
        "goal": [8.0, 8.0],
        "obstacles": [[[4, 4], [6, 4], [6, 6], [5, 5.2], [4, 6]]],
    },
    "vehicles": {"count": 3, "radius": 0.1, "start": {"positions": [[1, 1], [2, 1], [1, 2]]}},
    "controller": {"d": 1.0, "R": 3.0, "k": 1.0, "u_max": 0.3},
    "dynamics": {"model": "integrator"},
    "episode": {"max_steps": 100, "goal_radius": 2.0},
}


def _copy(d):
    return yaml.safe_load(yaml.safe_dump(d))


def _set(data, dotted, value):
    node = data
    parts = dotted.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    if value is _DELETE:
        del node[parts[-1]]
    else:
        node[parts[-1]] = value
    return data


_DELETE = object()


def _write(tmp_path, data, name="bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data), encoding="utf-8")
    return path


def _assert_bad(tmp_path, data, field, match):
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{path}: "), msg
    if field is not None:
        assert f": {field}" in msg, msg
    assert __import__("re").search(match, msg), msg
    return msg


# ----------------------------------------------------------------------------- built-ins


def test_builtin_names():
    assert sorted(builtin_names()) == sorted(BUILTINS)


def test_car_variants_of_every_integrator_builtin():
    """``car-NAME``: the same map, goal and controller (with the 8-connected f) with waypoint-mode
    cars whose radius covers the body, a start lattice that fits them, 1.5x the step budget; saved, it reloads as
    the same scenario; a start realised from it is valid for its radius."""
    from voroflock_env.dynamics.car_params import CarParams
    from voroflock_env.scenario import CAR_CONNECTIVITY, car_variant_names

    names = car_variant_names()
    integrators = [n for n in BUILTINS if load_scenario(n).dynamics.model == "integrator"]
    assert names == sorted("car-" + n for n in integrators)
    for name in names:
        base, car = load_scenario(name[4:]), load_scenario(name)
        assert car.name == name and car.dynamics.model == "car" and car.dynamics.action == "waypoint"
        assert car.vehicles.radius >= CarParams().footprint_radius
        assert car.controller == dataclasses.replace(base.controller, connectivity=CAR_CONNECTIVITY)
        assert car.procedural == base.procedural
        if base.procedural is None:
            assert car.map == base.map
        assert car.episode.max_steps == int(np.ceil(1.5 * base.episode.max_steps))
        if car.vehicles.start.spacing is not None:
            assert car.vehicles.start.spacing >= 2 * car.vehicles.radius + 0.1 - 1e-9
        concrete = car.realize(np.random.default_rng(3))
        p = np.asarray(concrete.sample_start(np.random.default_rng(4)), float)
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
        assert d.min() >= 2 * car.vehicles.radius
    assert parse_scenario(load_scenario("car-corridor").to_dict(), "<dict>") == load_scenario("car-corridor")


@pytest.mark.parametrize("spec", ["car-paper-fig6", "car-nope", "car-"])
def test_bad_car_variant_names_are_one_line_errors(spec):
    with pytest.raises(ConfigError) as err:
        load_scenario(spec)
    assert "\n" not in str(err.value) and repr(spec)[1:-1] in str(err.value)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_round_trips(name, tmp_path):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.description
    again = parse_scenario(sc.to_dict(), "<dict>")
    assert again == sc
    path = sc.save(tmp_path / f"{name}.yaml")
    assert load_scenario(path) == sc
    assert load_scenario(str(path)) == sc
    assert pickle.loads(pickle.dumps(sc)) == sc
    rng = np.random.default_rng(1)
    concrete = sc.realize(rng)
    assert concrete.procedural is None and concrete.map is not None
    p = concrete.sample_start(rng)
    assert p.shape == (sc.vehicles.count, 2) and p.dtype == np.float64
    _assert_valid_start(concrete, p)


def test_builtins_load_from_package_resources():
    root = importlib.resources.files("voroflock_env") / "scenarios"
    names = sorted(p.name for p in root.iterdir() if p.name.endswith(".yaml"))
    assert names == sorted(f"{n}.yaml" for n in BUILTINS)
    for n in BUILTINS:
        data = yaml.safe_load((root / f"{n}.yaml").read_text(encoding="utf-8"))
        assert parse_scenario(data, n) == load_scenario(n)
        assert str(builtin_path(n)) == load_scenario(n).source


def test_configs_scenarios_path_exists():
    for n in BUILTINS:
        assert load_scenario(ROOT / "configs" / "scenarios" / f"{n}.yaml") == load_scenario(n)


def test_paper_fig3_matches_figure_script():
    sc = load_scenario("paper-fig3")
    assert sc.map.bounds == (0.0, 0.0, 30.0, 30.0)
    assert sc.map.goal == (27.0, 27.0)
    expected = [
        [[9, 12], [11, 9], [14, 8.5], [16, 10], [15, 12], [17, 14], [14, 16.5], [11, 16]],
        [[3, 18], [8, 17], [8.5, 19], [5, 19.5], [5.5, 22], [9, 22.5], [8, 24], [2.5, 23]],
        [[19, 4], [24, 3], [25, 7], [22, 6], [21, 9], [18, 8]],
        [[21, 13], [25, 12], [26, 15], [24, 14.5], [23, 17], [21, 16]],
    ]
    assert [[list(p) for p in o.shell] for o in sc.map.obstacles] == expected
    a, b = np.meshgrid(np.arange(5), np.arange(4))
    start = np.stack([a + 0.5 * (b % 2), b * math.sqrt(3) / 2], -1).reshape(-1, 2) * 0.8 + (1.5, 1.5)
    np.testing.assert_array_equal(sc.sample_start(np.random.default_rng(0)), start)
    c = sc.controller
    assert (c.d, c.R, c.k, c.u_max, c.epsilon) == (1.0, 3.0, 1.0, 0.3, 1e-9)
    assert (sc.vehicles.radius, sc.episode.max_steps, sc.episode.goal_radius) == (0.1, 900, 3.0)


def test_paper_fig4_start():
    sc = load_scenario("paper-fig4")
    p = sc.sample_start(np.random.default_rng(0))
    assert p.shape == (20, 2)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(20) * 1e9
    np.testing.assert_allclose(d.min(axis=1), 2.0)
    assert sc.controller.d == 2.0 and sc.controller.u_max == 0.5 and sc.map.goal == (4.0, 46.0)


# ----------------------------------------------------------------------------- API


def test_dict_and_scenario_inputs():
    sc = load_scenario(_copy(BASE))
    assert sc.source == "<dict>"
    assert load_scenario(sc) is sc
    assert sc.controller.epsilon == 1e-9 and sc.controller.grid_resolution == 0.1
    assert sc.reward.goal == 10.0 and sc.observation.neighbours == 6
    assert sc.to_dict()["vehicles"]["start"]["positions"][0] == [1.0, 1.0]
    assert isinstance(sc.to_dict()["vehicles"]["start"]["positions"][0][0], float)
    assert "source" not in sc.to_dict() and "procedural" not in sc.to_dict()


def test_params_and_navigation_function():
    sc = load_scenario(_copy(BASE))
    params = sc.controller.params(sc.vehicles.radius)
    assert (params.d, params.R, params.radius, params.n_rays) == (1.0, 3.0, 0.1, 64)
    nav = sc.navigation_function()
    assert nav.inflation == 0.1 and nav.resolution == 0.1 and nav.connectivity == 4
    assert nav is not sc.navigation_function()          # fresh (the NF is mutable)
    assert np.isfinite(nav.value(np.array([[1.0, 1.0]]))).all()


def test_obstacle_polygon_oriented_and_holes():
    data = _copy(BASE)
    data["map"]["obstacles"] = [{"shell": [[2, 6], [2, 9], [5, 9], [5, 6]],      # clockwise
                                 "holes": [[[3, 7], [4, 7], [4, 8], [3, 8]]]}]
    sc = load_scenario(data)
    poly = sc.map.polygons()[0]
    assert poly.exterior.is_ccw and not poly.interiors[0].is_ccw
    assert poly.area == pytest.approx(9.0 - 1.0)
    assert parse_scenario(sc.to_dict()) == sc


def test_with_overrides():
    sc = load_scenario("paper-fig3")
    new = sc.with_overrides({"episode.max_steps": "50", "controller.d": 1.5, "reward.goal": "2.5",
                             "controller.epsilon": "1e-12"})
    assert new.episode.max_steps == 50 and new.controller.d == 1.5 and new.reward.goal == 2.5
    assert new.controller.epsilon == 1e-12
    assert sc.episode.max_steps == 900            # unchanged
    reg = sc.with_overrides({"vehicles.start.positions": "null",
                             "vehicles.start.region": "[1, 1, 6, 6]", "vehicles.start.spacing": 0.7,
                             "vehicles.count": "10"})
    assert reg.vehicles.count == 10 and reg.sample_start(np.random.default_rng(0)).shape == (10, 2)
    with pytest.raises(ConfigError, match=r"episode\.max_steps: expected a positive integer, got -3"):
        sc.with_overrides({"episode.max_steps": "-3"})
    with pytest.raises(ConfigError, match=r"controller\.dd: unknown key"):
        sc.with_overrides({"controller.dd": "1"})
    with pytest.raises(ConfigError, match=r"vehicles\.start\.positions: expected exactly"):
        sc.with_overrides({"vehicles.count": 10})
    with pytest.raises(ConfigError, match=r"name\.x: name is not a section"):
        sc.with_overrides({"name.x": 1})


def test_unknown_builtin_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown scenario 'nope'.*paper-fig3"):
        load_scenario("nope")
    with pytest.raises(ConfigError, match=r"missing\.yaml: no such scenario file"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match=r"\.yaml/\.yml"):
        load_scenario(tmp_path / "x.json")


def test_save_is_atomic_and_leaves_no_temp(tmp_path):
    sc = load_scenario("corridor")
    path = sc.save(tmp_path / "c.yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]
    assert yaml.safe_load(path.read_text())["name"] == "corridor"


# ----------------------------------------------------------------------------- negative cases


def test_malformed_yaml(tmp_path):
    _assert_bad(tmp_path, "name: x\nmap: [1, 2\nvehicles: 3\n", None, r"malformed YAML: .* line \d+")


def test_duplicate_key(tmp_path):
    _assert_bad(tmp_path, "name: x\nname: y\n", None, r"malformed YAML: found duplicate key 'name'.*line 2")


def test_top_level_not_mapping(tmp_path):
    _assert_bad(tmp_path, "- 1\n- 2\n", None, r"expected a mapping at the top level")
    _assert_bad(tmp_path, "", None, r"expected a mapping at the top level, got an empty file")


BAD_CASES = [
    # (dotted field, value or _DELETE, field named in the message, regex)
    ("colour", "red", "colour", r"unknown key 'colour' \(allowed in the top level: name, map"),
    ("controller.gain", 1, "controller.gain", r"unknown key 'gain'.*d, R, k, u_max"),
    ("episode", _DELETE, "episode", r"missing required key"),
    ("controller.u_max", _DELETE, "controller.u_max", r"missing required key"),
    ("vehicles.count", -3, "vehicles.count", r"expected a positive integer, got -3"),
    ("vehicles.count", 2.5, "vehicles.count", r"expected a positive integer, got 2.5"),
    ("vehicles.count", True, "vehicles.count", r"expected a positive integer, got True"),
    ("vehicles.radius", True, "vehicles.radius", r"expected a number, got True"),
    ("vehicles.radius", "0.1", "vehicles.radius", r"expected a number, got '0.1'"),
    ("controller.d", float("inf"), "controller.d", r"expected a finite number"),
    ("controller.k", float("nan"), "controller.k", r"expected a finite number"),
    ("controller.d", 0.15, "controller.d", r"expected > 2·vehicles\.radius = 0\.2 m"),
    ("controller.n_rays", 4, "controller.n_rays", r"expected an integer >= 8"),
    ("controller.connectivity", 6, "controller.connectivity", r"expected 4 or 8"),
    ("controller.grid_resolution", 0.0, "controller.grid_resolution", r"expected a number > 0"),
    ("dynamics.model", "boat", "dynamics.model", r"expected one of " + ", ".join(DYNAMICS_MODELS)),
    ("dynamics.wheelbase", 1.0, "dynamics.wheelbase", r"unknown key"),  # a car key on an integrator
    ("dynamics.model", "car", "vehicles.radius", r"footprint circumradius"),
    ("episode.goal_radius", 0, "episode.goal_radius", r"expected a number > 0"),
    ("reward.collision", -1.0, "reward.collision", r"expected a number >= 0"),
    ("reward.bonus", 1.0, "reward.bonus", r"unknown key 'bonus'.*progress, formation"),
    ("observation.rays", -1, "observation.rays", r"expected a non-negative integer"),
    ("name", "", "name", r"expected a non-empty string"),
    ("map.bounds", [0, 0, 0, 10], "map.bounds", r"expected xmin < xmax and ymin < ymax"),
    ("map.bounds", [0, 0, 10], "map.bounds", r"4 numbers"),
    ("map.goal", [12, 5], "map.goal", r"expected a point inside map.bounds"),
    ("map.goal", [5, 4.5], "map.goal", r"lies inside map\.obstacles\[0\]"),
    ("map.goal", [6.05, 5.0], "map.goal", r"inside an obstacle inflated by the vehicle radius"),
    ("map.goal", [9.95, 5.0], "map.goal", r"within that radius of the map boundary"),
    ("map.obstacles", [[[1, 1], [2, 2], [1, 1]]], "map.obstacles[0]", r"at least 3 distinct vertices, got 2"),
    ("map.obstacles", [[[5, 5], [7, 5], [5, 7], [7, 7]]], "map.obstacles[0]", r"simple polygon.*Self-intersection"),
    ("map.obstacles", [[[5, 5], [6, 6], [7, 7]]], "map.obstacles[0]", r"invalid|zero-area"),
    ("map.obstacles", [[[8, 4], [11, 4], [11, 6]]], "map.obstacles[0]", r"must lie inside map\.bounds"),
    ("map.obstacles", [{"shell": [[4, 4], [6, 4], [6, 6], [4, 6]], "holes": [[[7, 7], [8, 7], [8, 8]]]}],
     "map.obstacles[0].holes[0]", r"inside the shell"),
    ("map.obstacles", [{"shell": [[4, 4], [6, 4], [6, 6], [4, 6]], "rings": []}],
     "map.obstacles[0].rings", r"unknown key"),
    ("map.obstacles", [[[4, 4], [6, 4], ["a", 6]]], "map.obstacles[0][2][0]", r"expected a number, got 'a'"),
    ("vehicles.start.positions", [[1, 1], [2, 1]], "vehicles.start.positions",
     r"expected exactly vehicles\.count = 3 points, got 2"),
    ("vehicles.start.positions", [[1, 1], [2, 1], [11, 2]], "vehicles.start.positions[2]",
     r"outside map\.bounds"),
    ("vehicles.start.positions", [[1, 1], [2, 1], [5, 4.5]], "vehicles.start.positions[2]",
     r"lies inside map\.obstacles\[0\]"),
    ("vehicles.start.positions", [[1, 1], [2, 1], [3.95, 5]], "vehicles.start.positions[2]",
     r"0\.05 m from map\.obstacles\[0\]: expected at least vehicles\.radius"),
    ("vehicles.start.positions", [[1, 1], [2, 1], [0.05, 2]], "vehicles.start.positions[2]",
     r"from the map boundary"),
    ("vehicles.start.positions", [[1, 1], [2, 1], [1.15, 1]], "vehicles.start.positions",
     r"positions\[0\] .* and positions\[2\] .* 0\.15 m apart: expected more than 2·vehicles\.radius"),
    ("vehicles.start.positions", [[1, 1], [2, 1], [3.85, 5]], "vehicles.start.positions[2]",
     r"not admissible for the navigation function.*grid"),
    ("vehicles.start", {"region": [1, 1, 3, 3]}, "vehicles.start.spacing", r"missing required key"),
    ("vehicles.start", {"positions": [[1, 1], [2, 1], [1, 2]], "region": [1, 1, 3, 3], "spacing": 0.5},
     "vehicles.start", r"got both"),
    ("vehicles.start", {}, "vehicles.start", r"got neither"),
    ("vehicles.start", {"region": [1, 1, 12, 3], "spacing": 0.5}, "vehicles.start.region",
     r"expected a rectangle inside map\.bounds"),
    ("vehicles.start", {"region": [1, 1, 1.4, 1.4], "spacing": 0.5}, "vehicles.start.region",
     r"only \d+ of vehicles\.count = 3 vehicles fit"),
    ("vehicles.start", {"region": [1, 1, 4, 4], "spacing": 0.2}, "vehicles.start.spacing",
     r"expected > 2·radius"),
]


@pytest.mark.parametrize("dotted,value,field,match", BAD_CASES,
                         ids=[f"{c[0]}={c[1]!r}"[:50] for c in BAD_CASES])
def test_bad_field(tmp_path, dotted, value, field, match):
    data = _set(_copy(BASE), dotted, value)
    _assert_bad(tmp_path, data, field, match)


def test_unreachable_start(tmp_path):
    data = _copy(BASE)
    # a closed box around (2, 8): the start inside it cannot reach the goal
    data["map"]["obstacles"].append({"shell": [[1, 7], [3, 7], [3, 9], [1, 9]],
                                     "holes": [[[1.3, 7.3], [2.7, 7.3], [2.7, 8.7], [1.3, 8.7]]]})
    data["vehicles"]["start"]["positions"][2] = [2.0, 8.0]
    _assert_bad(tmp_path, data, "vehicles.start.positions[2]", r"unreachable from map\.goal")


def test_goal_cut_off_from_starts(tmp_path):
    data = _copy(BASE)
    data["map"]["obstacles"].append({"shell": [[7, 7], [9, 7], [9, 9], [7, 9]],
                                     "holes": [[[7.3, 7.3], [8.7, 7.3], [8.7, 8.7], [7.3, 8.7]]]})
    _assert_bad(tmp_path, data, "vehicles.start.positions[0]", r"unreachable from map\.goal")


def test_dict_source_named():
    data = _set(_copy(BASE), "vehicles.count", 0)
    with pytest.raises(ConfigError, match=r"^<dict>: vehicles\.count: expected a positive integer"):
        load_scenario(data)


def test_procedural_rules(tmp_path):
    data = yaml.safe_load(builtin_path("random").read_text())
    bad = _copy(data)
    bad["map"] = BASE["map"]
    _assert_bad(tmp_path, bad, "map", r"not allowed together with 'procedural'")
    bad = _copy(data)
    bad["vehicles"]["start"] = {"region": [1, 1, 3, 3], "spacing": 0.6}
    _assert_bad(tmp_path, bad, "vehicles.start.region", r"unknown key")
    bad = _copy(data)
    bad["procedural"]["size"] = 5
    _assert_bad(tmp_path, bad, "procedural.size", r"large enough")
    bad = _copy(data)
    bad["procedural"]["obstacle_size"] = [3, 1]
    _assert_bad(tmp_path, bad, "procedural.obstacle_size", r"min <= max")
    bad = _copy(BASE)
    del bad["map"]
    _assert_bad(tmp_path, bad, "map", r"missing required key")
    template = load_scenario("random")
    with pytest.raises(ConfigError, match=r"procedural; call realize"):
        template.navigation_function()
    with pytest.raises(ConfigError, match=r"procedural; call realize"):
        template.sample_start(np.random.default_rng(0))


# ----------------------------------------------------------------------------- start sampling


def _assert_valid_start(sc: Scenario, p: np.ndarray):
    nav = sc.navigation_function()
    assert nav.is_admissible(p).all()
    assert np.isfinite(nav.value(p)).all()
    if len(p) > 1:
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
        assert d.min() > 2 * sc.vehicles.radius
    xmin, ymin, xmax, ymax = sc.vehicles.start.region or sc.map.bounds
    slack = 0.05 * (sc.vehicles.start.spacing or 0.0) + 1e-9
    assert (p[:, 0] >= xmin - slack).all() and (p[:, 0] <= xmax + slack).all()
    assert (p[:, 1] >= ymin - slack).all() and (p[:, 1] <= ymax + slack).all()


def test_sample_start_deterministic_and_valid():
    sc = load_scenario("forest")
    a = sc.sample_start(np.random.default_rng(3))
    b = sc.sample_start(np.random.default_rng(3))
    c = sc.sample_start(np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    for seed in range(10):
        p = sc.sample_start(np.random.default_rng(seed))
        _assert_valid_start(sc, p)
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
        assert d.min() >= 0.9 * sc.vehicles.start.spacing - 1e-9
    nav = sc.navigation_function()
    np.testing.assert_array_equal(sc.sample_start(np.random.default_rng(3), nav), a)


def test_sample_start_region_with_obstacle(tmp_path):
    data = _copy(BASE)
    data["vehicles"] = {"count": 12, "radius": 0.1, "start": {"region": [3, 3, 7, 7], "spacing": 0.6}}
    sc = load_scenario(data)
    poly = sc.map.polygons()[0]
    import shapely
    for seed in range(5):
        p = sc.sample_start(np.random.default_rng(seed))
        _assert_valid_start(sc, p)
        dist = shapely.distance(poly, shapely.points(p))
        assert dist.min() >= 2 * 0.1 + 0.3 - 0.05 * 0.6 - 1e-9


# ----------------------------------------------------------------------------- random maps


def test_generate_random_scenario_many_seeds():
    for seed in range(20):
        sc = generate_random_scenario(np.random.default_rng(seed), count=10)
        assert sc.procedural is None and len(sc.map.obstacles) >= 1
        assert parse_scenario(sc.to_dict()) == sc        # valid, goal reachable
        nav = sc.navigation_function()
        p = sc.sample_start(np.random.default_rng(seed))
        _assert_valid_start(sc, p)
        assert np.isfinite(nav.value(p)).all()
        for poly in sc.map.polygons():
            assert poly.is_valid


def test_generate_random_scenario_deterministic():
    a = generate_random_scenario(np.random.default_rng(5), count=8, size=16.0, n_obstacles=4)
    b = generate_random_scenario(np.random.default_rng(5), count=8, size=16.0, n_obstacles=4)
    c = generate_random_scenario(np.random.default_rng(6), count=8, size=16.0, n_obstacles=4)
    assert a == b and a != c
    assert a.map.bounds == (0.0, 0.0, 16.0, 16.0) and a.vehicles.count == 8


def test_realize_keeps_template_sections():
    template = load_scenario("random")
    template = template.with_overrides({"episode.max_steps": 123, "controller.d": 1.2,
                                        "reward.effort": 0.5, "vehicles.count": 7})
    a = template.realize(np.random.default_rng(11))
    b = template.realize(np.random.default_rng(11))
    assert a == b
    assert a.procedural is None and a.name == "random"
    assert a.vehicles.count == 7 and a.vehicles.radius == template.vehicles.radius
    assert a.vehicles.start.spacing == template.vehicles.start.spacing
    assert a.controller == template.controller and a.episode == template.episode
    assert a.reward == template.reward and a.observation == template.observation
    assert a.map.bounds == (0.0, 0.0, 20.0, 20.0)
    concrete = load_scenario("corridor")
    assert concrete.realize(np.random.default_rng(0)) is concrete


def test_generate_random_scenario_too_small():
    with pytest.raises(ConfigError, match=r"too small"):
        generate_random_scenario(np.random.default_rng(0), count=200, size=10.0)


def test_controller_spec_defaults():
    c = ControllerSpec(d=1.0, R=3.0, k=1.0, u_max=0.3)
    assert (c.epsilon, c.grid_resolution, c.n_rays, c.connectivity) == (1e-9, 0.1, 64, 4)


# ----------------------------------------------------------------------------- obstacle mixes


def test_procedural_shapes_mix_and_its_errors():
    sc = load_scenario("stars")
    assert sc.procedural.shapes == (("spiky_star", 1.0),)
    for seed in range(3):
        concrete = sc.realize(np.random.default_rng(seed))
        assert len(concrete.map.obstacles) == 5
        for o in concrete.map.obstacles:
            poly = shapely.Polygon(o.shell)
            # deep notches: the hull is much larger than the star
            assert poly.is_valid and poly.area < 0.75 * poly.convex_hull.area
    data = load_scenario("random").to_dict()
    assert "shapes" not in data["procedural"]                       # the default mix: old maps, draw for draw
    data["procedural"]["shapes"] = {"u": 1, "l": 0}
    mixed = parse_scenario(data, "mix.yaml")
    assert parse_scenario(mixed.to_dict()) == mixed
    for bad, why in (({"hexagon": 1}, "hexagon"), ({}, "empty"), ({"u": 0}, "positive weight"),
                     ({"u": -1}, "procedural.shapes.u"), ("u", "procedural.shapes")):
        data["procedural"]["shapes"] = bad
        with pytest.raises(ConfigError) as err:
            parse_scenario(data, "mix.yaml")
        assert str(err.value).startswith("mix.yaml: procedural.shapes") and why in str(err.value), str(err.value)
