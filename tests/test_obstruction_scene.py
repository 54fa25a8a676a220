"""Scene keys (eq. 3.1), q(s, m), the two recall methods and the experience memory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import OnboardError
from onboard.obstruction.actions import action_name, parse_action_name
from onboard.obstruction.experience import (
    DEFAULT_RECALL_Q,
    DEFAULT_RETENTION_Q,
    ActionStat,
    ExperienceFileError,
    ExperienceMemory,
    Memory,
    ObstructionExperience,
    move_score,
    translate_actions,
)
from onboard.obstruction.scene import (
    LoopClosureMatcher,
    SaccadeRecall,
    SceneIndex,
    SceneKey,
    SceneMetric,
    SceneObject,
    match_scenes,
)
from onboard.planning.experience import Recall
from onboard.recall.model import load_model

MODEL = load_model(Path(__file__).resolve().parents[1] / "models")
METRIC = SceneMetric.from_model(MODEL)
IDS = MODEL.object_ids
RRVS = MODEL.rrvs
_D2 = ((RRVS[:, None, :] - RRVS[None, :, :]) ** 2).sum(-1)
np.fill_diagonal(_D2, np.inf)
LOOKALIKE = np.argmin(_D2, axis=1)


def scene(objs, xy) -> SceneKey:
    objs = list(objs)
    return SceneKey.from_arrays([IDS[i] for i in objs], RRVS[objs], np.asarray(xy, dtype=float))


def random_scene(rng: np.random.Generator, n: int | None = None) -> tuple[list[int], np.ndarray]:
    n = int(rng.integers(2, 7)) if n is None else n
    objs = [int(i) for i in rng.choice(len(IDS), n, replace=False)]
    xy: list[np.ndarray] = []
    while len(xy) < n:
        p = rng.uniform(-0.15, 0.15, 2)
        if all(np.hypot(*(p - t)) >= 0.06 for t in xy):
            xy.append(p)
    return objs, np.array(xy)


def jittered(rng, objs, xy, *, permute=True):
    angle = rng.uniform(0, 2 * np.pi, len(objs))
    step = rng.uniform(0.01, 0.02, len(objs))
    xy = xy + np.stack([np.cos(angle), np.sin(angle)], axis=1) * step[:, None]
    order = rng.permutation(len(objs)) if permute else np.arange(len(objs))
    return [objs[i] for i in order], xy[order]


def q(a: SceneKey, b: SceneKey) -> float:
    return match_scenes(a, b, METRIC).q


# ----------------------------------------------------------------------- action names


@given(
    i=st.integers(0, 40),
    k=st.integers(0, 3),
    tenths=st.integers(-9, 9),
    duration=st.sampled_from([0.5, 1.0, 2.0, 2.5, 3.0, 10.0]),
)
def test_action_name_and_parse_round_trip(i, k, tenths, duration):
    name = action_name(i, k, tenths / 10, duration)
    assert parse_action_name(name) == (i, k, tenths / 10, duration)
    assert action_name(*parse_action_name(name)) == name


def test_action_name_format_is_the_domain_convention():
    assert action_name(1, 1, 0.0, 2) == "o1:d1:x+0.0:t2"
    assert action_name(0, 3, -0.4, 1.5) == "o0:d3:x-0.4:t1.5"
    assert action_name(2, 0, -0.0, 2.0) == "o2:d0:x+0.0:t2"  # one name per action


@pytest.mark.parametrize("bad", ["o1:d4:x+0.0:t2", "o1:d1:x0.0:t2", "x:d1", "o1:d1:x+0.0:t0"])
def test_malformed_action_names_are_rejected(bad):
    with pytest.raises(ValueError):
        parse_action_name(bad)


# ------------------------------------------------------------------------------ keys


def test_scene_key_holds_the_ordered_pairs_of_eq_3_1():
    key = SceneKey.from_objects(
        [SceneObject(IDS[i], RRVS[i], (0.1 * i, -0.05 * i)) for i in (3, 7, 11)]
    )
    assert key.pair_index.shape == (6, 2)
    for (a, b), off in zip(key.pair_index, key.pair_offset_m, strict=True):
        assert a != b
        np.testing.assert_allclose(off, key.xy_m[a] - key.xy_m[b])
    assert {tuple(p) for p in key.pair_index} == {
        (a, b) for a in range(3) for b in range(3) if a != b
    }
    single = SceneKey.from_objects([SceneObject(IDS[0], RRVS[0], (0.0, 0.0))])
    assert single.pair_index.shape == (0, 2) and single.n_objects == 1


# -------------------------------------------------------------------------------- q


def test_q_of_a_scene_against_itself_is_one():
    rng = np.random.default_rng(1)
    for n in (1, 2, 4, 6):
        key = scene(*random_scene(rng, n))
        m = match_scenes(key, key, METRIC)
        assert m.q == pytest.approx(1.0, abs=1e-12)
        assert m.correspondence == {j: j for j in range(n)}


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shift=st.tuples(st.floats(-2, 2), st.floats(-2, 2)))
def test_q_is_invariant_to_object_order_and_common_translation(seed, shift):
    rng = np.random.default_rng(seed)
    objs, xy = random_scene(rng)
    memory = scene(*random_scene(rng) if rng.random() < 0.5 else jittered(rng, objs, xy))
    query = scene(objs, xy)
    order = rng.permutation(len(objs))
    moved = scene([objs[i] for i in order], xy[order] + np.array(shift))
    base = match_scenes(query, memory, METRIC)
    other = match_scenes(moved, memory, METRIC)
    assert other.q == pytest.approx(base.q, abs=1e-9)
    # The same memory objects are matched, to the same (renumbered) query objects.
    assert {j: int(order[i]) for j, i in other.correspondence.items()} == base.correspondence


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_q_is_in_the_unit_interval(seed):
    rng = np.random.default_rng(seed)
    a, b = scene(*random_scene(rng)), scene(*random_scene(rng))
    assert 0.0 <= q(a, b) <= 1.0
    assert 0.0 <= q(a, scene(*jittered(rng, *random_scene(rng)))) <= 1.0


def test_an_uninvolved_extra_object_lowers_q_less_than_a_different_scene():
    rng = np.random.default_rng(2)
    for _ in range(20):
        objs, xy = random_scene(rng)
        memory = scene(objs, xy)
        extra = [i for i in range(len(IDS)) if i not in objs][int(rng.integers(100))]
        with_extra = scene([*objs, extra], np.vstack([xy, [0.3, 0.3]]))
        n = len(objs)
        assert q(with_extra, memory) == pytest.approx(1 - 1 / (2 * n + 1), abs=1e-9)
        assert q(memory, with_extra) == pytest.approx(q(with_extra, memory), abs=1e-9)
        assert q(with_extra, memory) > q(scene(*random_scene(rng)), memory) + 0.3


def test_a_look_alike_scene_scores_higher_than_an_unrelated_one():
    rng = np.random.default_rng(3)
    wins = 0
    for _ in range(40):
        objs, xy = random_scene(rng)
        memory = scene(objs, xy)
        look = scene([int(LOOKALIKE[i]) for i in objs], xy)
        wins += q(look, memory) > q(scene(*random_scene(rng)), memory)
    assert wins == 40


def test_position_disagreement_lowers_q():
    rng = np.random.default_rng(4)
    objs, xy = random_scene(rng, 4)
    moved = xy.copy()
    moved[0] += (0.12, 0.0)  # one object 12 cm off: its pairs disagree
    assert q(scene(objs, moved), scene(objs, xy)) < 0.85
    assert q(scene(objs, moved), scene(objs, xy)) > 0.7  # the other three still agree


# -------------------------------------------------------------------------- recall


@pytest.fixture(scope="module")
def bank():
    rng = np.random.default_rng(5)
    sources = [random_scene(rng) for _ in range(30)]
    index = SceneIndex.build((f"m{k:02d}", scene(*s)) for k, s in enumerate(sources))
    return sources, index


@pytest.mark.parametrize(
    "method", [LoopClosureMatcher(metric=METRIC), SaccadeRecall(metric=METRIC)], ids=type
)
def test_both_methods_recall_the_source_of_jittered_permuted_queries(method, bank):
    sources, index = bank
    rng = np.random.default_rng(6)
    for k, (objs, xy) in enumerate(sources):
        query = scene(*jittered(rng, objs, xy))
        r = method.recall(query, index)
        assert r is not None and r.memory_id == f"m{k:02d}"
        assert r.q > 0.85
        assert r.q == pytest.approx(q(query, index.keys[k]))
        assert r.work_done > 0


@pytest.mark.parametrize(
    "method", [LoopClosureMatcher(metric=METRIC), SaccadeRecall(metric=METRIC)], ids=type
)
def test_recall_is_deterministic_and_takes_any_memory_collection(method, bank):
    sources, index = bank
    query = scene(*jittered(np.random.default_rng(7), *sources[3]))
    first = method.recall(query, index)
    as_mapping = dict(zip(index.memory_ids, index.keys, strict=True))
    assert method.recall(query, as_mapping) == first
    assert method.recall(query, SceneIndex.build([])) is None


def test_the_loop_closure_bound_never_falls_below_q(bank):
    _, index = bank
    rng = np.random.default_rng(8)
    matcher = LoopClosureMatcher(metric=METRIC)
    for _ in range(10):
        query = scene(*random_scene(rng))
        bounds = matcher.appearance_bounds(query, index)
        exact = [q(query, key) for key in index.keys]
        assert np.all(bounds >= np.array(exact) - 1e-9)


def test_exhaustive_loop_closure_returns_the_argmax_of_q(bank):
    _, index = bank
    rng = np.random.default_rng(9)
    matcher = LoopClosureMatcher(metric=METRIC, max_verify=None)
    for _ in range(10):
        query = scene(*random_scene(rng))
        r = matcher.recall(query, index)
        assert r.q == pytest.approx(max(q(query, key) for key in index.keys))


def test_a_one_object_scene_is_recallable(bank):
    _, index = bank
    key = index.keys[4]
    one = SceneKey.from_arrays(key.object_ids[:1], key.rrvs[:1], key.xy_m[:1])
    memories = {"single": one, **dict(zip(index.memory_ids, index.keys, strict=True))}
    for method in (LoopClosureMatcher(metric=METRIC), SaccadeRecall(metric=METRIC)):
        r = method.recall(one, memories)
        assert r.memory_id == "single" and r.q == pytest.approx(1.0)


# ---------------------------------------------------------------------- experience


def test_actions_are_translated_through_the_correspondence():
    # Memory: box (0) left of duck (1), with a rug (2) far away. Query lists the duck
    # first and has a mug; the rug is absent, so its moves are dropped.
    box, duck, rug, mug = 0, IDS.index("mesh-duck"), 5, IDS.index("mesh-mug")
    memory_key = scene([box, duck, rug], [[0.0, 0.0], [0.1, 0.0], [0.0, 0.12]])
    query = scene([duck, mug, box], [[0.6, 0.2], [0.6, 0.3], [0.5, 0.2]])
    m = match_scenes(query, memory_key, METRIC)
    assert m.correspondence == {0: 2, 1: 0}
    stats = {
        "o0:d0:x+0.0:t2": ActionStat(9, 0.8),
        "o1:d1:x-0.2:t1.5": ActionStat(3, 0.4),
        "o2:d3:x+0.0:t2": ActionStat(5, 1.0),
    }
    scores = translate_actions(stats, m.correspondence)
    assert scores == {
        "o2:d0:x+0.0:t2": pytest.approx(0.8 * 9 / 10),
        "o0:d1:x-0.2:t1.5": pytest.approx(0.4 * 3 / 4),
    }

    memory = ExperienceMemory(METRIC, [Memory("boxduck", memory_key, stats)])
    states = {"s0": query}
    provider = ObstructionExperience(
        memory, LoopClosureMatcher(metric=METRIC), lambda s: states[s].objects()
    )
    r = provider.recall("s0", "s0")
    assert isinstance(r, Recall) and r.memory_id == "boxduck"
    assert r.quality == pytest.approx(m.q)
    assert dict(r.scores) == scores
    assert provider.recall("s0", "s0") is r and provider.hits == 1  # cached by key


def test_move_score_is_the_mean_reward_shrunk_by_visits():
    assert move_score(ActionStat(0, 1.0)) == 0.0
    assert move_score(ActionStat(1, 1.0)) == pytest.approx(0.5)
    assert move_score(ActionStat(99, 0.5)) == pytest.approx(0.495)
    assert move_score(ActionStat(3, 7.0)) == pytest.approx(0.75)  # clipped to [0, 1]


def test_retention_rejects_a_near_duplicate_and_keeps_a_distinct_scene():
    rng = np.random.default_rng(10)
    memory = ExperienceMemory(METRIC)
    objs, xy = random_scene(rng, 4)
    assert memory.add_solved(scene(objs, xy), {"o0:d0:x+0.0:t2": (4, 0.9)})
    assert not memory.add_solved(scene(*jittered(rng, objs, xy)), {})
    assert memory.add_solved(scene(*random_scene(rng)), {})
    assert len(memory) == 2
    assert memory.add_solved(scene(*jittered(rng, objs, xy)), {}, threshold=1.0)
    assert 0.5 < DEFAULT_RETENTION_Q < 0.95


def test_memory_invalidation_drops_cached_recalls():
    rng = np.random.default_rng(11)
    memory = ExperienceMemory(METRIC)
    key = scene(*random_scene(rng, 3))
    provider = ObstructionExperience(memory, SaccadeRecall(metric=METRIC), lambda s: s.objects())
    assert provider.recall(key, "k") is None
    memory.add_solved(key, {"o1:d2:x+0.2:t2": (2, 0.6)})
    r = provider.recall(key, "k")
    assert r is not None and r.quality == pytest.approx(1.0)
    assert dict(r.scores) == {"o1:d2:x+0.2:t2": pytest.approx(0.4)}


def test_save_and_load_round_trip(tmp_path):
    rng = np.random.default_rng(12)
    memory = ExperienceMemory(METRIC)
    for _ in range(5):
        memory.add_solved(scene(*random_scene(rng)), {"o0:d1:x-0.4:t2.5": (7, 0.25)})
    path = memory.save(tmp_path / "experience.json")
    back = ExperienceMemory.load(path)
    assert back.metric == METRIC
    assert [m.memory_id for m in back] == [m.memory_id for m in memory]
    for a, b in zip(memory, back, strict=True):
        assert a.key.object_ids == b.key.object_ids
        np.testing.assert_array_equal(a.key.rrvs, b.key.rrvs)
        np.testing.assert_array_equal(a.key.xy_m, b.key.xy_m)
        assert dict(a.action_stats) == dict(b.action_stats)
    query = scene(*random_scene(rng))
    method = LoopClosureMatcher(metric=METRIC)
    assert method.recall(query, back.index) == method.recall(query, memory.index)


@pytest.mark.parametrize(
    "content",
    [
        "{not json",
        json.dumps({"format": "something else"}),
        json.dumps({"format": "onboard.experience", "version": 99}),
        json.dumps({"format": "onboard.experience", "version": 1, "metric": {}}),
        "BAD_ACTION",
    ],
)
def test_a_corrupt_memory_file_raises_an_error_naming_the_path(tmp_path, content):
    path = tmp_path / "broken.json"
    if content == "BAD_ACTION":
        memory = ExperienceMemory(METRIC)
        memory.add_solved(scene(*random_scene(np.random.default_rng(13))), {})
        doc = memory.to_dict()
        doc["memories"][0]["actions"] = {"push it": [1, 0.5]}
        content = json.dumps(doc)
    path.write_text(content)
    with pytest.raises(ExperienceFileError) as info:
        ExperienceMemory.load(path)
    assert isinstance(info.value, OnboardError)
    assert str(path) in str(info.value)


def test_a_missing_memory_file_names_the_path(tmp_path):
    with pytest.raises(ExperienceFileError, match="nothere.json"):
        ExperienceMemory.load(tmp_path / "nothere.json")


def test_bench_scenes_runs_small(cli):
    r = cli("onboard", "bench", "scenes", "--memories", "12", "--queries", "2", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["kinds"]) >= {"jitter", "extra", "removed", "lookalike_all", "unrelated"}
    assert doc["kinds"]["jitter"]["methods"]["saccade"]["top1_accuracy"] >= 0.5
    assert doc["retention"]["distinct_kept"] >= 10


def test_a_memory_below_the_recall_quality_is_not_recalled():
    rng = np.random.default_rng(13)
    objs, xy = random_scene(rng, 4)
    held = scene(objs, xy)
    memory = ExperienceMemory(METRIC, [Memory("held", held, {"o0:d0:x+0.0:t2": (4, 0.9)})])
    half = scene(objs[:2], xy[:2])  # half of the held scene: q = 2·2/(2 + 4) = 2/3
    q = match_scenes(half, held, METRIC).q
    assert q == pytest.approx(2 / 3, abs=0.01)
    for min_q, recalled in ((0.0, True), (DEFAULT_RECALL_Q, True), (0.7, False)):
        provider = ObstructionExperience(
            memory, LoopClosureMatcher(metric=METRIC), lambda s: s.objects(), min_quality=min_q
        )
        r = provider.recall(half, "k")
        assert (r is not None) == recalled, min_q
    with pytest.raises(ValueError, match="min_quality"):
        ObstructionExperience(memory, LoopClosureMatcher(metric=METRIC), list, min_quality=1.5)
