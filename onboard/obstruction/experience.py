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
  naming it.
* :class:`ObstructionExperience` — the planner's
  :class:`~onboard.planning.experience.ExperienceProvider`: builds the search state's
  scene key, recalls the best memory with a recall method (loop closure or saccades),
  and translates the memory's actions into the current scene's names through the
  correspondence (memory object j → query object i: ``o{j}:…`` becomes ``o{i}:…``;
  moves on unmatched memory objects are dropped). The move score is

      e(i, m) = clip(mean_reward, 0, 1) · visits / (visits + 1)

  the stored mean reward shrunk towards 0 for rarely tried moves (a move tried once
  counts half), so that a lucky single rollout does not bias the search as much as a
  well-explored good move. Answers are cached per state key (LRU) and dropped when the
  memory changes.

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

import json
import math
import os
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from onboard.errors import OnboardError, OutputError
from onboard.obstruction.actions import action_name, parse_action_name
from onboard.obstruction.scene import (
    LoopClosureMatcher,
    RecallMethod,
    SceneIndex,
    SceneKey,
    SceneMetric,
    SceneObject,
)
from onboard.planning.experience import Recall

__all__ = [
    "DEFAULT_RECALL_Q",
    "DEFAULT_RETENTION_Q",
    "EXPERIENCE_FORMAT",
    "EXPERIENCE_FORMAT_VERSION",
    "ActionStat",
    "ExperienceFileError",
    "ExperienceMemory",
    "Memory",
    "ObstructionExperience",
    "move_score",
]

DEFAULT_RETENTION_Q = 0.8  # keep a solved scene only if its best q is below this
DEFAULT_RECALL_Q = 0.6  # recall a memory only if its q reaches this (module docstring)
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
        self.version = 0  # bumped on every change (providers drop their caches)
        for m in memories:
            self.add(m)

    def __len__(self) -> int:
        return len(self._memories)

    def __iter__(self):
        return iter(self._memories)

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

    # -- persistence ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": EXPERIENCE_FORMAT,
            "version": EXPERIENCE_FORMAT_VERSION,
            "metric": self.metric.to_dict(),
            "memories": [m.to_dict() for m in self._memories],
        }

    def save(self, path: str | Path) -> Path:
        """Write the memory as JSON (atomically: a temporary file, then a rename)."""
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        try:
            tmp.write_text(json.dumps(self.to_dict(), indent=None) + "\n")
            os.replace(tmp, p)
        except OSError as exc:
            raise OutputError(
                f"cannot write the experience memory ({exc})", subject=str(p)
            ) from None
        return p

    @classmethod
    def load(cls, path: str | Path, *, metric: SceneMetric | None = None) -> ExperienceMemory:
        """Read a saved memory; ``metric`` overrides the stored one. Any problem is an
        :class:`ExperienceFileError` naming the file."""
        p = Path(path)
        hint = (
            "restore the file, or start a new memory in its place with "
            "`onboard plan --scenario NAME --remember FILE`"
        )
        try:
            doc = json.loads(p.read_text())
        except FileNotFoundError:
            raise ExperienceFileError(
                "no such experience file",
                subject=str(p),
                hint="make one with `onboard plan --scenario NAME --remember FILE`, or "
                "use the seed memory models/experience.json",
            ) from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ExperienceFileError(
                f"not readable JSON ({exc})", subject=str(p), hint=hint
            ) from None
        if not isinstance(doc, dict) or doc.get("format") != EXPERIENCE_FORMAT:
            raise ExperienceFileError(
                f"not an experience memory (no format {EXPERIENCE_FORMAT!r})",
                subject=str(p),
                hint=hint,
            )
        if doc.get("version") != EXPERIENCE_FORMAT_VERSION:
            raise ExperienceFileError(
                f"format version {doc.get('version')!r}, this onboard reads "
                f"{EXPERIENCE_FORMAT_VERSION}",
                subject=str(p),
                hint="rebuild the memory with this version",
            )
        try:
            stored = SceneMetric.from_dict(doc["metric"])
            mems = [Memory.from_dict(d) for d in doc["memories"]]
            return cls(metric or stored, mems)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            what = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
            raise ExperienceFileError(
                f"corrupt memory: {what}", subject=str(p), hint=hint
            ) from None


def translate_actions(
    action_stats: Mapping[str, ActionStat], correspondence: Mapping[int, int]
) -> dict[str, float]:
    """Move scores renamed from memory object indices to query ones; unmatched dropped."""
    out: dict[str, float] = {}
    for name, stat in action_stats.items():
        j, k, offset, duration = parse_action_name(name)
        i = correspondence.get(j)
        if i is not None:
            out[action_name(i, k, offset, duration)] = move_score(stat)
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
    ) -> None:
        if not 0.0 <= min_quality <= 1.0:
            raise ValueError(f"min_quality must be in [0, 1], got {min_quality!r}")
        self.min_quality = min_quality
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
