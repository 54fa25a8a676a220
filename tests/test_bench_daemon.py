"""``onboard bench daemon`` and its closed-loop case (``python -m sim_hw.closed_loop``):
a case on one-box clears; a tiny run's document has every measure with numbers; bad
options are refused before any work, naming the flag; the summary counts the cleared
cases among those the imagination found a plan for.

The benchmark is tested through a parser built here (the same ``register`` the
``onboard bench`` command line calls).
"""

from __future__ import annotations

import argparse
import json
import sys

import pytest

from onboard.bench import daemon as bench_daemon
from onboard.console import run_command


def _bench(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="onboard bench")
    bench_daemon.register(parser.add_subparsers(dest="benchmark", required=True))
    return run_command(parser, ["daemon", *argv])


@pytest.mark.slow
def test_a_closed_loop_case_on_one_box_clears(run_process):
    r = run_process(
        [sys.executable, "-m", "sim_hw.closed_loop", "--scenario", "one-box", "--json"],
        timeout_s=180,
    )
    assert r.returncode == 0, r.stderr
    case = json.loads(r.stdout)
    assert case["outcome"] == "cleared", case
    assert case["cleared"] and case["at_goal"] and case["in_goal_region"]
    assert case["pushes"] >= 1 and case["first_plan"]["reaches_goal"]
    assert case["map_to_plan_s"] > 0 and case["sim_s"] > 0
    assert case["work_cpu_ms_per_sim_s"] > 0 and case["recording_bytes"] > 0


def _numbers_in(section: dict, names: list[str]) -> None:
    for name in names:
        value = section[name]
        assert isinstance(value, int | float) and not isinstance(value, bool), (name, value)


@pytest.mark.slow
def test_a_tiny_run_documents_every_measure_with_numbers(capfd, tmp_path):
    out = tmp_path / "daemon.json"
    argv = ["--scenarios", "one-box", "--seeds", "1", "--runs", "1", "--budget-s", "0.5"]
    argv += ["--messages", "500", "--iterations", "2", "--json", "--out", str(out)]
    status = _bench(argv)
    stdout, stderr = capfd.readouterr()
    assert status == 0, stderr
    doc = json.loads(stdout)
    assert json.loads(out.read_text()) == doc
    assert doc["config"]["sim_hw"] is True and doc["config"]["probe_scenario"] == "one-box"
    start = doc["startup"]["runs"][0]
    assert start["exit_status"] == 0 and start["planned"], start
    _numbers_in(doc["startup"], ["median_ready_s", "median_start_s", "median_imports_s"])
    _numbers_in(
        doc["memory"],
        ["median_vmrss_ready_mb", "median_vmhwm_ready_mb", "median_vmrss_plan_mb",
         "median_vmhwm_plan_mb"],
    )  # fmt: skip
    rec = doc["recording"]
    _numbers_in(rec, ["median_recorded_msgs_per_s", "median_plain_msgs_per_s", "overhead"])
    assert rec["runs"][0]["recorded"]["accepted"] == 500
    _numbers_in(rec["daemon"], ["median_work_cpu_ms_per_sim_s_recorded", "overhead"])
    assert doc["flood"]["judged"] == "cross_process"
    for variant in ("cross_process", "in_process"):
        flood = doc["flood"][variant]
        _numbers_in(flood, ["median_pushes_per_s_quiet", "median_pushes_per_s_flooded", "ratio"])
        _numbers_in(flood, ["median_flood_per_s", "median_accepted", "median_refused_by_transport"])
        assert flood["median_flood_per_s"] > 0, flood
        flooded, alone = flood["flooded"][0], flood["flood_alone"]
        assert flooded["refused_by_transport"] > 0 and alone["refused_by_daemon"] > 0, flood
        assert alone["refused_by_error"] and flooded["refused_by_error"], flood
        assert sum(flooded["refused_by_error"].values()) == flooded["refused_by_transport"]
        assert flood["refused_by_error"] == flooded["refused_by_error"]  # the only run
    cross = doc["flood"]["cross_process"]
    assert cross["variant"] == "cross-process" and cross["daemon_failed"] == []
    assert cross["flooded"][0]["flood_sent"] > 0 and "not_arrived" in cross["flooded"][0]
    judged = next(t for t in doc["targets"] if "under a flood" in t["target"])
    assert judged["value"] == cross["fewer"] and "another process" in judged["target"]
    assert judged["in_process_value"] == doc["flood"]["in_process"]["fewer"]
    _numbers_in(doc["first_plan"], ["median_map_to_plan_s", "median_search_wall_s"])
    cases = doc["closed_loop"]["cases"]
    assert sorted(c["mode"] for c in cases) == ["closed", "open"]
    for mode in ("closed", "open"):
        _numbers_in(doc["closed_loop"]["summary"][mode], ["cleared_rate", "cases"])
    assert {t["target"].split(" ")[0] for t in doc["targets"]} >= {"start", "closed"}
    assert all(isinstance(t["met"], bool) for t in doc["targets"]), doc["targets"]


REFUSED = [
    (["--runs", "0"], "--runs"),
    (["--runs", "101"], "--runs"),
    (["--seeds", "0"], "--seeds"),
    (["--budget-s", "0"], "--budget-s"),
    (["--budget-s", "nan"], "--budget-s"),
    (["--timeout-s=-1"], "--timeout-s"),
    (["--messages", "10"], "--messages"),
    (["--iterations", "0"], "--iterations"),
    (["--flood-rate", "0"], "--flood-rate"),
    (["--scenarios", "one-box,no-such-place"], "--scenarios"),
    (["--scenarios", ","], "--scenarios"),
    (["--out", "/no/such/folder/daemon.json"], "--out"),
]


@pytest.mark.parametrize(("argv", "flag"), REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_a_bad_option_is_refused_naming_the_flag(capfd, argv, flag):
    status = _bench(argv)
    stdout, stderr = capfd.readouterr()
    assert status == 2 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"onboard bench: error: {flag}: "), stderr


def test_the_closed_loop_case_refuses_a_bad_budget_naming_the_flag(capfd):
    from sim_hw.closed_loop import main

    assert main(["--scenario", "one-box", "--budget-s", "0"]) == 2
    stdout, stderr = capfd.readouterr()
    assert stdout == "" and "error: --budget-s: " in stderr


def _case(mode: str, *, reaches: bool | None, cleared: bool) -> dict:
    first = None if reaches is None else {"reaches_goal": reaches}
    return {
        "scenario": "s", "seed": 0, "mode": mode, "first_plan": first, "cleared": cleared,
        "outcome": "cleared" if cleared else "failed", "pushes": 1, "replans": 0,
        "sim_s": 10.0, "wall_s": 1.0, "decisions": {"cleared": 1} if cleared else {},
    }  # fmt: skip


def test_the_summary_counts_cleared_cases_among_those_with_a_plan_to_the_goal():
    cases = [
        _case("closed", reaches=True, cleared=True),
        _case("closed", reaches=True, cleared=False),
        _case("closed", reaches=False, cleared=False),  # no plan reaching the goal
        _case("closed", reaches=None, cleared=False),  # never planned
        _case("open", reaches=True, cleared=True),
    ]
    s = bench_daemon.summarise_cases(cases)
    assert (s["closed"]["cases"], s["closed"]["cleared"], s["closed"]["planned"]) == (4, 1, 2)
    assert s["closed"]["cleared_rate"] == 0.25
    assert s["closed"]["cleared_rate_of_planned"] == 0.5
    assert s["closed"]["outcomes"] == {"cleared": 1, "failed": 3}
    assert s["open"]["cleared_rate_of_planned"] == 1.0
