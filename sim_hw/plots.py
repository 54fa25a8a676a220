"""Pictures of a dataset object: what the 120 pushes did, top-down.

One PNG per object: for each of the 6 down faces a panel with the object's footprint at
the start, the robot's path (thin, grey) and the object centre's path (coloured by
approach face) of its 20 runs. A person sees at a glance whether the robot reached the
object and how it responded. Each panel's title gives how far the object moved over its
runs: the median and the largest distance (the summary's displacement, from when the
wheels start), not the mean shift, in which pushes from opposite sides cancel.
Needs matplotlib (the ``research`` or ``dev`` extra).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from onboard.dataset import ObjectLog
from onboard.protocol import DOWN_FACES, OUT_FACES

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["object_figure", "panel_title", "plot_object"]

_FACE_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange")


def panel_title(log: ObjectLog, down_face: int) -> str:
    """The title of one down face's panel: how far the object moved over its runs."""
    moved = log.object_displacements_m()[[g.down_face == down_face for g in log.geometry]]
    median, top = (float(np.median(moved)), float(moved.max())) if len(moved) else (0.0, 0.0)
    return (
        f"face {DOWN_FACES[down_face][0]} down\n"
        f"object moved: median {median:.3f} m, max {top:.3f} m"
    )


def plot_object(log: ObjectLog, path: str | Path) -> Path:
    """Draw :func:`object_figure` of ``log`` into the PNG ``path``."""
    import matplotlib.pyplot as plt

    fig = object_figure(log)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def object_figure(log: ObjectLog) -> Figure:
    """The figure of one object's pushes, one panel per down face (see the module)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    downs = sorted({g.down_face for g in log.geometry})
    fig, axes = plt.subplots(1, len(downs), figsize=(3.2 * len(downs), 3.6), squeeze=False)
    ext = min(max(float(np.abs(log.samples[:, :, :, :2]).max()) * 1.05, 0.1), 1.0)
    for ax, d in zip(axes[0], downs, strict=True):
        idx = [i for i, g in enumerate(log.geometry) if g.down_face == d]
        # Footprint of the settled object: its planar bounding box at the start.
        s0 = log.samples[idx[0]]
        half = _footprint_half(log, idx[0])
        cx, cy = s0[0, 1, 0], s0[0, 1, 1]
        ax.add_patch(
            Rectangle(
                (cx - half[0], cy - half[1]),
                2 * half[0],
                2 * half[1],
                fill=False,
                ec="black",
                lw=1.0,
            )
        )
        for i in idx:
            g = log.geometry[i]
            s = log.samples[i]
            ax.plot(s[:, 0, 0], s[:, 0, 1], color="0.6", lw=0.6)
            ax.plot(s[:, 1, 0], s[:, 1, 1], color=_FACE_COLOURS[g.out_face], lw=1.2)
            ax.plot(s[0, 0, 0], s[0, 0, 1], "o", color="0.4", ms=2)
        ax.set_title(panel_title(log, d), fontsize=8)
        ax.set_xlim(-ext, ext)
        ax.set_ylim(-ext, ext)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
    handles = [
        plt.Line2D([], [], color=c, label=f"approach from {n}")
        for (n, _), c in zip(OUT_FACES, _FACE_COLOURS, strict=True)
    ]
    handles.append(plt.Line2D([], [], color="0.6", label="robot path"))
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    mass = log.spec.get("mass_kg", float("nan"))
    fig.suptitle(
        f"{log.object_id} ({log.spec.get('kind')}, {mass:.3f} kg): object paths", fontsize=9
    )
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return fig


def _footprint_half(log: ObjectLog, run: int) -> tuple[float, float]:
    from onboard.objects import rotated_half_extents

    q = log.geometry[run].object_orientation_xyzw
    h = rotated_half_extents(log.spec["bbox_half_extents_m"], q)
    return float(h[0]), float(h[1])
