"""``onboard replay``: feed a run's recorded inputs back through the daemon's logic and
check that it decides the same.

A daemon run records what it started from (``/daemon/config``: configuration, arena and
object models, the experience memory as it was), every input in the order it processed
it (``/in/<key>``, and ``/daemon/tick`` on the system clock) and every decision
(``/decisions/<kind>``). A replay builds the same :class:`~onboard.daemon.node.
DaemonLogic` from the recorded start — no zenoh, no systemd, the recorded clock — with
one change: each search runs exactly the iterations the recorded one ran, instead of a
wall-clock budget (with the recorded seed, a search of N iterations is the same search
however long each took). It then compares the decisions one by one.

Left out of the comparison, because they measure the machine and not the logic: wall
times (``wall_s``, ``first_solution_s`` and the like), the time budget, and why a search
stopped (``deadline`` live, ``iterations`` in the replay). The replay never writes the
experience memory; the memory ids a clearance was saved under (which depend on what
the file held then) are not compared either. A recording cut by a crash (no summary)
is compared as far as it goes: its last inputs may have led to decisions it did not
live to record, so a replay that decides more than was recorded is still identical
(``truncated`` says so).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from onboard.daemon.config import DaemonConfig, config_from_dict
from onboard.daemon.node import DaemonLogic, PlanBudget
from onboard.epuck import epuck_spec
from onboard.errors import OnboardError
from onboard.messages.envelope import decode
from onboard.messages.errors import RefusedError
from onboard.obstruction.experience import ExperienceMemory
from onboard.obstruction.session import PlanningSession
from onboard.obstruction.world import ObstructionScene
from onboard.recording.reader import read_info, read_messages

__all__ = ["ReplayError", "ReplayReport", "replay"]

# Keys whose values measure the machine, not the logic (see the module docstring).
VOLATILE_KEYS = frozenset(
    {"wall_s", "first_solution_s", "elapsed_s", "budget_s", "stopped_by", "remembered", "time_s"}
)
_CONFIG = "/daemon/config"
_TICK = "/daemon/tick"
_LIVELINESS = "/daemon/liveliness"
_DECISIONS = "/decisions/"


class ReplayError(OnboardError):
    """A recording cannot be replayed (not a daemon run, damaged, models differ)."""


@dataclass
class ReplayReport:
    """What a replay found: ``identical`` when every decision matched."""

    files: list[str]
    robot_id: str
    inputs: int = 0
    recorded_decisions: int = 0
    replayed_decisions: int = 0
    identical: bool = False
    truncated: bool = False  # a file ends without its summary (a crash): a prefix is compared
    first_difference: dict[str, Any] | None = None
    kinds: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class _Collect:
    def __init__(self) -> None:
        self.decisions: list[tuple[str, dict[str, Any]]] = []

    def publish(self, key: str, body: Any) -> None:
        pass

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        self.decisions.append((kind, _comparable(doc)))

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None:
        pass


def _comparable(value: Any) -> Any:
    """``value`` as JSON gives it back, without the volatile keys."""
    if isinstance(value, dict):
        return {k: _comparable(v) for k, v in value.items() if k not in VOLATILE_KEYS}
    if isinstance(value, list | tuple):
        return [_comparable(v) for v in value]
    return value


def _first_difference(a: Any, b: Any, path: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}" if path else k
            d = _first_difference(a[k], b[k], f"{path}.{k}" if path else k)
            if d:
                return d
        return ""
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path} (length {len(a)} vs {len(b)})"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return ""
    return "" if a == b else (path or "value")


def replay(files: Sequence[str | Path], *, models_dir: str | Path | None = None) -> ReplayReport:
    """Replay the run recorded in ``files`` (one run's files, in order)."""
    paths = [Path(f) for f in files]
    for p in paths:
        if not p.is_file():
            raise ReplayError(
                "no such recording", subject=str(p), hint="give the .mcap files of one run"
            )
    messages = [
        m for p in paths for m in read_messages(p, log_time_order=False, allow_truncated=True)
    ]
    start = next((m.payload for m in messages if m.topic == _CONFIG), None)
    if not isinstance(start, dict) or "config" not in start:
        raise ReplayError(
            "not a daemon recording: it has no /daemon/config", subject=str(paths[0]),
            hint="record with `onboard run` (recording.enabled = true)",
        )  # fmt: skip
    config = _config_of(start["config"], str(paths[0]))
    from onboard.recall.model import load_model

    mdir = Path(models_dir) if models_dir else config.models_dir
    model = load_model(mdir)
    want = start.get("models", {}).get("manifest_sha256")
    have = model.fingerprint
    if want and want != have:
        raise ReplayError(
            "the recall model differs from the one the run used", subject=str(mdir),
            hint="replay with the models the run loaded (--models DIR)",
        )  # fmt: skip
    scene = ObstructionScene.from_dict(start["scene"], source=f"{paths[0]} /daemon/config")
    memory = _memory_of(start["memory"], str(paths[0]), model.n_components)
    recorded = [
        (m.topic[len(_DECISIONS):], _comparable(m.payload))
        for m in messages
        if m.topic.startswith(_DECISIONS)
    ]  # fmt: skip
    iterations = [d["iterations"] for kind, d in recorded if kind == "plan"]

    def budget_of(k: int) -> PlanBudget:
        if k >= len(iterations):  # the replay plans where the run did not: a difference
            return PlanBudget(None, 1)
        return PlanBudget(None, max(1, int(iterations[k])))

    restored = None
    if isinstance(start.get("swarm_state"), dict):
        from onboard.swarm.leadership import Persisted

        try:
            restored = Persisted.from_dict(start["swarm_state"])
        except OnboardError as exc:
            raise ReplayError(
                f"the recorded leadership state: {exc.what}", subject=str(paths[0])
            ) from None
    out = _Collect()
    logic = DaemonLogic(
        config,
        scene,
        PlanningSession(model),
        out,
        spec=epuck_spec(config.robot.variant),
        memory=memory,
        save_memory=None,
        budget_of=budget_of,
        restored_swarm=restored,
    )
    report = ReplayReport([str(p) for p in paths], config.robot.id)
    report.truncated = not all(read_info(p, allow_truncated=True).complete for p in paths)
    for m in _inputs(messages):
        report.inputs += 1
        if m.topic == _TICK:
            logic.on_tick(int(m.payload["now_ns"]))
            continue
        if m.topic == _LIVELINESS:
            p = m.payload
            logic.on_liveliness(str(p["key"]), bool(p["alive"]), int(p["received_ns"]))
            continue
        key = m.channel_metadata.get("key") or m.topic[len("/in/") :]
        logic.on_message(key, decode(m.data), m.log_time_ns)
    report.recorded_decisions = len(recorded)
    report.replayed_decisions = len(out.decisions)
    for kind, _ in out.decisions:
        report.kinds[kind] = report.kinds.get(kind, 0) + 1
    for i, (a, b) in enumerate(zip(recorded, out.decisions, strict=False)):
        if a != b:
            where = "kind" if a[0] != b[0] else _first_difference(a[1], b[1])
            report.first_difference = {
                "index": i, "recorded_kind": a[0], "replayed_kind": b[0], "field": where,
            }  # fmt: skip
            return report
    if report.truncated and len(out.decisions) > len(recorded):
        # The recording ends before the decisions its last inputs led to were written:
        # every recorded decision matched, which is all a cut recording can show.
        report.identical = True
        return report
    if len(recorded) != len(out.decisions):
        i = min(len(recorded), len(out.decisions))
        longer = recorded if len(recorded) > i else out.decisions
        report.first_difference = {
            "index": i,
            "recorded_kind": recorded[i][0] if len(recorded) > i else None,
            "replayed_kind": out.decisions[i][0] if len(out.decisions) > i else None,
            "field": f"{'recorded' if longer is recorded else 'replayed'} decisions go on",
        }
        return report
    report.identical = True
    return report


def _inputs(messages: Iterable[Any]) -> Iterable[Any]:
    for m in messages:
        if m.topic in (_TICK, _LIVELINESS) or (
            m.topic.startswith("/in/") and m.channel_metadata.get("outcome") == "accepted"
        ):
            yield m


def _config_of(doc: Any, source: str) -> DaemonConfig:
    return config_from_dict(doc, source=f"{source} /daemon/config")


def _memory_of(doc: Any, source: str, dimensions: int) -> ExperienceMemory:
    """The recorded memory, read by the one reader of memory files."""
    import json
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "experience.json"
        path.write_text(json.dumps(doc))
        try:
            return ExperienceMemory.load(path, dimensions=dimensions)
        except OnboardError as exc:
            raise ReplayError(
                f"the recorded experience memory: {exc.what}", subject=source
            ) from None
