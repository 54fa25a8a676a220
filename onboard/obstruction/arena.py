"""The arena of an obstruction: the static part of its 2D map (thesis §3.1).

Bounds, where the robots start, the goal on the far side of the obstruction, and the
walls, in the arena frame (metres), with the grid resolution the utility rasterises
them at. The objects are not part of it: they move, and the utility takes their
footprints per state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from onboard.errors import ConfigError

__all__ = ["DEFAULT_RESOLUTION_M", "Arena", "Point", "Rect"]

DEFAULT_RESOLUTION_M = 0.005
"""Grid cell edge (m): 14 cells across an e-puck."""

Rect = tuple[float, float, float, float]  # (x_min, x_max, y_min, y_max), metres
Point = tuple[float, float]


def _check_rect(name: str, rect: Sequence[float]) -> Rect:
    if len(rect) != 4 or not all(math.isfinite(float(v)) for v in rect):
        raise ConfigError(
            f"{name} {tuple(rect)!r} must be four finite numbers",
            subject="arena",
            hint="give (x_min, x_max, y_min, y_max) in metres",
        )
    x0, x1, y0, y1 = (float(v) for v in rect)
    if not (x0 < x1 and y0 < y1):
        raise ConfigError(
            f"{name} {tuple(rect)!r} is empty",
            subject="arena",
            hint="give (x_min, x_max, y_min, y_max) with x_min < x_max and y_min < y_max",
        )
    return (x0, x1, y0, y1)


@dataclass(frozen=True)
class Arena:
    """The static part of an obstruction's 2D map.

    An obstruction scenario is typically a corridor along +x (:meth:`corridor`): walls
    along its sides, objects blocking it around x = 0, robots starting at x < 0 and the
    goal the far side. The bounds count as walls.
    """

    bounds: Rect  # (x_min, x_max, y_min, y_max), m; outside is blocked
    start: Rect  # where robots start (same layout), m
    goal: Rect  # the far side of the obstruction (same layout), m
    walls: tuple[tuple[Point, ...], ...] = ()  # static obstacles: polygons (any, non-crossing), m
    resolution_m: float = DEFAULT_RESOLUTION_M  # grid cell edge

    def __post_init__(self) -> None:
        object.__setattr__(self, "bounds", _check_rect("bounds", self.bounds))
        object.__setattr__(self, "start", _check_rect("start region", self.start))
        object.__setattr__(self, "goal", _check_rect("goal region", self.goal))
        walls = []
        for k, w in enumerate(self.walls):
            pts = np.asarray(w, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3 or not np.isfinite(pts).all():
                raise ConfigError(
                    f"wall {k} is not a polygon of at least 3 finite (x, y) points",
                    subject="arena",
                )
            walls.append(tuple((float(x), float(y)) for x, y in pts))
        object.__setattr__(self, "walls", tuple(walls))
        r = self.resolution_m
        if not (isinstance(r, int | float) and math.isfinite(r) and r > 0):
            raise ConfigError(f"resolution_m {r!r} must be positive", subject="arena")
        x0, x1, y0, y1 = self.bounds
        cells = ((x1 - x0) / r) * ((y1 - y0) / r)
        if cells > 4e6:
            raise ConfigError(
                f"the grid would have {cells:.3g} cells",
                subject="arena",
                hint="use a coarser resolution_m or smaller bounds",
            )

    @classmethod
    def corridor(
        cls,
        length_m: float = 1.0,
        width_m: float = 0.3,
        *,
        arena_width_m: float | None = None,
        end_zone_m: float = 0.15,
        resolution_m: float = DEFAULT_RESOLUTION_M,
    ) -> Arena:
        """A corridor along +x centred on the origin: ``length_m`` long, ``width_m``
        wide; the start region is its first ``end_zone_m``, the goal its last. With
        ``arena_width_m`` wider than the corridor, walls fill the sides."""
        half_l, half_w = length_m / 2.0, width_m / 2.0
        half_a = half_w if arena_width_m is None else arena_width_m / 2.0
        walls: list[tuple[Point, ...]] = []
        if half_a > half_w:
            for lo, hi in ((half_w, half_a), (-half_a, -half_w)):
                walls.append(((-half_l, lo), (half_l, lo), (half_l, hi), (-half_l, hi)))
        return cls(
            bounds=(-half_l, half_l, -half_a, half_a),
            start=(-half_l, -half_l + end_zone_m, -half_w, half_w),
            goal=(half_l - end_zone_m, half_l, -half_w, half_w),
            walls=tuple(walls),
            resolution_m=resolution_m,
        )
