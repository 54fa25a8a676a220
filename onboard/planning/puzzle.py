"""The 8-puzzle: the thesis' running example (§2.2.1) and the planner's proving ground.

Conventions of §2.2.1: a 3×3 grid, tiles 1-8 and a blank (0); the goal has the tiles
in order left to right, top to bottom, and the blank in the lower right corner; actions
move the *blank* up (U), down (D), left (L) or right (R), shifting a tile the opposite
way. A state is a tuple of 9 ints in row-major order; it is its own transposition key.

Beyond the thesis:

- Resources are a move budget (each move costs 1), default 31: the 8-puzzle's diameter,
  so every solvable start can be solved within the budget and the budget hints at
  nothing about the instance.
- Utility is 1 − h/32 with h the Manhattan distance of the tiles to their goal cells
  (32 = 8 tiles × at most 4 steps), so non-goal states score below 1 and the goal 1,
  like the obstruction utility's passability threshold (§3.1). The thesis gives no
  puzzle utility; Manhattan distance is the textbook choice.
- :class:`PuzzleMemory` is the puzzle's experience for EBTTS (§3.1): the moves taken in
  earlier solved puzzles, recalled by similarity of configurations (see its docstring).
- :func:`distance_table` is a breadth-first search from the goal over all 181 440
  solvable states; it gives exact optimal depths for the instance generator.
"""

from __future__ import annotations

import functools
import random
from collections.abc import Hashable, Iterable, Sequence
from typing import Any

import numpy as np

from onboard.planning.domain import Transition
from onboard.planning.experience import Recall

__all__ = [
    "GOAL",
    "MAX_DEPTH",
    "MOVES",
    "EightPuzzle",
    "PuzzleMemory",
    "distance_table",
    "format_state",
    "is_solvable",
    "optimal_moves",
    "parse_state",
    "random_puzzles",
    "replay",
]

PuzzleState = tuple[int, ...]

GOAL: PuzzleState = (1, 2, 3, 4, 5, 6, 7, 8, 0)
MAX_DEPTH = 31  # the hardest solvable 8-puzzles need 31 moves
MOVES: tuple[str, ...] = ("U", "D", "L", "R")
_DELTA = {"U": -3, "D": 3, "L": -1, "R": 1}
_INVERSE = {"U": "D", "D": "U", "L": "R", "R": "L"}
_MAX_MANHATTAN = 32.0


def _legal(blank: int) -> tuple[str, ...]:
    row, col = divmod(blank, 3)
    legal = []
    if row > 0:
        legal.append("U")
    if row < 2:
        legal.append("D")
    if col > 0:
        legal.append("L")
    if col < 2:
        legal.append("R")
    return tuple(legal)


_LEGAL: tuple[tuple[str, ...], ...] = tuple(_legal(b) for b in range(9))
# _MANHATTAN[tile][cell]: steps from cell to the tile's goal cell (0 for the blank).
_MANHATTAN: tuple[tuple[int, ...], ...] = tuple(
    tuple(
        0 if tile == 0 else abs(cell // 3 - (tile - 1) // 3) + abs(cell % 3 - (tile - 1) % 3)
        for cell in range(9)
    )
    for tile in range(9)
)


def is_solvable(state: Sequence[int]) -> bool:
    """Whether ``state`` can reach the goal: an even number of tile inversions."""
    tiles = [t for t in state if t != 0]
    inversions = sum(
        1 for i in range(len(tiles)) for j in range(i + 1, len(tiles)) if tiles[i] > tiles[j]
    )
    return inversions % 2 == 0


def _validate(state: Sequence[int]) -> PuzzleState:
    tup = tuple(int(t) for t in state)
    if sorted(tup) != list(range(9)):
        raise ValueError(f"an 8-puzzle state is a permutation of 0..8, got {tup}")
    return tup


def parse_state(text: str) -> PuzzleState:
    """Parse '123456780' (or with separators, '1,2,3,...') into a state."""
    digits = [c for c in text if c.isdigit()]
    return _validate([int(c) for c in digits])


def format_state(state: Sequence[int]) -> str:
    """'123456780': row-major, 0 is the blank."""
    return "".join(str(t) for t in state)


def manhattan(state: Sequence[int]) -> int:
    """Sum over tiles of their grid distance to their goal cells."""
    return sum(_MANHATTAN[tile][cell] for cell, tile in enumerate(state))


def _move(state: PuzzleState, move: str) -> PuzzleState:
    blank = state.index(0)
    target = blank + _DELTA[move]
    cells = list(state)
    cells[blank] = cells[target]
    cells[target] = 0
    return tuple(cells)


class EightPuzzle:
    """The 8-puzzle as a planning :class:`~onboard.planning.domain.Domain`."""

    def __init__(self, start: Sequence[int], *, moves: int = MAX_DEPTH) -> None:
        state = _validate(start)
        if not is_solvable(state):
            raise ValueError(f"8-puzzle {format_state(state)} is not solvable")
        if moves < 0:
            raise ValueError(f"the move budget must be >= 0, got {moves}")
        self.start = state
        self.moves = moves
        self._utility: dict[PuzzleState, float] = {}

    def initial_state(self) -> PuzzleState:
        return self.start

    def initial_resources(self) -> float:
        return float(self.moves)

    def key(self, state: PuzzleState) -> Hashable:
        return state

    def actions(self, state: PuzzleState) -> tuple[str, ...]:
        return _LEGAL[state.index(0)]

    def action_name(self, action: str) -> str:
        return action

    def apply(self, state: PuzzleState, action: str) -> Transition[PuzzleState]:
        if action not in _LEGAL[state.index(0)]:
            raise ValueError(f"move {action!r} is not legal in {format_state(state)}")
        return Transition(_move(state, action), 1.0)

    def utility(self, state: PuzzleState) -> float:
        cached = self._utility.get(state)
        if cached is None:
            cached = 1.0 - manhattan(state) / _MAX_MANHATTAN
            self._utility[state] = cached
        return cached

    def is_goal(self, state: PuzzleState) -> bool:
        return state == GOAL


def replay(start: Sequence[int], moves: Iterable[str]) -> list[PuzzleState]:
    """The states visited by playing ``moves`` from ``start`` (start included)."""
    state = _validate(start)
    states = [state]
    for move in moves:
        if move not in _LEGAL[state.index(0)]:
            raise ValueError(f"move {move!r} is not legal in {format_state(state)}")
        state = _move(state, move)
        states.append(state)
    return states


@functools.cache
def distance_table() -> dict[PuzzleState, int]:
    """Optimal number of moves to the goal for every solvable state (BFS from the goal).

    Moves are reversible, so the distance from the goal is the distance to it.
    Takes about a second the first time; cached for the process.
    """
    depth: dict[PuzzleState, int] = {GOAL: 0}
    frontier = [GOAL]
    d = 0
    while frontier:
        d += 1
        nxt = []
        for state in frontier:
            for move in _LEGAL[state.index(0)]:
                succ = _move(state, move)
                if succ not in depth:
                    depth[succ] = d
                    nxt.append(succ)
        frontier = nxt
    return depth


def optimal_moves(start: Sequence[int]) -> tuple[str, ...]:
    """One shortest solution (moves tried in U, D, L, R order at each step)."""
    table = distance_table()
    state = _validate(start)
    if state not in table:
        raise ValueError(f"8-puzzle {format_state(state)} is not solvable")
    moves = []
    while state != GOAL:
        d = table[state]
        for move in _LEGAL[state.index(0)]:
            succ = _move(state, move)
            if table[succ] == d - 1:
                moves.append(move)
                state = succ
                break
    return tuple(moves)


def random_puzzles(
    depth: int, count: int, seed: int, *, exclude: Iterable[PuzzleState] = ()
) -> list[PuzzleState]:
    """``count`` distinct solvable starts whose optimal solution has exactly ``depth`` moves.

    Drawn with ``random.Random(seed)`` from the states at that depth in sorted order, so
    the same arguments give the same puzzles in every process.
    """
    if not 0 <= depth <= MAX_DEPTH:
        raise ValueError(f"optimal depth must be in 0..{MAX_DEPTH}, got {depth}")
    banned = set(exclude)
    pool = sorted(s for s, d in distance_table().items() if d == depth and s not in banned)
    if count > len(pool):
        raise ValueError(f"only {len(pool)} puzzles have optimal depth {depth}, asked {count}")
    return random.Random(seed).sample(pool, count)


class PuzzleMemory:
    """Experience of earlier solved puzzles for EBTTS: q(s, m) and e(i, m) of §3.1.

    A memory m is one configuration met on the solution path of an earlier puzzle,
    together with the moves taken from it (counted over every solution that passed
    through it); e(i, m) is the fraction of those solutions that took move i there.

    Recall finds the memory most similar to the queried state: q(s, m) is the fraction
    of the 8 tiles that sit in the same cell in both, and only memories with the blank
    in the same cell count (moves are relative to the blank, so a memory with the blank
    elsewhere says nothing about these moves). Recall returns None below
    ``min_quality``. Ties go to the memory stored first, so recall is deterministic.

    The default ``min_quality`` 0.75 admits the configuration itself and those with two
    tiles swapped. Measured on the benchmark (docs/planning.md), looser matches (q = 0.5,
    half the tiles in place) bias the search towards moves that do not transfer: on the
    8-puzzle, resemblance of configurations says little about which move is right.
    """

    def __init__(self, *, min_quality: float = 0.75) -> None:
        if not 0.0 <= min_quality <= 1.0:
            raise ValueError(f"min_quality must be in [0, 1], got {min_quality}")
        self.min_quality = min_quality
        self._counts: dict[PuzzleState, dict[str, int]] = {}
        self._order: list[PuzzleState] = []
        self._by_blank: list[np.ndarray] | None = None
        self._rows_by_blank: list[list[int]] = []
        self._recalls: dict[tuple[PuzzleState, float], Recall] = {}
        self.solutions = 0

    def __len__(self) -> int:
        return len(self._order)

    def add_solution(self, start: Sequence[int], moves: Sequence[str]) -> None:
        """Remember a solution: for every state on its path, the move taken there."""
        states = replay(start, moves)
        if states[-1] != GOAL:
            raise ValueError(f"moves {''.join(moves)} do not solve {format_state(start)}")
        for state, move in zip(states, moves, strict=False):
            counts = self._counts.get(state)
            if counts is None:
                counts = {}
                self._counts[state] = counts
                self._order.append(state)
            counts[move] = counts.get(move, 0) + 1
        self.solutions += 1
        self._by_blank = None  # rebuilt lazily
        self._recalls = {}

    def _index(self) -> list[np.ndarray]:
        """Per blank cell, the memories as one-hot (cell, tile) rows: rows @ v counts matches."""
        if self._by_blank is None:
            rows: list[list[int]] = [[] for _ in range(9)]
            for i, state in enumerate(self._order):
                rows[state.index(0)].append(i)
            self._rows_by_blank = rows
            self._by_blank = []
            for r in rows:
                onehot = np.zeros((len(r), 81), dtype=np.float32)
                for j, i in enumerate(r):
                    onehot[j, [cell * 9 + tile for cell, tile in enumerate(self._order[i])]] = 1.0
                self._by_blank.append(onehot)
        return self._by_blank

    def _recall_of(self, state: PuzzleState, quality: float) -> Recall:
        cached = self._recalls.get((state, quality))
        if cached is None:
            counts = self._counts[state]
            total = sum(counts.values())
            scores = {move: counts[move] / total for move in MOVES if move in counts}
            cached = Recall(quality=quality, scores=scores, memory_id=format_state(state))
            self._recalls[(state, quality)] = cached
        return cached

    def recall(self, state: Any, key: Hashable) -> Recall | None:
        """The most similar remembered configuration, or None (see the class docstring)."""
        if state in self._counts:
            return self._recall_of(state, 1.0)
        blank = state.index(0)
        onehot = self._index()[blank]
        if onehot.shape[0] == 0:
            return None
        query = np.zeros(81, dtype=np.float32)
        query[[cell * 9 + tile for cell, tile in enumerate(state)]] = 1.0
        same = onehot @ query  # cells holding the same tile, the blank's included
        best = int(same.argmax())  # first of the maxima
        quality = (int(same[best]) - 1) / 8.0
        if quality < self.min_quality:
            return None
        return self._recall_of(self._order[self._rows_by_blank[blank][best]], quality)

    def to_json(self) -> dict[str, Any]:
        return {
            "solutions": self.solutions,
            "memories": len(self._order),
            "min_quality": self.min_quality,
        }


def inverse_move(move: str) -> str:
    """The move that undoes ``move``."""
    return _INVERSE[move]
