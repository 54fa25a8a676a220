"""The search loop: UCT (thesis §2.2.1), Transplanted Tree Search and EBTTS (thesis §3.1).

One iteration selects from the root by (EB)UCT down to a node with an untried action,
expands that action into one new persistent node, simulates from it (a rollout to a
horizon or until resources run out, scored by state utility) and backpropagates the
reward along the node's path. ``SearchConfig.transpositions`` switches between plain
UCT on a tree (duplicates kept, the thesis' baseline) and TTS.

TTS, as §3.1 describes it
-------------------------
A map from world state (``Domain.key``) to node holds one node per state. When an
expansion reaches a state already in the map, held by node E, with the new node N's
resources r_N = r_parent − cost:

- r_E >= r_N: the action is marked invalid (``DUPLICATE``) and N is discarded. (The
  thesis says "if E has more"; on a tie we keep E too, so no cycle can form.)
- r_N > r_E: N is created, E's subtrees (its edges, with their cached transitions and
  children) move under N, the descendants' resources rise by r_N − r_E, the action that
  led to E is marked invalid (``SUPERSEDED``), E's statistics are backed out of E's
  ancestors and added to N's, and the map points at N. E stays as a dead record.
- An action whose successor has the parent's own key is invalid (``NOOP``).

Since every cost is >= 0, a state can only be re-entered with no more resources than an
ancestor had, so a cycle is always a ``DUPLICATE``: the graph stays acyclic.

Why the statistics stay sound
-----------------------------
Transposition backup in a DAG is a known trap: if a node with two parents is updated
through one of them, the other parent's value is stale, and naive "add the child's
visits to every parent" double counts (KataGo's GraphSearch notes; Childs et al.'s UCD;
Czech et al.'s MCGS). TTS sidesteps it by construction: a state has one node and that
node has exactly one *live* incoming edge — the best-resourced path found so far —
because every other incoming edge is invalidated. The live graph is therefore a tree at
every moment, and we keep plain tree statistics on it:

    n(v) = n_self(v) + Σ n(c),   s(v) = s_self(v) + Σ s(c)   over live children c,

where n_self/s_self count the simulations that started at v. Edge statistics equal the
child's node statistics (one parent), so UCT's n_i, s_i and N are all consistent. A
transplant is the only operation that changes the shape, and it is an exact move: E's
totals (n_E, s_E) are subtracted from every ancestor of E and added to every ancestor of
N (the common ancestors, including the root, net to zero), N inherits E's own
simulations and subtrees, and E is zeroed. Nothing is double counted or lost:
``root.n`` always equals the number of iterations, and ``graph.check_invariants``
verifies the sums at every node. The estimates E gathered were made with fewer resources
than N has; since N can do everything E could, they are kept as a pessimistic start.
"N can do everything E could" needs a key that holds whatever the future costs depend on
(the ``Domain.key`` contract): the moved subtree keeps the costs measured from E.

Beyond the thesis
-----------------
- Edges invalidated for lack of resources (``OVER_BUDGET``), or as duplicates or
  superseded, are re-checked without re-applying when a transplant raises their node's
  resources: the cached transition may now be affordable or the better path.
- *Exhausted* subtrees (every action tried, every child a goal or itself exhausted) are
  skipped by selection, as in MCTS-Solver; the search stops when the root is exhausted.
- A rollout that reaches a goal yields a plan (tree path + rollout actions): the anytime
  best plan never throws a found solution away, though the rollout's states are not
  kept as nodes (§2.2.1).
- The default rollout policy is ``greedy``: with probability 1 − ε the rollout takes
  the successor of highest utility (ties at random), else a uniformly random action;
  the thesis' rollouts are uniformly random (``rollout="random"``). Measured on held-out
  depth-20/22 puzzles (docs/planning.md), greedy rollouts cut TTS's median iterations to
  a first solution two- to sevenfold and its worst time several-fold. They apply every
  action at each rollout step, so with an expensive ``apply`` (the PyBullet imagination)
  weigh that cost. The default horizon of 3 leaves the tree, not the rollout, to find
  most solutions and keeps rollouts cheap (docs/planning.md has horizons 3 and 10).
- Rollout score ``best`` (highest reward along the rollout) is an option; selection
  normalises values by default (``selection.py``).
- *Recall-guided expansion* (``SearchConfig.guided_expansion``, EBTTS only; off in the
  thesis' form, ``algorithms.GUIDANCES``): plain UCT
  tries every untried action of a node before revisiting any child (an unvisited child
  has UCT = ∞), so a memory can only reorder a node's expansions, never skip them: with
  b actions, the second push of a two-push plan comes after at least b first pushes.
  With guided expansion, at a node whose recall has quality q > 0, the most promising
  untried action competes with the visited children instead, scored as if it had been
  tried q times and found worth the node's own reward r(node) — the value of leaving
  the state as it is (first-play urgency at the parent's value, as in Leela Zero and
  KataGo, weighted by the memory's quality):

      urgency = r(node) + C · sqrt(ln N / q) + R · q · e(i, m)

  where r(node) is the node's own value. That value, and what a simulation from the
  node scores before any rollout step, is raised to what the node's memory promises,
  max(reward, q · max_i e(i, m)): a memory that found a goal one move on from a scene
  like this one vouches for it even where its utility dipped (clearing two boxes may
  first close the gap more). A remembered move that made things worse and leads to no
  remembered scene then loses to the untried ones; one that leads on is followed.

  A perfect memory (q = 1) lets the search follow the remembered move into its
  successor before trying the others; as q → 0 the urgency → ∞ and the node expands
  exactly as without a memory. Nodes without a recall are unaffected.

Determinism: the only randomness is one ``random.Random(seed)``; nothing iterates over a
hash-ordered container; time is read only to stop on a deadline. A seeded search stopped
by its iteration budget is therefore exactly reproducible (``SearchStats.reproducible``).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Hashable
from dataclasses import asdict, dataclass, field
from typing import Any, Generic, Literal, TypeVar

from onboard.planning.domain import Domain, Transition, check_transition, normalised_reward
from onboard.planning.experience import ExperienceProvider, Recall
from onboard.planning.graph import RECHECKABLE, Edge, EdgeStatus, Node, check_invariants
from onboard.planning.graph import export_tree as _export_tree
from onboard.planning.results import Plan, SearchOutput, SearchStats, TracePoint
from onboard.planning.selection import MinMax, select_child, select_scored

__all__ = ["Budget", "Search", "SearchConfig", "TransplantRecord", "search"]

S = TypeVar("S")
A = TypeVar("A")

ClockFn = Callable[[], float]


@dataclass(frozen=True, kw_only=True)
class SearchConfig:
    """Hyperparameters of one search (keyword-only; defaults measured on the 8-puzzle)."""

    transpositions: bool = True  # TTS (True) or plain UCT on a tree (False)
    exploration: float = 0.5  # C in UCT
    recall_weight: float = 0.5  # R in EBUCT (no effect without an experience provider)
    horizon: int = 3  # rollout steps after the new node (0: score the node itself)
    rollout: Literal["random", "greedy"] = "greedy"  # see "Beyond the thesis"
    rollout_epsilon: float = 0.25  # for "greedy": probability of a random step instead
    rollout_score: Literal["final", "best"] = "final"
    normalize_values: bool = True  # rescale means by the reward range seen (selection.py)
    stop_on_goal: bool = False  # stop at the first goal instead of improving the plan
    guided_expansion: bool = False  # recall-guided expansion (see "Beyond the thesis")
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.exploration) and self.exploration >= 0.0):
            raise ValueError(f"exploration must be finite and >= 0, got {self.exploration}")
        if not (math.isfinite(self.recall_weight) and self.recall_weight >= 0.0):
            raise ValueError(f"recall_weight must be finite and >= 0, got {self.recall_weight}")
        if self.horizon < 0:
            raise ValueError(f"horizon must be >= 0, got {self.horizon}")
        if not 0.0 <= self.rollout_epsilon <= 1.0:
            raise ValueError(f"rollout_epsilon must be in [0, 1], got {self.rollout_epsilon}")
        if self.rollout not in ("random", "greedy"):
            raise ValueError(f"rollout must be 'random' or 'greedy', got {self.rollout!r}")
        if self.rollout_score not in ("final", "best"):
            raise ValueError(f"rollout_score must be 'final' or 'best', got {self.rollout_score!r}")


@dataclass(frozen=True, kw_only=True)
class Budget:
    """When to stop: after ``iterations``, at ``time_s`` seconds, whichever comes first.

    With only an iteration budget no clock reading affects the search. A deadline is a
    hard stop on top; a run it cuts short is reported as not reproducible.
    """

    iterations: int | None = None
    time_s: float | None = None

    def __post_init__(self) -> None:
        if self.iterations is None and self.time_s is None:
            raise ValueError("a budget needs iterations, time_s or both")
        if self.iterations is not None and self.iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {self.iterations}")
        if self.time_s is not None and not (math.isfinite(self.time_s) and self.time_s >= 0):
            raise ValueError(f"time_s must be finite and >= 0, got {self.time_s}")


@dataclass(frozen=True, slots=True)
class TransplantRecord:
    """One transplant: the statistics moved from the old node to the new one."""

    iteration: int
    from_node: int  # id of E, the node superseded
    to_node: int  # id of N, the new node with more resources
    moved_n: int
    moved_s: float
    resources_gained: float


@dataclass
class _Counters:
    apply_calls: int = 0
    edge_applies: int = 0
    transpositions: int = 0
    transplants: int = 0
    invalidated: dict[str, int] = field(
        default_factory=lambda: {s.value: 0 for s in (*RECHECKABLE, EdgeStatus.NOOP)}
    )


class Search(Generic[S, A]):
    """A search in progress over ``domain``; ``run`` or ``step`` it, then ``output``.

    The constructor evaluates the root only (no ``apply`` call). ``step`` performs one
    iteration and returns False once nothing is left to explore.
    """

    def __init__(
        self,
        domain: Domain[S, A],
        config: SearchConfig | None = None,
        *,
        experience: ExperienceProvider | None = None,
        clock: ClockFn = time.perf_counter,
    ) -> None:
        self.domain = domain
        self.config = config if config is not None else SearchConfig()
        self.experience = experience
        self.clock = clock
        self.rng = random.Random(self.config.seed)
        self.minmax: MinMax | None = MinMax() if self.config.normalize_values else None
        self.iterations = 0
        self.counters = _Counters()
        self.transplant_log: list[TransplantRecord] = []
        self.last_reward = 0.0  # reward backpropagated by the latest iteration
        self._t0: float | None = None
        self._done = False
        self._stopped_by = "iterations"
        self._trace: list[TracePoint] = []
        self._best_utility = -math.inf
        self._first_solution: tuple[int, float] | None = None

        state = domain.initial_state()
        resources = float(domain.initial_resources())
        if not (math.isfinite(resources) and resources >= 0.0):
            raise ValueError(f"initial resources must be finite and >= 0, got {resources}")
        self.initial_resources = resources
        key = domain.key(state)
        utility = float(domain.utility(state))
        goal = bool(domain.is_goal(state))
        self.root: Node = Node(
            0, state, key, resources, utility, normalised_reward(utility, goal), goal, None, None
        )
        self.nodes: list[Node] = [self.root]
        self.state_map: dict[Hashable, Node] | None = (
            {key: self.root} if self.config.transpositions else None
        )
        self._seen: set[Hashable] = {key}  # plain UCT only: counts transpositions met
        self._best_plan = self._plan_to(self.root, (), resources, utility, goal)
        self._note_utility(utility)
        if goal:
            self._note_solution()
            self._done = True
            self._stopped_by = "root_is_goal"

    # ----------------------------------------------------------------- public API

    @property
    def algorithm(self) -> str:
        base = "tts" if self.config.transpositions else "uct"
        return f"eb{base}" if self.experience is not None else base

    @property
    def best_plan(self) -> Plan:
        """The best plan found so far (anytime)."""
        return self._best_plan

    @property
    def done(self) -> bool:
        return self._done

    def run(self, budget: Budget) -> SearchOutput:
        """Iterate until the budget is spent, the graph is exhausted or (optionally) solved."""
        clock = self.clock
        if self._t0 is None:
            self._t0 = clock()
        t0 = self._t0
        max_iter = budget.iterations
        time_s = budget.time_s
        stop_on_goal = self.config.stop_on_goal
        while not self._done:
            if max_iter is not None and self.iterations >= max_iter:
                self._stopped_by = "iterations"
                break
            if time_s is not None and clock() - t0 >= time_s:
                self._stopped_by = "deadline"
                break
            self.step()
            if stop_on_goal and self._first_solution is not None:
                self._stopped_by = "goal"
                break
        return self.output()

    def step(self) -> bool:
        """Run one iteration; False (and nothing done) once the search is complete."""
        if self._done:
            return False
        if self._t0 is None:
            self._t0 = self.clock()
        root = self.root
        node = root
        exploration = self.config.exploration
        while True:
            if node.exhausted:  # only the root can be reached exhausted
                self._done = True
                self._stopped_by = "exhausted"
                return False
            if node.edges is None:
                self._open(node)
            if node.untried:
                urgency = self._untried_urgency(node)
                edge, score = (
                    (None, -math.inf)
                    if urgency == math.inf
                    else select_scored(node, exploration, self.rng, self.minmax)
                )
                if edge is None or urgency >= score:
                    child = self._expand(node)
                    if child is not None:
                        node = child
                        break
                    continue
                node = edge.child  # type: ignore[assignment]
                continue
            edge = select_child(node, exploration, self.rng, self.minmax)
            if edge is None:
                self._refresh_up(node)  # all children exhausted: so is this node
                node = root
                continue
            node = edge.child  # type: ignore[assignment]
        reward = self._simulate(node)
        self._backpropagate(node, reward)
        self.iterations += 1  # records made during this iteration used iterations + 1
        if node.exhausted and node.parent is not None:
            self._refresh_up(node.parent)
        return True

    def output(self, *, include_tree: bool = False) -> SearchOutput:
        """Frozen results (plan, statistics and, on request, the exported tree)."""
        elapsed = 0.0 if self._t0 is None else self.clock() - self._t0
        c = self.counters
        first = self._first_solution
        stats = SearchStats(
            algorithm=self.algorithm,
            seed=self.config.seed,
            iterations=self.iterations,
            nodes=sum(1 for node in self.nodes if node.live),
            nodes_created=len(self.nodes),
            apply_calls=c.apply_calls,
            edge_applies=c.edge_applies,
            transpositions=c.transpositions,
            transplants=c.transplants,
            invalidated=dict(c.invalidated),
            first_solution_iteration=None if first is None else first[0],
            first_solution_s=None if first is None else first[1],
            best_utility_trace=tuple(self._trace),
            elapsed_s=elapsed,
            stopped_by=self._stopped_by,
        )
        tree = self.export_tree() if include_tree else None
        return SearchOutput(plan=self._best_plan, stats=stats, tree=tree)

    def export_tree(self) -> dict[str, Any]:
        """The graph as JSON values (no timings, so seeded exports compare exactly)."""
        meta = {
            "algorithm": self.algorithm,
            "iterations": self.iterations,
            "initial_resources": self.initial_resources,
            "config": asdict(self.config),
            "best_plan": list(self._best_plan.action_names),
        }
        return _export_tree(self.nodes, meta)

    def check_invariants(self) -> None:
        """Raise AssertionError if the graph breaks an invariant of ``graph.py``."""
        check_invariants(self.nodes, self.root, self.state_map, self.iterations)

    # ----------------------------------------------------------------- expansion

    def _open(self, node: Node) -> None:
        """Create the node's edges, recall its memory and order its untried actions."""
        domain = self.domain
        recall = self._recall(node)
        weight = self.config.recall_weight
        edges = []
        for action in domain.actions(node.state):
            name = domain.action_name(action)
            bias = weight * recall.bias(name) if recall is not None else 0.0
            edges.append(Edge(action, name, bias))
        node.edges = edges
        rng = self.rng
        keyed = [(edge.bias, rng.random(), i) for i, edge in enumerate(edges)]
        keyed.sort()
        node.untried = [edges[i] for _, _, i in keyed]  # pop() takes the most promising

    def _recall(self, node: Node) -> Recall | None:
        """The node's memory, asked of the experience provider once per node."""
        if not node.recalled:
            node.recalled = True
            if self.experience is not None:
                node.recall = self.experience.recall(node.state, node.key)
        return node.recall

    def _own_value(self, node: Node) -> float:
        """What a simulation from ``node`` scores before any rollout step: its reward,
        raised with recall guidance to what its memory promises, q · max e(i, m)."""
        reward = node.reward
        if node.goal or not self.config.guided_expansion:
            return reward
        recall = self._recall(node)
        if recall is None:
            return reward
        promised = recall.quality * recall.value
        return promised if promised > reward else reward

    def _untried_urgency(self, node: Node) -> float:
        """The score the next untried action competes with (∞: expand it now)."""
        recall = node.recall
        if not self.config.guided_expansion or recall is None or recall.quality <= 0.0:
            return math.inf
        if node.n <= 0:
            return math.inf
        value = self._own_value(node)  # the value of leaving the state as it is
        if self.minmax is not None:
            value = self.minmax.scale(value)
        explore = self.config.exploration * math.sqrt(math.log(node.n) / recall.quality)
        return value + explore + node.untried[-1].bias

    def _invalidate(self, edge: Edge, status: EdgeStatus) -> None:
        edge.status = status
        self.counters.invalidated[status.value] += 1

    def _expand(self, node: Node) -> Node | None:
        """Try the next untried action of ``node``: the new node, or None if invalid."""
        edge = node.untried.pop()
        tr = edge.transition
        if tr is None:
            tr = check_transition(self.domain.apply(node.state, edge.action))
            edge.transition = tr
            self.counters.apply_calls += 1
            self.counters.edge_applies += 1
        resources = node.resources - tr.cost
        if resources < 0.0:
            self._invalidate(edge, EdgeStatus.OVER_BUDGET)
            return None
        key = self.domain.key(tr.state)
        state_map = self.state_map
        if state_map is None:  # plain UCT: duplicates are kept
            if key in self._seen:
                self.counters.transpositions += 1
            else:
                self._seen.add(key)
            return self._new_node(node, edge, tr, key, resources, None)
        if key == node.key:
            self._invalidate(edge, EdgeStatus.NOOP)
            return None
        existing = state_map.get(key)
        if existing is None:
            child = self._new_node(node, edge, tr, key, resources, None)
            state_map[key] = child
            return child
        self.counters.transpositions += 1
        if existing.resources >= resources:
            self._invalidate(edge, EdgeStatus.DUPLICATE)
            return None
        child = self._new_node(node, edge, tr, key, resources, existing)
        self._transplant(existing, child)
        return child

    def _new_node(
        self,
        parent: Node,
        edge: Edge,
        tr: Transition[Any],
        key: Hashable,
        resources: float,
        same_state: Node | None,
    ) -> Node:
        if same_state is not None:  # a transplant target: the state is already evaluated
            utility, reward, goal = same_state.utility, same_state.reward, same_state.goal
        else:
            utility = float(self.domain.utility(tr.state))
            goal = bool(self.domain.is_goal(tr.state))
            reward = normalised_reward(utility, goal)
        node = Node(len(self.nodes), tr.state, key, resources, utility, reward, goal, parent, edge)
        edge.status = EdgeStatus.LIVE
        edge.child = node
        edge.former_child = None
        self.nodes.append(node)
        if same_state is None:
            self._note_utility(utility)
            self._consider(node)
        return node

    def _transplant(self, old: Node, new: Node) -> None:
        """Move ``old``'s subtrees and statistics under ``new`` (same state, more resources)."""
        moved_n, moved_s = old.n, old.s
        walker = old.parent
        while walker is not None:
            walker.n -= moved_n
            walker.s -= moved_s
            walker = walker.parent
        old_edge = old.parent_edge
        assert old_edge is not None  # the root has the most resources: never superseded
        old_edge.child = None
        old_edge.former_child = old
        self._invalidate(old_edge, EdgeStatus.SUPERSEDED)

        new.edges, new.untried, new.recall = old.edges, old.untried, old.recall
        new.n, new.s, new.n_self, new.s_self = old.n, old.s, old.n_self, old.s_self
        new.exhausted = old.exhausted
        for edge in new.edges or ():
            if edge.child is not None:
                edge.child.parent = new
        old.edges, old.untried = None, []
        old.n, old.s, old.n_self, old.s_self = 0, 0.0, 0, 0.0
        old.live = False
        old.exhausted = True
        assert self.state_map is not None
        self.state_map[new.key] = new
        walker = new.parent
        while walker is not None:
            walker.n += moved_n
            walker.s += moved_s
            walker = walker.parent

        gained = new.resources - old.resources
        self._raise_resources(new)
        if old.parent is not None:
            self._refresh_up(old.parent)
        self.counters.transplants += 1
        self.transplant_log.append(
            TransplantRecord(self.iterations + 1, old.id, new.id, moved_n, moved_s, gained)
        )

    def _raise_resources(self, top: Node) -> None:
        """After a transplant: recompute resources below ``top`` and re-open edges."""
        state_map = self.state_map
        assert state_map is not None
        order: list[Node] = []
        stack = [top]
        while stack:
            node = stack.pop()
            order.append(node)
            for edge in node.edges or ():
                tr = edge.transition
                if edge.status is EdgeStatus.LIVE:
                    child = edge.child
                    assert child is not None and tr is not None
                    child.resources = node.resources - tr.cost
                    stack.append(child)
                elif edge.status in RECHECKABLE and tr is not None:
                    left = node.resources - tr.cost
                    if left < 0.0:
                        continue
                    holder = state_map.get(self.domain.key(tr.state))
                    if holder is None or holder.resources < left:
                        edge.status = EdgeStatus.UNTRIED
                        edge.former_child = None
                        node.untried.append(edge)
        for node in reversed(order):  # children before parents
            node.refresh_exhausted()
            if node.goal:
                self._consider(node)
        self._refresh_up(top)

    def _refresh_up(self, node: Node | None) -> None:
        """Recompute ``exhausted`` from ``node`` up while it keeps changing."""
        while node is not None:
            if not node.refresh_exhausted() and node.parent is not None:
                # an unchanged node cannot change its ancestors
                return
            node = node.parent
        if self.root.exhausted:
            self._done = True
            self._stopped_by = "exhausted"

    # ----------------------------------------------------------------- simulation

    def _simulate(self, node: Node) -> float:
        """Rollout from ``node``: to the horizon, a goal, or until resources run out."""
        if node.goal:
            return node.reward
        domain = self.domain
        rng = self.rng
        cfg = self.config
        greedy = cfg.rollout == "greedy"
        best_score = cfg.rollout_score == "best"
        state = node.state
        resources = node.resources
        score = self._own_value(node)
        goal = False
        taken: list[Any] = []
        counters = self.counters
        for _ in range(cfg.horizon):
            actions = domain.actions(state)
            if not actions:
                break
            if greedy and rng.random() >= cfg.rollout_epsilon:
                tr, action = self._greedy_step(state, actions, resources)
                if tr is None:
                    break
            else:
                action = actions[rng.randrange(len(actions))]
                tr = check_transition(domain.apply(state, action))
                counters.apply_calls += 1
                if tr.cost > resources:
                    break
            resources -= tr.cost
            state = tr.state
            taken.append(action)
            utility = float(domain.utility(state))
            goal = bool(domain.is_goal(state))
            reward = normalised_reward(utility, goal)
            if utility > self._best_utility:
                self._note_utility(utility)
            if best_score:
                if reward > score:
                    score = reward
            else:
                score = reward
            if goal:
                break
        if goal:
            self._consider_rollout(node, taken, resources, state)
        return score

    def _greedy_step(
        self, state: Any, actions: Any, resources: float
    ) -> tuple[Transition[Any] | None, Any]:
        domain = self.domain
        best: list[tuple[Transition[Any], Any]] = []
        best_u = -math.inf
        for action in actions:
            tr = check_transition(domain.apply(state, action))
            self.counters.apply_calls += 1
            if tr.cost > resources:
                continue
            u = 2.0 if domain.is_goal(tr.state) else float(domain.utility(tr.state))
            if u > best_u:
                best_u = u
                best = [(tr, action)]
            elif u == best_u:
                best.append((tr, action))
        if not best:
            return None, None
        return best[self.rng.randrange(len(best))] if len(best) > 1 else best[0]

    def _backpropagate(self, node: Node, reward: float) -> None:
        node.n_self += 1
        node.s_self += reward
        walker: Node | None = node
        while walker is not None:
            walker.n += 1
            walker.s += reward
            walker = walker.parent
        if self.minmax is not None:
            self.minmax.update(reward)
        self.last_reward = reward

    # ----------------------------------------------------------------- plans and records

    def _elapsed(self) -> float:
        return 0.0 if self._t0 is None else self.clock() - self._t0

    def _note_utility(self, utility: float) -> None:
        if utility > self._best_utility:
            self._best_utility = utility
            iteration = self.iterations + 1 if self._t0 is not None else 0
            self._trace.append(TracePoint(iteration, self._elapsed(), utility))

    def _note_solution(self) -> None:
        if self._first_solution is None:
            iteration = self.iterations + 1 if self._t0 is not None else 0
            self._first_solution = (iteration, self._elapsed())

    def _plan_to(
        self, node: Node, extra: tuple[Any, ...], left: float, utility: float, goal: bool
    ) -> Plan:
        edges = node.path_edges()
        actions = tuple(e.action for e in edges) + extra
        names = tuple(e.name for e in edges) + tuple(self.domain.action_name(a) for a in extra)
        return Plan(
            actions=actions,
            action_names=names,
            reaches_goal=goal,
            resources_used=self.initial_resources - left,
            resources_left=left,
            utility=utility,
            found_iteration=self.iterations + 1 if self._t0 is not None else 0,
            found_s=self._elapsed(),
        )

    def _rank(self, goal: bool, left: float, utility: float) -> tuple[bool, float, float]:
        if goal:
            return (True, left, utility)
        return (False, utility, left)

    def _better(self, goal: bool, left: float, utility: float) -> bool:
        best = self._best_plan
        return self._rank(goal, left, utility) > self._rank(
            best.reaches_goal, best.resources_left, best.utility
        )

    def _consider(self, node: Node) -> None:
        """Make the path to ``node`` the best plan if it beats the current one."""
        if node.goal:
            self._note_solution()
        if self._better(node.goal, node.resources, node.utility):
            self._best_plan = self._plan_to(node, (), node.resources, node.utility, node.goal)

    def _consider_rollout(self, node: Node, taken: list[Any], left: float, state: Any) -> None:
        self._note_solution()
        utility = float(self.domain.utility(state))
        if self._better(True, left, utility):
            self._best_plan = self._plan_to(node, tuple(taken), left, utility, True)


def search(
    domain: Domain[S, A],
    budget: Budget,
    config: SearchConfig | None = None,
    *,
    experience: ExperienceProvider | None = None,
    clock: ClockFn = time.perf_counter,
    include_tree: bool = False,
) -> SearchOutput:
    """Run one (EB)UCT or (EB)TTS search over ``domain`` within ``budget``."""
    s = Search(domain, config, experience=experience, clock=clock)
    s.run(budget)
    return s.output(include_tree=include_tree)
