"""What a search returns: frozen records of the plan and of the search itself.

These are the boundary types a run records among its decisions (search statistics,
plans; docs/architecture.md, "Recordings"); each has ``to_json()`` giving plain JSON
values.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Plan", "SearchOutput", "SearchStats", "TracePoint"]


@dataclass(frozen=True, slots=True)
class Plan:
    """A sequence of actions from the initial state, as good as the search found.

    Plans compare by :meth:`rank`: reaching a goal first, then fewer resources used,
    then (for plans that do not reach a goal) higher utility of the final state.
    """

    actions: tuple[Any, ...]
    action_names: tuple[str, ...]
    reaches_goal: bool
    resources_used: float
    resources_left: float
    utility: float  # domain utility of the final state (not the normalised reward)
    found_iteration: int  # iteration during which this plan was found (0: before any)
    found_s: float  # seconds since the search started when it was found

    def rank(self) -> tuple[bool, float, float]:
        """Sort key, larger is better (see the class docstring)."""
        if self.reaches_goal:
            return (True, -self.resources_used, self.utility)
        return (False, self.utility, -self.resources_used)

    def __len__(self) -> int:
        return len(self.actions)

    def to_json(self) -> dict[str, Any]:
        return {
            "actions": list(self.action_names),
            "reaches_goal": self.reaches_goal,
            "resources_used": self.resources_used,
            "resources_left": self.resources_left,
            "utility": self.utility,
            "found_iteration": self.found_iteration,
            "found_s": self.found_s,
        }


@dataclass(frozen=True, slots=True)
class TracePoint:
    """The best utility seen so far changed at this point of the search."""

    iteration: int
    elapsed_s: float
    utility: float  # domain utility of the best state seen (1.0 for a goal found)

    def to_json(self) -> dict[str, Any]:
        return {"iteration": self.iteration, "elapsed_s": self.elapsed_s, "utility": self.utility}


@dataclass(frozen=True, slots=True)
class SearchStats:
    """Counters of one search. Times are wall-clock seconds of the search's clock."""

    algorithm: str
    seed: int
    iterations: int  # completed select-expand-simulate-backpropagate cycles
    nodes: int  # live nodes in the graph at the end
    nodes_created: int  # including nodes that were later superseded by a transplant
    apply_calls: int  # Domain.apply calls: tree edges + rollout steps
    edge_applies: int  # Domain.apply calls made to expand tree edges (one per edge)
    transpositions: int  # an expansion reached a state already in the map
    transplants: int  # ... with more resources than the existing node: subtree moved
    invalidated: Mapping[str, int]  # invalidated actions by reason
    first_solution_iteration: int | None  # iteration in which a goal was first reached
    first_solution_s: float | None
    best_utility_trace: tuple[TracePoint, ...]
    elapsed_s: float
    stopped_by: str  # "iterations" | "deadline" | "exhausted" | "goal" | "root_is_goal"

    @property
    def reproducible(self) -> bool:
        """Whether a rerun with the same seed and iteration budget gives the same tree."""
        return self.stopped_by != "deadline"

    def to_json(self) -> dict[str, Any]:
        return {
            "algorithm": self.algorithm,
            "seed": self.seed,
            "iterations": self.iterations,
            "nodes": self.nodes,
            "nodes_created": self.nodes_created,
            "apply_calls": self.apply_calls,
            "edge_applies": self.edge_applies,
            "transpositions": self.transpositions,
            "transplants": self.transplants,
            "invalidated": dict(self.invalidated),
            "first_solution_iteration": self.first_solution_iteration,
            "first_solution_s": self.first_solution_s,
            "best_utility_trace": [p.to_json() for p in self.best_utility_trace],
            "elapsed_s": self.elapsed_s,
            "stopped_by": self.stopped_by,
            "reproducible": self.reproducible,
        }


@dataclass(frozen=True, slots=True)
class SearchOutput:
    """The result of one search: the best plan, the statistics, optionally the tree."""

    plan: Plan
    stats: SearchStats
    tree: Mapping[str, Any] | None = field(default=None, compare=False)  # export_tree() JSON

    @property
    def solved(self) -> bool:
        return self.plan.reaches_goal

    def to_json(self, *, include_tree: bool = False) -> dict[str, Any]:
        doc: dict[str, Any] = {"plan": self.plan.to_json(), "stats": self.stats.to_json()}
        if include_tree and self.tree is not None:
            doc["tree"] = self.tree
        return doc
