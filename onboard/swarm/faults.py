"""Deterministic fault injection: the leadership protocol under seeded schedules of
crashes, restarts, partitions, loss, delay, duplication, reordering and clock skew.

Each schedule runs N robots (:class:`~onboard.swarm.node.SwarmNode` machines) on one
:class:`~onboard.transport.memory.MemoryBus` whose :class:`~onboard.transport.memory.
Carrier` is this harness: every message travels as bytes, decoded and validated as on
the network, but when (and whether, and how often) it arrives is drawn from the
schedule's seed. Time is simulated (integer ns) and jumps from event to event; each
robot has its own :class:`~onboard.clock.SimClock` running at its own rate within
``max_drift`` of real time from its own offset, and is ticked when its machine's next
timer falls due on that clock.

A schedule (all drawn from its seed, so it replays identically):

1. N robots (3–5), their bids for each of 1–2 obstructions (sometimes tied), the
   network's loss, duplication, delay and reordering rates, every clock's rate and
   offset, and the protocol's stagger between ranks (the default, half of it, or none,
   when every robot without a leader stands at once and votes split);
2. the obstructions reported by one robot (sometimes two at once), after the robots'
   first lease (a robot stands for nothing in the lease after it starts);
3. the fault phase (``fault_leases``): at random times a crash (of a leader, more
   often than not), a restart (with the state the robot persisted), a partition (the
   robots split in two, often with a leader on the smaller side), slow links (one
   robot's links, or one link, late by 0.05–0.4 of a lease, so that candidates miss
   each other) or a heal (of partitions and slow links);
4. healing: every partition healed, every robot restarted, no more loss or
   duplication (delay and reordering go on), for ``settle_leases``.

Checks, after every event:

* **safety** — at most one leader per obstruction per term, over the whole run;
* **leases** — no two robots holding a lease of one obstruction at the same instant;
* **liveness** — when a leader is lost (it crashes, or a partition leaves it on a side
  without a majority), or an obstruction is reported, and a majority of robots —
  including the reporter — is up, out of its start-up lease and connected without slow
  links throughout the next two leases, a new leader (of a later term) within two
  leases, or the lost leader back with a majority's acknowledgement (a partition healed
  before it stepped down); the time to a new leader is measured in leases. Loss, delay,
  duplication and reordering go on during the window;
* **agreement** — at the end, every robot knows the same leader and term of every
  obstruction, and that leader leads; also measured: how long after healing agreement
  was reached for good.

Not modelled: liveliness tokens across a partition (a partition hides a crash on the
other side; zenoh would report it after its own session lease), one-way links, and a
robot whose state file is lost. A schedule that fails any check is listed with its seed;
``--replay SEED`` runs it again and prints what happened.
"""

from __future__ import annotations

import argparse
import hashlib
import heapq
import json
import math
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.clock import SimClock, ns_from_s
from onboard.console import emit_json
from onboard.errors import ConfigError
from onboard.swarm.leadership import Leadership, LeadershipConfig, Obstruction, Persisted, Role
from onboard.swarm.node import Decision, SwarmNode
from onboard.transport.memory import MemoryBus, MemoryTransport

__all__ = [
    "FaultBounds",
    "FaultReport",
    "ScheduleResult",
    "add_arguments",
    "main",
    "run_args",
    "run_schedule",
    "run_schedules",
]

_NS = 1_000_000_000


@dataclass(frozen=True)
class FaultBounds:
    """What a schedule may draw (each schedule draws its own values within these)."""

    robots: tuple[int, ...] = (3, 4, 5)
    lease_s: float = 1.0
    fault_leases: float = 10.0
    settle_leases: float = 4.0
    mean_fault_gap_leases: float = 1.2
    max_loss: float = 0.1
    max_duplication: float = 0.05
    min_delay_s: float = 0.001
    max_delay_s: float = 0.03
    max_reorder: float = 0.05  # probability that a message is held back
    max_hold_leases: float = 0.3  # how long a held-back message may be held
    max_drift: float = 0.01  # clock rates in [1 - d, 1 + d]; the protocol assumes as much
    max_offset_s: float = 100.0
    max_obstructions: int = 2
    ties: float = 0.25  # fraction of schedules whose bids tie

    def __post_init__(self) -> None:
        if not self.robots or any(type(n) is not int or not 1 <= n <= 9 for n in self.robots):
            raise ConfigError(f"{self.robots!r} are not robot counts in 1..9", subject="robots")
        for name in ("max_loss", "max_duplication", "max_reorder", "ties"):
            v = getattr(self, name)
            if not 0 <= v <= 1:
                raise ConfigError(f"{v!r} is not a probability", subject=name)
        if not 0 < self.min_delay_s <= self.max_delay_s:
            raise ConfigError("delays must be positive and ordered", subject="max_delay_s")
        if not 0 <= self.max_drift <= 0.1:
            raise ConfigError(f"{self.max_drift!r} is not in [0, 0.1]", subject="max_drift")


@dataclass(frozen=True)
class ScheduleResult:
    """What one schedule showed."""

    seed: int
    robots: int
    violations: tuple[str, ...]  # safety and lease breaches
    misses: tuple[str, ...]  # liveness: no new leader within two leases
    recoveries_leases: tuple[float, ...]  # after each leader loss: time to a new leader
    first_leader_leases: tuple[float, ...]  # after each report: time to the first leader
    excused: int  # liveness windows in which no majority stayed connected
    returned: int  # liveness windows closed by the lost leader coming back (a quick heal)
    agreement: str  # "" when every robot agreed at the end, else what differed
    agreement_leases: float | None  # from healing until agreement held for good
    faults: dict[str, int]
    messages: dict[str, int]
    decisions: dict[str, int]
    elections: int
    stale: int
    deposed_in_lease: int  # leaders that heard of a later term while holding their lease
    digest: str  # of every decision in order: two runs of a seed give the same

    @property
    def failed(self) -> bool:
        return bool(self.violations or self.misses or self.agreement)

    def problems(self) -> list[str]:
        out = list(self.violations) + list(self.misses)
        if self.agreement:
            out.append(self.agreement)
        return out


@dataclass
class _Robot:
    index: int
    robot_id: str
    rate: float
    offset_ns: int
    clock: SimClock
    node: SwarmNode | None = None
    persisted: Persisted | None = None
    up: bool = False
    tick_version: int = 0
    tick_at: int | None = None

    def local(self, t_ns: int) -> int:
        return self.offset_ns + int(self.rate * t_ns)

    def to_global(self, local_ns: int) -> int:
        return math.ceil((local_ns - self.offset_ns) / self.rate)


@dataclass
class _Watch:
    """A liveness window: a new leader of ``obstruction`` above ``term`` is due."""

    obstruction: str
    term: int
    start_ns: int
    deadline_ns: int
    majority: frozenset[str]
    what: str
    first: bool  # after a report (else after a leader's loss)


class _Schedule:
    """One schedule's world: robots, network, faults, checks."""

    def __init__(
        self,
        seed: int,
        bounds: FaultBounds,
        *,
        robots: int | None = None,
        machine_factory: Callable[..., Leadership] = Leadership,
        trace: Callable[[str], None] | None = None,
    ) -> None:
        self.seed = seed
        self.bounds = bounds
        self.factory = machine_factory
        self.trace = trace
        seq = np.random.SeedSequence(seed)
        setup, self.net, self.faults_rng = (np.random.default_rng(s) for s in seq.spawn(3))
        n = int(robots if robots is not None else setup.choice(bounds.robots))
        self.ids = tuple(f"epuck-{i + 1:02d}" for i in range(n))
        self.majority = n // 2 + 1
        self.lease_ns = ns_from_s(bounds.lease_s)
        # the stagger between ranks: the default, half of it, or none (every robot without
        # a leader stands at once: split votes, the one-vote-per-term rule at work)
        self.stagger_s = float(setup.choice([0.0, 0.05, 0.1])) * bounds.lease_s
        self.config_of = {
            r: LeadershipConfig.for_lease(
                r,
                self.ids,
                bounds.lease_s,
                max_drift=bounds.max_drift,
                stagger_s=self.stagger_s,
            )
            for r in self.ids
        }
        d = bounds.max_drift
        self.robots = [
            _Robot(
                i,
                r,
                1.0 + float(setup.uniform(-d, d)),
                int(setup.uniform(0, bounds.max_offset_s) * _NS),
                SimClock(0),
            )
            for i, r in enumerate(self.ids)
        ]
        self.by_id = {r.robot_id: r for r in self.robots}
        # the network
        self.loss = float(setup.uniform(0, bounds.max_loss))
        self.duplication = float(setup.uniform(0, bounds.max_duplication))
        self.min_delay_ns = ns_from_s(bounds.min_delay_s)
        self.max_delay_ns = ns_from_s(float(setup.uniform(bounds.min_delay_s, bounds.max_delay_s)))
        self.reorder = float(setup.uniform(0, bounds.max_reorder))
        self.max_hold_ns = int(bounds.max_hold_leases * self.lease_ns)
        self.side = dict.fromkeys(self.ids, 0)
        self.slow: dict[frozenset[str], int] = {}  # link -> extra delay, ns
        self.slowed: set[str] = set()  # the robot whose links are slow
        # the obstructions, the bids, the reports
        n_obs = int(setup.integers(1, bounds.max_obstructions + 1))
        self.obstructions = tuple(f"obstruction-{k + 1}" for k in range(n_obs))
        tie = bool(setup.random() < bounds.ties)
        self.bids: dict[tuple[str, str], float] = {}
        for o in self.obstructions:
            tied = round(float(setup.uniform(0, 1)), 3)
            for r in self.ids:
                q = round(float(setup.uniform(0, 1)), 3)
                if tie and setup.random() < 0.7:
                    q = tied
                self.bids[(r, o)] = q
        self.reports: list[tuple[int, str, str]] = []
        for o in self.obstructions:
            t = int(setup.uniform(1.2, 2.5) * self.lease_ns)
            reporter = self.ids[int(setup.integers(n))]
            self.reports.append((t, reporter, o))
            if setup.random() < 0.3:
                other = self.ids[int(setup.integers(n))]
                if other != reporter:
                    self.reports.append((t + int(setup.uniform(0, 0.05) * _NS), other, o))
        self.fault_end_ns = int((2.5 + bounds.fault_leases) * self.lease_ns)
        self.end_ns = self.fault_end_ns + int(bounds.settle_leases * self.lease_ns)
        # the event loop
        self.now = 0
        self._heap: list[tuple[int, int, int, Callable[[], None]]] = []
        self._seq = 0
        self.bus = MemoryBus(auto_dispatch=False, carrier=self)
        # what the checks see
        self.violations: list[str] = []
        self.misses: list[str] = []
        self.recoveries: list[float] = []
        self.first_leaders: list[float] = []
        self.excused = 0
        self.watches: list[_Watch] = []
        self.leader_of_term: dict[tuple[str, int], str] = {}
        self.reported: set[str] = set()
        self.healed = False
        self.agreed_since: int | None = None
        self.fault_counts: Counter[str] = Counter()
        self.messages: Counter[str] = Counter()
        self.decisions: Counter[str] = Counter()
        self.digest = hashlib.sha256()
        self.deposed_in_lease = 0
        self.returned = 0
        self.started_ns: dict[str, int] = {}

    # -- the event loop -------------------------------------------------------------------
    def at(self, t_ns: int, fn: Callable[[], None], robot: int = -1) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (t_ns, self._seq, robot, fn))

    def run(self) -> ScheduleResult:
        for r in self.robots:
            self.at(0, lambda r=r: self._start(r), r.index)
        for t, reporter, o in self.reports:
            self.at(t, lambda reporter=reporter, o=o: self._report(reporter, o))
        self._plan_fault(min(t for t, _, _ in self.reports) + self.lease_ns // 2)
        self.at(self.fault_end_ns, self._heal_all)
        probe = max(1, self.lease_ns // 20)
        for t in range(self.fault_end_ns, self.end_ns + 1, probe):
            self.at(t, self._probe_agreement)
        while self._heap:
            t, _, robot, fn = heapq.heappop(self._heap)
            if t > self.end_ns:
                break
            self.now = t
            fn()
            if robot >= 0:
                self._after(self.robots[robot])
            else:
                for r in self.robots:
                    self._after(r)
        self.now = self.end_ns
        self._close_watches(final=True)
        agreement = self._agreement()
        return ScheduleResult(
            seed=self.seed,
            robots=len(self.ids),
            violations=tuple(self.violations),
            misses=tuple(self.misses),
            recoveries_leases=tuple(self.recoveries),
            first_leader_leases=tuple(self.first_leaders),
            excused=self.excused,
            returned=self.returned,
            agreement=agreement,
            agreement_leases=(
                None
                if agreement or self.agreed_since is None
                else (self.agreed_since - self.fault_end_ns) / self.lease_ns
            ),
            faults=dict(sorted(self.fault_counts.items())),
            messages=dict(sorted(self.messages.items())),
            decisions=dict(sorted(self.decisions.items())),
            elections=self.decisions["swarm_leader_elected"],
            stale=self.decisions["swarm_stale"],
            deposed_in_lease=self.deposed_in_lease,
            digest=self.digest.hexdigest(),
        )

    def _log(self, text: str) -> None:
        if self.trace is not None:
            self.trace(f"{self.now / self.lease_ns:8.3f} L  {text}")

    # -- the carrier: what the network does to each delivery -----------------------------
    def carry(
        self, sender: str | None, receiver: str | None, key: str, deliver: Callable[[], None]
    ) -> None:
        if sender == receiver or receiver is None:
            return  # a robot's own messages: its machine ignores them anyway
        target = self.by_id[receiver]
        liveliness = key.endswith("/alive")
        if sender is not None and self.side[sender] != self.side[receiver]:
            self.messages["partitioned"] += 1
            return
        if liveliness:
            d = self._delay(sender, receiver)
            self.at(self.now + d, self._delivery(target, deliver, None), target.index)
            return
        self.messages["sent"] += 1
        net = self.net
        if net.random() < self.loss:
            self.messages["lost"] += 1
            return
        d = self._delay(sender, receiver)
        self.at(self.now + d, self._delivery(target, deliver), target.index)
        if net.random() < self.duplication:
            self.messages["duplicated"] += 1
            d = self._delay(sender, receiver)
            self.at(self.now + d, self._delivery(target, deliver), target.index)

    def _delay(self, sender: str | None, receiver: str) -> int:
        net = self.net
        d = int(net.integers(self.min_delay_ns, self.max_delay_ns + 1))
        if self.slow and sender is not None:
            d += self.slow.get(frozenset((sender, receiver)), 0)
        if net.random() < self.reorder:
            d += int(net.integers(0, self.max_hold_ns + 1))
        return d

    def _delivery(
        self, target: _Robot, deliver: Callable[[], None], counter: str | None = "delivered"
    ) -> Callable[[], None]:
        def run() -> None:
            if counter is not None:
                self.messages[counter] += 1
            self._sync(target)  # the receiver's clock times the arrival
            deliver()

        return run

    # -- robots -----------------------------------------------------------------------------
    def _sync(self, r: _Robot) -> None:
        r.clock.observe_ns(r.local(self.now))

    def _start(self, r: _Robot) -> None:
        self._sync(r)
        transport = MemoryTransport(self.bus, r.robot_id, clock=r.clock)

        def bid_for(ob: Obstruction, robot: str = r.robot_id) -> float:
            return self.bids.get((robot, ob.obstruction_id), 0.0)

        def on_decision(d: Decision, robot: str = r.robot_id) -> None:
            self._on_decision(robot, d)

        r.node = SwarmNode(
            self.config_of[r.robot_id],
            transport,
            bid_for,
            restored=r.persisted,
            keep_decisions=False,
            on_decision=on_decision,
            on_persist=lambda state, r=r: setattr(r, "persisted", state),
            machine_factory=self.factory,
        )
        r.up = True
        self.started_ns[r.robot_id] = self.now
        r.node.open()

    def _crash(self, r: _Robot) -> None:
        assert r.node is not None
        self._sync(r)
        for o, term, _, _ in r.node.machine.leading(r.clock.now_ns()):
            self._leader_lost(o, term, f"{r.robot_id} (leader of term {term}) crashed")
        r.node.close()
        r.node = None
        r.up = False
        r.tick_version += 1
        r.tick_at = None

    def _report(self, robot: str, o: str) -> None:
        r = self.by_id[robot]
        if not r.up or r.node is None:
            return
        self._sync(r)
        self._log(f"{robot} reports {o}")
        r.node.report(o)
        if o not in self.reported:
            self.reported.add(o)
            self._watch(o, 0, f"{o} reported by {robot}", first=True, include=robot)
        self._after(r)

    def _after(self, r: _Robot) -> None:
        """After an event that may have changed robot ``r``: checks, and its next tick."""
        if not r.up or r.node is None:
            return
        m = r.node.machine
        local_now = r.local(self.now)
        for o, term, holds, lease_from in m.leading(local_now):
            first = self.leader_of_term.setdefault((o, term), r.robot_id)
            if first != r.robot_id:
                v = f"two leaders of {o} in term {term}: {first} and {r.robot_id}"
                if v not in self.violations:
                    self.violations.append(v)
            if holds:
                for other in self.robots:
                    if (
                        other is not r
                        and other.node is not None
                        and other.node.machine.holds_lease(o, other.local(self.now))
                    ):
                        v = f"{r.robot_id} and {other.robot_id} hold leases of {o} at once"
                        if v not in self.violations:
                            self.violations.append(v)
            for w in self.watches:
                if w.obstruction != o:
                    continue
                took = (self.now - w.start_ns) / self.lease_ns
                if term > w.term:
                    (self.first_leaders if w.first else self.recoveries).append(took)
                    self._log(f"{r.robot_id} leads {o} term {term}, {took:.3f} L after {w.what}")
                    w.deadline_ns = -1  # resolved
                elif holds and lease_from is not None and lease_from >= r.local(w.start_ns):
                    # the lost leader is back (a partition healed before it stepped down)
                    # and a majority acknowledged it after the loss
                    self.returned += 1
                    self._log(f"{r.robot_id} leads {o} again, {took:.3f} L after {w.what}")
                    w.deadline_ns = -1
            self.watches = [w for w in self.watches if w.deadline_ns >= 0]
        self._close_watches(final=False)
        wake = m.wakeup_ns
        if wake is None:
            return
        t = max(r.to_global(wake), self.now + 1)
        if r.tick_at is not None and r.tick_at <= t and r.tick_at > self.now:
            return
        r.tick_version += 1
        r.tick_at = t
        version = r.tick_version
        self.at(t, lambda: self._tick(r, version), r.index)

    def _tick(self, r: _Robot, version: int) -> None:
        if version != r.tick_version or r.node is None:
            return
        r.tick_at = None
        self._sync(r)
        r.node.tick()

    def _on_decision(self, robot: str, d: Decision) -> None:
        kind = d.kind
        if kind == "swarm_leader" and d.doc.get("how") == "elected":
            kind = "swarm_leader_elected"
        elif kind == "swarm_step_down" and d.doc["held_lease"]:
            self.deposed_in_lease += 1
        self.decisions[kind] += 1
        text = json.dumps(d.doc, sort_keys=True, default=str)
        self.digest.update(f"{self.now}|{robot}|{d.kind}|{text}\n".encode())
        if self.trace is not None and d.kind not in ("swarm_bid", "swarm_start"):
            self._log(f"{robot} {d.kind} {text}")

    # -- faults -----------------------------------------------------------------------------
    def _plan_fault(self, after_ns: int) -> None:
        gap = self.faults_rng.exponential(self.bounds.mean_fault_gap_leases) * self.lease_ns
        t = after_ns + int(gap)
        if t < self.fault_end_ns:
            self.at(t, self._fault)

    def _leaders(self) -> list[tuple[str, str, int]]:
        """(obstruction, robot, term) of every up robot that leads, latest terms first."""
        out = []
        for r in self.robots:
            if r.up and r.node is not None:
                for o, term, _, _ in r.node.machine.leading(r.local(self.now)):
                    out.append((o, r.robot_id, term))
        return sorted(out, key=lambda x: (x[0], -x[2], x[1]))

    def _fault(self) -> None:
        rng = self.faults_rng
        up = [r for r in self.robots if r.up]
        down = [r for r in self.robots if not r.up]
        split = len(set(self.side.values())) > 1
        kinds = ["crash"] * (1 if up else 0) * 3 + ["restart"] * (3 if down else 0)
        kinds += ["partition"] * 2 + ["heal"] * (2 if split or self.slow else 0) + ["slow"]
        kind = kinds[int(rng.integers(len(kinds)))]
        leaders = [x for x in self._leaders() if self.by_id[x[1]].up]
        if kind == "crash":
            if leaders and rng.random() < 0.6:
                victim = self.by_id[leaders[int(rng.integers(len(leaders)))][1]]
            else:
                victim = up[int(rng.integers(len(up)))]
            self._log(f"FAULT crash {victim.robot_id}")
            self._crash(victim)
            self._narrow_watches()
        elif kind == "restart":
            r = down[int(rng.integers(len(down)))]
            self._log(f"FAULT restart {r.robot_id}")
            self._start(r)
        elif kind == "partition":
            ids = list(self.ids)
            if leaders and rng.random() < 0.5:
                leader = leaders[int(rng.integers(len(leaders)))][1]
                others = [i for i in ids if i != leader]
                rng.shuffle(others)
                k = int(rng.integers(0, max(1, len(ids) - self.majority)))
                small = {leader, *others[:k]}
            else:
                small = {i for i in ids if rng.random() < 0.5}
                if not small or len(small) == len(ids):
                    small = {ids[int(rng.integers(len(ids)))]}
            self.side = {i: (1 if i in small else 0) for i in ids}
            self._log(f"FAULT partition {sorted(small)} | {sorted(set(ids) - small)}")
            for o, robot, term in self._top_leaders():
                mates = sum(1 for i in ids if self.side[i] == self.side[robot])
                if mates < self.majority:
                    self._leader_lost(o, term, f"{robot} (leader of term {term}) cut off")
            self._narrow_watches()
        elif kind == "slow":
            # one robot's links (or one link) slowed down: candidates that do not hear
            # each other in time stand in the same term
            a = self.ids[int(rng.integers(len(self.ids)))]
            others = [i for i in self.ids if i != a]
            if rng.random() < 0.5 and others:
                others = [others[int(rng.integers(len(others)))]]
            extra = int(rng.uniform(0.05, 0.4) * self.lease_ns)
            self.slow = {frozenset((a, b)): extra for b in others}
            self.slowed = {a}
            self._log(f"FAULT slow links of {a} to {others}: +{extra / self.lease_ns:.2f} L")
            self._narrow_watches()
        else:
            self._log("FAULT heal")
            self.side = dict.fromkeys(self.ids, 0)
            self.slow = {}
        self.fault_counts[kind] += 1
        self._plan_fault(self.now)

    def _top_leaders(self) -> list[tuple[str, str, int]]:
        """For each obstruction, the up robots leading it in the latest term led."""
        best: dict[str, int] = {}
        leaders = self._leaders()
        for o, _, term in leaders:
            best[o] = max(best.get(o, -1), term)
        return [x for x in leaders if x[2] == best[x[0]]]

    def _leader_lost(self, o: str, term: int, what: str) -> None:
        if any(t > term for oo, _, t in self._leaders() if oo == o):
            return  # a later term's leader already exists: a stale leader was lost
        self._watch(o, term, what, first=False)

    def _watch(self, o: str, term: int, what: str, *, first: bool, include: str = "") -> None:
        """Open a liveness window if a majority is up, past its start-up lease, and on
        one side of the network (with ``include`` among it)."""
        quiet_ns = math.ceil(self.lease_ns / (1 - self.bounds.max_drift)) + 1
        sides: dict[int, list[str]] = {}
        slowed = self._slowed()
        for r in self.robots:
            if (
                r.up
                and self.now - self.started_ns[r.robot_id] >= quiet_ns
                and r.robot_id not in slowed
            ):
                sides.setdefault(self.side[r.robot_id], []).append(r.robot_id)
        group = max(sides.values(), key=len, default=[])
        if len(group) < self.majority or (include and include not in group):
            self.excused += 1
            return
        self.watches.append(
            _Watch(o, term, self.now, self.now + 2 * self.lease_ns, frozenset(group), what, first)
        )

    def _slowed(self) -> set[str]:
        """The robots whose links are slowed: not connected in time for the two-lease
        promise (a message late by a large part of a lease delays every step of an
        election by as much)."""
        return self.slowed if self.slow else set()

    def _narrow_watches(self) -> None:
        """After a crash or a partition: each window keeps the robots of its majority
        that are still up and together (the largest such group); a window whose group
        falls below a majority no longer promises anything (excused)."""
        kept = []
        slowed = self._slowed()
        for w in self.watches:
            sides: dict[int, list[str]] = {}
            for i in sorted(w.majority):
                if self.by_id[i].up and i not in slowed:
                    sides.setdefault(self.side[i], []).append(i)
            group = max(sides.values(), key=len, default=[])
            if len(group) < self.majority:
                self.excused += 1
            else:
                w.majority = frozenset(group)
                kept.append(w)
        self.watches = kept

    def _close_watches(self, *, final: bool) -> None:
        kept = []
        for w in self.watches:
            if self.now > w.deadline_ns or (final and self.now >= w.deadline_ns):
                self.misses.append(
                    f"no new leader of {w.obstruction} within two leases after {w.what}"
                )
            elif final:
                self.excused += 1  # the run ended inside the window
            else:
                kept.append(w)
        self.watches = kept

    def _heal_all(self) -> None:
        self._log("HEAL everything")
        self.side = dict.fromkeys(self.ids, 0)
        self.slow = {}
        self.loss = 0.0
        self.duplication = 0.0
        self.healed = True
        for r in self.robots:
            if not r.up:
                self._start(r)

    # -- agreement ------------------------------------------------------------------------
    def _agreement(self) -> str:
        """ "" when every robot knows the same leader and term of every obstruction and
        that leader leads it, else what differs."""
        for o in sorted(self.reported):
            seen = {}
            for r in self.robots:
                v = r.node.machine.view(o) if r.node is not None else None
                seen[r.robot_id] = None if v is None else (v.term, v.leader, v.role)
            if not self._consistent(seen):
                return f"{o}: robots disagree: {_describe(seen)}"
        return ""

    @staticmethod
    def _consistent(seen: dict[str, tuple[int, str | None, Role] | None]) -> bool:
        if any(v is None for v in seen.values()):
            return False
        terms = {v[0] for v in seen.values() if v is not None}
        leaders = {v[1] for v in seen.values() if v is not None}
        if len(terms) != 1 or len(leaders) != 1 or None in leaders:
            return False
        (leader,) = leaders
        return all(
            v is not None and v[2] is (Role.LEADER if r == leader else Role.FOLLOWER)
            for r, v in seen.items()
        )

    def _probe_agreement(self) -> None:
        if self._agreement():
            self.agreed_since = None
        elif self.agreed_since is None:
            self.agreed_since = self.now


def _describe(seen: dict[str, Any]) -> str:
    parts = []
    for r, v in seen.items():
        if v is None:
            parts.append(f"{r}: -")
        else:
            parts.append(f"{r}: term {v[0]} leader {v[1] or '-'} ({v[2].value})")
    return "; ".join(parts)


def run_schedule(
    seed: int,
    *,
    bounds: FaultBounds | None = None,
    robots: int | None = None,
    machine_factory: Callable[..., Leadership] = Leadership,
    trace: Callable[[str], None] | None = None,
) -> ScheduleResult:
    """Run the schedule of ``seed`` (``robots`` fixes its robot count); ``trace`` is
    given a line for every fault and every decision, in order."""
    return _Schedule(
        seed, bounds or FaultBounds(), robots=robots, machine_factory=machine_factory, trace=trace
    ).run()


# -- many schedules ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultReport:
    """The figures of many schedules (seeds ``seed`` .. ``seed + schedules - 1``)."""

    schedules: int
    seed: int
    robots: dict[int, int]
    violations: int
    liveness_misses: int
    liveness_windows: int
    excused_windows: int
    returned_windows: int
    recovery_leases_max: float | None
    recovery_leases_median: float | None
    first_leader_leases_max: float | None
    first_leader_leases_median: float | None
    agreement_failures: int
    agreement_leases_max: float | None
    agreement_leases_median: float | None
    elections: int
    stale_rejections: int
    deposed_in_lease: int
    faults: dict[str, int]
    messages: dict[str, int]
    failing: tuple[tuple[int, str], ...]  # (seed, first problem)
    sim_s: float
    wall_s: float

    @property
    def ok(self) -> bool:
        return not self.failing

    def to_dict(self) -> dict[str, Any]:
        return {
            "schedules": self.schedules,
            "seed": self.seed,
            "robots": {str(k): v for k, v in sorted(self.robots.items())},
            "violations": self.violations,
            "liveness": {
                "windows": self.liveness_windows,
                "misses": self.liveness_misses,
                "excused": self.excused_windows,
                "leader_returned": self.returned_windows,
                "recovery_leases": {
                    "max": self.recovery_leases_max,
                    "median": self.recovery_leases_median,
                },
                "first_leader_leases": {
                    "max": self.first_leader_leases_max,
                    "median": self.first_leader_leases_median,
                },
            },
            "agreement": {
                "failures": self.agreement_failures,
                "leases_after_healing": {
                    "max": self.agreement_leases_max,
                    "median": self.agreement_leases_median,
                },
            },
            "elections": self.elections,
            "stale_rejections": self.stale_rejections,
            "deposed_in_lease": self.deposed_in_lease,
            "faults": self.faults,
            "messages": self.messages,
            "failing": [{"seed": s, "problem": p} for s, p in self.failing],
            "sim_s": round(self.sim_s, 1),
            "wall_s": round(self.wall_s, 2),
        }

    def text(self) -> str:
        def fmt(x: float | None) -> str:
            return "-" if x is None else f"{x:.2f}"

        robots = ", ".join(f"{v} of {k}" for k, v in sorted(self.robots.items()))
        m = self.messages
        met = self.liveness_windows - self.liveness_misses
        last = self.seed + self.schedules - 1
        rows = [
            ("schedules", f"{self.schedules} (seeds {self.seed}..{last}; robots: {robots})"),
            ("violations", f"{self.violations} (two leaders in a term, two leases at once)"),
            (
                "liveness",
                f"{met} of {self.liveness_windows} windows met ({self.returned_windows} by the "
                f"lost leader, back after a heal), {self.liveness_misses} missed "
                f"({self.excused_windows} excused: no majority connected throughout)",
            ),
            (
                "new leader",
                f"max {fmt(self.recovery_leases_max)} L, median "
                f"{fmt(self.recovery_leases_median)} L after the leader's loss",
            ),
            (
                "first leader",
                f"max {fmt(self.first_leader_leases_max)} L, median "
                f"{fmt(self.first_leader_leases_median)} L after the report",
            ),
            (
                "agreement failures",
                f"{self.agreement_failures} (agreed after healing: max "
                f"{fmt(self.agreement_leases_max)} L, "
                f"median {fmt(self.agreement_leases_median)} L)",
            ),
            (
                "elections",
                f"{self.elections}; stale messages rejected {self.stale_rejections}; "
                f"leaders deposed while holding a lease {self.deposed_in_lease}",
            ),
            ("faults", ", ".join(f"{k} {v}" for k, v in self.faults.items())),
            (
                "messages",
                f"{m.get('sent', 0)} sent, {m.get('delivered', 0)} delivered, "
                f"{m.get('lost', 0)} lost, {m.get('duplicated', 0)} duplicated, "
                f"{m.get('partitioned', 0)} cut by partitions",
            ),
            ("time", f"{self.sim_s:.0f} s simulated in {self.wall_s:.1f} s"),
        ]
        lines = [f"{k:<20}{v}" for k, v in rows]
        for seed, problem in self.failing[:20]:
            lines.append(
                f"FAILED seed {seed}: {problem} (replay: onboard bench faults --replay {seed})"
            )
        return "\n".join(lines)


def _median(xs: Sequence[float]) -> float | None:
    return round(statistics.median(xs), 3) if xs else None


def _max(xs: Sequence[float]) -> float | None:
    return round(max(xs), 3) if xs else None


def run_schedules(
    n: int,
    seed: int,
    *,
    bounds: FaultBounds | None = None,
    robots: int | None = None,
    machine_factory: Callable[..., Leadership] = Leadership,
    progress: bool = False,
) -> FaultReport:
    """Run ``n`` schedules, seeds ``seed`` .. ``seed + n - 1``, and sum up their figures;
    ``progress`` shows a progress bar on stderr."""
    if type(n) is not int or n < 1:
        raise ConfigError(f"{n!r} is not a positive number of schedules", subject="schedules")
    bounds = bounds or FaultBounds()
    t0 = time.perf_counter()
    results: list[ScheduleResult] = []
    seeds: Iterable[int] = range(seed, seed + n)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="schedules", file=sys.stderr)
    for s in seeds:
        results.append(
            run_schedule(s, bounds=bounds, robots=robots, machine_factory=machine_factory)
        )
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    recoveries = [x for r in results for x in r.recoveries_leases]
    firsts = [x for r in results for x in r.first_leader_leases]
    agreed = [r.agreement_leases for r in results if r.agreement_leases is not None]
    faults: Counter[str] = Counter()
    messages: Counter[str] = Counter()
    for r in results:
        faults.update(r.faults)
        messages.update(r.messages)
    misses = sum(len(r.misses) for r in results)
    returned = sum(r.returned for r in results)
    sim_s = n * (2.5 + bounds.fault_leases + bounds.settle_leases) * bounds.lease_s
    return FaultReport(
        schedules=n,
        seed=seed,
        robots=dict(Counter(r.robots for r in results)),
        violations=sum(len(r.violations) for r in results),
        liveness_misses=misses,
        liveness_windows=len(recoveries) + len(firsts) + misses + returned,
        excused_windows=sum(r.excused for r in results),
        returned_windows=returned,
        recovery_leases_max=_max(recoveries),
        recovery_leases_median=_median(recoveries),
        first_leader_leases_max=_max(firsts),
        first_leader_leases_median=_median(firsts),
        agreement_failures=sum(1 for r in results if r.agreement),
        agreement_leases_max=_max(agreed),
        agreement_leases_median=_median(agreed),
        elections=sum(r.elections for r in results),
        stale_rejections=sum(r.stale for r in results),
        deposed_in_lease=sum(r.deposed_in_lease for r in results),
        faults=dict(sorted(faults.items())),
        messages=dict(sorted(messages.items())),
        failing=tuple((r.seed, r.problems()[0]) for r in results if r.failed),
        sim_s=sim_s,
        wall_s=time.perf_counter() - t0,
    )


# -- the command ------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command's options (for ``onboard bench faults`` or :func:`main`)."""
    p.add_argument(
        "--schedules", type=int, default=1000, help="schedules to run (default %(default)s)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first schedule (default 0)")
    p.add_argument(
        "--robots", type=int, default=None, help="robots in every schedule (default: 3 to 5)"
    )
    p.add_argument(
        "--replay",
        type=int,
        default=None,
        metavar="SEED",
        help="run the one schedule of SEED and print every fault and decision",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=run_args)


def run_args(args: argparse.Namespace) -> int:
    """Run the command; 0 when every schedule passed every check, 1 otherwise."""
    if args.robots is not None and not 1 <= args.robots <= 9:
        raise ConfigError(f"{args.robots} is not a robot count in 1..9", subject="--robots")
    if args.seed < 0:
        raise ConfigError(f"{args.seed} is not a seed ≥ 0", subject="--seed")
    if args.replay is not None:
        lines: list[str] = []
        result = run_schedule(args.replay, robots=args.robots, trace=lines.append)
        doc = {
            "seed": result.seed,
            "robots": result.robots,
            "problems": result.problems(),
            "recoveries_leases": list(result.recoveries_leases),
            "first_leader_leases": list(result.first_leader_leases),
            "digest": result.digest,
        }
        if args.json:
            emit_json({**doc, "trace": lines})
        else:
            print("\n".join(lines))
            print(json.dumps(doc, indent=2))
        return 1 if result.failed else 0
    if args.schedules < 1:
        raise ConfigError(f"{args.schedules} is not a positive count", subject="--schedules")
    report = run_schedules(args.schedules, args.seed, robots=args.robots, progress=True)
    if args.json:
        emit_json(report.to_dict())
    else:
        print(report.text())
    return 0 if report.ok else 1


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m onboard.swarm.faults [--schedules N] [--seed K] [--replay SEED] ...``"""
    from onboard.console import run_command

    p = argparse.ArgumentParser(
        prog="python -m onboard.swarm.faults",
        description="Run seeded fault-injection schedules against the leadership protocol "
        "and print its figures (safety, liveness, agreement, messages).",
    )
    add_arguments(p)
    return run_command(p, argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
