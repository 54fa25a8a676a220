"""The options of every ``onboard bench`` command: a value that would crash or make a
meaningless run is refused before any work, in one line naming the flag; the help says
the defaults the parser uses and shows the docstrings' markup as plain text; the puzzle
benchmark does not judge a target in seconds that its budget cannot measure.

Refusals come before the physics, the search or the model: each test here is quick.
"""

from __future__ import annotations

import argparse
import json
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.bench import BENCHMARKS, imagination, plain_text
from onboard.bench import puzzle as bench_puzzle
from onboard.cli import build_parser
from onboard.errors import ConfigError
from onboard.paths import models_dir
from onboard.planning.search import SearchConfig
from onboard.protocol import ProtocolConfig


def _one_line_error(r, flag: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"onboard: error: {flag}: "), lines[0]
    return lines[0]


REFUSED = [
    # imagination: counts of objects, runs and repetitions; the protocol has 120 runs
    ("imagination", ["--runs", "500"], "--runs"),
    ("imagination", ["--runs", "0"], "--runs"),
    ("imagination", ["--runs=-1"], "--runs"),
    ("imagination", ["--objects", "0"], "--objects"),
    ("imagination", ["--objects=-2"], "--objects"),
    ("imagination", ["--repeat", "0"], "--repeat"),
    ("imagination", ["--seed=-1"], "--seed"),
    ("imagination", ["--set", "complex", "--objects", "100000"], "--objects"),
    # puzzle: depths, counts, budgets, moves, names, and a memory that cannot be drawn
    ("puzzle", ["--depth", "0"], "--depth"),
    ("puzzle", ["--depth", "32"], "--depth"),
    ("puzzle", ["--moves", "0"], "--moves"),
    ("puzzle", ["--depth", "12", "--moves", "11"], "--moves"),
    ("puzzle", ["--moves", "1001"], "--moves"),
    ("puzzle", ["--instances", "0"], "--instances"),
    ("puzzle", ["--iterations", "0"], "--iterations"),
    ("puzzle", ["--budget-s", "0"], "--budget-s"),
    ("puzzle", ["--budget-s=-1"], "--budget-s"),
    ("puzzle", ["--budget-s", "nan"], "--budget-s"),
    ("puzzle", ["--budget-s", "inf"], "--budget-s"),
    ("puzzle", ["--memory-puzzles=-1"], "--memory-puzzles"),
    ("puzzle", ["--depth", "2", "--instances", "1"], "--memory-puzzles"),  # default 100
    ("puzzle", ["--horizon=-1"], "--horizon"),
    ("puzzle", ["--horizon", "1001"], "--horizon"),
    ("puzzle", ["--algorithms", "tts,dfs"], "--algorithms"),
    ("puzzle", ["--algorithms", ","], "--algorithms"),
    # recall: sizes and the seed, before the model is loaded
    ("recall", ["--memory", "5"], "--memory"),
    ("recall", ["--queries", "0"], "--queries"),
    ("recall", ["--novel=-1"], "--novel"),
    ("recall", ["--seed=-1"], "--seed"),
    # scenes
    ("scenes", ["--memories", "1"], "--memories"),
    ("scenes", ["--queries", "0"], "--queries"),
    ("scenes", ["--seed=-1"], "--seed"),
]


@pytest.mark.parametrize(
    ("name", "argv", "flag"), REFUSED, ids=[f"{n} {' '.join(a)}" for n, a, _ in REFUSED]
)
def test_a_value_that_would_crash_or_mean_nothing_is_refused_naming_the_flag(cli, name, argv, flag):
    _one_line_error(cli("onboard", "bench", name, *argv), flag)


def test_imagination_says_how_many_runs_the_protocol_has():
    n_runs = ProtocolConfig().n_runs
    parser = argparse.ArgumentParser()
    imagination.register(parser.add_subparsers())
    with pytest.raises(ConfigError) as caught:
        imagination.run(parser.parse_args(["imagination", "--runs", str(n_runs + 1)]))
    assert caught.value.subject == "--runs" and str(n_runs) in str(caught.value)


def test_imagination_runs_exactly_the_runs_asked_for(cli):
    r = cli(
        "onboard", "bench", "imagination", "--set", "primitive", "--objects", "1",
        "--runs", "2", "--repeat", "1", "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert [o["runs"] for o in doc["objects"]] == [2]
    assert doc["summary"]["full_protocol"] is False


def test_a_scene_model_with_too_few_objects_is_refused_naming_it(cli, monkeypatch):
    import onboard.recall.model as recall_model

    shipped = recall_model.load_model(models_dir())
    tiny = recall_model.RecallModel(
        mean=shipped.mean,
        scale=shipped.scale,
        components=shipped.components,
        explained_variance=shipped.explained_variance,
        object_ids=list(shipped.object_ids[:4]),
        rrvs=shipped.rrvs[:4],
        view=shipped.view,
        time_points_s=shipped.time_points_s,
        similarity_scale=shipped.similarity_scale,
    )
    monkeypatch.setattr(recall_model, "load_model", lambda path: tiny)
    r = cli("onboard", "bench", "scenes", "--model", "tiny-model", "--memories", "4")
    line = _one_line_error(r, "tiny-model")
    assert "4 objects" in line


def test_puzzle_algorithms_named_twice_run_once():
    parser = argparse.ArgumentParser()
    bench_puzzle.register(parser.add_subparsers())
    args = parser.parse_args(["puzzle", "--algorithms", "tts,tts,uct", "--depth", "4"])
    assert bench_puzzle._validate(args)[1] == ["tts", "uct"]


@given(st.lists(st.integers(min_value=0, max_value=40), min_size=1, max_size=5))
def test_the_memory_puzzles_the_hint_offers_fit_and_one_more_does_not(left):
    most = bench_puzzle._most_memory_puzzles(left)

    def fits(total: int) -> bool:
        split = bench_puzzle._memory_split(total, len(left))
        return all(n <= room for n, room in zip(split, left, strict=True))

    assert fits(most) and not fits(most + 1)


def test_puzzle_memory_puzzles_at_the_limit_run(cli):
    base = ("onboard", "bench", "puzzle", "--depth", "2", "--instances", "1", "--iterations", "1")
    line = _one_line_error(cli(*base, "--memory-puzzles", "100"), "--memory-puzzles")
    most = int(re.search(r"use --memory-puzzles (\d+) or fewer", line).group(1))
    r = cli(*base, "--memory-puzzles", str(most), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["memory"]["puzzles"] == most


# --- help -------------------------------------------------------------------------------


def _bench_parsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    bench = commands.choices["bench"]
    benches = next(a for a in bench._actions if isinstance(a, argparse._SubParsersAction))
    return {name: benches.choices[name] for name in BENCHMARKS}


def test_puzzle_help_gives_searchconfigs_horizon():
    horizon = next(a for a in _bench_parsers()["puzzle"]._actions if a.dest == "horizon")
    assert f"default {SearchConfig().horizon}" in horizon.help


@pytest.mark.parametrize("name", BENCHMARKS)
def test_every_number_a_help_gives_as_default_is_the_one_the_parser_uses(name):
    for action in _bench_parsers()[name]._actions:
        if not action.help or action.default is None or isinstance(action.default, bool):
            continue
        text = action.help % {**vars(action), "prog": "p"} if "%" in action.help else action.help
        for stated in re.findall(r"\(default:? (\d[\d.,]*)[;)]", text):
            if isinstance(action.default, str):
                assert stated == action.default, (action.option_strings, text)
            else:
                assert float(stated) == float(action.default), (action.option_strings, text)


@pytest.mark.parametrize("name", BENCHMARKS)
def test_bench_help_shows_no_markup(cli, name):
    r = cli("onboard", "bench", name, "--help")
    assert r.returncode == 0
    for markup in ("``", ":func:", ":class:", ":meth:", ":data:", "**", "%%"):
        assert markup not in r.stdout, (markup, name)


def test_plain_text_renders_sphinx_inline_markup_and_keeps_the_layout():
    doc = (
        "* **protocol**: :func:`onboard.protocol.run_protocol` — the *real* thing;\n"
        "* raw: ``stepSimulation`` of :class:`~onboard.physics.PhysicsWorld`, see\n"
        "  :meth:`the recall <RecallModel.recall>` and `interpreted`, 2 * 3 cells.\n"
        "\n"
        "An error (:class:`~onboard.errors.\n"
        "OnboardError`). Example::\n"
        "\n"
        "    onboard bench puzzle\n"
    )
    assert plain_text(doc) == (
        "* protocol: onboard.protocol.run_protocol — the real thing;\n"
        "* raw: stepSimulation of PhysicsWorld, see\n"
        "  the recall and interpreted, 2 * 3 cells.\n"
        "\n"
        "An error (OnboardError). Example:\n"
        "\n"
        "    onboard bench puzzle\n"
    )


# --- the puzzle's 1 s target ------------------------------------------------------------


def _run(solved: bool, first_s: float | None, stopped_by: str) -> dict:
    return {"solved": solved, "first_solution_s": first_s, "stopped_by": stopped_by}


@pytest.mark.parametrize(
    ("runs", "budget_s", "verdict"),
    [
        ([_run(True, 0.01, "iterations")], None, None),  # iteration budget: cannot judge
        ([_run(True, 0.2, "deadline")], 1.0, True),
        ([_run(True, 1.5, "deadline")], 2.0, False),  # solved, but not within 1 s
        ([_run(True, 0.4, "deadline"), _run(True, 0.6, "goal")], 5.0, True),
        ([_run(False, None, "deadline")], 1.0, False),
        ([_run(False, None, "iterations")], 1.0, None),  # cut by iterations within 1 s
    ],
)
def test_the_one_second_target_is_judged_only_where_the_budget_can_tell(runs, budget_s, verdict):
    met, why = bench_puzzle._one_second_verdict(runs, budget_s)
    assert met is verdict
    assert (why is None) == (verdict is not None)


def test_an_iteration_budget_does_not_judge_the_one_second_target(cli):
    argv = ("onboard", "bench", "puzzle", "--depth", "3", "--instances", "2", "--iterations")
    argv += ("2000", "--algorithms", "tts", "--stop-on-goal")
    r = cli(*argv)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if "within 1 s" in x)
    assert line.startswith("[not judged: iteration budget] TTS solves"), line
    doc = json.loads(cli(*argv, "--json").stdout)
    target = next(t for t in doc["targets"] if "within 1 s" in t["target"])
    assert target["met"] is None and target["not_judged"] == "iteration budget"
