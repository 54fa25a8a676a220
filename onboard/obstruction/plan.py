"""Scene files and plan documents: what ``onboard plan`` reads and writes, and what
``sim-hw execute`` reads back.

A scene file is an :class:`~onboard.obstruction.world.ObstructionScene` in JSON (the
scene itself, or a document holding it under ``"scene"``, as ``sim-hw scenarios
--export`` writes): a file path, or a name looked up in the scenarios folder (default
``models/scenarios``). :func:`read_scene` is the one reader of a scene file, for every
command; the document's keys and limits are those of
:meth:`ObstructionScene.from_dict`.

The plan document (:meth:`onboard.obstruction.session.PlanResult.to_dict`, ``onboard
plan --json``/``--out``) lists the actions with their parameters and the pushed
object's id, the fingerprint of the scene it was made for (``scene_sha256``:
:meth:`ObstructionScene.fingerprint`), the predicted utility and the search statistics.
:func:`read_plan` is its one reader, and :meth:`PlanDocument.actions_for` checks it
against the scene it is to run in: the scenario's name, the fingerprint, and each
action's object index and id. A plan made for a team (``robots`` > 1) also says, per
action, which of the scene's robots make it (``robot_indices``), and a joint push's
action its ``n_robots``; the reader checks that they agree (distinct indices of the
team, as many as the push needs) and :meth:`PlanDocument.actions_for` that the scene
has that many robots. A plan without these keys is a one-robot plan, as before.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.manifest import read_json, versioned_document
from onboard.obstruction.actions import PushAction
from onboard.obstruction.world import ObstructionScene

__all__ = [
    "PLAN_FORMAT_VERSION",
    "PlanDocument",
    "describe_push",
    "load_scene",
    "plan_actions",
    "plan_from_document",
    "read_plan",
    "read_scene",
    "scene_from_document",
]

PLAN_FORMAT_VERSION = 2
"""Version 2 adds ``scene_sha256`` and an ``object_id`` to every action. Version-1 plans
are still read when they hold the scene they were made for (every plan ``onboard plan``
wrote does): the fingerprint is then that scene's."""

_READS_PLAN_VERSIONS = (1,)
_PLAN_HINT = "write one with `onboard plan --scenario NAME --out PLAN.json`"
_SCENE_HINT = "`sim-hw scenarios --export DIR` writes valid scene files to start from"
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


def read_scene(path: str | Path) -> ObstructionScene:
    """The scene in the file at ``path``; ConfigError naming the file when it cannot be
    read, is not JSON or is not a valid scene (:func:`scene_from_document`)."""
    doc = read_json(path, error=ConfigError, kind="scene", remedy=_SCENE_HINT)
    return scene_from_document(doc, source=str(path))


def scene_from_document(doc: Any, *, source: str) -> ObstructionScene:
    """The scene of a JSON value: a scene document, or one holding it under ``"scene"``
    (``sim-hw scenarios --export``, a plan); any other value is a ConfigError naming
    ``source``."""
    if isinstance(doc, dict) and "scene" in doc:
        doc = doc["scene"]
    return ObstructionScene.from_dict(doc, source=source)


#: Where in a scenarios folder the cooperative scenarios are (outside the suite: they
#: need several robots, so the suite's one-robot benchmarks do not take them).
COOPERATIVE_FOLDER = "cooperative"


def load_scene(name_or_path: str, scenarios_dir: str | Path | None = None) -> ObstructionScene:
    """A scene from a JSON file, or by name from ``scenarios_dir`` (default: the shipped
    suite, :func:`onboard.paths.scenarios_dir`) or its ``cooperative/`` folder, read by
    :func:`read_scene`."""
    from onboard.paths import scenarios_dir as default_scenarios

    folder = Path(scenarios_dir) if scenarios_dir is not None else default_scenarios()
    p = Path(name_or_path)
    if not p.suffix:
        p = folder / f"{name_or_path}.json"
        if not p.exists() and (folder / COOPERATIVE_FOLDER / p.name).exists():
            p = folder / COOPERATIVE_FOLDER / p.name
    if not p.exists():
        known = sorted(q.stem for q in folder.glob("*.json"))
        known += sorted(q.stem for q in (folder / COOPERATIVE_FOLDER).glob("*.json"))
        hint = f"known in {folder}: {', '.join(known)}"
        if not known:
            hint = f"{folder} holds no scenarios; `sim-hw scenarios --export {folder}` writes them"
        raise ConfigError(f"no scenario {name_or_path!r}", subject=str(p), hint=hint)
    return read_scene(p)


def describe_push(action: PushAction, object_id: str) -> str:
    """A push in words, as the commands print it."""
    words = (
        f"push {object_id} towards {action.direction_name} at {action.offset:+.1f} of its "
        f"face for {action.duration_s:g} s"
    )
    return words if action.n_robots == 1 else f"{words}, {action.n_robots} robots side by side"


@dataclass(frozen=True)
class PlanDocument:
    """A plan document as read and checked by :func:`plan_from_document`."""

    source: str  # the file (or what the document came from), named by every error
    format_version: int
    scenario: str  # the name of the scene it was made for
    scene_sha256: str  # that scene's fingerprint
    actions: tuple[dict[str, Any], ...]  # as written; each has valid push fields
    predicted_utility: float | None
    robots: int = 1  # the team the plan was made for: the scene's first ``robots`` robots
    # Per action, the robots that make it (scene robot indices), None where not named.
    robot_indices: tuple[tuple[int, ...] | None, ...] = ()

    def actions_for(self, scene: ObstructionScene, *, scene_source: str) -> list[PushAction]:
        """The plan's pushes, if this plan was made for ``scene`` (read from
        ``scene_source``): same name, same fingerprint, and each action's object index
        holds the object it names. ConfigError naming the plan (and the scene) if not."""
        replan = f"plan it with `onboard plan --scenario {scene_source} --out {self.source}`"
        if self.scenario != scene.name:
            raise ConfigError(
                f"the plan is for scenario {self.scenario!r}, not {scene.name!r}",
                subject=self.source,
                hint=replan,
            )
        actual = scene.fingerprint()
        if actual != self.scene_sha256:
            raise ConfigError(
                f"the plan was made for another version of scene {scene.name!r} than "
                f"{scene_source} (scene_sha256 {self.scene_sha256[:12]}…, {scene_source} "
                f"has {actual[:12]}…)",
                subject=self.source,
                hint=f"the scene changed since it was planned: {replan}",
            )
        if self.robots > len(scene.robots):
            raise ConfigError(
                f"the plan is for {self.robots} robots, scene {scene.name!r} has start "
                f"poses for {len(scene.robots)}",
                subject=self.source,
                hint=replan,
            )
        return _actions(scene, self.actions, self.source, hint=replan)


def read_plan(path: str | Path) -> PlanDocument:
    """The plan document in the file at ``path``; ConfigError naming the file when it
    is missing, not JSON, or not a plan (:func:`plan_from_document`)."""
    doc = read_json(path, error=ConfigError, kind="plan", remedy=_PLAN_HINT)
    return plan_from_document(doc, source=str(path))


def plan_from_document(doc: Any, *, source: str) -> PlanDocument:
    """The plan of a JSON value, checked as far as it can be without the scene: a
    readable format version, a scenario name, the scene's fingerprint, and actions with
    valid push fields. Any other value is a ConfigError naming ``source``."""
    d = versioned_document(
        doc,
        source=source,
        version=PLAN_FORMAT_VERSION,
        error=ConfigError,
        kind="plan",
        remedy=_PLAN_HINT,
        also_reads=_READS_PLAN_VERSIONS,
    )
    version = d["format_version"]
    if not isinstance(d.get("actions"), list):
        raise ConfigError("not a plan (no list of actions)", subject=source, hint=_PLAN_HINT)
    scenario = d.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        raise ConfigError("the plan names no scenario", subject=source, hint=_PLAN_HINT)
    actions = []
    for k, a in enumerate(d["actions"]):
        if not isinstance(a, dict):
            raise ConfigError(f"action {k} is not a JSON object", subject=source, hint=_PLAN_HINT)
        _check_action_fields(a, k, source, needs_object_id=version >= 2)
        actions.append(a)
    predicted = d.get("predicted_utility")
    utility = _finite(predicted)
    if predicted is not None and (utility is None or utility < 0.0):
        shown = repr(predicted) if len(repr(predicted)) <= 40 else repr(predicted)[:37] + "..."
        raise ConfigError(
            f"predicted_utility {shown} is not a finite number >= 0",
            subject=source,
            hint=_PLAN_HINT,
        )
    if version >= 2:
        sha = d.get("scene_sha256")
        if not (isinstance(sha, str) and _SHA256.match(sha)):
            raise ConfigError(
                "the plan has no scene_sha256 (64 hex digits): nothing says which scene it "
                "was made for",
                subject=source,
                hint=_PLAN_HINT,
            )
    elif "scene" in d:
        sha = scene_from_document(d["scene"], source=f"{source} (its scene)").fingerprint()
    else:
        raise ConfigError(
            "a version-1 plan without its scene: nothing says which scene it was made for",
            subject=source,
            hint=f"plan again: {_PLAN_HINT}",
        )
    robots, who = _team_of(d, actions, source)
    return PlanDocument(
        source=source,
        format_version=version,
        scenario=scenario,
        scene_sha256=sha,
        actions=tuple(actions),
        predicted_utility=utility,
        robots=robots,
        robot_indices=who,
    )


def _team_of(
    d: dict[str, Any], actions: list[dict[str, Any]], source: str
) -> tuple[int, tuple[tuple[int, ...] | None, ...]]:
    """The plan's team size and each action's robots; ConfigError where they disagree."""
    robots = d.get("robots", 1)
    if isinstance(robots, bool) or not isinstance(robots, int) or robots < 1:
        raise ConfigError(
            f"robots {robots!r:.40} is not a number of robots (an integer >= 1)",
            subject=source,
            hint=_PLAN_HINT,
        )
    who: list[tuple[int, ...] | None] = []
    for k, a in enumerate(actions):
        n = a.get("n_robots", 1)  # checked by _check_action_fields
        if n > robots:
            raise ConfigError(
                f"action {k} is a push by {n} robots, the plan is for {robots}",
                subject=source,
                hint=_PLAN_HINT,
            )
        raw = a.get("robot_indices")
        if raw is None:
            who.append(None)
            continue
        ok = isinstance(raw, list) and all(
            isinstance(j, int) and not isinstance(j, bool) and 0 <= j < robots for j in raw
        )
        if not ok or len(set(raw)) != len(raw) or len(raw) != n:
            raise ConfigError(
                f"action {k}: robot_indices {raw!r:.60} are not {n} distinct robots of the "
                f"plan's {robots} (0..{robots - 1})",
                subject=source,
                hint=_PLAN_HINT,
            )
        who.append(tuple(raw))
    return robots, tuple(who)


def plan_actions(
    scene: ObstructionScene, plan: PlanDocument | dict[str, Any], *, source: str = "plan"
) -> list[PushAction]:
    """The actions of a plan, checked against the scene: a :class:`PlanDocument` by
    :meth:`PlanDocument.actions_for`; a bare ``{"actions": [...]}`` (a library caller's
    list) action by action, errors naming ``source`` and the action's position."""
    if isinstance(plan, PlanDocument):
        return plan.actions_for(scene, scene_source=source)
    raw = plan.get("actions", []) if isinstance(plan, dict) else None
    if not isinstance(raw, list):
        raise ConfigError("not a plan (no list of actions)", subject=source)
    for k, a in enumerate(raw):
        if not isinstance(a, dict):
            raise ConfigError(f"action {k} is not a JSON object", subject=source)
    return _actions(scene, raw, source, hint="")


def _finite(value: object) -> float | None:
    """``value`` as a finite float, None for anything else (booleans, overflowing
    integers and non-numbers included)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _check_action_fields(a: dict[str, Any], k: int, source: str, *, needs_object_id: bool) -> None:
    """ConfigError unless action ``k`` has valid push fields (its object index is
    checked against the scene later), a consistent name, and an object id if needed."""
    i = a.get("object_index")
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise ConfigError(
            f"action {k}: object_index {i!r} is not an integer >= 0",
            subject=source,
            hint=_PLAN_HINT,
        )
    for key in ("offset", "duration_s"):
        # PushAction.from_dict takes what float() takes: "0.3" and true are not numbers here.
        if key in a and _finite(a[key]) is None:
            raise ConfigError(
                f"action {k}: {key} {a[key]!r:.40} is not a finite number",
                subject=source,
                hint=_PLAN_HINT,
            )
    try:
        push = PushAction.from_dict(a, n_objects=i + 1)
    except ValueError as exc:
        raise ConfigError(f"action {k}: {exc}", subject=source, hint=_PLAN_HINT) from None
    name = a.get("name")
    if name is not None and name != push.name:
        raise ConfigError(
            f"action {k}: name {name!r} is not the push its fields give ({push.name})",
            subject=source,
            hint="fix the fields or drop the name",
        )
    oid = a.get("object_id")
    if (needs_object_id or oid is not None) and not (isinstance(oid, str) and oid):
        raise ConfigError(
            f"action {k}: no object_id naming the object it pushes",
            subject=source,
            hint=_PLAN_HINT,
        )


def _actions(scene: ObstructionScene, raw: Any, source: str, *, hint: str) -> list[PushAction]:
    acts = []
    for k, a in enumerate(raw):
        try:
            push = PushAction.from_dict(a, n_objects=len(scene.objects))
        except ValueError as exc:
            raise ConfigError(f"action {k}: {exc}", subject=source, hint=hint) from None
        oid = a.get("object_id")
        have = scene.objects[push.object_index].spec.object_id
        if oid is not None and oid != have:
            raise ConfigError(
                f"action {k} pushes {oid!r}, but object {push.object_index} of scene "
                f"{scene.name!r} is {have!r}",
                subject=source,
                hint=hint,
            )
        acts.append(push)
    return acts
