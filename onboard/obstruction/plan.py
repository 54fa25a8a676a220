"""Scenario files and plan documents: what ``onboard plan`` reads and writes.

A scenario is an :class:`~onboard.obstruction.world.ObstructionScene` in JSON: a file
path, or a name looked up in the scenarios folder (default ``models/scenarios``, written
by ``sim-hw scenarios --export``). The plan document
(:meth:`onboard.obstruction.session.PlanResult.to_dict`, ``onboard plan --json``/``--out``)
lists the actions with their parameters, the predicted utility and the search
statistics; ``sim-hw execute`` reads it back (:func:`read_plan`, :func:`plan_actions`)
and runs it in the emulated world.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.manifest import read_versioned_json
from onboard.obstruction.actions import PushAction
from onboard.obstruction.world import ObstructionScene

__all__ = [
    "PLAN_FORMAT_VERSION",
    "load_scene",
    "plan_actions",
    "read_plan",
]

PLAN_FORMAT_VERSION = 1


def load_scene(name_or_path: str, scenarios_dir: str | Path | None = None) -> ObstructionScene:
    """A scene from a JSON file, or by name from ``scenarios_dir`` (default: the shipped
    suite, :func:`onboard.paths.scenarios_dir`)."""
    from onboard.paths import scenarios_dir as default_scenarios

    folder = Path(scenarios_dir) if scenarios_dir is not None else default_scenarios()
    p = Path(name_or_path)
    if not p.suffix:
        p = folder / f"{name_or_path}.json"
    if not p.exists():
        known = sorted(q.stem for q in folder.glob("*.json"))
        hint = f"known in {folder}: {', '.join(known)}"
        if not known:
            hint = f"{folder} holds no scenarios; `sim-hw scenarios --export {folder}` writes them"
        raise ConfigError(f"no scenario {name_or_path!r}", subject=str(p), hint=hint)
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"not valid JSON ({exc})", subject=str(p)) from None
    return ObstructionScene.from_dict(doc.get("scene", doc))


def read_plan(path: str | Path) -> dict[str, Any]:
    """A plan document written by ``onboard plan --out``; ConfigError naming the file
    when it is missing, not JSON, or not a plan of this format version."""
    p = Path(path)
    hint = "write one with `onboard plan --scenario NAME --out PLAN.json`"
    doc = read_versioned_json(
        p, version=PLAN_FORMAT_VERSION, error=ConfigError, kind="plan", remedy=hint
    )
    if not isinstance(doc.get("actions"), list):
        raise ConfigError("not a plan (no list of actions)", subject=str(p), hint=hint)
    if not isinstance(doc.get("scenario"), str):
        raise ConfigError("the plan names no scenario", subject=str(p), hint=hint)
    return doc


def plan_actions(
    scene: ObstructionScene, plan: dict[str, Any], *, source: str = "plan"
) -> list[PushAction]:
    """The actions of a plan document, checked against the scene (errors name ``source``
    and the action's position in the plan)."""
    acts = []
    for k, a in enumerate(plan.get("actions", [])):
        if not isinstance(a, dict):
            raise ConfigError(f"action {k} is not a JSON object", subject=source)
        try:
            acts.append(PushAction.from_dict(a, n_objects=len(scene.objects)))
        except ValueError as exc:
            raise ConfigError(f"action {k}: {exc}", subject=source) from None
    return acts
