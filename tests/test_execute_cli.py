"""``sim-hw execute`` with the plan files a user can give: a plan runs only in the scene
it was made for (its name, its fingerprint, each action's object), anything else is one
line naming the plan; the exit status says whether the way is clear; pushes are printed
in words. Plans are read by the one reader, ``onboard.obstruction.plan.read_plan``.

Most plans here have no push (executing one only settles the world, about 0.1 s)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.errors import ConfigError
from onboard.obstruction.plan import PLAN_FORMAT_VERSION, plan_from_document
from onboard.obstruction.world import ObstructionScene
from sim_hw.scenarios import scenario

REPO = Path(__file__).resolve().parents[1]
ONE_BOX = scenario("one-box")
PUSH = {"object_index": 0, "object_id": "box-plank", "direction": 0, "offset": -0.3}


def _plan_doc(scene: ObstructionScene = ONE_BOX, actions: list | None = None) -> dict[str, Any]:
    return {
        "format_version": PLAN_FORMAT_VERSION,
        "scenario": scene.name,
        "scene_sha256": scene.fingerprint(),
        "actions": [] if actions is None else actions,
    }


def _write(tmp_path: Path, doc: Any, name: str = "plan.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def _execute(cli, scene: str | Path, plan: Path, *extra: str):
    return cli("sim-hw", "execute", "--scenario", str(scene), "--plan", str(plan), *extra)


def _one_line_error(r, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _open_scene_file(tmp_path: Path) -> Path:
    """one-box without its box: the way is clear from the start."""
    doc = ONE_BOX.to_dict()
    doc["objects"] = []
    return _write(tmp_path, doc, "open.json")


# --------------------------------------------------------------------------- not a plan


def test_an_experience_memory_given_as_a_plan_is_not_a_plan(cli):
    memory = REPO / "models" / "experience.json"
    line = _one_line_error(_execute(cli, "one-box", memory), str(memory), "not a plan")
    assert "version None" not in line


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ({"scenario": "one-box", "actions": []}, "not a plan (it has no format_version)"),
        ({**_plan_doc(), "format_version": True}, "format version True"),
        ({**_plan_doc(), "scene_sha256": None}, "no scene_sha256"),
        ({**_plan_doc(), "predicted_utility": "high"}, "predicted_utility"),
        (_plan_doc(actions=[{**PUSH, "duration_s": "2"}]), "duration_s '2'"),
        (_plan_doc(actions=[{**PUSH, "offset": 10**400, "duration_s": 2}]), "offset"),
        (_plan_doc(actions=[{**PUSH, "object_id": None, "duration_s": 2}]), "object_id"),
        (_plan_doc(actions=[{**PUSH, "duration_s": 2, "name": "o0:d1:x+0.0:t2"}]), "name"),
        ([1, 2], "not a plan"),
    ],
)
def test_execute_refuses_a_document_that_is_not_a_valid_plan(cli, tmp_path, doc, needle):
    plan = _write(tmp_path, doc)
    _one_line_error(_execute(cli, "one-box", plan), str(plan), needle)


def test_a_plan_file_that_is_not_text_or_a_folder_is_refused_naming_it(cli, tmp_path):
    raw = tmp_path / "bytes.json"
    raw.write_bytes(b"\xff\xfe{}")
    _one_line_error(_execute(cli, "one-box", raw), str(raw), "UTF-8")
    folder = tmp_path / "folder.json"
    folder.mkdir()
    _one_line_error(_execute(cli, "one-box", folder), str(folder), "folder")


# --------------------------------------------------------------------------- not for this scene


def test_a_plan_whose_object_id_is_not_the_scenes_object_at_its_index_is_refused(cli, tmp_path):
    two = scenario("two-boxes")
    act = {**PUSH, "object_id": "box-plank-2", "duration_s": 2.0}  # index 0 is box-plank-1
    plan = _write(tmp_path, _plan_doc(two, [act]))
    _one_line_error(
        _execute(cli, "two-boxes", plan), str(plan), "'box-plank-2'", "object 0", "'box-plank-1'"
    )


def test_a_plan_for_an_edited_scene_of_the_same_name_is_refused_naming_both(cli, tmp_path):
    plan = _write(tmp_path, _plan_doc())
    doc = ONE_BOX.to_dict()
    doc["objects"][0]["position_m"][0] += 0.05
    edited = _write(tmp_path, doc, "one-box-moved.json")
    _one_line_error(_execute(cli, edited, plan), str(plan), str(edited), "scene_sha256")


def test_a_version_1_plan_is_read_with_the_scene_it_holds_and_refused_without(cli, tmp_path):
    old = {"format_version": 1, "scenario": "one-box", "actions": [], "scene": ONE_BOX.to_dict()}
    r = _execute(cli, "one-box", _write(tmp_path, old, "v1.json"))
    assert r.returncode in (0, 1), r.stderr
    del old["scene"]
    bare = _write(tmp_path, old, "v1-bare.json")
    _one_line_error(_execute(cli, "one-box", bare), str(bare), "version-1", "plan again")


# --------------------------------------------------------------------------- outcome


def test_the_exit_status_says_whether_the_way_is_clear(cli, tmp_path):
    plan = _write(tmp_path, _plan_doc())
    blocked = _execute(cli, "one-box", plan, "--json")
    assert blocked.returncode == 1, blocked.stderr
    assert json.loads(blocked.stdout)["passable"] is False
    assert "still blocked" in _execute(cli, "one-box", plan).stdout
    scene_file = _open_scene_file(tmp_path)
    open_scene = ObstructionScene.from_dict(json.loads(scene_file.read_text()))
    clear = _execute(cli, scene_file, _write(tmp_path, _plan_doc(open_scene), "open-plan.json"))
    assert clear.returncode == 0, clear.stderr
    assert "passable" in clear.stdout


def test_execute_help_documents_the_exit_status(cli):
    r = cli("sim-hw", "execute", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "0 the way is clear" in text and "1 still blocked" in text and "2 bad input" in text


def test_execute_prints_each_push_as_onboard_plan_does(cli, tmp_path):
    plan = _write(tmp_path, _plan_doc(actions=[{**PUSH, "duration_s": 2.0}]))
    r = _execute(cli, "one-box", plan)
    assert r.returncode in (0, 1), r.stderr
    push_lines = [ln for ln in r.stdout.splitlines() if ln.startswith("  ")]
    assert len(push_lines) == 1
    assert push_lines[0].startswith("  push box-plank towards +x at -0.3 of its face for 2 s: ")
    assert "o0:d0" not in r.stdout


def test_a_plan_written_by_onboard_plan_runs_in_its_scene_by_name_and_by_file(cli, tmp_path):
    out = tmp_path / "plan.json"
    r = cli("onboard", "plan", "--scenario", "one-box", "--iterations", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["format_version"] == PLAN_FORMAT_VERSION
    assert doc["scene_sha256"] == ONE_BOX.fingerprint()
    for scene in ("one-box", REPO / "models" / "scenarios" / "one-box.json"):
        r = _execute(cli, scene, out)
        assert r.returncode in (0, 1), r.stderr


# --------------------------------------------------------------------------- totality

_JSON = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(min_value=-(10**400), max_value=10**400),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=10,
)
_VALID = _plan_doc(scenario("two-boxes"), [{**PUSH, "object_id": "box-plank-1", "duration_s": 2}])


@st.composite
def _mutated_plans(draw: st.DrawFn) -> Any:
    doc = copy.deepcopy(_VALID)
    target = draw(st.sampled_from(["", "actions", "action", *sorted(doc)]))
    if target == "":
        return draw(_JSON)
    if target == "action":
        act = doc["actions"][0]
        key = draw(st.sampled_from(sorted(act)))
        act[key] = draw(_JSON)
    elif draw(st.booleans()):
        del doc[target]
    else:
        doc[target] = draw(_JSON)
    return doc


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(_mutated_plans())
def test_any_json_value_is_a_plan_for_the_scene_or_a_config_error_naming_it(doc):
    scene = scenario("two-boxes")
    try:
        actions = plan_from_document(doc, source="p.json").actions_for(scene, scene_source="s")
    except ConfigError as exc:
        assert exc.subject == "p.json"
        assert "\n" not in str(exc)
        return
    assert all(0 <= a.object_index < len(scene.objects) for a in actions)


def test_the_benchmark_still_reads_the_outcome_of_a_plan_that_leaves_the_way_blocked(tmp_path):
    # `onboard bench obstruction` runs sim-hw execute as a process: exit status 1 (still
    # blocked) is an outcome to count, not a failure to drop.
    from onboard.bench.obstruction import _execute as bench_execute

    scene_file = _write(tmp_path, ONE_BOX.to_dict(), "one-box.json")
    achieved = bench_execute(scene_file, _plan_doc(), tmp_path)
    assert achieved is not None and achieved < 1.0
