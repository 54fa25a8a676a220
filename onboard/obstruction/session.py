"""A planning session: one obstruction scene planned in the imagination, as a library.

What ``onboard plan``, ``onboard bench obstruction`` and the daemon all do, in one place:

1. check the :class:`PlanRequest` (errors name the request's field: ``budget_s``, not a
   command-line flag; :class:`PlanRequestError` carries the field so a caller can map
   it to its own option names);
2. with an experience memory to recall from (EBTTS) or to remember into, describe
   every object of the scene by its RRV, probing it once in the imagination
   (:class:`~onboard.obstruction.ebtts.SceneRRVs`; the session keeps the probes, so a
   long-running caller probes an object once) — outside the search's budget;
3. recall the memory closest to the scene (thesis §3.1: q(s, m)) and build the
   planner's experience provider. EBTTS comes in two forms
   (:data:`onboard.planning.GUIDANCES`, ``PlanRequest.guidance``):

   * ``guided`` (the default, ours): recall-guided expansion
     (``SearchConfig.guided_expansion``: at a recalled node the remembered move may be
     followed before the node's other moves are tried, and a node is valued at what
     its memory promises), a memory recalled only from q = ``min_recall_q``
     (default :data:`~onboard.obstruction.experience.DEFAULT_RECALL_Q`, 0.6), and
     every scene along a solved plan remembered (``remember_mode`` ``path``);
   * ``thesis`` (thesis §3.1): EBUCT's term R · q · e in selection only, so a memory
     orders a node's expansions but never skips one; every memory weighed by its q
     (``min_recall_q`` 0 unless given); only the solved scene remembered, with its root
     statistics (``remember_mode`` ``root``). Recall it from a memory of root
     memories (``onboard plan --guidance thesis --remember FILE`` makes one).

   Both recall per search node (the thesis per scene: docs/planning.md) and score a
   remembered move e(i, m) alike; with an empty memory both search exactly as TTS.
4. search (UCT, TTS or EBTTS, :mod:`onboard.planning`) within the budgets, on the
   session's clock;
5. imagine the plan from the start to predict where it leaves the objects;
6. with ``prune`` (on by default), make the plan minimal: drop every push without which
   the plan, imagined again from the start, still reaches utility ≥ 1 (below);
7. with ``remember_into``, offer the solved plan's scenes to that memory
   (:func:`~onboard.obstruction.ebtts.remember_plan`; the plan as pruned).

**Minimal plans** (a plan holds no push whose removal still reaches the goal in the
imagination). A search's plan is the path to the best node it found, and that path may
hold pushes the goal does not need: a plank pushed twice, an object pushed that was not
in the way, a push a transplanted subtree left in. When the plan, imagined from the
scene, reaches utility ≥ 1, each push is tried away in turn, from the last to the first:
the rest of the plan is imagined again from the scene (in the session's imagination,
after the search), and the removal is kept when every remaining push can still be
reached, the plan ends at utility ≥ 1 and it drives no more than ``budget_m``. Passes
repeat until one removes nothing, so no single push of the result can be dropped. The
order is fixed, so a plan is pruned the same way every time. The predicted states and
utilities are those of the pruned plan as its last check imagined it, its resources the
metres that imagination drove; :attr:`PlanResult.pruned_pushes` says how many pushes
went (a plan that is already minimal is returned as it was found). The imagined pushes
of pruning are not counted in ``imagined_pushes`` (the search's), and take at most
n(n − 1) pushes a pass for a plan of n. A plan that does not reach the goal as
imagined is not pruned. ``PlanRequest(prune=False)`` returns the search's plan, so a
benchmark can measure both.

The result, :class:`PlanResult`, holds all of it typed; :meth:`PlanResult.to_dict` is
the plan document (``onboard plan --json``/``--out``; ``sim-hw execute`` reads it).

A request plans for ``robots`` of the scene's robots (its first start poses; default 1,
as every plan did before teams). With more, the imagination holds the team and the
planner may push with several robots at once (:mod:`onboard.obstruction.domain`); the
plan document then says ``robots`` and, for every action, which robots make it
(``robot_indices``, the scene's robot indices, in slot order from the push's right to
its left), and the predicted states hold every robot's pose. A one-robot plan document
has none of these keys: it is what it always was.

Every duration is measured on the session's :class:`~onboard.clock.Clock` (the
system's monotonic clock by default): a daemon on simulated time passes its own, and
with an iteration budget and a seed nothing read from the clock changes the plan.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from onboard.clock import Clock, Stopwatch, SystemClock
from onboard.errors import ConfigError
from onboard.obstruction.actions import PushAction
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.ebtts import (
    REMEMBER_MODES,
    SceneRRVs,
    closest_memory,
    empty_memory,
    provider,
    remember_plan,
)
from onboard.obstruction.experience import (
    DEFAULT_RECALL_Q,
    ExperienceMemory,
    ObstructionExperience,
)
from onboard.obstruction.imagination import Imagination, ImaginedState
from onboard.obstruction.plan import PLAN_FORMAT_VERSION
from onboard.obstruction.world import ObstructionScene
from onboard.planning import (
    ALGORITHMS,
    GUIDANCES,
    Budget,
    SearchConfig,
    SearchStats,
    algorithm_config,
    search,
    uses_experience,
)
from onboard.recall.model import RecallModel

__all__ = [
    "OBSTRUCTION_SEARCH",
    "MemoryRecall",
    "PlanRequest",
    "PlanRequestError",
    "PlanResult",
    "PlanningSession",
]

# The planner's options for obstructions: rollouts score the node itself (a push is
# expensive to imagine), and recall-guided expansion, which acts only at recalled
# nodes, so only in EBTTS (a request's ``guidance`` sets it: the module docstring).
OBSTRUCTION_SEARCH = SearchConfig(horizon=0, guided_expansion=True)
_MAX_PROVIDERS = 16

# What each form of EBTTS (GUIDANCES, the module docstring) recalls from (its recall
# threshold) and remembers, by default.
_GUIDANCE_RECALL_Q = {"guided": DEFAULT_RECALL_Q, "thesis": 0.0}
_GUIDANCE_REMEMBER = {"guided": "path", "thesis": "root"}


class PlanRequestError(ConfigError):
    """A field of a :class:`PlanRequest` is invalid; ``field`` names it."""

    def __init__(self, field_name: str, what: str, *, hint: str = "") -> None:
        self.field = field_name
        super().__init__(what, subject=field_name, hint=hint)


@dataclass(frozen=True, kw_only=True)
class PlanRequest:
    """What to plan, with what, and for how long.

    Budgets: ``budget_s`` seconds on the session's clock and/or ``iterations``
    (whichever ends first; at least one); ``budget_m`` the metres a plan may drive.
    ``prune`` (default on) drops the pushes a solved plan does not need (the module
    docstring: Minimal plans); off, the result is the search's plan as found.
    ``memory`` is recalled from (EBTTS only); ``remember_into`` learns the solution
    (it may be the same memory), its memories named ``{memory_id}#{k}``.
    ``guidance`` is the form of EBTTS (:data:`GUIDANCES`, the module docstring); it
    decides ``search_config.guided_expansion`` and, where they are None, the recall
    threshold (``min_recall_q``) and what is remembered (``remember_mode``).
    """

    scene: ObstructionScene
    algo: str = "tts"
    budget_s: float | None = 5.0
    iterations: int | None = None
    seed: int = 0
    budget_m: float = 3.0
    stop_on_goal: bool = False
    memory: ExperienceMemory | None = None
    guidance: str = "guided"
    min_recall_q: float | None = None  # None: the guidance's (guided 0.6, thesis 0)
    remember_into: ExperienceMemory | None = None
    remember_mode: str | None = None  # None: the guidance's (guided path, thesis root)
    memory_id: str | None = None
    include_tree: bool = False  # the search tree's JSON export in the result
    search_config: SearchConfig = OBSTRUCTION_SEARCH
    robots: int = 1  # how many of the scene's robots (its first start poses) plan together
    prune: bool = True  # drop the pushes a solved plan does not need (Minimal plans)

    def check(self) -> None:
        """PlanRequestError naming the first invalid field."""
        if self.algo not in ALGORITHMS:
            raise PlanRequestError(
                "algo", f"unknown algorithm {self.algo!r}", hint=", ".join(ALGORITHMS)
            )
        if uses_experience(self.algo) and self.memory is None:
            raise PlanRequestError("memory", "ebtts needs an experience memory to recall from")
        if self.budget_s is None and self.iterations is None:
            raise PlanRequestError(
                "budget_s", "no budget: give a time or an iteration budget (or both)"
            )
        if self.budget_s is not None and not (
            isinstance(self.budget_s, int | float)
            and math.isfinite(self.budget_s)
            and self.budget_s > 0
        ):
            raise PlanRequestError(
                "budget_s",
                f"the time budget must be a positive number of seconds, got {self.budget_s}",
            )
        if self.iterations is not None and self.iterations < 1:
            raise PlanRequestError(
                "iterations", f"the iteration budget must be at least 1, got {self.iterations}"
            )
        if not (math.isfinite(self.budget_m) and self.budget_m > 0):
            raise PlanRequestError(
                "budget_m",
                f"the resource budget must be a positive number of metres, got {self.budget_m}",
            )
        if self.guidance not in GUIDANCES:
            raise PlanRequestError(
                "guidance",
                f"unknown form of EBTTS {self.guidance!r}",
                hint="thesis (EBUCT's R·q·e only, as the thesis) or guided (ours, the "
                "default: recall-guided expansion)",
            )
        q = self.min_recall_q
        if q is not None and not (
            isinstance(q, int | float) and not isinstance(q, bool) and 0.0 <= q <= 1.0
        ):
            raise PlanRequestError(
                "min_recall_q",
                f"must be in [0, 1], got {q}",
                hint="0 recalls every memory, 1 only exact ones",
            )
        if self.remember_mode is not None and self.remember_mode not in REMEMBER_MODES:
            raise PlanRequestError(
                "remember_mode",
                f"unknown mode {self.remember_mode!r}",
                hint=", ".join(REMEMBER_MODES),
            )
        n_scene = len(self.scene.robots)
        if (
            isinstance(self.robots, bool)
            or not isinstance(self.robots, int)
            or not 1 <= self.robots <= n_scene
        ):
            raise PlanRequestError(
                "robots",
                f"{self.robots!r} robots asked for, the scene has start poses for {n_scene}",
                hint=f"plan with 1 to {n_scene} robots",
            )

    @property
    def recall_q(self) -> float:
        """The recall threshold: ``min_recall_q``, else the guidance's (the module
        docstring)."""
        if self.min_recall_q is not None:
            return float(self.min_recall_q)
        return _GUIDANCE_RECALL_Q.get(self.guidance, DEFAULT_RECALL_Q)

    @property
    def remembers(self) -> str:
        """What a solved plan offers ``remember_into``: ``remember_mode``, else the
        guidance's (``path`` guided, ``root`` thesis)."""
        if self.remember_mode is not None:
            return self.remember_mode
        return _GUIDANCE_REMEMBER.get(self.guidance, "path")

    @property
    def needs_rrvs(self) -> bool:
        """Whether the scene's objects must be described (probed) for this request."""
        recalls = self.memory is not None and uses_experience(self.algo)
        return recalls or self.remember_into is not None


@dataclass(frozen=True)
class MemoryRecall:
    """The memory closest to the scene as planning starts (thesis §3.1: the best m)."""

    memory_id: str | None  # None when the memory is empty
    q: float  # q(s, m), rounded to 4 decimals
    recalled: bool  # q reaches the request's recall threshold (PlanRequest.recall_q)

    def to_dict(self) -> dict[str, Any]:
        return {"memory_id": self.memory_id, "q": self.q, "recalled": self.recalled}


@dataclass(frozen=True)
class PlanResult:
    """A planned scene: the plan, what it is predicted to do, and how it was found."""

    request: PlanRequest = field(repr=False)
    actions: tuple[PushAction, ...]
    reaches_goal: bool
    initial_state: ImaginedState
    predicted_state: ImaginedState
    initial_utility: float
    predicted_utility: float
    resources_used_m: float
    imagined_pushes: int  # pushes imagined by the search (not the final replay)
    stats: SearchStats
    wall_s: float  # imagination opened to plan replayed, on the session's clock
    probe_s: float  # describing the objects before the search (0 without a memory)
    recall: MemoryRecall | None  # with a memory to recall from
    remembered: tuple[str, ...] | None  # with remember_into: the memories it kept
    recalls_run: int = 0  # EBTTS: scene recalls the search ran (the others were cached)
    recalls_cached: int = 0  # EBTTS: recalls answered from the session's cache
    tree: dict[str, Any] | None = field(default=None, repr=False)  # with include_tree
    # The plan replayed from the scene: the state and the utility after each push (the
    # last ones are predicted_state and predicted_utility).
    predicted_states: tuple[ImaginedState, ...] = field(default=(), repr=False)
    predicted_utilities: tuple[float, ...] = ()
    # With a team: which robots make each push as replayed (scene robot indices, in slot
    # order; empty for a push the replay could not make), and the objects that got joint
    # pushes.
    action_robots: tuple[tuple[int, ...], ...] = ()
    joint_objects: tuple[int, ...] = ()
    # With ``prune``: how many pushes of the search's plan were dropped (Minimal plans).
    pruned_pushes: int = 0

    @property
    def scene(self) -> ObstructionScene:
        return self.request.scene

    def to_dict(self) -> dict[str, Any]:
        """The plan document (format :data:`PLAN_FORMAT_VERSION`)."""
        rq = self.request
        objects = rq.scene.objects
        doc: dict[str, Any] = {
            "format_version": PLAN_FORMAT_VERSION,
            "scenario": rq.scene.name,
            "scene_sha256": rq.scene.fingerprint(),
            "algo": rq.algo,
            "seed": rq.seed,
            "budget_s": rq.budget_s,
            "iterations_budget": rq.iterations,
            "budget_m": rq.budget_m,
            "initial_utility": self.initial_utility,
            "predicted_utility": self.predicted_utility,
            "reaches_goal": self.reaches_goal,
            "resources_used_m": self.resources_used_m,
            "actions": [
                {**a.to_dict(), "object_id": objects[a.object_index].spec.object_id}
                for a in self.actions
            ],
            "imagined_pushes": self.imagined_pushes,
            "pruned_pushes": self.pruned_pushes,
            "wall_s": round(self.wall_s, 3),
            "probe_s": round(self.probe_s, 3),
            "stats": self.stats.to_json(),
            "predicted_final_state": _state_doc(self.predicted_state),
            "scene": rq.scene.to_dict(),
        }
        if rq.robots > 1:
            doc["robots"] = rq.robots
            doc["joint_objects"] = [objects[i].spec.object_id for i in self.joint_objects]
            for a, who in zip(doc["actions"], self.action_robots, strict=True):
                a["robot_indices"] = list(who)
        if self.recall is not None:
            doc["guidance"] = rq.guidance
            doc["root_recall"] = self.recall.to_dict()
            doc["recalls"] = {"run": self.recalls_run, "cached": self.recalls_cached}
        if self.remembered is not None:
            doc["remembered"] = list(self.remembered)
        return doc


@dataclass(frozen=True)
class _Replay:
    """A plan imagined from the scene: the state, utility and robots after each push."""

    states: tuple[ImaginedState, ...]
    utilities: tuple[float, ...]
    robots: tuple[tuple[int, ...], ...]  # who made each push (empty: not reached)
    utility: float  # after the last push (the scene's with no push)
    drive_m: float  # metres driven, to the approach poses and while pushing
    all_reached: bool  # every push's approach pose could be reached

    @classmethod
    def of(
        cls, im: Imagination, s0: ImaginedState, u0: float, actions: tuple[PushAction, ...]
    ) -> _Replay:
        state, states, utilities, who, drive_m, reached = s0, [], [], [], 0.0, True
        for a in actions:
            pushed = im.push(state, a)
            state = pushed.state
            states.append(state)
            utilities.append(im.utility(state).score)
            who.append(pushed.robots)
            drive_m += pushed.drive_m + pushed.push_m
            reached = reached and pushed.reached
        return cls(
            tuple(states),
            tuple(utilities),
            tuple(who),
            utilities[-1] if utilities else u0,
            drive_m,
            reached,
        )


def _minimal(
    im: Imagination,
    s0: ImaginedState,
    u0: float,
    actions: tuple[PushAction, ...],
    replay: _Replay,
    budget_m: float,
) -> tuple[tuple[PushAction, ...], _Replay]:
    """``actions`` without the pushes the goal does not need (the module docstring:
    Minimal plans), and the replay of what is left."""
    plan = actions
    removed = True
    while removed:
        removed = False
        for i in range(len(plan) - 1, -1, -1):
            shorter = plan[:i] + plan[i + 1 :]
            tried = _Replay.of(im, s0, u0, shorter)
            if tried.all_reached and tried.utility >= 1.0 and tried.drive_m <= budget_m:
                plan, replay, removed = shorter, tried, True
    return plan, replay


def _state_doc(state: ImaginedState) -> dict[str, Any]:
    doc = {
        "positions_m": [list(p) for p in state.positions_m],
        "orientations_xyzw": [list(q) for q in state.orientations_xyzw],
        "robot": [state.robot.x_m, state.robot.y_m, state.robot.yaw_rad],
    }
    if state.other_robots:
        doc["robots"] = [[r.x_m, r.y_m, r.yaw_rad] for r in state.robots]
    return doc


class PlanningSession:
    """Plans scenes with one recall model, one clock and one cache of object probes.

    ``model`` is needed only by requests that recall or remember (the objects' RRVs are
    points in its basis); without one such a request fails with a PlanRequestError.
    """

    def __init__(
        self,
        model: RecallModel | None = None,
        *,
        clock: Clock | None = None,
        probe_protocol: str = "quick",
    ) -> None:
        self.clock: Clock = clock or SystemClock()
        self.rrvs = SceneRRVs(model, protocol=probe_protocol) if model is not None else None
        # Experience providers of recent (memory, scene) pairs: a provider caches its
        # recalls per search state, and replanning a scene (other seeds or budgets, a
        # replan after a push) meets the same states again. Its cache is dropped when
        # the memory changes, so reuse never changes an answer, only its cost.
        self._providers: OrderedDict[tuple[int, int, float], tuple[Any, ...]] = OrderedDict()

    def empty_memory(self) -> ExperienceMemory:
        """An empty experience memory in this session's recall model."""
        return empty_memory(self._rrvs("remember_into").model)

    def describe(self, scene: ObstructionScene) -> float:
        """Probe every object of ``scene`` not yet described; seconds it took."""
        rrvs = self._rrvs("memory")
        watch = Stopwatch(self.clock)
        for o in scene.objects:
            rrvs.rrv(o)
        return watch.elapsed_s

    def recall(
        self,
        scene: ObstructionScene,
        memory: ExperienceMemory,
        *,
        min_recall_q: float = DEFAULT_RECALL_Q,
    ) -> MemoryRecall:
        """The memory closest to ``scene`` as it stands."""
        c = closest_memory(memory, scene, self._rrvs("memory"), min_quality=min_recall_q)
        return MemoryRecall(c["memory_id"], c["q"], c["recalled"])

    def plan(self, request: PlanRequest) -> PlanResult:
        """Plan ``request.scene``; see the module docstring for the steps."""
        request.check()
        rq = request
        scene = rq.scene
        probe_s = self.describe(scene) if rq.needs_rrvs else 0.0
        experience = recall = None
        if rq.memory is not None and uses_experience(rq.algo):
            rrvs = self._rrvs("memory")
            experience = self._provider(rq.memory, scene, rrvs, rq.recall_q)
            recall = self.recall(scene, rq.memory, min_recall_q=rq.recall_q)
        config = algorithm_config(
            rq.algo,
            rq.search_config,
            seed=rq.seed,
            stop_on_goal=rq.stop_on_goal,
            guided_expansion=rq.guidance == "guided",
        )
        before = (experience.recalls, experience.hits) if experience is not None else (0, 0)
        watch = Stopwatch(self.clock)
        with Imagination(scene, robots=rq.robots) as im:
            domain = ObstructionDomain(im, budget_m=rq.budget_m)
            s0 = domain.initial_state()
            u0 = domain.utility(s0)
            out = search(
                domain,
                Budget(iterations=rq.iterations, time_s=rq.budget_s),
                config,
                experience=experience,
                include_tree=rq.include_tree or rq.remember_into is not None,
                clock=self.clock.now_s,
            )
            search_pushes = im.pushes
            actions = tuple(out.plan.actions)
            # The plan replayed from the scene: the state and utility after each push.
            replay = _Replay.of(im, s0, u0, actions)
            pruned = 0
            if rq.prune and out.plan.reaches_goal and replay.utility >= 1.0:
                actions, replay = _minimal(im, s0, u0, actions, replay, rq.budget_m)
                pruned = len(out.plan.actions) - len(actions)
        wall_s = watch.elapsed_s
        after = (experience.recalls, experience.hits) if experience is not None else (0, 0)
        remembered = None
        if rq.remember_into is not None:
            remembered = tuple(
                remember_plan(
                    rq.remember_into,
                    scene,
                    out.tree,
                    actions,
                    self._rrvs("remember_into"),
                    reaches_goal=bool(out.plan.reaches_goal),
                    mode=rq.remembers,
                    memory_id=rq.memory_id,
                    robots=rq.robots,
                )
            )
        return PlanResult(
            request=rq,
            actions=actions,
            reaches_goal=bool(out.plan.reaches_goal),
            initial_state=s0,
            predicted_state=replay.states[-1] if replay.states else s0,
            predicted_states=replay.states,
            predicted_utilities=replay.utilities,
            initial_utility=u0,
            predicted_utility=replay.utility,
            resources_used_m=replay.drive_m if pruned else out.plan.resources_used,
            imagined_pushes=search_pushes,
            stats=out.stats,
            wall_s=wall_s,
            probe_s=probe_s,
            recall=recall,
            remembered=remembered,
            tree=out.tree if rq.include_tree else None,
            recalls_run=after[0] - before[0],
            recalls_cached=after[1] - before[1],
            action_robots=replay.robots if rq.robots > 1 else (),
            joint_objects=domain.joint_objects,
            pruned_pushes=pruned,
        )

    def _provider(
        self, memory: ExperienceMemory, scene: ObstructionScene, rrvs: SceneRRVs, q: float
    ) -> ObstructionExperience:
        key = (id(memory), id(scene), q)
        if key in self._providers:
            self._providers.move_to_end(key)
            return self._providers[key][-1]
        made = provider(memory, scene, rrvs, min_quality=q)
        # The memory and scene are held with their provider so that their ids stay theirs.
        self._providers[key] = (memory, scene, made)
        while len(self._providers) > _MAX_PROVIDERS:
            self._providers.popitem(last=False)
        return made

    def _rrvs(self, field_name: str) -> SceneRRVs:
        if self.rrvs is None:
            raise PlanRequestError(
                field_name,
                "recalling or remembering describes objects in a recall model, and this "
                "planning session has none",
                hint="create the PlanningSession with a RecallModel (load_model(DIR))",
            )
        return self.rrvs
