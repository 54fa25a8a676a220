"""Recall-guided expansion (SearchConfig.guided_expansion): a good memory lets EBTTS
follow the remembered moves instead of expanding every sibling first; without a recall,
or with a worthless one, the search is exactly the unguided one."""

from __future__ import annotations

from onboard.planning import Budget, Search, SearchConfig
from onboard.planning.experience import Recall
from onboard.planning.fakes import GraphDomain, GraphEdge

WIDTH = 8  # actions per state


def _wide_domain() -> GraphDomain:
    """Two levels of WIDTH actions; only a1 then b1 reaches the goal, through a state
    whose utility dips (the remembered route first makes things worse)."""
    edges = {"s": [GraphEdge(f"a{i}", f"s{i}", 1.0) for i in range(WIDTH)]}
    for i in range(WIDTH):
        edges[f"s{i}"] = [
            GraphEdge(f"b{j}", "goal" if (i, j) == (1, 1) else f"s{i}{j}", 1.0)
            for j in range(WIDTH)
        ]
    utilities = {"s": 0.5, "s1": 0.1, **{f"s{i}": 0.4 for i in range(WIDTH) if i != 1}}
    return GraphDomain("s", 10.0, edges, frozenset({"goal"}), utilities)


class RouteMemory:
    """Remembers the route a1, b1 with quality ``q`` (its scores are e(i, m))."""

    def __init__(self, q: float) -> None:
        self.q = q
        self.asked: list[str] = []

    def recall(self, state, key):
        self.asked.append(key)
        if state == "s":
            return Recall(self.q, {"a1": 0.95, "a2": 0.3})
        if state == "s1":
            return Recall(self.q, {"b1": 0.95})
        return None


def _run(q: float | None, guided: bool, seed: int = 0):
    domain = _wide_domain()
    config = SearchConfig(seed=seed, horizon=0, stop_on_goal=True, guided_expansion=guided)
    experience = None if q is None else RouteMemory(q)
    s = Search(domain, config, experience=experience)
    out = s.run(Budget(iterations=500))
    s.check_invariants()
    return out, domain, s


def test_a_perfect_memory_is_followed_without_expanding_the_siblings():
    out, domain, _ = _run(1.0, guided=True)
    assert out.plan.reaches_goal and list(out.plan.action_names) == ["a1", "b1"]
    assert domain.applied == [("s", "a1"), ("s1", "b1")]


def test_unguided_ebtts_expands_every_first_move_before_the_second():
    out, domain, _ = _run(1.0, guided=False)
    assert out.plan.reaches_goal
    assert len(domain.applied) >= WIDTH + 1
    assert domain.applied[0] == ("s", "a1")  # the bias still orders the expansions


def test_without_a_provider_guidance_changes_nothing():
    for seed in range(3):
        _, da, sa = _run(None, guided=True, seed=seed)
        _, db, sb = _run(None, guided=False, seed=seed)
        assert da.applied == db.applied
        assert sa.export_tree()["nodes"] == sb.export_tree()["nodes"]


def test_a_nearly_worthless_memory_expands_like_no_guidance():
    for seed in range(3):
        _, da, sa = _run(1e-9, guided=True, seed=seed)
        _, db, sb = _run(1e-9, guided=False, seed=seed)
        assert da.applied == db.applied
        assert sa.export_tree()["nodes"] == sb.export_tree()["nodes"]


def test_a_memory_promising_nothing_here_loses_to_the_untried_moves():
    # The root's memory says a1 is best, but s1 (utility 0.1 < the root's 0.5) has no
    # memory of its own: the search must go back and try the root's other moves.
    class RootOnly(RouteMemory):
        def recall(self, state, key):
            return super().recall(state, key) if state == "s" else None

    domain = _wide_domain()
    config = SearchConfig(seed=0, horizon=0, stop_on_goal=True, guided_expansion=True)
    s = Search(domain, config, experience=RootOnly(1.0))
    s.run(Budget(iterations=3))
    assert domain.applied[:2] == [("s", "a1"), ("s", "a2")]
