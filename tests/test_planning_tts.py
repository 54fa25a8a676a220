"""Transplanted Tree Search (thesis §3.1): graph invariants, transplants, plans, baselines."""

from __future__ import annotations

import heapq
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.planning import Budget, Search, SearchConfig, breadth_first_search, search
from onboard.planning.fakes import GraphDomain, GraphEdge
from onboard.planning.graph import EdgeStatus
from onboard.planning.selection import uct

PROPERTY = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)


@st.composite
def graph_domains(draw: st.DrawFn) -> GraphDomain:
    """Small random graphs with costs 0..3, self-loops, shared successors and goals."""
    n = draw(st.integers(min_value=2, max_value=10))
    names = [f"s{i}" for i in range(n)]
    edges = {}
    for name in names:
        k = draw(st.integers(min_value=0, max_value=4))
        targets = draw(st.lists(st.sampled_from(names), min_size=k, max_size=k))
        costs = draw(st.lists(st.integers(0, 3), min_size=k, max_size=k))
        pairs = enumerate(zip(targets, costs, strict=True))
        edges[name] = tuple(GraphEdge(f"a{j}", t, float(c)) for j, (t, c) in pairs)
    goals = frozenset(draw(st.lists(st.sampled_from(names[1:]), max_size=2)))
    utilities = {
        name: draw(st.floats(min_value=0.0, max_value=0.95, allow_nan=False)) for name in names
    }
    resources = float(draw(st.integers(min_value=0, max_value=8)))
    return GraphDomain("s0", resources, edges, goals, utilities)


def cheapest_goal_cost(domain: GraphDomain) -> float | None:
    """Dijkstra: least resources to reach a goal within the budget (None: unreachable)."""
    best = {domain.start: 0.0}
    heap = [(0.0, domain.start)]
    while heap:
        cost, state = heapq.heappop(heap)
        if cost > best.get(state, math.inf):
            continue
        if domain.is_goal(state):
            return cost
        for edge in domain.edges.get(state, ()):
            c = cost + edge.cost
            if c <= domain.resources and c < best.get(edge.target, math.inf):
                best[edge.target] = c
                heapq.heappush(heap, (c, edge.target))
    return None


def replay_plan(domain, plan) -> tuple[object, float]:
    """Play the plan's actions through the domain; return the final state and cost."""
    state = domain.initial_state()
    used = 0.0
    for action in plan.actions:
        assert action in domain.actions(state), f"{action!r} is not legal in {state!r}"
        tr = domain.apply(state, action)
        used += tr.cost
        state = tr.state
    return state, used


def assert_plan_replays(domain, plan) -> None:
    state, used = replay_plan(domain, plan)
    assert used <= domain.initial_resources() + 1e-9
    assert math.isclose(used, plan.resources_used, abs_tol=1e-9)
    assert domain.is_goal(state) == plan.reaches_goal
    assert math.isclose(domain.utility(state), plan.utility, abs_tol=1e-12)


def step_and_check(s: Search, iterations: int) -> None:
    """Step the search, checking every invariant and every transplant after each step."""
    for _ in range(iterations):
        seen = len(s.transplant_log)
        if not s.step():
            break
        s.check_invariants()
        for rec in s.transplant_log[seen:]:
            old, new = s.nodes[rec.from_node], s.nodes[rec.to_node]
            assert not old.live and old.n == 0 and old.s == 0.0
            # N holds what E held plus exactly this iteration's simulation.
            assert new.n == rec.moved_n + 1
            assert math.isclose(new.s, rec.moved_s + s.last_reward, abs_tol=1e-9)
            assert rec.resources_gained > 0


@PROPERTY
@given(domain=graph_domains(), seed=st.integers(0, 2**16), horizon=st.integers(0, 3))
def test_tts_graph_invariants_hold_after_every_iteration(domain, seed, horizon):
    s = Search(domain, SearchConfig(seed=seed, horizon=horizon))
    step_and_check(s, 80)
    assert_plan_replays(domain, s.best_plan)


@PROPERTY
@given(domain=graph_domains(), seed=st.integers(0, 2**16))
def test_plain_uct_tree_invariants_hold_and_plans_replay(domain, seed):
    s = Search(domain, SearchConfig(seed=seed, transpositions=False, horizon=2))
    step_and_check(s, 60)
    assert s.state_map is None
    assert_plan_replays(domain, s.best_plan)


@PROPERTY
@given(domain=graph_domains(), seed=st.integers(0, 2**16))
def test_exhausted_tts_finds_the_least_resource_plan(domain, seed):
    """Run to exhaustion, TTS holds every reachable state with its best resources."""
    s = Search(domain, SearchConfig(seed=seed, horizon=1))
    out = s.run(Budget(iterations=5000))
    s.check_invariants()
    assert out.stats.stopped_by in ("exhausted", "root_is_goal")
    optimum = cheapest_goal_cost(domain)
    assert out.plan.reaches_goal == (optimum is not None)
    if optimum is not None:
        assert math.isclose(out.plan.resources_used, optimum, abs_tol=1e-9)
    assert_plan_replays(domain, out.plan)
    bfs = breadth_first_search(domain)
    assert bfs.plan.reaches_goal == (optimum is not None)
    assert_plan_replays(domain, bfs.plan)


@PROPERTY
@given(domain=graph_domains(), seed=st.integers(0, 2**16))
def test_tts_applies_each_edge_at_most_once(domain, seed):
    s = Search(domain, SearchConfig(seed=seed, horizon=0))
    s.run(Budget(iterations=200))
    tree_applies = domain.applied  # horizon 0: no rollout calls apply
    assert len(tree_applies) == len(set(tree_applies)) == s.counters.edge_applies


def chain_domain() -> GraphDomain:
    """root -a-> A; A -c-> C costs 5, A -d-> D -e-> C costs 1 + 1; C -f-> F."""
    e = GraphEdge
    return GraphDomain(
        "root",
        10.0,
        {
            "root": (e("a", "A", 1.0),),
            "A": (e("c", "C", 5.0), e("d", "D", 1.0)),
            "D": (e("e", "C", 1.0),),
            "C": (e("f", "F", 1.0),),
        },
        goals=frozenset(),
        utilities={"A": 0.5, "C": 0.9, "D": 0.1, "F": 0.2},
    )


@pytest.mark.parametrize("seed", range(6))
def test_transplant_moves_subtree_under_cheaper_path_and_raises_its_resources(seed):
    domain = chain_domain()
    s = Search(domain, SearchConfig(seed=seed, horizon=0, exploration=0.0))
    step_and_check(s, 50)
    assert s.counters.transplants == 1
    rec = s.transplant_log[0]
    old, new = s.nodes[rec.from_node], s.nodes[rec.to_node]
    assert old.key == new.key == "C"
    assert old.resources == 4.0 and new.resources == 7.0
    assert new.parent is not None and new.parent.key == "D"
    assert old.parent_edge is not None and old.parent_edge.status is EdgeStatus.SUPERSEDED
    assert rec.moved_n >= 2  # C and its child F had been simulated before the move
    f_node = s.state_map["F"]
    assert f_node.parent is new and f_node.resources == 6.0
    assert s.counters.invalidated["superseded"] == 1


def test_duplicate_with_fewer_resources_is_invalidated_and_discarded():
    e = GraphEdge
    domain = GraphDomain(
        "r",
        5.0,
        {"r": (e("cheap", "X", 1.0), e("dear", "Y", 2.0)), "Y": (e("back", "X", 0.0),)},
        goals=frozenset(),
    )
    s = Search(domain, SearchConfig(seed=0, horizon=0))
    s.run(Budget(iterations=10))
    s.check_invariants()
    y = s.state_map["Y"]
    assert y.edges is not None and y.edges[0].status is EdgeStatus.DUPLICATE
    assert [n.key for n in s.nodes] == ["r", "X", "Y"] or [n.key for n in s.nodes] == [
        "r",
        "Y",
        "X",
    ]
    assert s.counters.transpositions == 1 and s.counters.transplants == 0


def test_action_that_does_not_change_the_state_is_invalid():
    e = GraphEdge
    domain = GraphDomain(
        "r", 5.0, {"r": (e("stay", "r", 0.0), e("go", "g", 1.0))}, goals=frozenset({"g"})
    )
    s = Search(domain, SearchConfig(seed=3))
    out = s.run(Budget(iterations=10))
    statuses = {edge.name: edge.status for edge in s.root.edges}
    assert statuses == {"stay": EdgeStatus.NOOP, "go": EdgeStatus.LIVE}
    assert out.stats.invalidated["noop"] == 1
    assert out.plan.action_names == ("go",)


def test_zero_cost_cycle_is_cut_as_a_duplicate():
    e = GraphEdge
    domain = GraphDomain(
        "a", 3.0, {"a": (e("x", "b", 0.0),), "b": (e("y", "a", 0.0),)}, goals=frozenset()
    )
    out = search(domain, Budget(iterations=100), SearchConfig(seed=1))
    assert out.stats.stopped_by == "exhausted"
    assert out.stats.invalidated["duplicate"] == 1
    assert out.stats.nodes == 2


def test_action_costing_more_than_the_resources_left_is_invalid():
    e = GraphEdge
    domain = GraphDomain("a", 1.0, {"a": (e("big", "g", 2.0),)}, goals=frozenset({"g"}))
    out = search(domain, Budget(iterations=10))
    assert out.stats.invalidated["over_budget"] == 1
    assert not out.plan.reaches_goal and out.stats.stopped_by == "exhausted"


def test_root_goal_returns_the_empty_plan_without_applying():
    domain = GraphDomain("g", 1.0, {"g": (GraphEdge("x", "h", 1.0),)}, goals=frozenset({"g"}))
    out = search(domain, Budget(iterations=10))
    assert out.plan.reaches_goal and out.plan.actions == ()
    assert out.stats.iterations == 0 and domain.applied == []


def test_uct_score_is_mean_plus_exploration_plus_experience_bias():
    expected = 0.5 + 2.0 * math.sqrt(math.log(16) / 4)
    assert uct(0.5, 4, math.log(16), 2.0, 0.0) == pytest.approx(expected)
    assert uct(0.5, 4, math.log(16), 0.0, 0.3) == pytest.approx(0.8)


def test_search_stops_at_deadline_and_reports_it_as_not_reproducible():
    ticks = iter(range(1000))
    domain = chain_domain()
    s = Search(domain, SearchConfig(seed=0), clock=lambda: float(next(ticks)))
    out = s.run(Budget(time_s=3.0))
    assert out.stats.stopped_by == "deadline" and not out.stats.reproducible
    assert out.stats.iterations <= 3


def test_budget_and_config_reject_nonsense():
    with pytest.raises(ValueError):
        Budget()
    with pytest.raises(ValueError):
        Budget(iterations=-1)
    with pytest.raises(ValueError):
        Budget(time_s=float("nan"))
    with pytest.raises(ValueError):
        SearchConfig(exploration=-1.0)
    with pytest.raises(ValueError):
        SearchConfig(horizon=-2)


def recheck_domain() -> GraphDomain:
    """G is first held via the dear edge h; only after C's transplant is C -> G better."""
    e = GraphEdge
    return GraphDomain(
        "root",
        10.0,
        {
            "root": (e("a", "A", 1.0), e("h", "G", 5.0)),
            "A": (e("c", "C", 5.0), e("d", "D", 1.0)),
            "D": (e("e", "C", 1.0),),
            "C": (e("g", "G", 1.0),),
            "G": (e("z", "Z", 1.0),),
        },
        goals=frozenset({"Z"}),
        utilities={"A": 0.5, "C": 0.9, "D": 0.1, "G": 0.6},
    )


@pytest.mark.parametrize("seed", range(12))
def test_edges_invalidated_below_a_transplant_are_rechecked_with_the_new_resources(seed):
    domain = recheck_domain()
    s = Search(domain, SearchConfig(seed=seed, horizon=0))
    step_and_check(s, 200)
    assert s.done
    assert s.best_plan.action_names == ("a", "d", "e", "g", "z")
    assert s.best_plan.resources_used == 5.0
