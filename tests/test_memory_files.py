"""Experience memory files as `onboard plan --memory/--remember` meets them: concurrent
runs that remember into one file all keep their memories, a remembered id never
collides with one the file holds, and any bytes given as a memory are a memory or one
error line naming the file — before the search starts, with a hint that works, and the
file left as it was."""

from __future__ import annotations

import fcntl
import json
import math
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.obstruction.experience import ExperienceFileError, ExperienceMemory, Memory
from onboard.obstruction.scene import SceneKey, SceneMetric

REPO = Path(__file__).resolve().parents[1]
SEED_MEMORY = REPO / "models" / "experience.json"
METRIC = SceneMetric(rrv_scale=1.0)


def _one_line_error(r, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def no_search(monkeypatch):
    """Planning fails the test: what is checked here must be checked before the search."""
    from onboard.obstruction.session import PlanningSession

    def searched(self, request):
        raise AssertionError("the search started before the input was checked")

    monkeypatch.setattr(PlanningSession, "plan", searched)


def _ids(path: Path) -> list[str]:
    return [m["memory_id"] for m in json.loads(path.read_text())["memories"]]


# ------------------------------------------------------------------- concurrent runs


def test_concurrent_remember_runs_keep_every_runs_memories(tmp_path, console_script):
    # Real processes started together: each reads the (absent) file, searches, then
    # saves; without a lock and a merge the last save wins and the others' memories go.
    # The two one-box runs also remember under the same ids.
    shared = tmp_path / "same.json"
    runs = [("one-box", 0), ("ball", 0), ("one-box", 1)]
    argv = [str(console_script("onboard")), "plan", "--iterations", "5", "--json"]
    procs = [
        subprocess.Popen(
            [*argv, "--scenario", name, "--seed", str(seed), "--remember", str(shared)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
        )
        for name, seed in runs
    ]
    remembered: list[str] = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        remembered += json.loads(out)["remembered"]
    held = _ids(shared)
    assert set(remembered) <= set(held), (remembered, held)  # nothing lost
    assert len(remembered) == len(set(remembered)), remembered  # no id reported twice
    assert sorted(held) == sorted(remembered)
    for name in ("one-box", "ball"):  # distinct scenes: each one kept
        assert any(i.startswith(f"{name}#") for i in remembered), (name, remembered)
    ExperienceMemory.load(shared)  # and the file is a memory
    assert [p.name for p in tmp_path.iterdir()] == ["same.json"]  # no lock, no temporary


_WRITER = """
import sys
import numpy as np
from onboard.obstruction.experience import ExperienceMemory, Memory
from onboard.obstruction.scene import SceneKey, SceneMetric

path, name, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
rng = np.random.default_rng(int(name[1:]))  # name: w0, w1, ...
memory = ExperienceMemory(SceneMetric(rrv_scale=1.0))
for k in range(n):  # one save per memory: many turns at the lock
    key = SceneKey.from_arrays(["a"], rng.normal(size=(1, 3)) * 100, [[0.0, 0.0]])
    memory.add(Memory(f"{name}#{k}", key, {}))
    assert memory.save_merged(path) == (f"{name}#{k}",)
"""


@pytest.mark.slow  # about 3 s: four interpreters starting on two cores
def test_writers_taking_turns_at_the_lock_lose_nothing(tmp_path, python_argv):
    # Many short saves from processes at once: the lock file is removed by each holder,
    # and a writer that waited on a removed one must not share the lock with another.
    path = tmp_path / "m.json"
    writers = [
        subprocess.Popen([*python_argv, "-c", _WRITER, str(path), f"w{i}", "12"]) for i in range(4)
    ]
    assert [w.wait(timeout=120) for w in writers] == [0] * 4
    assert sorted(_ids(path)) == sorted(f"w{i}#{k}" for i in range(4) for k in range(12))
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]


def _key(rng: np.random.Generator, n: int = 2, d: int = 3) -> SceneKey:
    return SceneKey.from_arrays(
        [f"obj{i}" for i in range(n)], rng.normal(size=(n, d)) * 5, rng.uniform(-1, 1, (n, 2))
    )


def test_saving_merges_what_another_writer_added_meanwhile(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "m.json"
    start = ExperienceMemory(METRIC, [Memory("held", _key(rng), {})])
    start.save(path)
    a, b = ExperienceMemory.load(path), ExperienceMemory.load(path)
    twin = _key(rng)
    a.add(Memory("a#0", twin, {"o0:d1:x+0.0:t2": (3, 0.5)}))
    a.add(Memory("shared#0", _key(rng), {}))
    b.add(Memory("b#0", _key(rng), {}))
    b.add(Memory("shared#0", _key(rng), {}))  # the same id, another scene
    b.add(Memory("b#twin", twin, {}))  # within the retention threshold of a's
    assert a.save_merged(path) == ("a#0", "shared#0")
    saved = b.save_merged(path)
    assert saved[0] == "b#0" and saved[1].startswith("shared#0") and saved[1] != "shared#0"
    assert len(saved) == 2  # b#twin is judged against what the file holds now: not kept
    assert _ids(path) == ["held", "a#0", "shared#0", "b#0", saved[1]]
    assert [m.memory_id for m in b] == _ids(path)  # b now holds what it saved
    assert b.save_merged(path) == ()  # nothing new: the file stays as it is


def test_a_held_lock_is_waited_for_then_an_error_naming_the_file(tmp_path):
    path = tmp_path / "m.json"
    memory = ExperienceMemory(METRIC, [Memory("x", _key(np.random.default_rng(4)), {})])
    with open(tmp_path / "m.json.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        t0 = time.monotonic()
        with pytest.raises(ExperienceFileError) as info:
            memory.save_merged(path, lock_timeout_s=0.3)
        assert 0.3 <= time.monotonic() - t0 < 5
    assert str(path) in str(info.value) and "lock" in str(info.value)
    assert not path.exists()
    assert memory.save_merged(path) == ("x",)  # released: it goes through
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]  # and tidies up


def test_remembering_a_scene_under_an_id_the_file_holds_keeps_both(cli, tmp_path):
    # Sequential runs of one scenario remember under the same ids ({scenario}#{k}); an
    # id taken by another scene must not end the run with a traceback after the search.
    seed = json.loads(SEED_MEMORY.read_text())
    ball = next(m for m in seed["memories"] if m["memory_id"] == "ball#0")
    seed["memories"] = [{**ball, "memory_id": "one-box#0"}]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(seed))
    r = cli(
        "onboard", "plan", "--scenario", "one-box", "--iterations", "5",
        "--remember-mode", "root", "--remember", str(path), "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    remembered = json.loads(r.stdout)["remembered"]
    assert len(remembered) == 1 and remembered[0] != "one-box#0"
    assert remembered[0].startswith("one-box#0")
    assert _ids(path) == ["one-box#0", remembered[0]]


def test_a_memory_file_spoilt_during_the_search_keeps_this_runs_memory_aside(
    cli, tmp_path, monkeypatch
):
    from onboard.obstruction.session import PlanningSession

    path = tmp_path / "m.json"
    plan = PlanningSession.plan

    def plan_then_spoil(self, request):
        result = plan(self, request)
        path.write_bytes(b"{spoilt")  # someone else's doing, while the search ran
        return result

    monkeypatch.setattr(PlanningSession, "plan", plan_then_spoil)
    r = cli(
        "onboard", "plan", "--scenario", "one-box", "--iterations", "3", "--remember", str(path)
    )
    line = _one_line_error(r, str(path), "not JSON")
    assert path.read_bytes() == b"{spoilt"  # left as it is
    (aside,) = [p for p in tmp_path.iterdir() if p.name != "m.json"]
    assert aside.name.startswith("m.unsaved-") and str(aside) in line
    assert _ids(aside) == ["one-box#0"]


# -------------------------------------------------------------------- corrupt files


def _seed() -> dict[str, Any]:
    return json.loads(SEED_MEMORY.read_text())


def _with(change) -> bytes:
    doc = _seed()
    change(doc)
    return json.dumps(doc).encode()


def _set(path: tuple, value: Any):
    def change(doc):
        node = doc
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return change


def _drop(path: tuple):
    def change(doc):
        node = doc
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]

    return change


def _plan_file() -> bytes:
    plan = {
        "format_version": 1,
        "scenario": "one-box",
        "actions": [{"object_index": 0, "direction": 0, "offset": -0.3, "duration_s": 2.0}],
    }
    return json.dumps(plan).encode()


_VALID = json.dumps(_seed()).encode()
_FIRST_RRV = ("memories", 0, "objects", 0, "rrv")
_FIRST_ACTION = next(iter(_seed()["memories"][0]["actions"]))

CORRUPT = {
    "empty": b"",
    "truncated": _VALID[: len(_VALID) // 2],
    "not utf-8": b'{"format": "onboard.experience", "x": "\xff\xfe"}',
    "a json list": b"[1, 2]",
    "deep nesting": b"[" * 100_000 + b"]" * 100_000,
    "a plan file": _plan_file(),
    "a scene file": (REPO / "models" / "scenarios" / "one-box.json").read_bytes(),
    "the model manifest": (REPO / "models" / "manifest.json").read_bytes(),
    "no memories": _with(_drop(("memories",))),
    "no metric": _with(_drop(("metric",))),
    "a metric key missing": _with(_drop(("metric", "match_min"))),
    "memories a dict": _with(_set(("memories",), {"m": 1})),
    "memory a list": _with(_set(("memories", 0), [1, 2])),
    "memory without objects": _with(_drop(("memories", 0, "objects"))),
    "memory without an id": _with(_drop(("memories", 0, "memory_id"))),
    "memory id a number": _with(_set(("memories", 0, "memory_id"), 7)),
    "memory id empty": _with(_set(("memories", 0, "memory_id"), "")),
    "duplicate ids": _with(_set(("memories", 1, "memory_id"), "one-box#0")),
    "extra top-level key": _with(_set(("comment",), "hello")),
    "extra memory key": _with(_set(("memories", 0, "note"), 1)),
    "extra object key": _with(_set(("memories", 0, "objects", 0, "mass_kg"), 1)),
    "objects empty": _with(_set(("memories", 0, "objects"), [])),
    "objects nested too deep": _with(_set(("memories", 0, "objects"), [[{"object_id": "x"}]])),
    "rrv a string": _with(_set(_FIRST_RRV, "0.5")),
    "rrv of lists": _with(_set(_FIRST_RRV, [[0.1]] * 37)),
    "rrv too short": _with(_set(_FIRST_RRV, [0.0] * 5)),
    "every rrv of another dimension": _with(
        lambda d: [o.update(rrv=[0.0] * 5) for m in d["memories"] for o in m["objects"]]
    ),
    "rrv NaN": _VALID.replace(b'"rrv": [', b'"rrv": [NaN, ', 1),
    "rrv Infinity": _VALID.replace(b'"rrv": [', b'"rrv": [-Infinity, ', 1),
    "rrv 1e999": _VALID.replace(b'"rrv": [', b'"rrv": [1e999, ', 1),
    "rrv a huge integer": _VALID.replace(b'"rrv": [', b'"rrv": [' + b"9" * 400 + b", ", 1),
    "rrv a 5000-digit integer": _VALID.replace(b'"rrv": [', b'"rrv": [' + b"9" * 5000 + b", ", 1),
    "rrv a boolean": _with(_set((*_FIRST_RRV, 0), True)),
    "xy of three": _with(_set(("memories", 0, "objects", 0, "xy_m"), [0, 0, 0])),
    "object id a number": _with(_set(("memories", 0, "objects", 0, "object_id"), 3)),
    "actions a list": _with(_set(("memories", 0, "actions"), [1])),
    "action name bad": _with(_set(("memories", 0, "actions", "push it"), [1, 0.5])),
    "action on a missing object": _with(
        _set(("memories", 0, "actions", "o9:d0:x+0.0:t2"), [1, 0.5])
    ),
    "action huge object index": _with(
        _set(("memories", 0, "actions", "o" + "9" * 5000 + ":d0:x+0.0:t2"), [1, 0.5])
    ),
    "visits a float": _with(_set(("memories", 0, "actions", _FIRST_ACTION), [1.5, 0.5])),
    "visits negative": _with(_set(("memories", 0, "actions", _FIRST_ACTION), [-1, 0.5])),
    "stat of three": _with(_set(("memories", 0, "actions", _FIRST_ACTION), [1, 0.5, 2])),
    "stat a string": _with(_set(("memories", 0, "actions", _FIRST_ACTION), "ab")),
    "mean a huge integer": _with(_set(("memories", 0, "actions", _FIRST_ACTION), [1, 10**400])),
    "rrv scale zero": _with(_set(("metric", "rrv_scale"), 0)),
    "rrv scale a string": _with(_set(("metric", "rrv_scale"), "5")),
    "anchors a float": _with(_set(("metric", "anchors_per_object"), 2.5)),
    "version a string": _with(_set(("version",), "1")),
}


@pytest.mark.parametrize("flag", ["--memory", "--remember"])
@pytest.mark.parametrize("case", sorted(CORRUPT))
def test_a_corrupt_memory_file_is_one_error_naming_it_before_the_search(
    cli, tmp_path, no_search, flag, case
):
    path = tmp_path / "memory.json"
    path.write_bytes(CORRUPT[case])
    algo = ["--algo", "ebtts"] if flag == "--memory" else []
    r = cli("onboard", "plan", "--scenario", "one-box", "--iterations", "1", *algo, flag, str(path))
    line = _one_line_error(r, str(path))
    assert len(line) < 600, line  # a summary, not the file
    assert path.read_bytes() == CORRUPT[case]  # never changed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["memory.json"]


def test_a_device_or_a_pipe_as_memory_is_refused_without_reading_it(cli, tmp_path, no_search):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)  # reading it would wait for a writer for ever
    for path in (str(fifo), "/dev/zero"):
        r = cli("onboard", "plan", "--scenario", "one-box", "--algo", "ebtts", "--memory", path)
        _one_line_error(r, path, "not a regular file")


def test_the_corrupt_memory_hint_works_when_followed(cli, tmp_path):
    path = tmp_path / "memory.json"
    path.write_bytes(CORRUPT["truncated"])
    r = cli(
        "onboard", "plan", "--scenario", "one-box", "--iterations", "3", "--remember", str(path)
    )
    line = _one_line_error(r, str(path))
    # The hint names where to move the file; done, the same command runs.
    moved = tmp_path / "memory.json.bad"
    assert f"mv {path} {moved}" in line, line
    path.rename(moved)
    r = cli(
        "onboard", "plan", "--scenario", "one-box", "--iterations", "3", "--remember", str(path)
    )
    assert r.returncode == 0, r.stderr
    assert _ids(path) == ["one-box#0"]
    assert moved.read_bytes() == CORRUPT["truncated"]


# -------------------------------------------------------- any bytes: memory or error

_SMALL = ExperienceMemory(
    METRIC,
    [
        Memory("a", _key(np.random.default_rng(5)), {"o1:d2:x+0.3:t2": (4, 0.75)}),
        Memory("b", _key(np.random.default_rng(6), n=1), {}),
    ],
).to_dict()

_json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(min_value=10**309, max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)


def _nodes(doc: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _nodes(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _nodes(v, (*path, i))
    return out


@st.composite
def _mutated_memory_bytes(draw) -> bytes:
    doc = json.loads(json.dumps(_SMALL))
    how = draw(st.sampled_from(["replace", "delete", "truncate", "flip", "bytes"]))
    raw = json.dumps(doc).encode()
    if how == "bytes":
        return draw(st.binary(max_size=64))
    if how == "truncate":
        return raw[: draw(st.integers(0, len(raw) - 1))]
    if how == "flip":
        i = draw(st.integers(0, len(raw) - 1))
        return raw[:i] + bytes([draw(st.integers(0, 255))]) + raw[i + 1 :]
    paths = [p for p in _nodes(doc) if p]
    path = draw(st.sampled_from(paths))
    node = doc
    for k in path[:-1]:
        node = node[k]
    if how == "delete":
        del node[path[-1]]
    else:
        node[path[-1]] = draw(_json_values)
    return json.dumps(doc, allow_nan=True).encode()


@given(_mutated_memory_bytes())
def test_any_bytes_read_as_a_memory_are_a_memory_or_an_error_naming_the_file(
    tmp_path_factory, content
):
    path = tmp_path_factory.mktemp("fuzz") / "memory.json"
    path.write_bytes(content)
    try:
        memory = ExperienceMemory.load(path)
    except ExperienceFileError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
    else:
        for m in memory:  # what loads is usable: finite numbers, consistent shapes
            assert np.isfinite(m.key.rrvs).all() and np.isfinite(m.key.xy_m).all()
            assert all(math.isfinite(s.mean_reward) for s in m.action_stats.values())
    assert path.read_bytes() == content
