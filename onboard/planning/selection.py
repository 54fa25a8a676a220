"""Selection rules: UCT (thesis §2.2.1) and experience-based UCT, EBUCT (thesis §3.1).

    UCT(i)   = s_i / n_i + C · sqrt(ln N / n_i)
    EBUCT(i) = UCT(i) + R · q(s, m) · e(i, m)

``s_i / n_i`` is the mean normalised reward of the simulations through child i, ``n_i``
its visits and ``N`` the parent's. The EBUCT term arrives precomputed as the edge's
``bias`` (``Edge.bias``), so plain UCT is EBUCT with a zero bias.

Beyond the thesis (both optional, see ``SearchConfig``):

- *Value normalisation*: the exploitation term may be rescaled to [0, 1] by the lowest
  and highest reward backpropagated so far (as in MuZero and mctx's min-max Q
  transform), so that C keeps its meaning when a domain's rewards crowd into a narrow
  band (the puzzle's Manhattan utility moves by 1/32 per tile step).
- *Untried actions first*: an unvisited child has UCT = ∞ (n_i = 0), so the untried
  actions of a node are expanded before any child is revisited, in order of their EBUCT
  bias, ties broken by the seeded generator (the thesis: "starts with the action we
  believe to be the most promising, breaking ties randomly").
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

from onboard.planning.graph import Edge, EdgeStatus, Node

__all__ = ["MinMax", "select_child", "select_scored", "uct"]


class MinMax:
    """Running range of the rewards backpropagated so far, for value normalisation."""

    __slots__ = ("hi", "lo")

    def __init__(self) -> None:
        self.lo = math.inf
        self.hi = -math.inf

    def update(self, reward: float) -> None:
        if reward < self.lo:
            self.lo = reward
        if reward > self.hi:
            self.hi = reward

    def scale(self, value: float) -> float:
        if self.hi > self.lo:
            return (value - self.lo) / (self.hi - self.lo)
        return value


def uct(mean: float, n_child: int, log_n_parent: float, exploration: float, bias: float) -> float:
    """EBUCT score of one child (UCT when ``bias`` is 0); ``n_child`` must be >= 1."""
    return mean + exploration * math.sqrt(log_n_parent / n_child) + bias


def select_child(
    node: Node,
    exploration: float,
    rng: random.Random,
    minmax: MinMax | None,
) -> Edge | None:
    """The live, non-exhausted child edge of ``node`` with the highest (EB)UCT score.

    Ties are broken uniformly with ``rng``; None when every child is exhausted.
    """
    return select_scored(node, exploration, rng, minmax)[0]


def select_scored(
    node: Node,
    exploration: float,
    rng: random.Random,
    minmax: MinMax | None,
) -> tuple[Edge | None, float]:
    """:func:`select_child` and the chosen child's score (−∞ without one)."""
    edges: Sequence[Edge] = node.edges or ()
    log_n = math.log(node.n) if node.n > 0 else 0.0
    best_score = -math.inf
    best: list[Edge] = []
    for edge in edges:
        if edge.status is not EdgeStatus.LIVE:
            continue
        child = edge.child
        if child is None or child.exhausted:
            continue
        mean = child.s / child.n
        if minmax is not None:
            mean = minmax.scale(mean)
        score = mean + exploration * math.sqrt(log_n / child.n) + edge.bias
        if score > best_score:
            best_score = score
            best = [edge]
        elif score == best_score:
            best.append(edge)
    if not best:
        return None, best_score
    if len(best) == 1:
        return best[0], best_score
    return best[rng.randrange(len(best))], best_score
