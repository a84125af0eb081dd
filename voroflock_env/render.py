"""Rendering: a *view* of the voroflock world (frames, snapshot figures, animated GIFs).

Nothing here changes the world.  Every function reads a *view* dict, the one returned by
``VoroflockEnv.world_view()``:

==============  ============================================================================
key             meaning
==============  ============================================================================
bounds          ``(xmin, ymin, xmax, ymax)`` of the map (m); the walls
goal            (2,) goal point (m)
goal_radius     radius (m) of the goal region (drawn dashed; ``None``/0 to skip)
obstacles       list of shapely Polygons (or MultiPolygons), un-inflated, in m
positions       (N, 2) vehicle positions (m)
radius          vehicle radius r (m)
params          :class:`~voroflock_env.controller.ControllerParams` (``R`` for links/safe sets)
nav             :class:`~voroflock_env.navigation.NavigationFunction` of the map
step            step counter (int)
==============  ============================================================================

matplotlib is imported only inside this module, and only when a renderer or a save function is
used.  ``rgb_array`` rendering never touches pyplot's global state: it draws on a
:class:`matplotlib.figure.Figure` with its own Agg canvas, so it works headless and leaves no
pyplot figure open.  ``human`` mode renders the same Agg frame and shows it in a pyplot window.

Speed: the static part of a frame (walls, obstacles, goal, level curves) is drawn once per map
and cached as a pixel background; each :meth:`Renderer.draw` restores it and draws only the
dynamic artists (vehicles, trails, overlays, step counter) on top (blitting).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from .io import atomic_write

__all__ = ["Renderer", "OVERLAYS", "MODES", "save_snapshots", "save_animation"]

#: Names accepted in ``Renderer(overlays=...)``.
OVERLAYS = ("safe_sets", "links", "levels")
#: Accepted ``Renderer(mode=...)`` values.
MODES = ("rgb_array", "human")

_DPI = 100
_OBSTACLE_GREY = "0.55"
_VEHICLE_FACE = "tab:blue"
_VEHICLE_EDGE = "navy"
_TRAIL_COLOUR = "0.6"
_LEVEL_GRID = 240  # points along the longer side of the level-curve grid
_N_LEVELS = 24
_NON_INTERACTIVE = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"}


# ---------------------------------------------------------------------------------- helpers
def _polygon_parts(geom):
    """The Polygons of a shapely Polygon/MultiPolygon/GeometryCollection (empty ones dropped)."""
    if geom is None or geom.is_empty:
        return []
    kind = geom.geom_type
    if kind == "Polygon":
        return [geom]
    if kind in ("MultiPolygon", "GeometryCollection"):
        out = []
        for g in geom.geoms:
            out.extend(_polygon_parts(g))
        return out
    return []


def circle_in_box(centre, radius: float, box, spacing: float | None = None) -> list:
    """The part of the circle (``centre``, ``radius``) inside ``box = (xmin, ymin, xmax, ymax)``,
    as a list of (K, 2) polylines (m); ``[]`` when none of it is inside (the circle encloses the
    box, misses it, or its radius is not a positive finite number).

    The arcs are sampled every ``spacing`` m at most (default 1/300 of the box's diagonal, and
    at most 2000 points per arc), so the cost depends on the box, never on the radius: a goal
    region of radius 1e9 m is as cheap to draw as one of 1 m (matplotlib's own ``Circle`` patch
    of such a radius makes Agg rasterize a giant path, which takes minutes).
    """
    cx, cy = (float(v) for v in centre)
    r = float(radius)
    xmin, ymin, xmax, ymax = (float(v) for v in box)
    if not (math.isfinite(r) and r > 0 and all(math.isfinite(v) for v in (cx, cy, xmin, ymin, xmax, ymax))):
        return []
    diag = math.hypot(xmax - xmin, ymax - ymin)
    step = float(spacing) if spacing else max(diag, 1e-9) / 300.0
    corners = ((xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax))
    far = max(math.hypot(x - cx, y - cy) for x, y in corners)
    near = math.hypot(cx - min(max(cx, xmin), xmax), cy - min(max(cy, ymin), ymax))
    if r >= far or r <= near:
        return []  # the box lies wholly inside the circle, or wholly outside it

    def arc(a0, a1):
        n = int(min(2000, max(8, math.ceil(r * (a1 - a0) / step) + 1)))
        a = np.linspace(a0, a1, n)
        return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)

    if cx - r >= xmin and cx + r <= xmax and cy - r >= ymin and cy + r <= ymax:
        return [arc(0.0, 2.0 * math.pi)]
    angles = []
    for x in (xmin, xmax):  # crossings of the vertical sides
        h2 = r * r - (x - cx) ** 2
        if h2 >= 0:
            for y in (cy - math.sqrt(h2), cy + math.sqrt(h2)):
                if ymin <= y <= ymax:
                    angles.append(math.atan2(y - cy, x - cx))
    for y in (ymin, ymax):  # crossings of the horizontal sides
        h2 = r * r - (y - cy) ** 2
        if h2 >= 0:
            for x in (cx - math.sqrt(h2), cx + math.sqrt(h2)):
                if xmin <= x <= xmax:
                    angles.append(math.atan2(y - cy, x - cx))
    angles = sorted(a % (2.0 * math.pi) for a in angles)
    if not angles:
        return []
    out = []
    tol = 1e-9 * max(diag, 1.0)
    for k, a0 in enumerate(angles):
        a1 = angles[k + 1] if k + 1 < len(angles) else angles[0] + 2.0 * math.pi
        if a1 - a0 <= 1e-15:
            continue
        mid = 0.5 * (a0 + a1)
        mx, my = cx + r * math.cos(mid), cy + r * math.sin(mid)
        if xmin - tol <= mx <= xmax + tol and ymin - tol <= my <= ymax + tol:
            out.append(arc(a0, a1))
    return out


def _draw_map(ax, view, *, margin_frac=0.02):
    """Walls, obstacles (grey, holes white), goal marker and dashed goal circle on ``ax``.

    The goal circle is drawn clipped to the visible area (:func:`circle_in_box`), so any
    ``goal_radius`` draws fast."""
    xmin, ymin, xmax, ymax = (float(v) for v in view["bounds"])
    m = margin_frac * max(xmax - xmin, ymax - ymin)
    for geom in view.get("obstacles") or ():
        for poly in _polygon_parts(geom):
            xs, ys = poly.exterior.xy
            ax.fill(xs, ys, color=_OBSTACLE_GREY, zorder=1, lw=0)
            for hole in poly.interiors:
                hx, hy = hole.xy
                ax.fill(hx, hy, color="white", zorder=1, lw=0)
    ax.plot([xmin, xmax, xmax, xmin, xmin], [ymin, ymin, ymax, ymax, ymin], color="k", lw=1.5, zorder=2)
    goal = np.asarray(view["goal"], dtype=float)
    gr = view.get("goal_radius")
    if gr is not None and float(gr) > 0:
        for line in circle_in_box(goal, float(gr), (xmin - m, ymin - m, xmax + m, ymax + m)):
            ax.plot(line[:, 0], line[:, 1], ls="--", lw=1.0, color="k", zorder=2)
    ax.plot(goal[0], goal[1], "kx", ms=9, mew=2, zorder=2)
    ax.set_xlim(xmin - m, xmax + m)
    ax.set_ylim(ymin - m, ymax + m)
    ax.set_aspect("equal", adjustable="box")


def _level_grid(nav, bounds):
    """(X, Y, F, levels) of ``f = nav.value`` on a regular grid over ``bounds`` (m); F is NaN
    where f is infinite."""
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    w, h = xmax - xmin, ymax - ymin
    nx = max(8, int(round(_LEVEL_GRID * w / max(w, h))))
    ny = max(8, int(round(_LEVEL_GRID * h / max(w, h))))
    xs = np.linspace(xmin, xmax, nx)
    ys = np.linspace(ymin, ymax, ny)
    X, Y = np.meshgrid(xs, ys)
    F = np.asarray(nav.value(np.stack([X.ravel(), Y.ravel()], axis=1)), dtype=float).reshape(X.shape)
    F = np.where(np.isfinite(F), F, np.nan)
    finite = F[np.isfinite(F)]
    if finite.size and finite.max() > 0:
        levels = np.linspace(0.0, float(finite.max()), _N_LEVELS + 1)[1:]
    else:
        levels = np.array([])
    return X, Y, F, levels


def _has_display() -> bool:
    if sys.platform.startswith("linux") or sys.platform.startswith("freebsd"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


# ---------------------------------------------------------------------------------- Renderer
class Renderer:
    """Draws frames of the world from view dicts (see the module docstring).

    Parameters
    ----------
    mode : {"rgb_array", "human"}
        ``"rgb_array"``: :meth:`draw` returns the frame, nothing is shown (headless, Agg).
        ``"human"``: the frame is also shown in an interactive pyplot window (needs a display
        and an interactive matplotlib backend; otherwise ``RuntimeError``).
    fps : float
        Frames per second of ``human`` mode (each draw pauses ``1 / fps`` s).
    overlays : iterable of str
        Any of ``"safe_sets"`` (outline of each vehicle's safe set W_i, from
        :func:`~voroflock_env.controller.compute_safe_sets`), ``"links"`` (segments between
        vehicles closer than ``params.R``), ``"levels"`` (level curves of the navigation
        function, computed once per map).
    size_px : int
        Width and height of the frame in pixels.
    trail_length : int or None
        Number of past positions kept per vehicle for the trails (``None``: all since
        :meth:`reset`; 0: no trails).

    Raises
    ------
    ValueError
        Unknown ``mode`` or overlay name, bad ``fps``/``size_px``/``trail_length``.
    RuntimeError
        ``mode="human"`` without a display or with a non-interactive backend.
    """

    def __init__(self, mode: str = "rgb_array", fps: float = 10, overlays=(), size_px: int = 600,
                 trail_length: int | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {list(MODES)}, got {mode!r}")
        if isinstance(overlays, str):
            overlays = (overlays,)
        overlays = tuple(overlays)
        unknown = [o for o in overlays if o not in OVERLAYS]
        if unknown:
            raise ValueError(f"unknown overlay(s) {unknown}: allowed are {list(OVERLAYS)}")
        if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: expected a positive number, got {fps!r}")
        if isinstance(size_px, bool) or int(size_px) != size_px or size_px < 16:
            raise ValueError(f"size_px: expected an integer >= 16, got {size_px!r}")
        if trail_length is not None and (isinstance(trail_length, bool) or int(trail_length) != trail_length
                                         or trail_length < 0):
            raise ValueError(f"trail_length: expected None or an integer >= 0, got {trail_length!r}")
        self.mode = mode
        self.fps = float(fps)
        self.overlays = overlays
        self.size_px = int(size_px)
        self.trail_length = None if trail_length is None else int(trail_length)

        import matplotlib

        if mode == "human":
            backend = str(matplotlib.get_backend()).lower()
            if not _has_display() or backend in _NON_INTERACTIVE:
                raise RuntimeError(
                    f"render_mode='human' needs a display and an interactive matplotlib backend "
                    f"(backend is {backend!r}, DISPLAY={os.environ.get('DISPLAY')!r}); "
                    f"use render_mode='rgb_array' and save or show the frames yourself"
                )
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        side = self.size_px / _DPI
        self._fig = Figure(figsize=(side, side), dpi=_DPI, facecolor="white")
        self._canvas = FigureCanvasAgg(self._fig)
        self._ax = self._fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self._window = None  # (pyplot figure, AxesImage) in human mode
        self._static_key = None
        self._static_refs = None  # keeps nav/obstacles alive so that their ids stay unique
        self._background = None
        self._levels_cache: dict = {}  # id(nav) -> (nav, X, Y, F, levels)
        self._dyn = {}
        self._history = None  # (capacity, N, 2) buffer
        self._hist_len = 0
        self._closed = False

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the trails (call at the start of an episode)."""
        self._history = None
        self._hist_len = 0

    def draw(self, view: dict, trail=None) -> np.ndarray:
        """Draw one frame.

        Parameters
        ----------
        view : dict
            A world view (module docstring); ``positions`` (N, 2) in m is required.
        trail : array_like, shape (T, N, 2), optional
            Explicit past positions (m) to draw as trails instead of the ones accumulated by
            successive ``draw`` calls (which are then left unchanged).

        Returns
        -------
        ndarray, shape (size_px, size_px, 3), uint8
            The RGB frame.
        """
        if self._closed:
            raise RuntimeError("Renderer.draw() after close()")
        pos = np.asarray(view["positions"], dtype=float).reshape(-1, 2)
        self._ensure_static(view)
        if trail is None:
            hist = self._push(pos)
        else:
            hist = np.asarray(trail, dtype=float)
            if hist.ndim != 3 or hist.shape[1:] != pos.shape:
                raise ValueError(f"trail: expected shape (T, {len(pos)}, 2), got {hist.shape}")
            if self.trail_length is not None:
                hist = hist[len(hist) - min(len(hist), self.trail_length):]
        self._update_dynamic(view, pos, hist)

        canvas, ax = self._canvas, self._ax
        canvas.restore_region(self._background)
        for artist in self._dyn.values():
            ax.draw_artist(artist)
        frame = np.array(canvas.buffer_rgba(), dtype=np.uint8)[:, :, :3]
        if self.mode == "human":
            self._show(frame)
        return frame

    def close(self) -> None:
        """Release the figure (and close the window in human mode).  Idempotent."""
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
        if not self._closed:
            self._fig.clear()
        self._closed = True
        self._background = None
        self._dyn = {}
        self._levels_cache.clear()
        self._static_refs = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            if self._window is not None:
                self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ internals
    def _push(self, pos):
        """Append ``pos`` to the trail history; return the (T, N, 2) history to draw."""
        if self.trail_length == 0:
            return pos[None]
        h = self._history
        if h is None or h.shape[1] != len(pos):  # first draw, or the flock size changed
            h = self._history = np.empty((64, len(pos), 2))
            self._hist_len = 0
        cap = self.trail_length
        if self._hist_len == len(h):
            if cap is not None and len(h) >= cap:  # full: drop the oldest
                h[:-1] = h[1:].copy()
                self._hist_len -= 1
            else:
                grown = np.empty((2 * len(h) if cap is None else min(2 * len(h), cap), len(pos), 2))
                grown[: self._hist_len] = h[: self._hist_len]
                h = self._history = grown
        h[self._hist_len] = pos
        self._hist_len += 1
        start = 0 if cap is None else max(0, self._hist_len - cap)
        return h[start: self._hist_len]

    def _ensure_static(self, view):
        nav = view.get("nav")
        obstacles = view.get("obstacles")
        key = (
            id(nav),
            tuple(id(o) for o in (obstacles or ())),
            tuple(float(v) for v in view["bounds"]),
            tuple(float(v) for v in np.asarray(view["goal"], dtype=float)),
            None if view.get("goal_radius") is None else float(view["goal_radius"]),
        )
        if key == self._static_key and self._background is not None:
            return
        if self._static_key is not None:
            self.reset()  # a new map: old trails are meaningless
        self._build_static(view)
        self._static_key = key
        self._static_refs = (nav, tuple(obstacles or ()))

    def _build_static(self, view):
        from matplotlib.collections import EllipseCollection, LineCollection

        ax = self._ax
        ax.clear()
        ax.set_axis_off()
        _draw_map(ax, view)
        if "levels" in self.overlays and view.get("nav") is not None:
            X, Y, F, levels = self._levels(view["nav"], view["bounds"])
            if levels.size and np.isfinite(F).any():
                ax.contour(X, Y, F, levels=levels, linewidths=0.6, cmap="viridis", zorder=1.5)
        dyn = {}
        dyn["trails"] = LineCollection([], colors=_TRAIL_COLOUR, linewidths=0.8, zorder=3)
        if "links" in self.overlays:
            dyn["links"] = LineCollection([], colors="tab:green", linewidths=0.8, alpha=0.8, zorder=3.5)
        if "safe_sets" in self.overlays:
            dyn["safe_sets"] = LineCollection([], colors="tab:red", linewidths=0.6, zorder=3.6)
        dyn["vehicles"] = EllipseCollection(
            [], [], [], units="xy", offsets=np.zeros((0, 2)), offset_transform=ax.transData,
            facecolors=_VEHICLE_FACE, edgecolors=_VEHICLE_EDGE, linewidths=0.5, zorder=4,
        )
        for name in ("trails", "links", "safe_sets", "vehicles"):
            if name in dyn:
                ax.add_collection(dyn[name], autolim=False)
        dyn["text"] = ax.text(0.015, 0.985, "", transform=ax.transAxes, ha="left", va="top", fontsize=10,
                              zorder=5, bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", alpha=0.85))
        for artist in dyn.values():
            artist.set_animated(True)  # excluded from canvas.draw(): the background is static
        self._dyn = dyn
        self._canvas.draw()
        self._background = self._canvas.copy_from_bbox(self._fig.bbox)

    def _levels(self, nav, bounds):
        key = id(nav)
        hit = self._levels_cache.get(key)
        if hit is not None and hit[0] is nav:
            return hit[1:]
        X, Y, F, levels = _level_grid(nav, bounds)
        self._levels_cache = {key: (nav, X, Y, F, levels)}  # one map at a time
        return X, Y, F, levels

    def _update_dynamic(self, view, pos, hist):
        dyn = self._dyn
        n = len(pos)
        if len(hist) >= 2:
            dyn["trails"].set_segments(list(np.swapaxes(hist, 0, 1)))
        else:
            dyn["trails"].set_segments([])
        r = float(view.get("radius") or 0.0)
        # a vehicle of radius 0 is still drawn: at least ~1.5 px wide
        xmin, _, xmax, _ = (float(v) for v in view["bounds"])
        diam = max(2.0 * r, 3.0 * (xmax - xmin) / self.size_px)
        veh = dyn["vehicles"]
        footprint, headings = view.get("footprint"), view.get("headings")
        if footprint is not None and headings is not None:
            # cars: an ellipse inscribed in the body box, along the heading (crashed ones red)
            veh.set_widths(np.full(n, max(float(footprint[0]), diam)))
            veh.set_heights(np.full(n, max(float(footprint[1]), diam / 2)))
            veh.set_angles(np.degrees(np.asarray(headings, float)))
            crashed = view.get("crashed")
            if crashed is not None:
                from matplotlib.colors import to_rgba

                ok, bad = to_rgba(_VEHICLE_FACE), to_rgba("tab:red")
                veh.set_facecolors([bad if c else ok for c in np.asarray(crashed, bool)])
        else:
            veh.set_widths(np.full(n, diam))
            veh.set_heights(np.full(n, diam))
            veh.set_angles(np.zeros(n))
        veh.set_offsets(pos)
        params = view.get("params")
        if "links" in dyn:
            segs = []
            if n > 1 and params is not None:
                R = float(params.R)
                diff = pos[:, None, :] - pos[None, :, :]
                dist = np.sqrt((diff ** 2).sum(-1))
                ii, jj = np.nonzero(np.triu(dist < R, k=1))
                segs = np.stack([pos[ii], pos[jj]], axis=1)
            dyn["links"].set_segments(segs)
        if "safe_sets" in dyn:
            segs = []
            if n and params is not None and view.get("nav") is not None:
                from .controller import compute_safe_sets

                safe = compute_safe_sets(pos, view["nav"], params)
                ring = safe.positions[:, None, :] + safe.vertices  # (N, K, 2), star polygons
                segs = np.concatenate([ring, ring[:, :1]], axis=1)
            dyn["safe_sets"].set_segments(segs)
        step = view.get("step")
        dyn["text"].set_text("" if step is None else f"step {int(step)}")

    def _show(self, frame):
        import matplotlib.pyplot as plt

        if self._window is None or not plt.fignum_exists(self._window[0].number):
            plt.ion()
            side = self.size_px / _DPI
            fig = plt.figure("voroflock", figsize=(side, side), dpi=_DPI)
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            image = ax.imshow(frame, interpolation="nearest")
            self._window = (fig, image)
            plt.show(block=False)
        else:
            self._window[1].set_data(frame)
        self._window[0].canvas.draw_idle()
        plt.pause(1.0 / self.fps)


# ---------------------------------------------------------------------------------- files
def _check_trajectory(trajectory):
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim != 3 or traj.shape[2] != 2 or len(traj) == 0:
        raise ValueError(f"trajectory: expected a (T+1, N, 2) array, got shape {traj.shape}")
    return traj


def save_snapshots(path, trajectory, static_view: dict, steps=None, title=None) -> list:
    """Write a PNG of a run: map, full trails and the flock at a few steps (like Fig. 3).

    Parameters
    ----------
    path : str or os.PathLike
        Output PNG; written atomically (temp file in the same folder, then ``os.replace``).
    trajectory : array_like, shape (T+1, N, 2)
        Positions (m) at steps 0..T.
    static_view : dict
        A world view (``positions`` is not needed); bounds, goal, goal_radius, obstacles.
    steps : sequence of int, optional
        Steps to mark (negative counts from the end).  Default: 4 evenly spaced steps,
        including the first and the last.
    title : str, optional
        Figure title.

    Returns
    -------
    list of int
        The snapshot steps drawn.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    traj = _check_trajectory(trajectory)
    last = len(traj) - 1
    if steps is None:
        steps = np.unique(np.round(np.linspace(0, last, min(4, last + 1))).astype(int)).tolist()
    else:
        steps = [int(k) + (len(traj) if int(k) < 0 else 0) for k in steps]
        bad = [k for k in steps if not 0 <= k <= last]
        if bad:
            raise ValueError(f"steps: {bad} outside 0..{last}")
    fig = Figure(figsize=(6.8, 6.8), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_map(ax, static_view)
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(list(np.swapaxes(traj, 0, 1)), colors="0.8", linewidths=0.6, zorder=2),
                      autolim=False)
    markers = ("*", ".", "o", "s", "^", "v", "D", "P")
    colours = ("tab:blue", "tab:orange", "tab:purple", "tab:green", "tab:red", "tab:brown", "tab:pink",
               "tab:olive")
    for idx, k in enumerate(steps):
        m = markers[idx % len(markers)]
        ax.scatter(traj[k, :, 0], traj[k, :, 1], marker=m, s=40 if m == "*" else 24,
                   color=colours[idx % len(colours)], zorder=3, label=f"step {k}")
    if steps:
        ax.legend(loc="lower right")
    if title:
        ax.set_title(title)
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))
    finally:
        fig.clear()
    return steps


def _frame_indices(n_states: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` evenly spaced indices of 0..n_states-1, always with the last."""
    if n_states <= max_frames:
        return np.arange(n_states)
    if max_frames == 1:
        return np.array([n_states - 1])
    return np.unique(np.round(np.linspace(0, n_states - 1, max_frames)).astype(int))


def save_animation(path, trajectory, static_view: dict, fps: float = 10, max_frames: int = 120,
                   size_px: int = 360, headings=None) -> int:
    """Write an animated GIF of a run (vehicles with trails, step counter).

    Parameters
    ----------
    path : str or os.PathLike
        Output GIF; written atomically (temp file in the same folder, then ``os.replace``).
    trajectory : array_like, shape (T+1, N, 2)
        Positions (m) at steps 0..T.
    static_view : dict
        A world view (``positions`` is not needed).  Overlays are not drawn.
    fps : float
        Playback frames per second.
    max_frames : int
        Upper bound on the frames; the trajectory is subsampled evenly (the last step is always
        included).  Trails still follow every step of the trajectory.
    size_px : int
        Width and height of the frames in pixels.
    headings : array_like, shape (T+1, N), optional
        Car headings (rad); with the view's ``footprint`` the cars are drawn as oriented bodies.

    Returns
    -------
    int
        Number of frames written.
    """
    from PIL import Image

    traj = _check_trajectory(trajectory)
    if isinstance(max_frames, bool) or int(max_frames) != max_frames or max_frames < 1:
        raise ValueError(f"max_frames: expected an integer >= 1, got {max_frames!r}")
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive number, got {fps!r}")
    idx = _frame_indices(len(traj), int(max_frames))
    renderer = Renderer(mode="rgb_array", size_px=size_px)
    try:
        frames = []
        for k in idx:
            view = dict(static_view)
            view["positions"] = traj[k]
            view["step"] = int(k)
            if headings is not None:
                view["headings"] = np.asarray(headings)[k]
            frames.append(renderer.draw(view, trail=traj[: k + 1]))
    finally:
        renderer.close()
    # One shared palette (from the first and last frames: map, vehicles, trails) keeps the
    # colours stable between frames and lets the GIF encoder store only what changes.
    sample = np.concatenate([frames[0], frames[len(frames) // 2], frames[-1]], axis=1)
    palette = Image.fromarray(sample).quantize(colors=64, method=Image.Quantize.MEDIANCUT,
                                               dither=Image.Dither.NONE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    duration = max(20, int(round(1000.0 / fps)))
    atomic_write(path, lambda tmp: images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                                                  optimize=True, loop=0, duration=duration, disposal=1))
    return len(images)
