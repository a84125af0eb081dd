"""Reproduce the paper's Fig. 5(b): three manoeuvres of the low-level car controller.

(a) room to turn: one forward arc; (b) the natural arc would leave the safe region W_i (dashed),
so the car turns first and drives straight; (c) the target is too close beside the car for a
forward turn: it reverses, then drives ahead.  Each panel: W_i (dashed), the initial pose
(triangle), the target (x), the planned centre path (thin grey), the executed centre
trajectory of the pymunk car (:class:`~voroflock_env.dynamics.car.CarWorld`), and the car's
outline at a few instants.  (a) uses a 1 s control period, (b) and (c) 2 s (the default): with
1 s and the default car, reverse manoeuvres only fit for targets almost straight behind.

Usage: ``python docs/make_fig5.py [out.png]`` (default docs/figures/fig5_car_manoeuvres.png).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from shapely.geometry import LineString, Point, box  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from voroflock_env.dynamics.car import CarWorld  # noqa: E402
from voroflock_env.dynamics.car_params import CarParams  # noqa: E402
from voroflock_env.dynamics.car_planner import KIND_NAMES, plan_manoeuvres  # noqa: E402
from voroflock_env.dynamics.car_tracker import WaypointTracker  # noqa: E402
from voroflock_env.io import atomic_write  # noqa: E402

CASES = [
    ("(a) room to turn", CarParams(control_period=1.0), (0.6, 0.3), box(-0.4, -0.4, 1.0, 0.7)),
    (
        "(b) the arc would leave $W_i$",
        CarParams(control_period=2.0),
        (1.0, 0.45),
        LineString([(-0.1, 0.0), (0.1, 0.01), (0.25, 0.07), (0.4, 0.17), (1.05, 0.48)]).buffer(0.075),
    ),
    ("(c) too close: reverse first", CarParams(control_period=2.0), (0.05, 0.3), Point(0.0, 0.05).buffer(0.6)),
]


def oracle(W):
    def inside(rows, points):
        return np.stack([shapely.contains_xy(W, points[k, :, 0], points[k, :, 1]) for k in range(len(rows))])

    return inside


def run(params, target, W):
    world = CarWorld(params, (-5.0, -5.0, 5.0, 5.0), [], [[0.0, 0.0]], [0.0])
    plans = plan_manoeuvres(np.zeros((1, 3)), [0.0], [target], oracle(W), params)
    tracker = WaypointTracker(plans, params)
    traj, outlines = [], []

    def ctrl(w):
        traj.append(w.positions[0])
        outlines.append(w.car_polygons()[0])
        return tracker(w)

    world.step(n_physics_steps=params.physics_steps_per_control, controller=ctrl)
    traj.append(world.positions[0])
    outlines.append(world.car_polygons()[0])
    return plans, np.array(traj), np.array(outlines), tracker.status(world)


def main(out=None) -> Path:
    out = Path(out) if out else ROOT / "docs" / "figures" / "fig5_car_manoeuvres.png"
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 5.0))
    for ax, (title, params, target, W) in zip(axes, CASES):
        plans, traj, outlines, st = run(params, target, W)
        x, y = W.exterior.xy
        ax.plot(x, y, "k--", lw=1.2, label="$W_i$")
        n = plans.n_points[0]
        ax.plot(plans.path[0, :n, 0], plans.path[0, :n, 1], "-", color="0.6", lw=3, alpha=0.5, label="plan")
        # outlines at a few instants: the start, every 0.25 of the trajectory, the end
        moving = np.flatnonzero(np.linalg.norm(np.diff(traj, axis=0), axis=1) > 1e-4)
        last = moving[-1] + 1 if moving.size else 0
        picks = np.unique(np.linspace(0, last, 5).round().astype(int))
        for k, idx in enumerate(picks):
            poly = np.vstack([outlines[idx], outlines[idx][:1]])
            ax.plot(poly[:, 0], poly[:, 1], "-", color="tab:blue", lw=0.9, alpha=0.35 + 0.65 * k / max(len(picks) - 1, 1))
        ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:red", lw=1.6, label="centre (physics)")
        if plans.kind[0] != KIND_NAMES.index("arc"):
            # the natural arc (planned without W) for comparison
            free = plan_manoeuvres(np.zeros((1, 3)), [0.0], [target], lambda r, q: np.ones(q.shape[:2], bool), params)
            if free.kind[0] == KIND_NAMES.index("arc"):
                m = free.n_points[0]
                ax.plot(free.path[0, :m, 0], free.path[0, :m, 1], ":", color="tab:green", lw=1.8,
                        label="natural arc (rejected)")
                ax.legend(loc="lower right", fontsize=8)
        # initial pose: triangle pointing along the heading
        tri = np.array([[0.06, 0.0], [-0.03, 0.035], [-0.03, -0.035], [0.06, 0.0]])
        ax.fill(tri[:, 0], tri[:, 1], color="k", zorder=5)
        ax.plot(*target, "kx", ms=10, mew=2, zorder=6)
        inside = shapely.contains_xy(W, traj[:, 0], traj[:, 1]).all()
        ax.set_title(
            f"{title}\nplan: {KIND_NAMES[int(plans.kind[0])]}, T = {params.control_period:g} s, "
            f"error {100 * st['error'][0]:.1f} cm, inside $W_i$: {'yes' if inside else 'NO'}",
            fontsize=10,
        )
        ax.set_aspect("equal")
        minx, miny, maxx, maxy = W.bounds
        ax.set_xlim(minx - 0.1, maxx + 0.1)
        ax.set_ylim(miny - 0.1, maxy + 0.1)
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Fig. 5(b): low-level car controller (pymunk car; its centre stays inside $W_i$, which is already "
                 "shrunk by the footprint radius)", fontsize=11)
    fig.tight_layout()
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=130, format="png"))
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(main(sys.argv[1] if len(sys.argv) > 1 else None))
