"""What `sim-hw dataset` and `sim-hw selftest` do with bad input, and the dataset readers
(onboard/dataset.py) on damaged files: refused up front, with one line naming the input,
the user's files left as they were; finished work kept visible; the demo's pictures.

Datasets are made with a reduced protocol (2 runs per object, about a second each).
"""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.dataset import DatasetError, ObjectLog, open_dataset, read_manifest
from onboard.protocol import FIELDS, ProtocolConfig, RunGeometry
from sim_hw.dataset import generate

SMALL = ProtocolConfig(down_faces=(0,), out_faces=(0, 1), offsets=(0.0,))
IDS = ["prim-box-0000", "prim-sphere-0000"]
BOX = "prim-box-0000"


def _generate(out: Path, **kwargs):
    kwargs.setdefault("n_objects", 2)
    kwargs.setdefault("config", SMALL)
    return generate("primitive", out, progress=False, csv=False, mcap=False, **kwargs)


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("inputs") / "prim2"
    report = _generate(out)
    assert report.objects_done == 2 and not report.failures
    return out


@pytest.fixture
def dataset(made, tmp_path) -> Path:
    """A fresh copy of the two-object dataset, to damage."""
    copy = tmp_path / "ds"
    shutil.copytree(made, copy)
    return copy


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _one_error_line(stderr: str, prog: str, *names: str) -> None:
    """The CLI's error format: one line, `PROG: error: ...`, naming every given name."""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"{prog}: error: "), stderr
    assert "Traceback" not in stderr
    for name in names:
        assert name in lines[0], stderr


# -- options refused, not replaced ------------------------------------------------------


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e-300", "0.5"])
def test_selftest_refuses_a_timestep_out_of_range_naming_the_flag(cli, value):
    r = cli("sim-hw", "selftest", "--timestep-s", value, "--json")
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, "sim-hw", "--timestep-s")
    assert r.stdout == ""


@pytest.mark.parametrize("value", ["0", "-0.005", "nan", "0.003"])
def test_dataset_refuses_a_timestep_it_cannot_run_before_writing_anything(cli, tmp_path, value):
    out = tmp_path / "ds"
    r = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "1", "--quiet", "--out",
            str(out), "--timestep-s", value)  # fmt: skip
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, "sim-hw", "--timestep-s")
    assert not out.exists()


@pytest.mark.parametrize("value", ["1e308", "0.6", "0", "-0.01", "nan", "inf"])
def test_dataset_refuses_a_start_gap_outside_the_arena_before_simulating(cli, tmp_path, value):
    out = tmp_path / "ds"
    r = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "1", "--quiet", "--out",
            str(out), "--start-gap-m", value)  # fmt: skip
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, "sim-hw", "--start-gap-m", "below 0.5")
    assert not out.exists()


@pytest.mark.parametrize(
    ("flag", "value"), [("--seed", "-1"), ("--objects", "1000000000"), ("--objects", "0")]
)
def test_dataset_refuses_a_seed_or_count_it_cannot_use_naming_the_flag(cli, tmp_path, flag, value):
    out = tmp_path / "ds"
    r = cli("sim-hw", "dataset", "--set", "primitive", "--quiet", "--out", str(out), flag, value)
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, "sim-hw", flag)
    assert not out.exists()


def test_a_missing_obj_is_refused_up_front_naming_it(cli, tmp_path):
    out = tmp_path / "ds"
    missing = tmp_path / "scans" / "chair.obj"
    r = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "1", "--quiet", "--out",
            str(out), "--obj", str(missing))  # fmt: skip
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, "sim-hw", str(missing), "no such file")
    assert not out.exists()


def test_a_tilde_obj_that_the_shell_left_unexpanded_gets_a_hint(cli, tmp_path):
    r = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "1", "--out",
            str(tmp_path / "ds"), "--obj=~/no-such-folder-here/chair.obj")  # fmt: skip
    assert r.returncode == 2
    assert "does not expand ~" in r.stderr


def test_a_run_in_which_every_object_failed_does_not_exit_0(cli, tmp_path, monkeypatch):
    def physics_error(*args, **kwargs):
        raise RuntimeError("the physics exploded")

    monkeypatch.setattr("sim_hw.dataset.run_protocol", physics_error)
    out = tmp_path / "ds"
    r = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "2", "--quiet", "--no-csv",
            "--no-mcap", "--out", str(out), "--json")  # fmt: skip
    assert r.returncode == 1, r.stderr
    doc = json.loads(r.stdout)
    assert doc["objects_done"] == 0 and len(doc["failures"]) == 2
    assert "no object finished" in r.stderr


def test_selftest_help_prints_a_single_percent_sign(cli):
    r = cli("sim-hw", "selftest", "--help")
    assert r.returncode == 0
    assert "5 % tolerance" in " ".join(r.stdout.split()) and "%%" not in r.stdout


def test_dataset_help_names_the_npz_and_the_workers_default(cli):
    r = cli("sim-hw", "dataset", "--help")
    text = " ".join(r.stdout.split())
    assert "samples.npz" in text and "always written" in text
    assert "worker processes (default 1)" in text


# -- finished work stays visible --------------------------------------------------------


def test_a_smaller_objects_count_keeps_the_finished_objects_in_the_manifest(dataset):
    report = _generate(dataset, n_objects=1)
    assert (report.objects_total, report.objects_done, report.objects_kept) == (2, 2, 1)
    assert open_dataset(dataset).object_ids == IDS
    manifest = json.loads((dataset / "manifest.json").read_text())
    # Regenerating with the recorded count makes every listed object again.
    assert manifest["objects_requested"] == 2
    assert [o["status"] for o in manifest["objects"]] == ["done", "done"]


_CUBE_OBJ = """v 0 0 0
v 0.05 0 0
v 0.05 0.05 0
v 0 0.05 0
v 0 0 0.05
v 0.05 0 0.05
v 0.05 0.05 0.05
v 0 0.05 0.05
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 2 3 7 6
f 3 4 8 7
f 4 1 5 8
"""


def test_a_run_without_an_earlier_obj_keeps_that_finished_object(tmp_path):
    mesh = tmp_path / "cube.obj"
    mesh.write_text(_CUBE_OBJ)
    out = tmp_path / "user"
    first = _generate(out, n_objects=1, user_objs=[str(mesh)])
    assert first.objects_done == 2 and not first.failures
    again = _generate(out, n_objects=1)
    assert (again.objects_done, again.objects_kept) == (2, 1)
    ids = open_dataset(out).object_ids
    assert ids[0] == BOX and ids[1].startswith("user-cube-")


# -- a damaged manifest in `sim-hw dataset --out` ---------------------------------------


def _bad_manifests(good: dict) -> dict[str, bytes]:
    def with_(**changes) -> bytes:
        return json.dumps({**good, **changes}).encode()

    first = good["objects"][0]
    return {
        "garbage": b"\x00\xff not json at all",
        "truncated": json.dumps(good).encode()[:50],
        "empty": b"",
        "a list": b"[1, 2, 3]",
        "latin-1 bytes": b'{"format_version": 1, "set": "prim\xe9"}',
        "version true": with_(format_version=True),
        "version 1.0": with_(format_version=1.0),
        "objects not a list": with_(objects={"a": 1}),
        "object not a dict": with_(objects=[1]),
        "object id a path": with_(objects=[{**first, "object_id": "../../etc"}]),
        "object id a number": with_(objects=[{**first, "object_id": 7}]),
        "object listed twice": with_(objects=[first, first]),
        "set a list": with_(set=["primitive"]),
        "seed a string": with_(seed="0"),
        "protocol a list": with_(protocol=[1]),
        "failures missing": json.dumps({k: v for k, v in good.items() if k != "failures"}).encode(),
        "huge integer": with_(seed=0).replace(b'"seed": 0', b'"seed": ' + b"9" * 5000),
        "deep nesting": b'{"format_version": 1, "set": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
    }


def test_every_damaged_manifest_is_refused_by_the_generator_and_left_as_it_is(dataset):
    mpath = dataset / "manifest.json"
    good = json.loads(mpath.read_text())
    for name, data in _bad_manifests(good).items():
        mpath.write_bytes(data)
        before = _snapshot(dataset)
        with pytest.raises(DatasetError) as info:
            _generate(dataset)
        assert str(mpath) in str(info.value), name
        assert _snapshot(dataset) == before, name


def test_a_damaged_manifest_stops_sim_hw_dataset_with_one_line(cli, dataset):
    mpath = dataset / "manifest.json"
    mpath.write_text('{"format_version": 1, "objects": 3')
    r = cli("sim-hw", "dataset", "--set", "primitive", "--objects", "2", "--quiet", "--out",
            str(dataset))  # fmt: skip
    assert r.returncode == 2
    _one_error_line(r.stderr, "sim-hw", str(mpath), "dataset manifest", "move the file away")
    assert mpath.read_text() == '{"format_version": 1, "objects": 3'


def test_every_damaged_manifest_is_a_dataset_error_for_the_loader(dataset):
    mpath = dataset / "manifest.json"
    good = json.loads(mpath.read_text())
    for name, data in _bad_manifests(good).items():
        mpath.write_bytes(data)
        with pytest.raises(DatasetError, match="manifest") as info:
            open_dataset(dataset)
        assert str(mpath) in str(info.value), name


def test_a_manifest_that_is_a_folder_is_refused(dataset):
    mpath = dataset / "manifest.json"
    mpath.unlink()
    mpath.mkdir()
    with pytest.raises(DatasetError, match="folder") as info:
        read_manifest(mpath)
    assert str(mpath) in str(info.value)


# -- damaged object records and samples -------------------------------------------------


def _bad_records(good: dict) -> dict[str, dict | bytes]:
    g0 = good["geometry"][0]
    return {
        "garbage": b"{{{{",
        "a number": b"3",
        "another object's id": {**good, "object_id": "prim-sphere-0000"},
        "spec missing": {k: v for k, v in good.items() if k != "spec"},
        "spec a list": {**good, "spec": [1]},
        "mass a string": {**good, "spec": {**good["spec"], "mass_kg": "heavy"}},
        "kind a list": {**good, "spec": {**good["spec"], "kind": ["box"]}},
        "bbox too short": {**good, "spec": {**good["spec"], "bbox_half_extents_m": [0.1]}},
        "geometry empty": {**good, "geometry": []},
        "geometry a dict": {**good, "geometry": {"0": g0}},
        "geometry extra key": {**good, "geometry": [{**g0, "x": 1}, g0]},
        "down face 9": {**good, "geometry": [{**g0, "down_face": 9}, g0]},
        "out face -1": {**good, "geometry": [{**g0, "out_face": -1}, g0]},
        "yaw nan": {**good, "geometry": [{**g0, "robot_yaw_rad": float("nan")}, g0]},
        "position short": {**good, "geometry": [{**g0, "object_position_m": [0, 0]}, g0]},
        "n_samples a string": {**good, "protocol": {**good["protocol"], "n_samples": "301"}},
        "n_samples huge": {**good, "protocol": {**good["protocol"], "n_samples": 10**12}},
        "period zero": {**good, "protocol": {**good["protocol"], "sample_period_s": 0}},
        "summary missing": {k: v for k, v in good.items() if k != "summary"},
    }


def test_every_damaged_object_record_is_a_dataset_error_naming_it(dataset):
    path = dataset / "objects" / BOX / "object.json"
    good = json.loads(path.read_text())
    for name, bad in _bad_records(good).items():
        data = bad if isinstance(bad, bytes) else json.dumps(bad).encode()
        path.write_bytes(data)
        with pytest.raises(DatasetError) as info:
            open_dataset(dataset).load(BOX)
        assert str(path) in str(info.value), name
        assert path.read_bytes() == data


def test_a_record_of_more_runs_than_the_samples_hold_is_a_dataset_error(dataset):
    path = dataset / "objects" / BOX / "object.json"
    doc = json.loads(path.read_text())
    doc["geometry"].append(doc["geometry"][0])
    path.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"samples.npz.*dimension mismatch.*\(3, 301, 2, 16\)"):
        open_dataset(dataset).load(BOX)


def _npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _bad_samples(good: dict[str, np.ndarray], raw: bytes) -> dict[str, bytes]:
    s, c, t = good["samples"], good["contact"], good["time_s"]
    nan = s.copy()
    nan[0, 3, 1, 2] = np.nan
    far = s.copy()
    far[1, 0, 0, 0] = 1e300
    # A member whose header declares a terabyte-sized array.
    huge = io.BytesIO()
    with zipfile.ZipFile(huge, "w") as zf:
        header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (10000000000000,), }"
        npy = b"\x93NUMPY\x01\x00" + (len(header) + 1).to_bytes(2, "little") + header + b"\n"
        zf.writestr("samples.npy", npy + b"\x00" * 64)
        zf.writestr("contact.npy", b"")
        zf.writestr("time_s.npy", b"")
    return {
        "empty": b"",
        "garbage": b"PK\x03\x04 and then nothing sensible" * 10,
        "truncated": raw[: len(raw) // 2],
        "a flipped byte": raw[:200] + bytes([raw[200] ^ 0xFF]) + raw[201:],
        "json instead": b'{"samples": []}',
        "samples missing": _npz_bytes(contact=c, time_s=t),
        "wrong shape": _npz_bytes(samples=s[:1], contact=c, time_s=t),
        "wrong dtype": _npz_bytes(samples=s.astype(np.int64), contact=c, time_s=t),
        "contact as floats": _npz_bytes(samples=s, contact=c.astype(float), time_s=t),
        "objects pickled": _npz_bytes(samples=s.astype(object), contact=c, time_s=t),
        "a nan sample": _npz_bytes(samples=nan, contact=c, time_s=t),
        "an unphysical sample": _npz_bytes(samples=far, contact=c, time_s=t),
        "times shifted": _npz_bytes(samples=s, contact=c, time_s=t + 1.0),
        "a terabyte header": huge.getvalue(),
    }


def test_every_damaged_samples_file_is_a_dataset_error_naming_it(dataset):
    path = dataset / "objects" / BOX / "samples.npz"
    raw = path.read_bytes()
    with np.load(path) as z:
        good = {k: z[k] for k in z.files}
    for name, data in _bad_samples(good, raw).items():
        path.write_bytes(data)
        with pytest.raises(DatasetError) as info:
            open_dataset(dataset).load(BOX)
        assert str(path) in str(info.value), name
        assert path.read_bytes() == data


def test_a_samples_file_that_is_a_folder_is_a_dataset_error(dataset):
    path = dataset / "objects" / BOX / "samples.npz"
    path.unlink()
    path.mkdir()
    with pytest.raises(DatasetError, match="not a regular file"):
        open_dataset(dataset).load(BOX)


@settings(max_examples=40)
@given(position=st.floats(0.0, 1.0), value=st.integers(0, 255), which=st.sampled_from([0, 1, 2]))
def test_any_byte_changed_in_any_document_loads_or_is_one_dataset_error(
    made, tmp_path_factory, position, value, which
):
    # The readers are total: whatever one byte becomes, the object loads as it was
    # written or the loader raises a DatasetError naming the file — nothing else.
    copy = tmp_path_factory.mktemp("byte") / "ds"
    shutil.copytree(made, copy)
    path = [
        copy / "manifest.json",
        copy / "objects" / BOX / "object.json",
        copy / "objects" / BOX / "samples.npz",
    ][which]
    data = bytearray(path.read_bytes())
    data[min(int(position * len(data)), len(data) - 1)] = value
    path.write_bytes(bytes(data))
    try:
        ds = open_dataset(copy)
        logs = [ds.load(oid) for oid in ds.object_ids]
    except DatasetError as exc:
        assert str(path) in str(exc)
        return
    for log in logs:
        assert log.samples.shape[1:] == (301, 2, len(FIELDS)) and np.isfinite(log.samples).all()


# -- the demo's pictures ----------------------------------------------------------------


def _pushed_both_ways(moved_m: float) -> ObjectLog:
    """Two runs on face 0 down: the object pushed +moved_m, then -moved_m along x."""
    n = 301
    time_s = np.arange(n) * 0.05
    samples = np.zeros((2, n, 2, len(FIELDS)))
    samples[:, :, :, 9] = 1.0  # qw
    ramp = np.clip((time_s - 5.0) / 10.0, 0.0, 1.0)
    samples[0, :, 1, 0] = moved_m * ramp
    samples[1, :, 1, 0] = -moved_m * ramp
    start = {
        "object_orientation_xyzw": (0.0, 0.0, 0.0, 1.0),
        "object_position_m": (0.0, 0.0, 0.05),
        "robot_xy_m": (0.2, 0.0),
        "robot_yaw_rad": np.pi,
        "face_normal_xy": (1.0, 0.0),
        "face_width_m": 0.1,
        "offset_m": 0.0,
    }
    geometry = [RunGeometry(i, 0, out, 0, **start) for i, out in enumerate((0, 2))]
    spec = {"kind": "box", "mass_kg": 0.2, "bbox_half_extents_m": [0.05, 0.05, 0.05]}
    return ObjectLog("synthetic", spec, geometry, time_s, samples, np.zeros((2, n), bool), {}, 5.0)


def test_panel_titles_show_how_far_the_object_moved_not_a_cancelling_mean():
    from sim_hw.plots import object_figure, panel_title

    log = _pushed_both_ways(0.3)
    title = panel_title(log, 0)
    assert "median 0.300 m" in title and "max 0.300 m" in title
    assert "mean" not in title
    fig = object_figure(log)
    assert [ax.get_title() for ax in fig.axes] == [title]


def test_the_object_displacements_are_the_protocols_own(made):
    log = open_dataset(made).load(BOX)
    moved = log.object_displacements_m()
    assert len(moved) == 2 and moved.max() > 0.01  # the box is pushed
    assert float(np.median(moved)) == pytest.approx(log.summary["median_displacement_m"])
    assert float(moved.max()) == pytest.approx(log.summary["max_displacement_m"])
