"""What `onboard recall fit`, `onboard recall evaluate` and `onboard bench recall --data`
do with bad input, and load_model on damaged model folders: refused before the work,
one line naming the input, nothing of the user's changed.

The datasets use a reduced protocol (2 runs per object).
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from onboard.protocol import ProtocolConfig
from onboard.recall.model import RecallModelError, fit_pca, load_model
from onboard.recall.views import TIME_POINTS_S
from sim_hw.dataset import generate

SMALL = ProtocolConfig(down_faces=(0,), out_faces=(0, 2), offsets=(0.0,))
BOX = "prim-box-0000"


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> Path:
    """Six primitives: the fewest the comparison takes."""
    out = tmp_path_factory.mktemp("recall-inputs") / "primitive"
    generate("primitive", out, n_objects=6, config=SMALL, csv=False, mcap=False, progress=False)
    return out


@pytest.fixture
def data(six, tmp_path) -> Path:
    copy = tmp_path / "primitive"
    shutil.copytree(six, copy)
    return copy


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _one_error_line(stderr: str, *names: str) -> None:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("onboard: error: ") and "Traceback" not in stderr, stderr
    for name in names:
        assert name in lines[0], stderr


# -- recall fit -------------------------------------------------------------------------


@pytest.mark.parametrize("components", ["0", "-3", "99"])
def test_fit_refuses_a_dimension_it_cannot_give_instead_of_replacing_it(
    cli, data, tmp_path, components
):
    out = tmp_path / "model"
    r = cli("onboard", "recall", "fit", "--data", str(data), "--out", str(out),
            "--components", components)  # fmt: skip
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, "--components")
    assert not out.exists()


def test_fit_with_a_dimension_it_can_give_uses_exactly_that(cli, data, tmp_path):
    out = tmp_path / "model"
    r = cli("onboard", "recall", "fit", "--data", str(data), "--out", str(out),
            "--components", "3", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["n_components"] == 3
    assert load_model(out).n_components == 3


@pytest.mark.parametrize("variance", ["0", "1.5", "nan"])
def test_fit_refuses_a_variance_outside_0_1_naming_the_flag(cli, data, tmp_path, variance):
    r = cli("onboard", "recall", "fit", "--data", str(data), "--out", str(tmp_path / "m"),
            "--variance", variance)  # fmt: skip
    assert r.returncode == 2
    _one_error_line(r.stderr, "--variance")


def test_fit_on_fewer_objects_than_its_card_measures_is_refused_before_fitting(cli, data, tmp_path):
    (data / "objects" / BOX / "object.json").unlink()  # 5 finished objects are left
    out = tmp_path / "model"
    r = cli("onboard", "recall", "fit", "--data", str(data), "--out", str(out))
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, str(data), "5 finished objects", "at least 6")
    assert not out.exists()


def test_fit_into_its_own_dataset_folder_is_refused_and_changes_nothing(cli, data):
    before = _snapshot(data)
    r = cli("onboard", "recall", "fit", "--data", str(data), "--out", str(data))
    assert r.returncode == 2
    _one_error_line(r.stderr, "--out", "--data folder")
    assert _snapshot(data) == before


def test_fit_into_a_file_is_refused_before_reading_the_data(cli, tmp_path):
    target = tmp_path / "model"
    target.write_text("mine")
    r = cli("onboard", "recall", "fit", "--data", str(tmp_path / "nowhere"), "--out", str(target))
    assert r.returncode == 2
    _one_error_line(r.stderr, "--out", "is a file")
    assert target.read_text() == "mine"


def _damage(data: Path) -> dict[str, tuple[Path, bytes]]:
    """Ways to break one document of the dataset: (file, its new bytes)."""
    obj = data / "objects" / BOX
    record = json.loads((obj / "object.json").read_text())
    npz = (obj / "samples.npz").read_bytes()
    return {
        "truncated samples": (obj / "samples.npz", npz[: len(npz) // 3]),
        "garbage samples": (obj / "samples.npz", b"\x00" * 100),
        "garbage record": (obj / "object.json", b"\xff\xfe{"),
        "record of another object": (
            obj / "object.json",
            json.dumps({**record, "object_id": "prim-box-0001"}).encode(),
        ),
        "record without geometry": (
            obj / "object.json",
            json.dumps({k: v for k, v in record.items() if k != "geometry"}).encode(),
        ),
        "manifest objects not a list": (
            data / "manifest.json",
            b'{"format_version": 1, "objects": 1}',
        ),
    }


@pytest.mark.parametrize("command", ["fit", "evaluate"])
def test_a_damaged_dataset_is_one_error_naming_the_file_and_changes_nothing(
    cli, data, tmp_path, command
):
    for name, (path, bad) in _damage(data).items():
        good = path.read_bytes()
        path.write_bytes(bad)
        before = _snapshot(data)
        out = tmp_path / f"out-{command}"
        extra = ["--views", "pq", "--techniques", "pca"] if command == "evaluate" else []
        r = cli("onboard", "recall", command, "--data", str(data), "--out", str(out), *extra)
        assert r.returncode == 2, (name, r.stderr)
        _one_error_line(r.stderr, str(path))
        assert _snapshot(data) == before, name
        assert not out.exists(), name
        path.write_bytes(good)


# -- recall evaluate --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flag", "value", "named"),
    [
        ("--techniques", "foo", "'foo'"),
        ("--techniques", "pca,pca", "pca"),
        ("--techniques", "", "unknown technique ''"),
        ("--views", "pq,xyz", "'xyz'"),
        ("--views", "", "unknown view ''"),
        ("--seed", "-1", "-1"),
    ],
)
def test_evaluate_refuses_bad_options_before_any_work(cli, data, tmp_path, flag, value, named):
    out = tmp_path / "report"
    r = cli("onboard", "recall", "evaluate", "--data", str(data), "--out", str(out), flag, value)
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, flag, named)
    assert not out.exists()


def test_evaluate_refuses_a_missing_discussion_before_the_evaluation(
    cli, data, tmp_path, monkeypatch
):
    def no_evaluation(*args, **kwargs):
        raise AssertionError("the evaluation ran before --discussion was read")

    monkeypatch.setattr("onboard.research.evaluate.evaluate_sets", no_evaluation)
    out = tmp_path / "report"
    missing = tmp_path / "missing.md"
    r = cli("onboard", "recall", "evaluate", "--data", str(data), "--out", str(out),
            "--discussion", str(missing))  # fmt: skip
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, str(missing), "no such file")
    assert not out.exists()


def test_evaluate_into_its_dataset_folder_is_refused_before_the_evaluation(cli, data):
    before = _snapshot(data)
    r = cli("onboard", "recall", "evaluate", "--data", str(data), "--out", str(data))
    assert r.returncode == 2
    _one_error_line(r.stderr, "--out")
    assert _snapshot(data) == before


# -- bench recall -----------------------------------------------------------------------


def test_bench_recall_checks_data_before_its_latency_run(cli, tmp_path, monkeypatch):
    def no_latency(*args, **kwargs):
        raise AssertionError("the latency run started before --data was checked")

    monkeypatch.setattr("onboard.bench.recall._latency", no_latency)
    bad = tmp_path / "bad"
    r = cli("onboard", "bench", "recall", "--data", str(bad), "--novel", "0")
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, str(bad), "manifest")


# -- load_model on damaged model folders ------------------------------------------------


@pytest.fixture
def model_dir(tmp_path) -> Path:
    rng = np.random.default_rng(5)
    x = rng.normal(size=(12, 140))  # two runs of view pq at the five time points
    ids = [f"obj-{i:02d}" for i in range(12)]
    fit_pca(x, ids, view="pq", time_points_s=TIME_POINTS_S, n_components=4).save(tmp_path)
    return tmp_path


def _rewrite_npz(root: Path, name: str, **arrays) -> None:
    """Replace one npz of the model and update its checksum in the manifest."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    (root / name).write_bytes(buf.getvalue())
    mpath = root / "manifest.json"
    doc = json.loads(mpath.read_text())
    doc["files"][name] = hashlib.sha256(buf.getvalue()).hexdigest()
    mpath.write_text(json.dumps(doc))


def _set_manifest(root: Path, **changes) -> None:
    mpath = root / "manifest.json"
    mpath.write_text(json.dumps({**json.loads(mpath.read_text()), **changes}))


MANIFEST_DAMAGE = {
    "view unknown": {"view": "xyz"},
    "view a list": {"view": ["pq"]},
    "time points empty": {"time_points_s": []},
    "time points decreasing": {"time_points_s": [9.0, 7.0]},
    "time points text": {"time_points_s": ["7"]},
    "time point between samples": {"time_points_s": [7.07, 9.0, 11.0, 13.0, 15.0]},
    "time point after the run": {"time_points_s": [7.0, 9.0, 11.0, 13.0, 16.0]},
    "features not whole runs": {"n_features": 139},
    "features a string": {"n_features": "140"},
    "features zero": {"n_features": 0},
    "components above features": {"n_components": 141},
    "components true": {"n_components": True},
    "objects huge": {"n_objects": 10**15},
    "scale zero": {"similarity_scale": 0},
    "scale nan": {"similarity_scale": float("nan")},
    "files a list": {"files": []},
    "files without the memory": {"files": {"pca_basis.npz": "0" * 64}},
}


@pytest.mark.parametrize("case", sorted(MANIFEST_DAMAGE))
def test_every_damaged_model_manifest_is_an_error_naming_it(model_dir, case):
    _set_manifest(model_dir, **MANIFEST_DAMAGE[case])
    with pytest.raises(RecallModelError) as info:
        load_model(model_dir)
    assert str(model_dir / "manifest.json") in str(info.value)


def test_every_damaged_model_array_is_an_error_naming_its_file(model_dir):
    with np.load(model_dir / "pca_basis.npz") as b:
        basis = {k: b[k] for k in b.files}
    with np.load(model_dir / "object_memory.npz") as m:
        memory = {k: m[k] for k in m.files}
    ids = memory["object_ids"]
    nan = basis["components"].copy()
    nan[0, 0] = np.nan
    cases = {
        "components nan": ("pca_basis.npz", {**basis, "components": nan}),
        "scale zero": ("pca_basis.npz", {**basis, "scale": np.zeros_like(basis["scale"])}),
        "mean missing": ("pca_basis.npz", {k: v for k, v in basis.items() if k != "mean"}),
        "mean as text": ("pca_basis.npz", {**basis, "mean": basis["mean"].astype(str)}),
        "ids pickled": ("object_memory.npz", {**memory, "object_ids": ids.astype(object)}),
        "ids repeated": ("object_memory.npz", {**memory, "object_ids": np.array(["a"] * 12)}),
        "rrvs short": ("object_memory.npz", {**memory, "rrvs": memory["rrvs"][:5]}),
    }  # fmt: skip
    originals = {n: (model_dir / n).read_bytes() for n in ("pca_basis.npz", "object_memory.npz")}
    manifest = (model_dir / "manifest.json").read_text()
    for case, (name, arrays) in cases.items():
        _rewrite_npz(model_dir, name, **arrays)
        with pytest.raises(RecallModelError) as info:
            load_model(model_dir)
        assert str(model_dir / name) in str(info.value), case
        (model_dir / name).write_bytes(originals[name])
        (model_dir / "manifest.json").write_text(manifest)
    load_model(model_dir)  # restored: it loads again


def test_a_model_file_that_is_not_an_npz_is_an_error_naming_it(model_dir):
    _rewrite_npz(model_dir, "object_memory.npz")  # checksum right, then the bytes replaced
    data = b"not a zip file at all"
    (model_dir / "object_memory.npz").write_bytes(data)
    _set_manifest(
        model_dir,
        files={
            **json.loads((model_dir / "manifest.json").read_text())["files"],
            "object_memory.npz": hashlib.sha256(data).hexdigest(),
        },
    )
    with pytest.raises(RecallModelError, match="object_memory.npz.*corrupt or not an npz"):
        load_model(model_dir)


def test_a_model_file_that_is_a_folder_is_an_error_naming_it(model_dir):
    (model_dir / "pca_basis.npz").unlink()
    (model_dir / "pca_basis.npz").mkdir()
    with pytest.raises(RecallModelError, match="pca_basis.npz.*not a regular file"):
        load_model(model_dir)


@pytest.fixture
def shipped_copy(tmp_path) -> Path:
    """The shipped model folder, copied (its files may be damaged)."""
    shipped = Path(__file__).resolve().parent.parent / "models"
    out = tmp_path / "models"
    out.mkdir()
    for name in ("manifest.json", "pca_basis.npz", "object_memory.npz"):
        shutil.copy(shipped / name, out / name)
    return out


def _remember_with(cli, models: Path, tmp_path: Path):
    return cli(
        "onboard", "plan", "--scenario", "one-box", "--iterations", "2",
        "--remember", str(tmp_path / "memory.json"), "--models", str(models),
    )  # fmt: skip


def test_a_model_whose_arrays_project_to_infinity_is_an_error_naming_it(
    cli, shipped_copy, tmp_path
):
    with np.load(shipped_copy / "pca_basis.npz") as b:
        arrays = {k: b[k] for k in b.files}
    arrays["mean"] = np.full_like(arrays["mean"], 1e308)
    _rewrite_npz(shipped_copy, "pca_basis.npz", **arrays)
    r = _remember_with(cli, shipped_copy, tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"{shipped_copy / 'manifest.json'}: " in r.stderr and "non-finite RRV" in r.stderr
    assert not (tmp_path / "memory.json").exists()


def test_a_model_of_another_protocol_is_refused_naming_its_manifest(cli, shipped_copy, tmp_path):
    # Four time points instead of five: still a whole number of runs, not this protocol's.
    doc = json.loads((shipped_copy / "manifest.json").read_text())
    del doc["time_points_s"][1]
    (shipped_copy / "manifest.json").write_text(json.dumps(doc))
    r = _remember_with(cli, shipped_copy, tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"{shipped_copy / 'manifest.json'}: the protocol gives" in r.stderr


def test_the_model_card_regenerates_a_whole_set_without_an_objects_count(cli, data, tmp_path):
    mpath = data / "manifest.json"
    mpath.write_text(json.dumps({**json.loads(mpath.read_text()), "objects_requested": None}))
    out = tmp_path / "model"
    r = cli("onboard", "recall", "fit", "--data", str(data), "--out", str(out))
    assert r.returncode == 0, r.stderr
    card = (out / "README.md").read_text()
    assert "sim-hw dataset --set primitive --seed 0 --no-csv --no-mcap" in card
    assert "--objects None" not in card
