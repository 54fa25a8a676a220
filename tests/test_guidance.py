"""The two forms of EBTTS (PlanRequest.guidance, `onboard plan --guidance`, `onboard bench
obstruction --guidance`): the thesis' (EBUCT's R·q·e in selection only, every memory
weighed by q, root memories) and ours (recall-guided expansion, a recall threshold, path
memories). They differ where they should, and only there: a remembered route is
followed by ours before the root's other moves are tried, while the thesis' form only
orders them; with an empty memory both are TTS; a bad form is refused naming it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from onboard.obstruction.experience import DEFAULT_RECALL_Q
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession, PlanRequest, PlanRequestError

SCENE = load_scene("two-boxes")


@pytest.fixture(scope="module")
def session() -> PlanningSession:
    from onboard.recall.model import load_model

    return PlanningSession(load_model(Path(__file__).resolve().parents[1] / "models"))


@pytest.fixture(scope="module")
def solved(session):
    """two-boxes solved by TTS, every scene of its plan remembered (the guided form's
    memory; recalled in the scene itself, at q = 1 along the plan)."""
    memory = session.empty_memory()
    result = session.plan(
        PlanRequest(
            scene=SCENE, algo="tts", budget_s=None, iterations=60, seed=0, stop_on_goal=True,
            remember_into=memory, memory_id="two-boxes", include_tree=True,
        )
    )  # fmt: skip
    assert result.reaches_goal and len(result.actions) >= 2
    assert result.remembered == tuple(f"two-boxes#{k}" for k in range(len(result.actions)))
    return result, memory


def _ebtts(session, memory, guidance: str, iterations: int = 40, seed: int = 0):
    return session.plan(
        PlanRequest(
            scene=SCENE, algo="ebtts", budget_s=None, iterations=iterations, seed=seed,
            memory=memory, guidance=guidance, stop_on_goal=True, include_tree=True,
        )
    )  # fmt: skip


def _creation_parents(tree) -> list[int]:
    """The parent of every node in the order the nodes were created (the root's left out)."""
    return [n["parent"] for n in sorted(tree["nodes"], key=lambda n: n["id"]) if n["id"] > 0]


def test_a_bad_form_of_ebtts_is_refused_naming_the_field():
    with pytest.raises(PlanRequestError) as err:
        PlanningSession().plan(PlanRequest(scene=SCENE, iterations=1, guidance="hinted"))
    assert err.value.field == "guidance"
    assert "'hinted'" in str(err.value) and "thesis" in str(err.value)


def test_each_form_has_its_recall_threshold_and_memories_unless_given():
    guided, thesis = PlanRequest(scene=SCENE), PlanRequest(scene=SCENE, guidance="thesis")
    assert guided.guidance == "guided"  # the default: what EBTTS always was here
    assert (guided.recall_q, guided.remembers) == (DEFAULT_RECALL_Q, "path")
    assert (thesis.recall_q, thesis.remembers) == (0.0, "root")  # every memory, by q
    given = dataclasses.replace(thesis, min_recall_q=0.6, remember_mode="path")
    assert (given.recall_q, given.remembers) == (0.6, "path")


def test_plan_and_bench_refuse_an_unknown_form_in_one_line(cli):
    r = cli("onboard", "plan", "--scenario", "one-box", "--guidance", "hinted")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert "--guidance" in line and "'hinted'" in line and "thesis" in line

    r = cli("onboard", "bench", "obstruction", "--guidance", "thesis,hinted", "--no-execute")
    assert r.returncode == 2 and r.stdout == ""
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("onboard: error: --guidance: ")
    assert "'hinted'" in line and "thesis, guided" in line


def test_ours_follows_the_remembered_route_where_the_thesis_form_only_orders_moves(session, solved):
    result, memory = solved
    first = result.actions[0].name
    thesis = _ebtts(session, memory, "thesis")
    guided = _ebtts(session, memory, "guided")
    assert thesis.reaches_goal and guided.reaches_goal
    assert thesis.recall.q == guided.recall.q == 1.0
    for r in (thesis, guided):  # in both, the memory orders the root's expansions
        (edge,) = [e for e in r.tree["nodes"][0]["edges"] if e["child"] == 1]
        assert edge["action"] == first and edge["bias"] > 0
    # The thesis' form tries every move of the root before any move below it (untried
    # moves first, UCT = ∞); ours goes on along the remembered route at once.
    order = _creation_parents(thesis.tree)
    root_moves = order.count(0)
    assert root_moves >= 2 and order[:root_moves] == [0] * root_moves
    assert _creation_parents(guided.tree)[:2] == [0, 1]
    assert guided.imagined_pushes < thesis.imagined_pushes


def test_with_an_empty_memory_both_forms_search_exactly_as_tts(session):
    empty = session.empty_memory()
    base = PlanRequest(scene=SCENE, budget_s=None, iterations=8, seed=3, include_tree=True)
    tts = session.plan(dataclasses.replace(base, algo="tts"))
    for guidance in ("thesis", "guided"):
        r = session.plan(dataclasses.replace(base, algo="ebtts", memory=empty, guidance=guidance))
        assert r.actions == tts.actions and r.imagined_pushes == tts.imagined_pushes
        assert r.tree["nodes"] == tts.tree["nodes"]
        assert r.recall is not None and r.recall.memory_id is None
        assert r.to_dict()["guidance"] == guidance


def test_each_form_plans_the_same_for_the_same_seed_and_iterations(session, solved):
    _, memory = solved
    for guidance in ("thesis", "guided"):
        a = _ebtts(session, memory, guidance, iterations=8, seed=5)
        b = _ebtts(session, memory, guidance, iterations=8, seed=5)
        assert a.actions == b.actions and a.imagined_pushes == b.imagined_pushes
        assert a.tree == b.tree


def test_the_thesis_form_remembers_the_solved_scene_with_its_root_statistics(session, solved):
    result, _ = solved
    memory = session.empty_memory()
    again = session.plan(
        PlanRequest(
            scene=SCENE, algo="tts", budget_s=None, iterations=60, seed=0, stop_on_goal=True,
            guidance="thesis", remember_into=memory, memory_id="two-boxes",
        )
    )  # fmt: skip
    assert again.actions == result.actions  # the same search as the guided form's solve
    assert again.remembered == ("two-boxes#0",)  # one memory, not one per push
