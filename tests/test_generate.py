"""Generated scene families (sim_hw.families): what every scene and twin of a family is.

One family of four scenes (one per class) is generated once for the module; each test
reads its files back as a benchmark would, through the scene reader.
"""

from __future__ import annotations

import fcntl
import json
import math
from pathlib import Path

import numpy as np
import pytest

from onboard.geometry import quat_multiply, yaw_from_quat
from onboard.objects import catalogue
from onboard.obstruction.imagination import Imagination
from onboard.obstruction.plan import plan_actions, read_scene
from onboard.obstruction.world import ObstructionScene
from onboard.paths import models_dir
from onboard.recall.model import load_model
from sim_hw.families import (
    CLASSES,
    FAMILY_FILE,
    FOOTPRINT_TOL_M,
    FOOTPRINT_TOL_REL,
    LIGHT_MAX_KG,
    NEIGHBOURS,
    PERTURB_MOVE_M,
    PERTURB_SIZE_REL,
    PERTURB_TURN_DEG,
    generate_family,
)
from sim_hw.scenarios import initial_utility, layout_problems

SEED = 11
N = len(CLASSES)  # one scene of each class


@pytest.fixture(scope="module")
def family(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> tuple[Path, dict]:
    """The family, generated once per test run: pytest-xdist's workers share the base
    temporary folder's parent, and the first to take the lock writes the family there."""
    shared = tmp_path_factory.getbasetemp()
    if worker_id != "master":
        shared = shared.parent
    out = shared / f"generated-family-{SEED}"
    with open(shared / f"generated-family-{SEED}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / FAMILY_FILE).exists():
            generate_family(N, SEED, out)
    return out, json.loads((out / FAMILY_FILE).read_text())


def _scenes(family: tuple[Path, dict], kind: str) -> list[tuple[dict, ObstructionScene]]:
    out, index = family
    files = [(e, e["file"] if kind == "base" else e[kind]["file"]) for e in index["scenes"]]
    return [(e, read_scene(out / f)) for e, f in files]


def _inverse(q):
    return (-q[0], -q[1], -q[2], q[3])


def _min_area_extents(poly: np.ndarray) -> tuple[float, float]:
    """(long, short) sides of a convex polygon's least-area bounding rectangle."""
    best = None
    for ex, ey in np.roll(poly, -1, axis=0) - poly:
        a = -math.atan2(ey, ex)
        r = poly @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        w, h = float(np.ptp(r[:, 0])), float(np.ptp(r[:, 1]))
        if best is None or w * h < best[0] * best[1]:
            best = (w, h)
    assert best is not None
    return max(best), min(best)


def test_a_family_holds_each_class_and_an_index_naming_every_scene_its_class_twins_and_seed(
    family,
):
    out, index = family
    assert index["seed"] == SEED and index["count"] == N
    assert [e["class"] for e in index["scenes"]] == list(CLASSES)
    names = set()
    for i, e in enumerate(index["scenes"]):
        assert e["seed"] == [SEED, i]
        for f in (e["file"], e["perturbed"]["file"], e["lookalike"]["file"]):
            assert (out / f).is_file()
            names.add(f)
        assert e["perturbed"]["name"] == f"{e['name']}-perturbed"
        assert e["lookalike"]["name"] == f"{e['name']}-lookalike"
        doc = json.loads((out / e["lookalike"]["file"]).read_text())
        assert doc["mirrors"] == e["name"] and doc["twin"] == "lookalike"
        assert doc["class"] == e["class"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*names, FAMILY_FILE])


@pytest.mark.parametrize("kind", ["base", "perturbed", "lookalike"])
def test_every_scene_reads_back_starts_blocked_and_keeps_its_bodies_apart(family, kind):
    out, _ = family
    for entry, scene in _scenes(family, kind):
        # The file holds the scene as the reader reads it: nothing changes on reading.
        doc = json.loads((out / f"{scene.name}.json").read_text())
        assert scene.to_dict() == doc["scene"]
        score = initial_utility(scene, with_path=False).score
        assert score < 1.0, scene.name
        want = entry["initial_score"] if kind == "base" else entry[kind]["initial_score"]
        assert score == pytest.approx(want)
        assert layout_problems(scene) == [], scene.name
        assert scene.robots and len({o.spec.object_id for o in scene.objects}) == len(scene.objects)


@pytest.mark.parametrize("kind", ["base", "perturbed", "lookalike"])
def test_every_scene_is_cleared_by_its_witness_replayed_in_a_fresh_imagination(family, kind):
    out, _ = family
    for _, scene in _scenes(family, kind):
        doc = json.loads((out / f"{scene.name}.json").read_text())
        actions = plan_actions(scene, {"actions": doc["witness"]}, source=scene.name)
        assert actions
        pushed = {a.object_index for a in actions}
        assert all(scene.objects[i].spec.mass_kg <= LIGHT_MAX_KG for i in pushed)
        with Imagination(scene) as im:
            state = im.initial_state()
            for a in actions:
                step = im.push(state, a)
                assert step.reached, (scene.name, a.name)
                state = step.state
            assert im.utility(state).score >= 1.0, scene.name


def test_the_perturbed_twin_moves_turns_and_resizes_every_object_within_its_bounds(family):
    for (_, base), (entry, twin) in zip(
        _scenes(family, "base"), _scenes(family, "perturbed"), strict=True
    ):
        assert len(base.objects) == len(twin.objects)
        for a, b in zip(base.objects, twin.objects, strict=True):
            assert a.spec.object_id == b.spec.object_id and a.spec.kind == b.spec.kind
            moved = math.hypot(b.position_m[0] - a.position_m[0], b.position_m[1] - a.position_m[1])
            assert moved <= PERTURB_MOVE_M + 1e-12
            # The turn is about the vertical only: the object still lies as it did.
            turn = quat_multiply(b.orientation_xyzw, _inverse(a.orientation_xyzw))
            assert abs(turn[0]) < 1e-9 and abs(turn[1]) < 1e-9
            assert abs(math.degrees(yaw_from_quat(turn))) <= PERTURB_TURN_DEG + 1e-9
            ratios = np.divide(b.spec.bbox_half_extents_m, a.spec.bbox_half_extents_m)
            assert np.all(np.abs(ratios - 1.0) <= PERTURB_SIZE_REL + 1e-9)
            assert a.spec.digest() != b.spec.digest()
        p = entry["perturbed"]
        assert p["moved_m_max"] <= PERTURB_MOVE_M and p["turned_deg_max"] <= PERTURB_TURN_DEG + 1e-9


def test_the_lookalike_twin_replaces_every_object_by_an_rrv_neighbour_of_the_same_footprint(
    family,
):
    model = load_model(models_dir())
    ids = list(model.object_ids)
    made = {
        s.object_id: s
        for d in model.meta["datasets"]
        for s in catalogue(d["set"], d["objects"], d["seed"])
    }
    for (_, base), (entry, twin) in zip(
        _scenes(family, "base"), _scenes(family, "lookalike"), strict=True
    ):
        assert len(base.objects) == len(twin.objects)
        assert len({o.spec.object_id for o in twin.objects}) == len(twin.objects)
        for a, b, said in zip(
            base.objects, twin.objects, entry["lookalike"]["replaced"], strict=True
        ):
            assert b.spec.object_id != a.spec.object_id
            assert said == {**said, "object_id": a.spec.object_id, "by": b.spec.object_id}
            # A catalogue object as the catalogue makes it, not rescaled.
            assert b.spec.digest() == made[b.spec.object_id].digest()
            # Among a's NEIGHBOURS nearest in the memory's RRV space (exact search here).
            d = np.linalg.norm(model.rrvs - model.rrvs[ids.index(a.spec.object_id)], axis=1)
            d[ids.index(a.spec.object_id)] = np.inf
            nearest = [ids[j] for j in np.lexsort((np.arange(len(ids)), d))[:NEIGHBOURS]]
            assert b.spec.object_id in nearest
            assert nearest.index(b.spec.object_id) + 1 == said["rrv_rank"]
            # The same role and the same footprint, within the tolerance, in the same place.
            assert (a.spec.mass_kg <= LIGHT_MAX_KG) == (b.spec.mass_kg <= LIGHT_MAX_KG)
            fa, fb = a.footprint(), b.footprint()
            for x, y in zip(_min_area_extents(fa), _min_area_extents(fb), strict=True):
                assert abs(x - y) <= max(FOOTPRINT_TOL_M, FOOTPRINT_TOL_REL * x) + 2e-3
            centre = (fa.min(axis=0) + fa.max(axis=0)) / 2 - (fb.min(axis=0) + fb.max(axis=0)) / 2
            assert np.abs(centre).max() < 1e-4  # footprints quantise the tilt to 1e-3
