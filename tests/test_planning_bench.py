"""``onboard bench puzzle``: input validation and a small reproducible run."""

from __future__ import annotations

import argparse
import json

import pytest

from onboard.bench import puzzle as bench
from onboard.errors import ConfigError
from onboard.planning.puzzle import GOAL, parse_state, replay


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bench.register(parser.add_subparsers())
    return parser.parse_args(["puzzle", *argv])


@pytest.mark.parametrize(
    "argv",
    [
        ("--depth", "32"),
        ("--depth", "8,-1"),
        ("--budget-s", "-1"),
        ("--budget-s", "nan"),
        ("--instances", "0"),
        ("--iterations", "0"),
        ("--algorithms", "uct,dfs"),
        ("--depth", "31", "--instances", "3"),  # only 2 puzzles need 31 moves
    ],
)
def test_bad_bench_input_is_a_config_error(argv):
    with pytest.raises(ConfigError):
        bench.run(parse(*argv))


def test_depths_may_be_repeated_or_listed():
    args = parse("--depth", "8,12", "--depth", "16")
    depths, algorithms, budget_s = bench._validate(args)
    assert depths == [8, 12, 16] and algorithms == ["uct", "tts", "ebtts"] and budget_s == 1.0
    assert bench._validate(parse("--iterations", "50"))[2] is None  # no deadline by default


def test_json_bench_reports_every_plan_so_that_it_replays(capsys):
    args = parse(
        "--json",
        "--instances",
        "2",
        "--depth",
        "6,9",
        "--iterations",
        "300",
        "--memory-puzzles",
        "4",
    )
    assert bench.run(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["summary"]) == {"6", "9", "all"}
    assert len(doc["instances"]) == 4
    for inst in doc["instances"]:
        start = parse_state(inst["start"])
        assert len(replay(start, inst["optimal_plan"])) - 1 == inst["depth"]
        for run in inst["runs"].values():
            assert run["iterations"] <= 300
            if run["solved"]:
                assert replay(start, run["plan"])[-1] == GOAL
                assert run["plan_length"] >= inst["optimal_length"]
    assert (
        doc["memory"]["solutions"]
        + doc["memory"]["unsolved"]
        + doc["memory"]["dropped_through_benchmark_start"]
        == 4
    )
    targets = {t["target"]: t for t in doc["targets"]}
    assert any("at most a third" in name for name in targets)


def test_bench_with_an_iteration_budget_is_reproducible(capsys):
    argv = ("--json", "--instances", "1", "--depth", "10", "--iterations", "200")
    argv += ("--algorithms", "tts,uct")
    bench.run(parse(*argv))
    first = json.loads(capsys.readouterr().out)
    bench.run(parse(*argv))
    second = json.loads(capsys.readouterr().out)

    def decisions(doc):
        runs = doc["instances"][0]["runs"]
        return {a: (r["plan"], r["first_solution_iteration"], r["nodes"]) for a, r in runs.items()}

    assert decisions(first) == decisions(second)
