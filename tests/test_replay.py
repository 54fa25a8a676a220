"""``onboard replay``: a daemon run's recorded inputs fed back through its logic give the
same decisions; and recordings cut short, as such or recovered.

A recording made here (one-box in the in-process closed loop, with refused messages
among its inputs) and the recordings committed in ``tests/replay/`` (see its README)
replay identical; a recording whose plan was altered is found different, and the first
differing decision named; a file that is not a daemon recording is one line and exit
status 2. A recording cut short replays the prefix it holds: every decision it recorded
comes out again, and the replay only goes on past its end (the inputs of its last
moments whose decisions were lost). :func:`onboard.recording.recover.recover` makes a
complete copy of such a recording, which replays the same prefix.
"""

from __future__ import annotations

import importlib.util
import io
import json
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from onboard.daemon.replay import replay
from onboard.messages import keys
from onboard.messages.envelope import Envelope
from onboard.messages.types import HardwareState, MappedObject, ObjectMap, SimClockTick
from onboard.recording.reader import RecordedMessage, read_info, read_messages
from onboard.recording.recover import TRUNCATED, recover
from onboard.recording.writer import McapRecorder
from onboard.transport.memory import MemoryTransport

HERE = Path(__file__).resolve().parent
FIXTURES = HERE / "replay"
TIMEOUT_S = 60.0
ROBOT = "epuck-01"
S = 1_000_000_000
MAX_FIXTURE_BYTES = 200 * 1024


def _loop_module() -> ModuleType:
    """tests/replay/make_fixtures.py, which owns the in-process closed loop."""
    name = "onboard_replay_fixtures"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, FIXTURES / "make_fixtures.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


_loop = _loop_module()


def _replay_json(cli: Callable[..., Any], *files: Path) -> tuple[int, dict[str, Any]]:
    r = cli("onboard", "replay", *map(str, files), "--json")
    assert "Traceback" not in r.stderr, r.stderr
    return r.returncode, json.loads(r.stdout)


def _one_line_error(r: Any, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _decision_kinds(messages: list[RecordedMessage]) -> list[str]:
    return [
        m.topic.removeprefix("/decisions/") for m in messages if m.topic.startswith("/decisions/")
    ]


def _inputs(messages: list[RecordedMessage]) -> int:
    return sum(
        1
        for m in messages
        if m.topic == "/daemon/tick"
        or (m.topic.startswith("/in/") and m.channel_metadata.get("outcome") == "accepted")
    )


# --- a recording made here ---------------------------------------------------------------


class _Refusals:
    """At the first tick from 5.5 s on: a hardware state stamped 0 (too old), a clock
    90 s ahead and a map of an unknown object, which the daemon refuses; a replay must
    refuse them again."""

    def __init__(self) -> None:
        self.done = False

    def __call__(self, probe: MemoryTransport, t_ns: int) -> None:
        if self.done or t_ns < 5 * S + S // 2:
            return
        self.done = True
        state = HardwareState(0, 0, (0,) * 8, 4.0)
        probe.publish(keys.hw_state(ROBOT), Envelope("probe", 1, 0, state))
        probe.publish(keys.SIM_CLOCK, Envelope("probe", 2, t_ns, SimClockTick(t_ns + 90 * S)))
        ghost = MappedObject(
            "ghost",
            "ghost",
            (0.0, 0.1, 0.02),
            (0.0, 0.0, 0.0, 1.0),
            tuple(1e-5 if r == c else 0.0 for r in range(6) for c in range(6)),
        )
        probe.publish(keys.object_map(ROBOT), Envelope("probe", 3, t_ns, ObjectMap((ghost,))))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[RecordedMessage]]:
    work = tmp_path_factory.mktemp("one-box")
    run = _loop.run_closed_loop("one-box", work, timeout_s=TIMEOUT_S, on_tick=_Refusals())
    assert run.finished, run.statuses[-3:]
    return run.recording, list(read_messages(run.recording, log_time_order=False))


@pytest.mark.slow
def test_a_recording_made_here_replays_identical(cli, recorded):
    path, messages = recorded
    errors = [m.payload["error"] for m in messages if m.topic == "/rejections"]
    assert errors == ["StaleMessageError", "ClockJumpError", "UnknownObjectError"]
    status, doc = _replay_json(cli, path)
    assert status == 0, doc
    assert doc["identical"] is True and doc["first_difference"] is None
    assert doc["files"] == [str(path)] and doc["robot_id"] == ROBOT
    kinds = _decision_kinds(messages)
    assert doc["recorded_decisions"] == doc["replayed_decisions"] == len(kinds)
    assert doc["kinds"] == {k: kinds.count(k) for k in dict.fromkeys(kinds)}
    assert doc["inputs"] == _inputs(messages)
    assert {"plan", "push", "cleared"} <= set(kinds)


# --- the committed recordings ------------------------------------------------------------


@pytest.mark.parametrize("scenario", sorted(_loop.FIXTURES))
def test_a_committed_recording_is_small_and_complete(scenario):
    path = FIXTURES / f"{scenario}.mcap"
    assert path.is_file(), f"run tests/replay/make_fixtures.py to make {path.name}"
    assert path.stat().st_size < MAX_FIXTURE_BYTES
    info = read_info(path)
    assert info.complete
    assert {"/daemon/config", f"/in/{keys.SIM_CLOCK}", "/decisions/plan"} <= {
        c.topic for c in info.channels
    }
    assert (FIXTURES / "README.md").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(_loop.FIXTURES))
def test_a_committed_recording_replays_identical(cli, scenario):
    status, doc = _replay_json(cli, FIXTURES / f"{scenario}.mcap")
    assert status == 0 and doc["identical"], doc["first_difference"]
    assert doc["kinds"].get("plan", 0) >= 1 and doc["kinds"].get("cleared") == 1


# --- a recording altered -----------------------------------------------------------------


def _copy(
    src: Path,
    target: Path | io.BytesIO,
    change: Callable[[RecordedMessage], bytes | None] | None = None,
    *,
    chunk_size: int = 1024 * 1024,
    finish: bool = True,
) -> list[int]:
    """Copy every message of ``src`` (its channels, times and sequence numbers) with
    the recording writer, ``change(message)`` giving new bytes for a message (None:
    as it was); the byte offset of the target after each message."""
    info = read_info(src)
    schemas = {s.name: s.data for s in info.schemas}
    rec = McapRecorder(target, chunk_size=chunk_size).start()
    for c in info.channels:
        schema = schemas[c.schema_name] if c.schema_name else None
        rec.channel(
            c.topic, c.schema_name, schema, encoding=c.message_encoding, metadata=c.metadata
        )
    offsets = []
    for m in read_messages(src, log_time_order=False):
        data = (change(m) if change is not None else None) or m.data
        rec.write_raw(
            m.topic, m.log_time_ns, data, publish_time_ns=m.publish_time_ns, sequence=m.sequence
        )
        offsets.append(target.tell() if isinstance(target, io.BytesIO) else -1)
    if finish:
        rec.finish()
    return offsets


def _json(doc: Any) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


@pytest.fixture(scope="module")
def altered(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    """one-box.mcap with the first pushed action of its first plan renamed (and the wall
    time of its search changed, which a replay leaves out); the index of that plan among
    the decisions, and the name the plan had."""
    src = FIXTURES / "one-box.mcap"
    dst = tmp_path_factory.mktemp("altered") / "altered.mcap"
    names: list[str] = []

    def change(m: RecordedMessage) -> bytes | None:
        if m.topic == "/decisions/search":
            return _json({**m.payload, "wall_s": m.payload["wall_s"] + 99.0})
        if m.topic == "/decisions/plan" and not names:
            doc = m.payload
            names.append(doc["actions"][0]["name"])
            doc["actions"][0]["name"] += "-altered"
            return _json(doc)
        return None

    _copy(src, dst, change)
    kinds = _decision_kinds(list(read_messages(src, log_time_order=False)))
    return dst, kinds.index("plan"), names[0]


@pytest.mark.slow
def test_an_altered_plan_is_found_and_the_first_differing_decision_named(cli, altered):
    path, index, _ = altered
    status, doc = _replay_json(cli, path)
    assert status == 1 and doc["identical"] is False
    assert doc["first_difference"] == {
        "index": index,
        "recorded_kind": "plan",
        "replayed_kind": "plan",
        "field": "actions[0].name",
    }  # the search before it differs only in its wall time: not a difference
    r = cli("onboard", "replay", str(path))
    assert r.returncode == 1 and "DIFFERENT" in r.stdout
    assert r.stderr.strip() == (
        f"first difference: decision {index} (plan recorded, plan replayed), at actions[0].name"
    )


def test_a_copy_of_a_recording_holds_the_same_messages(altered):
    """The copy the altering rests on changes nothing else."""
    path, _, name = altered
    a = list(read_messages(FIXTURES / "one-box.mcap", log_time_order=False))
    b = list(read_messages(path, log_time_order=False))
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence) for m in a] == [
        (m.topic, m.log_time_ns, m.publish_time_ns, m.sequence) for m in b
    ]
    different = [(x.topic, y.payload) for x, y in zip(a, b, strict=True) if x.data != y.data]
    assert [t for t, _ in different] == ["/decisions/search", "/decisions/plan"]
    assert different[1][1]["actions"][0]["name"] == f"{name}-altered"


# --- what is not a daemon recording --------------------------------------------------------


def test_a_file_that_is_not_a_daemon_recording_is_one_line_and_exit_status_2(cli, tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    _one_line_error(cli("onboard", "replay", str(text)), str(text), "not an MCAP recording")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    _one_line_error(cli("onboard", "replay", str(empty)), str(empty))
    other = tmp_path / "other.mcap"
    with McapRecorder(other) as rec:
        rec.channel("/x", "x", {"type": "object"})
        rec.write("/x", 1, {"a": 1})
    _one_line_error(
        cli("onboard", "replay", str(other), "--json"),
        str(other),
        "not a daemon recording",
        "/daemon/config",
    )
    missing = tmp_path / "missing.mcap"
    _one_line_error(cli("onboard", "replay", str(missing)), str(missing), "no such recording")
    _one_line_error(cli("onboard", "replay", str(tmp_path)), str(tmp_path), "no such recording")


def _with_start(tmp_path: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    dst = tmp_path / "edited.mcap"

    def change(m: RecordedMessage) -> bytes | None:
        if m.topic != "/daemon/config":
            return None
        doc = m.payload
        edit(doc)
        return _json(doc)

    _copy(FIXTURES / "one-box.mcap", dst, change)
    return dst


def test_a_recording_of_a_configuration_this_daemon_does_not_know_is_exit_status_2(cli, tmp_path):
    path = _with_start(tmp_path, lambda doc: doc["config"]["planning"].update(turbo=True))
    _one_line_error(
        cli("onboard", "replay", str(path)),
        str(path),
        "/daemon/config",
        "unknown key planning.turbo",
    )


def test_a_recording_of_another_recall_model_is_exit_status_2(cli, tmp_path):
    path = _with_start(tmp_path, lambda doc: doc["models"].update(manifest_sha256="0" * 64))
    _one_line_error(cli("onboard", "replay", str(path)), "the recall model differs", "--models")


# --- cut short --------------------------------------------------------------------------

CUTS = (0.3, 0.5, 0.7)  # of the file: its last fifth or so is the summary


def _cut(src: Path, dst: Path, n_bytes: int) -> Path:
    dst.write_bytes(src.read_bytes()[:n_bytes])
    return dst


def _replays_its_prefix(doc: dict[str, Any], full: list[str]) -> None:
    """Every decision the cut recording holds comes out of the replay again; the
    replay may only go on past them."""
    assert 0 < doc["recorded_decisions"] <= doc["replayed_decisions"]
    assert doc["recorded_decisions"] <= len(full)
    d = doc["first_difference"]
    if doc["identical"]:
        # A cut recording may end before the decisions of its last inputs: identical
        # as far as it goes, and said to be truncated.
        assert d is None
        assert doc["recorded_decisions"] == doc["replayed_decisions"] or doc["truncated"]
    else:
        assert d is not None, doc
        assert d["field"] == "replayed decisions go on", d
        assert d["index"] == doc["recorded_decisions"] and d["recorded_kind"] is None
        assert d["replayed_kind"] == full[d["index"]]  # what the run decided next


@pytest.fixture(scope="module")
def one_box() -> tuple[Path, list[RecordedMessage]]:
    path = FIXTURES / "one-box.mcap"
    return path, list(read_messages(path, log_time_order=False))


@pytest.mark.slow
@pytest.mark.parametrize("fraction", CUTS)
def test_a_recording_cut_short_replays_the_prefix_it_holds(cli, tmp_path, one_box, fraction):
    src, messages = one_box
    cut = _cut(src, tmp_path / "cut.mcap", int(src.stat().st_size * fraction))
    assert not read_info(cut, allow_truncated=True).complete
    status, doc = _replay_json(cli, cut)
    assert status == (0 if doc["identical"] else 1)
    _replays_its_prefix(doc, _decision_kinds(messages))
    held = list(read_messages(cut, log_time_order=False, allow_truncated=True))
    assert doc["inputs"] == _inputs(held) < _inputs(messages)
    assert doc["recorded_decisions"] == len(_decision_kinds(held))


def _cut_between_an_input_and_its_decisions(src: Path, dst: Path) -> Path:
    """``src`` written again one message a chunk, and cut after the tick that made the
    daemon plan, before the decisions it made on it: what a daemon killed as it began
    to plan leaves."""
    stream = io.BytesIO()
    offsets = _copy(src, stream, chunk_size=1, finish=False)
    messages = list(read_messages(src, log_time_order=False))
    planning = next(
        i
        for i, m in enumerate(messages)
        if m.topic == "/decisions/state" and m.payload["to"] == "planning"
    )
    tick = max(i for i in range(planning) if messages[i].topic.startswith("/in/"))
    assert messages[tick].topic == f"/in/{keys.SIM_CLOCK}"
    dst.write_bytes(stream.getvalue()[: offsets[tick]])
    return dst


@pytest.mark.slow
def test_a_recording_cut_between_an_input_and_its_decisions_replays_its_prefix(tmp_path, one_box):
    src, messages = one_box
    cut = _cut_between_an_input_and_its_decisions(src, tmp_path / "cut.mcap")
    report = replay([cut])
    _replays_its_prefix(report.to_dict(), _decision_kinds(messages))
    assert report.replayed_decisions > report.recorded_decisions  # its plan was lost


@pytest.mark.slow
def test_a_recording_cut_between_an_input_and_its_decisions_is_identical(tmp_path, one_box):
    src, _ = one_box
    report = replay([_cut_between_an_input_and_its_decisions(src, tmp_path / "cut.mcap")])
    assert report.identical, report.first_difference


def test_a_recording_cut_before_its_configuration_is_one_line_and_exit_status_2(
    cli, tmp_path, one_box
):
    src, _ = one_box
    cut = _cut(src, tmp_path / "cut.mcap", 2000)  # inside the first chunk
    assert read_info(cut, allow_truncated=True).message_count == 0
    _one_line_error(cli("onboard", "replay", str(cut)), str(cut), "/daemon/config")


# --- recovered -----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("fraction", CUTS)
def test_a_recovered_recording_is_complete_and_replays_the_prefix(tmp_path, one_box, fraction):
    src, messages = one_box
    cut = _cut(src, tmp_path / "cut.mcap", int(src.stat().st_size * fraction))
    dst = tmp_path / "recovered.mcap"
    report = recover(cut, dst)
    assert report.stop_reason == TRUNCATED and not report.data_complete
    assert read_info(dst).complete and not read_info(cut, allow_truncated=True).complete
    held = list(read_messages(cut, log_time_order=False, allow_truncated=True))
    copied = list(read_messages(dst, log_time_order=False))
    assert [(m.topic, m.log_time_ns, m.data) for m in copied] == [
        (m.topic, m.log_time_ns, m.data) for m in held
    ]
    assert sum(report.messages_per_topic.values()) == len(held)
    doc = replay([dst]).to_dict()
    _replays_its_prefix(doc, _decision_kinds(messages))
    assert doc["inputs"] == _inputs(held)


def test_recovering_a_complete_recording_copies_every_message(tmp_path, one_box):
    src, messages = one_box
    dst = tmp_path / "copy.mcap"
    report = recover(src, dst)
    assert report.complete and report.data_complete
    copied = list(read_messages(dst, log_time_order=False))
    assert [(m.topic, m.data) for m in copied] == [(m.topic, m.data) for m in messages]


def test_a_recovered_cut_before_the_configuration_is_still_no_daemon_recording(
    cli, tmp_path, one_box
):
    src, _ = one_box
    dst = tmp_path / "recovered.mcap"
    recover(_cut(src, tmp_path / "cut.mcap", 2000), dst)
    assert read_info(dst).complete and read_info(dst).message_count == 0
    _one_line_error(cli("onboard", "replay", str(dst)), str(dst), "not a daemon recording")
