"""Pictures of obstructions: the utility's map and a plan's before and after (matplotlib).

Drawing is kept apart from the utility and the planner so that neither needs
matplotlib: it is imported only when a picture is asked for (``onboard plan --png``,
``sim-hw scenarios --png``, the tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.obstruction.actions import DIRECTION_NAMES
from onboard.obstruction.arena import Arena
from onboard.obstruction.imagination import Imagination, ImaginedState
from onboard.obstruction.utility import WidestPath
from onboard.obstruction.world import ObstructionScene

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["draw", "draw_plan"]


def draw(
    ax: Axes,
    arena: Arena,
    obstacles: Sequence[np.ndarray],
    result: WidestPath | None = None,
    *,
    title: str | None = None,
    obstacle_color: str = "tab:orange",
    path_color: str = "tab:blue",
) -> Axes:
    """Draw the map on matplotlib axes: bounds, start and goal regions, walls, object
    polygons, and (with ``result``) the widest path with its narrowest gap marked by a
    segment of length ``width_m`` and a label with the width and the score."""
    from matplotlib.patches import Polygon, Rectangle

    x0, x1, y0, y1 = arena.bounds
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="black", lw=1.5))
    for rect, colour, name in (
        (arena.start, "tab:green", "start"),
        (arena.goal, "tab:red", "goal"),
    ):
        ax.add_patch(
            Rectangle(
                (rect[0], rect[2]), rect[1] - rect[0], rect[3] - rect[2],
                fc=colour, alpha=0.12, ec=colour, lw=0.8, label=name,
            )
        )  # fmt: skip
    for wall in arena.walls:
        ax.add_patch(Polygon(np.asarray(wall), closed=True, fc="0.55", ec="0.3"))
    for poly in obstacles:
        ax.add_patch(Polygon(np.asarray(poly), closed=True, fc=obstacle_color, ec="black", lw=0.6))
    if result is not None and result.path:
        p = np.asarray(result.path)
        ax.plot(p[:, 0], p[:, 1], color=path_color, lw=1.5, label="widest path")
    if result is not None and result.gap is not None and result.bottleneck_xy is not None:
        g = np.asarray(result.gap)
        ax.plot(
            g[:, 0], g[:, 1], color="crimson", lw=2.5, solid_capstyle="butt",
            label="narrowest gap",
        )  # fmt: skip
        bx, by = result.bottleneck_xy
        ax.annotate(
            f"{result.width_m * 1000:.0f} mm, score {result.score:.2f}",
            (bx, by),
            xytext=(6, 6),
            textcoords="offset points",
            color="crimson",
            fontsize=8,
            bbox={"fc": "white", "ec": "none", "alpha": 0.85, "pad": 1.0},
            zorder=5,
        )
    elif result is not None:
        ax.text(
            0.01, 0.99, f"width {result.width_m * 1000:.0f} mm, score {result.score:.2f}",
            transform=ax.transAxes, va="top", fontsize=8,
        )  # fmt: skip
    ax.set_xlim(x0 - 0.02, x1 + 0.02)
    ax.set_ylim(y0 - 0.02, y1 + 0.02)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    return ax


def draw_plan(
    scene: ObstructionScene,
    before: ImaginedState,
    after: ImaginedState,
    path: str | Path,
    *,
    title: str = "",
    actions: list[dict[str, Any]] | None = None,
) -> Path:
    """Top-down before/after picture with the widest path and its narrowest gap, the
    objects numbered as the plan's actions name them, a legend, and (with ``actions``,
    the plan document's) the pushes listed in order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    im = Imagination(scene)  # geometry only: a picture needs no physics world
    panels = [(before, "before"), (after, "after the plan")]
    n_lines = len(actions) if actions else 0
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.4 + 0.18 * n_lines))
    for ax, (state, label) in zip(axes, panels, strict=True):
        res = im.utility(state, with_path=True)
        draw(ax, scene.arena, im.footprints(state), res, title=f"{label}: score {res.score:.2f}")
        for r in state.robots:  # one, or a team's
            ax.plot(r.x_m, r.y_m, "o", color="tab:green", ms=6, label="robot")
        for i, (x, y, _) in enumerate(state.positions_m):
            ax.annotate(
                f"o{i}", (x, y), ha="center", va="center", fontsize=8, fontweight="bold",
                zorder=6,
            )  # fmt: skip
        ax.set_aspect("equal")
    handles, labels = axes[0].get_legend_handles_labels()
    seen = dict(zip(labels, handles, strict=True))
    fig.legend(
        seen.values(), seen.keys(), loc="upper right", fontsize=8, ncols=len(seen), frameon=False
    )
    if actions:
        text = "   ".join(
            f"{k + 1}. o{a['object_index']} towards {DIRECTION_NAMES[a['direction']]}, "
            f"offset {a['offset']:+.1f}, {a['duration_s']:g} s"
            + (f", {a['n_robots']} robots" if a.get("n_robots", 1) > 1 else "")
            for k, a in enumerate(actions)
        )
        fig.text(0.5, 0.01, f"pushes: {text}", ha="center", va="bottom", fontsize=8, wrap=True)
    fig.suptitle(title or scene.name, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0.04 if actions else 0, 1, 0.95))
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
