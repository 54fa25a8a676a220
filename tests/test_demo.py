"""``onboard demo``, the quick start's main job, as a user runs it: real processes
(``sim-hw serve`` and ``onboard run``) on loopback zenoh, until the way is clear."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from onboard.daemon.replay import replay
from onboard.recording.reader import read_info, read_messages


@pytest.mark.slow
def test_the_demo_clears_its_way_and_leaves_a_recording_that_replays(run_process, tmp_path):
    out = tmp_path / "demo"
    r = run_process(
        [sys.executable, "-m", "onboard", "demo", "--robots", "1", "--out", str(out), "--json"],
        timeout_s=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    assert doc["cleared"] and doc["failed"] == []
    robot = doc["per_robot"]["epuck-01"]
    assert robot["cleared"] and robot["at_goal"] and robot["pushes"] >= 1
    assert robot["pushes_planned"] >= robot["pushes"] - robot["replans"]
    # Progress on stderr: the state changes, the plan and each push, as they happen.
    for words in ("-> blocked", "plan 1:", "push 1 of plan 1 done", "-> cleared"):
        assert words in r.stderr, words
    files = doc["files"]["epuck-01"]
    recordings = [f for f in files if f.endswith(".mcap")]
    assert recordings and any(f.endswith(".png") for f in files)
    info = read_info(recordings[0])
    assert info.complete  # stopped with SIGTERM: the recording was finished
    topics = {c.topic for c in info.channels}
    assert {"/daemon/config", "/decisions/plan", "/foxglove/scene/observed"} <= topics
    report = replay(recordings)
    assert report.identical, report.first_difference
    # The world stopped after the daemon: the last wheel command it sent was a stop.
    cmds = [m for m in read_messages(recordings[0]) if m.topic.endswith("/hw/cmd")]
    last = cmds[-1].payload["body"]
    assert (last["left_steps_s"], last["right_steps_s"]) == (0, 0)


@pytest.mark.slow
def test_the_main_job_three_robots_elect_a_leader_and_push_the_box_together(run_process, tmp_path):
    """``onboard demo`` on its defaults: three daemons on a box none of them moves
    alone. One election (one leader, one term); the leader plans for the three of them
    and asks for a push of three side by side; every robot pushes, once, with the
    others; all reach the goal; each daemon's recording (its swarm and team messages,
    peers' liveliness) replays identically."""
    out = tmp_path / "demo"
    argv = [sys.executable, "-m", "onboard", "demo", "--out", str(out)]
    r = run_process([*argv, "--json"], timeout_s=300)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    assert doc["scenario"] == "cooperative-box" and len(doc["robots"]) == 3
    assert doc["cleared"] and doc["failed"] == []
    per = doc["per_robot"]
    assert all(p["at_goal"] for p in per.values())
    planners = [rid for rid, p in per.items() if p["plans"] > 0]
    assert len(planners) == 1, per
    assert all(p["pushes"] >= 1 for p in per.values()), per
    leaders: set[tuple[str, int]] = set()
    joint: list[list[str]] = []
    went = 0
    for rid, files in doc["files"].items():
        recordings = [f for f in files if f.endswith(".mcap")]
        for m in read_messages(recordings[0]):
            if m.topic == "/decisions/swarm_leader":
                leaders.add((m.payload["leader"], m.payload["term"]))
            elif m.topic == "/decisions/plan":
                joint += [a["robots"] for a in m.payload["actions"] if len(a["robots"]) > 1]
            elif m.topic == "/decisions/team_go":
                went += 1
        report = replay(recordings)
        assert report.identical, (rid, report.first_difference)
    assert leaders == {(planners[0], 1)}
    assert joint and sorted(joint[0]) == sorted(per), joint
    assert went >= 1
    timeline = Path(doc["timeline"]).read_text().splitlines()[1:]
    times = [float(line.split(" s ")[0]) for line in timeline]
    assert times == sorted(times) and {line.split()[2] for line in timeline} == set(per)
    assert any(" leads obs-" in line and "in term 1" in line for line in timeline)
    assert any("all push together" in line for line in timeline)
