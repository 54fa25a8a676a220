"""``onboard plan``: plan one obstruction scenario offline in the imagination.

A scenario is an :class:`~onboard.obstruction.world.ObstructionScene` in JSON: a file
path, or a name looked up in the scenarios folder (default ``models/scenarios``, written
by ``sim-hw scenarios --export``). The plan document (``--json``) lists the actions with
their parameters, the predicted utility and the search statistics; ``sim-hw execute``
takes it and runs it in the emulated world.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.imagination import Imagination, ImaginedState, PushAction
from onboard.obstruction.world import ObstructionScene

__all__ = ["PLAN_FORMAT_VERSION", "load_scene", "plan_scene", "replay_plan"]

PLAN_FORMAT_VERSION = 1
DEFAULT_SCENARIOS = Path("models") / "scenarios"


def load_scene(
    name_or_path: str, scenarios_dir: str | Path = DEFAULT_SCENARIOS
) -> ObstructionScene:
    """A scene from a JSON file, or by name from ``scenarios_dir``."""
    p = Path(name_or_path)
    if not p.suffix:
        p = Path(scenarios_dir) / f"{name_or_path}.json"
    if not p.exists():
        known = sorted(q.stem for q in Path(scenarios_dir).glob("*.json"))
        raise ConfigError(
            f"no scenario {name_or_path!r}",
            subject=str(p),
            hint=f"known in {scenarios_dir}: {', '.join(known) or 'none'}; "
            "`sim-hw scenarios --export DIR` writes the suite",
        )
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
            "ebtts needs an experience memory", subject="algo", hint="give --memory FILE"
        )
    if budget_s is None and iterations is None:
        raise ConfigError("no budget", subject="budget", hint="give --budget-s or --iterations")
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


def replay_plan(scene: ObstructionScene, plan: dict[str, Any]) -> list[PushAction]:
    """The actions of a plan document, checked against the scene."""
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
            raise ConfigError(f"action {k} is malformed ({exc})", subject="plan") from None
        if not (0 <= act.object_index < len(scene.objects)) or act.direction not in range(4):
            raise ConfigError(f"action {k} ({act.name}) does not fit the scene", subject="plan")
        acts.append(act)
    return acts


def draw_plan(
    scene: ObstructionScene,
    before: ImaginedState,
    after: ImaginedState,
    path: str | Path,
    *,
    title: str = "",
) -> Path:
    """Top-down before/after picture with the widest path and its narrowest gap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from onboard.obstruction.utility import draw

    im = Imagination(scene)  # geometry only: a picture needs no physics world
    panels = [(before, "before"), (after, "after the plan")]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, (state, label) in zip(axes, panels, strict=True):
        res = im.utility(state, with_path=True)
        draw(ax, scene.arena, im.footprints(state), res, title=f"{label}: score {res.score:.2f}")
        ax.plot(state.robot.x_m, state.robot.y_m, "o", color="tab:green", ms=6)
        ax.set_aspect("equal")
    fig.suptitle(title or scene.name)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
