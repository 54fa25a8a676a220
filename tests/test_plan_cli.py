"""`onboard plan` and `sim-hw execute` as a user runs them: bad input is one clear line
with exit status 2, memories are added to and never replaced, and the shipped models are
found from any folder.

The commands run in process (``cli``), except where a process started in another folder
is the point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _one_line_error(r, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--budget-s", "-1"], "--budget-s"),
        (["--budget-s", "nan"], "--budget-s"),
        (["--budget-s", "0"], "--budget-s"),
        (["--iterations", "0"], "--iterations"),
        (["--budget-m", "0"], "--budget-m"),
        (["--min-recall-q", "2"], "--min-recall-q"),
        (["--algo", "ebtts"], "--memory"),
        (["--algo", "ebtts", "--memory", "/nonexistent/m.json"], "no such experience file"),
    ],
)
def test_plan_rejects_bad_input_in_one_line(cli, args, needle):
    _one_line_error(cli("onboard", "plan", "--scenario", "one-box", *args), needle)


def test_plan_names_the_known_scenarios_for_a_misspelt_one(cli):
    _one_line_error(cli("onboard", "plan", "--scenario", "onebox"), "onebox", "one-box")


def test_plan_finds_the_shipped_models_from_any_folder_and_creates_output_folders(
    tmp_path, python_argv, run_process
):
    # A real process started in another folder: in process, paths resolved when the
    # package was imported (in the repository) would hide the bug this looks for.
    out = tmp_path / "new" / "deeper" / "plan.json"
    argv = ["plan", "--scenario", "one-box", "--iterations", "3", "--out", str(out)]
    r = run_process([*python_argv, "-m", "onboard", *argv], cwd=tmp_path, timeout_s=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["scenario"] == "one-box"


def test_remember_adds_to_its_file_and_never_replaces_it_by_the_recalled_memory(cli, tmp_path):
    recalled, kept = tmp_path / "recalled.json", tmp_path / "kept.json"
    once = ["--iterations", "15", "--remember", str(recalled)]
    r = cli("onboard", "plan", "--scenario", "one-box", *once)
    assert r.returncode == 0, r.stderr
    seed = json.loads((REPO / "models" / "experience.json").read_text())
    seed["memories"] = [m for m in seed["memories"] if not m["memory_id"].startswith("ball")]
    kept.write_text(json.dumps(seed))
    r = cli(
        "onboard", "plan", "--scenario", "ball", "--algo", "ebtts", "--iterations", "15",
        "--memory", str(recalled), "--remember", str(kept), "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    ids = [m["memory_id"] for m in json.loads(kept.read_text())["memories"]]
    assert ids[: len(seed["memories"])] == [m["memory_id"] for m in seed["memories"]]
    assert ids[len(seed["memories"]) :] == doc["remembered"] == ["ball#0"]
    assert doc["root_recall"]["memory_id"] == "one-box#0"


def _plan_file(tmp_path: Path, **change) -> Path:
    from sim_hw.scenarios import scenario

    push = {"object_index": 0, "object_id": "box-plank", "direction": 0, "offset": -0.3}
    plan = {
        "format_version": 2,
        "scenario": "one-box",
        "scene_sha256": scenario("one-box").fingerprint(),
        "actions": [{**push, "duration_s": 2.0}],
    }
    plan.update(change)
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(plan))
    return p


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"actions": None}, "not a plan"),
        ({"format_version": 7}, "format version"),
        ({"scenario": None}, "names no scenario"),
        ({"scenario": "ball"}, "for scenario 'ball'"),
        (
            {"actions": [{"object_index": 0, "direction": 0, "offset": 0, "duration_s": -5}]},
            "duration",
        ),
        (
            {"actions": [{"object_index": 0, "direction": 9, "offset": 0, "duration_s": 1}]},
            "does not fit",
        ),
    ],
)
def test_execute_rejects_what_is_not_a_plan_for_the_scene(cli, tmp_path, change, needle):
    p = _plan_file(tmp_path, **change)
    r = cli("sim-hw", "execute", "--scenario", "one-box", "--plan", str(p))
    _one_line_error(r, str(p), needle)


def test_execute_rejects_a_json_list_and_a_missing_file(cli, tmp_path):
    p = tmp_path / "list.json"
    p.write_text("[]")
    for path in (p, tmp_path / "missing.json"):
        r = cli("sim-hw", "execute", "--scenario", "one-box", "--plan", str(path))
        _one_line_error(r, str(path))
