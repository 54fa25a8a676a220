"""`onboard bench obstruction` with both forms of EBTTS: rows of the thesis' form are
labelled apart, grouped by their own recall threshold (every memory), compared with TTS
and with ours, and shown as their own columns. Synthetic rows: no physics."""

from __future__ import annotations

import pytest

from onboard.bench.obstruction import (
    format_row,
    format_summary,
    label,
    markdown_table,
    summarise,
)


def _row(scenario, algo, pushes, *, guidance=None, q=None, seeds=3):
    row = {
        "scenario": scenario,
        "budget_s": 5.0,
        "algo": algo,
        "seeds": seeds,
        "solved": len(pushes),
        "median_pushes_to_first_solution": sorted(pushes)[len(pushes) // 2] if pushes else None,
        "pushes": pushes,
        "executed_utility": [1.2] * len(pushes),
        "executed_passable": len(pushes),
        "memories": [],
        "root_recall": None if q is None else {"memory_id": f"other-{scenario}#0", "q": q},
    }
    if guidance is not None:
        row["guidance"] = guidance
        row["min_recall_q"] = 0.0 if guidance == "thesis" else 0.6
    return row


def _case(scenario, tts, thesis, guided, q):
    return [
        _row(scenario, "tts", tts),
        _row(scenario, "ebtts", thesis, guidance="thesis", q=q),
        _row(scenario, "ebtts", guided, guidance="guided", q=q),
    ]


ROWS = [
    *_case("lookalike", [20, 20, 20], [24, 24, 24], [2, 2, 2], q=0.97),  # relevant
    *_case("three-objects", [6, 6, 6], [9, 9, 9], [6, 6, 6], q=0.5),  # weak for the thesis
    *_case("rubble", [30, 30], [20, 20, 20], [], q=0.34),  # only TTS and the thesis' form
]


def test_rows_of_the_thesis_form_have_their_own_label():
    assert [label(r) for r in ROWS[:3]] == ["tts", "ebtts-thesis", "ebtts"]
    legacy = {k: v for k, v in ROWS[2].items() if k not in ("guidance", "min_recall_q")}
    assert label(legacy) == "ebtts"  # documents from before the forms: ours


def test_each_form_is_compared_with_tts_and_ours_with_the_thesis_form():
    s = summarise(ROWS, min_recall_q=0.6)
    assert s["ebtts-thesis"]["solved"] == "9/9" and s["ebtts"]["solved"] == "6/9"
    # Ours against TTS, as before: lookalike relevant (0.1), three-objects not recalled.
    assert s["ebtts_over_tts_with_relevant_memory"] == pytest.approx(0.1)
    assert s["ebtts_over_tts_without_memory"] == 1.0
    assert s["solved_by_tts_only"] == 1
    thesis = s["ebtts_thesis_over_tts"]
    assert thesis["with_relevant_memory"] == pytest.approx(24 / 20)
    # The thesis' form recalls every memory: q = 0.5 and 0.34 are weak, not none.
    assert {c["scenario"]: c["group"] for c in thesis["cases"]} == {
        "lookalike": "relevant",
        "three-objects": "weak",
        "rubble": "weak",
    }
    assert thesis["with_weak_memory"] == pytest.approx((9 / 6 + 20 / 30) / 2)
    assert thesis["without_memory"] is None
    ours = s["ebtts_over_ebtts_thesis"]
    assert ours["with_relevant_memory"] == pytest.approx(2 / 24)
    assert ours["solved_by_base_only"] == 1 and ours["solved_by_this_only"] == 0
    text = "\n".join(format_summary(s, executed=True))
    assert "ebtts-thesis: solved 9/9" in text
    assert "thesis' EBTTS/TTS ratio" in text and "EBTTS/thesis' EBTTS ratio" in text
    assert "{" not in text


def test_the_table_has_a_column_for_each_form_and_the_memory_each_recalled():
    lines = markdown_table({"min_recall_q": 0.6, "rows": ROWS}).splitlines()
    head = lines[0].split(" | ")
    assert head[2:5] == [
        "TTS solved · pushes",
        "thesis' EBTTS solved · pushes",
        "EBTTS solved · pushes",
    ]
    assert head[-2:] == ["thesis' EBTTS recalls (q)", "EBTTS recalls (q) |"]
    three = lines[3].split(" | ")
    assert three[2:5] == ["3/3 · 6", "3/3 · 9", "3/3 · 6"]
    assert three[-2:] == [
        "other-three-objects#0 (0.50)",
        "other-three-objects#0 (0.50, below: none) |",
    ]


def test_a_text_row_of_the_thesis_form_is_labelled_and_recalls_below_ours():
    line = format_row(ROWS[4], executed=False, min_recall_q=0.6)
    assert line.split()[:5] == ["three-objects", "5", "ebtts-thesis", "3/3", "9"]
    assert line.endswith("other-three-objects#0 (0.50)")
    ours = format_row(ROWS[5], executed=False, min_recall_q=0.6)
    assert ours.endswith("(0.50, below 0.6: not recalled)")
