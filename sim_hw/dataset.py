"""``sim-hw dataset``: the object-interaction dataset of thesis §4.3.

Runs the protocol (:mod:`onboard.protocol`) on every object of a catalogue set in
worker processes and writes the logs in the format of :mod:`onboard.dataset`.

* Resumable: an object whose ``object.json`` exists is skipped; the manifest is
  rewritten atomically after every object, so an interrupted run loses at most the
  objects in flight.
* Deterministic: an object's logs depend only on its spec and the protocol parameters
  (each object is simulated in a fresh physics world), not on the number of workers
  or the order in which they finish.
* Bad objects do not stop the run: an object that fails to load or to simulate is
  listed under ``failures`` in the manifest with its error, and the others carry on.
  Bad *inputs* stop it before anything is simulated or written: a missing ``--obj``
  file, a start gap that leaves no room in the arena, a damaged manifest in the folder
  (which is left as it is).
* Finished work stays visible: a run with fewer objects (a smaller ``--objects``, or
  without an ``--obj`` given before) on a folder keeps the finished objects it does not
  ask for in the manifest, after its own, so the loader still sees them;
  ``objects_requested`` is then the largest count any run on the folder asked for.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from onboard import __version__
from onboard.dataset import (
    FORMAT_VERSION,
    MANIFEST,
    OBJECT_JSON,
    OBJECTS_DIR,
    ObjectLog,
    read_manifest,
    write_object,
)
from onboard.epuck import EPuckSpec, epuck_spec
from onboard.errors import ConfigError, ObjectLoadError, OnboardError, OutputError
from onboard.objects import ObjectSpec, catalogue, import_obj
from onboard.protocol import ProtocolConfig, run_protocol

__all__ = ["MAX_OBJECTS", "DatasetReport", "generate", "max_start_gap_m"]

# More objects than anyone can simulate (about 10 s and 45 MB each): a larger --objects
# is a typo, and building its catalogue alone would take the machine's memory.
MAX_OBJECTS = 100_000


@dataclass(frozen=True)
class DatasetReport:
    out_dir: str
    set_name: str
    objects_total: int  # objects the manifest lists
    objects_done: int  # of those, finished
    objects_skipped: int  # finished before this run
    failures: list[dict[str, Any]]
    wall_s: float
    objects_kept: int = 0  # finished earlier, not asked for by this run, kept listed

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _versions() -> dict[str, str]:
    import numpy
    import pybullet

    return {
        "onboard": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pybullet_api": str(pybullet.getAPIVersion()),
    }


def _check_writable(out: Path) -> None:
    try:
        (out / OBJECTS_DIR).mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise OutputError(
            f"cannot write the dataset here ({exc.strerror or exc})",
            subject=str(out),
            hint="choose a folder you can write to with --out",
        ) from None


def max_start_gap_m(config: ProtocolConfig, robot: EPuckSpec) -> float:
    """The largest start gap that leaves room in the arena for the robot and its drive
    (the bound :func:`onboard.protocol.run_protocol` checks, for an object of no size)."""
    drive_m = config.wheel_rad_s * robot.wheel_radius_m * (config.duration_s - config.still_s)
    return config.arena_half_size_m - 2.0 * robot.body_radius_m - drive_m


def _check_start_gap(config: ProtocolConfig, robot: EPuckSpec) -> None:
    # Checked once here, not per object: a gap past the arena fails every object in turn.
    gap, top = config.start_gap_m, max_start_gap_m(config, robot)
    if math.isfinite(gap) and 0.0 < gap < top:
        return
    what = (
        "the robot must start outside the object"
        if not gap > 0.0
        else "leaves no room in the arena for the robot and its drive"
    )
    raise ConfigError(
        f"{gap:g} m: {what}",
        subject="--start-gap-m",
        hint=f"give a gap above 0 and below {top:.3f} m (arena half size "
        f"{config.arena_half_size_m:g} m)",
    )


def _check_user_objs(paths: Sequence[str]) -> None:
    """Every --obj names a readable file: a typo is refused before hours of simulation
    (what is in the file is checked by import_obj; a bad mesh is a listed failure)."""
    for path in paths:
        p = Path(path)
        if p.is_file() and os.access(p, os.R_OK):
            continue
        why = "no such file" if not p.exists() else "not a readable file"
        hint = "give the path of an OBJ mesh"
        if str(path).startswith("~"):
            hint += " (the shell does not expand ~ inside quotes or after --obj=)"
        raise ObjectLoadError(why, subject=str(path), hint=hint)


def _work(
    spec: ObjectSpec,
    config: ProtocolConfig,
    robot: EPuckSpec,
    out: str,
    csv: bool,
    mcap: bool,
    png: bool,
) -> dict[str, Any]:
    """One object in a worker process. Returns a result record; never raises."""
    t0 = time.perf_counter()
    try:
        result = run_protocol(spec, config, robot)
        sim_s = time.perf_counter() - t0
        folder = write_object(
            out,
            spec.to_dict(),
            result,
            csv=csv,
            mcap=mcap,
            extra={"robot": robot.variant},
        )
        if png:
            from sim_hw.plots import plot_object

            plot_object(ObjectLog.from_result(spec.to_dict(), result), folder / "trajectories.png")
        return {
            "object_id": spec.object_id,
            "ok": True,
            "simulate_s": round(sim_s, 3),
            "total_s": round(time.perf_counter() - t0, 3),
        }
    except OnboardError as exc:
        return {"object_id": spec.object_id, "ok": False, "error": str(exc)}
    except Exception as exc:  # a worker must report, not die: the run carries on
        return {
            "object_id": spec.object_id,
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
        }


def _write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, out / MANIFEST)


def _requested(old: int | None, new: int | None) -> int | None:
    """The larger of two --objects counts; None (the whole set) is the largest."""
    return None if old is None or new is None else max(old, new)


def generate(
    set_name: str,
    out_dir: str | Path,
    *,
    n_objects: int | None = None,
    workers: int = 1,
    seed: int = 0,
    config: ProtocolConfig | None = None,
    robot_variant: str = "epuck1",
    user_objs: Sequence[str] = (),
    csv: bool = True,
    mcap: bool = True,
    png: bool = False,
    progress: bool = True,
) -> DatasetReport:
    """Generate (or resume) a dataset; see the module docstring."""
    t_start = time.perf_counter()
    cfg = config or ProtocolConfig()
    robot = epuck_spec(robot_variant)
    if workers < 1:
        raise ConfigError(f"{workers} workers", subject="--workers", hint="use 1 or more")
    if n_objects is not None and not 1 <= n_objects <= MAX_OBJECTS:
        raise ConfigError(
            f"{n_objects} objects", subject="--objects", hint=f"use 1 to {MAX_OBJECTS}"
        )
    if seed < 0:  # the catalogue's generators take none
        raise ConfigError(f"{seed}", subject="--seed", hint="use a seed of 0 or more")
    if png:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--png needs matplotlib, which is not installed",
                subject="--png",
                hint="pip install 'onboard[research]', or leave out --png",
            ) from None
    _check_start_gap(cfg, robot)  # before validate(): its message names the flag
    cfg.validate()
    _check_user_objs(user_objs)
    specs = list(catalogue(set_name, n_objects, seed))
    out = Path(out_dir)

    params = {
        "format_version": FORMAT_VERSION,
        "set": set_name,
        "seed": seed,
        "objects_requested": n_objects,
        "protocol": cfg.to_dict(),
        "robot": robot.__dict__ | {"ir_angles_rad": list(robot.ir_angles_rad)},
    }
    mpath = out / MANIFEST
    old: dict[str, Any] | None = None
    if mpath.exists() or mpath.is_symlink():
        # Read and compared before anything is written: a damaged or foreign manifest
        # stops the run and stays as it is.
        old = read_manifest(
            mpath,
            remedy="move the file away (the finished objects stay in objects/) or choose "
            "another --out",
        )
        for key in ("format_version", "set", "seed", "protocol", "robot"):
            if json.dumps(old.get(key), sort_keys=True) != json.dumps(
                json.loads(json.dumps(params[key])), sort_keys=True
            ):
                raise ConfigError(
                    f"the folder holds a dataset made with another {key}",
                    subject=str(mpath),
                    hint="resume with the same parameters, or choose another --out",
                )
        params["objects_requested"] = _requested(old.get("objects_requested"), n_objects)
    _check_writable(out)

    failures: list[dict[str, Any]] = []
    for path in user_objs:
        try:
            spec = import_obj(path)
        except OnboardError as exc:
            failures.append({"object_id": str(path), "stage": "load", "error": str(exc)})
            continue
        if all(s.object_id != spec.object_id for s in specs):  # the same file given twice
            specs.append(spec)

    def finished(object_id: str) -> bool:
        return (out / OBJECTS_DIR / object_id / OBJECT_JSON).exists()

    done_ids = {s.object_id for s in specs if finished(s.object_id)}
    todo = [s for s in specs if s.object_id not in done_ids]
    records: dict[str, dict[str, Any]] = {}
    kept: list[dict[str, Any]] = []  # finished objects of earlier runs this run leaves out
    wanted = {s.object_id for s in specs}
    for o in old["objects"] if old is not None else []:
        if o["object_id"] in done_ids:
            records[o["object_id"]] = o
        elif o["object_id"] not in wanted and finished(o["object_id"]):
            kept.append({**o, "status": "done"})

    def manifest() -> dict[str, Any]:
        objs = []
        for s in specs:
            rec = records.get(s.object_id, {})
            status = "done" if s.object_id in done_ids else rec.get("status", "pending")
            objs.append(
                {
                    "object_id": s.object_id,
                    "status": status,
                    "kind": s.kind,
                    "set": s.set_name,
                    "mass_kg": s.mass_kg,
                    **{k: v for k, v in rec.items() if k not in ("object_id", "status")},
                }
            )
        return {
            **params,
            "versions": _versions(),
            "generator": "sim-hw dataset",
            "objects": objs + kept,
            "failures": failures,
            "updated_unix_s": round(time.time(), 3),
        }

    _write_manifest(out, manifest())
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(specs), initial=len(done_ids), unit="obj", desc=f"{set_name}", file=sys.stderr
        )

    def finish(rec: dict[str, Any]) -> None:
        oid = rec["object_id"]
        if rec["ok"]:
            done_ids.add(oid)
            records[oid] = {
                "status": "done",
                "simulate_s": rec["simulate_s"],
                "total_s": rec["total_s"],
            }
        else:
            records[oid] = {"status": "failed"}
            failures.append({"object_id": oid, "stage": "protocol", "error": rec["error"]})
        _write_manifest(out, manifest())
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failed=len(failures))

    try:
        if workers == 1 or len(todo) <= 1:
            for s in todo:
                finish(_work(s, cfg, robot, str(out), csv, mcap, png))
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                pending: set[Future] = {
                    pool.submit(_work, s, cfg, robot, str(out), csv, mcap, png) for s in todo
                }
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in finished:
                        finish(f.result())
    finally:
        if bar is not None:
            bar.close()
    return DatasetReport(
        out_dir=str(out),
        set_name=set_name,
        objects_total=len(specs) + len(kept),
        objects_done=len(done_ids) + len(kept),
        objects_skipped=len(specs) - len(todo) + len(kept),
        failures=failures,
        wall_s=round(time.perf_counter() - t_start, 3),
        objects_kept=len(kept),
    )
