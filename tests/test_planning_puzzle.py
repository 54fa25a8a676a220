"""The 8-puzzle domain (thesis §2.2.1), its generator, BFS oracle and EBTTS memory."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.planning import Budget, Search, SearchConfig, breadth_first_search, search
from onboard.planning.puzzle import (
    GOAL,
    EightPuzzle,
    PuzzleMemory,
    distance_table,
    format_state,
    is_solvable,
    optimal_moves,
    parse_state,
    random_puzzles,
    replay,
)


def test_goal_has_blank_lower_right_and_tiles_in_order():
    assert format_state(GOAL) == "123456780"
    assert EightPuzzle(GOAL).is_goal(GOAL)
    assert EightPuzzle(GOAL).utility(GOAL) == 1.0


def test_actions_move_the_blank_and_the_tile_the_opposite_way():
    p = EightPuzzle(GOAL)
    assert p.actions(GOAL) == ("U", "L")
    up = p.apply(GOAL, "U")
    assert format_state(up.state) == "123450786" and up.cost == 1.0
    assert format_state(p.apply(GOAL, "L").state) == "123456708"
    with pytest.raises(ValueError):
        p.apply(GOAL, "D")


def test_unsolvable_and_malformed_starts_are_rejected():
    with pytest.raises(ValueError, match="not solvable"):
        EightPuzzle(parse_state("213456780"))
    with pytest.raises(ValueError):
        parse_state("12345678")
    assert not is_solvable(parse_state("213456780"))


def test_distance_table_covers_every_solvable_state_up_to_depth_31():
    table = distance_table()
    assert len(table) == 181440
    assert max(table.values()) == 31
    assert sum(1 for d in table.values() if d == 31) == 2


@settings(max_examples=25, deadline=None, derandomize=True)
@given(depth=st.integers(0, 24), seed=st.integers(0, 10**6))
def test_generated_puzzles_have_exactly_the_requested_optimal_depth(depth, seed):
    (start,) = random_puzzles(depth, 1, seed)
    assert distance_table()[start] == depth
    moves = optimal_moves(start)
    assert len(moves) == depth and replay(start, moves)[-1] == GOAL


def test_generator_is_seeded_and_excludes_what_it_is_told():
    a = random_puzzles(12, 5, seed=3)
    assert a == random_puzzles(12, 5, seed=3)
    assert a != random_puzzles(12, 5, seed=4)
    b = random_puzzles(12, 5, seed=3, exclude=a)
    assert not set(a) & set(b)
    with pytest.raises(ValueError):
        random_puzzles(32, 1, 0)


@pytest.mark.parametrize("depth", [0, 5, 11])
def test_bfs_finds_an_optimal_plan(depth):
    (start,) = random_puzzles(depth, 1, seed=depth)
    out = breadth_first_search(EightPuzzle(start))
    assert out.plan.reaches_goal and len(out.plan) == depth
    assert replay(start, out.plan.action_names)[-1] == GOAL


def test_bfs_respects_the_move_budget():
    (start,) = random_puzzles(9, 1, seed=1)
    assert not breadth_first_search(EightPuzzle(start, moves=8)).plan.reaches_goal


@settings(max_examples=12, deadline=None, derandomize=True)
@given(depth=st.integers(1, 14), seed=st.integers(0, 1000), tts=st.booleans())
def test_returned_puzzle_plans_replay_to_the_goal_within_the_move_budget(depth, seed, tts):
    (start,) = random_puzzles(depth, 1, seed)
    domain = EightPuzzle(start)
    s = Search(domain, SearchConfig(seed=seed, transpositions=tts))
    out = s.run(Budget(iterations=400))
    s.check_invariants()
    states = replay(start, out.plan.action_names)
    assert len(out.plan) <= domain.moves
    assert (states[-1] == GOAL) == out.plan.reaches_goal
    if out.plan.reaches_goal:
        assert len(out.plan) >= depth  # never shorter than optimal
        assert out.plan.resources_used == len(out.plan)
        assert out.stats.first_solution_iteration is not None


def test_tts_solves_a_depth_16_puzzle_in_a_fifth_of_the_iterations_plain_uct_needs():
    # Measured: TTS first solves it at iteration 124 (105–151 over seeds 0–5), plain UCT
    # at 1246 (1057–1575): both within 2000 iterations, TTS about ten times sooner.
    (start,) = random_puzzles(16, 1, seed=11)
    tts = search(EightPuzzle(start), Budget(iterations=2000), SearchConfig(seed=0))
    uct = search(
        EightPuzzle(start), Budget(iterations=2000), SearchConfig(seed=0, transpositions=False)
    )
    assert tts.solved and tts.stats.transpositions > 0
    assert uct.stats.algorithm == "uct" and uct.solved
    assert 5 * tts.stats.first_solution_iteration <= uct.stats.first_solution_iteration


def memory_of(*solved: tuple[tuple[int, ...], tuple[str, ...]]) -> PuzzleMemory:
    memory = PuzzleMemory()
    for start, moves in solved:
        memory.add_solution(start, moves)
    return memory


def test_memory_recalls_a_stored_configuration_with_quality_one_and_its_move():
    (start,) = random_puzzles(6, 1, seed=2)
    moves = optimal_moves(start)
    memory = memory_of((start, moves))
    recall = memory.recall(start, start)
    assert recall is not None and recall.quality == 1.0
    assert recall.scores == {moves[0]: 1.0}
    assert memory.recall(GOAL, GOAL) is None or memory.recall(GOAL, GOAL).quality < 1.0


def test_memory_quality_falls_with_the_tiles_out_of_place_and_needs_the_same_blank():
    stored = parse_state("123456708")
    memory = memory_of((stored, ("R",)))
    swapped = parse_state("213456708")  # tiles 1 and 2 swapped: 6 of 8 tiles agree
    recall = memory.recall(swapped, swapped)
    assert recall is not None and recall.quality == pytest.approx(6 / 8)
    moved_blank = parse_state("123456078")
    assert memory.recall(moved_blank, moved_blank) is None


def test_memory_rejects_a_solution_that_does_not_solve():
    with pytest.raises(ValueError):
        PuzzleMemory().add_solution(parse_state("123456708"), ("L",))


def test_experience_of_this_puzzle_makes_ebtts_reach_the_goal_sooner_than_tts():
    (start,) = random_puzzles(18, 1, seed=5)
    memory = memory_of((start, optimal_moves(start)))
    budget = Budget(iterations=3000)
    tts = search(EightPuzzle(start), budget, SearchConfig(seed=1))
    eb = search(EightPuzzle(start), budget, SearchConfig(seed=1), experience=memory)
    assert eb.stats.algorithm == "ebtts" and eb.solved
    assert eb.stats.first_solution_iteration <= 4 * 18
    assert not tts.solved or tts.stats.first_solution_iteration > eb.stats.first_solution_iteration
