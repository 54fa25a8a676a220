"""The interaction dataset: generator (sim_hw/dataset.py), on-disk format and loader
(onboard/dataset.py), and its MCAP form (onboard/recording/).

A reduced protocol (2 runs per object) keeps every generation down to about a second.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from onboard.dataset import FORMAT_VERSION, DatasetError, open_dataset
from onboard.errors import ConfigError, OutputError
from onboard.objects import ObjectSpec, catalogue
from onboard.physics import PhysicsConfig
from onboard.protocol import FIELDS, ProtocolConfig, run_protocol
from onboard.recording import read_info, read_messages
from sim_hw.dataset import generate

SMALL = ProtocolConfig(down_faces=(0,), out_faces=(0, 1), offsets=(0.0,))
IDS = ["prim-box-0000", "prim-sphere-0000"]


def _cube_obj(edge_m: float) -> str:
    """An OBJ cube with outward faces and the given edge length."""
    corners = [(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)]
    order = [0, 1, 3, 2, 4, 5, 7, 6]  # counter-clockwise around each square
    vs = [f"v {x * edge_m} {y * edge_m} {z * edge_m}" for x, y, z in (corners[i] for i in order)]
    faces = ["f 1 4 3 2", "f 5 6 7 8", "f 1 2 6 5", "f 2 3 7 6", "f 3 4 8 7", "f 4 1 5 8"]
    return "\n".join(vs + faces) + "\n"


def _generate(out: Path, **kwargs):
    kwargs.setdefault("n_objects", 2)
    kwargs.setdefault("config", SMALL)
    return generate("primitive", out, progress=False, **kwargs)


def _mtimes(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under root with its inode and modification time (a rewrite changes one)."""
    return {
        str(p.relative_to(root)): (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in root.rglob("*")
        if p.is_file()
    }


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "prim2"
    report = _generate(out)
    assert report.objects_done == 2 and not report.failures
    return out


@pytest.fixture(scope="module")
def manifest(dataset_dir) -> dict:
    return json.loads((dataset_dir / "manifest.json").read_text())


# -- manifest and files -----------------------------------------------------------------


def test_manifest_records_protocol_parameters_objects_versions_seed_and_failures(manifest):
    assert manifest["format_version"] == FORMAT_VERSION
    assert manifest["set"] == "primitive"
    assert manifest["seed"] == 0
    assert manifest["objects_requested"] == 2
    proto = manifest["protocol"]
    assert proto["start_gap_m"] == 0.03
    assert proto["still_s"] == 5.0
    assert proto["duration_s"] == 15.0
    assert proto["sample_period_s"] == 0.05
    assert proto["wheel_rad_s"] == 2.0
    assert proto["n_runs"] == 2
    assert proto["n_samples"] == 301
    assert proto["physics"]["timestep_s"] == pytest.approx(0.005)
    assert (proto["down_faces"], proto["out_faces"], proto["offsets"]) == ([0], [0, 1], [0.0])
    assert manifest["robot"]["variant"] == "epuck1"
    assert manifest["robot"]["mass_kg"] == 0.15
    assert {"onboard", "python", "numpy", "pybullet_api"} <= set(manifest["versions"])
    assert [o["object_id"] for o in manifest["objects"]] == IDS
    assert all(o["status"] == "done" for o in manifest["objects"])
    assert manifest["failures"] == []


def test_object_json_records_spec_geometry_and_summary(dataset_dir):
    specs = {s.object_id: s for s in catalogue("primitive", 2, 0)}
    for oid in IDS:
        meta = json.loads((dataset_dir / "objects" / oid / "object.json").read_text())
        assert ObjectSpec.from_dict(meta["spec"]) == specs[oid]
        assert meta["protocol"]["start_gap_m"] == 0.03
        assert [g["run_index"] for g in meta["geometry"]] == [0, 1]
        assert meta["summary"]["n_runs"] == 2
        assert meta["robot"] == "epuck1"


def test_each_run_is_written_as_robot_object_and_both_csv_plus_contacts(dataset_dir):
    one = ["t_s", *FIELDS]
    both = ["t_s"] + [f"{b}_{f}" for b in ("robot", "object") for f in FIELDS]
    ds = open_dataset(dataset_dir)
    # The robot touches the box in both runs, so the contact lists are not all empty.
    assert ds.load("prim-box-0000").contact.any(axis=1).all()
    for oid in IDS:
        log = ds.load(oid)
        runs_dir = dataset_dir / "objects" / oid / "runs"
        assert len(list(runs_dir.glob("*.csv"))) == 4 * 2
        for r in range(2):
            stem = runs_dir / f"r{r:03d}"
            for form, header, body_cols in (
                ("robot", one, log.samples[r, :, 0]),
                ("object", one, log.samples[r, :, 1]),
                ("both", both, log.samples[r].reshape(301, -1)),
            ):
                path = Path(f"{stem}_{form}.csv")
                assert path.read_text().splitlines()[0].split(",") == header
                data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
                assert data.shape == (301, len(header))
                np.testing.assert_allclose(data[:, 0], log.time_s, atol=1e-9)
                np.testing.assert_allclose(data[:, 1:], body_cols, rtol=1e-8, atol=1e-12)
            contacts = Path(f"{stem}_contacts.csv")
            assert contacts.read_text().splitlines()[0] == "sample,t_s"
            c = np.loadtxt(contacts, delimiter=",", skiprows=1, ndmin=2).reshape(-1, 2)
            np.testing.assert_array_equal(c[:, 0].astype(int), np.flatnonzero(log.contact[r]))
            np.testing.assert_allclose(c[:, 1], log.time_s[log.contact[r]], atol=1e-3)


def test_mcap_holds_the_same_numbers_as_the_npz(dataset_dir):
    ds = open_dataset(dataset_dir)
    for oid in IDS:
        log = ds.load(oid)
        msgs = list(read_messages(dataset_dir / "objects" / oid / "protocol.mcap"))
        by_topic: dict[str, list] = {}
        for m in msgs:
            by_topic.setdefault(m.topic, []).append(m)
        assert [m.payload["run"] for m in by_topic["/protocol/run"]] == [0, 1]
        for body, topic in enumerate(("/protocol/robot", "/protocol/object")):
            assert by_topic[topic][0].schema_name == "onboard.BodyState"
            got = np.zeros_like(log.samples[:, :, body])
            for m in by_topic[topic]:
                pl = m.payload
                row = got[pl["run"], pl["sample"]]
                row[0:3] = pl["position_m"]
                row[3:6] = pl["euler_xyz_rad"]
                row[6:10] = pl["quaternion_xyzw"]
                row[10:13] = pl["linear_velocity_m_s"]
                row[13:16] = pl["angular_velocity_rad_s"]
                # Protocol time: run r's sample at t is logged at r · 15 s + t.
                assert m.log_time_ns == round((pl["run"] * 15.0 + pl["t_s"]) * 1e9)
            assert len(by_topic[topic]) == 2 * 301
            np.testing.assert_array_equal(got, log.samples[:, :, body])
        contacts = {
            (m.payload["run"], m.payload["sample"]) for m in by_topic.get("/protocol/contact", [])
        }
        assert contacts == {(int(r), int(i)) for r, i in zip(*np.nonzero(log.contact), strict=True)}


def test_the_mcap_registers_each_message_type_once_with_its_schema(dataset_dir):
    from onboard.messages.schemas import from_payload, json_schema
    from onboard.messages.types import BodyState, Contact, ProtocolRun
    from onboard.recording.writer import schema_bytes

    for oid in IDS:
        info = read_info(dataset_dir / "objects" / oid / "protocol.mcap")
        assert info.profile == "onboard.protocol" and info.complete
        assert {s.name: s.data for s in info.schemas} == {
            "onboard.ProtocolRun": schema_bytes(json_schema(ProtocolRun)),
            "onboard.BodyState": schema_bytes(json_schema(BodyState)),
            "onboard.Contact": schema_bytes(json_schema(Contact)),
        }
        assert len(info.schemas) == 3  # BodyState once, for both bodies
        topics = {c.topic: c.schema_name for c in info.channels}
        assert topics == {
            "/protocol/run": "onboard.ProtocolRun",
            "/protocol/robot": "onboard.BodyState",
            "/protocol/object": "onboard.BodyState",
            "/protocol/contact": "onboard.Contact",
        }
        types = {"onboard.ProtocolRun": ProtocolRun, "onboard.BodyState": BodyState}
        types["onboard.Contact"] = Contact
        for m in read_messages(dataset_dir / "objects" / oid / "protocol.mcap"):
            from_payload(types[m.schema_name], m.payload)  # every payload fits its schema


def test_loader_round_trip_equals_run_protocol_output(dataset_dir):
    ds = open_dataset(dataset_dir)
    assert ds.object_ids == IDS
    assert len(ds) == 2
    assert ds.failures == []
    for spec in catalogue("primitive", 2, 0):
        log = ds.load(spec.object_id)
        direct = run_protocol(spec, SMALL)
        np.testing.assert_array_equal(log.samples, direct.samples_array())
        np.testing.assert_array_equal(log.contact, direct.contact_array())
        np.testing.assert_array_equal(log.time_s, direct.runs[0].time_s)
        assert log.geometry == [r.geometry for r in direct.runs]
        assert log.field_index("qw") == FIELDS.index("qw")
    assert [log.object_id for log in ds] == IDS


# -- resuming and determinism -----------------------------------------------------------


def test_second_generate_skips_finished_objects_without_rewriting_them(tmp_path):
    out = tmp_path / "resume"
    _generate(out)
    objects_before = _mtimes(out / "objects")
    again = _generate(out)
    assert again.objects_skipped == 2
    assert again.objects_done == 2
    assert again.failures == []
    assert _mtimes(out / "objects") == objects_before
    # Growing the set keeps the finished objects and adds the new one.
    grown = _generate(out, n_objects=3)
    assert (grown.objects_skipped, grown.objects_done, grown.objects_total) == (2, 3, 3)
    assert {k: v for k, v in _mtimes(out / "objects").items() if k in objects_before} == (
        objects_before
    )
    assert open_dataset(out).object_ids == [*IDS, "prim-box-0001"]


def test_an_unfinished_object_folder_is_redone_on_resume(tmp_path):
    out = tmp_path / "interrupted"
    _generate(out, n_objects=1)
    (out / "objects" / "prim-box-0000" / "object.json").unlink()
    report = _generate(out, n_objects=1)
    assert (report.objects_skipped, report.objects_done) == (0, 1)
    assert (out / "objects" / "prim-box-0000" / "object.json").exists()


def test_two_workers_give_the_same_samples_as_one(dataset_dir, tmp_path):
    out = tmp_path / "two-workers"
    report = _generate(out, workers=2)
    assert report.objects_done == 2
    one, two = open_dataset(dataset_dir), open_dataset(out)
    assert two.object_ids == one.object_ids
    for oid in IDS:
        np.testing.assert_array_equal(two.load(oid).samples, one.load(oid).samples)
        np.testing.assert_array_equal(two.load(oid).contact, one.load(oid).contact)


# -- bad input --------------------------------------------------------------------------


def test_unknown_set_name_is_a_config_error_naming_the_set(tmp_path):
    with pytest.raises(ConfigError, match="nope"):
        generate("nope", tmp_path / "x", n_objects=1, config=SMALL, progress=False)


def test_unwritable_output_folder_is_an_output_error_naming_the_path(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "dataset"
    with pytest.raises(OutputError) as info:
        _generate(out, n_objects=1)
    assert str(out) in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "what"), [({"workers": 0}, "workers"), ({"n_objects": 0}, "objects")]
)
def test_nonsense_counts_are_config_errors(tmp_path, kwargs, what):
    with pytest.raises(ConfigError, match=what):
        _generate(tmp_path / "x", **kwargs)


def test_broken_and_oversized_user_objs_are_listed_as_failures_while_the_rest_finish(tmp_path):
    broken = tmp_path / "broken.obj"
    broken.write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    huge = tmp_path / "huge.obj"  # a 3 m cube: cannot fit the 1 m arena with a robot
    huge.write_text(_cube_obj(3.0))
    out = tmp_path / "user"
    report = _generate(out, n_objects=1, user_objs=[str(broken), str(huge)])
    assert report.objects_done == 1
    assert report.objects_total == 2
    by_stage = {f["stage"]: f for f in report.failures}
    assert set(by_stage) == {"load", "protocol"}
    assert by_stage["load"]["object_id"] == str(broken)
    assert "huge" in by_stage["protocol"]["object_id"]
    assert "arena" in by_stage["protocol"]["error"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["failures"] == report.failures
    status = {o["object_id"]: o["status"] for o in manifest["objects"]}
    assert status["prim-box-0000"] == "done"
    assert status[by_stage["protocol"]["object_id"]] == "failed"
    ds = open_dataset(out)
    assert ds.object_ids == ["prim-box-0000"]
    assert len(ds.failures) == 2


def test_a_timestep_that_does_not_divide_the_sample_period_is_rejected_up_front(tmp_path):
    bad = ProtocolConfig(physics=PhysicsConfig(timestep_s=0.03), down_faces=(0,), offsets=(0.0,))
    out = tmp_path / "bad-timestep"
    with pytest.raises(ConfigError, match="sample period"):
        _generate(out, n_objects=1, config=bad)
    assert not (out / "manifest.json").exists()


def test_reopening_a_folder_with_other_protocol_parameters_is_a_config_error(dataset_dir):
    other = ProtocolConfig(start_gap_m=0.05, down_faces=(0,), out_faces=(0, 1), offsets=(0.0,))
    before = _mtimes(dataset_dir)
    with pytest.raises(ConfigError, match="protocol"):
        _generate(dataset_dir, config=other)
    with pytest.raises(ConfigError, match="seed"):
        _generate(dataset_dir, seed=1)
    with pytest.raises(ConfigError, match="robot"):
        _generate(dataset_dir, robot_variant="epuck2")
    assert _mtimes(dataset_dir) == before


def test_open_dataset_on_a_folder_without_manifest_is_a_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match="manifest"):
        open_dataset(tmp_path)


def test_open_dataset_on_another_format_version_is_a_dataset_error(dataset_dir, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(dataset_dir, copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["format_version"] = FORMAT_VERSION + 1
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="format version"):
        open_dataset(copy)
    (copy / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="JSON"):
        open_dataset(copy)


def test_loading_an_object_that_is_not_finished_is_a_dataset_error(dataset_dir):
    with pytest.raises(DatasetError, match="not finished"):
        open_dataset(dataset_dir).load("prim-box-0099")


def test_png_draws_each_finished_object_from_its_logs(tmp_path):
    rep = generate(
        "primitive",
        tmp_path / "ds",
        n_objects=2,
        config=SMALL,
        csv=False,
        mcap=False,
        png=True,
        progress=False,
    )
    assert rep.objects_done == 2 and not rep.failures
    for oid in ("prim-box-0000", "prim-sphere-0000"):
        png = tmp_path / "ds" / "objects" / oid / "trajectories.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
