"""Scene files as a user gives them: every one either plans as written or is refused
with one line naming the file, by the one reader every command uses
(``onboard.obstruction.plan.read_scene`` → ``ObstructionScene.from_dict``).

The files are the shipped suite's, edited; the commands run in process (``cli``) with a
one-iteration budget, so a refused file costs no planning."""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.errors import ConfigError
from onboard.obstruction.plan import read_scene, scene_from_document
from onboard.obstruction.world import ObstructionScene

REPO = Path(__file__).resolve().parents[1]
SUITE = REPO / "models" / "scenarios"


def _scene_doc(name: str = "one-box") -> dict[str, Any]:
    return json.loads((SUITE / f"{name}.json").read_text())["scene"]


def _write(tmp_path: Path, doc: Any, name: str = "scene.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def _one_line_error(r, path: Path, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, r.stderr
    assert f"error: {path}: " in lines[0], lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0].split("error: ", 1)[1]


def _plan(cli, path: Path, *extra: str):
    return cli("onboard", "plan", "--scenario", str(path), "--iterations", "1", *extra)


def _set(doc: dict[str, Any], where: str, value: Any) -> dict[str, Any]:
    """``doc`` with the value at a dotted path (``objects.0.position_m.0``) replaced."""
    out = copy.deepcopy(doc)
    *parents, last = where.split(".")
    node: Any = out
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    if isinstance(node, list):
        node[int(last)] = value
    elif value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return out


_DELETE = object()
_NAN, _INF = float("nan"), float("inf")


def _box_of_size(doc: dict[str, Any], half_m: tuple[float, float, float]) -> dict[str, Any]:
    """``doc`` with its first object (a box) resized, its volume and mass kept consistent."""
    out = copy.deepcopy(doc)
    spec = out["objects"][0]["spec"]
    volume = 8.0 * half_m[0] * half_m[1] * half_m[2]
    spec.update(
        half_extents_m=list(half_m),
        bbox_half_extents_m=list(half_m),
        volume_m3=volume,
        hull_volume_m3=volume,
        mass_kg=volume * spec["density_kg_m3"],
    )
    out["objects"][0]["position_m"][2] = half_m[2]
    return out


# --------------------------------------------------------------------------- refused


@pytest.mark.parametrize(
    ("where", "value", "needle"),
    [
        ("objects.0.position_m.0", _NAN, "position_m"),
        ("objects.0.position_m.1", _INF, "position_m"),
        ("objects.0.position_m.0", 1e308, "position_m"),
        ("objects.0.position_m.2", 5.0, "lowest point"),
        ("objects.0.spec.mass_kg", 1e308, "mass_kg"),
        ("objects.0.orientation_xyzw", [0, 0, 0, 0], "not a unit quaternion"),
        ("objects.0.orientation_xyzw", [0, 0, 0, 2], "not a unit quaternion"),
        ("objects.0.position_m", _DELETE, "missing 'position_m'"),
        ("robots", [], "robots"),
        ("robots", _DELETE, "missing 'robots'"),
        ("robots.0", [-0.5, 0.0, _NAN], "robots[0]"),
        ("robots.0", [5.0, 0.0, 0.0], "not inside the arena bounds"),
        ("robots.0", [0.5, 0.0, 0.0], "not in the start region"),
        ("arena.start", [-0.6, 0.6, -0.15, 0.15], "overlap"),
        ("arena.goal", [0.45, 0.9, -0.15, 0.15], "not inside the bounds"),
        ("arena.bounds", [0.6, -0.6, -0.2, 0.2], "empty"),
        ("arena.resolution_m", 1e-300, "resolution_m"),
        ("arena.resolution_m", 5e-324, "resolution_m"),  # its square is 0
        ("arena.walls.0", [[-0.6, 0.15], [0.6, 0.15], [0.0, 0.16], [0.6, 0.2], [-0.6, 0.2]],
         "not a convex polygon"),
        ("objects.0.spec.density_kg_m3", 1e308, "mass_kg"),
        ("objects.0.spec.volume_m3", 1e-300, "volume_m3"),
        ("objects.0.spec.lateral_friction", "0.5", "lateral_friction"),
        ("objects.0.spec.bbox_center_m", [0.01, 0, 0], "bbox_center_m"),
        ("objects.0.spec.radius_m", 0.1, "radius_m"),
        ("objects.0.extra", 1, "unknown keys"),
        ("name", "", "name"),
        ("name", "two\nlines", "printable"),
        ("objects.0.spec.object_id", "two\nlines", "control characters"),
    ],
)  # fmt: skip
def test_plan_refuses_a_bad_scene_field_in_one_line_naming_the_file(
    cli, tmp_path, where, value, needle
):
    path = _write(tmp_path, _set(_scene_doc(), where, value))
    _one_line_error(_plan(cli, path), path, needle)


def test_a_scene_that_is_not_a_json_object_or_not_text_is_refused_naming_the_file(cli, tmp_path):
    for name, raw in (
        ("list.json", b"[1, 2]"),
        ("number.json", b"3"),
        ("bytes.json", b'{"name": "\xff\xfe"}'),
        ("deep.json", b"[" * 100_000),
    ):
        path = tmp_path / name
        path.write_bytes(raw)
        _one_line_error(_plan(cli, path), path)
    folder = tmp_path / "folder.json"
    folder.mkdir()
    _one_line_error(_plan(cli, folder), folder, "folder")
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)  # reading it would wait for a writer for ever
    _one_line_error(_plan(cli, fifo), fifo, "not a regular file")


def test_a_mesh_object_whose_obj_is_garbage_is_refused_before_planning(cli, tmp_path):
    doc = _scene_doc("box-and-mug")
    for name, text, needle in (
        ("nofaces.obj", "hello\n", "no faces"),
        ("flat.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "flat"),
    ):
        obj = tmp_path / name
        obj.write_text(text)
        path = _write(tmp_path, _set(doc, "objects.1.spec.mesh_path", str(obj)), f"{name}.json")
        _one_line_error(_plan(cli, path), path, str(obj), needle)


def test_a_mesh_pybullet_refuses_is_one_error_in_its_words_and_stdout_stays_clean(cli, tmp_path):
    # The mug itself, under a name PyBullet will not load: it passes our OBJ reader and
    # the spec's checksum and box, and fails only when PyBullet builds the shape, which
    # prints its complaint on the process' stdout (file descriptor 1) from C.
    doc = _scene_doc("box-and-mug")
    mug = tmp_path / "mug.mesh"
    mug.write_bytes(Path(doc["objects"][1]["spec"]["mesh_path"]).read_bytes())
    path = _write(tmp_path, _set(doc, "objects.1.spec.mesh_path", str(mug)))
    r = _plan(cli, path, "--json")
    _one_line_error(r, mug, "invalid mesh filename extension")
    assert r.stdout == ""


def test_a_mesh_file_other_than_the_one_the_spec_was_made_from_is_refused(cli, tmp_path):
    # A valid OBJ, but not the mug: its sha256 and its bounding box give it away.
    doc = _scene_doc("box-and-mug")
    cube = tmp_path / "cube.obj"
    cube.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
        "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n"
    )
    path = _write(tmp_path, _set(doc, "objects.1.spec.mesh_path", str(cube)))
    _one_line_error(_plan(cli, path), path, "mesh_sha256")
    path = _write(tmp_path, _set(_set(doc, "objects.1.spec.mesh_path", str(cube)),
                                 "objects.1.spec.mesh_sha256", None))  # fmt: skip
    _one_line_error(_plan(cli, path), path, "bbox_half_extents_m", "is not the mesh's")


def test_an_object_too_large_is_refused_by_one_rule_with_or_without_remember(cli, tmp_path):
    path = _write(tmp_path, _box_of_size(_scene_doc(), (0.03, 5.0, 0.02)))
    plain = _one_line_error(_plan(cli, path), path, "too large")
    remember = tmp_path / "memory.json"
    assert _one_line_error(_plan(cli, path, "--remember", str(remember)), path) == plain
    assert not remember.exists()


def test_an_object_outside_the_arena_is_refused(cli, tmp_path):
    path = _write(tmp_path, _set(_scene_doc(), "objects.0.position_m.0", 3.0))
    _one_line_error(_plan(cli, path), path, "not inside the arena bounds")


def test_objects_robots_and_walls_that_start_inside_each_other_are_refused(cli, tmp_path):
    two = _scene_doc("two-boxes")
    for k, (where, value, needle) in enumerate(
        (
            ("objects.1.position_m", [-0.14, 0.02, 0.02], "inside objects[1] (box-plank-2)"),
            ("objects.0.position_m", [-0.14, 0.05, 0.02], "inside arena.walls[0]"),
            ("robots.1", [-0.5, -0.05, 0.0], "robots[0]: it starts 30.0 mm inside robots[1]"),
        )
    ):
        path = _write(tmp_path, _set(two, where, value), f"overlap-{k}.json")
        _one_line_error(_plan(cli, path), path, needle)


def test_objects_of_a_scene_have_distinct_ids(cli, tmp_path):
    doc = _set(_scene_doc("two-boxes"), "objects.1.spec.object_id", "box-plank-1")
    path = _write(tmp_path, doc)
    _one_line_error(_plan(cli, path), path, "'box-plank-1' is also object 0's")


def test_masses_beyond_the_documented_limits_are_refused(cli, tmp_path):
    for k, density in enumerate((1e7, 1e-3)):  # 0.1152 kg box at 200 → 5.8 t and 0.6 g
        doc = _set(_scene_doc(), "objects.0.spec.density_kg_m3", density)
        doc = _set(doc, "objects.0.spec.mass_kg", doc["objects"][0]["spec"]["volume_m3"] * density)
        path = _write(tmp_path, doc, f"mass-{k}.json")
        _one_line_error(_plan(cli, path), path, "mass_kg", "is outside")


@pytest.mark.parametrize(
    "change",
    [
        {"robots": []},
        {"objects": [{"spec": {}, "position_m": [0, 0, 0], "orientation_xyzw": [0, 0, 0, 1]}]},
        {"arena": {"bounds": [0, 1, 0, 1]}},
    ],
)
def test_execute_refuses_a_bad_scene_with_the_line_onboard_plan_prints(cli, tmp_path, change):
    path = _write(tmp_path, {**_scene_doc(), **change})
    plan = tmp_path / "plan.json"
    plan.write_text("{}")
    planned = _one_line_error(_plan(cli, path), path)
    executed = cli("sim-hw", "execute", "--scenario", str(path), "--plan", str(plan))
    assert _one_line_error(executed, path) == planned


# --------------------------------------------------------------------------- accepted


def test_every_exported_scenario_reads_back_as_the_suite(cli, tmp_path):
    from sim_hw.scenarios import scenario, scenario_names

    r = cli("sim-hw", "scenarios", "--export", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    for name in scenario_names():
        scene = read_scene(tmp_path / f"{name}.json")
        assert scene == scenario(name)
        assert scene.fingerprint() == scenario(name).fingerprint()


def test_a_near_unit_quaternion_is_normalised_and_reading_is_idempotent(tmp_path):
    h = math.sqrt(0.5)
    doc = _set(_scene_doc(), "objects.0.orientation_xyzw", [0, 0, round(h, 4), round(h, 4)])
    scene = read_scene(_write(tmp_path, doc))
    q = scene.objects[0].orientation_xyzw
    assert math.isclose(math.hypot(*q), 1.0, rel_tol=1e-12)
    again = ObstructionScene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert again == scene and again.fingerprint() == scene.fingerprint()


def test_the_fingerprint_ignores_where_mesh_files_lie_and_nothing_else():
    doc = _scene_doc("box-and-mug")
    scene = scene_from_document(doc, source="s")
    moved = _set(doc, "objects.1.spec.mesh_path", "/elsewhere/pybullet_data/objects/mug_col.obj")
    assert scene_from_document(moved, source="s").fingerprint() == scene.fingerprint()
    nudged = _set(doc, "objects.0.position_m.0", doc["objects"][0]["position_m"][0] + 1e-4)
    assert scene_from_document(nudged, source="s").fingerprint() != scene.fingerprint()


# --------------------------------------------------------------------------- totality

_JSON_LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_JSON = st.recursive(
    _JSON_LEAVES,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)
_DOCS = {name: _scene_doc(name) for name in ("one-box", "box-and-mug", "three-objects")}


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def _mutated_scene_documents(draw: st.DrawFn) -> Any:
    doc = copy.deepcopy(_DOCS[draw(st.sampled_from(sorted(_DOCS)))])
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        where = draw(st.sampled_from(paths))
        if not where:
            doc = draw(_JSON)
            continue
        node = doc
        for key in where[:-1]:
            node = node[key]
        if draw(st.booleans()) and isinstance(node, dict):
            del node[where[-1]]
        else:
            node[where[-1]] = draw(_JSON)
    return doc


@settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(_mutated_scene_documents())
def test_any_json_value_is_a_scene_or_a_config_error_naming_its_source(doc):
    try:
        scene = scene_from_document(doc, source="edited.json")
    except ConfigError as exc:
        assert exc.subject == "edited.json"
        assert "\n" not in str(exc)
        return
    assert scene.robots and all(math.isfinite(v) for o in scene.objects for v in o.position_m)
    assert ObstructionScene.from_dict(scene.to_dict()) == scene


def test_bench_obstruction_reads_its_scenarios_folder_with_the_same_reader(cli, tmp_path):
    path = _write(tmp_path, {**_scene_doc(), "robots": []}, "bad.json")
    r = cli("onboard", "bench", "obstruction", "--scenarios", str(tmp_path), "--names", "bad")
    _one_line_error(r, path, "robots")
