"""Breadth-first search: the exhaustive baseline of thesis §2.2.1 and the tests' oracle.

Expands states in order of the number of actions from the start, once per state key,
never beyond the resources, and tests for the goal when a state is generated. It
therefore returns a plan with the fewest actions; when every action costs the same (the
8-puzzle) that is also the plan that uses the fewest resources. It ignores utilities.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Hashable
from typing import Any, TypeVar

from onboard.planning.domain import Domain, check_transition
from onboard.planning.results import Plan, SearchOutput, SearchStats, TracePoint
from onboard.planning.search import Budget, ClockFn

__all__ = ["breadth_first_search"]

S = TypeVar("S")
A = TypeVar("A")


def breadth_first_search(
    domain: Domain[S, A],
    budget: Budget | None = None,
    *,
    clock: ClockFn = time.perf_counter,
) -> SearchOutput:
    """Shortest plan (in actions) to a goal, or the empty plan if none is found.

    ``budget.iterations`` caps the states expanded, ``budget.time_s`` the wall time.
    """
    t0 = clock()
    start = domain.initial_state()
    resources0 = float(domain.initial_resources())
    # Per generated state: (state, resources left, parent index, action from the parent).
    records: list[tuple[Any, float, int, Any]] = [(start, resources0, -1, None)]
    seen: dict[Hashable, int] = {domain.key(start): 0}
    queue: deque[int] = deque([0])
    expanded = 0
    applies = 0
    transpositions = 0
    goal_index = 0 if domain.is_goal(start) else -1
    stopped = "root_is_goal" if goal_index == 0 else "exhausted"
    max_iter = None if budget is None else budget.iterations
    time_s = None if budget is None else budget.time_s
    while goal_index < 0 and queue:
        if max_iter is not None and expanded >= max_iter:
            stopped = "iterations"
            break
        if time_s is not None and clock() - t0 >= time_s:
            stopped = "deadline"
            break
        index = queue.popleft()
        state, left, _, _ = records[index]
        expanded += 1
        for action in domain.actions(state):
            tr = check_transition(domain.apply(state, action))
            applies += 1
            if tr.cost > left:
                continue
            key = domain.key(tr.state)
            if key in seen:
                transpositions += 1
                continue
            seen[key] = len(records)
            records.append((tr.state, left - tr.cost, index, action))
            if domain.is_goal(tr.state):
                goal_index = len(records) - 1
                stopped = "goal"
                break
            queue.append(len(records) - 1)
    elapsed = clock() - t0
    end = goal_index if goal_index >= 0 else 0
    actions: list[Any] = []
    walker = end
    while records[walker][2] >= 0:
        actions.append(records[walker][3])
        walker = records[walker][2]
    actions.reverse()
    final_state, left = records[end][0], records[end][1]
    solved = goal_index >= 0
    utility = float(domain.utility(final_state))
    plan = Plan(
        actions=tuple(actions),
        action_names=tuple(domain.action_name(a) for a in actions),
        reaches_goal=solved,
        resources_used=resources0 - left,
        resources_left=left,
        utility=utility,
        found_iteration=expanded,
        found_s=elapsed,
    )
    stats = SearchStats(
        algorithm="bfs",
        seed=0,
        iterations=expanded,
        nodes=len(records),
        nodes_created=len(records),
        apply_calls=applies,
        edge_applies=applies,
        transpositions=transpositions,
        transplants=0,
        invalidated={},
        first_solution_iteration=expanded if solved else None,
        first_solution_s=elapsed if solved else None,
        best_utility_trace=(TracePoint(expanded, elapsed, utility),) if solved else (),
        elapsed_s=elapsed,
        stopped_by=stopped,
    )
    return SearchOutput(plan=plan, stats=stats)
