"""The object-interaction dataset on disk: its format, its writer and its loader.

One definition of the format (thesis §4.3) used by the generator (``sim-hw dataset``)
and by everything that reads a dataset back (``onboard recall ...``)::

    DIR/manifest.json                  protocol parameters, objects, versions, seeds,
                                       failures (written by the generator)
    DIR/objects/<object_id>/
        object.json                    the object's spec, its runs' start geometry and
                                       a summary; written last: its presence marks the
                                       object finished (resumable generation)
        samples.npz                    samples[run, sample, body, field], contact[run,
                                       sample], time_s[sample]: what the loader reads
        protocol.mcap                  the same logs as MCAP (msgpack + jsonschema)
        runs/rNNN_robot.csv            the thesis' three forms of each log ...
        runs/rNNN_object.csv
        runs/rNNN_both.csv
        runs/rNNN_contacts.csv         ... and the list of contact time steps

CSV columns: ``t_s`` then the 16 fields of :data:`onboard.protocol.FIELDS` per body
(prefixed ``robot_`` / ``object_`` in the "both" form). Contacts: ``sample,t_s``.
In the MCAP, run r's sample at time t is logged at ``r · duration + t`` ("protocol time").

Reading trusts no byte: one validator per document — :func:`read_manifest`,
:func:`read_object_json`, :func:`read_samples` — used by every command that reads a
dataset (the loader, ``sim-hw dataset`` resuming a folder). Each returns the document as
the writer makes it or raises one :class:`DatasetError` naming the file: wrong JSON,
wrong types, object ids that are not plain folder names, arrays of another shape or
dtype than the object's record says, non-finite or unphysical samples, sample times
that are not the protocol's.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.errors import OnboardError
from onboard.manifest import count_in, finite_number, read_versioned_json, write_text_atomic
from onboard.messages.schemas import json_schema, message_info, to_payload
from onboard.messages.types import BodyState, Contact, ProtocolRun, ProtocolRunGeometry
from onboard.npz import ArraySpec, read_npz
from onboard.protocol import DOWN_FACES, FIELDS, OUT_FACES, ObjectProtocolResult, RunGeometry

if TYPE_CHECKING:
    from onboard.recording import McapRecorder

__all__ = [
    "FORMAT_VERSION",
    "Dataset",
    "DatasetError",
    "ObjectLog",
    "open_dataset",
    "read_manifest",
    "read_object_json",
    "read_samples",
    "valid_object_id",
    "write_object",
]

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
OBJECTS_DIR = "objects"
OBJECT_JSON = "object.json"
SAMPLES_NPZ = "samples.npz"
MCAP_FILE = "protocol.mcap"

_BODIES = ("robot", "object")

# Bounds of what the readers accept, far beyond any protocol (the full one logs 120 runs
# of 301 samples): they keep a damaged record from asking for gigabytes.
_MAX_RUNS = 10_000
_MAX_RUN_SAMPLES = 2_000_000  # runs × samples: 512 MB of float64 samples
# No logged position, angle, quaternion entry or velocity comes near this; a sample
# beyond it is damage, and would overflow the squares of the recall metric.
_MAX_ABS_SAMPLE = 1e6
_OBJECT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,199}")  # a plain folder name
_MANIFEST_REMEDY = "generate the dataset with this version: sim-hw dataset --set SET --out DIR"


class DatasetError(OnboardError):
    """A dataset folder is missing, incomplete, damaged or of another format."""


@dataclass(frozen=True)
class ObjectLog:
    """Everything recorded for one object, as arrays in run order."""

    object_id: str
    spec: dict[str, Any]
    geometry: list[RunGeometry]
    time_s: np.ndarray  # (n_samples,)
    samples: np.ndarray  # (n_runs, n_samples, 2, len(FIELDS)); body 0 robot, 1 object
    contact: np.ndarray  # (n_runs, n_samples) bool
    summary: dict[str, Any]
    still_s: float  # when the wheels start: the end of the protocol's still phase

    def field_index(self, name: str) -> int:
        return FIELDS.index(name)

    def object_displacements_m(self) -> np.ndarray:
        """Per run, the planar distance the object moved from the moment the wheels
        start to the end of the run (the summary's displacements)."""
        if not len(self.time_s):
            return np.zeros(len(self.samples))
        start = min(int(np.searchsorted(self.time_s, self.still_s - 1e-9)), len(self.time_s) - 1)
        moved = self.samples[:, -1, 1, :2] - self.samples[:, start, 1, :2]
        return np.hypot(moved[:, 0], moved[:, 1])

    @classmethod
    def from_result(cls, spec: dict[str, Any], result: ObjectProtocolResult) -> ObjectLog:
        """The log of a protocol run still in memory (what :func:`write_object` writes)."""
        return cls(
            object_id=result.object_id,
            spec=spec,
            geometry=[r.geometry for r in result.runs],
            time_s=result.runs[0].time_s if result.runs else np.zeros(0),
            samples=result.samples_array(),
            contact=result.contact_array(),
            summary=summarise(result),
            still_s=result.config.still_s,
        )


def _csv(path: Path, header: list[str], data: np.ndarray, fmt: str | list[str]) -> None:
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt=fmt)


def summarise(result: ObjectProtocolResult) -> dict[str, Any]:
    disp = np.array([r.object_displacement_m for r in result.runs])
    touched = np.array([bool(r.contact.any()) for r in result.runs])
    return {
        "n_runs": len(result.runs),
        "runs_touched": int(touched.sum()),
        "runs_moved_1cm": int((disp > 0.01).sum()),
        "median_displacement_m": float(np.median(disp)) if len(disp) else 0.0,
        "max_displacement_m": float(disp.max()) if len(disp) else 0.0,
        "runs_shared_settle": int(sum(r.shared_settle for r in result.runs)),
        "physics_steps": int(result.physics_steps),
    }


def write_object(
    out_dir: str | Path,
    spec_dict: dict[str, Any],
    result: ObjectProtocolResult,
    *,
    csv: bool = True,
    mcap: bool = True,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write one object's logs into ``out_dir/objects/<id>/`` atomically.

    Files go to a temporary folder that is renamed into place when complete, so an
    interrupted generator never leaves a half-written object that looks finished.
    """
    root = Path(out_dir) / OBJECTS_DIR
    final = root / result.object_id
    tmp = root / f".tmp-{result.object_id}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "runs").mkdir(parents=True)
    samples = result.samples_array()
    contact = result.contact_array()
    time_s = result.runs[0].time_s if result.runs else np.zeros(0)
    np.savez_compressed(tmp / SAMPLES_NPZ, samples=samples, contact=contact, time_s=time_s)
    if csv:
        _write_csvs(tmp / "runs", result, time_s)
    if mcap:
        _write_mcap(tmp / MCAP_FILE, result)
    doc = {
        "format_version": FORMAT_VERSION,
        "object_id": result.object_id,
        "spec": spec_dict,
        "protocol": result.config.to_dict(),
        "geometry": [g.__dict__ for g in (r.geometry for r in result.runs)],
        "shared_settle": [r.shared_settle for r in result.runs],
        "summary": summarise(result),
        **(extra or {}),
    }
    write_text_atomic(tmp / OBJECT_JSON, json.dumps(doc, indent=1))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


def _write_csvs(runs_dir: Path, result: ObjectProtocolResult, time_s: np.ndarray) -> None:
    head_one = ["t_s", *FIELDS]
    head_both = ["t_s"] + [f"{b}_{f}" for b in _BODIES for f in FIELDS]
    t = time_s[:, None]
    for r in result.runs:
        stem = f"r{r.geometry.run_index:03d}"
        for b, name in enumerate(_BODIES):
            data = np.hstack([t, r.samples[:, b, :]])
            _csv(runs_dir / f"{stem}_{name}.csv", head_one, data, "%.9g")
        both = np.hstack([t, r.samples[:, 0, :], r.samples[:, 1, :]])
        _csv(runs_dir / f"{stem}_both.csv", head_both, both, "%.9g")
        idx = r.contact_sample_indices
        cdata = np.column_stack([idx, time_s[idx]]) if len(idx) else np.zeros((0, 2))
        _csv(runs_dir / f"{stem}_contacts.csv", ["sample", "t_s"], cdata, ["%d", "%.3f"])


def _body_state(run: int, i: int, t: float, row: np.ndarray) -> BodyState:
    v = row.tolist()
    return BodyState(
        run=run,
        sample=i,
        t_s=t,
        position_m=tuple(v[0:3]),
        euler_xyz_rad=tuple(v[3:6]),
        quaternion_xyzw=tuple(v[6:10]),
        linear_velocity_m_s=tuple(v[10:13]),
        angular_velocity_rad_s=tuple(v[13:16]),
    )


def _channel(rec: McapRecorder, topic: str, message_type: type) -> None:
    rec.channel(topic, message_info(message_type).name, json_schema(message_type))


def _write_mcap(path: Path, result: ObjectProtocolResult) -> None:
    """The protocol's logs as MCAP: bare msgpack payloads of the message types
    :class:`~onboard.messages.types.ProtocolRun`, ``BodyState`` and ``Contact`` (their
    JSON Schemas registered once per file)."""
    from onboard.recording import McapRecorder

    period_ns = round(result.config.duration_s * 1e9)
    with McapRecorder(path, profile="onboard.protocol") as rec:
        _channel(rec, "/protocol/run", ProtocolRun)
        for b in _BODIES:
            _channel(rec, f"/protocol/{b}", BodyState)
        _channel(rec, "/protocol/contact", Contact)
        for r in result.runs:
            run = r.geometry.run_index
            base = run * period_ns
            geometry = ProtocolRunGeometry(**r.geometry.__dict__)
            rec.write("/protocol/run", base, to_payload(ProtocolRun(run=run, geometry=geometry)))
            for i, t in enumerate(r.time_s.tolist()):
                ts = base + round(t * 1e9)
                for b, name in enumerate(_BODIES):
                    state = _body_state(run, i, t, r.samples[i, b])
                    rec.write(f"/protocol/{name}", ts, to_payload(state))
                if r.contact[i]:
                    contact = Contact(run=run, sample=i, t_s=t)
                    rec.write("/protocol/contact", ts, to_payload(contact))


# -- reading: one validator per document ---------------------------------------------------


def _numbers(v: object, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(finite_number(x) for x in v)


def valid_object_id(object_id: object) -> bool:
    """Whether ``object_id`` can name an object's folder: a plain name, no path."""
    return isinstance(object_id, str) and _OBJECT_ID.fullmatch(object_id) is not None


def read_manifest(path: str | Path, *, remedy: str = _MANIFEST_REMEDY) -> dict[str, Any]:
    """The dataset manifest at ``path`` as ``sim-hw dataset`` writes it, or a
    :class:`DatasetError` naming the file (``remedy`` is its hint)."""
    doc = read_versioned_json(
        path, version=FORMAT_VERSION, error=DatasetError, kind="dataset manifest", remedy=remedy
    )

    def bad(what: str) -> DatasetError:
        return DatasetError(f"dataset manifest: {what}", subject=str(path), hint=remedy)

    if not (isinstance(doc.get("set"), str) and doc["set"]):
        raise bad("'set' is not a set name")
    if not count_in(doc.get("seed"), -(2**63), 2**63):
        raise bad("'seed' is not an integer")
    requested = doc.get("objects_requested")
    if requested is not None and not count_in(requested, 1, 2**63):
        raise bad("'objects_requested' is neither null nor a positive integer")
    for key in ("protocol", "robot"):
        if not isinstance(doc.get(key), dict):
            raise bad(f"'{key}' is not an object")
    if not isinstance(doc["protocol"].get("physics", {}), dict):
        raise bad("'protocol.physics' is not an object")
    objects, failures = doc.get("objects"), doc.get("failures")
    if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
        raise bad("'objects' is not a list of objects")
    if not isinstance(failures, list) or not all(isinstance(f, dict) for f in failures):
        raise bad("'failures' is not a list of objects")
    seen: set[str] = set()
    for i, o in enumerate(objects):
        oid = o.get("object_id")
        if not valid_object_id(oid):
            raise bad(f"objects[{i}].object_id {oid!r} is not a plain object id")
        if oid in seen:
            raise bad(f"object {oid} is listed twice")
        if not isinstance(o.get("status"), str):
            raise bad(f"objects[{i}].status is not text")
        seen.add(oid)
    return doc


_GEOMETRY_FIELDS = {f.name for f in dataclasses.fields(RunGeometry)}
_GEOMETRY_VECTORS = {
    "object_orientation_xyzw": 4,
    "object_position_m": 3,
    "robot_xy_m": 2,
    "face_normal_xy": 2,
}
_GEOMETRY_INDICES = {
    "run_index": _MAX_RUNS - 1,
    "down_face": len(DOWN_FACES) - 1,
    "out_face": len(OUT_FACES) - 1,
    "offset_index": _MAX_RUNS - 1,
}


def _geometry_problem(g: object) -> str | None:
    """What is wrong with one run's start geometry as object.json records it, or None."""
    if not isinstance(g, dict) or set(g) != _GEOMETRY_FIELDS:
        return f"is not an object with the fields {sorted(_GEOMETRY_FIELDS)}"
    for name, top in _GEOMETRY_INDICES.items():
        if not count_in(g[name], 0, top):
            return f"{name} is not an index in 0..{top}"
    for name, n in _GEOMETRY_VECTORS.items():
        if not _numbers(g[name], n):
            return f"{name} is not {n} finite numbers"
    for name in _GEOMETRY_FIELDS - set(_GEOMETRY_INDICES) - set(_GEOMETRY_VECTORS):
        if not finite_number(g[name]):
            return f"{name} is not a finite number"
    return None


def read_object_json(path: str | Path, object_id: str) -> dict[str, Any]:
    """The record (``object.json``) of the finished object ``object_id`` as the writer
    makes it, or a :class:`DatasetError` naming the file."""
    remedy = (
        f"delete {Path(path).parent} and run `sim-hw dataset` again on this folder with the "
        "same parameters to redo the object"
    )
    doc = read_versioned_json(
        path, version=FORMAT_VERSION, error=DatasetError, kind="object record", remedy=remedy
    )

    def bad(what: str) -> DatasetError:
        return DatasetError(f"object record: {what}", subject=str(path), hint=remedy)

    if doc.get("object_id") != object_id:
        raise bad(f"object_id {doc.get('object_id')!r} is not its folder's, {object_id!r}")
    spec = doc.get("spec")
    if not isinstance(spec, dict):
        raise bad("'spec' is not an object")
    if not isinstance(spec.get("kind"), str):
        raise bad("spec.kind is not text")
    if not (finite_number(spec.get("mass_kg")) and spec["mass_kg"] > 0):
        raise bad("spec.mass_kg is not a positive number")
    half = spec.get("bbox_half_extents_m")
    if not (_numbers(half, 3) and all(h >= 0 for h in half)):
        raise bad("spec.bbox_half_extents_m is not 3 non-negative numbers")
    protocol = doc.get("protocol")
    if not isinstance(protocol, dict):
        raise bad("'protocol' is not an object")
    if not count_in(protocol.get("n_samples"), 1, _MAX_RUN_SAMPLES):
        raise bad("protocol.n_samples is not a positive count")
    for key in ("sample_period_s", "still_s"):
        if not (finite_number(protocol.get(key)) and protocol[key] >= 0):
            raise bad(f"protocol.{key} is not a non-negative number")
    if protocol["sample_period_s"] <= 0:
        raise bad("protocol.sample_period_s is not positive")
    geometry = doc.get("geometry")
    if not isinstance(geometry, list) or not 1 <= len(geometry) <= _MAX_RUNS:
        raise bad(f"'geometry' is not a list of 1 to {_MAX_RUNS} runs")
    if len(geometry) * protocol["n_samples"] > _MAX_RUN_SAMPLES:
        raise bad(f"{len(geometry)} runs of {protocol['n_samples']} samples: far too many")
    for i, g in enumerate(geometry):
        problem = _geometry_problem(g)
        if problem:
            raise bad(f"geometry[{i}] {problem}")
    if not isinstance(doc.get("summary"), dict):
        raise bad("'summary' is not an object")
    return doc


def read_samples(
    path: str | Path, *, n_runs: int, n_samples: int, sample_period_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``samples, contact, time_s`` of one object's ``samples.npz``, of the shapes its
    record gives (``n_runs`` runs of ``n_samples`` samples every ``sample_period_s``), or
    a :class:`DatasetError` naming the file."""
    remedy = (
        f"delete {Path(path).parent} and run `sim-hw dataset` again on this folder with the "
        "same parameters to redo the object"
    )
    arrays = read_npz(
        path,
        {
            "samples": ArraySpec("f", (n_runs, n_samples, len(_BODIES), len(FIELDS)), True),
            "contact": ArraySpec("b", (n_runs, n_samples)),
            "time_s": ArraySpec("f", (n_samples,), True),
        },
        error=DatasetError,
        kind="samples file",
        remedy=remedy,
    )
    samples = arrays["samples"].astype(np.float64, copy=False)
    time_s = arrays["time_s"].astype(np.float64, copy=False)
    if np.abs(samples).max(initial=0.0) > _MAX_ABS_SAMPLE:
        raise DatasetError(
            f"samples file: a sample beyond ±{_MAX_ABS_SAMPLE:g} is not a logged state",
            subject=str(path),
            hint=remedy,
        )
    if not np.allclose(time_s, np.arange(n_samples) * sample_period_s, rtol=0.0, atol=1e-6):
        raise DatasetError(
            f"samples file: time_s is not every {sample_period_s:g} s from 0, as the record says",
            subject=str(path),
            hint=remedy,
        )
    return samples, arrays["contact"], time_s


class Dataset:
    """A dataset folder opened for reading."""

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = root
        self.manifest = manifest

    @property
    def object_ids(self) -> list[str]:
        """Finished objects, in manifest order (objects that failed are absent)."""
        ids = [o["object_id"] for o in self.manifest["objects"]]
        return [i for i in ids if (self.root / OBJECTS_DIR / i / OBJECT_JSON).exists()]

    @property
    def failures(self) -> list[dict[str, Any]]:
        return list(self.manifest["failures"])

    def object_dir(self, object_id: str) -> Path:
        return self.root / OBJECTS_DIR / object_id

    def load(self, object_id: str) -> ObjectLog:
        """The finished object's log, its record and samples validated
        (:func:`read_object_json`, :func:`read_samples`)."""
        if not valid_object_id(object_id):
            raise DatasetError(
                "not an object id", subject=repr(object_id), hint="use one of object_ids"
            )
        d = self.object_dir(object_id)
        meta_path = d / OBJECT_JSON
        if not meta_path.exists():
            raise DatasetError(
                "object not in the dataset or not finished",
                subject=str(meta_path),
                hint="run `sim-hw dataset` again on this folder to finish it",
            )
        meta = read_object_json(meta_path, object_id)
        protocol = meta["protocol"]
        samples, contact, time_s = read_samples(
            d / SAMPLES_NPZ,
            n_runs=len(meta["geometry"]),
            n_samples=protocol["n_samples"],
            sample_period_s=protocol["sample_period_s"],
        )
        geometry = [
            RunGeometry(**{k: tuple(v) if isinstance(v, list) else v for k, v in g.items()})
            for g in meta["geometry"]
        ]
        return ObjectLog(
            object_id=object_id,
            spec=meta["spec"],
            geometry=geometry,
            time_s=time_s,
            samples=samples,
            contact=contact,
            summary=meta["summary"],
            still_s=float(protocol["still_s"]),
        )

    def __iter__(self) -> Iterator[ObjectLog]:
        for oid in self.object_ids:
            yield self.load(oid)

    def __len__(self) -> int:
        return len(self.object_ids)


def open_dataset(path: str | Path) -> Dataset:
    """Open a dataset folder written by ``sim-hw dataset``; checks its format version."""
    root = Path(path)
    return Dataset(root, read_manifest(root / MANIFEST))
