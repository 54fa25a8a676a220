"""Seeded searches with an iteration budget are exactly reproducible (golden trees).

To regenerate the golden files after an intended change of the search, run
``ONBOARD_UPDATE_GOLDEN=1 pytest tests/test_planning_golden.py`` and review the diff.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from onboard.planning import Budget, Search, SearchConfig
from onboard.planning.fakes import GraphDomain, GraphEdge
from onboard.planning.puzzle import EightPuzzle, PuzzleMemory, optimal_moves, parse_state

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parent.parent

# A depth-14 puzzle (one fixed start, so the golden file does not depend on the generator).
START = parse_state("436718052")
# Depth-12 puzzles whose optimal solutions form the EBTTS golden run's memory.
OTHER_PUZZLES = ("138742065", "182703645", "130456278", "136745082", "126734058", "052168473")


def golden_search(algorithm: str) -> dict:
    experience = None
    if algorithm.startswith("ebtts"):
        experience = PuzzleMemory(min_quality=0.5)  # loose, so the bias shows in the tree
        for text in OTHER_PUZZLES:  # other puzzles, solved before
            other = parse_state(text)
            experience.add_solution(other, optimal_moves(other))
    config = SearchConfig(
        seed=2021,
        transpositions=algorithm != "uct",
        guided_expansion=algorithm == "ebtts-guided",
    )
    s = Search(EightPuzzle(START), config, experience=experience)
    out = s.run(Budget(iterations=200))
    assert out.stats.stopped_by == "iterations" and out.stats.reproducible
    s.check_invariants()
    return s.export_tree()


@pytest.mark.parametrize("algorithm", ["tts", "uct", "ebtts", "ebtts-guided"])
def test_seeded_search_reproduces_the_stored_tree(algorithm):
    tree = golden_search(algorithm)
    path = DATA / f"planning_golden_{algorithm}_puzzle.json"
    if os.environ.get("ONBOARD_UPDATE_GOLDEN") == "1":
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(tree, indent=1) + "\n")
    stored = json.loads(path.read_text())
    assert tree == stored


def test_golden_tts_tree_contains_transpositions_and_a_transplant():
    tree = json.loads((DATA / "planning_golden_tts_puzzle.json").read_text())
    statuses = [e["status"] for node in tree["nodes"] for e in node["edges"]]
    assert "duplicate" in statuses and "superseded" in statuses
    assert any(not node["live"] for node in tree["nodes"])


_SCRIPT = """
import hashlib, json
from onboard.planning import Budget, Search, SearchConfig
from onboard.planning.fakes import GraphDomain, GraphEdge
e = GraphEdge
names = [f"state-{i}" for i in range(12)]
edges = {n: tuple(e(f"act-{j}", names[(i * 5 + j * 7 + 3) % 12], float((i + j) % 3))
                  for j in range(3)) for i, n in enumerate(names)}
domain = GraphDomain(names[0], 9.0, edges, frozenset({names[7]}),
                     {n: (i % 5) / 10 for i, n in enumerate(names)})
s = Search(domain, SearchConfig(seed=9, horizon=3))
s.run(Budget(iterations=150))
print(hashlib.sha256(json.dumps(s.export_tree(), sort_keys=True).encode()).hexdigest())
"""


def test_search_does_not_depend_on_string_hash_randomisation(python_argv, run_process):
    # A process each: the string hash seed is fixed when an interpreter starts.
    digests = set()
    for hash_seed in ("1", "2", "3"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed, "PYTHONPATH": str(REPO)}
        done = run_process([*python_argv, "-c", _SCRIPT], env=env, timeout_s=60)
        assert done.returncode == 0, done.stderr
        digests.add(done.stdout.strip())
    assert len(digests) == 1


def test_same_seed_same_tree_and_other_seed_other_tree():
    e = GraphEdge
    domain = GraphDomain(
        "a",
        6.0,
        {"a": (e("x", "b", 1.0), e("y", "c", 1.0)), "b": (e("z", "c", 0.0),), "c": ()},
        frozenset(),
        {"b": 0.3, "c": 0.3},
    )

    def tree(seed: int) -> dict:
        s = Search(domain, SearchConfig(seed=seed, horizon=2))
        s.run(Budget(iterations=20))
        return s.export_tree()

    assert tree(1) == tree(1)
    assert any(tree(1)["nodes"] != tree(k)["nodes"] for k in range(2, 8))
