"""Hostile scenario files fail cleanly (issue 12): a one-line error, fast, in bounded memory.

Two parts:

* regression tests, one per case found on main (5,000-digit integers, YAML nested 3,000 deep,
  alias bombs, a 7,701² navigation grid, 10⁷ rays, goal_radius 1e9, a 5,000-spike polygon,
  car substeps and control_period of 10⁶, ...): ``voroflock check FILE`` exits 2 with one line
  ``voroflock: error: FILE: FIELD: ...`` naming the field, in well under 5 s; plus the limits'
  configuration (``VOROFLOCK_LIMITS``, ``limits=``);
* a hypothesis fuzz test: the built-in scenario files, loaded with ``yaml.safe_load`` and
  mutated (values of other types, huge/tiny/negative/NaN/inf magnitudes, 5,000-digit integers,
  deep nesting, alias bombs, long strings, polygons with many, degenerate, self-intersecting or
  duplicate vertices, overlapping obstacles, obstacles over the goal or the start, empty lists,
  deleted and unknown keys), written out and run through the CLI in-process (``check`` and
  ``run --steps 3``): exit status 0, or 2 with exactly one stderr line starting
  ``voroflock: error:`` and no traceback, each example within :data:`TIME_BOUND` seconds and
  the process' peak resident memory within :data:`MEMORY_BOUND` bytes of where the test began.
  Derandomized (the same examples on every run); ``FUZZ_EXAMPLES`` examples by default, more
  in the ``slow`` variant.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import resource
import sys
import time
import warnings
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from baselines.cli import main
from voroflock_env.errors import ConfigError
from voroflock_env.scenario import LIMITS_ENV, ScenarioLimits, load_scenario, parse_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "voroflock_env" / "scenarios"
BUILTINS = {p.stem: yaml.safe_load(p.read_text(encoding="utf-8")) for p in sorted(SCENARIO_DIR.glob("*.yaml"))}
#: The fuzzer's bases: every built-in but the held-out family templates, which are the
#: ``families`` generator with other ranges (``families`` is fuzzed, and the fuzzer rewrites
#: ranges anyway); five more procedural bases would make the long fuzz ~1.6x slower.
FUZZ_BASES = sorted(name for name in BUILTINS if not name.startswith("heldout-"))

#: Seconds one fuzz example (check + run) may take.
TIME_BOUND = 20.0
#: Bytes the process' peak resident memory may grow over a fuzz test.
MEMORY_BOUND = 500 * 2**20
#: Examples of the default fuzz test (0.05 to 2 s each: most are rejected at parse time), and of
#: the slow variant.
FUZZ_EXAMPLES = 200
FUZZ_EXAMPLES_SLOW = 1000


@pytest.fixture(autouse=True)
def _default_limits(monkeypatch):
    monkeypatch.delenv(LIMITS_ENV, raising=False)


def _maxrss() -> int:
    """Peak resident memory of this process so far, in bytes."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r if sys.platform == "darwin" else r * 1024


def _print_warning(message, category, filename, lineno, file=None, line=None):
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _cli(args) -> tuple[int, str]:
    """``voroflock ARGS`` in-process: (exit status, stderr).  Warnings go to stderr under
    Python's default filters, as in a real run (pytest would otherwise swallow them)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", category)
        warnings.showwarning = _print_warning
        rc = main([str(a) for a in args])
    return rc, err.getvalue()


def _assert_clean(rc: int, err: str, what: str) -> None:
    assert "Traceback" not in err, f"{what}: traceback:\n{err[-2000:]}"
    if rc == 0:
        return
    lines = err.strip().splitlines()
    assert rc == 2, f"{what}: exit status {rc}, stderr:\n{err[-2000:]}"
    assert len(lines) == 1 and lines[0].startswith("voroflock: error:"), f"{what}: stderr:\n{err[-2000:]}"


def _write(path: Path, data, raw: dict | None = None) -> Path:
    """``data`` as YAML; each placeholder string key of ``raw`` replaced by its raw YAML text."""
    text = yaml.safe_dump(data, default_flow_style=False, sort_keys=False, width=10**9)
    for key, value in (raw or {}).items():
        text = text.replace(f"'{key}'", value).replace(key, value)
    path.write_text(text, encoding="utf-8")
    return path


def _check_error(path: Path, field: str, *, bound: float = 5.0) -> str:
    """``voroflock check path`` fails with one line naming ``field``, within ``bound`` s."""
    t0 = time.perf_counter()
    rc, err = _cli(["check", path])
    dt = time.perf_counter() - t0
    _assert_clean(rc, err, str(path))
    assert rc == 2, f"expected an error, got rc 0 ({err})"
    line = err.strip()
    assert f"{path.name}: {field}" in line or f"{path}: {field}" in line, line
    assert len(line) < 1100, len(line)
    assert dt < bound, f"{dt:.1f} s: {line}"
    return line


def _spiky(n: int, centre=(20.0, 22.0), r_out=2.0, r_in=0.5) -> list:
    cx, cy = centre
    return [[cx + (r_out if i % 2 == 0 else r_in) * math.cos(2 * math.pi * i / n),
             cy + (r_out if i % 2 == 0 else r_in) * math.sin(2 * math.pi * i / n)] for i in range(n)]


def _bomb(levels: int = 9, width: int = 10) -> str:
    """A billion-laughs flow sequence: ``width ** levels`` items through nested aliases."""
    items = ["&a0 [" + ", ".join(["lol"] * width) + "]"]
    items += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]" for i in range(1, levels)]
    return "[" + ", ".join(items) + "]"


# ============================================================================ regressions

BIG = "9" * 5000


@pytest.mark.parametrize("section,key,field", [
    ("vehicles", "count", "vehicles.count"),
    ("controller", "d", "controller.d"),
    ("controller", "n_rays", "controller.n_rays"),
    ("episode", "max_steps", "episode.max_steps"),
    ("episode", "goal_radius", "episode.goal_radius"),
])
def test_5000_digit_integer(tmp_path, section, key, field):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d[section][key] = "__BIG__"
    line = _check_error(_write(tmp_path / "big.yaml", d, {"__BIG__": BIG}), field)
    assert "5,000 digits" in line


def test_5000_digit_integer_negative_and_in_a_point(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["map"]["goal"] = ["__BIG__", 27]
    _check_error(_write(tmp_path / "g.yaml", d, {"__BIG__": "-" + BIG}), "map.goal[0]")
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["name"] = "__BIG__"
    assert "digits" in _check_error(_write(tmp_path / "n.yaml", d, {"__BIG__": BIG}), "name")


def test_huge_int_as_a_key_and_in_dict_input():
    # a Python int too long for str(): the messages must not format it
    data = copy.deepcopy(BUILTINS["paper-fig3"])
    data["vehicles"]["count"] = 10 ** 5000
    with pytest.raises(ConfigError, match=r"vehicles.count: <an integer of 5,001 digits>, more than"):
        parse_scenario(data, "x")
    data = copy.deepcopy(BUILTINS["paper-fig3"])
    data["controller"][10 ** 5000] = 1
    with pytest.raises(ConfigError, match=r"controller: keys must be strings, got <an integer of 5,001"):
        parse_scenario(data, "x")


@pytest.mark.parametrize("text,line_no", [
    ("name: " + "[" * 3000 + "]" * 3000 + "\n", 1),
    ("name: x\nmap: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n", 2),
    ("name:\n" + "".join("  " * i + "-\n" for i in range(1, 1200)) + "  " * 1200 + "- x\n", 65),
])
def test_deep_nesting(tmp_path, text, line_no):
    p = tmp_path / "deep.yaml"
    p.write_text(text)
    line = _check_error(p, "YAML is nested more than 64 levels deep")
    assert f"at line {line_no}," in line and "yaml_depth" in line


def test_deep_nesting_in_dict_input_is_clean():
    v: list = []
    for _ in range(5000):
        v = [v]
    data = copy.deepcopy(BUILTINS["paper-fig3"])
    data["map"]["goal"] = v
    with pytest.raises(ConfigError, match=r"map.goal: expected a point \[x, y\], got \[\[\[\[\.\.\.\]\]\]\]$"):
        parse_scenario(data, "x")


@pytest.mark.parametrize("where", ["name", "map.goal", "controller.d", "top"])
def test_alias_bomb(tmp_path, where):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    if where == "top":
        text = "a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
            f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]\n" for i in range(1, 9))
        p = tmp_path / "bomb.yaml"
        p.write_text(text + _write(tmp_path / "x.yaml", d).read_text())
    else:
        section, _, key = where.partition(".")
        if key:
            d[section][key] = "__BOMB__"
        else:
            d[section] = "__BOMB__"
        p = _write(tmp_path / "bomb.yaml", d, {"__BOMB__": _bomb()})
    line = _check_error(p, "YAML has more than 1,000,000 nodes with aliases expanded", bound=2.0)
    assert "yaml_nodes" in line


def test_small_aliases_still_work(tmp_path):
    d = copy.deepcopy(BUILTINS["corridor"])
    text = _write(tmp_path / "a.yaml", d).read_text()
    text = text.replace("name: corridor\n", "").replace("description: ", "description: &desc ", 1)
    text = text.replace("  radius: 0.1\n", "  radius: &r 0.1\n", 1) + "name: *desc\n"
    p = tmp_path / "a.yaml"
    p.write_text(text)
    rc, err = _cli(["check", p])
    assert rc == 0, err
    assert load_scenario(p).name == d["description"]


def test_recursive_alias(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["map"]["goal"] = "__REC__"
    _check_error(_write(tmp_path / "r.yaml", d, {"__REC__": "&g [1, *g]"}), "YAML recursive alias *g")


def test_grid_7700_squared(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["map"]["bounds"] = [0.0, 0.0, 770.0, 770.0]
    line = _check_error(_write(tmp_path / "paper.yaml", d), "controller.grid_resolution")
    assert line == ("voroflock: error: " + str(tmp_path / "paper.yaml") + ": controller.grid_resolution: "
                    "the navigation grid of map.bounds [0, 0, 770, 770] at 0.1 m would have 59,305,401 "
                    "nodes (7,701 x 7,701), more than the cap of 4,000,000 (raise it with "
                    "VOROFLOCK_LIMITS=grid_nodes=...)")


@pytest.mark.parametrize("change,field", [
    ({"controller.grid_resolution": 1e-300}, "controller.grid_resolution"),
    ({"map.bounds": [-1e308, -1e308, 1e308, 1e308]}, "controller.grid_resolution"),
    ({"map.bounds": [0.0, 0.0, 30.0, 1e300]}, "controller.grid_resolution"),
])
def test_astronomical_grids(tmp_path, change, field):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    for key, value in change.items():
        section, k = key.split(".")
        d[section][k] = value
    _check_error(_write(tmp_path / "g.yaml", d), field)


def test_procedural_grid(tmp_path):
    d = copy.deepcopy(BUILTINS["random"])
    d["procedural"]["size"] = 5000.0
    line = _check_error(_write(tmp_path / "p.yaml", d), "controller.grid_resolution")
    assert "procedural.size" in line


@pytest.mark.parametrize("section,key,value,field,limit", [
    ("controller", "n_rays", 10**7, "controller.n_rays", "rays"),
    ("observation", "rays", 10**7, "observation.rays", "observation_rays"),
    ("observation", "neighbours", 10**7, "observation.neighbours", "neighbours"),
    ("episode", "max_steps", 10**9, "episode.max_steps", "max_steps"),
    ("vehicles", "count", 10**6, "vehicles.count", "vehicles"),
])
def test_counts(tmp_path, section, key, value, field, limit):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d.setdefault(section, {})[key] = value
    line = _check_error(_write(tmp_path / "c.yaml", d), field)
    assert f"{value:,}" in line and f"VOROFLOCK_LIMITS={limit}=" in line


def test_goal_radius_1e9(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["episode"]["goal_radius"] = 1e9
    line = _check_error(_write(tmp_path / "g.yaml", d), "episode.goal_radius")
    assert "at most the map diagonal 42.43 m" in line and "1e+09" in line


def test_goal_radius_up_to_the_diagonal_runs(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["episode"]["goal_radius"] = 42.0
    p = _write(tmp_path / "g.yaml", d)
    t0 = time.perf_counter()
    rc, err = _cli(["run", p, "--steps", "3", "--render", "none", "--quiet", "--out", tmp_path / "out"])
    assert rc == 0, err
    assert time.perf_counter() - t0 < 20


def test_5000_spike_polygon(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["map"]["obstacles"].append(_spiky(5000))
    line = _check_error(_write(tmp_path / "s.yaml", d), "map.obstacles[4]")
    assert "5,000 vertices in one obstacle, more than the cap of 1,000" in line


def test_total_vertices_and_obstacle_count(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig4"])
    d["map"]["obstacles"] = [_spiky(800, centre=(5 + 4.5 * (i % 10), 15 + 4.5 * (i // 10)), r_out=2.0, r_in=1.5)
                             for i in range(13)]
    line = _check_error(_write(tmp_path / "t.yaml", d), "map.obstacles[12]")
    assert "10,400 obstacle vertices in all, more than the cap of 10,000" in line
    d["map"]["obstacles"] = [[[1, 1], [2, 1], [2, 2]]] * 1001
    _check_error(_write(tmp_path / "t.yaml", d), "map.obstacles: 1,001 obstacles, more than the cap")
    d = copy.deepcopy(BUILTINS["random"])
    d["procedural"]["obstacles"] = 10**9
    _check_error(_write(tmp_path / "t.yaml", d), "procedural.obstacles")


def test_holes_count_in_the_obstacle_vertices(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig4"])
    d["map"]["obstacles"] = [{"shell": _spiky(600, centre=(20, 20), r_out=8, r_in=7),
                              "holes": [_spiky(500, centre=(20, 20), r_out=3, r_in=2.5)]}]
    line = _check_error(_write(tmp_path / "h.yaml", d), "map.obstacles[0].holes[0]")
    assert "1,100 vertices in one obstacle" in line


@pytest.mark.parametrize("key,value,field", [
    ("substeps", 10**6, "dynamics.substeps"),
    ("control_period", 10**6, "dynamics.control_period"),
    ("physics_dt", 1e-300, "dynamics.control_period"),
    ("action_repeat", 10**7, "dynamics.action_repeat"),
])
def test_car_physics_steps(tmp_path, key, value, field):
    d = copy.deepcopy(BUILTINS["paper-fig6"])
    d["dynamics"][key] = value
    line = _check_error(_write(tmp_path / "car.yaml", d), field)
    assert "pymunk steps per env step, more than the cap of 20,000" in line


def test_start_lattice(tmp_path):
    d = copy.deepcopy(BUILTINS["corridor"])
    d["vehicles"]["radius"] = 0.0
    d["vehicles"]["start"]["spacing"] = 1e-6
    line = _check_error(_write(tmp_path / "l.yaml", d), "vehicles.start.spacing")
    assert "start lattice" in line and "start_lattice" in line


def test_file_too_large(tmp_path):
    p = tmp_path / "huge.yaml"
    p.write_text("name: x\ndescription: '" + "x" * (5 * 2**20) + "'\n")
    line = _check_error(p, "the file is larger than the cap of 4,194,304 bytes")
    assert "yaml_bytes" in line


def test_long_strings_are_cut(tmp_path):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["controller"]["d"] = "y" * 100_000
    d["x" * 100_000] = 1
    line = _check_error(_write(tmp_path / "s.yaml", d), "x")
    assert len(line) < 1100


# ============================================================================ configuring the limits


def test_builtins_fit_far_inside_the_defaults():
    """Every built-in scenario needs at most 1/8 of each default cap it touches."""
    lim = ScenarioLimits()
    tight = ScenarioLimits(**{name: max(1, getattr(lim, name) // 8) for name in ScenarioLimits.names()})
    for name in BUILTINS:
        load_scenario(name, limits=tight)


def test_env_variable(tmp_path, monkeypatch):
    d = copy.deepcopy(BUILTINS["paper-fig3"])
    d["controller"]["n_rays"] = 5000
    p = _write(tmp_path / "r.yaml", d)
    _check_error(p, "controller.n_rays: 5,000 rays, more than the cap of 4,096")
    monkeypatch.setenv(LIMITS_ENV, "grid_nodes=20_000_000, rays=8192")
    assert _cli(["check", p])[0] == 0
    monkeypatch.setenv(LIMITS_ENV, "rays=4999")
    _check_error(p, "controller.n_rays: 5,000 rays, more than the cap of 4,999")


@pytest.mark.parametrize("text,match", [
    ("rayz=10", r"VOROFLOCK_LIMITS: unknown limit 'rayz' \(known: grid_nodes, rays, "),
    ("rays=-1", r"VOROFLOCK_LIMITS: rays: expected a positive integer, got '-1'"),
    ("rays=0", r"VOROFLOCK_LIMITS: rays: expected a positive integer, got '0'"),
    ("rays=1e6", r"VOROFLOCK_LIMITS: rays: expected a positive integer, got '1e6'"),
    ("rays", r"VOROFLOCK_LIMITS: expected key=value items separated by commas, got 'rays'"),
    ("rays=" + "9" * 5000, r"VOROFLOCK_LIMITS: rays: expected a positive integer, got '9999"),
])
def test_env_variable_errors(monkeypatch, text, match):
    monkeypatch.setenv(LIMITS_ENV, text)
    with pytest.raises(ConfigError, match=match):
        load_scenario("paper-fig3")
    rc, err = _cli(["check", "paper-fig3"])
    assert rc == 2 and err.startswith("voroflock: error: VOROFLOCK_LIMITS:") and len(err.splitlines()) == 1


def test_limits_keyword_is_kept(monkeypatch):
    lim = ScenarioLimits(rays=100)
    sc = load_scenario("paper-fig3", limits=lim)
    with pytest.raises(ConfigError, match=r"controller.n_rays: 128 rays, more than the cap of 100"):
        sc.with_overrides({"controller.n_rays": 128})
    assert load_scenario("paper-fig3").with_overrides({"controller.n_rays": 128}).controller.n_rays == 128
    # an explicit limits= wins over the variable
    monkeypatch.setenv(LIMITS_ENV, "rays=8")
    assert load_scenario("paper-fig3", limits=ScenarioLimits()).controller.n_rays == 64
    with pytest.raises(ConfigError, match="controller.n_rays: 64 rays, more than the cap of 8"):
        load_scenario("paper-fig3")
    with pytest.raises(ConfigError, match="ScenarioLimits.rays: expected a positive integer"):
        ScenarioLimits(rays=0)


def test_limits_reach_procedural_maps():
    import numpy as np

    sc = load_scenario("random", limits=ScenarioLimits(polygon_vertices=3))
    with pytest.raises(ConfigError, match=r"vertices in one obstacle, more than the cap of 3"):
        sc.realize(np.random.default_rng(0))


# ============================================================================ the fuzz test

NASTY_NUMBERS = [0, -1, -0.5, 1e-300, -1e300, 1e300, 1e9, 10**7, 2**63, 2**64 + 1, float("nan"),
                 float("inf"), float("-inf"), 0.5, 3, 1e-9, 7.7e3]
RAW = {
    "__BIG__": BIG,
    "__NEGBIG__": "-" + BIG,
    "__DEEP__": "[" * 2000 + "]" * 2000,
    "__DEEPMAP__": "{a: " * 500 + "1" + "}" * 500,
    "__BOMB__": _bomb(),
    "__REC__": "&rec [1, *rec]",
    "__MERGE__": "{<<: [{a: 1}, {b: 2}], c: 3}",
    "__TS__": "2001-12-14t21:59:43.10-05:00",
    "__BIN__": "!!binary aGVsbG8=",
    "__SET__": "!!set {a, b}",
    "__PYOBJ__": "!!python/object:os.system ls",
}

other_values = st.one_of(
    st.sampled_from(NASTY_NUMBERS),
    st.sampled_from(sorted(RAW)),
    st.sampled_from([None, True, False, "", "x" * 100_000, "ünïcode\n\t", [], {}, [[]], [1, 2, 3],
                     {"a": 1}, [[0.0, 0.0]], "1e-9", "0x10", "12:30:00", ".inf"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=20),
)


def _paths(node, prefix=()):
    """Every path into ``node`` (dict keys and list indices), the root included."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list) and len(node) <= 40:
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def _get(node, path):
    for p in path:
        node = node[p]
    return node


def _set(root, path, value):
    if not path:
        return value
    _get(root, path[:-1])[path[-1]] = value
    return root


def _polygon_mutants(d, rng_draw):
    """Polygons to put in the map: many, degenerate, self-intersecting, duplicate vertices, ..."""
    b = d["map"]["bounds"]
    gx, gy = d["map"]["goal"]
    start = d["vehicles"]["start"]
    sx, sy = (start["positions"][0] if "positions" in start else
              ((start["region"][0] + start["region"][2]) / 2, (start["region"][1] + start["region"][3]) / 2))
    cx, cy = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
    return {
        "spikes": _spiky(rng_draw(st.sampled_from([50, 999, 1001, 5000])), centre=(cx, cy), r_out=2.0, r_in=0.5),
        "collinear": [[cx, cy], [cx + 1, cy + 1], [cx + 2, cy + 2]],
        "one_point": [[cx, cy]] * 5,
        "bowtie": [[cx, cy], [cx + 2, cy + 2], [cx + 2, cy], [cx, cy + 2]],
        "duplicates": [[cx, cy], [cx, cy], [cx + 2, cy], [cx + 2, cy], [cx + 2, cy + 2], [cx, cy + 2]],
        "over_goal": [[gx - 1, gy - 1], [gx + 1, gy - 1], [gx + 1, gy + 1], [gx - 1, gy + 1]],
        "over_start": [[sx - 1, sy - 1], [sx + 1, sy - 1], [sx + 1, sy + 1], [sx - 1, sy + 1]],
        "whole_map": [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]],
        "outside": [[b[2] + 1, b[3] + 1], [b[2] + 3, b[3] + 1], [b[2] + 3, b[3] + 3]],
        "tiny": [[cx, cy], [cx + 1e-9, cy], [cx, cy + 1e-9]],
        "huge_coords": [[0, 0], [1e300, 0], [0, 1e300]],
        "hole_outside": {"shell": [[cx, cy], [cx + 1, cy], [cx + 1, cy + 1]],
                         "holes": [[[cx + 3, cy], [cx + 4, cy], [cx + 4, cy + 1]]]},
        "empty": [],
    }


@st.composite
def hostile_scenarios(draw):
    name = draw(st.sampled_from(FUZZ_BASES))
    d = copy.deepcopy(BUILTINS[name])
    for _ in range(draw(st.integers(1, 3))):
        if not isinstance(d, dict):
            break  # the whole file was replaced
        kind = draw(st.sampled_from(["replace", "replace", "replace", "delete", "unknown_key", "polygon",
                                     "polygon", "overlap", "empty_lists", "scale", "scale"]))
        if kind == "polygon" and isinstance(d.get("map"), dict) and isinstance(d["map"].get("obstacles"), list):
            try:
                mutants = _polygon_mutants(d, draw)
            except (KeyError, TypeError, IndexError, ValueError, ArithmeticError):
                continue
            poly = mutants[draw(st.sampled_from(sorted(mutants)))]
            obs = d["map"]["obstacles"]
            if obs and draw(st.booleans()):
                obs[draw(st.integers(0, len(obs) - 1))] = poly
            else:
                obs.append(poly)
            continue
        if (kind == "overlap" and isinstance(d.get("map"), dict) and isinstance(d["map"].get("obstacles"), list)
                and d["map"]["obstacles"]):
            obs = d["map"]["obstacles"]
            obs.append(copy.deepcopy(obs[draw(st.integers(0, len(obs) - 1))]))
            continue
        if kind == "empty_lists":
            paths = [p for p in _paths(d) if isinstance(_get(d, p), list)]
            if paths:
                d = _set(d, draw(st.sampled_from(paths)), [])
            continue
        paths = list(_paths(d))
        path = draw(st.sampled_from(paths))
        if kind == "delete" and path:
            parent = _get(d, path[:-1])
            if isinstance(parent, dict):
                del parent[path[-1]]
            continue
        if kind == "unknown_key":
            target = _get(d, path)
            if isinstance(target, dict):
                target[draw(st.sampled_from(["extra", "__BIG__", "x" * 10_000]))] = 1
            continue
        if kind == "scale":
            target = _get(d, path)
            if isinstance(target, (int, float)) and not isinstance(target, bool):
                factor = draw(st.sampled_from([-1, 0, 1e-6, 0.5, 2, 10, 1e3, 1e6, 1e12]))
                d = _set(d, path, type(target)(target * factor) if isinstance(target, float) else
                         int(target * factor))
            continue
        d = _set(d, path, draw(other_values))
    return name, d


#: Outcomes of the fuzz examples (for ``pytest -s``: how many ran, how many were rejected).
OUTCOMES: dict = {}


def _fuzz_one(tmp: Path, name: str, data) -> None:
    path = tmp / "hostile.yaml"
    try:
        _write(path, data, RAW)
    except (yaml.YAMLError, ValueError, RecursionError):
        OUTCOMES["unwritable"] = OUTCOMES.get("unwritable", 0) + 1
        return  # not writable as YAML (not a file a user can hand in)
    note(f"base {name}: {path.read_text(encoding='utf-8')[:3000]}")
    t0 = time.perf_counter()
    rc, err = _cli(["check", path])
    _assert_clean(rc, err, "check")
    rc2, err2 = _cli(["run", path, "--steps", "3", "--render", "none", "--quiet", "--out", tmp / "out"])
    _assert_clean(rc2, err2, "run")
    dt = time.perf_counter() - t0
    key = "ran" if rc2 == 0 else ("rejected" if rc == 2 else "rejected by run only")
    OUTCOMES[key] = OUTCOMES.get(key, 0) + 1
    OUTCOMES["slowest_s"] = max(OUTCOMES.get("slowest_s", 0.0), round(dt, 2))
    assert dt < TIME_BOUND, f"check + run took {dt:.1f} s ({err or err2})"


def _fuzz(tmp_path_factory, examples: int) -> None:
    rss0 = _maxrss()
    tmp = tmp_path_factory.mktemp("fuzz")

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck), print_blob=True)
    @given(case=hostile_scenarios())
    def inner(case):
        name, data = case
        _fuzz_one(tmp, name, data)
        grown = _maxrss() - rss0
        assert grown < MEMORY_BOUND, f"peak memory grew by {grown / 2**20:.0f} MiB"

    OUTCOMES.clear()
    inner()
    print(f"fuzz outcomes ({examples} examples): {OUTCOMES}, peak memory growth "
          f"{(_maxrss() - rss0) / 2**20:.0f} MiB")


def test_fuzz_hostile_scenarios(tmp_path_factory):
    _fuzz(tmp_path_factory, FUZZ_EXAMPLES)


@pytest.mark.slow
def test_fuzz_hostile_scenarios_long(tmp_path_factory):
    _fuzz(tmp_path_factory, FUZZ_EXAMPLES_SLOW)
