"""The widest-path utility of an obstruction state, and reachability (thesis §3.1).

This module owns the *utility* the planner maximises. Thesis §3.1: a state scores
``width_min / width_robot``, where ``width_min`` is the smallest gap along the best
path from the robot to the far side of the obstruction, 0 when there is no path, so
that a score ≥ 1 means a robot can pass. The map is 2D: the arena
(:mod:`onboard.obstruction.arena`) and the objects' footprints, their meshes without Z
(:mod:`onboard.obstruction.footprint`). ``width_robot`` defaults to the e-puck's
(:data:`onboard.epuck.EPUCK1`).

Where this goes beyond the thesis, which leaves path planning open:

- **The best path is the widest one.** ``width_min`` is taken over *all* paths from the
  start region to the goal region (the maximin, or bottleneck, path), not over the path
  some planner happened to find; the score then rises monotonically as a gap opens,
  which is what biases the search early on.
- **Clearance.** Free space is a grid of ``resolution_m`` cells; a cell is blocked when
  its centre lies outside the arena bounds or inside a wall or an object footprint.
  The clearance width of a free cell is the diameter of the widest disc centred on it
  that stays inside free space: ``(2·d − 1)·resolution_m``, where ``d`` (cells) is the
  Euclidean distance from its centre to the nearest blocked cell centre
  (``scipy.ndimage.distance_transform_edt``); the ``− 1`` is because the obstacle
  boundary lies half a cell before the blocked centre on each side. A path's width is
  the smallest clearance width along it; paths are 8-connected, except that a diagonal
  step may not squeeze between two blocked cells that touch at a corner.
- **Discretisation error.** Each side of a gap is placed within ±½ cell by the centre
  rule and a ridge between two cells is sampled at a cell centre, so a gap of true
  width ``g`` measures ``g − 2·resolution_m < width_m ≤ g + resolution_m``; with
  boundaries on cell edges it measures ``g`` (odd number of cells across) or
  ``g − resolution_m`` (even). ``tests/test_obstruction_utility.py`` pins this down.
  Features thinner than one cell may not block (a leak one or two cells wide, which no
  robot wider than two cells fits through); every obstacle blocks at least one cell.
- **Every robot's way** (``also_from_xy``, for a team): thesis §3.1 asks for "a path
  from all robots' locations to the opposite side". The start region stands for the
  robots' locations when there is one robot (as it always has); with a team each
  robot's own location must be joined to the goal too, so the score is that of the
  narrowest of the widest paths from the start region and from every robot (0 when any
  is cut off), found by the same bisection with all sources checked per threshold.
- **Reachability** (:func:`reachable`): whether a robot of a given width can drive from
  one point to another without touching anything, and how far (the planner's check that
  an approach pose can be reached without pushing something else, and its drive-distance
  resource).

Speed: the planner evaluates the utility after every imagined push and the reachability
of every push's approach pose. A :class:`UtilityEvaluator` rasterises the walls once; per
set of obstacles it rasterises the object footprints (scanline) and runs one distance
transform; the utility is a binary search for the bottleneck over connected-component
labellings (``scipy.ndimage.label``); a reachability is a labelling of the cells a robot
fits in and a Dijkstra search (``scipy.sparse.csgraph``) from the robot's cell. The path,
when asked for, is a Dijkstra search inside the cells at least as wide as the bottleneck.

What one state's map gives is kept, so asking again costs nothing and gives the same
answer (every method stays a function of its arguments): the evaluator keeps the
clearance maps of the last :data:`MAPS_KEPT` sets of obstacles, found again by the exact
obstacle coordinates or, failing that, by the exact rasterised grid (a push that moved
an object by less than a cell leaves the grid as it was, and the utility is then not
computed again); each map keeps its utilities and the labelling of the cells a robot
fits in; the evaluator keeps the Dijkstra trees of the last :data:`TREES_KEPT` (map,
start cell) pairs, from which a path to any other cell is read off (the planner asks
for every approach pose of one state from the same robot position). Measured on the
2241 pushes a TTS search of the suite asks for (60 iterations per scenario), 94 % ask
about one of the eight states asked about last. What is kept takes about 1.3 MB at most
(rubble). ``keep=False`` keeps nothing from one call to the next: the baseline of
``onboard bench imagination --pushes``.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from onboard.epuck import EPUCK1
from onboard.errors import ConfigError
from onboard.obstruction.arena import Arena, Point, Rect

__all__ = [
    "MAPS_KEPT",
    "TREES_KEPT",
    "ClearanceMap",
    "Reachability",
    "UtilityEvaluator",
    "WidestPath",
    "reachable",
    "widest_path",
]

_SQRT2 = math.sqrt(2.0)

MAPS_KEPT = 8
"""Clearance maps an evaluator keeps (the last sets of obstacles asked about)."""
TREES_KEPT = 4
"""Dijkstra trees (one per clearance map and start cell) an evaluator keeps."""


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class WidestPath:
    """The utility of one state (thesis §3.1) and the path that attains it."""

    width_m: float  # max over start→goal paths of the min clearance width; 0: no path
    score: float  # width_m / robot_width_m, the thesis' utility
    passable: bool  # score >= 1
    robot_width_m: float
    resolution_m: float  # width_m is exact to about one cell (module docstring)
    path: tuple[Point, ...] | None = None  # cell centres start→goal, collinear runs merged
    bottleneck_xy: Point | None = None  # where the path is narrowest (with the path only)
    gap: tuple[Point, Point] | None = None  # a segment of length width_m across it


@dataclass(frozen=True)
class Reachability:
    """Whether a robot can drive from one point to another; truthy when it can."""

    reachable: bool
    length_m: float  # drive distance along the grid path; inf when unreachable
    path: tuple[Point, ...] | None = None  # from_xy, turning points…, to_xy

    def __bool__(self) -> bool:
        return self.reachable


@dataclass(frozen=True, eq=False)
class ClearanceMap:
    """The grid of one state: which cells are free and how far each is from blocked.

    Arrays are padded with a ring of blocked cells; cell (row J, column I) of the padded
    grid has its centre at ``(x_min + (I − ½)·r, y_min + (J − ½)·r)``.
    """

    arena: Arena
    free: np.ndarray = field(repr=False)  # (H, W) bool, read-only
    d2: np.ndarray = field(repr=False)  # (H, W) int: squared distance (cells²) to blocked
    # What has been computed from this map (utilities, the admissible cells and their
    # labelling), so that a map asked about again answers at once; never part of equality.
    _memo: dict[Hashable, Any] = field(default_factory=dict, repr=False, compare=False)

    def width_at(self, xy: Sequence[float]) -> float:
        """Clearance width (m) of the cell containing ``xy``; 0 when blocked."""
        j, i = _cell_of(self.arena, self.free.shape, xy)
        return _width_of_d2(int(self.d2[j, i]), self.arena.resolution_m)


# --------------------------------------------------------------------------- evaluator


class UtilityEvaluator:
    """Widest-path utility and reachability on one arena, walls rasterised once.

    The constructor takes configuration only and is cheap; every method is a function of
    its arguments: what the evaluator keeps (the module docstring: Speed) only saves
    recomputing an answer, so results do not depend on call order.
    """

    def __init__(
        self,
        arena: Arena,
        robot_width_m: float = EPUCK1.width_m,
        resolution_m: float | None = None,
        *,
        keep: bool = True,
    ) -> None:
        if resolution_m is not None and resolution_m != arena.resolution_m:
            arena = replace(arena, resolution_m=resolution_m)
        if not (math.isfinite(robot_width_m) and robot_width_m > 0):
            raise ConfigError(
                f"robot_width_m {robot_width_m!r} must be positive", subject="utility"
            )
        self.arena = arena
        self.robot_width_m = float(robot_width_m)
        r = arena.resolution_m
        x0, x1, y0, y1 = arena.bounds
        self._nx = max(1, math.ceil((x1 - x0) / r - 1e-9))
        self._ny = max(1, math.ceil((y1 - y0) / r - 1e-9))
        shape = (self._ny + 2, self._nx + 2)
        blocked = np.ones(shape, dtype=bool)
        blocked[1:-1, 1:-1] = False
        xs = x0 + (np.arange(shape[1]) - 0.5) * r
        ys = y0 + (np.arange(shape[0]) - 0.5) * r
        blocked[:, xs > x1] = True  # a last column sticking out of the bounds
        blocked[ys > y1, :] = True
        for wall in arena.walls:
            _fill_polygon(blocked, np.asarray(wall), x0, y0, r)
        blocked.setflags(write=False)
        self._static = blocked
        self._start = _rect_mask(arena.start, shape, x0, y0, r)
        self._goal = _rect_mask(arena.goal, shape, x0, y0, r)
        # Admissible cells for reachability: clearance width >= robot width, i.e.
        # (2√k − 1)·r >= w.
        self._k_min = max(1, math.ceil(((self.robot_width_m / r + 1.0) / 2.0) ** 2 - 1e-9))
        # ``keep=False`` keeps nothing from one call to the next (module docstring: Speed).
        self._maps_kept, self._trees_kept = (MAPS_KEPT, TREES_KEPT) if keep else (0, 0)
        self._lock = threading.Lock()  # guards the kept maps and trees below
        self._maps: OrderedDict[bytes, ClearanceMap] = OrderedDict()  # by obstacle coordinates
        self._grids: OrderedDict[bytes, ClearanceMap] = OrderedDict()  # by rasterised grid
        self._trees: OrderedDict[tuple[Any, ...], _Tree] = OrderedDict()

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the padded grid."""
        return self._static.shape  # type: ignore[return-value]

    def clearance(self, obstacles: Sequence[np.ndarray] | ClearanceMap) -> ClearanceMap:
        """Rasterise ``obstacles`` (polygons, m) over the walls and measure clearance."""
        if isinstance(obstacles, ClearanceMap):
            if obstacles.arena != self.arena:
                raise ConfigError("the clearance map is of another arena", subject="utility")
            return obstacles
        a = self.arena
        polys = []
        for k, poly in enumerate(obstacles):
            pts = np.asarray(poly, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1 or not np.isfinite(pts).all():
                raise ConfigError(
                    f"obstacle {k} is not an array of finite (x, y) points",
                    subject="utility",
                    hint="pass polygons as (K, 2) arrays, e.g. from footprint()",
                )
            polys.append(pts)
        # The exact coordinates, each polygon preceded by its length: equal keys, equal maps.
        key = b"".join(len(p).to_bytes(4, "little") + p.tobytes() for p in polys)
        kept = self._kept(self._maps, key)
        if kept is not None:
            return kept
        blocked = self._static.copy()
        x0, y0 = a.bounds[0], a.bounds[2]
        simple = []
        for pts in polys:
            if len(pts) >= 3 and _is_convex(pts):
                simple.append(pts)
            else:
                _fill_polygon(blocked, pts, x0, y0, a.resolution_m)
        if simple:
            _fill_convex(blocked, simple, x0, y0, a.resolution_m)
        grid = np.packbits(blocked).tobytes()  # the map is a function of the grid alone
        cmap = self._kept(self._grids, grid)
        if cmap is None:
            free = ~blocked
            dist = ndimage.distance_transform_edt(free)
            d2 = np.rint(dist * dist).astype(np.int32)
            free.setflags(write=False)
            d2.setflags(write=False)
            cmap = ClearanceMap(arena=a, free=free, d2=d2)
            self._keep(self._grids, grid, cmap, self._maps_kept)
        self._keep(self._maps, key, cmap, self._maps_kept)
        return cmap

    def _kept(self, kept: OrderedDict[Any, Any], key: Hashable) -> Any:
        """The entry of ``kept`` under ``key`` (now the most recently used), or None."""
        with self._lock:
            value = kept.get(key)
            if value is not None:
                kept.move_to_end(key)
            return value

    def _keep(self, kept: OrderedDict[Any, Any], key: Hashable, value: Any, n: int) -> None:
        """Keep ``value`` under ``key``, dropping the least recently used beyond ``n``."""
        with self._lock:
            kept[key] = value
            kept.move_to_end(key)
            while len(kept) > n:
                kept.popitem(last=False)

    def widest_path(
        self,
        obstacles: Sequence[np.ndarray] | ClearanceMap,
        *,
        with_path: bool = True,
        start_xy: Sequence[float] | None = None,
        also_from_xy: Sequence[Sequence[float]] = (),
    ) -> WidestPath:
        """The utility of the state with these obstacles (see :func:`widest_path`)."""
        cmap = self.clearance(obstacles)
        key = (  # a map may be shared by evaluators of robots of other widths
            "widest",
            self.robot_width_m,
            with_path,
            None if start_xy is None else tuple(float(v) for v in start_xy),
            tuple(tuple(float(v) for v in xy) for xy in also_from_xy),
        )
        found = cmap._memo.get(key)
        if found is None:
            found = self._widest_path(cmap, with_path, start_xy, also_from_xy)
            cmap._memo[key] = found
        return found

    def _widest_path(
        self,
        cmap: ClearanceMap,
        with_path: bool,
        start_xy: Sequence[float] | None,
        also_from_xy: Sequence[Sequence[float]],
    ) -> WidestPath:
        free, d2 = cmap.free, cmap.d2
        r = self.arena.resolution_m
        if start_xy is None:
            start = self._start & free
        else:
            start = _disc_mask(self.arena, free.shape, start_xy, self.robot_width_m / 2) & free
        goal = self._goal & free
        none = WidestPath(0.0, 0.0, False, self.robot_width_m, r)
        # Every robot of ``also_from_xy`` must reach the goal too: the bottleneck is then
        # the narrowest of their widest paths (thesis §3.1: "from all robots' locations").
        others = [
            _disc_mask(self.arena, free.shape, xy, self.robot_width_m / 2) & free
            for xy in also_from_xy
        ]
        if not start.any() or not goal.any() or not all(m.any() for m in others):
            return none
        hi = int(min(d2[start].max(), d2[goal].max(), *(d2[m].max() for m in others)))
        # Candidate thresholds: the squared distances that occur (the answer is one).
        present = np.flatnonzero(np.bincount(d2[free].ravel(), minlength=hi + 1)[: hi + 1])
        present = present[present >= 1]
        if others:
            sources = [start, *others]

            def joined(k: int) -> bool:
                return _all_joined(d2, k, sources, goal)
        else:

            def joined(k: int) -> bool:
                return _joined(d2, k, start, goal)

        if not joined(1):
            return none
        lo_i, hi_i = 0, len(present) - 1  # invariant: present[lo_i] is feasible
        while lo_i < hi_i:
            mid = (lo_i + hi_i + 1) // 2
            if joined(int(present[mid])):
                lo_i = mid
            else:
                hi_i = mid - 1
        k = int(present[lo_i])
        width = _width_of_d2(k, r)
        score = width / self.robot_width_m
        if not with_path:
            return WidestPath(width, score, score >= 1.0, self.robot_width_m, r)
        region = d2 >= k
        labels, _ = ndimage.label(region, structure=_structure(k))
        ok = np.zeros(labels.max() + 1, dtype=bool)
        ok[labels[start]] = True
        ok &= np.bincount(labels[goal].ravel(), minlength=len(ok)).astype(bool)
        ok[0] = False
        region = ok[labels]
        # Cost per metre grows near obstacles, so the path keeps clear of them except
        # where it must: its narrowest cell is then the bottleneck, not a grazed wall.
        width_cells = 2.0 * np.sqrt(d2) - 1.0
        penalty = 1.0 + (self.robot_width_m / (r * np.maximum(width_cells, 1.0))) ** 2
        graph = _GridGraph(region, free, penalty)
        cells = graph.cells(graph.tree(region & start), region & goal)
        widths = width_cells[cells[:, 0], cells[:, 1]]
        narrow = np.flatnonzero(widths <= widths.min() + 1e-9)
        runs = np.split(narrow, np.flatnonzero(np.diff(narrow) > 1) + 1)
        b = cells[int(runs[0][len(runs[0]) // 2])]  # middle of the first narrowest run
        bxy = _centre(self.arena, b)
        gap = _gap_segment(self.arena, free, b, int(d2[b[0], b[1]]), width)
        path = tuple(_centre(self.arena, c) for c in _merge_collinear(cells))
        return WidestPath(width, score, score >= 1.0, self.robot_width_m, r, path, bxy, gap)

    def reachable(
        self,
        obstacles: Sequence[np.ndarray] | ClearanceMap,
        from_xy: Sequence[float],
        to_xy: Sequence[float],
        *,
        snap_m: float | None = None,
        with_path: bool = False,
    ) -> Reachability:
        """Can the robot drive from ``from_xy`` to ``to_xy`` (see :func:`reachable`)."""
        cmap = self.clearance(obstacles)
        a = self.arena
        r = a.resolution_m
        snap = 2.0 * r if snap_m is None else float(snap_m)
        admissible = cmap._memo.get(("admissible", self._k_min))
        if admissible is None:
            ok = cmap.d2 >= self._k_min
            labels, _ = ndimage.label(ok, structure=_structure(self._k_min))
            admissible = cmap._memo[("admissible", self._k_min)] = (ok, labels)
        ok, labels = admissible
        src = _snap(a, ok, from_xy, snap)
        dst = _snap(a, ok, to_xy, snap)
        unreachable = Reachability(False, math.inf, None)
        if src is None or dst is None:
            return unreachable
        lab = labels[src]
        if lab != labels[dst]:
            return unreachable
        tree = self._tree(cmap, labels, src)
        region = tree.graph.region
        g_mask = np.zeros_like(region)
        g_mask[dst] = True
        cells = tree.graph.cells(tree.dist_pred, g_mask)
        pts = np.array(
            [
                tuple(map(float, from_xy)),
                *(_centre(a, c) for c in _merge_collinear(cells)),
                tuple(map(float, to_xy)),
            ]
        )
        pts = _pull_string(a, region, pts)
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        path = tuple((float(x), float(y)) for x, y in pts) if with_path else None
        return Reachability(True, length, path)

    def _tree(self, cmap: ClearanceMap, labels: np.ndarray, src: tuple[int, int]) -> _Tree:
        """The shortest-path tree from cell ``src`` through the admissible cells of its
        component, kept for the next :data:`TREES_KEPT` asks (module docstring: Speed)."""
        key = (cmap, int(src[0]), int(src[1]))
        tree = self._kept(self._trees, key)
        if tree is None:
            graph = None
            with self._lock:  # another start cell of the same component: its graph
                for (m, _, _), t in self._trees.items():
                    if m is cmap and t.graph.region[src]:
                        graph = t.graph
                        break
            if graph is None:
                graph = _GridGraph(labels == labels[src], cmap.free, None)
            s_mask = np.zeros_like(graph.region)
            s_mask[src] = True
            tree = _Tree(graph, graph.tree(s_mask))
            self._keep(self._trees, key, tree, self._trees_kept)
        return tree


def widest_path(
    arena: Arena,
    obstacles: Sequence[np.ndarray],
    *,
    robot_width_m: float = EPUCK1.width_m,
    with_path: bool = True,
    start_xy: Sequence[float] | None = None,
    also_from_xy: Sequence[Sequence[float]] = (),
) -> WidestPath:
    """The utility of a state: the widest path from the start region to the goal region.

    ``width_m`` is the maximum over 8-connected paths of the minimum clearance width
    along the path (module docstring), ``score = width_m / robot_width_m`` (0 when start
    and goal are disconnected), ``passable = score >= 1``. ``start_xy`` replaces the
    start region by the cells a robot centred there covers (thesis: "from the current
    position of the robot"). ``also_from_xy`` are more robots' positions (a team's, thesis
    §3.1: "a path from all robots' locations to the opposite side"): each robot's cells
    must be joined to the goal as well, so ``width_m`` is the narrowest of the widest
    paths from the start and from every one of them (0 if any is cut off); the path
    returned is the start's. ``with_path=False`` skips the path, the bottleneck and the
    gap (under half the time: for the planner's inner loop). For repeated calls on one
    arena use :class:`UtilityEvaluator`.
    """
    ev = UtilityEvaluator(arena, robot_width_m)
    return ev.widest_path(
        obstacles, with_path=with_path, start_xy=start_xy, also_from_xy=also_from_xy
    )


def reachable(
    arena: Arena,
    obstacles: Sequence[np.ndarray],
    from_xy: Sequence[float],
    to_xy: Sequence[float],
    *,
    robot_width_m: float = EPUCK1.width_m,
    snap_m: float | None = None,
    with_path: bool = False,
) -> Reachability:
    """Can a robot of ``robot_width_m`` drive from ``from_xy`` to ``to_xy`` untouched?

    It may use the free cells whose clearance width is at least its width (its centre
    keeps ``robot_width_m / 2`` from everything), 8-connected. An end point whose own
    cell is too narrow — a robot in contact with the object it just pushed — is moved to
    the nearest admissible cell within ``snap_m`` (default two cells, the discretisation
    error). ``length_m`` is the drive distance along the shortest 8-connected grid path
    from ``from_xy`` through cell centres to ``to_xy``, shortened by string pulling
    (straight shortcuts over admissible cells): raw 8-connected steps would overestimate
    a straight line by up to 8 %. The result is truthy when reachable.
    """
    ev = UtilityEvaluator(arena, robot_width_m)
    return ev.reachable(obstacles, from_xy, to_xy, snap_m=snap_m, with_path=with_path)


# --------------------------------------------------------------------------- grid helpers


def _width_of_d2(k: int, r: float) -> float:
    return 0.0 if k <= 0 else (2.0 * math.sqrt(k) - 1.0) * r


_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


def _structure(k: int) -> np.ndarray:
    # Cells with d² >= 2 have no blocked orthogonal neighbour, so 8-connectivity never
    # squeezes between blocked corners; at d² = 1 it could, and 4-connectivity gives
    # exactly the no-corner-cutting 8-connected components.
    return _FOUR if k <= 1 else _EIGHT


def _joined(d2: np.ndarray, k: int, start: np.ndarray, goal: np.ndarray) -> bool:
    labels, n = ndimage.label(d2 >= k, structure=_structure(k))
    seen = np.zeros(n + 1, dtype=bool)
    seen[labels[start]] = True
    seen[0] = False
    return bool(seen[labels[goal]].any())


def _all_joined(d2: np.ndarray, k: int, sources: Sequence[np.ndarray], goal: np.ndarray) -> bool:
    """Whether every one of ``sources`` is joined to ``goal`` through cells of d² ≥ k."""
    labels, n = ndimage.label(d2 >= k, structure=_structure(k))
    reached = np.zeros(n + 1, dtype=bool)
    reached[labels[goal]] = True
    reached[0] = False
    return all(bool(reached[labels[s]].any()) for s in sources)


def _is_convex(poly: np.ndarray) -> bool:
    """Whether the polygon turns one way only (then every row crosses it at most twice)."""
    e = np.concatenate([poly[1:], poly[:1]]) - poly
    f = np.concatenate([e[1:], e[:1]])
    turn = e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]
    return bool(turn.min() >= -1e-15 or turn.max() <= 1e-15)


def _fill_polygon(blocked: np.ndarray, poly: np.ndarray, x0: float, y0: float, r: float) -> None:
    """Block the cells of the padded grid whose centres lie inside ``poly`` (even-odd
    rule, scanline; any polygon whose edges do not cross). A polygon that covers no
    centre blocks the cell containing its vertex mean, so that no object is invisible."""
    h, w = blocked.shape
    py = poly[:, 1]
    j_lo = max(1, math.ceil((py.min() - y0) / r + 0.5))
    j_hi = min(h - 2, math.floor((py.max() - y0) / r + 0.5))
    if j_lo <= j_hi and len(poly) >= 3:
        yc = y0 + (np.arange(j_lo, j_hi + 1) - 0.5) * r
        ax, ay = poly[:, 0], py
        bx, by = np.concatenate([ax[1:], ax[:1]]), np.concatenate([ay[1:], ay[:1]])
        # Half-open rule: an edge crosses row y when lo <= y < hi (vertices count once).
        lo, hi = np.minimum(ay, by)[:, None], np.maximum(ay, by)[:, None]
        cross = (yc >= lo) & (yc < hi)
        dy = by - ay
        slope = np.divide(bx - ax, dy, out=np.zeros_like(dy), where=dy != 0)
        xs = ax[:, None] + (yc - ay[:, None]) * slope[:, None]
        counts = cross.sum(axis=0)
        if counts.max() <= 2:  # convex, or convex on every row: one interval per row
            intervals = [(np.where(cross, xs, np.inf).min(0), np.where(cross, xs, -np.inf).max(0))]
        else:
            xs = np.sort(np.where(cross, xs, np.inf), axis=0)
            intervals = [(xs[2 * p], xs[2 * p + 1]) for p in range(int(counts.max()) // 2)]
        filled = False
        sub = blocked[j_lo : j_hi + 1]
        for xl, xr in intervals:
            il = np.maximum(np.ceil((xl - x0) / r + 0.5), 1)  # inf where the row has no pair
            ir = np.minimum(np.floor((xr - x0) / r + 0.5), w - 2)
            rows = il <= ir
            if not rows.any():
                continue
            i_min, i_max = int(il[rows].min()), int(ir[rows].max())
            c = np.arange(i_min, i_max + 1)
            sub[:, i_min : i_max + 1] |= (c >= il[:, None]) & (c <= ir[:, None])
            filled = True
        if filled:
            return
    _block_cell(blocked, poly.mean(axis=0), x0, y0, r)


def _fill_convex(
    blocked: np.ndarray, polys: list[np.ndarray], x0: float, y0: float, r: float
) -> None:
    """:func:`_fill_polygon` for many polygons at once, each crossing every row at most
    twice (convex ones: every footprint). One pass of array operations for all of
    them, which is what keeps the per-state cost flat in the number of objects."""
    h, w = blocked.shape
    k_max = max(len(p) for p in polys)
    n = len(polys)
    a = np.empty((n, k_max, 2))
    b = np.empty((n, k_max, 2))
    for q, p in enumerate(polys):  # edge k runs from a[q, k] to b[q, k]; padding: null edges
        m = len(p)
        a[q, :m] = p
        b[q, : m - 1] = p[1:]
        a[q, m:] = b[q, m - 1 :] = p[0]
    j_lo = np.maximum(1, np.ceil((a[:, :, 1].min(axis=1) - y0) / r + 0.5)).astype(np.int64)
    j_hi = np.minimum(h - 2, np.floor((a[:, :, 1].max(axis=1) - y0) / r + 0.5)).astype(np.int64)
    span = int(max(1, (j_hi - j_lo + 1).max()))
    rows = j_lo[:, None] + np.arange(span)  # (n, span)
    yc = (y0 + (rows - 0.5) * r)[:, None, :]  # (n, 1, span)
    ax, ay, bx, by = a[:, :, 0:1], a[:, :, 1:2], b[:, :, 0:1], b[:, :, 1:2]  # (n, k, 1)
    cross = (yc >= np.minimum(ay, by)) & (yc < np.maximum(ay, by))  # (n, k, span)
    dy = by - ay
    slope = np.divide(bx - ax, dy, out=np.zeros_like(dy), where=dy != 0)
    xs = ax + (yc - ay) * slope
    xl = np.where(cross, xs, np.inf).min(axis=1)  # (n, span)
    xr = np.where(cross, xs, -np.inf).max(axis=1)
    il = np.maximum(np.ceil((xl - x0) / r + 0.5), 1)
    ir = np.minimum(np.floor((xr - x0) / r + 0.5), w - 2)
    ok = (il <= ir) & (rows <= j_hi[:, None])
    if ok.any():
        # Difference array over the rows and columns touched: +1 where a row's run
        # starts, −1 after it ends; a cumulative sum along each row then fills the runs.
        rr, cl, cr = rows[ok], il[ok].astype(np.int64), ir[ok].astype(np.int64)
        r0, c0 = int(rr.min()), int(cl.min())
        nr, stride = int(rr.max()) - r0 + 1, int(cr.max()) - c0 + 2
        size = nr * stride
        base = (rr - r0) * stride - c0
        diff = np.bincount(base + cl, minlength=size) - np.bincount(base + cr + 1, minlength=size)
        runs = np.cumsum(diff.reshape(nr, stride), axis=1)[:, :-1] > 0
        blocked[r0 : r0 + nr, c0 : c0 + stride - 1] |= runs
    for q in np.flatnonzero(~ok.any(axis=1)):  # covers no centre: block one cell
        _block_cell(blocked, polys[q].mean(axis=0), x0, y0, r)


def _block_cell(blocked: np.ndarray, xy: np.ndarray, x0: float, y0: float, r: float) -> None:
    h, w = blocked.shape
    i = math.floor((float(xy[0]) - x0) / r) + 1
    j = math.floor((float(xy[1]) - y0) / r) + 1
    if 1 <= i <= w - 2 and 1 <= j <= h - 2:
        blocked[j, i] = True


def _rect_mask(rect: Rect, shape: tuple[int, ...], x0: float, y0: float, r: float) -> np.ndarray:
    """Cells whose centres lie in ``rect``; if none does, the cell containing its centre."""
    mask = np.zeros(shape, dtype=bool)
    i_lo = max(1, math.ceil((rect[0] - x0) / r + 0.5))
    i_hi = min(shape[1] - 2, math.floor((rect[1] - x0) / r + 0.5))
    j_lo = max(1, math.ceil((rect[2] - y0) / r + 0.5))
    j_hi = min(shape[0] - 2, math.floor((rect[3] - y0) / r + 0.5))
    if i_lo <= i_hi and j_lo <= j_hi:
        mask[j_lo : j_hi + 1, i_lo : i_hi + 1] = True
    else:
        i = math.floor(((rect[0] + rect[1]) / 2 - x0) / r) + 1
        j = math.floor(((rect[2] + rect[3]) / 2 - y0) / r) + 1
        if 1 <= i <= shape[1] - 2 and 1 <= j <= shape[0] - 2:
            mask[j, i] = True
    return mask


def _cell_of(arena: Arena, shape: tuple[int, ...], xy: Sequence[float]) -> tuple[int, int]:
    r = arena.resolution_m
    i = math.floor((float(xy[0]) - arena.bounds[0]) / r) + 1
    j = math.floor((float(xy[1]) - arena.bounds[2]) / r) + 1
    return (min(max(j, 0), shape[0] - 1), min(max(i, 0), shape[1] - 1))


def _centre(arena: Arena, cell: Any) -> Point:
    r = arena.resolution_m
    return (
        arena.bounds[0] + (int(cell[1]) - 0.5) * r,
        arena.bounds[2] + (int(cell[0]) - 0.5) * r,
    )


def _window(
    arena: Arena, shape: tuple[int, ...], xy: Sequence[float], radius_m: float
) -> tuple[slice, slice, np.ndarray]:
    """Rows, columns and squared centre distances (m²) of the cells near ``xy``."""
    r = arena.resolution_m
    j, i = _cell_of(arena, shape, xy)
    n = math.ceil(radius_m / r) + 1
    rows = slice(max(0, j - n), min(shape[0], j + n + 1))
    cols = slice(max(0, i - n), min(shape[1], i + n + 1))
    xc = arena.bounds[0] + (np.arange(cols.start, cols.stop) - 0.5) * r
    yc = arena.bounds[2] + (np.arange(rows.start, rows.stop) - 0.5) * r
    dd = (yc[:, None] - float(xy[1])) ** 2 + (xc[None, :] - float(xy[0])) ** 2
    return rows, cols, dd


def _disc_mask(
    arena: Arena, shape: tuple[int, ...], xy: Sequence[float], radius_m: float
) -> np.ndarray:
    """Cells whose centres lie within ``radius_m`` of ``xy``, at least the one holding it."""
    mask = np.zeros(shape, dtype=bool)
    rows, cols, dd = _window(arena, shape, xy, radius_m)
    mask[rows, cols] = dd <= radius_m * radius_m
    mask[_cell_of(arena, shape, xy)] = True
    return mask


def _snap(
    arena: Arena, ok: np.ndarray, xy: Sequence[float], snap_m: float
) -> tuple[int, int] | None:
    """The admissible cell holding ``xy``, else the nearest within ``snap_m``, else None."""
    cell = _cell_of(arena, ok.shape, xy)
    if ok[cell]:
        return cell
    rows, cols, dd = _window(arena, ok.shape, xy, snap_m)
    dd = np.where(ok[rows, cols] & (dd <= snap_m * snap_m), dd, np.inf)
    flat = int(np.argmin(dd))
    if not np.isfinite(dd.flat[flat]):
        return None
    dj, di = divmod(flat, dd.shape[1])
    return (rows.start + dj, cols.start + di)


# The four forward neighbour offsets (row, column); the other four are their reverses.
_OFFSETS = ((0, 1), (1, 0), (1, 1), (1, -1))


class _GridGraph:
    """The 8-connected graph of the cells of ``region``: a step costs its length (cells)
    times the mean ``penalty`` of its two cells (1 without penalty); a diagonal step needs
    one of the two cells beside it free (no squeezing between blocked corners)."""

    def __init__(self, region: np.ndarray, free: np.ndarray, penalty: np.ndarray | None) -> None:
        h, w = region.shape
        index = np.full(region.shape, -1, dtype=np.int64)
        n = int(region.sum())
        index[region] = np.arange(n)
        src, dst, cost = [], [], []
        for dj, di in _OFFSETS:
            a = (slice(0, h - dj), slice(max(0, -di), w - max(0, di)))
            b = (slice(dj, h), slice(max(0, di), w - max(0, -di)))
            both = region[a] & region[b]
            if dj and di:
                side1 = free[slice(0, h - 1), b[1]]  # (row j, column i + di)
                side2 = free[slice(1, h), a[1]]  # (row j + 1, column i)
                both &= side1 | side2
            ia, ib = index[a][both], index[b][both]
            step = _SQRT2 if (dj and di) else 1.0
            if penalty is None:
                c = np.full(len(ia), step)
            else:
                c = step * 0.5 * (penalty[a][both] + penalty[b][both])
            src.append(ia)
            dst.append(ib)
            cost.append(c)
        self.region = region
        self.index = index
        self.flat = np.flatnonzero(region)  # node -> flat cell index (row-major, as index)
        self.matrix = coo_matrix(
            (np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
        ).tocsr()

    def tree(self, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and predecessors of the cheapest paths from any ``start`` cell."""
        sources = self.index[start & self.region]
        dist, pred, _ = dijkstra(
            self.matrix, directed=False, indices=sources, return_predecessors=True, min_only=True
        )
        return dist, pred

    def cells(self, dist_pred: tuple[np.ndarray, np.ndarray], goal: np.ndarray) -> np.ndarray:
        """Cells (N, 2: row, column) of the cheapest path of the tree to any ``goal`` cell.
        The caller guarantees that the goal is connected to the tree's start."""
        dist, pred = dist_pred
        targets = self.index[goal & self.region]
        node = int(targets[np.argmin(dist[targets])])
        chain = [node]
        while pred[node] >= 0:
            node = int(pred[node])
            chain.append(node)
        rows, cols = np.divmod(self.flat[np.asarray(chain[::-1])], self.region.shape[1])
        return np.stack([rows, cols], axis=1)


@dataclass(frozen=True, eq=False)
class _Tree:
    """A shortest-path tree of a :class:`_GridGraph` from one start cell."""

    graph: _GridGraph
    dist_pred: tuple[np.ndarray, np.ndarray]


def _pull_string(arena: Arena, region: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Shortcut the polyline ``pts`` wherever a straight segment stays in ``region``
    (greedy string pulling): 8-connected grid paths are up to 8 % longer than the
    straight line, a pulled one is within a cell or so of the shortest path."""
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not _segment_inside(arena, region, pts[i], pts[j]):
            j -= 1
        out.append(pts[j])
        i = j
    return np.asarray(out)


def _segment_inside(arena: Arena, region: np.ndarray, p: np.ndarray, q: np.ndarray) -> bool:
    """Whether every cell the segment p→q passes (sampled every ¼ cell) is in region."""
    r = arena.resolution_m
    n = max(2, math.ceil(4.0 * float(np.hypot(*(q - p))) / r) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    xy = p + t * (q - p)
    i = np.floor((xy[:, 0] - arena.bounds[0]) / r).astype(np.int64) + 1
    j = np.floor((xy[:, 1] - arena.bounds[2]) / r).astype(np.int64) + 1
    h, w = region.shape
    if i.min() < 0 or j.min() < 0 or i.max() >= w or j.max() >= h:
        return False
    inner = region[j[1:-1], i[1:-1]]  # the end points may be snapped, off the region
    return bool(inner.all())


def _merge_collinear(cells: np.ndarray) -> np.ndarray:
    if len(cells) <= 2:
        return cells
    step = np.diff(cells, axis=0)
    turn = np.any(step[1:] != step[:-1], axis=1)
    keep = np.concatenate([[True], turn, [True]])
    return cells[keep]


def _gap_segment(
    arena: Arena, free: np.ndarray, cell: np.ndarray, k: int, width_m: float
) -> tuple[Point, Point]:
    """A segment of length ``width_m`` across the gap at ``cell``: from the boundary of
    its nearest blocked cell, through the cell centre, to the other side."""
    r = arena.resolution_m
    j, i = int(cell[0]), int(cell[1])
    n = math.isqrt(k) + 2
    rows = slice(max(0, j - n), min(free.shape[0], j + n + 1))
    cols = slice(max(0, i - n), min(free.shape[1], i + n + 1))
    jj, ii = np.mgrid[rows, cols]
    dd = np.where(free[rows, cols], np.inf, (jj - j) ** 2 + (ii - i) ** 2)
    flat = int(np.argmin(dd))
    u = np.array([ii.flat[flat] - i, jj.flat[flat] - j], dtype=float)
    u /= max(float(np.linalg.norm(u)), 1e-12)
    c = np.asarray(_centre(arena, cell))
    near = c + u * (math.sqrt(k) - 0.5) * r
    far = near - u * width_m
    return ((float(near[0]), float(near[1])), (float(far[0]), float(far[1])))
