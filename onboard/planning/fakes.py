"""Test doubles for the planner: a tiny explicit graph domain.

The search is tested against this fake instead of a simulator (the expensive parts are
injected; docs/architecture.md, "Layers"). Unlike the 8-puzzle it has arbitrary costs
(including 0), self-loops and string keys, so it exercises no-op actions, duplicates,
transplants and hash randomisation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from onboard.planning.domain import Transition

__all__ = ["GraphDomain", "GraphEdge"]


@dataclass(frozen=True, slots=True)
class GraphEdge:
    """An action ``name`` from one state to ``target`` costing ``cost``."""

    name: str
    target: str
    cost: float


@dataclass(frozen=True)
class GraphDomain:
    """States are strings; ``edges[s]`` lists the actions of s in order."""

    start: str
    resources: float
    edges: Mapping[str, Sequence[GraphEdge]]
    goals: frozenset[str]
    utilities: Mapping[str, float] = field(default_factory=dict)  # default 0
    applied: list[tuple[str, str]] = field(default_factory=list, compare=False)

    def initial_state(self) -> str:
        return self.start

    def initial_resources(self) -> float:
        return self.resources

    def key(self, state: str) -> str:
        return state

    def actions(self, state: str) -> tuple[str, ...]:
        return tuple(e.name for e in self.edges.get(state, ()))

    def action_name(self, action: str) -> str:
        return action

    def apply(self, state: str, action: str) -> Transition[str]:
        self.applied.append((state, action))
        for edge in self.edges.get(state, ()):
            if edge.name == action:
                return Transition(edge.target, edge.cost)
        raise ValueError(f"no action {action!r} in state {state!r}")

    def utility(self, state: str) -> float:
        return self.utilities.get(state, 0.0)

    def is_goal(self, state: str) -> bool:
        return state in self.goals
