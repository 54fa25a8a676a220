"""``onboard plan``: plan one obstruction scenario offline in the imagination.

A scenario is an :class:`~onboard.obstruction.world.ObstructionScene` in JSON: a file
path, or a name looked up in the scenarios folder (default ``models/scenarios``, written
by ``sim-hw scenarios --export``). The plan document (``--json``) lists the actions with
their parameters, the predicted utility and the search statistics; ``sim-hw execute``
takes it and runs it in the emulated world.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.manifest import read_versioned_json
from onboard.obstruction.actions import PushAction
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.imagination import Imagination, ImaginedState
from onboard.obstruction.world import ObstructionScene

__all__ = [
    "DIRECTION_NAMES",
    "PLAN_FORMAT_VERSION",
    "check_budget",
    "load_scene",
    "plan_scene",
    "read_plan",
    "replay_plan",
]

PLAN_FORMAT_VERSION = 1
DIRECTION_NAMES = ("+x", "+y", "-x", "-y")  # push directions 0..3, arena frame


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


def _state_doc(state: ImaginedState) -> dict[str, Any]:
    return {
        "positions_m": [list(p) for p in state.positions_m],
        "orientations_xyzw": [list(q) for q in state.orientations_xyzw],
        "robot": [state.robot.x_m, state.robot.y_m, state.robot.yaw_rad],
    }


def check_budget(budget_s: float | None, iterations: int | None) -> None:
    """ConfigError unless the budget is a positive, finite time and/or iteration count."""
    if budget_s is None and iterations is None:
        raise ConfigError("no budget", subject="budget", hint="give --budget-s or --iterations")
    if budget_s is not None and not (math.isfinite(budget_s) and budget_s > 0):
        raise ConfigError(
            f"the time budget must be a positive number of seconds, got {budget_s}",
            subject="--budget-s",
        )
    if iterations is not None and iterations < 1:
        raise ConfigError(
            f"the iteration budget must be at least 1, got {iterations}", subject="--iterations"
        )


def plan_scene(
    scene: ObstructionScene,
    *,
    algo: str = "tts",
    budget_s: float | None = 5.0,
    iterations: int | None = None,
    seed: int = 0,
    experience: Any = None,
    budget_m: float = 3.0,
    tree: dict[str, Any] | None = None,
    stop_on_goal: bool = False,
) -> tuple[dict[str, Any], ImaginedState, ImaginedState]:
    """Search; returns the plan document and the initial and predicted final states.
    With ``tree`` (a dict), the search tree's JSON export is put into it."""
    from onboard.planning import Budget, SearchConfig, search

    if algo not in ("uct", "tts", "ebtts"):
        raise ConfigError(f"unknown algorithm {algo!r}", subject="algo", hint="uct, tts or ebtts")
    if algo == "ebtts" and experience is None:
        raise ConfigError(
            "ebtts needs an experience memory", subject="--algo", hint="give --memory FILE"
        )
    check_budget(budget_s, iterations)
    if not (math.isfinite(budget_m) and budget_m > 0):
        raise ConfigError(
            f"the resource budget must be a positive number of metres, got {budget_m}",
            subject="--budget-m",
        )
    config = SearchConfig(
        transpositions=algo != "uct",
        horizon=0,
        seed=seed,
        stop_on_goal=stop_on_goal,
        guided_expansion=True,  # acts only at recalled nodes, so only in EBTTS
    )
    t0 = time.perf_counter()
    with Imagination(scene) as im:
        domain = ObstructionDomain(im, budget_m=budget_m)
        s0 = domain.initial_state()
        u0 = domain.utility(s0)
        out = search(
            domain,
            Budget(iterations=iterations, time_s=budget_s),
            config,
            experience=experience if algo == "ebtts" else None,
            include_tree=tree is not None,
        )
        if tree is not None and out.tree is not None:
            tree.update(out.tree)
        search_pushes = im.pushes
        state = s0
        for a in out.plan.actions:
            state = im.push(state, a).state
        final_u = im.utility(state).score
    doc = {
        "format_version": PLAN_FORMAT_VERSION,
        "scenario": scene.name,
        "algo": algo,
        "seed": seed,
        "budget_s": budget_s,
        "iterations_budget": iterations,
        "initial_utility": u0,
        "predicted_utility": final_u,
        "reaches_goal": bool(out.plan.reaches_goal),
        "resources_used_m": out.plan.resources_used,
        "actions": [
            {
                "name": a.name,
                "object_index": a.object_index,
                "object_id": scene.objects[a.object_index].spec.object_id,
                "direction": a.direction,
                "offset": a.offset,
                "duration_s": a.duration_s,
            }
            for a in out.plan.actions
        ],
        "imagined_pushes": search_pushes,
        "wall_s": round(time.perf_counter() - t0, 3),
        "stats": out.stats.to_json(),
        "predicted_final_state": _state_doc(state),
        "scene": scene.to_dict(),
    }
    return doc, s0, state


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


def replay_plan(
    scene: ObstructionScene, plan: dict[str, Any], *, source: str = "plan"
) -> list[PushAction]:
    """The actions of a plan document, checked against the scene (errors name ``source``)."""
    acts = []
    for k, a in enumerate(plan.get("actions", [])):
        try:
            act = PushAction(
                int(a["object_index"]),
                int(a["direction"]),
                float(a["offset"]),
                float(a["duration_s"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"action {k} is malformed ({exc.__class__.__name__}: {exc})", subject=source
            ) from None
        if not (0 <= act.object_index < len(scene.objects)) or act.direction not in range(4):
            raise ConfigError(
                f"action {k} (object {act.object_index}, direction {act.direction}) does not "
                f"fit the scene: it has {len(scene.objects)} objects, directions are 0..3",
                subject=source,
            )
        if not (math.isfinite(act.offset) and -1.0 <= act.offset <= 1.0):
            raise ConfigError(
                f"action {k}: offset {act.offset} is not a fraction of the face in [-1, 1]",
                subject=source,
            )
        if not (math.isfinite(act.duration_s) and 0.0 < act.duration_s <= 60.0):
            raise ConfigError(
                f"action {k}: duration {act.duration_s} s is not in (0, 60]", subject=source
            )
        acts.append(act)
    return acts


def draw_plan(
    scene: ObstructionScene,
    before: ImaginedState,
    after: ImaginedState,
    path: str | Path,
    *,
    title: str = "",
    actions: list[dict[str, Any]] | None = None,
) -> Path:
    """Top-down before/after picture with the widest path and its narrowest gap, the
    objects numbered as the plan's actions name them, a legend, and (with ``actions``,
    the plan document's) the pushes listed in order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from onboard.obstruction.utility import draw

    im = Imagination(scene)  # geometry only: a picture needs no physics world
    panels = [(before, "before"), (after, "after the plan")]
    n_lines = len(actions) if actions else 0
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.4 + 0.18 * n_lines))
    for ax, (state, label) in zip(axes, panels, strict=True):
        res = im.utility(state, with_path=True)
        draw(ax, scene.arena, im.footprints(state), res, title=f"{label}: score {res.score:.2f}")
        ax.plot(state.robot.x_m, state.robot.y_m, "o", color="tab:green", ms=6, label="robot")
        for i, (x, y, _) in enumerate(state.positions_m):
            ax.annotate(
                f"o{i}", (x, y), ha="center", va="center", fontsize=8, fontweight="bold",
                zorder=6,
            )  # fmt: skip
        ax.set_aspect("equal")
    handles, labels = axes[0].get_legend_handles_labels()
    seen = dict(zip(labels, handles, strict=True))
    fig.legend(
        seen.values(), seen.keys(), loc="upper right", fontsize=8, ncols=len(seen), frameon=False
    )
    if actions:
        text = "   ".join(
            f"{k + 1}. o{a['object_index']} towards {DIRECTION_NAMES[a['direction']]}, "
            f"offset {a['offset']:+.1f}, {a['duration_s']:g} s"
            for k, a in enumerate(actions)
        )
        fig.text(0.5, 0.01, f"pushes: {text}", ha="center", va="bottom", fontsize=8, wrap=True)
    fig.suptitle(title or scene.name, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0.04 if actions else 0, 1, 0.95))
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
