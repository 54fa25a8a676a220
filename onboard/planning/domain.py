"""The problem interface the planner searches over (thesis §2.2.1 and §3.1).

A *domain* is the model the planner imagines with: the 8-puzzle (``puzzle.py``) here, the
PyBullet obstruction imagination later. It is a small protocol rather than a base class
so that a domain is any object with these methods; tests use tiny fakes.

Contract (the planner relies on every point):

- ``initial_state()`` and ``initial_resources()`` define the problem: the observed world
  state and the resources (moves, time, energy — the domain decides) the plan may use.
- ``key(state)`` is the transposition key: two states with equal keys are the same world
  state for planning (thesis §3.1 "a map from encountered world states to search
  nodes"). It must be hashable and deterministic across processes. The planner never
  iterates over containers ordered by these hashes, so string keys are fine even under
  hash randomisation. Equal keys must mean equal futures (the same actions, at the same
  costs, to successors of equal keys), up to the key's resolution: TTS moves a node's
  subtree, with the costs cached on its edges, to another node of the same key, and
  keeps the one with more resources left because it "can do everything" the other
  could. Whatever a cost depends on belongs in the key (the obstruction domain: where
  the robot is, since a push's cost is the drive from there).
- ``actions(state)`` lists the legal actions in a deterministic order, independent of
  resources. ``action_name(action)`` is a short stable text for plans, JSON exports and
  experience (``e(i, m)`` is looked up by it).
- ``apply(state, action)`` returns the successor and the resources the action consumes
  (finite, ≥ 0). It may be expensive (a physics rollout of milliseconds): the planner
  calls it at most once per tree edge and caches the result on the edge; only the
  disposable rollouts call it again.
- ``utility(state)`` is a finite number in [0, ∞) and ``is_goal(state)`` the goal test.
  In the obstruction domain utility is width_min / width_robot and ≥ 1 means passable
  (§3.1); the puzzle uses a Manhattan-distance utility below 1 for every non-goal state.

Reward normalisation (:func:`normalised_reward`): the planner does not use raw utilities
as UCT rewards, because their scale is the domain's business and UCT's exploration
constant needs rewards in [0, 1]. A goal state (``is_goal``) scores exactly 1; any other
state scores ``min(utility, 1)``. So a goal always scores at least as well as any
non-goal state, the obstruction utility (where 1 is the passability threshold) keeps its
meaning below the threshold, and a domain whose utility exceeds 1 without being a goal
is clamped rather than allowed to outrank goals. The search may further rescale mean
values by the range of rewards seen so far (``SearchConfig.normalize_values``).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

__all__ = ["Domain", "Transition", "check_transition", "normalised_reward"]

S = TypeVar("S")
A = TypeVar("A")
S_co = TypeVar("S_co", covariant=True)


@dataclass(frozen=True, slots=True)
class Transition(Generic[S_co]):
    """The result of applying one action: the next state and the resources it used."""

    state: S_co
    cost: float  # resources consumed by the action, finite and >= 0


class Domain(Protocol[S, A]):
    """What the planner needs from a problem; see the module docstring for the contract."""

    def initial_state(self) -> S:
        """The state the plan starts from (the observed world)."""
        ...

    def initial_resources(self) -> float:
        """Resources available to the whole plan (finite, >= 0)."""
        ...

    def key(self, state: S) -> Hashable:
        """Transposition key: equal keys mean the same world state."""
        ...

    def actions(self, state: S) -> Sequence[A]:
        """Legal actions from ``state`` in a deterministic order."""
        ...

    def action_name(self, action: A) -> str:
        """Stable short text naming ``action`` (plans, exports, experience lookup)."""
        ...

    def apply(self, state: S, action: A) -> Transition[S]:
        """Simulate ``action`` from ``state``; may be expensive."""
        ...

    def utility(self, state: S) -> float:
        """Quality of ``state`` in [0, inf); higher is closer to a goal."""
        ...

    def is_goal(self, state: S) -> bool:
        """Whether ``state`` solves the problem."""
        ...


def normalised_reward(utility: float, goal: bool) -> float:
    """The UCT reward of a state: 1 for a goal, else its utility clamped to [0, 1].

    Raises ValueError on a utility that breaks the domain contract (negative or not
    finite), since a NaN would silently poison every mean above it in the tree.
    """
    if not (math.isfinite(utility) and utility >= 0.0):
        raise ValueError(f"domain utility must be finite and >= 0, got {utility!r}")
    if goal:
        return 1.0
    return utility if utility < 1.0 else 1.0


def check_transition(transition: Transition[S]) -> Transition[S]:
    """Validate what ``Domain.apply`` returned (cost finite and >= 0); return it."""
    cost = transition.cost
    if not (math.isfinite(cost) and cost >= 0.0):
        raise ValueError(f"domain action cost must be finite and >= 0, got {cost!r}")
    return transition
