"""The search graph: nodes, edges, their statistics, invariants and JSON export.

Implements the data side of Transplanted Tree Search (thesis §3.1); the loop that grows
it is in ``search.py``. A node is created for the simulation during which it is first
reached; node ids are creation indices, so "node i was created before node j" iff i < j.

Invariants (checked by :func:`check_invariants`, exercised by the property tests):

1. Every live non-root node has exactly one live incoming edge, from its ``parent``.
   So the live graph is a tree at every moment; TTS makes it a graph only over time,
   by moving subtrees (see ``search.py`` for why the statistics stay sound).
2. ``n == n_self + Σ n(live children)`` and the same for ``s``: a node's totals are its
   own simulations plus its live subtrees'. ``root.n`` is the number of iterations.
3. Resources never increase along a live edge: ``child.resources ==
   parent.resources − edge.cost``, with ``cost >= 0``; so there are no cycles.
4. With transpositions on, the state map holds exactly the live nodes, one per key.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Hashable
from typing import Any

from onboard.planning.domain import Transition
from onboard.planning.experience import Recall

__all__ = ["Edge", "EdgeStatus", "Node", "check_invariants", "export_tree"]

TREE_FORMAT = "onboard.planning.tree/1"


class EdgeStatus(enum.Enum):
    """Life cycle of an action at a node."""

    UNTRIED = "untried"  # not yet expanded (or to be re-checked: transition is cached)
    LIVE = "live"  # leads to a live child
    DUPLICATE = "duplicate"  # reaches a known state with no more resources: invalid
    NOOP = "noop"  # does not change the state: invalid (thesis §3.1)
    OVER_BUDGET = "over_budget"  # costs more than the resources left
    SUPERSEDED = "superseded"  # led to a node whose state was then reached more cheaply


# Statuses that a rise of the node's resources (a transplant) may make expandable again:
# the cached successor may now be affordable, or reached with more resources than its node.
RECHECKABLE = (EdgeStatus.DUPLICATE, EdgeStatus.OVER_BUDGET, EdgeStatus.SUPERSEDED)


class Edge:
    """One action at one node, with the transition cached once it has been applied."""

    __slots__ = ("action", "bias", "child", "former_child", "name", "status", "transition")

    def __init__(self, action: Any, name: str, bias: float) -> None:
        self.action = action
        self.name = name
        self.bias = bias  # R · q(s, m) · e(i, m): the EBUCT term, 0 without experience
        self.status = EdgeStatus.UNTRIED
        self.child: Node | None = None
        self.former_child: Node | None = None  # for SUPERSEDED: the node it used to reach
        self.transition: Transition[Any] | None = None


class Node:
    """One world state with the resources left on the best known path to it."""

    __slots__ = (
        "edges",
        "exhausted",
        "goal",
        "id",
        "key",
        "live",
        "n",
        "n_self",
        "parent",
        "parent_edge",
        "recall",
        "recalled",
        "resources",
        "reward",
        "s",
        "s_self",
        "state",
        "untried",
        "utility",
    )

    def __init__(
        self,
        node_id: int,
        state: Any,
        key: Hashable,
        resources: float,
        utility: float,
        reward: float,
        goal: bool,
        parent: Node | None,
        parent_edge: Edge | None,
    ) -> None:
        self.id = node_id
        self.state = state
        self.key = key
        self.resources = resources
        self.utility = utility  # the domain's utility of the state
        self.reward = reward  # the normalised reward of the state (domain.normalised_reward)
        self.goal = goal
        self.parent = parent
        self.parent_edge = parent_edge
        self.edges: list[Edge] | None = None  # None until first expanded
        self.untried: list[Edge] = []  # expansion stack: the last one is tried next
        self.recall: Recall | None = None
        self.recalled = False  # whether the experience provider was asked (once per node)
        self.n = 0  # simulations through this node (its own + its live subtrees')
        self.s = 0.0  # sum of their rewards
        self.n_self = 0  # simulations that started at this node
        self.s_self = 0.0
        self.exhausted = goal  # nothing left to explore below (goals are terminal)
        self.live = True

    def live_children(self) -> list[Node]:
        if self.edges is None:
            return []
        return [e.child for e in self.edges if e.status is EdgeStatus.LIVE and e.child is not None]

    def path_edges(self) -> list[Edge]:
        """The live edges from the root to this node, root first."""
        edges: list[Edge] = []
        node: Node = self
        while node.parent_edge is not None and node.parent is not None:
            edges.append(node.parent_edge)
            node = node.parent
        edges.reverse()
        return edges

    def refresh_exhausted(self) -> bool:
        """Recompute ``exhausted`` from the children; return whether it changed."""
        old = self.exhausted
        if self.goal:
            new = True
        elif self.edges is None or self.untried:
            new = False
        else:
            new = all(c.exhausted for c in self.live_children())
        self.exhausted = new
        return new != old


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


def check_invariants(
    nodes: list[Node],
    root: Node,
    state_map: dict[Hashable, Node] | None,
    iterations: int,
) -> None:
    """Raise AssertionError naming the first broken graph invariant (module docstring)."""
    live = [node for node in nodes if node.live]
    assert root.live, "the root is not live"
    assert root.n == iterations, f"root.n={root.n} but {iterations} iterations ran"
    for node in live:
        children = node.live_children()
        n = node.n_self + sum(c.n for c in children)
        s = node.s_self + sum(c.s for c in children)
        assert node.n == n, f"node {node.id}: n={node.n} but self+children={n}"
        assert _close(node.s, s), f"node {node.id}: s={node.s} but self+children={s}"
        assert node.n >= 1 or node is root, f"live node {node.id} was never simulated"
        for edge in node.edges or ():
            if edge.status is EdgeStatus.LIVE:
                child = edge.child
                assert child is not None and child.live, f"node {node.id}: dead live edge"
                assert child.parent is node and child.parent_edge is edge, (
                    f"node {child.id}: parent pointers disagree with edge from {node.id}"
                )
                assert edge.transition is not None
                cost = edge.transition.cost
                assert cost >= 0.0, f"edge {node.id}->{child.id} has negative cost"
                assert _close(child.resources, node.resources - cost), (
                    f"node {child.id}: resources {child.resources} != "
                    f"{node.resources} - {cost} of its parent {node.id}"
                )
                assert child.resources <= node.resources + 1e-9, "resources rose along a path"
            else:
                assert edge.child is None, f"node {node.id}: non-live edge keeps a child"
        if node is not root:
            assert node.parent is not None and node.parent.live, f"node {node.id}: dead parent"
            assert node.parent_edge is not None
            assert node.parent_edge.status is EdgeStatus.LIVE
            assert node.parent_edge.child is node
    # No cycles: every parent chain reaches the root within len(live) steps.
    for node in live:
        steps, walker = 0, node
        while walker is not root:
            assert walker.parent is not None, f"node {node.id} is cut off from the root"
            walker = walker.parent
            steps += 1
            assert steps <= len(live), f"cycle above node {node.id}"
    if state_map is not None:
        assert len(state_map) == len(live), (
            f"state map has {len(state_map)} entries for {len(live)} live nodes"
        )
        for node in live:
            assert state_map.get(node.key) is node, f"node {node.id} is not the map's node"
    for node in nodes:
        if not node.live:
            assert node.n == 0 and node.s == 0.0 and not node.edges, (
                f"superseded node {node.id} still holds statistics or children"
            )


def _num(x: float) -> float | int:
    """Round for a stable JSON text (golden files) without changing integers."""
    if float(x).is_integer():
        return int(x)
    return round(float(x), 10)


def export_tree(nodes: list[Node], meta: dict[str, Any]) -> dict[str, Any]:
    """The whole graph (live and superseded nodes) as plain JSON values, by node id."""
    out_nodes = []
    for node in nodes:
        edges = []
        for edge in node.edges or ():
            target = edge.child if edge.child is not None else edge.former_child
            edges.append(
                {
                    "action": edge.name,
                    "status": edge.status.value,
                    "cost": None if edge.transition is None else _num(edge.transition.cost),
                    "child": None if target is None else target.id,
                    "bias": _num(edge.bias),
                }
            )
        out_nodes.append(
            {
                "id": node.id,
                "key": str(node.key),
                "live": node.live,
                "parent": None if node.parent is None else node.parent.id,
                "resources": _num(node.resources),
                "utility": _num(node.utility),
                "goal": node.goal,
                "exhausted": node.exhausted,
                "n": node.n,
                "s": _num(node.s),
                "n_self": node.n_self,
                "s_self": _num(node.s_self),
                "edges": edges,
            }
        )
    return {"format": TREE_FORMAT, **meta, "nodes": out_nodes}
