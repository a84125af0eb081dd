"""Procedural map families (voroflock_env.scenario.families): every map valid, each family's
geometry what its parameters say, the weighted mix drawn by weight, bad templates rejected.

Maps come from seeds the test does not choose to pass; each property is the family's defining
one (a wall's openings have the gap widths asked for, a corridor's channel the width asked for,
a trap opens towards the start, a forest's trees keep their gaps).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from voroflock_env import ConfigError
from voroflock_env.scenario import load_scenario
from voroflock_env.scenario.families import FAMILY_PARAMS, MAP_FAMILIES
from voroflock_env.scenario.parse import parse_scenario


def template(families, size=24.0, count=10, radius=0.1):
    return parse_scenario({
        "name": "fam", "procedural": {"size": size, "families": families},
        "vehicles": {"count": count, "radius": radius, "start": {"spacing": 0.6}},
        "controller": {"d": 1.0, "R": 3.0, "k": 1.0, "u_max": 0.3},
        "dynamics": {"model": "integrator"}, "episode": {"max_steps": 900, "goal_radius": 3.0}}, "<test>")


def polys(sc):
    return [Polygon(o.shell, o.holes) for o in sc.map.obstacles]


def family_of(sc):
    return sc.description.rsplit("map family: ", 1)[1].rstrip(")")


@pytest.mark.parametrize("family", MAP_FAMILIES)
def test_every_family_gives_valid_reproducible_maps(family):
    tpl = template({family: 1})
    seen = set()
    for seed in range(6):
        a = tpl.realize(np.random.default_rng(seed))
        b = tpl.realize(np.random.default_rng(seed))
        assert a.to_dict() == b.to_dict()  # deterministic given the Generator
        a.validate()  # start region clear, goal reachable (the generator validated it too)
        assert family_of(a) == family
        nav = a.navigation_function()
        assert np.isfinite(nav.value(np.array([a.map.goal]))).all()
        seen.add(repr(a.map))
    assert len(seen) == 6  # a new map per seed


def test_gap_openings_have_the_widths_asked_for():
    lo, hi = 1.3, 2.1
    tpl = template({"gaps": {"gaps": [2, 3], "gap_width": [lo, hi], "slant": [-0.4, 0.4]}})
    for seed in range(8):
        sc = tpl.realize(np.random.default_rng(seed))
        pieces = polys(sc)
        assert 2 <= len(pieces) <= 4  # 2–3 gaps: up to 4 pieces (an end piece may fall outside the map)
        # the pieces lie on one axis; the gaps between neighbours are the openings
        d = sorted(pieces[i].distance(pieces[j]) for i in range(len(pieces)) for j in range(i + 1, len(pieces)))
        openings = d[: len(pieces) - 1]
        assert all(lo - 1e-6 <= w <= hi + 1e-6 for w in openings), openings


def test_corridor_channel_is_the_width_asked_for_and_the_only_way_through():
    lo, hi = 1.1, 1.6
    tpl = template({"corridor": {"width": [lo, hi], "length": [3.0, 5.0], "taper": [0.0, 0.8]}})
    for seed in range(6):
        sc = tpl.realize(np.random.default_rng(seed))
        upper, lower = polys(sc)
        assert lo - 1e-6 <= upper.distance(lower) <= hi + 1e-6
        # the barrier spans the map: both blocks touch opposite sides of the bounds
        frame = shapely.box(*sc.map.bounds).exterior
        assert upper.intersects(frame) and lower.intersects(frame)
        # the straight line from the start to the goal crosses the barrier unless it threads the channel
        s = sc.vehicles.start.region
        start = ((s[0] + s[2]) / 2, (s[1] + s[3]) / 2)
        f = sc.navigation_function()
        assert f.value(np.array([start]))[0] >= np.linalg.norm(np.subtract(start, sc.map.goal)) - 1e-6


def test_trap_is_concave_and_opens_towards_the_start():
    tpl = template({"trap": 1})
    kinds = set()
    for seed in range(10):
        sc = tpl.realize(np.random.default_rng(seed))
        (trap,) = polys(sc)
        hull = trap.convex_hull
        assert trap.area < 0.7 * hull.area  # a cup, not a block
        s = sc.vehicles.start.region
        start = ((s[0] + s[2]) / 2, (s[1] + s[3]) / 2)
        # from the cup's inside (the hull's centroid) the way to the start is open
        assert not LineString([hull.centroid.coords[0], start]).intersects(trap)
        kinds.add(len(trap.exterior.coords) > 20)  # C's are arcs (many vertices), U's have 8
    assert kinds == {True, False}


def test_forest_trees_keep_their_gaps_and_count():
    tpl = template({"forest": {"count": [10, 14], "size": [0.5, 1.2]}}, radius=0.15)
    for seed in range(4):
        sc = tpl.realize(np.random.default_rng(seed))
        trees = polys(sc)
        assert 5 <= len(trees) <= 14
        gap = max(0.8, 4 * 0.15 + 0.4)
        assert min(trees[i].distance(trees[j]) for i in range(len(trees)) for j in range(i + 1, len(trees))) >= gap - 1e-6


def test_the_mix_is_drawn_by_weight_and_turned_every_way():
    tpl = template({"gaps": 3, "trap": 1, "forest": 0})
    rng = np.random.default_rng(123)
    draws = [tpl.realize(rng) for _ in range(80)]
    fams = [family_of(sc) for sc in draws]
    assert "forest" not in fams
    share = fams.count("gaps") / len(fams)
    assert 0.6 < share < 0.9  # 0.75 expected; binomial sd 0.05
    # the start region lies on every side of the square across maps (the 8 symmetries)
    sides = set()
    for sc in draws:
        x0, y0, x1, y1 = sc.vehicles.start.region
        cx, cy = (x0 + x1) / 2 - 12.0, (y0 + y1) / 2 - 12.0
        sides.add((abs(cx) > abs(cy), (cx if abs(cx) > abs(cy) else cy) > 0))
    assert len(sides) == 4


def test_built_in_family_templates_realize():
    for name in ("families", "heldout-gaps", "heldout-corridor", "heldout-trap", "heldout-forest", "heldout-mixed",
                 "car-families"):
        sc = load_scenario(name).realize(np.random.default_rng(7))
        sc.validate()
        if name.startswith("heldout-"):
            assert family_of(sc) == name.split("-", 1)[1]


def test_families_round_trip_through_to_dict():
    tpl = template({"gaps": {"weight": 2, "gap_width": [1.2, 2.0]}, "trap": 1})
    again = parse_scenario(tpl.to_dict(), "<again>")
    assert again.procedural.families == tpl.procedural.families
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    assert tpl.realize(rng_a).to_dict() == again.realize(rng_b).to_dict()


@pytest.mark.parametrize("families, key", [
    ({"maze": 1}, "procedural.families"),
    ({"gaps": {"holes": [1, 2]}}, "procedural.families.gaps"),
    ({"gaps": {"gap_width": [2.0, 1.0]}}, "procedural.families.gaps.gap_width"),
    ({"gaps": {"gap_width": [1.0, 2.0, 3.0]}}, "procedural.families.gaps.gap_width"),
    ({"trap": {"c_share": 1.5}}, "procedural.families.trap.c_share"),
    ({"gaps": {"gaps": [0, 2]}}, "procedural.families.gaps.gaps"),
    ({"gaps": 0, "trap": 0}, "procedural.families"),
    ({}, "procedural.families"),
    ({"forest": "many"}, "procedural.families.forest"),
])
def test_bad_family_specs_name_the_field(families, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        template(families)


def test_every_family_parameter_is_documented():
    import voroflock_env.scenario.families as fam

    for name, params in FAMILY_PARAMS.items():
        assert f"\n{name} " in fam.__doc__
        for key in params:
            assert f"``{key}``" in fam.__doc__, (name, key)


def test_families_figure_script_runs(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "families.png"
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "docs" / "make_families.py"), str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize("families", [
    {"trap": {"width": 1, "depth": [5.0, 6.5], "thickness": 0.8}},
    {"trap": {"width": 30.0, "depth": 0.5, "c_share": [0.0, 1.0]}},
    {"gaps": {"gaps": 9, "gap_width": 20.0, "thickness": 8.0}},
    {"corridor": {"width": 0.05, "length": 40.0, "taper": 5.0}},
    {"forest": {"count": 0}},
    {"mixed": {"count": [0, 40]}},
])
def test_extreme_family_parameters_give_a_map_or_a_config_error(families):
    """Whatever ranges a template allows: a valid map, or a one-line ConfigError (never a
    geometry library's exception)."""
    tpl = template(families)
    for seed in range(3):
        try:
            tpl.realize(np.random.default_rng(seed)).validate()
        except ConfigError as exc:
            assert "\n" not in str(exc)
