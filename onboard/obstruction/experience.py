"""The experience memory: solved scenes with their moves' statistics, and EBUCT's recall.

Thesis §3.1: EBUCT adds R · q(s, m) · e(i, m) to UCT, q the similarity of the most
appropriate memory m to the current scene s (:mod:`onboard.obstruction.scene`) and
e(i, m) the score of move i stored in m; "new memories would be retained when a scene
is encountered ... which is sufficiently different from any other scenes currently in
the agent's memory" — the thesis leaves how open.

* :class:`Memory` — one solved scene: its :class:`~onboard.obstruction.scene.SceneKey`
  and, per push action named in the *memory scene's* object indices, (visits, mean
  reward), mean rewards being the planner's normalised rewards in [0, 1].
* :class:`ExperienceMemory` — the held memories. :meth:`ExperienceMemory.add_solved`
  retains a scene only when its best q against every held memory is below a
  threshold (beyond the thesis: the retention rule). The default,
  :data:`DEFAULT_RETENTION_Q` = 0.8, is measured with ``onboard bench scenes`` (200
  random memories, 100 queries per kind, seed 0): all 200 distinct random scenes are
  kept; jittered, permuted copies of held scenes (best q median 0.97) are all rejected;
  unrelated scenes (best q median 0.40 against 200 memories) are kept 99 %, and scenes
  whose every object is replaced by a look-alike (median 0.61: new objects, the
  knowledge-transfer case, worth their own statistics) 90 %. A scene that differs
  from a held one by one object scores 1 − 1/(2n + 1) before jitter (0.8 for n = 2 up
  to 0.92 for n = 6); 82 % of those with an extra object and 55 % of those with one
  removed are rejected, as are 82 % with one object swapped for a look-alike: the held
  memory is recalled for them at that q anyway. At 0.9 the extra/removed variants
  would be kept (2 % / 0 % rejected), single look-alike swaps still 58 % rejected (the
  benchmark prints the sweep).
  Saved as JSON with a format version; a bad file is an :class:`ExperienceFileError`
  naming it (:func:`check_memory_document`, whatever the bytes). Processes that remember
  into one file at the same time all keep their memories
  (:meth:`ExperienceMemory.save_merged`: under the file's lock, ``{file}.lock``, the
  file is read again and this run's memories are added to what it holds now).
* :class:`ObstructionExperience` — the planner's
  :class:`~onboard.planning.experience.ExperienceProvider`: builds the search state's
  scene key, recalls the best memory with a recall method (loop closure or saccades),
  and translates the memory's actions into the current scene's names through the
  correspondence (memory object j → query object i: ``o{j}:…`` becomes ``o{i}:…``, a
  joint push keeping its ``:r{n}``; moves on unmatched memory objects are dropped). The
  move score is

      e(i, m) = clip(mean_reward, 0, 1) · visits / (visits + 1)

  the stored mean reward shrunk towards 0 for rarely tried moves (a move tried once
  counts half), so that a lucky single rollout does not bias the search as much as a
  well-explored good move. Answers are cached per state key (LRU; ``cache_key`` maps the
  planner's key to the part the recall depends on: for obstructions the objects', not
  the robots') and dropped when the memory changes.

  A memory is recalled only when its q reaches ``min_quality``,
  :data:`DEFAULT_RECALL_Q` = 0.6 (beyond the thesis, which weighs every memory by q; the
  puzzle memory has the same rule). Below it the scene counts as new and the search is
  exactly TTS. The value lies between the best match of unrelated scenes (median 0.40
  against 200 memories, ``onboard bench scenes``) and a memory that explains half of
  the scene (q = 2m/(m + n) = 2/3 for m well-matched memory objects in an n = 2m object
  scene). Measured without it (``onboard bench obstruction --min-recall-q 0``), weak
  memories cost pushes: three-objects recalled a one-box memory at q = 0.50 and needed
  10 imagined pushes against TTS's 6.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shlex
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from onboard.errors import OnboardError, OutputError
from onboard.manifest import write_text_atomic
from onboard.obstruction.actions import action_name, parse_action_name
from onboard.obstruction.scene import (
    LoopClosureMatcher,
    RecallMethod,
    SceneIndex,
    SceneKey,
    SceneMetric,
    SceneObject,
)
from onboard.paths import models_dir
from onboard.planning.experience import Recall

__all__ = [
    "DEFAULT_LOCK_TIMEOUT_S",
    "DEFAULT_RECALL_Q",
    "DEFAULT_RETENTION_Q",
    "EXPERIENCE_FORMAT",
    "EXPERIENCE_FORMAT_VERSION",
    "ActionStat",
    "ExperienceFileError",
    "ExperienceMemory",
    "Memory",
    "ObstructionExperience",
    "check_memory_document",
    "move_score",
]

DEFAULT_RETENTION_Q = 0.8  # keep a solved scene only if its best q is below this
DEFAULT_RECALL_Q = 0.6  # recall a memory only if its q reaches this (module docstring)
# Saves hold a memory file's lock for milliseconds; one held this long is a stuck process.
DEFAULT_LOCK_TIMEOUT_S = 30.0
EXPERIENCE_FORMAT = "onboard.experience"
EXPERIENCE_FORMAT_VERSION = 1


class ExperienceFileError(OnboardError):
    """An experience memory file cannot be read: missing, corrupt or of another version."""


class ActionStat(NamedTuple):
    visits: int  # how often the search tried the move
    mean_reward: float  # mean normalised reward backed up through it, [0, 1]


def move_score(stat: ActionStat) -> float:
    """e(i, m) of a stored move (module docstring)."""
    r = min(1.0, max(0.0, float(stat.mean_reward)))
    v = max(0, int(stat.visits))
    return r * v / (v + 1.0)


def _check_stats(stats: Mapping[str, Any], n_objects: int) -> dict[str, ActionStat]:
    out: dict[str, ActionStat] = {}
    for name, stat in stats.items():
        i, *_ = parse_action_name(name)
        if i >= n_objects:
            raise ValueError(f"action {name!r} names object {i} of a {n_objects}-object scene")
        visits, mean = stat
        if isinstance(visits, bool) or not isinstance(visits, int) or visits < 0:
            raise ValueError(f"visits of {name!r} must be an int >= 0, got {visits!r}")
        mean = float(mean)
        if not math.isfinite(mean):
            raise ValueError(f"mean reward of {name!r} must be finite, got {mean!r}")
        out[name] = ActionStat(visits, mean)
    return out


@dataclass(frozen=True)
class Memory:
    """A solved scene and its moves' statistics, named in this scene's object indices."""

    memory_id: str
    key: SceneKey
    action_stats: Mapping[str, ActionStat]

    def __post_init__(self) -> None:
        if not self.memory_id:
            raise ValueError("a memory needs a non-empty id")
        if self.key.n_objects == 0:
            raise ValueError(f"memory {self.memory_id!r} has no objects")
        object.__setattr__(
            self, "action_stats", _check_stats(self.action_stats, self.key.n_objects)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "memory_id": self.memory_id,
            **self.key.to_dict(),
            "actions": {k: [v.visits, v.mean_reward] for k, v in self.action_stats.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Memory:
        return cls(str(d["memory_id"]), SceneKey.from_dict(d), dict(d.get("actions", {})))


class ExperienceMemory:
    """The memories an agent holds, with the retention rule and JSON persistence."""

    def __init__(self, metric: SceneMetric, memories: Iterable[Memory] = ()) -> None:
        self.metric = metric
        self._memories: list[Memory] = []
        self._by_id: dict[str, Memory] = {}
        self._index: SceneIndex | None = None
        # The ids the memory's file held when it was read or last written: the others
        # are what this memory gained, which save_merged adds to the file.
        self._saved_ids: set[str] = set()
        self.version = 0  # bumped on every change (providers drop their caches)
        for m in memories:
            self.add(m)

    def __len__(self) -> int:
        return len(self._memories)

    def __iter__(self):
        return iter(self._memories)

    def __contains__(self, memory_id: object) -> bool:
        return memory_id in self._by_id

    def __getitem__(self, memory_id: str) -> Memory:
        return self._by_id[memory_id]

    @property
    def memories(self) -> tuple[Memory, ...]:
        return tuple(self._memories)

    @property
    def index(self) -> SceneIndex:
        """The memories stacked for recall (rebuilt after a change)."""
        if self._index is None:
            self._index = SceneIndex.build((m.memory_id, m.key) for m in self._memories)
        return self._index

    def add(self, memory: Memory) -> None:
        """Hold ``memory`` unconditionally (ids must be unique)."""
        if memory.memory_id in self._by_id:
            raise ValueError(f"memory id {memory.memory_id!r} is already held")
        if self._memories and memory.key.dimensions != self._memories[0].key.dimensions:
            raise ValueError(
                f"memory {memory.memory_id!r} has {memory.key.dimensions}-d RRVs, "
                f"the held ones {self._memories[0].key.dimensions}-d"
            )
        self._memories.append(memory)
        self._by_id[memory.memory_id] = memory
        self._index = None
        self.version += 1

    def best_q(self, key: SceneKey) -> tuple[str | None, float]:
        """The held memory most similar to ``key`` and its q (exact: verified until the
        appearance bound proves it), or (None, 0) with no memories."""
        if not self._memories:
            return None, 0.0
        r = LoopClosureMatcher(metric=self.metric, max_verify=None).recall(key, self.index)
        return (None, 0.0) if r is None else (r.memory_id, r.q)

    def add_solved(
        self,
        scene_key: SceneKey,
        action_stats: Mapping[str, tuple[int, float]],
        *,
        threshold: float = DEFAULT_RETENTION_Q,
        memory_id: str | None = None,
    ) -> bool:
        """Retain a solved scene as a new memory iff its best q against every held memory
        is below ``threshold``; True when it was retained."""
        if not self.retains(scene_key, threshold=threshold):
            return False
        self.add(Memory(memory_id or self.new_id(), scene_key, dict(action_stats)))
        return True

    def retains(self, scene_key: SceneKey, *, threshold: float = DEFAULT_RETENTION_Q) -> bool:
        """Whether a solved scene is different enough to be retained: its best q against
        every held memory is below ``threshold`` (always, with no memories)."""
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"retention threshold must be in [0, 1], got {threshold!r}")
        _, q = self.best_q(scene_key)
        return not self._memories or q < threshold

    def new_id(self) -> str:
        """An unused memory id, ``m00000`` style."""
        k = len(self._memories)
        while f"m{k:05d}" in self._by_id:
            k += 1
        return f"m{k:05d}"

    def unique_id(self, base: str) -> str:
        """``base`` if no held memory has it, else ``{base}~2``, ``{base}~3``, … (runs of
        one scenario name their memories alike, ``{scenario}#{k}``)."""
        if base not in self._by_id:
            return base
        k = 2
        while f"{base}~{k}" in self._by_id:
            k += 1
        return f"{base}~{k}"

    # -- persistence ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": EXPERIENCE_FORMAT,
            "version": EXPERIENCE_FORMAT_VERSION,
            "metric": self.metric.to_dict(),
            "memories": [m.to_dict() for m in self._memories],
        }

    def save(self, path: str | Path, *, lock_timeout_s: float = DEFAULT_LOCK_TIMEOUT_S) -> Path:
        """Write the memory as JSON, replacing what the file holds (atomically, under its
        lock: :meth:`save_merged` adds to a file instead)."""
        p = Path(path)
        with _file_lock(p, lock_timeout_s):
            self._write(p)
        self._saved_ids = set(self._by_id)
        return p

    def save_merged(
        self,
        path: str | Path,
        *,
        threshold: float = DEFAULT_RETENTION_Q,
        lock_timeout_s: float = DEFAULT_LOCK_TIMEOUT_S,
    ) -> tuple[str, ...]:
        """Add the memories this one gained (since it was loaded or last saved) to the
        file as it is *now*; the ids they are saved under.

        Under the file's lock, the file is read again, so that what other processes added
        since is kept. A gained memory is judged by the retention rule against the
        memories those others added (the rest were there when it was retained) and is
        saved only if it is still different enough; an id the file already holds is made
        unique (:meth:`unique_id`). Afterwards this memory holds what the file holds. An
        unreadable file, or one of other RRV dimensions, is an :class:`ExperienceFileError`
        and the file is left as it was.
        """
        p = Path(path)
        gained = [m for m in self._memories if m.memory_id not in self._saved_ids]
        with _file_lock(p, lock_timeout_s):
            if p.exists():
                on_file = ExperienceMemory.load(p)
            else:  # gone since it was read: what this memory read from it goes back too
                on_file = ExperienceMemory(
                    self.metric, (m for m in self._memories if m.memory_id in self._saved_ids)
                )
            if gained and len(on_file) and gained[0].key.dimensions != on_file.dimensions:
                raise ExperienceFileError(
                    f"now holds memories of {on_file.dimensions}-d RRVs, this run's are "
                    f"{gained[0].key.dimensions}-d",
                    subject=str(p),
                    hint="remember into another file (--remember NEWFILE)",
                )
            others = ExperienceMemory(
                on_file.metric, (m for m in on_file if m.memory_id not in self._saved_ids)
            )
            kept = [m for m in gained if others.retains(m.key, threshold=threshold)]
            saved = []
            for m in kept:
                mid = on_file.unique_id(m.memory_id)
                on_file.add(m if mid == m.memory_id else Memory(mid, m.key, m.action_stats))
                saved.append(mid)
            if saved or not p.exists():
                on_file._write(p)
        self._hold(on_file)
        return tuple(saved)

    @property
    def dimensions(self) -> int | None:
        """The RRV dimension of the held memories (None with none)."""
        return self._memories[0].key.dimensions if self._memories else None

    def _hold(self, other: ExperienceMemory) -> None:
        """Hold exactly ``other``'s memories, as saved (its file's content)."""
        self._memories = list(other._memories)
        self._by_id = dict(other._by_id)
        self._index = None
        self.version += 1
        self._saved_ids = set(self._by_id)

    def _write(self, p: Path) -> None:
        # Under the file's lock: the temporary name is this file's alone.
        try:
            write_text_atomic(p, json.dumps(self.to_dict(), indent=None) + "\n")
        except OSError as exc:
            raise OutputError(
                f"cannot write the experience memory ({exc.strerror or exc})", subject=str(p)
            ) from None

    @classmethod
    def load(
        cls,
        path: str | Path,
        *,
        metric: SceneMetric | None = None,
        dimensions: int | None = None,
    ) -> ExperienceMemory:
        """Read a saved memory; ``metric`` overrides the stored one, ``dimensions`` is the
        RRV dimension its memories must have (the recall model's). Whatever the file
        holds, the answer is a memory or an :class:`ExperienceFileError` naming the file
        (:func:`check_memory_document`)."""
        p = Path(path)
        doc = _read_json(p)
        try:
            check_memory_document(doc)
        except _NotAMemory as exc:
            raise ExperienceFileError(
                f"not an experience memory: {exc}",
                subject=str(p),
                hint="give an experience memory (a file --remember wrote), or remember "
                "into a new file (--remember NEWFILE)",
            ) from None
        except _OtherVersion as exc:
            raise ExperienceFileError(
                str(exc),
                subject=str(p),
                hint=f"read it with the onboard that wrote it, or {_corrupt_hint(p)}",
            ) from None
        except ValueError as exc:
            raise ExperienceFileError(
                f"corrupt memory: {exc}", subject=str(p), hint=_corrupt_hint(p)
            ) from None
        try:
            stored = SceneMetric.from_dict(doc["metric"])
            memory = cls(metric or stored, [Memory.from_dict(d) for d in doc["memories"]])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            # check_memory_document accepts only what builds; this is its safety net.
            raise ExperienceFileError(
                f"corrupt memory: {exc}", subject=str(p), hint=_corrupt_hint(p)
            ) from None
        if dimensions is not None and memory.dimensions not in (None, dimensions):
            raise ExperienceFileError(
                f"its memories have {memory.dimensions}-d RRVs, the recall model's are "
                f"{dimensions}-d",
                subject=str(p),
                hint="use a memory made with this recall model (or give its --models), or "
                "start a new memory with --remember NEWFILE",
            )
        memory._saved_ids = set(memory._by_id)
        return memory


# -------------------------------------------------------------------- the file's lock


@contextmanager
def _file_lock(path: Path, timeout_s: float) -> Iterator[None]:
    """Hold the exclusive lock of the memory file ``path``: ``flock`` on ``{path}.lock``.

    The lock file is removed by its holder, while it holds it, so that none is left
    beside the memory. A process that waited on a removed file finds on waking that
    the name is not its file any more and locks anew; otherwise it and one that
    created a new file of that name would both hold "the" lock. A lock dies with its
    process, so a lock file left by a killed one never blocks; one held longer than
    ``timeout_s`` is an error.
    """
    lock = path.with_name(path.name + ".lock")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise OutputError(
                f"cannot create the lock file {lock} ({exc.strerror or exc})", subject=str(path)
            ) from None
        try:
            _flock_until(fd, deadline, path, lock, timeout_s)
            held = os.fstat(fd)
            try:
                now = os.stat(lock)
            except FileNotFoundError:
                now = None
            if now is not None and (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
                try:
                    yield
                finally:
                    with contextlib.suppress(OSError):
                        os.unlink(lock)
                return
        finally:
            os.close(fd)  # releases the lock


def _flock_until(fd: int, deadline: float, path: Path, lock: Path, timeout_s: float) -> None:
    import fcntl  # POSIX, as the robots and the benches are; imported here, where it is used

    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                raise ExperienceFileError(
                    f"another process has held its lock ({lock.name}) for {timeout_s:g} s",
                    subject=str(path),
                    hint="another onboard is writing this memory: run again when it is done",
                ) from None
            time.sleep(0.02)


# ---------------------------------------------------------------- reading and checking


class _NotAMemory(ValueError):
    """The document is JSON of another kind."""


class _OtherVersion(ValueError):
    """An experience memory of a format version this onboard does not read."""


class _HugeInteger:
    """A JSON integer too long to be a number of a memory (kept for its error message)."""

    def __init__(self, digits: int) -> None:
        self.digits = digits


_MAX_INT_DIGITS = 100  # no count or index of a memory is longer; beyond: an error


def _parse_int(text: str) -> int | _HugeInteger:
    return _HugeInteger(len(text)) if len(text) > _MAX_INT_DIGITS else int(text)


def _read_json(p: Path) -> Any:
    """The JSON document of the memory file ``p``, or an ExperienceFileError naming it."""
    try:
        # Only a regular file: a device or a pipe given as a memory could block forever.
        if p.exists() and not p.is_dir() and not p.is_file():
            raise ExperienceFileError("not a regular file", subject=str(p))
        raw = p.read_bytes()
    except FileNotFoundError:
        seed = models_dir() / "experience.json"
        raise ExperienceFileError(
            "no such experience file",
            subject=str(p),
            hint=f"make one with `onboard plan --scenario NAME --remember {_quoted(p)}`"
            + (f", or use the seed memory {seed}" if seed.is_file() else ""),
        ) from None
    except IsADirectoryError:
        raise ExperienceFileError(
            "is a folder, not an experience memory file", subject=str(p)
        ) from None
    except OSError as exc:
        raise ExperienceFileError(
            f"cannot read it ({exc.strerror or exc})", subject=str(p)
        ) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ExperienceFileError(
            f"not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start})",
            subject=str(p),
            hint=_corrupt_hint(p),
        ) from None
    try:
        return json.loads(text, parse_int=_parse_int)
    except RecursionError:
        what = "nested too deeply"
    except ValueError as exc:  # JSONDecodeError and the like
        what = _clip(str(exc), 120)
    raise ExperienceFileError(f"not JSON ({what})", subject=str(p), hint=_corrupt_hint(p))


def _corrupt_hint(p: Path) -> str:
    # The hint must work as given: remembering into the same path would read the same
    # bad file again, so it says where to move it first.
    aside = p.with_name(p.name + ".bad")
    return (
        f"keep it aside (`mv {_quoted(p)} {_quoted(aside)}`) and start a new memory there "
        "with --remember, or remember into another file (--remember NEWFILE)"
    )


def _quoted(p: Path) -> str:
    return shlex.quote(str(p))


def _clip(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def _describe(v: Any) -> str:
    """A JSON value as an error message names it (short, one line)."""
    if isinstance(v, _HugeInteger):
        return f"an integer of {v.digits} digits"
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return _clip(repr(v), 40)
    if isinstance(v, str):
        return "the string " + _clip(repr(v), 40)
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


def _number(v: Any, where: str) -> float:
    if isinstance(v, _HugeInteger):
        raise ValueError(f"{where} is {_describe(v)}, not a number of a memory")
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{where} must be a number, got {_describe(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise ValueError(f"{where} must be a finite number, got {_describe(v)}") from None
    if not math.isfinite(x):
        raise ValueError(f"{where} must be a finite number, got {_describe(v)}")
    return x


def _count(v: Any, where: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ValueError(f"{where} must be an integer >= {minimum}, got {_describe(v)}")
    return v


def _object(v: Any, where: str, keys: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ValueError(f"{where} must be an object with {', '.join(keys)}; got {_describe(v)}")
    missing = [k for k in keys if k not in v]
    if missing:
        raise ValueError(f"{where} has no {missing[0]!r}")
    extra = [k for k in v if k not in keys]
    if extra:
        raise ValueError(f"{where} has an unknown key {_clip(repr(extra[0]), 40)}")
    return v


def _list(v: Any, where: str, what: str) -> list[Any]:
    if not isinstance(v, list):
        raise ValueError(f"{where} must be a list of {what}, got {_describe(v)}")
    return v


_TOP_KEYS = ("format", "version", "metric", "memories")
_METRIC_KEYS = ("rrv_scale", "position_sigma_m", "match_min", "anchors_per_object")
_MEMORY_KEYS = ("memory_id", "objects", "actions")
_OBJECT_KEYS = ("object_id", "rrv", "xy_m")


def _kind_of(doc: Any) -> str:
    """What a JSON document that is not a memory seems to be."""
    if not isinstance(doc, dict):
        return f"the document is {_describe(doc)}"
    if "scenario" in doc and "actions" in doc:
        return "it looks like a plan (give it to `sim-hw execute --plan`)"
    if "objects" in doc and ("scene" in doc or "name" in doc):
        return "it looks like a scene (give it to --scenario)"
    if "n_components" in doc:
        return "it looks like a recall model's manifest (its folder goes to --models)"
    return f"no format {EXPERIENCE_FORMAT!r}"


def check_memory_document(doc: Any) -> None:
    """ValueError saying where and how the JSON ``doc`` is not an experience memory, as
    :meth:`ExperienceMemory.to_dict` writes it: every key present and no other, finite
    numbers, ids unique, one RRV dimension, action names that name the memory's objects
    (a :class:`_NotAMemory` for a document of another kind, an :class:`_OtherVersion`
    for another format version)."""
    if not isinstance(doc, dict) or doc.get("format") != EXPERIENCE_FORMAT:
        raise _NotAMemory(_kind_of(doc))
    if doc.get("version") != EXPERIENCE_FORMAT_VERSION:
        raise _OtherVersion(
            f"format version {_describe(doc.get('version'))}, this onboard reads "
            f"{EXPERIENCE_FORMAT_VERSION}"
        )
    _object(doc, "the document", _TOP_KEYS)
    metric = _object(doc["metric"], "metric", _METRIC_KEYS)
    for name in ("rrv_scale", "position_sigma_m"):
        if _number(metric[name], f"metric.{name}") <= 0:
            raise ValueError(f"metric.{name} must be > 0, got {_describe(metric[name])}")
    if not 0.0 <= _number(metric["match_min"], "metric.match_min") < 1.0:
        raise ValueError(f"metric.match_min must be in [0, 1), got {metric['match_min']!r}")
    _count(metric["anchors_per_object"], "metric.anchors_per_object", 1)
    dims: int | None = None
    first_rrv = ""  # where the first RRV is, which sets the dimension
    seen: set[str] = set()
    for i, mem in enumerate(_list(doc["memories"], "memories", "memories")):
        where = f"memories[{i}]"
        _object(mem, where, _MEMORY_KEYS)
        mid = mem["memory_id"]
        if not isinstance(mid, str) or not mid:
            raise ValueError(f"{where}.memory_id must be a non-empty string, got {_describe(mid)}")
        if mid in seen:
            raise ValueError(f"{where}.memory_id {_clip(repr(mid), 40)} is used twice")
        seen.add(mid)
        objects = _list(mem["objects"], f"{where}.objects", "objects")
        if not objects:
            raise ValueError(f"{where}.objects is empty")
        for j, obj in enumerate(objects):
            at = f"{where}.objects[{j}]"
            _object(obj, at, _OBJECT_KEYS)
            if not isinstance(obj["object_id"], str):
                raise ValueError(
                    f"{at}.object_id must be a string, got {_describe(obj['object_id'])}"
                )
            rrv = _list(obj["rrv"], f"{at}.rrv", "numbers")
            for k, x in enumerate(rrv):
                _number(x, f"{at}.rrv[{k}]")
            if dims is None:
                if not rrv:
                    raise ValueError(f"{at}.rrv is empty")
                dims, first_rrv = len(rrv), f"{at}.rrv"
            elif len(rrv) != dims:
                raise ValueError(f"{at}.rrv has {len(rrv)} numbers, {first_rrv} {dims}")
            xy = _list(obj["xy_m"], f"{at}.xy_m", "two numbers")
            if len(xy) != 2:
                raise ValueError(f"{at}.xy_m must be two numbers (x, y), got {_describe(xy)}")
            for k, x in enumerate(xy):
                _number(x, f"{at}.xy_m[{k}]")
        actions = mem["actions"]
        if not isinstance(actions, dict):
            raise ValueError(
                f"{where}.actions must be an object of action name: [visits, mean reward], "
                f"got {_describe(actions)}"
            )
        for name, stat in actions.items():
            at = f"{where}.actions[{_clip(repr(name), 40)}]"
            try:
                index, *_ = parse_action_name(name)
            except ValueError:
                raise ValueError(
                    f"{at}: not a push-action name (o{{i}}:d{{k}}:x{{offset}}:t{{s}})"
                ) from None
            if index >= len(objects):
                raise ValueError(f"{at} pushes object {index} of a {len(objects)}-object scene")
            if not isinstance(stat, list) or len(stat) != 2:
                raise ValueError(f"{at} must be [visits, mean reward], got {_describe(stat)}")
            _count(stat[0], f"{at} visits", 0)
            _number(stat[1], f"{at} mean reward")


def translate_actions(
    action_stats: Mapping[str, ActionStat], correspondence: Mapping[int, int]
) -> dict[str, float]:
    """Move scores renamed from memory object indices to query ones; unmatched dropped."""
    out: dict[str, float] = {}
    for name, stat in action_stats.items():
        j, *rest = parse_action_name(name)  # a joint push keeps its number of robots
        i = correspondence.get(j)
        if i is not None:
            out[action_name(i, *rest)] = move_score(stat)
    return out


SceneOfStateFn = Callable[[Any], list[SceneObject]]


class ObstructionExperience:
    """The planner's experience provider for obstructions (module docstring)."""

    def __init__(
        self,
        memory: ExperienceMemory,
        method: RecallMethod,
        scene_of_state: SceneOfStateFn,
        *,
        cache_size: int = 65536,
        min_quality: float = DEFAULT_RECALL_Q,
        cache_key: Callable[[Hashable], Hashable] | None = None,
    ) -> None:
        if not 0.0 <= min_quality <= 1.0:
            raise ValueError(f"min_quality must be in [0, 1], got {min_quality!r}")
        self.min_quality = min_quality
        self.cache_key = cache_key  # the planner's key → what the answer depends on
        self.memory = memory
        self.method = method
        self.scene_of_state = scene_of_state
        self.cache_size = cache_size
        self._cache: OrderedDict[Hashable, Recall | None] = OrderedDict()
        self._version = memory.version
        self.recalls = 0  # cache misses: recalls actually run
        self.hits = 0

    def recall(self, state: Any, key: Hashable) -> Recall | None:
        if self._version != self.memory.version:
            self._cache.clear()
            self._version = self.memory.version
        if self.cache_key is not None:
            key = self.cache_key(key)
        if key in self._cache:
            self._cache.move_to_end(key)
            self.hits += 1
            return self._cache[key]
        answer = self._recall(state)
        self.recalls += 1
        self._cache[key] = answer
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return answer

    def _recall(self, state: Any) -> Recall | None:
        if len(self.memory) == 0:
            return None
        query = SceneKey.from_objects(self.scene_of_state(state))
        result = self.method.recall(query, self.memory.index)
        if result is None or result.q <= 0.0 or result.q < self.min_quality:
            return None
        stats = self.memory[result.memory_id].action_stats
        scores = translate_actions(stats, result.correspondence)
        return Recall(quality=result.q, scores=scores, memory_id=result.memory_id)
