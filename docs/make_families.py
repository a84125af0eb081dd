"""The procedural map families (issue 16): one map of each, training ranges above, held-out below.

Usage: ``python docs/make_families.py [OUT.png]`` (default ``docs/figures/map_families.png``).
Top row: the ``families`` template's mix, one map per family (the first seed from 0 that draws
it); bottom row: ``heldout-<family>``, seed 0.  Start region blue, goal red.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from voroflock_env.io import atomic_write  # noqa: E402
from voroflock_env.scenario import load_scenario  # noqa: E402
from voroflock_env.scenario.families import MAP_FAMILIES  # noqa: E402
from voroflock_env.scenario.parse import parse_scenario  # noqa: E402


def _draw(ax, sc, title):
    for o in sc.map.obstacles:
        xy = np.array(o.shell + (o.shell[0],))
        ax.fill(xy[:, 0], xy[:, 1], color="0.35", lw=0)
    x0, y0, x1, y1 = sc.vehicles.start.region
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:blue", alpha=0.55, lw=0))
    ax.plot(*sc.map.goal, marker="*", color="tab:red", ms=11)
    b = sc.map.bounds
    ax.set_xlim(b[0], b[2])
    ax.set_ylim(b[1], b[3])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else Path(__file__).resolve().parent / "figures" / "map_families.png"
    base = load_scenario("families").to_dict()
    fig, axes = plt.subplots(2, len(MAP_FAMILIES), figsize=(2.6 * len(MAP_FAMILIES), 5.6))
    for col, family in enumerate(MAP_FAMILIES):
        one = dict(base, procedural=dict(base["procedural"], families={family: 1}))
        sc = parse_scenario(one, f"<families: {family}>").realize(np.random.default_rng(0))
        _draw(axes[0, col], sc, f"{family} ({len(sc.map.obstacles)} obstacles)")
        name = f"heldout-{family}"
        if family == "scatter":
            axes[1, col].axis("off")
            axes[1, col].text(0.5, 0.5, "scatter: the `random`\ngenerator's maps\n(no held-out range)", ha="center",
                              va="center", fontsize=8, transform=axes[1, col].transAxes)
            continue
        _draw(axes[1, col], load_scenario(name).realize(np.random.default_rng(0)), name)
    fig.suptitle("Map families: training ranges (top), held-out ranges (bottom)", fontsize=11)
    fig.tight_layout()
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=90, format="png"))
    plt.close(fig)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
