"""onboard bench obstruction's user-facing side: input errors, summary groups, text rows.

None of these runs the physics: bad input is rejected before any scene is loaded, and
the summary and the text rows are checked on synthetic benchmark rows.
"""

from __future__ import annotations

import json

import pytest

from onboard.bench.obstruction import format_row, format_summary, markdown_table, summarise


@pytest.fixture
def bench(cli):
    """``onboard bench obstruction ARGV...``, in process."""
    return lambda *argv: cli("onboard", "bench", "obstruction", *argv)


def _one_line_error(r, *names: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert line.startswith("onboard: error: ")
    for name in names:
        assert name in line, line
    return line


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--budgets", "x"], ["--budgets", "'x'"]),
        (["--budgets", "0"], ["--budgets", "positive"]),
        (["--budgets=-1,2"], ["--budgets", "-1"]),
        (["--budgets", "2,inf"], ["--budgets", "inf"]),
        (["--seeds", "0"], ["--seeds", "0"]),
        (["--memory-budget-s=-2"], ["--memory-budget-s", "-2"]),
        (["--algos", "tts,mcts"], ["--algos", "'mcts'", "uct, tts, ebtts"]),
        (["--names", "one-box,no-such-scene"], ["--names", "'no-such-scene'", "lookalike"]),
    ],
)
def test_bad_options_give_one_line_naming_the_input(bench, argv, names):
    _one_line_error(bench(*argv, "--no-execute"), *names)


def test_the_recall_threshold_error_does_not_repeat_the_option(bench):
    line = _one_line_error(bench("--min-recall-q", "1.5"), "--min-recall-q", "1.5")
    assert line.count("--min-recall-q") == 1


def test_markdown_from_errors_are_plain(bench, tmp_path):
    hint = "onboard bench obstruction --json > FILE"
    missing = tmp_path / "missing.json"
    line = _one_line_error(bench("--markdown-from", str(missing)), str(missing), "no such file")
    assert hint in line and "FileNotFoundError" not in line and "Errno" not in line

    broken = tmp_path / "broken.json"
    broken.write_text('{"rows": [\n  {"scenario": }\n]}')
    line = _one_line_error(bench("--markdown-from", str(broken)), str(broken))
    assert "not valid JSON (line 2 column 16)" in line and hint in line
    assert "JSONDecodeError" not in line

    other = tmp_path / "other.json"
    other.write_text(json.dumps({"benchmark": "scenes", "results": []}))
    line = _one_line_error(bench("--markdown-from", str(other)), str(other))
    assert "not a bench obstruction document (no 'rows')" in line and hint in line
    assert "KeyError" not in line


def _row(scenario, algo, pushes, *, seeds=3, q=None, budget=2.0):
    return {
        "scenario": scenario,
        "budget_s": budget,
        "algo": algo,
        "seeds": seeds,
        "solved": len(pushes),
        "median_pushes_to_first_solution": (sorted(pushes)[len(pushes) // 2] if pushes else None),
        "pushes": pushes,
        "executed_utility": [],
        "executed_passable": 0,
        "memories": [],
        "root_recall": None if q is None else {"memory_id": f"other-{scenario}#0", "q": q},
    }


def _pair(scenario, tts, ebtts, q, budget=2.0):
    return [
        _row(scenario, "tts", tts, budget=budget),
        _row(scenario, "ebtts", ebtts, q=q, budget=budget),
    ]


def test_the_summary_splits_relevant_weak_and_no_memory():
    rows = [
        *_pair("lookalike", [20, 20, 20], [2, 2, 2], q=0.99),  # relevant: 0.1
        *_pair("one-box", [1, 1, 1], [1, 1, 1], q=0.8),  # relevant (q = 0.8): 1.0
        *_pair("three-objects", [6, 6, 6], [9, 9, 9], q=0.7),  # weak: 1.5
        *_pair("ball", [2, 2, 2], [2, 2, 2], q=0.5),  # none: 1.0
        *_pair("heavy-box", [5, 5, 5], [5, 5, 5], q=None),  # no memory held: none
        *_pair("rubble", [], [16], q=0.35),  # EBTTS only
        *_pair("rubble", [36], [], q=0.35, budget=5.0),  # TTS only
        *_pair("box-and-mug", [], [], q=0.5),  # neither
    ]
    s = summarise(rows, min_recall_q=0.6)
    assert s["ebtts_over_tts_with_relevant_memory"] == pytest.approx(0.55)
    assert s["ebtts_over_tts_with_relevant_memory_where_tts_needs_5_or_more"] == 0.1
    assert s["ebtts_over_tts_with_weak_memory"] == 1.5
    assert s["ebtts_over_tts_without_memory"] == 1.0
    assert s["ebtts_over_tts_pushes_median_ratio"] == 1.0
    assert s["solved_by_ebtts_only"] == 1
    assert s["solved_by_tts_only"] == 1
    assert "ebtts_over_tts_without_relevant_memory" not in s
    groups = {c["scenario"]: c["group"] for c in s["ebtts_over_tts_cases"]}
    assert groups == {
        "lookalike": "relevant",
        "one-box": "relevant",
        "three-objects": "weak",
        "ball": "none",
        "heavy-box": "none",
    }
    # The recall threshold moves the weak/none boundary: at 0 every memory is recalled.
    s0 = summarise(rows, min_recall_q=0.0)
    assert s0["ebtts_over_tts_with_weak_memory"] == 1.25  # three-objects and ball
    assert s0["ebtts_over_tts_without_memory"] == 1.0  # heavy-box held no memory (q 0)
    assert s0["solved_by_ebtts_only"] == 1


def test_the_text_summary_is_readable_lines():
    rows = [
        *_pair("lookalike", [20, 20, 20], [2, 2, 2], q=0.99),
        *_pair("ball", [2, 2, 2], [2, 2, 2], q=0.5),
    ]
    lines = format_summary(summarise(rows, min_recall_q=0.6), executed=False)
    text = "\n".join(lines)
    assert lines[0] == "tts: solved 6/6, median pushes to first solution 11, plans not executed"
    assert lines[1] == "ebtts: solved 6/6, median pushes to first solution 2, plans not executed"
    assert "{" not in text and "ebtts_over_tts" not in text
    assert "lookalike" not in text  # the per-case list stays in --json
    assert any("relevant memory" in line and "0.10 (1 case)" in line for line in lines)
    assert any("without memory" in line and "1.00 (1 case)" in line for line in lines)
    assert "solved by EBTTS only: 0 cases; by TTS only: 0 cases" in text


def test_a_text_row_shows_a_dash_for_plans_not_executed_and_the_recall():
    r = _row("rubble", "ebtts", [16], seeds=3, q=0.35)
    line = format_row(r, executed=False, min_recall_q=0.6)
    assert "0/0" not in line
    cells = line.split()
    assert cells[:6] == ["rubble", "2", "ebtts", "1/3", "16", "-"]
    assert "other-rubble#0 (0.35, below 0.6: not recalled)" in line
    recalled = format_row(
        _row("lookalike", "ebtts", [2, 2, 2], q=0.99), executed=False, min_recall_q=0.6
    )
    assert recalled.endswith("other-lookalike#0 (0.99)")
    ran = dict(r, executed_utility=[1.2], executed_passable=1)
    assert ran["solved"] == 1
    assert format_row(ran, executed=True, min_recall_q=0.6).split()[5] == "1/1"
    tts = format_row(_row("rubble", "tts", []), executed=False, min_recall_q=0.6)
    assert tts.split() == ["rubble", "2", "tts", "0/3", "-", "-"]


def test_the_markdown_table_marks_plans_not_executed_and_reads_old_documents():
    rows = [_row("two-boxes", "tts", [21, 21, 21]), _row("two-boxes", "ebtts", [4], q=0.99)]
    old = {"min_recall_q": 0.6, "rows": rows}  # before "executed": the plans were run
    assert markdown_table(old).splitlines()[2].split(" | ")[4] == "0/0 · 0/0"
    new = dict(old, executed=False)
    assert markdown_table(new).splitlines()[2].split(" | ")[4] == "—"
