"""``onboard bench swarm``: its scenes, its option checks, and one short real run."""

from __future__ import annotations

import json
import sys

import pytest

from onboard.bench.swarm import _scene_for
from onboard.obstruction.plan import load_scene


def test_a_scene_with_too_few_start_poses_gets_them_in_its_start_region(tmp_path):
    assert _scene_for("two-boxes", 3, tmp_path) == "two-boxes"
    path = _scene_for("two-boxes", 5, tmp_path)
    scene = load_scene(path)
    x0, x1, y0, y1 = scene.arena.start
    assert len(scene.robots) == 5
    assert all(x0 <= r.x_m <= x1 and y0 <= r.y_m <= y1 for r in scene.robots)
    assert scene.objects == load_scene("two-boxes").objects


@pytest.mark.parametrize("robots", ["0", "6", "1,x", ""])
def test_a_robot_count_out_of_range_is_refused_naming_the_flag(cli, robots):
    r = cli("onboard", "bench", "swarm", "--robots", robots)
    assert r.returncode == 2 and "--robots" in r.stderr


@pytest.mark.slow
def test_one_robot_remembers_its_first_clearance_and_plans_the_second_with_it(
    run_process, tmp_path
):
    r = run_process(
        [sys.executable, "-m", "onboard", "bench", "swarm", "--robots", "1", "--runs", "1",
         "--work", str(tmp_path), "--json"],
        timeout_s=400,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    row = json.loads(r.stdout)["by_robots"]["1"]
    run = row["runs"][0]
    assert row["cleared"] == 2
    assert run["without"]["recalled_q"] in (None, 0.0)  # nothing to recall: empty memory
    assert run["with_shared"]["recalled_q"] >= 0.6  # its own memory of the first
    assert run["pushes_ratio"] == pytest.approx(
        run["with_shared"]["imagined_pushes"] / run["without"]["imagined_pushes"], abs=1e-3
    )
