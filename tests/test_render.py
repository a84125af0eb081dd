"""The rendering view: frames, overlays, snapshot PNG and animated GIF (headless, Agg)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from voroflock_env.controller import ControllerParams
from voroflock_env.navigation import NavigationFunction
from voroflock_env.render import OVERLAYS, Renderer, save_animation, save_snapshots

PIL = pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

BOUNDS = (0.0, 0.0, 10.0, 10.0)
GOAL = (8.5, 8.5)
RADIUS = 0.1


@pytest.fixture(scope="module")
def world():
    """A hand-built view dict: 10 m × 10 m map, one box obstacle, 6 vehicles."""
    obstacle = shapely.box(4.0, 4.0, 6.0, 6.0)
    nav = NavigationFunction(BOUNDS, GOAL, [obstacle], resolution=0.1, inflation=RADIUS)
    params = ControllerParams(d=1.0, R=3.0, k=1.0, u_max=0.3, radius=RADIUS)
    positions = np.array([[1.0, 1.0], [2.0, 1.0], [1.5, 1.9], [3.0, 1.2], [1.0, 3.0], [2.5, 2.6]])
    return {
        "bounds": BOUNDS,
        "goal": np.array(GOAL),
        "goal_radius": 1.0,
        "obstacles": [obstacle],
        "positions": positions,
        "radius": RADIUS,
        "params": params,
        "nav": nav,
        "step": 0,
    }


def _trajectory(view, steps=30):
    """(steps+1, N, 2): the flock sliding diagonally towards the goal (stays clear of the box)."""
    p0 = view["positions"]
    t = np.arange(steps + 1)[:, None, None] * 0.05
    return p0[None] + t * np.array([1.0, 0.2])


@pytest.fixture(autouse=True)
def _no_figures_left():
    import matplotlib.pyplot as plt

    yield
    assert plt.get_fignums() == []


def test_frame_shape_dtype_and_content(world):
    r = Renderer(size_px=200)
    frame = r.draw(world)
    r.close()
    assert frame.shape == (200, 200, 3)
    assert frame.dtype == np.uint8
    assert frame.min() < frame.max()  # not a constant image
    # obstacles (grey) and white free space are both present
    assert (frame == 255).all(axis=2).any()
    assert ((frame > 100) & (frame < 180)).all(axis=2).any()


def test_different_positions_give_different_frames(world):
    r = Renderer(size_px=200)
    a = r.draw(world)
    moved = dict(world, positions=world["positions"] + [3.0, 0.0], step=1)
    b = r.draw(moved)
    r.close()
    assert not np.array_equal(a, b)


def test_same_view_after_reset_is_reproducible(world):
    r = Renderer(size_px=160)
    a = r.draw(world)
    r.draw(dict(world, positions=world["positions"] + 0.5))
    r.reset()
    c = r.draw(world)
    r.close()
    np.testing.assert_array_equal(a, c)


def test_trails_accumulate_and_reset(world):
    r = Renderer(size_px=200)
    first = r.draw(world)
    traj = _trajectory(world, 10)
    for k, p in enumerate(traj):
        r.draw(dict(world, positions=p, step=k))
    with_trails = r.draw(dict(world, positions=traj[-1], step=10))
    r.reset()
    no_trails = r.draw(dict(world, positions=traj[-1], step=10))
    r.close()
    assert not np.array_equal(with_trails, no_trails)
    assert not np.array_equal(first, no_trails)


def test_trail_length_limits_history(world):
    traj = _trajectory(world, 100)
    r = Renderer(size_px=120, trail_length=3)
    for k, p in enumerate(traj):
        frame = r.draw(dict(world, positions=p, step=k))
    r.close()
    ref = Renderer(size_px=120)
    expected = ref.draw(dict(world, positions=traj[-1], step=100), trail=traj[-3:])
    longer = ref.draw(dict(world, positions=traj[-1], step=100), trail=traj[-10:])
    ref.close()
    np.testing.assert_array_equal(frame, expected)
    assert not np.array_equal(frame, longer)


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_every_overlay_runs_and_changes_the_frame(world, overlay):
    plain = Renderer(size_px=200)
    base = plain.draw(world)
    plain.close()
    r = Renderer(size_px=200, overlays=(overlay,))
    frame = r.draw(world)
    again = r.draw(dict(world, step=1))  # cached levels / static background reused
    r.close()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    assert again.shape == frame.shape
    assert not np.array_equal(frame, base)


def test_all_overlays_together(world):
    r = Renderer(size_px=200, overlays=OVERLAYS)
    frame = r.draw(world)
    r.close()
    assert frame.shape == (200, 200, 3)


def test_levels_cached_per_map(world):
    r = Renderer(size_px=120, overlays=("levels",))
    r.draw(world)
    cached = r._levels_cache[id(world["nav"])]
    r.draw(dict(world, step=3))
    assert r._levels_cache[id(world["nav"])] is cached
    r.close()


def test_unknown_overlay_raises(world):
    with pytest.raises(ValueError, match="bogus") as exc:
        Renderer(overlays=("links", "bogus"))
    for name in OVERLAYS:
        assert name in str(exc.value)


def test_bad_mode_raises():
    with pytest.raises(ValueError, match="mode"):
        Renderer(mode="ascii")


def test_human_mode_without_display_raises(monkeypatch):
    # tests run with MPLBACKEND=Agg (non-interactive): human mode must refuse clearly
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="rgb_array"):
        Renderer(mode="human")


def test_no_pyplot_figure_after_rgb_array(world):
    import matplotlib.pyplot as plt

    r = Renderer(size_px=120, overlays=OVERLAYS)
    for k in range(3):
        r.draw(dict(world, step=k))
    assert plt.get_fignums() == []
    r.close()
    assert plt.get_fignums() == []


def test_save_snapshots_png(world, tmp_path):
    path = tmp_path / "snap.png"
    traj = _trajectory(world, 30)
    steps = save_snapshots(path, traj, world, title="test")
    assert steps == [0, 10, 20, 30]
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size[0] > 100 and im.size[1] > 100
    assert [p.name for p in tmp_path.iterdir()] == ["snap.png"]  # no temp file left behind


def test_save_snapshots_explicit_steps(world, tmp_path):
    traj = _trajectory(world, 30)
    assert save_snapshots(tmp_path / "s.png", traj, world, steps=[0, -1]) == [0, 30]
    with pytest.raises(ValueError):
        save_snapshots(tmp_path / "t.png", traj, world, steps=[31])


def test_save_animation_gif(world, tmp_path):
    path = tmp_path / "run.gif"
    traj = _trajectory(world, 20)
    n = save_animation(path, traj, world, fps=10, size_px=120)
    assert n == 21
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == n > 1
        assert im.size == (120, 120)
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]


def test_save_animation_respects_max_frames(world, tmp_path):
    path = tmp_path / "run.gif"
    traj = _trajectory(world, 50)
    n = save_animation(path, traj, world, max_frames=7, size_px=96)
    assert 1 < n <= 7
    with Image.open(path) as im:
        assert im.n_frames == n
        im.seek(n - 1)
        last = np.asarray(im.convert("RGB"))
    # the last frame shows the last step
    r = Renderer(size_px=96)
    expected = r.draw(dict(world, positions=traj[-1], step=50), trail=traj)
    r.close()
    assert np.mean(np.abs(last.astype(int) - expected.astype(int))) < 8  # palette quantisation
