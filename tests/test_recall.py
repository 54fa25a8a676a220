"""Onboard recall: views, the PCA model, its verified loading and k-NN recall."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from onboard.errors import ConfigError
from onboard.protocol import FIELDS, ProtocolConfig
from onboard.recall.metric import pairwise_distances, recall_error
from onboard.recall.model import RecallModelError, fit_pca, load_model
from onboard.recall.views import (
    TIME_POINTS_S,
    VIEWS,
    feature_count,
    observation_vector,
    run_features,
)

TIME_S = np.arange(301) * 0.05
F = {name: i for i, name in enumerate(FIELDS)}


def _state(pos, euler, lin=(0, 0, 0), ang=(0, 0, 0)) -> np.ndarray:
    row = np.zeros(len(FIELDS))
    row[0:3] = pos
    q = p.getQuaternionFromEuler(euler)
    row[3:6] = p.getEulerFromQuaternion(q)
    row[6:10] = q
    row[10:13] = lin
    row[13:16] = ang
    return row


def _run(robot_yaw: float, start_xy, push_m: float, turn_rad: float) -> np.ndarray:
    """A synthetic run: robot faces yaw from start_xy; from t=5 s the object, 0.1 m ahead,
    moves push_m·(t−5)/10 along the heading and turns by turn_rad·(t−5)/10."""
    s = np.zeros((301, 2, len(FIELDS)))
    h = np.array([np.cos(robot_yaw), np.sin(robot_yaw), 0.0])
    start = np.array([*start_xy, 0.02])
    obj0 = start + 0.1 * h + np.array([0, 0, 0.03])
    for i, t in enumerate(TIME_S):
        a = max(0.0, (t - 5.0) / 10.0)
        s[i, 0] = _state(start + a * 0.4 * h, (0, 0, robot_yaw), lin=0.04 * h * (t > 5))
        s[i, 1] = _state(obj0 + a * push_m * h, (0.0, 0.0, 0.7 + a * turn_rad))
    return s


def test_views_are_the_eight_of_table_4_1_with_their_feature_counts():
    assert VIEWS == ("pe", "pea", "pel", "pela", "pq", "pql", "pqa", "pqla")
    assert [feature_count(v) for v in VIEWS] == [6, 9, 9, 12, 7, 10, 10, 13]


def test_unknown_view_is_a_config_error_naming_it():
    with pytest.raises(ConfigError, match="pqz"):
        feature_count("pqz")


def test_observation_vector_stacks_runs_times_bodies_features_in_that_order():
    runs = np.stack([_run(0.0, (0, 0), 0.2, 0.3), _run(1.0, (0.5, 0.2), 0.1, -0.2)])
    v = observation_vector(runs, TIME_S, "pq")
    assert v.shape == (2 * len(TIME_POINTS_S) * 2 * 7,)
    f = run_features(runs, TIME_S, "pq")
    assert np.array_equal(v, f.reshape(-1))
    # Second run's object x in the approach frame at 15 s: 0.1 ahead + 0.1 pushed.
    assert f[1, -1, 1, 0] == pytest.approx(0.2, abs=1e-9)


def test_approach_frame_makes_the_same_push_from_any_pose_identical():
    a = run_features(_run(0.0, (0.0, 0.0), 0.2, 0.5), TIME_S, "pqla")
    b = run_features(_run(2.5, (-0.3, 0.7), 0.2, 0.5), TIME_S, "pqla")
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_orientation_features_are_the_rotation_since_the_wheels_started():
    f = run_features(_run(1.2, (0.1, 0.1), 0.0, 0.5), TIME_S, "pe")
    yaw_obj = f[:, 1, 5]  # e z of the object at each time point
    expected = [0.5 * (t - 5.0) / 10.0 for t in TIME_POINTS_S]
    np.testing.assert_allclose(yaw_obj, expected, atol=1e-9)
    q = run_features(_run(1.2, (0.1, 0.1), 0.0, 0.5), TIME_S, "pq")[:, 1, 3:7]
    assert np.all(q[:, 3] >= 0.0)


def test_time_points_that_are_not_sample_times_are_rejected():
    with pytest.raises(ConfigError, match="time points"):
        run_features(_run(0, (0, 0), 0.1, 0.1), TIME_S, "pq", time_points_s=(7.01,))


# -- model -------------------------------------------------------------------------------


def _model(tmp_path: Path, n: int = 30, d_feat: int = 70):  # one run of view pq
    rng = np.random.default_rng(3)
    latent = rng.normal(size=(n, 3))
    x = latent @ rng.normal(size=(3, d_feat)) + 0.01 * rng.normal(size=(n, d_feat))
    ids = [f"obj-{i:02d}" for i in range(n)]
    m = fit_pca(x, ids, view="pq", time_points_s=TIME_POINTS_S, variance=0.95)
    m.save(tmp_path)
    return m, x, ids


def test_pca_dimension_is_chosen_from_the_explained_variance(tmp_path):
    m, _, _ = _model(tmp_path)
    assert m.n_components == 3  # three latent factors carry ~all variance
    assert m.meta["explained_variance_ratio"] >= 0.95


def test_projection_of_memory_objects_gives_their_stored_rrvs(tmp_path):
    m, x, _ = _model(tmp_path)
    np.testing.assert_allclose(m.project(x), m.rrvs, atol=1e-9)


def test_recall_matches_brute_force_nearest_neighbours(tmp_path):
    m, _x, ids = _model(tmp_path)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=m.n_components) * 3
        got = m.recall(q, k=5)
        d = np.linalg.norm(m.rrvs - q, axis=1)
        order = np.lexsort((np.arange(len(d)), d))[:5]
        assert [r.object_id for r in got] == [ids[i] for i in order]
        np.testing.assert_allclose([r.distance for r in got], d[order], rtol=1e-9, atol=1e-9)
        sims = [r.similarity for r in got]
        assert all(0.0 <= s <= 1.0 for s in sims) and sims == sorted(sims, reverse=True)


def test_a_memory_object_recalls_itself_with_similarity_one(tmp_path):
    m, x, ids = _model(tmp_path)
    top = m.recall(m.project(x[7]), k=1)[0]
    assert top.object_id == ids[7]
    assert top.similarity == pytest.approx(1.0)


def test_partial_projection_with_everything_observed_equals_projection(tmp_path):
    m, x, _ = _model(tmp_path)
    full = m.project(x[4])
    part = m.project_partial(x[4], np.ones(m.n_features, dtype=bool))
    np.testing.assert_allclose(part, full, atol=1e-9)


def test_saved_model_loads_back_identically(tmp_path):
    m, _, _ = _model(tmp_path)
    back = load_model(tmp_path)
    assert back.object_ids == m.object_ids
    np.testing.assert_array_equal(back.components, m.components)
    np.testing.assert_array_equal(back.rrvs, m.rrvs)
    assert back.similarity_scale == m.similarity_scale


def test_missing_file_is_an_error_naming_it(tmp_path):
    _model(tmp_path)
    (tmp_path / "object_memory.npz").unlink()
    with pytest.raises(RecallModelError, match="object_memory.npz"):
        load_model(tmp_path)


def test_missing_manifest_is_an_error_naming_it(tmp_path):
    with pytest.raises(RecallModelError, match="manifest.json"):
        load_model(tmp_path)


def test_wrong_format_version_is_an_error_naming_the_manifest(tmp_path):
    _model(tmp_path)
    mpath = tmp_path / "manifest.json"
    doc = json.loads(mpath.read_text())
    doc["format_version"] = 99
    mpath.write_text(json.dumps(doc))
    with pytest.raises(RecallModelError, match="manifest.json.*version 99"):
        load_model(tmp_path)


def test_checksum_mismatch_is_an_error_naming_the_file(tmp_path):
    _model(tmp_path)
    path = tmp_path / "pca_basis.npz"
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(RecallModelError, match="pca_basis.npz.*checksum"):
        load_model(tmp_path)


def test_dimension_mismatch_between_files_is_an_error_naming_the_file(tmp_path):
    m, _, _ = _model(tmp_path)
    other = tmp_path / "other"
    rng = np.random.default_rng(1)
    x2 = rng.normal(size=(10, 70))
    fit_pca(
        x2,
        [f"o{i}" for i in range(10)],
        view="pq",
        time_points_s=TIME_POINTS_S,
        n_components=m.n_components + 2,
    ).save(other)
    # Take the other model's memory but keep our manifest, with checksums updated.
    (tmp_path / "object_memory.npz").write_bytes((other / "object_memory.npz").read_bytes())
    mpath = tmp_path / "manifest.json"
    doc = json.loads(mpath.read_text())
    import hashlib

    doc["files"]["object_memory.npz"] = hashlib.sha256(
        (tmp_path / "object_memory.npz").read_bytes()
    ).hexdigest()
    mpath.write_text(json.dumps(doc))
    with pytest.raises(RecallModelError, match="object_memory.npz.*dimension mismatch"):
        load_model(tmp_path)


def test_observation_of_the_wrong_length_is_rejected(tmp_path):
    m, _, _ = _model(tmp_path)
    with pytest.raises(RecallModelError, match="features"):
        m.project(np.zeros(m.n_features + 1))


_BLOCK_ALL_BUT_NUMPY = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("sklearn", "scipy", "pybullet", "matplotlib", "sim_hw"):
            raise ImportError("blocked: " + name)
        if name == "onboard.research" or name.startswith("onboard.research."):
            raise ImportError("blocked: " + name)  # the offline comparison, never the daemon's
sys.meta_path.insert(0, Block())
"""


@pytest.fixture
def numpy_only(python_argv, run_process):
    """``numpy_only(body)``: run ``body`` in a fresh interpreter where only numpy (of the
    heavy packages) imports, and onboard.research does not; its stdout."""

    def run(body: str) -> str:
        script = _BLOCK_ALL_BUT_NUMPY + textwrap.dedent(body)
        r = run_process([*python_argv, "-c", script], timeout_s=60)
        assert r.returncode == 0, r.stderr
        return r.stdout

    return run


def test_model_loads_and_recalls_in_a_fresh_process_with_numpy_only(numpy_only, tmp_path):
    _model(tmp_path)
    out = numpy_only(
        f"""
        from onboard.recall.model import load_model
        m = load_model({str(tmp_path)!r})
        print(m.recall(m.rrvs[3], k=2)[0].object_id)
        """
    )
    assert out.strip() == "obj-03"


def test_the_shipped_model_loads_in_a_fresh_process_through_the_numpy_only_path(numpy_only):
    models = Path(__file__).resolve().parents[1] / "models"
    out = numpy_only(
        f"""
        from onboard.recall.model import load_model
        m = load_model({str(models)!r})
        top = m.recall(m.rrvs[0], k=1)[0]
        print(m.n_components, len(m.object_ids), top.object_id == m.object_ids[0], m.view)
        """
    )
    d, n, ok, view = out.split()
    assert int(d) >= 2 and int(n) >= 100 and ok == "True" and view in VIEWS


def test_every_recall_module_imports_and_fit_measures_in_a_numpy_only_process(numpy_only, tmp_path):
    from sim_hw.dataset import generate

    small = ProtocolConfig(down_faces=(0,), out_faces=(0, 2), offsets=(0.0,))
    data = tmp_path / "primitive"
    generate("primitive", data, n_objects=7, config=small, csv=False, mcap=False, progress=False)
    # fit_model measures the model card's E(t) (onboard.recall.metric): without scipy,
    # scikit-learn, matplotlib or onboard.research.
    out = numpy_only(
        f"""
        import importlib, pkgutil
        import onboard.recall
        for info in pkgutil.iter_modules(onboard.recall.__path__, "onboard.recall."):
            importlib.import_module(info.name)
        from onboard.recall.fit import fit_model
        _, card = fit_model([{str(data)!r}], {str(tmp_path / "model")!r})
        print(card["n_objects"], card["E_normalised"] >= 1.0)
        """
    )
    assert out.split() == ["7", "True"]


# -- the recall error E(t) (§4.6) ---------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "d", "offset"), [(8, 1, 0.0), (30, 5, 0.0), (40, 300, 1e3), (25, 2000, 1.0)]
)
def test_pairwise_distances_are_scipys_cdist_bit_for_bit(n, d, offset):
    # E computed here must equal the comparison's earlier scipy-based numbers exactly.
    cdist = pytest.importorskip("scipy.spatial.distance").cdist
    rng = np.random.default_rng(n)
    x = rng.normal(size=(n, d)) + offset * rng.normal(size=d)
    np.testing.assert_array_equal(pairwise_distances(x), cdist(x, x))


def test_recall_error_with_given_distances_equals_the_one_it_computes():
    rng = np.random.default_rng(8)
    x = rng.normal(size=(20, 30))
    kept = np.array([0, 2, 3, 5, 6, 7, 9, 10, 12, 13, 15, 17, 18, 19])
    emb = x[kept, :2] + 0.3 * rng.normal(size=(kept.size, 2))
    d = pairwise_distances(x)
    own, given = recall_error(x, emb, kept=kept), recall_error(x, emb, kept=kept, distances=d)
    assert (own.total, own.lower_bound) == (given.total, given.lower_bound)
    np.testing.assert_array_equal(own.per_object, given.per_object)
    np.testing.assert_array_equal(own.neighbours, given.neighbours)
    with pytest.raises(ValueError, match="distances"):
        recall_error(x, emb, kept=kept, distances=d[:-1, :-1])
