"""Scene recall that survives real maps: keys with geometry, RRVs in aligned poses, and q
robust to twins (objects moved ≤ 1 cm, turned ≤ 5°, sizes within ±5 %) while it tells
one-box from box-offset."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from onboard.bench.scenes import (
    family_sets,
    key_as_lies,
    key_described,
    perturbed_twin,
    three_planks,
)
from onboard.geometry import quat_from_yaw, quat_multiply
from onboard.obstruction.ebtts import SceneRRVs
from onboard.obstruction.experience import DEFAULT_RECALL_Q
from onboard.obstruction.plan import load_scene
from onboard.obstruction.scene import (
    PROBE_BLEND_RAD,
    LoopClosureMatcher,
    SaccadeRecall,
    SceneIndex,
    SceneKey,
    SceneMetric,
    aligned_extent,
    describe_objects,
    match_scenes,
    object_geometry,
    probe_poses,
    rrv_as_probed,
)
from onboard.recall.model import load_model

MODELS = Path(__file__).resolve().parents[1] / "models"
MODEL = load_model(MODELS)
METRIC = SceneMetric.from_model(MODEL)
SUITE = ("one-box", "box-offset", "two-boxes", "ball", "box-and-mug", "three-objects",
         "heavy-box", "rubble", "lookalike")  # fmt: skip


def turned(placed, yaw_rad: float, dx_m: float = 0.0, dy_m: float = 0.0):
    q = quat_multiply(quat_from_yaw(yaw_rad), placed.orientation_xyzw)
    x, y, z = placed.position_m
    return replace(placed, position_m=(x + dx_m, y + dy_m, z), orientation_xyzw=q)


def fixed_rrv(object_id: str) -> np.ndarray:
    """An RRV that depends on the object's id alone (no probing): isolates geometry."""
    k = sum(ord(c) * (i + 1) for i, c in enumerate(object_id))
    return MODEL.rrvs[k % len(MODEL.rrvs)]


def key_of(scene, rrv=fixed_rrv) -> SceneKey:
    ids = [o.spec.object_id for o in scene.objects]
    return SceneKey.from_objects(
        describe_objects(ids, [rrv(i) for i in ids], scene.objects, scene.arena)
    )


# ------------------------------------------------------------------------ probe poses


@pytest.mark.parametrize(
    "scenario, index",
    [("one-box", 0), ("ball", 1), ("box-and-mug", 1), ("three-objects", 2), ("lookalike", 1)],
)
def test_an_object_turned_a_few_degrees_is_probed_in_the_same_poses(scenario, index):
    placed = load_scene(scenario).objects[index]
    poses = probe_poses(placed)
    assert sum(w for _, w in poses) == pytest.approx(1.0)
    for deg in (-5.0, -2.5, 0.7, 3.0, 5.0):
        other = probe_poses(turned(placed, math.radians(deg), 0.006, -0.004))
        assert [(p.orientation_xyzw, w) for p, w in other] == [
            (p.orientation_xyzw, w) for p, w in poses
        ], deg


def test_probe_poses_blend_two_aligned_yaws_continuously_half_way():
    plank = load_scene("one-box").objects[0]

    # A stand-in for probing that tells poses apart: the heading of each probed pose.
    def rrv_of(p):
        heading = 2.0 * math.atan2(p.orientation_xyzw[2], p.orientation_xyzw[3])
        return np.array([math.cos(2.0 * heading), math.sin(heading)])

    degrees = np.arange(20.0, 70.0, 0.25)
    values = np.array([rrv_as_probed(rrv_of, turned(plank, math.radians(d))) for d in degrees])
    for d in degrees:
        poses = probe_poses(turned(plank, math.radians(d)))
        assert sum(w for _, w in poses) == pytest.approx(1.0)
        # Two aligned yaws only within PROBE_BLEND_RAD of half-way (45°), one elsewhere.
        assert len(poses) == (4 if abs(d - 45.0) < math.degrees(PROBE_BLEND_RAD) - 1e-9 else 2)
    steps = np.linalg.norm(np.diff(values, axis=0), axis=1)
    assert steps.max() < 0.1  # no jump at 45°: the blend is continuous
    assert np.linalg.norm(values[0] - values[-1]) > 0.5  # yet 20° and 70° differ


# ------------------------------------------------------------------------- geometry


def test_room_sees_the_walls_and_the_frontier():
    one, offset = load_scene("one-box"), load_scene("box-offset")
    e1, r1 = object_geometry(one.objects[0].footprint(), one.arena)
    e2, r2 = object_geometry(offset.objects[0].footprint(), offset.arena)
    assert e1 == pytest.approx((0.03, 0.12)) and e2 == pytest.approx((0.03, 0.12))
    # 3 cm free on each side of one-box's plank; 1 cm and 5 cm beside box-offset's;
    # 42 cm from the start region's edge (x = −0.45) and to the goal region's.
    assert r1 == pytest.approx((0.03, 0.03, 0.42, 0.42))
    assert r2 == pytest.approx((0.05, 0.01, 0.42, 0.42))
    # Turned by 10°, the plank's room is that of its lowest and highest corners.
    plank = turned(one.objects[0], math.radians(10.0))
    fp = plank.footprint()
    _, r = object_geometry(fp, one.arena)
    assert r[:2] == pytest.approx((fp[:, 1].min() + 0.15, 0.15 - fp[:, 1].max()))
    # Reaching into a wall leaves no room on that side, never a negative one.
    _, r = object_geometry(turned(one.objects[0], 0.0, 0.0, 0.04).footprint(), one.arena)
    assert r[1] == 0.0 and r[0] == pytest.approx(0.07)


def test_aligned_extent_ignores_small_turns_and_follows_quarter_turns():
    plank = load_scene("one-box").objects[0]
    assert aligned_extent(plank) == pytest.approx((0.03, 0.12))
    for deg in (-5.0, 3.0, 12.0):
        assert aligned_extent(turned(plank, math.radians(deg))) == pytest.approx((0.03, 0.12))
    assert aligned_extent(turned(plank, math.radians(88.0))) == pytest.approx((0.12, 0.03))


# ---------------------------------------------------------------------------- q


def test_one_box_and_box_offset_differ_once_keys_see_the_walls():
    one, offset = load_scene("one-box"), load_scene("box-offset")
    plain = [SceneKey.from_arrays(["p"], fixed_rrv("p")[None], [s.objects[0].position_m[:2]])
             for s in (one, offset)]  # fmt: skip
    assert match_scenes(plain[0], plain[1], METRIC).q == pytest.approx(1.0)  # as it was
    q = match_scenes(key_of(one), key_of(offset), METRIC).q
    assert q < DEFAULT_RECALL_Q


def test_geometry_of_perturbed_twins_keeps_q_above_0_8():
    rng = np.random.default_rng(13)
    scenes = [load_scene(n) for n in SUITE] + [three_planks()]
    qs = []
    for k in range(40):
        base = scenes[k % len(scenes)]
        qs.append(match_scenes(key_of(perturbed_twin(base, rng)), key_of(base), METRIC).q)
    assert np.mean(np.array(qs) >= 0.8) >= 0.9, sorted(qs)[:5]


def test_unrelated_suite_scenes_stay_below_the_recall_threshold():
    keys = {n: key_of(load_scene(n)) for n in SUITE}
    qs = [match_scenes(keys[a], keys[b], METRIC).q for a in keys for b in keys
          if a != b and {a, b} != {"two-boxes", "lookalike"}]  # fmt: skip
    assert np.mean(np.array(qs) < DEFAULT_RECALL_Q) >= 0.9


def test_three_planks_twin_matches_with_probed_rrvs_and_not_as_they_lie():
    rrvs = SceneRRVs(MODEL)
    planks = three_planks()
    twin = perturbed_twin(planks, np.random.default_rng(0))
    # The scene's planks as one spec (probed once: the test's time), the twin's as drawn.
    spec = planks.objects[0].spec
    base = planks.with_objects([replace(o, spec=spec) for o in planks.objects])
    described = match_scenes(key_described(twin, rrvs), key_described(base, rrvs), METRIC).q
    as_lies = match_scenes(key_as_lies(twin, rrvs), key_as_lies(base, rrvs), METRIC).q
    assert described >= 0.8
    assert as_lies < DEFAULT_RECALL_Q  # what the issue measured: the twin is not recalled


def test_both_methods_recall_the_source_of_twins_among_keys_with_geometry():
    rng = np.random.default_rng(5)
    scenes = {n: load_scene(n) for n in SUITE if n != "lookalike"}
    index = SceneIndex.build((n, key_of(s)) for n, s in scenes.items())
    for method in (LoopClosureMatcher(metric=METRIC), SaccadeRecall(metric=METRIC)):
        for name, scene in scenes.items():
            query = key_of(perturbed_twin(scene, rng))
            r = method.recall(query, index)
            assert r is not None and r.memory_id == name
            held = index.keys[index.memory_ids.index(name)]
            assert r.q == pytest.approx(match_scenes(query, held, METRIC).q)


def test_the_appearance_bound_stays_above_q_with_geometry():
    rng = np.random.default_rng(2)
    keys = [key_of(perturbed_twin(load_scene(n), rng)) for n in SUITE]
    index = SceneIndex.build((f"m{k}", key) for k, key in enumerate(keys))
    matcher = LoopClosureMatcher(metric=METRIC)
    for n in SUITE:
        query = key_of(load_scene(n))
        bounds = matcher.appearance_bounds(query, index)
        qs = [match_scenes(query, key, METRIC).q for key in keys]
        assert (bounds >= np.array(qs) - 1e-9).all()
        exact = LoopClosureMatcher(metric=METRIC, max_verify=None).recall(query, index)
        assert exact is not None and exact.q == pytest.approx(max(qs))


def test_keys_without_geometry_are_stored_and_matched_as_before():
    rng = np.random.default_rng(7)
    objs = rng.choice(len(MODEL.object_ids), 4, replace=False)
    xy = rng.uniform(-0.15, 0.15, (4, 2))
    ids = [MODEL.object_ids[i] for i in objs]
    plain = SceneKey.from_arrays(ids, MODEL.rrvs[objs], xy)
    assert not plain.has_geometry
    assert all(set(o) == {"object_id", "rrv", "xy_m"} for o in plain.to_dict()["objects"])
    # Against a key with geometry, a key without it is matched on RRVs and positions.
    geo = SceneKey.from_arrays(ids, MODEL.rrvs[objs], xy, np.full((4, 2), 0.05), np.zeros((4, 4)))
    assert match_scenes(plain, geo, METRIC).q == pytest.approx(1.0)
    index = SceneIndex.build([("geo", geo), ("plain", plain)])
    assert LoopClosureMatcher(metric=METRIC).appearance_bounds(plain, index) == pytest.approx(1.0)


def test_geometry_round_trips_and_a_key_has_it_for_all_objects_or_none():
    key = key_of(load_scene("rubble"))
    back = SceneKey.from_dict(json.loads(json.dumps(key.to_dict())))
    assert back.has_geometry
    assert np.array_equal(back.extent_m, key.extent_m) and np.array_equal(back.room_m, key.room_m)
    assert match_scenes(back, key, METRIC).q == pytest.approx(1.0)
    assert SceneKey.from_objects(key.objects()).has_geometry
    doc = key.to_dict()
    del doc["objects"][1]["room_m"], doc["objects"][1]["extent_m"]
    with pytest.raises(ValueError, match="every stored object"):
        SceneKey.from_dict(doc)
    with pytest.raises(ValueError, match="both extent_m and room_m"):
        SceneKey.from_arrays(["a"], MODEL.rrvs[:1], [[0.0, 0.0]], extent_m=[[0.1, 0.1]])


# -------------------------------------------------------------------------- bench


def _write(folder: Path, scene, **extra) -> str:
    name = f"{scene.name}.json"
    (folder / name).write_text(json.dumps({**extra, "scene": scene.to_dict()}))
    return name


def test_family_folders_are_read_by_their_index_or_by_names(tmp_path):
    rng = np.random.default_rng(1)
    by_names = tmp_path / "named"
    by_names.mkdir()
    for n in ("one-box", "box-offset"):
        base = load_scene(n)
        _write(by_names, base)
        _write(by_names, perturbed_twin(base, rng))
    sets, how = family_sets(by_names)
    assert how.startswith("names")
    assert [(s.name, [k for k, _ in s.twins]) for s in sets] == [
        ("box-offset", ["perturbed"]),
        ("one-box", ["perturbed"]),
    ]
    indexed = tmp_path / "indexed"
    indexed.mkdir()
    base = load_scene("one-box")
    twin = replace(perturbed_twin(base, rng), name="other-name")
    entry = {"name": "one-box", "file": _write(indexed, base),
             "perturbed": {"file": _write(indexed, twin)}}  # fmt: skip
    (indexed / "family.json").write_text(json.dumps({"scenes": [entry]}))
    sets, how = family_sets(indexed)
    assert how == "family.json" and sets[0].twins[0][1].name == "other-name"


def test_bench_scenes_reports_twins_and_unrelated_scenes_of_a_family(cli, tmp_path):
    rng = np.random.default_rng(3)
    for n in ("one-box", "box-offset"):  # one plank: probed once for both scenes
        base = load_scene(n)
        _write(tmp_path, base)
        _write(tmp_path, perturbed_twin(base, rng))
    r = cli("onboard", "bench", "scenes", "--family", str(tmp_path), "--twins-only",
            "--keys", "described", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    fam = doc["family"]
    assert fam["scenes"] == 2 and fam["twins"]["perturbed"] == 2
    e = fam["keys"]["described"]
    assert e["perturbed"]["fraction_q_at_least_0.8"] == 1.0
    assert e["unrelated"]["pairs"] == 4 and e["unrelated"]["fraction_q_below_0.6"] >= 0.5
    for method in ("loop_closure", "saccade"):
        assert e["recall"][method]["perturbed_recalled_fraction"] == 1.0
    assert e["named_pairs"]["one-box ~ box-offset"] < DEFAULT_RECALL_Q
    assert "kinds" not in doc  # --twins-only


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--twins-only"], "--twins-only"),
        (["--twins", "2", "--keys", "bogus"], "--keys"),
        (["--twins", "-1"], "--twins"),
    ],
)
def test_bench_scenes_refuses_options_that_measure_nothing(cli, argv, flag):
    r = cli("onboard", "bench", "scenes", *argv)
    assert r.returncode != 0 and flag in r.stderr
