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
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.errors import OnboardError
from onboard.manifest import read_versioned_json
from onboard.messages.schemas import json_schema, message_info, to_payload
from onboard.messages.types import BodyState, Contact, ProtocolRun, ProtocolRunGeometry
from onboard.protocol import FIELDS, ObjectProtocolResult, RunGeometry

if TYPE_CHECKING:
    from onboard.recording import McapRecorder

__all__ = [
    "FORMAT_VERSION",
    "Dataset",
    "DatasetError",
    "ObjectLog",
    "open_dataset",
    "write_object",
]

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
OBJECTS_DIR = "objects"
OBJECT_JSON = "object.json"
SAMPLES_NPZ = "samples.npz"
MCAP_FILE = "protocol.mcap"

_BODIES = ("robot", "object")


class DatasetError(OnboardError):
    """A dataset folder is missing, incomplete or of another format."""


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

    def field_index(self, name: str) -> int:
        return FIELDS.index(name)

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
        )


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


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
    _atomic_write_text(tmp / OBJECT_JSON, json.dumps(doc, indent=1))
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


class Dataset:
    """A dataset folder opened for reading."""

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = root
        self.manifest = manifest

    @property
    def object_ids(self) -> list[str]:
        """Finished objects, in manifest order (objects that failed are absent)."""
        ids = [o["object_id"] for o in self.manifest.get("objects", [])]
        return [i for i in ids if (self.root / OBJECTS_DIR / i / OBJECT_JSON).exists()]

    @property
    def failures(self) -> list[dict[str, Any]]:
        return list(self.manifest.get("failures", []))

    def object_dir(self, object_id: str) -> Path:
        return self.root / OBJECTS_DIR / object_id

    def load(self, object_id: str) -> ObjectLog:
        d = self.object_dir(object_id)
        meta_path = d / OBJECT_JSON
        if not meta_path.exists():
            raise DatasetError(
                "object not in the dataset or not finished",
                subject=str(meta_path),
                hint="run `sim-hw dataset` again on this folder to finish it",
            )
        meta = json.loads(meta_path.read_text())
        with np.load(d / SAMPLES_NPZ) as z:
            samples, contact, time_s = z["samples"], z["contact"], z["time_s"]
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
        )

    def __iter__(self) -> Iterator[ObjectLog]:
        for oid in self.object_ids:
            yield self.load(oid)

    def __len__(self) -> int:
        return len(self.object_ids)


def open_dataset(path: str | Path) -> Dataset:
    """Open a dataset folder written by ``sim-hw dataset``; checks its format version."""
    root = Path(path)
    manifest = read_versioned_json(
        root / MANIFEST,
        version=FORMAT_VERSION,
        error=DatasetError,
        kind="dataset manifest",
        remedy="generate the dataset with this version: sim-hw dataset --set SET --out DIR",
    )
    return Dataset(root, manifest)
